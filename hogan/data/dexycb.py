"""DexYCB loader producing the common sample contract (:mod:`hogan.data.sample`).

Layout read (``docs/data_formats.md`` 3.1; ``meta.yml`` 3.2, labels 3.4)::

    <root>/<YYYYMMDD>-subject-NN/<YYYYMMDD_HHMMSS>/meta.yml
    <root>/<subject>/<sequence>/<serial>/color_%06d.jpg, labels_%06d.npz
    <root>/calibration/intrinsics/<serial>_640x480.yml      color: {fx, fy, ppx, ppy}
    <root>/calibration/mano_<calib>/mano.yml                 betas: 10 floats

**Sequences and splits.** A subject's sequences are its sub-folders in sorted order; ``i`` is the
position in that list (the toolkit's convention). Setups s0-s3 follow the toolkit (data_formats
3.9); s0 keeps sequences with ``i % 5 != 4`` for train, and ``i % 5 == 4`` for val (subjects 01-02)
and test (subjects 03-10). The number of sequences per subject is not asserted. Subjects absent from
disk are listed in ``missing_subjects`` (and logged); a sequence camera folder absent from disk is
counted in ``skipped``. Each ``(subject, sequence, camera)`` is one ``seq`` of the samples (two
frames of one ``seq`` share camera and background): ``seq = "<subject>/<sequence>/<serial>"``,
``frame = "%06d"``.

**Skipped frames** (data_formats 3.4; counted in ``skipped``, logged once): ``pose_m`` all zeros
(no hand), the grasped object's ``pose_y`` all zeros, and sequences whose hand side is not in
``sides``. The grasped object is ``pose_y[ycb_grasp_ind]`` directly (``pose_y`` is in ``ycb_ids``
order); the official HOGAN code's "drop zero rows, then index" bug (data_formats 3.10) is not
reproduced.

**Hand** (data_formats 3.6). ``pose_m[0:48]`` is MANO in PCA form (45 components,
``flat_hand_mean=False``). The full axis-angle pose of the contract is ``full[0:3] = pose_m[0:3]``,
``full[3:48] = hands_mean + pose_m[3:48] @ hands_components`` of that side's MANO pickle
(:func:`pca_to_full_pose`); ``hand_trans = pose_m[48:51]``; the betas are the subject's
``mano.yml``. Labels are already in the OpenCV camera frame, so nothing is flipped. Left hands are
supported with ``sides=("right", "left")`` (they use the unmodified ``MANO_LEFT.pkl``, as DexYCB's
annotations were fitted with it; data_formats 1.7); the default is right hands only, as HOGAN
used.

**Crop.** A square box around ``joint_2d`` (21) and the projected object, enlarged by
``crop_scale``: the object is its YCB model's vertices under ``pose_y`` when a YCB root is known
(``ycb_root``, ``HOGAN_YCB_ROOT`` or ``<root>/models``), otherwise the projected object centre
padded by ``obj_radius`` metres (0.08 by default) in x and y. ``mask_hand`` (``seg == 255``) and
``mask_obj`` (``seg ==`` the grasped object's class id) are cropped the same way (nearest).

**Bad files** (every file is read as untrusted). ``meta.yml``, the calibration files and each
``labels_%06d.npz`` are checked for the keys, shapes, dtypes and finite values the loader uses;
colour images are read with :func:`hogan.data.sample.read_image_file` (a truncated JPEG is
refused instead of coming back partly grey). A frame is *bad* when its label file is unreadable
or has a missing key, a wrong shape or a non-finite value in what is used (``pose_m``, the
grasped object's ``pose_y`` block, ``joint_2d``, ``joint_3d``, ``seg`` matching the image), when
its colour image is missing, truncated or undecodable, or when it is *degenerate*: the grasped
object is behind the camera (translation or a model vertex with ``z <= 0``), no crop box can be
made (:func:`hogan.render.camera.square_box` finds no finite point) or the box does not overlap
the image. By default a bad frame raises a :class:`~hogan.utils.errors.DataError` naming the file
(and the key) when it is loaded; the label checks on ``pose_m`` / ``pose_y`` already run at
construction. With ``skip_bad_frames=True`` every listed frame is loaded once at construction
(labels, image, crop box) and the bad ones are left out, counted in ``skipped`` under
``"bad label file"``, ``"bad colour image"`` and ``"degenerate frame"`` and described one line
each in ``bad_frames``. Frames that were valid before are loaded exactly as before.
"""
from __future__ import annotations

import logging
import os
import zipfile
import zlib
from pathlib import Path
from typing import Any, Dict, Iterable, Optional, Sequence, Tuple

import numpy as np
import torch

from hogan.data.paths import ENV_VARS, DataPathError, mano_model_path, require_path, resolve_root, ycb_model_folder
from hogan.data.registry import register_dataset
from hogan.data.sample import (FrameDataset, crop_and_resize, image_to_tensor, mask_to_tensor, read_image_file,
                               to_float32)
from hogan.utils.errors import DataError, MissingFileError

__all__ = [
    "DexYCBDataset",
    "SUBJECTS",
    "SERIALS",
    "YCB_CLASSES",
    "SNAP_TO_NATIVE",
    "pca_to_full_pose",
    "split_selection",
]

#: Subject folders in toolkit order (subject index 0..9).
SUBJECTS = (
    "20200709-subject-01", "20200813-subject-02", "20200820-subject-03", "20200903-subject-04",
    "20200908-subject-05", "20200918-subject-06", "20200928-subject-07", "20201002-subject-08",
    "20201015-subject-09", "20201022-subject-10",
)
#: Camera serials in toolkit order (camera index 0..7).
SERIALS = (
    "836212060125", "839512060362", "840412060917", "841412060263",
    "932122060857", "932122060861", "932122061900", "932122062010",
)
#: YCB class id (values of ``ycb_ids`` and of ``seg``) -> YCB folder name (data_formats 3.8).
YCB_CLASSES = {
    1: "002_master_chef_can", 2: "003_cracker_box", 3: "004_sugar_box", 4: "005_tomato_soup_can",
    5: "006_mustard_bottle", 6: "007_tuna_fish_can", 7: "008_pudding_box", 8: "009_gelatin_box",
    9: "010_potted_meat_can", 10: "011_banana", 11: "019_pitcher_base", 12: "021_bleach_cleanser",
    13: "024_bowl", 14: "025_mug", 15: "035_power_drill", 16: "036_wood_block", 17: "037_scissors",
    18: "040_large_marker", 19: "051_large_clamp", 20: "052_extra_large_clamp", 21: "061_foam_brick",
}
#: DexYCB joints are in the SNAP order; ``native = snap[SNAP_TO_NATIVE]`` gives the native MANO
#: 21-point order of the sample contract (inverse of the native -> SNAP map in data_formats 1.5).
_NATIVE_TO_SNAP = (0, 13, 14, 15, 16, 1, 2, 3, 17, 4, 5, 6, 18, 10, 11, 12, 19, 7, 8, 9, 20)
SNAP_TO_NATIVE = tuple(int(k) for k in np.argsort(_NATIVE_TO_SNAP))

SETUPS = ("s0", "s1", "s2", "s3")
SPLITS = ("train", "val", "test")
_log = logging.getLogger("hogan.data")


def split_selection(setup: str, split: str) -> Tuple[Tuple[int, ...], Tuple[int, ...], Any]:
    """The toolkit's split: ``(subject indices, camera indices, keep(sequence_index) -> bool)``.

    Follows ``docs/data_formats.md`` 3.9 (setups s0-s3; splits train / val / test).
    """
    if setup not in SETUPS:
        raise ValueError(f"DexYCB setup must be one of {SETUPS}, got {setup!r}")
    if split not in SPLITS:
        raise ValueError(f"DexYCB split must be one of {SPLITS}, got {split!r}")
    subjects, cams = tuple(range(10)), tuple(range(8))
    keep = lambda i: True  # noqa: E731
    if setup == "s0":
        subjects = {"train": subjects, "val": (0, 1), "test": tuple(range(2, 10))}[split]
        keep = (lambda i: i % 5 != 4) if split == "train" else (lambda i: i % 5 == 4)
    elif setup == "s1":
        subjects = {"train": (0, 1, 2, 3, 4, 5, 9), "val": (6,), "test": (7, 8)}[split]
    elif setup == "s2":
        cams = {"train": tuple(range(6)), "val": (6,), "test": (7,)}[split]
    else:
        groups = {"train": None, "val": {3, 19}, "test": {7, 11, 15}}[split]
        held_out = {3, 7, 11, 15, 19}
        keep = (lambda i: i // 5 not in held_out) if groups is None else (lambda i, g=groups: i // 5 in g)
    return subjects, cams, keep


def pca_to_full_pose(pose_pca, hands_mean, hands_components) -> np.ndarray:
    """DexYCB ``pose_m[0:48]`` (PCA form, ``flat_hand_mean=False``) -> full axis-angle ``(48,)``.

    Args:
        pose_pca: ``(48,)``: global axis-angle (3) then 45 PCA coefficients.
        hands_mean: ``(45,)`` MANO ``hands_mean`` of the hand's side (radians).
        hands_components: ``(45, 45)`` MANO ``hands_components`` (rows are components).

    Returns:
        ``(48,)`` float64: ``[pose_pca[0:3], hands_mean + pose_pca[3:48] @ hands_components]``,
        the pose for a ``flat_hand_mean=True`` full-pose MANO layer.
    """
    p = np.asarray(pose_pca, dtype=np.float64).reshape(-1)
    if p.shape != (48,):
        raise ValueError(f"pose_pca must have 48 values, got shape {np.shape(pose_pca)}")
    mean = np.asarray(hands_mean, dtype=np.float64).reshape(-1)
    comps = np.asarray(hands_components, dtype=np.float64)
    if mean.shape != (45,) or comps.shape != (45, 45):
        raise ValueError(f"hands_mean must be (45,) and hands_components (45, 45), got {mean.shape} and {comps.shape}")
    return np.concatenate([p[:3], mean + p[3:] @ comps])


def _load_yaml(path: Path) -> Any:
    """The YAML file ``path`` parsed with the safe loader (plain data only); DataError naming it."""
    import yaml

    try:
        with open(path, "r", encoding="utf-8") as f:
            return yaml.safe_load(f)
    except (yaml.YAMLError, UnicodeDecodeError) as e:
        raise DataError(f"{path}: not a valid YAML file ({' '.join(str(e).split())})") from e
    except OSError as e:
        raise DataError(f"{path}: cannot read it ({e.strerror or e})") from e


#: What each label array must be once read: its element count and the shape it is reshaped to
#: (``pose_y``'s first dimension, one block per ``ycb_ids`` entry, is checked separately).
_LABEL_SHAPES = {"pose_m": (51,), "joint_2d": (21, 2), "joint_3d": (21, 3)}
_ALL_LABEL_KEYS = ("pose_m", "pose_y", "joint_2d", "joint_3d", "seg")
_SKIP_HINT = "; DexYCBDataset(skip_bad_frames=True) leaves such frames out and counts them"


def _read_labels(path: Path, keys: Sequence[str], n_objects: int) -> Dict[str, np.ndarray]:
    """The arrays ``keys`` of the DexYCB label file ``path``, checked and reshaped.

    ``pose_m`` -> ``(51,)``, ``joint_2d`` -> ``(21, 2)``, ``joint_3d`` -> ``(21, 3)`` (float64;
    any shape with that many values is accepted, as the toolkit writes ``(1, ...)``),
    ``pose_y`` must be ``(n_objects, 3, 4)`` (float64), ``seg`` a 2-D integer array (as stored).
    Finiteness is left to the caller (only the parts that are used must be finite).

    Raises:
        DataPathError: the file does not exist.
        DataError: naming the file (and the key): not a readable ``.npz`` (truncated, corrupt, a
            pickle), a missing key, a non-numeric array or a wrong shape.
    """
    path = require_path(path, "dexycb", "DexYCB labels")
    try:
        lab = np.load(path)  # allow_pickle=False: object arrays are refused
        if not hasattr(lab, "files"):
            raise DataError(f"{path}: a DexYCB label file must be an .npz archive, got a single {type(lab).__name__}")
        with lab:
            missing = [k for k in keys if k not in lab.files]
            if missing:
                raise DataError(f"{path}: the DexYCB label file lacks the key {missing[0]!r}"
                                + (f" (missing: {missing})" if len(missing) > 1 else "")
                                + f"; present keys: {sorted(lab.files)}")
            raw = {k: np.asarray(lab[k]) for k in keys}
    except DataError:
        raise
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as e:
        raise DataError(f"{path}: cannot read the DexYCB label file ({type(e).__name__}: "
                        f"{' '.join(str(e).split())}); re-extract it") from e
    out: Dict[str, np.ndarray] = {}
    for k, a in raw.items():
        if k == "seg":
            if a.ndim != 2 or a.dtype.kind not in "biu":
                raise DataError(f"{path}: key 'seg' must be a 2-D integer label image, got {a.dtype} {a.shape}")
            out[k] = a
            continue
        if a.dtype.kind not in "fiu":
            raise DataError(f"{path}: key {k!r} must be numeric, got dtype {a.dtype}")
        if k == "pose_y":
            if a.ndim != 3 or a.shape[0] != n_objects or a.shape[1:] != (3, 4):
                raise DataError(f"{path}: key 'pose_y' must be ({n_objects}, 3, 4) (one per ycb_id), got {a.shape}")
            out[k] = a.astype(np.float64)
            continue
        shape = _LABEL_SHAPES[k]
        if a.size != int(np.prod(shape)):
            want = "(1, 51)" if k == "pose_m" else f"{int(np.prod(shape))} values {shape}"
            raise DataError(f"{path}: key {k!r} must be {want}, got shape {a.shape}")
        out[k] = a.astype(np.float64).reshape(shape)
    return out


def _require_finite(path: Path, key: str, a: np.ndarray, what: str = "") -> None:
    bad = ~np.isfinite(a)
    if bad.any():
        where = tuple(int(i) for i in np.argwhere(bad)[0])
        raise DataError(f"{path}: key {key!r}{what} has {int(bad.sum())} non-finite value(s) (first at index "
                        f"{where}: {a[where]})")


@register_dataset("dexycb")
class DexYCBDataset(FrameDataset):
    """DexYCB frames as contract samples (see the module docstring for splits, skips and crops).

    Args:
        root: dataset root; ``None`` reads ``HOGAN_DEXYCB_DIR``.
        split: ``"train"``, ``"val"`` or ``"test"``.
        setup: ``"s0"`` (default, HOGAN's), ``"s1"``, ``"s2"`` or ``"s3"``.
        image_size: side of the square output crop in pixels.
        crop_scale: the crop side is this times the larger extent of the projected keypoints.
        mano_dir: folder with ``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl`` (or in its ``models/``,
            ``mano/``, ...), or the ``.pkl`` itself (:func:`hogan.data.paths.mano_model_path`);
            ``None`` reads ``HOGAN_MANO_DIR``. Required (the PCA -> full pose conversion needs it).
        ycb_root: YCB models root (``<ycb_root>/models/<name>/`` or ``<ycb_root>/<name>/``);
            ``None`` tries
            ``HOGAN_YCB_ROOT`` then ``<root>/models``; when none exists the crop uses
            ``obj_radius`` and ``self.ycb_root`` is ``None``.
        serials: restrict to these camera serials (must be known serials; intersected with the
            split's cameras).
        sides: hand sides to keep (``"right"``, ``"left"``).
        obj_radius: metres of padding around the object centre for the crop when no YCB model
            is available.
        skip_bad_frames: leave out bad frames (unreadable / inconsistent labels, missing or
            truncated images, degenerate crops; see the module docstring) and count them, instead
            of raising a DataError naming the file when such a frame is loaded. Construction then
            loads every listed frame once (images included), which is slow on the full dataset.

    Attributes:
        skipped: ``{reason: count}`` of frames left out.
        bad_frames: one line per frame ``skip_bad_frames`` left out (the file and what is wrong).
        ycb_root: the folder the YCB models are read from: ``ycb_root`` or ``HOGAN_YCB_ROOT``
            when given, else ``<root>/models`` when it exists, else ``None``; ``ycb_root_source``
            says which (for messages).
        missing_subjects: subject folders of the split that are not on disk.
        obj_names: sorted object names of the kept frames.

    Construction opens every label file of the split once (pose checks), which takes a while on
    the full dataset.
    """

    name = "dexycb"

    def __init__(
        self,
        root=None,
        split: str = "train",
        setup: str = "s0",
        image_size: int = 128,
        crop_scale: float = 1.3,
        mano_dir=None,
        ycb_root=None,
        serials: Optional[Iterable[str]] = None,
        sides: Sequence[str] = ("right",),
        obj_radius: float = 0.08,
        skip_bad_frames: bool = False,
    ) -> None:
        super().__init__()
        if not isinstance(image_size, int) or image_size <= 0:
            raise ValueError(f"image_size must be a positive int, got {image_size!r}")
        if not crop_scale > 0:
            raise ValueError(f"crop_scale must be positive, got {crop_scale!r}")
        if not obj_radius > 0:
            raise ValueError(f"obj_radius must be positive, got {obj_radius!r}")
        if not isinstance(skip_bad_frames, bool):
            raise ValueError(f"skip_bad_frames must be True or False, got {skip_bad_frames!r}")
        self.skip_bad_frames = skip_bad_frames
        self.bad_frames: list = []
        sides = tuple(sides)
        if not sides or any(s not in ("right", "left") for s in sides):
            raise ValueError(f"sides must be a non-empty subset of ('right', 'left'), got {sides!r}")
        self.root = resolve_root("dexycb", root)
        self.split, self.setup = split, setup
        self.image_size, self.crop_scale, self.obj_radius = image_size, float(crop_scale), float(obj_radius)
        subj_idx, cam_idx, keep = split_selection(setup, split)
        cams = [SERIALS[c] for c in cam_idx]
        if serials is not None:
            serials = [str(s) for s in serials]
            unknown = sorted(set(serials) - set(SERIALS))
            if unknown:
                raise ValueError(f"unknown DexYCB serials {unknown}; known: {list(SERIALS)}")
            cams = [c for c in cams if c in serials]
            if not cams:
                raise ValueError(f"serials {serials} select no camera of {setup}/{split} (its cameras: {[SERIALS[c] for c in cam_idx]})")

        self._pca = {}
        for side in sides:
            from hogan.hand.mano import read_mano_pkl

            m = read_mano_pkl(str(mano_model_path(side, mano_dir)))
            self._pca[side] = (np.asarray(m["hands_mean"], np.float64).reshape(45),
                               np.asarray(m["hands_components"], np.float64).reshape(45, 45))

        self._seqinfo = []  # per (subject, sequence, camera): dict shared by its frames
        self._entries = []  # per dataset index: (seqinfo index, frame number)
        self.missing_subjects = [SUBJECTS[s] for s in subj_idx if not (self.root / SUBJECTS[s]).is_dir()]
        present = [SUBJECTS[s] for s in subj_idx if (self.root / SUBJECTS[s]).is_dir()]
        if not present:
            raise DataPathError(
                f"no DexYCB subject folder of {setup}/{split} under {str(self.root)!r}; expected some of "
                f"{[SUBJECTS[s] for s in subj_idx]} (layout: <root>/<YYYYMMDD>-subject-NN/<sequence>/meta.yml)"
            )
        if self.missing_subjects:
            _log.warning("dexycb %s/%s: subject folders not on disk: %s", setup, split, self.missing_subjects)
        intrinsics: Dict[str, np.ndarray] = {}
        betas_cache: Dict[str, np.ndarray] = {}
        names = set()
        total = 0
        for subject in present:
            seqs = sorted(p.name for p in (self.root / subject).iterdir() if p.is_dir())
            for i, seq in enumerate(seqs):
                if not keep(i):
                    continue
                seq_dir = self.root / subject / seq
                meta = _load_yaml(require_path(seq_dir / "meta.yml", "dexycb", "DexYCB sequence meta"))
                info = self._parse_meta(meta, seq_dir / "meta.yml")
                n = info["num_frames"] * len(cams)
                total += n
                if info["side"] not in sides:
                    self._skip(f"{info['side']} hand (sides={sides})", n)
                    continue
                calib = info["calib"]
                if calib not in betas_cache:
                    betas_cache[calib] = self._read_betas(calib)
                for serial in cams:
                    cam_dir = seq_dir / serial
                    if not cam_dir.is_dir():
                        self._skip("camera folder not on disk", info["num_frames"])
                        continue
                    if serial not in intrinsics:
                        intrinsics[serial] = self._read_intrinsics(serial)
                    rec = dict(info, subject=subject, sequence=seq, serial=serial, K=intrinsics[serial],
                               betas=betas_cache[calib], dir=cam_dir, seq=f"{subject}/{seq}/{serial}")
                    kept = self._scan_frames(rec)
                    if kept:
                        self._seqinfo.append(rec)
                        si = len(self._seqinfo) - 1
                        for f in kept:
                            self._entries.append((si, f))
                            self._frames.append((rec["seq"], f"{f:06d}"))
                        names.add(rec["obj_name"])
        no_frames = f"DexYCB {setup}/{split}: no usable frame under {str(self.root)!r}"
        if not self._frames:
            raise DataError(f"{no_frames} (skipped: {self.skipped})")
        self.obj_names = sorted(names)
        self._ycb_folders: Dict[str, Path] = {}
        self.ycb_root_source: Optional[str] = None
        self.ycb_root = self._find_ycb(ycb_root)
        self._obj_points: Dict[str, np.ndarray] = {}
        if skip_bad_frames:
            self._drop_bad_frames()
            if not self._frames:
                raise DataError(f"{no_frames}: every listed frame is bad (skipped: {self.skipped}); first: "
                                f"{self.bad_frames[0] if self.bad_frames else '-'}")
            self.obj_names = sorted({self._seqinfo[si]["obj_name"] for si, _ in self._entries})
        self._finalise_index()
        self._report_skips(total)

    def _skip(self, reason: str, n: int = 1) -> None:
        self.skipped[reason] = self.skipped.get(reason, 0) + n

    @staticmethod
    def _parse_meta(meta: Any, path: Path) -> Dict[str, Any]:
        """The fields of a sequence's ``meta.yml``; DataError naming the file and the key."""
        if not isinstance(meta, dict):
            raise DataError(f"{path}: expected a mapping, got {type(meta).__name__}")
        missing = [k for k in ("num_frames", "ycb_ids", "ycb_grasp_ind", "mano_sides", "mano_calib") if k not in meta]
        if missing:
            raise DataError(f"{path}: missing key {missing[0]!r} (missing: {missing}); present: {sorted(meta)}")

        def integer(key, value):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise DataError(f"{path}: key {key!r} must be an integer, got {value!r}")
            return int(value)

        def first(key):
            v = meta[key]
            if not isinstance(v, (list, tuple)) or not v:
                raise DataError(f"{path}: key {key!r} must be a non-empty list, got {v!r}")
            return v[0]

        n = integer("num_frames", meta["num_frames"])
        if n < 0:
            raise DataError(f"{path}: key 'num_frames' must be >= 0, got {n}")
        if not isinstance(meta["ycb_ids"], (list, tuple)) or not meta["ycb_ids"]:
            raise DataError(f"{path}: key 'ycb_ids' must be a non-empty list of class ids, got {meta['ycb_ids']!r}")
        ids = [integer("ycb_ids", v) for v in meta["ycb_ids"]]
        g = integer("ycb_grasp_ind", meta["ycb_grasp_ind"])
        if not 0 <= g < len(ids):
            raise DataError(f"{path}: key 'ycb_grasp_ind' {g} out of range for ycb_ids {ids}")
        if ids[g] not in YCB_CLASSES:
            raise DataError(f"{path}: key 'ycb_ids': unknown YCB class id {ids[g]}; valid ids 1..21")
        side = str(first("mano_sides"))
        if side not in ("right", "left"):
            raise DataError(f"{path}: key 'mano_sides': mano_sides[0] must be 'right' or 'left', got {side!r}")
        return {"num_frames": n, "ycb_ids": ids, "grasp": g, "obj_id": ids[g],
                "obj_name": YCB_CLASSES[ids[g]], "side": side, "calib": str(first("mano_calib"))}

    def _read_betas(self, calib: str) -> np.ndarray:
        path = require_path(self.root / "calibration" / f"mano_{calib}" / "mano.yml", "dexycb", "DexYCB MANO calibration")
        data = _load_yaml(path)
        if not isinstance(data, dict) or "betas" not in data:
            raise DataError(f"{path}: expected a mapping with the key 'betas'")
        try:
            b = np.asarray(data["betas"], dtype=np.float64).reshape(-1)
        except (TypeError, ValueError) as e:
            raise DataError(f"{path}: key 'betas' must be 10 numbers ({e})") from e
        if b.shape != (10,):
            raise DataError(f"{path}: key 'betas' must have 10 values, got {b.shape}")
        _require_finite(path, "betas", b)
        return b

    def _read_intrinsics(self, serial: str) -> np.ndarray:
        path = require_path(self.root / "calibration" / "intrinsics" / f"{serial}_640x480.yml", "dexycb", "DexYCB intrinsics")
        data = _load_yaml(path)
        try:
            c = data["color"]
            fx, fy, cx, cy = (float(c[k]) for k in ("fx", "fy", "ppx", "ppy"))
        except (KeyError, TypeError, ValueError) as e:
            raise DataError(f"{path}: key 'color' must be a mapping {{fx, fy, ppx, ppy}} of numbers ({e!r})") from e
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        _require_finite(path, "color", K)
        if not (fx > 0 and fy > 0):
            raise DataError(f"{path}: key 'color': fx and fy must be positive, got fx={fx}, fy={fy}")
        return K

    def _scan_frames(self, rec: Dict[str, Any]) -> list:
        """The frame numbers of ``rec`` to keep: ``pose_m`` / ``pose_y`` read and checked (shape first,
        then the two skip rules, then finiteness of what a kept frame uses)."""
        kept = []
        for f in range(rec["num_frames"]):
            path = rec["dir"] / f"labels_{f:06d}.npz"
            try:
                lab = _read_labels(path, ("pose_m", "pose_y"), len(rec["ycb_ids"]))
                pose_m, pose_y = lab["pose_m"], lab["pose_y"]
                if not pose_m.any():
                    self._skip("no hand (pose_m all zero)")
                    continue
                if not pose_y[rec["grasp"]].any():
                    self._skip("grasped object has no pose (pose_y row all zero)")
                    continue
                _require_finite(path, "pose_m", pose_m)
                _require_finite(path, "pose_y", pose_y[rec["grasp"]], f" (grasped object, block {rec['grasp']})")
            except DataError as e:
                if not self.skip_bad_frames:
                    raise DataError(f"{e}{_SKIP_HINT}") from e
                self._bad(f, rec, "bad label file", e)
                continue
            kept.append(f)
        return kept

    def _bad(self, f: int, rec: Dict[str, Any], reason: str, err: Exception) -> None:
        self._skip(reason)
        self.bad_frames.append(f"{rec['seq']}/{f:06d}: {reason}: {err}")
        _log.debug("dexycb: skipping %s/%06d (%s): %s", rec["seq"], f, reason, err)

    def _drop_bad_frames(self) -> None:
        """``skip_bad_frames``: load every kept frame once and leave out (and count) the bad ones."""
        entries, frames = [], []
        for (si, f), fid in zip(self._entries, self._frames):
            rec = self._seqinfo[si]
            try:
                self._load_frame(rec, f)
            except _BadFrame as e:
                self._bad(f, rec, e.reason, e.__cause__ or e)
                continue
            entries.append((si, f))
            frames.append(fid)
        self._entries, self._frames = entries, frames

    def _find_ycb(self, ycb_root) -> Optional[Path]:
        if ycb_root is not None or os.environ.get(ENV_VARS["ycb"]):
            root = resolve_root("ycb", ycb_root)
            self.ycb_root_source = "the ycb_root argument" if ycb_root is not None else f"${ENV_VARS['ycb']}"
        elif (self.root / "models").is_dir():
            root = self.root / "models"
            self.ycb_root_source = "the models/ folder of the DexYCB root"
        else:
            _log.warning("dexycb: no YCB models (ycb_root, %s or <root>/models); crops pad the object centre by %.3f m",
                         ENV_VARS["ycb"], self.obj_radius)
            return None
        self._ycb_folders = {n: ycb_model_folder(n, root) for n in self.obj_names}
        return root

    def _object_points(self, name: str) -> Optional[np.ndarray]:
        if self.ycb_root is None:
            return None
        if name not in self._obj_points:
            from hogan.objects.ycb import load_ycb_object

            verts = load_ycb_object(str(self._ycb_folders[name])).verts
            v = verts.detach().cpu().numpy() if isinstance(verts, torch.Tensor) else np.asarray(verts)
            self._obj_points[name] = np.asarray(v, dtype=np.float64).reshape(-1, 3)
        return self._obj_points[name]

    def _load_frame(self, rec: Dict[str, Any], f: int) -> Dict[str, Any]:
        """Everything frame ``f`` of ``rec`` needs, checked: labels, RGB image and crop box.

        Raises:
            _BadFrame (a DataError naming the file and what is wrong; ``reason`` is its skip
            category, the original error its ``__cause__``).
        """
        from hogan.render.camera import square_box

        lab_path = rec["dir"] / f"labels_{f:06d}.npz"
        try:
            lab = _read_labels(lab_path, _ALL_LABEL_KEYS, len(rec["ycb_ids"]))
            _require_finite(lab_path, "pose_m", lab["pose_m"])
            pose_y = lab["pose_y"][rec["grasp"]]
            _require_finite(lab_path, "pose_y", pose_y, f" (grasped object, block {rec['grasp']})")
            _require_finite(lab_path, "joint_2d", lab["joint_2d"])
            _require_finite(lab_path, "joint_3d", lab["joint_3d"])
        except DataError as e:
            raise _BadFrame("bad label file", e) from e
        img_path = rec["dir"] / f"color_{f:06d}.jpg"
        try:
            rgb = read_image_file(require_path(img_path, "dexycb", "DexYCB colour image"), "DexYCB colour image")
        except (DataError, MissingFileError) as e:
            raise _BadFrame("bad colour image", e) from e
        if lab["seg"].shape != rgb.shape[:2]:
            e = DataError(f"{lab_path}: key 'seg' has shape {lab['seg'].shape}, the image {img_path.name} "
                          f"{rgb.shape[:2]}")
            raise _BadFrame("bad label file", e) from e
        K = rec["K"]
        R, t = pose_y[:, :3], pose_y[:, 3]
        try:
            if not t[2] > 0:
                raise DataError(f"{lab_path}: degenerate frame: the grasped object's translation (key 'pose_y', "
                                f"block {rec['grasp']}) has z = {t[2]:.4g}, not in front of the camera")
            obj_pts = self._object_points(rec["obj_name"])
            if obj_pts is None:
                c = K @ t
                u = c[:2] / c[2]
                r = self.obj_radius * np.array([K[0, 0], K[1, 1]]) / t[2]
                obj_uv = np.array([u - r, u + r])
            else:
                p = (obj_pts @ R.T + t) @ K.T
                if not (p[:, 2] > 0).all():
                    raise DataError(f"{lab_path}: degenerate frame: {int((~(p[:, 2] > 0)).sum())} vertices of the "
                                    f"{rec['obj_name']} model are not in front of the camera under key 'pose_y'")
                obj_uv = p[:, :2] / p[:, 2:3]
            # Box points in continuous image coordinates (OpenCV pixel centre u sits at u + 0.5).
            try:
                box = square_box(np.concatenate([lab["joint_2d"], obj_uv], 0) + 0.5, scale=self.crop_scale)
            except ValueError as e:
                raise DataError(f"{lab_path}: degenerate frame: no crop box from 'joint_2d' and the object ({e})") from e
            h, w = rgb.shape[:2]
            x0, y0, bw, bh = box
            if not (np.isfinite(box).all() and x0 < w and y0 < h and x0 + bw > 0 and y0 + bh > 0):
                raise DataError(f"{lab_path}: degenerate frame: the crop box {tuple(round(v, 2) for v in box)} from "
                                f"'joint_2d' and the object does not overlap the {w}x{h} image")
        except DataError as e:
            raise _BadFrame("degenerate frame", e) from e
        return {"lab": lab, "pose_y": pose_y, "box": box, "rgb": rgb}

    def __getitem__(self, index: int) -> Dict[str, Any]:
        """The sample at ``index``: the contract keys plus ``mask_hand``, ``mask_obj``,
        ``crop_box``, ``hand_joints`` and ``source``; float32, OpenCV frame, metres.

        Raises:
            DataError: naming the file: a bad label file, a missing / truncated colour image or a
                degenerate frame (see the module docstring; never with ``skip_bad_frames=True``,
                which has left such frames out).
        """
        from hogan.render.camera import crop_intrinsics

        i = self._check_index(index)
        si, f = self._entries[i]
        rec = self._seqinfo[si]
        try:
            fr = self._load_frame(rec, f)
        except _BadFrame as e:
            cause = e.__cause__
            kind = type(cause) if isinstance(cause, (DataError, MissingFileError)) else DataError
            raise kind(f"{cause}{_SKIP_HINT}") from cause
        lab, box, rgb = fr["lab"], fr["box"], fr["rgb"]
        pose_m, joint_3d, seg, pose_y = lab["pose_m"], lab["joint_3d"], lab["seg"], fr["pose_y"]
        K = rec["K"]
        R, t = pose_y[:, :3], pose_y[:, 3]
        side = rec["side"]
        pose = pca_to_full_pose(pose_m[:48], *self._pca[side])
        size = self.image_size
        return {
            "image": image_to_tensor(crop_and_resize(rgb, box, size)[:, :, ::-1]),
            "K": to_float32(crop_intrinsics(K, box, size), (3, 3), "K"),
            "hand_pose": to_float32(pose, (48,), "hand_pose"),
            "hand_betas": to_float32(rec["betas"], (10,), "betas"),
            "hand_trans": to_float32(pose_m[48:51], (3,), "hand_trans"),
            "obj_rot": to_float32(R, (3, 3), "pose_y rotation"),
            "obj_trans": to_float32(t, (3,), "pose_y translation"),
            "obj_name": rec["obj_name"],
            "seq": rec["seq"],
            "frame": f"{f:06d}",
            "hand_side": side,
            "mask_hand": mask_to_tensor(crop_and_resize((seg == 255).astype(np.uint8), box, size, nearest=True)),
            "mask_obj": mask_to_tensor(crop_and_resize((seg == rec["obj_id"]).astype(np.uint8), box, size, nearest=True)),
            "crop_box": torch.tensor(box, dtype=torch.float32),
            "hand_joints": to_float32(joint_3d[list(SNAP_TO_NATIVE)], (21, 3), "joint_3d"),
            "has_hand_pose": True,
            "source": self.name,
        }


class _BadFrame(DataError):
    """A bad frame (the message names the file); ``reason`` is its ``skipped`` category."""

    def __init__(self, reason: str, err: Exception) -> None:
        super().__init__(str(err))
        self.reason = reason
