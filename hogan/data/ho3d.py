"""HO-3D v3 loader producing the common sample contract (:mod:`hogan.data.sample`).

Layout read (``docs/data_formats.md`` 2.1; meta keys 2.4)::

    <root>/train.txt, <root>/evaluation.txt     "SEQ/FID" lines (FID 4-digit, e.g. ABF10/0000)
    <root>/<split>/<SEQ>/rgb/<FID>.png|.jpg     640x480 colour (.png tried first, then .jpg)
    <root>/<split>/<SEQ>/meta/<FID>.pkl         latin1 pickle of the annotation dict

Only the frames listed in the split file are used. A listed frame whose meta is ``None`` or whose
annotation fields are ``None`` (unannotated) is skipped; the count is kept in ``skipped`` and
logged once. Depth PNGs and ``seg/`` masks are not read (the seg channel semantics are unconfirmed,
so no ``mask_*`` keys are produced).

**Untrusted files** (``docs/data_formats.md`` 2.4). Meta pickles are read through the allow-listed
unpickler :func:`hogan.utils.safe_pickle.load_pickle` (numpy arrays, numbers, strings and
containers only): a pickle naming any other global is refused with
:class:`~hogan.utils.errors.UnsafeFileError` before anything is built, and a truncated or corrupt
one is a :class:`~hogan.utils.errors.DataError` naming the file. Every annotation the loader reads
is checked by :func:`parse_meta` (present, numeric, the right number of values, finite; ``camMat``
with positive focal lengths; ``objName`` a non-empty string): a failure is a ``DataError`` naming
the file and the key, at construction. A frame whose crop keypoints are *degenerate* (a hand joint
or object corner at or behind the camera plane, or all keypoints projecting to one pixel, so no
crop box exists) is **skipped and counted** in ``skipped``, like an unannotated one.

**Frames** (``docs/data_formats.md`` 2.5; ``docs/conventions.md`` section 5). HO-3D annotates in
the OpenGL camera frame (y up, looking down -z). With ``D = diag(1, -1, -1)`` (a rotation by pi
about x, det +1):

* object: ``R = D Rodrigues(objRot)``, ``t = D objTrans``;
* hand: MANO's root rotation turns about the wrist joint ``J0(beta)`` (not the origin; data_formats
  1.6), so the OpenGL vertices are ``v = R0 (u - J0) + J0 + t`` where ``u`` does not depend on
  ``R0`` or ``t``. Then ``D v = (D R0)(u - J0) + J0 + t'`` with ``t' = D (J0 + t) - J0``: the
  flipped hand is the same MANO model with global rotation ``D R0`` and translation ``t'``, and
  the 45 finger values and betas unchanged. ``J0(beta) = J_regressor[0] @ (v_template + shapedirs
  beta)`` is affine in ``beta``, so it is precomputed once from the MANO pickle (``mano_dir`` /
  ``HOGAN_MANO_DIR``) as ``a + B beta``; see :func:`opengl_to_opencv_mano`. This flip is the only
  use of MANO: ``need_hand=False`` builds the train split without it (object-only use; the hand
  parameters are then zeros and ``has_hand_pose`` is ``False``).

**Evaluation split** (data_formats 2.4). It has no hand pose: samples carry zeros for the hand
parameters and ``has_hand_pose=False`` (the dataset's ``has_hand_pose`` attribute is ``False`` too,
and :class:`hogan.data.pairs.PairDataset` refuses it unless told otherwise). The crop uses the
``handBoundingBox`` and the projected object corners. The HOGAN generator needs hand poses, so the
default split is ``"train"``.

**Crop** (pixel conventions: ``docs/conventions.md`` section 3). A square box around the
projected ``handJoints3D`` (21) and ``objCorners3D`` (8), enlarged by ``crop_scale``, resized to
``image_size`` (bilinear, zeros outside the image); ``K`` is updated with
:func:`hogan.render.camera.crop_intrinsics`, so projecting with the sample's ``K`` lands on the
crop pixels.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Dict, Iterable, Mapping, Optional, Sequence, Tuple

import numpy as np
import torch

from hogan.data.paths import DataPathError, mano_model_path, require_path, resolve_root, ycb_model_folder
from hogan.data.registry import register_dataset
from hogan.data.sample import FrameDataset, crop_and_resize, image_to_tensor, read_image_file, to_float32
from hogan.utils.errors import DataError
from hogan.utils.safe_pickle import load_pickle

__all__ = [
    "HO3DDataset",
    "load_ho3d_meta",
    "parse_meta",
    "meta_array",
    "META_SHAPES",
    "read_split_list",
    "mano_root_joint_basis",
    "opengl_to_opencv_mano",
    "rotvec_to_matrix",
    "matrix_to_rotvec",
]

SPLITS = ("train", "evaluation")
TRAIN_KEYS = ("handPose", "handBeta", "handTrans", "handJoints3D", "objRot", "objTrans", "objCorners3D", "objName", "camMat")
EVAL_KEYS = ("objRot", "objTrans", "objCorners3D", "objName", "camMat", "handBoundingBox")
_D = np.diag([1.0, -1.0, -1.0])
#: The numeric meta keys this loader reads and the shape each value is reshaped to (any array with
#: that many values is accepted: ``objRot`` is ``(3,)`` or ``(3, 1)`` in the real files).
META_SHAPES: Dict[str, Tuple[int, ...]] = {
    "handPose": (48,), "handBeta": (10,), "handTrans": (3,), "handJoints3D": (21, 3), "objRot": (3,),
    "objTrans": (3,), "objCorners3D": (8, 3), "camMat": (3, 3), "handBoundingBox": (4,),
}
_SKIP_UNANNOTATED = "unannotated (meta values are None)"
_SKIP_BEHIND = "degenerate keypoints (at or behind the camera plane)"
_SKIP_ONE_PIXEL = "degenerate keypoints (all project to one pixel)"


def rotvec_to_matrix(rotvec) -> np.ndarray:
    """Axis-angle ``(3,)`` or ``(3, 1)`` (radians) -> ``(3, 3)`` float64 rotation (cv2.Rodrigues)."""
    import cv2

    r = np.asarray(rotvec, dtype=np.float64)
    if r.size != 3:
        raise ValueError(f"axis-angle must have 3 values, got shape {r.shape}")
    return cv2.Rodrigues(r.reshape(3, 1))[0]


def matrix_to_rotvec(R) -> np.ndarray:
    """``(3, 3)`` rotation -> axis-angle ``(3,)`` float64, angle in [0, pi].

    Uses SciPy's quaternion-based conversion, which stays accurate near an angle of pi (flipping a
    near-identity hand rotation by ``D`` lands there).
    """
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(np.asarray(R, dtype=np.float64).reshape(3, 3)).as_rotvec()


def mano_root_joint_basis(mano: Dict[str, Any]) -> Tuple[np.ndarray, np.ndarray]:
    """``(a (3,), B (3, 10))`` float64 with ``J0(beta) = a + B @ beta`` (metres, model frame).

    Args:
        mano: a MANO model dict as returned by ``hogan.hand.mano.read_mano_pkl`` (needs
            ``v_template (778, 3)``, ``shapedirs (778, 3, 10)`` and ``J_regressor (16, 778)``,
            dense or SciPy sparse).
    """
    for k in ("v_template", "shapedirs", "J_regressor"):
        if k not in mano:
            raise KeyError(f"MANO dict lacks {k!r}; keys: {sorted(mano)}")
    jr = mano["J_regressor"]
    jr = np.asarray(jr.todense() if hasattr(jr, "todense") else jr, dtype=np.float64)
    vt = np.asarray(mano["v_template"], dtype=np.float64)
    sd = np.asarray(mano["shapedirs"], dtype=np.float64)
    if jr.ndim != 2 or vt.shape != (jr.shape[1], 3) or sd.shape[:2] != vt.shape:
        raise ValueError(f"inconsistent MANO shapes: J_regressor {jr.shape}, v_template {vt.shape}, shapedirs {sd.shape}")
    a = jr[0] @ vt
    B = np.einsum("v,vcl->cl", jr[0], sd)
    return a, B


def opengl_to_opencv_mano(pose, trans, root_joint) -> Tuple[np.ndarray, np.ndarray]:
    """MANO parameters of a hand in the OpenGL camera frame -> the same hand in the OpenCV frame.

    Args:
        pose: ``(48,)`` full axis-angle (global first); only the global part changes.
        trans: ``(3,)`` MANO translation (metres), OpenGL frame.
        root_joint: ``(3,)`` the rest-pose wrist joint ``J0(beta)`` of the hand's betas.

    Returns:
        ``(pose_cv (48,), trans_cv (3,))`` float64 with ``pose_cv[:3] = rotvec(D R0)`` and
        ``trans_cv = D (J0 + trans) - J0``, ``D = diag(1, -1, -1)``: posing MANO with them gives
        exactly ``D`` times the OpenGL vertices and joints (see the module docstring).
    """
    p = np.asarray(pose, dtype=np.float64).reshape(-1).copy()
    if p.shape != (48,):
        raise ValueError(f"pose must have 48 values, got {np.shape(pose)}")
    t = np.asarray(trans, dtype=np.float64).reshape(3)
    j0 = np.asarray(root_joint, dtype=np.float64).reshape(3)
    p[:3] = matrix_to_rotvec(_D @ rotvec_to_matrix(p[:3]))
    return p, _D @ (j0 + t) - j0


def read_split_list(path) -> list:
    """Parse a HO-3D split file into ``[(seq, fid), ...]`` (strings, order kept, blank lines skipped).

    Raises:
        DataError: a line that is not ``SEQ/FID`` (the file and line number are given), or a file
            that is not UTF-8 text.
    """
    out = []
    try:
        with open(path, "r", encoding="utf-8") as f:
            lines = f.readlines()
    except UnicodeDecodeError as e:
        raise DataError(f"{path}: not a text split list ({e}); expected 'SEQ/FID' lines") from None
    for n, line in enumerate(lines, start=1):
        s = line.strip()
        if not s:
            continue
        parts = s.split("/")
        if len(parts) != 2 or not parts[0] or not parts[1]:
            raise DataError(f"{path}:{n}: expected 'SEQ/FID', got {s!r}")
        out.append((parts[0], parts[1]))
    return out


def load_ho3d_meta(path) -> Any:
    """Unpickle a HO-3D meta file through the allow-listed unpickler (Python 2 pickles included).

    Only numpy arrays, numbers, strings and containers can come out (see
    :mod:`hogan.utils.safe_pickle`); the content is not checked here (see :func:`parse_meta`).

    Raises:
        MissingFileError: no such file.
        UnsafeFileError: the pickle names a global outside the allow-list (nothing was built or
            run); the message names the file and the global.
        DataError: the file is not a complete pickle (truncated or corrupt), naming the file.
    """
    return load_pickle(str(path), what="an HO-3D meta file")


def meta_array(meta: Mapping[str, Any], key: str, source, *shapes: Tuple[int, ...]) -> np.ndarray:
    """``meta[key]`` as a finite float64 array reshaped to the first of ``shapes`` with as many values.

    Args:
        meta: an annotation dict.
        key: the key to read.
        source: the file ``meta`` came from (for messages).
        shapes: accepted shapes (default: ``META_SHAPES[key]``); the value may have any shape with
            the same number of values (``(3, 1)`` for ``(3,)``) and is reshaped to it.

    Raises:
        DataError: naming ``source`` and ``key``: the key is missing or ``None``, the value is not
            numeric, has another number of values, or holds NaN / inf.
    """
    shapes = shapes or (META_SHAPES[key],)
    want = " or ".join(str(s) for s in shapes)
    if key not in meta:
        raise DataError(f"{source}: missing key {key!r} (an array of shape {want}); present keys: "
                        f"{sorted(str(k) for k in meta)}")
    value = meta[key]
    if value is None:
        raise DataError(f"{source}: key {key!r} is None; expected an array of shape {want}")
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise DataError(f"{source}: key {key!r} must be numbers (shape {want}), got "
                        f"{type(value).__name__}") from None
    for shape in shapes:
        if a.size == math.prod(shape):
            a = a.reshape(shape)
            break
    else:
        raise DataError(f"{source}: key {key!r} must have shape {want}, got shape {a.shape}")
    bad = ~np.isfinite(a)
    if bad.any():
        raise DataError(f"{source}: key {key!r} has non-finite values (NaN or inf in {int(bad.sum())} of "
                        f"{a.size} entries); the annotation is corrupt")
    return a


def parse_meta(meta: Any, keys: Sequence[str], source) -> Dict[str, Any]:
    """Check the annotation dict ``meta`` (read from ``source``) and return the ``keys`` it must have.

    Checks: ``meta`` is a dict holding every key of ``keys``; each numeric key (:data:`META_SHAPES`)
    is a finite array with that shape's number of values (returned as float64, reshaped to it);
    ``camMat`` has positive focal lengths ``[0, 0]`` and ``[1, 1]``; ``objName`` is a non-empty
    string (returned as ``str``). Keys outside ``keys`` are neither checked nor returned.

    Raises:
        DataError: naming ``source`` and the key (all missing keys are listed at once).
    """
    if not isinstance(meta, dict):
        raise DataError(f"{source}: expected an annotation dict, got {type(meta).__name__}")
    missing = [k for k in keys if k not in meta]
    if missing:
        raise DataError(f"{source}: missing keys {missing}; present: {sorted(str(k) for k in meta)}")
    out: Dict[str, Any] = {}
    for key in keys:
        if key == "objName":
            name = meta[key]
            if not isinstance(name, str) or not name.strip():
                raise DataError(f"{source}: key 'objName' must be a non-empty string (a YCB folder name), "
                                f"got {name!r}")
            out[key] = str(name)
            continue
        out[key] = meta_array(meta, key, source)
    if "camMat" in out and not (out["camMat"][0, 0] > 0 and out["camMat"][1, 1] > 0):
        raise DataError(f"{source}: key 'camMat' must have positive focal lengths [0, 0] and [1, 1], "
                        f"got {out['camMat'].tolist()}")
    return out


def _is_unannotated(meta: Any, keys: Iterable[str]) -> bool:
    return meta is None or any(meta.get(k) is None for k in keys if k in meta)


def _project(points: np.ndarray, K: np.ndarray) -> np.ndarray:
    """OpenCV-frame points ``(N, 3)`` -> OpenCV pixels ``(N, 2)`` (centres at integers)."""
    p = points @ K.T
    return p[:, :2] / p[:, 2:3]


def _crop_points(parsed: Mapping[str, Any], train: bool) -> Tuple[Optional[np.ndarray], Optional[str]]:
    """The continuous-pixel points the crop box is built around, or ``(None, skip reason)``.

    Train: the projected ``objCorners3D`` and ``handJoints3D``; evaluation: the projected corners and
    the two ``handBoundingBox`` corners. Degenerate: a 3D point at or behind the camera plane
    (``z <= 0`` in the OpenCV frame: its projection is mirrored or infinite), or every point on
    one pixel (no extent to crop around).
    """
    K = parsed["camMat"]
    pts3 = [parsed["objCorners3D"] @ _D]
    if train:
        pts3.append(parsed["handJoints3D"] @ _D)
    if any(bool((p[:, 2] <= 0).any()) for p in pts3):
        return None, _SKIP_BEHIND
    # Box points in continuous image coordinates (OpenCV pixel centre u sits at u + 0.5).
    pts = [_project(p, K) + 0.5 for p in pts3]
    if not train:
        x1, y1, x2, y2 = parsed["handBoundingBox"]
        pts.append(np.array([[x1, y1], [x2, y2]]))
    xy = np.concatenate(pts, 0)
    if not np.isfinite(xy).all():
        return None, _SKIP_BEHIND
    if float((xy.max(0) - xy.min(0)).max()) <= 0.0:
        return None, _SKIP_ONE_PIXEL
    return xy, None


@register_dataset("ho3d")
class HO3DDataset(FrameDataset):
    """HO-3D v3 frames as contract samples (see the module docstring for frames and crops).

    Args:
        root: dataset root; ``None`` reads ``HOGAN_HO3D_DIR``.
        split: ``"train"`` (full annotations; default) or ``"evaluation"`` (no hand pose).
        image_size: side of the square output crop in pixels.
        crop_scale: the crop side is this times the larger extent of the projected keypoints.
        sequences: keep only these sequence names (each must occur in the split list).
        ycb_root: YCB models root (``<ycb_root>/models/<objName>/`` or ``<ycb_root>/<objName>/``,
            holding ``textured_simple.obj``); ``None`` reads
            ``HOGAN_YCB_ROOT`` if set. When known, every object's model folder is checked at
            construction and ``self.ycb_root`` tells the renderer where the meshes are; when
            unknown, ``self.ycb_root`` is ``None`` and nothing is checked.
        mano_dir: folder with ``MANO_RIGHT.pkl`` for the hand flip (train split with
            ``need_hand``); ``None`` reads ``HOGAN_MANO_DIR``.
        need_hand: train split only. ``True`` (default): the MANO model is read at construction
            (a missing or unsafe MANO file fails there, not at the first sample) and samples carry
            the hand parameters in the OpenCV frame. ``False``: object-only use without MANO; the
            frames, crops, images and ``hand_joints`` are the same, but the hand parameters are
            zeros and ``has_hand_pose`` is ``False`` (on the samples and the dataset). Only the
            hand flip needs MANO (the wrist joint ``J0(beta)``, see the module docstring).

    Attributes:
        skipped: ``{reason: count}`` of listed frames left out (unannotated, degenerate keypoints).
        obj_names: sorted object names of the kept frames.
        has_hand_pose: ``split == "train" and need_hand``.
        ycb_root: the resolved YCB models root (``Path``), or ``None`` when none was given or set;
            the asset factory loads the object meshes from it.

    Construction reads every listed meta pickle once (to skip unannotated and degenerate frames
    and to check the annotations), which takes a while on the full train list (83,325 files).

    Raises (construction):
        DataPathError: the root, split list, a listed meta file, a colour image, a YCB model or
            the MANO file is missing (the path is named).
        UnsafeFileError: a meta pickle (or the MANO pickle) names a global outside the allow-list.
        DataError: a truncated / corrupt meta pickle, a meta that is not a dict, a missing key, a
            wrong shape or a non-finite value (file and key named), a bad split list, or every
            listed frame skipped.
    """

    name = "ho3d"

    def __init__(
        self,
        root=None,
        split: str = "train",
        image_size: int = 128,
        crop_scale: float = 1.3,
        sequences: Optional[Iterable[str]] = None,
        ycb_root=None,
        mano_dir=None,
        need_hand: bool = True,
    ) -> None:
        super().__init__()
        if split not in SPLITS:
            raise ValueError(f"HO3D split must be one of {SPLITS}, got {split!r}")
        if not isinstance(image_size, int) or image_size <= 0:
            raise ValueError(f"image_size must be a positive int, got {image_size!r}")
        if not crop_scale > 0:
            raise ValueError(f"crop_scale must be positive, got {crop_scale!r}")
        if not isinstance(need_hand, bool):
            raise TypeError(f"need_hand must be True or False, got {need_hand!r}")
        self.root = resolve_root("ho3d", root)
        self.split = split
        self.image_size = image_size
        self.crop_scale = float(crop_scale)
        self._train = split == "train"
        self.has_hand_pose = self._train and need_hand
        self._keys = TRAIN_KEYS if self._train else EVAL_KEYS

        listed = read_split_list(require_path(self.root / f"{split}.txt", "ho3d", f"HO-3D {split} split list"))
        if sequences is not None:
            wanted = {str(s) for s in sequences}
            present = {s for s, _ in listed}
            unknown = sorted(wanted - present)
            if unknown:
                raise ValueError(f"sequences {unknown} are not in {split}.txt; available: {sorted(present)}")
            listed = [(s, f) for s, f in listed if s in wanted]
        if not listed:
            raise ValueError(f"no frames listed in {self.root / (split + '.txt')} for sequences={sequences!r}")

        self._rgb_paths = []
        names = set()
        for seq, fid in listed:
            meta_path = require_path(self.root / split / seq / "meta" / f"{fid}.pkl", "ho3d", "HO-3D meta")
            meta = load_ho3d_meta(meta_path)
            if meta is not None and not isinstance(meta, dict):
                raise DataError(f"{meta_path}: expected a dict or None, got {type(meta).__name__}")
            if _is_unannotated(meta, self._keys):
                self._skip(_SKIP_UNANNOTATED)
                continue
            parsed = parse_meta(meta, self._keys, meta_path)
            _, reason = _crop_points(parsed, self._train)
            if reason is not None:
                self._skip(reason)
                continue
            self._frames.append((seq, fid))
            self._rgb_paths.append(self._find_rgb(seq, fid))
            names.add(parsed["objName"])
        if not self._frames:
            raise DataError(f"HO3D {split}: all {len(listed)} listed frames were skipped ({self.skipped})")
        self._finalise_index()
        self.obj_names = sorted(names)
        self._report_skips(len(listed))

        self.ycb_root = self._check_ycb(ycb_root)
        self._j0_basis = None
        if self.has_hand_pose:
            from hogan.hand.mano import read_mano_pkl

            self._j0_basis = mano_root_joint_basis(read_mano_pkl(str(mano_model_path("right", mano_dir))))

    def _skip(self, reason: str) -> None:
        self.skipped[reason] = self.skipped.get(reason, 0) + 1

    def _find_rgb(self, seq: str, fid: str) -> Path:
        folder = self.root / self.split / seq / "rgb"
        for ext in (".png", ".jpg"):
            p = folder / f"{fid}{ext}"
            if p.is_file():
                return p
        raise DataPathError(
            f"missing HO-3D colour image: neither {str(folder / (fid + '.png'))!r} nor "
            f"{str(folder / (fid + '.jpg'))!r} exists (layout: <root>/<split>/<SEQ>/rgb/<FID>.jpg)"
        )

    def _check_ycb(self, ycb_root) -> Optional[Path]:
        import os

        from hogan.data.paths import ENV_VARS

        if ycb_root is None and not os.environ.get(ENV_VARS["ycb"]):
            return None
        root = resolve_root("ycb", ycb_root)
        for n in self.obj_names:
            ycb_model_folder(n, root)
        return root

    def root_joint(self, betas) -> np.ndarray:
        """Rest-pose wrist joint ``J0(betas)`` ``(3,)`` float64 (metres) of the right MANO hand."""
        if self._j0_basis is None:
            raise RuntimeError("root_joint needs the MANO model, which is only loaded for the train split "
                               "with need_hand=True")
        a, B = self._j0_basis
        return a + B @ np.asarray(betas, dtype=np.float64).reshape(10)

    def __getitem__(self, index: int) -> Dict[str, Any]:
        """The sample at ``index``: the contract keys plus ``crop_box``, ``has_hand_pose``,
        ``source`` and (train) ``hand_joints``; all float32, OpenCV frame, metres.

        The meta file is read and checked again (as at construction); a file that changed since
        into something unannotated, invalid or degenerate is a ``DataError`` naming it, and an
        image that does not decode completely is a ``DataError`` naming the image.
        """
        from hogan.render.camera import crop_intrinsics, square_box

        i = self._check_index(index)
        seq, fid = self._frames[i]
        meta_path = self.root / self.split / seq / "meta" / f"{fid}.pkl"
        meta = load_ho3d_meta(meta_path)
        if not isinstance(meta, dict) or _is_unannotated(meta, self._keys):
            raise DataError(f"{meta_path}: no longer an annotated frame (it changed after the dataset was built)")
        parsed = parse_meta(meta, self._keys, meta_path)
        pts, reason = _crop_points(parsed, self._train)
        if reason is not None:
            raise DataError(f"{meta_path}: {reason} (the file changed after the dataset was built)")
        K = parsed["camMat"]
        obj_rot = _D @ rotvec_to_matrix(parsed["objRot"])
        obj_trans = _D @ parsed["objTrans"]
        sample: Dict[str, Any] = {}
        if self._train:
            joints = parsed["handJoints3D"] @ _D
            sample["hand_joints"] = to_float32(joints, (21, 3), "handJoints3D")
        if self.has_hand_pose:
            betas = parsed["handBeta"]
            pose, trans = opengl_to_opencv_mano(parsed["handPose"], parsed["handTrans"], self.root_joint(betas))
        else:
            pose, betas, trans = np.zeros(48), np.zeros(10), np.zeros(3)
        box = square_box(pts, scale=self.crop_scale)

        rgb = read_image_file(self._rgb_paths[i], "HO-3D colour image")
        image = image_to_tensor(crop_and_resize(rgb, box, self.image_size)[:, :, ::-1])
        sample.update(
            image=image,
            K=to_float32(crop_intrinsics(K, box, self.image_size), (3, 3), "K"),
            hand_pose=to_float32(pose, (48,), "handPose"),
            hand_betas=to_float32(betas, (10,), "handBeta"),
            hand_trans=to_float32(trans, (3,), "handTrans"),
            obj_rot=to_float32(obj_rot, (3, 3), "objRot"),
            obj_trans=to_float32(obj_trans, (3,), "objTrans"),
            obj_name=parsed["objName"],
            seq=seq,
            frame=fid,
            hand_side="right",
            crop_box=torch.tensor(box, dtype=torch.float32),
            has_hand_pose=self.has_hand_pose,
            source=self.name,
        )
        return sample
