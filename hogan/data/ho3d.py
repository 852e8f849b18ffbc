"""HO-3D v3 loader producing the common sample contract (:mod:`hogan.data.sample`).

Layout read (``docs/data_formats.md`` 2.1; meta keys 2.4)::

    <root>/train.txt, <root>/evaluation.txt     "SEQ/FID" lines (FID 4-digit, e.g. ABF10/0000)
    <root>/<split>/<SEQ>/rgb/<FID>.png|.jpg     640x480 colour (.png tried first, then .jpg)
    <root>/<split>/<SEQ>/meta/<FID>.pkl         latin1 pickle of the annotation dict

Only the frames listed in the split file are used. A listed frame whose meta is ``None`` or whose
annotation fields are ``None`` (unannotated) is skipped; the count is kept in ``skipped`` and
logged once. Depth PNGs and ``seg/`` masks are not read (the seg channel semantics are unconfirmed,
so no ``mask_*`` keys are produced).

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
  ``HOGAN_MANO_DIR``) as ``a + B beta``; see :func:`opengl_to_opencv_mano`.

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

import pickle
from pathlib import Path
from typing import Any, Dict, Iterable, Optional, Tuple

import numpy as np
import torch

from hogan.data.paths import DataPathError, mano_model_path, require_path, resolve_root, ycb_model_folder
from hogan.data.registry import register_dataset
from hogan.data.sample import FrameDataset, crop_and_resize, image_to_tensor, to_float32

__all__ = [
    "HO3DDataset",
    "load_ho3d_meta",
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
        ValueError: a line that is not ``SEQ/FID`` (the line number is given).
    """
    out = []
    with open(path, "r", encoding="utf-8") as f:
        for n, line in enumerate(f, start=1):
            s = line.strip()
            if not s:
                continue
            parts = s.split("/")
            if len(parts) != 2 or not parts[0] or not parts[1]:
                raise ValueError(f"{path}:{n}: expected 'SEQ/FID', got {s!r}")
            out.append((parts[0], parts[1]))
    return out


def load_ho3d_meta(path) -> Any:
    """Unpickle a HO-3D meta file: ``encoding='latin1'`` first (Python-2 pickles), then the default.

    Raises:
        ValueError: neither decoding works (both errors are quoted).
    """
    with open(path, "rb") as f:
        data = f.read()
    try:
        return pickle.loads(data, encoding="latin1")
    except (UnicodeDecodeError, pickle.UnpicklingError, ValueError, TypeError) as e1:
        try:
            return pickle.loads(data)
        except (UnicodeDecodeError, pickle.UnpicklingError, ValueError, TypeError) as e2:
            raise ValueError(f"cannot unpickle HO-3D meta {str(path)!r}: latin1: {e1}; default: {e2}") from e2


def _is_unannotated(meta: Any, keys: Iterable[str]) -> bool:
    return meta is None or any(meta.get(k) is None for k in keys if k in meta)


def _project(points: np.ndarray, K: np.ndarray) -> np.ndarray:
    """OpenCV-frame points ``(N, 3)`` -> OpenCV pixels ``(N, 2)`` (centres at integers)."""
    p = points @ K.T
    return p[:, :2] / p[:, 2:3]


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
        mano_dir: folder with ``MANO_RIGHT.pkl`` for the hand flip (train split only); ``None``
            reads ``HOGAN_MANO_DIR``.

    Attributes:
        skipped: ``{reason: count}`` of listed frames left out.
        obj_names: sorted object names of the kept frames.
        has_hand_pose: ``split == "train"``.

    Construction reads every listed meta pickle once (to skip unannotated frames), which takes a
    while on the full train list (83,325 files).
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
    ) -> None:
        super().__init__()
        if split not in SPLITS:
            raise ValueError(f"HO3D split must be one of {SPLITS}, got {split!r}")
        if not isinstance(image_size, int) or image_size <= 0:
            raise ValueError(f"image_size must be a positive int, got {image_size!r}")
        if not crop_scale > 0:
            raise ValueError(f"crop_scale must be positive, got {crop_scale!r}")
        self.root = resolve_root("ho3d", root)
        self.split = split
        self.image_size = image_size
        self.crop_scale = float(crop_scale)
        self.has_hand_pose = split == "train"
        self._keys = TRAIN_KEYS if self.has_hand_pose else EVAL_KEYS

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
                raise ValueError(f"{meta_path}: expected a dict or None, got {type(meta).__name__}")
            if _is_unannotated(meta, self._keys):
                self.skipped["unannotated (meta values are None)"] = self.skipped.get("unannotated (meta values are None)", 0) + 1
                continue
            missing = [k for k in self._keys if k not in meta]
            if missing:
                raise ValueError(f"{meta_path}: missing keys {missing} for the {split} split; present: {sorted(meta)}")
            self._frames.append((seq, fid))
            self._rgb_paths.append(self._find_rgb(seq, fid))
            names.add(str(meta["objName"]))
        if not self._frames:
            raise ValueError(f"HO3D {split}: all {len(listed)} listed frames were skipped ({self.skipped})")
        self._finalise_index()
        self.obj_names = sorted(names)
        self._report_skips(len(listed))

        self.ycb_root = self._check_ycb(ycb_root)
        self._j0_basis = None
        if self.has_hand_pose:
            from hogan.hand.mano import read_mano_pkl

            self._j0_basis = mano_root_joint_basis(read_mano_pkl(str(mano_model_path("right", mano_dir))))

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
            raise RuntimeError("root_joint needs the MANO model, which is only loaded for the train split")
        a, B = self._j0_basis
        return a + B @ np.asarray(betas, dtype=np.float64).reshape(10)

    def __getitem__(self, index: int) -> Dict[str, Any]:
        """The sample at ``index``: the contract keys plus ``crop_box``, ``has_hand_pose``,
        ``source`` and (train) ``hand_joints``; all float32, OpenCV frame, metres."""
        import cv2

        from hogan.render.camera import crop_intrinsics, square_box

        i = self._check_index(index)
        seq, fid = self._frames[i]
        meta_path = self.root / self.split / seq / "meta" / f"{fid}.pkl"
        meta = load_ho3d_meta(meta_path)
        K = np.asarray(meta["camMat"], dtype=np.float64)
        if K.shape != (3, 3):
            raise ValueError(f"{meta_path}: camMat must be (3, 3), got {K.shape}")
        obj_rot = _D @ rotvec_to_matrix(meta["objRot"])
        obj_trans = _D @ np.asarray(meta["objTrans"], dtype=np.float64).reshape(3)
        corners = np.asarray(meta["objCorners3D"], dtype=np.float64).reshape(8, 3) @ _D
        # Box points in continuous image coordinates (OpenCV pixel centre u sits at u + 0.5).
        pts = [_project(corners, K) + 0.5]
        sample: Dict[str, Any] = {}
        if self.has_hand_pose:
            betas = np.asarray(meta["handBeta"], dtype=np.float64).reshape(10)
            pose, trans = opengl_to_opencv_mano(meta["handPose"], meta["handTrans"], self.root_joint(betas))
            joints = np.asarray(meta["handJoints3D"], dtype=np.float64).reshape(21, 3) @ _D
            pts.append(_project(joints, K) + 0.5)
            sample["hand_joints"] = to_float32(joints, (21, 3), "handJoints3D")
        else:
            pose, betas, trans = np.zeros(48), np.zeros(10), np.zeros(3)
            x1, y1, x2, y2 = np.asarray(meta["handBoundingBox"], dtype=np.float64).reshape(4)
            pts.append(np.array([[x1, y1], [x2, y2]]))
        box = square_box(np.concatenate(pts, 0), scale=self.crop_scale)

        bgr = cv2.imread(str(self._rgb_paths[i]), cv2.IMREAD_COLOR)
        if bgr is None:
            raise ValueError(f"cannot decode image {str(self._rgb_paths[i])!r}")
        image = image_to_tensor(crop_and_resize(bgr, box, self.image_size))
        sample.update(
            image=image,
            K=to_float32(crop_intrinsics(K, box, self.image_size), (3, 3), "K"),
            hand_pose=to_float32(pose, (48,), "handPose"),
            hand_betas=to_float32(betas, (10,), "handBeta"),
            hand_trans=to_float32(trans, (3,), "handTrans"),
            obj_rot=to_float32(obj_rot, (3, 3), "objRot"),
            obj_trans=to_float32(obj_trans, (3,), "objTrans"),
            obj_name=str(meta["objName"]),
            seq=seq,
            frame=fid,
            hand_side="right",
            crop_box=torch.tensor(box, dtype=torch.float32),
            has_hand_pose=self.has_hand_pose,
            source=self.name,
        )
        return sample
