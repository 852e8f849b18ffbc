"""The sample contract shared by every dataset (synthetic, HO3Dv3, DexYCB), and its collation.

A *sample* is a plain ``dict``. Whatever the source, it holds at least (all tensors ``float32``):

==============  ===========  ==========================================================================
key             shape        meaning
==============  ===========  ==========================================================================
``image``       (3, H, W)    RGB crop, values in [-1, 1]
``K``           (3, 3)       intrinsics *of the crop*, OpenCV convention (pixel centres at integers)
``hand_pose``   (48,)        MANO full axis-angle (radians): global rotation then 15 joints, MANO
                             order, ``flat_hand_mean=True`` convention (no mean added)
``hand_betas``  (10,)        MANO shape coefficients
``hand_trans``  (3,)         MANO translation (metres), added after skinning
``obj_rot``     (3, 3)       object rotation, ``x_cam = obj_rot @ x_model + obj_trans``
``obj_trans``   (3,)         object translation (metres); ``obj_trans[2] > 0``
``obj_name``    str          YCB folder name, e.g. ``"021_bleach_cleanser"``
``seq``         str          sequence id; two frames of one ``seq`` share camera and background
``frame``       str          frame id inside ``seq``, as on disk (e.g. ``"0000"``, ``"000042"``)
``hand_side``   str          ``"right"`` or ``"left"``
==============  ===========  ==========================================================================

Everything geometric is in the **OpenCV camera frame** (x right, y down, z forward), in metres:
posing MANO with ``hand_pose, hand_betas`` and adding ``hand_trans`` gives the hand in the same
frame as ``obj_rot @ x_model + obj_trans``, and ``K`` projects both into the crop.

Optional keys (present for every sample of a dataset or for none):

================  ===========  ============================================================================
``mask_hand``     (1, H, W)    float32 in [0, 1], hand segmentation of the crop (when the dataset has one)
``mask_obj``      (1, H, W)    float32 in [0, 1], segmentation of the sample's object
``crop_box``      (4,)         float32 ``(x0, y0, w, h)`` of the crop in the original image, continuous
                               coordinates where the image spans ``[0, W] x [0, H]`` (the
                               :mod:`hogan.render.camera` box convention)
``hand_joints``   (21, 3)      float32 annotated 3D keypoints, OpenCV frame, metres, in the *native*
                               MANO 21-point order (16 joints then tips thumb, index, middle, ring, pinky)
``has_hand_pose`` bool         ``False`` when the hand parameters are unknown (HO3D evaluation split);
                               they are then zeros. Absent means ``True``.
``source``        str          the registry name of the dataset that produced the sample
================  ===========  ============================================================================
"""
from __future__ import annotations

import abc
import math
import os
from typing import Any, Dict, Mapping, Optional, Sequence, Union

import numpy as np
import torch

from hogan.utils.errors import DataError, MissingFileError

__all__ = [
    "REQUIRED_TENSORS",
    "REQUIRED_STRINGS",
    "OPTIONAL_KEYS",
    "HAND_SIDES",
    "validate_sample",
    "collate_samples",
    "image_to_tensor",
    "mask_to_tensor",
    "to_float32",
    "crop_and_resize",
    "read_image_file",
    "read_mask_file",
    "FrameDataset",
]

#: Required tensor keys and their shapes (``"H"``/``"W"`` are the crop size).
REQUIRED_TENSORS = {
    "image": (3, "H", "W"),
    "K": (3, 3),
    "hand_pose": (48,),
    "hand_betas": (10,),
    "hand_trans": (3,),
    "obj_rot": (3, 3),
    "obj_trans": (3,),
}
#: Required string keys.
REQUIRED_STRINGS = ("obj_name", "seq", "frame", "hand_side")
#: Optional keys and their shape (tensors) or Python type.
OPTIONAL_KEYS = {
    "mask_hand": (1, "H", "W"),
    "mask_obj": (1, "H", "W"),
    "crop_box": (4,),
    "hand_joints": (21, 3),
    "has_hand_pose": bool,
    "source": str,
}
HAND_SIDES = ("right", "left")


def _fail(name: str, msg: str) -> None:
    raise ValueError(f"{name}: {msg}")


def _check_tensor_entry(sample: Mapping[str, Any], key: str, pattern: tuple, dims: dict, name: str) -> torch.Tensor:
    x = sample[key]
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name}: {key!r} must be a torch.Tensor, got {type(x).__name__}")
    if x.dtype != torch.float32:
        raise TypeError(f"{name}: {key!r} must be float32, got {x.dtype}")
    want = "(" + ", ".join(str(p) for p in pattern) + ")"
    if x.dim() != len(pattern):
        _fail(name, f"{key!r} must have shape {want}, got {tuple(x.shape)}")
    for p, g in zip(pattern, x.shape):
        if isinstance(p, str):
            if dims.setdefault(p, g) != g:
                _fail(name, f"{key!r} has shape {tuple(x.shape)} but {p}={dims[p]} from 'image'")
        elif p != g:
            _fail(name, f"{key!r} must have shape {want}, got {tuple(x.shape)}")
    if not bool(torch.isfinite(x).all()):
        _fail(name, f"{key!r} has non-finite values")
    return x


def validate_sample(sample: Mapping[str, Any], name: str = "sample") -> None:
    """Check a sample against the contract in this module's docstring.

    Checks presence, type, dtype (float32) and shape of every required key, and of every optional
    key present; finiteness; ``image`` in [-1, 1]; masks in [0, 1]; ``K`` with last row
    ``(0, 0, 1)`` and positive focal lengths; ``obj_rot`` a rotation (orthonormal, det +1, to
    1e-3); ``obj_trans[2] > 0``; non-empty strings and a valid ``hand_side``; a positive-size
    ``crop_box``. Unknown extra keys are allowed (datasets may carry more).

    Args:
        sample: the dict to check.
        name: a label for error messages, e.g. ``"ho3d[12]"``.

    Raises:
        TypeError / ValueError naming ``name``, the key and what is wrong.
    """
    if not isinstance(sample, Mapping):
        raise TypeError(f"{name}: a sample must be a dict, got {type(sample).__name__}")
    missing = [k for k in (*REQUIRED_TENSORS, *REQUIRED_STRINGS) if k not in sample]
    if missing:
        _fail(name, f"missing required keys {missing}; present keys: {sorted(sample)}")
    dims: Dict[str, int] = {}
    for key, pattern in REQUIRED_TENSORS.items():
        _check_tensor_entry(sample, key, pattern, dims, name)
    for key in REQUIRED_STRINGS:
        v = sample[key]
        if not isinstance(v, str) or not v:
            _fail(name, f"{key!r} must be a non-empty str, got {v!r}")
    if sample["hand_side"] not in HAND_SIDES:
        _fail(name, f"'hand_side' must be one of {HAND_SIDES}, got {sample['hand_side']!r}")

    img = sample["image"]
    lo, hi = float(img.min()), float(img.max())
    if lo < -1.0 - 1e-6 or hi > 1.0 + 1e-6:
        _fail(name, f"'image' values must be in [-1, 1], got [{lo:.4g}, {hi:.4g}]")
    K = sample["K"].double()
    if not torch.allclose(K[2], K.new_tensor([0.0, 0.0, 1.0]), atol=1e-6):
        _fail(name, f"'K' last row must be (0, 0, 1), got {K[2].tolist()}")
    if K[0, 0] <= 0 or K[1, 1] <= 0 or K[1, 0] != 0:
        _fail(name, f"'K' must have positive fx, fy and K[1, 0] = 0, got {K.tolist()}")
    R = sample["obj_rot"].double()
    ortho_err = float((R @ R.T - torch.eye(3, dtype=R.dtype)).abs().max())
    det = float(torch.det(R))
    if ortho_err > 1e-3 or abs(det - 1.0) > 1e-3:
        _fail(name, f"'obj_rot' must be a rotation (orthonormal, det +1); |R R^T - I| = {ortho_err:.3g}, det = {det:.4g}")
    if float(sample["obj_trans"][2]) <= 0:
        _fail(name, f"'obj_trans' must be in front of the camera (z > 0, OpenCV frame), got {sample['obj_trans'].tolist()}")

    for key, spec in OPTIONAL_KEYS.items():
        if key not in sample:
            continue
        if isinstance(spec, type):
            if not isinstance(sample[key], spec):
                raise TypeError(f"{name}: {key!r} must be {spec.__name__}, got {type(sample[key]).__name__}")
            continue
        x = _check_tensor_entry(sample, key, spec, dims, name)
        if key.startswith("mask_"):
            mlo, mhi = float(x.min()), float(x.max())
            if mlo < 0.0 or mhi > 1.0:
                _fail(name, f"{key!r} values must be in [0, 1], got [{mlo:.4g}, {mhi:.4g}]")
        if key == "crop_box" and (x[2] <= 0 or x[3] <= 0):
            _fail(name, f"'crop_box' must have positive width and height, got {x.tolist()}")


def collate_samples(samples: Sequence[Mapping[str, Any]]) -> Dict[str, Any]:
    """Batch samples: tensors are stacked on a new dim 0, strings kept as lists, bools as a tensor.

    Args:
        samples: a non-empty sequence of sample dicts with the same keys.

    Returns:
        A dict with the same keys: ``(B, ...)`` tensors for tensor entries, ``list[str]`` for
        strings and a ``(B,)`` ``torch.bool`` tensor for ``bool`` entries.

    Raises:
        ValueError: empty input, samples with different key sets (the difference is named), or
            tensors of different shapes under one key.
        TypeError: an entry of another type.
    """
    if len(samples) == 0:
        raise ValueError("collate_samples needs at least one sample")
    keys = set(samples[0])
    for i, s in enumerate(samples[1:], start=1):
        if set(s) != keys:
            raise ValueError(
                f"sample {i} has keys differing from sample 0: only in sample 0: {sorted(keys - set(s))}, "
                f"only in sample {i}: {sorted(set(s) - keys)}"
            )
    out: Dict[str, Any] = {}
    for key in samples[0]:
        vals = [s[key] for s in samples]
        first = vals[0]
        if isinstance(first, torch.Tensor):
            shapes = {tuple(v.shape) for v in vals}
            if len(shapes) != 1:
                raise ValueError(f"cannot stack {key!r}: shapes differ across samples: {sorted(shapes)}")
            out[key] = torch.stack(vals, 0)
        elif isinstance(first, bool):
            out[key] = torch.tensor(vals, dtype=torch.bool)
        elif isinstance(first, str):
            out[key] = list(vals)
        else:
            raise TypeError(f"cannot collate {key!r} of type {type(first).__name__}; use tensors, str or bool")
    return out


def image_to_tensor(image_bgr: np.ndarray) -> torch.Tensor:
    """A ``(H, W, 3)`` uint8 BGR image (as cv2 reads it) -> ``(3, H, W)`` float32 RGB in [-1, 1]."""
    if not isinstance(image_bgr, np.ndarray) or image_bgr.dtype != np.uint8 or image_bgr.ndim != 3 or image_bgr.shape[2] != 3:
        desc = f"{image_bgr.dtype} {image_bgr.shape}" if isinstance(image_bgr, np.ndarray) else type(image_bgr).__name__
        raise ValueError(f"image_bgr must be a (H, W, 3) uint8 array, got {desc}")
    rgb = np.ascontiguousarray(image_bgr[:, :, ::-1].transpose(2, 0, 1))
    return torch.from_numpy(rgb).float().div_(127.5).sub_(1.0)


def mask_to_tensor(mask: np.ndarray) -> torch.Tensor:
    """A ``(H, W)`` bool / {0, 1} / uint8 (0 or 255 allowed) mask -> ``(1, H, W)`` float32 in [0, 1]."""
    m = np.asarray(mask)
    if m.ndim != 2:
        raise ValueError(f"mask must be (H, W), got {m.shape}")
    m = m.astype(np.float32)
    if m.size and m.max() > 1.0:
        m = m / 255.0
    return torch.from_numpy(np.ascontiguousarray(m))[None]


def to_float32(x: Any, shape: Sequence[int], name: str) -> torch.Tensor:
    """Convert an array-like to a float32 tensor of exactly ``shape`` (reshaping only if sizes match).

    Raises:
        ValueError: the element count does not match ``shape`` or values are non-finite.
    """
    a = np.asarray(x, dtype=np.float64)
    if a.size != math.prod(shape):
        raise ValueError(f"{name} must have {math.prod(shape)} values (shape {tuple(shape)}), got shape {a.shape}")
    a = a.reshape(shape)
    if not np.isfinite(a).all():
        raise ValueError(f"{name} has non-finite values")
    return torch.from_numpy(a.astype(np.float32))



_JPEG_MAGIC = b"\xff\xd8"
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
#: JPEG markers without a length field: TEM and the restart markers RST0-RST7.
_JPEG_STANDALONE = {0x01, *range(0xD0, 0xD8)}


def _jpeg_problem(data: bytes) -> Optional[str]:
    """Why the JPEG bytes ``data`` are incomplete (None when the end-of-image marker is reached).

    Walks the marker segments from SOI: each segment's length must fit in the file; after each
    start-of-scan the entropy-coded data runs to the next marker that is neither a stuffed
    ``FF 00`` nor a restart marker. A file cut anywhere before its EOI (``FF D9``) fails.
    Bytes after the EOI (camera trailers) are allowed.
    """
    n, i = len(data), 2
    while True:
        while i + 1 < n and data[i] == 0xFF and data[i + 1] == 0xFF:  # fill bytes before a marker
            i += 1
        if i + 1 >= n:
            return f"it ends at byte {n} before the end-of-image marker (truncated)"
        if data[i] != 0xFF:
            return f"byte {i} should start a marker but is 0x{data[i]:02x} (corrupt)"
        marker = data[i + 1]
        if marker == 0xD9:
            return None
        if marker in _JPEG_STANDALONE:
            i += 2
            continue
        if i + 4 > n:
            return f"it ends at byte {n} inside the header of marker 0xff{marker:02x} (truncated)"
        end = i + 2 + int.from_bytes(data[i + 2:i + 4], "big")
        if end > n:
            return f"segment 0xff{marker:02x} at byte {i} needs {end} bytes, the file has {n} (truncated)"
        i = end
        if marker != 0xDA:  # not start-of-scan: the next marker follows the segment directly
            continue
        while True:  # entropy-coded data: skip FF 00 (stuffing) and FF D0-D7 (restarts)
            i = data.find(b"\xff", i)
            if i < 0 or i + 1 >= n:
                return f"its scan data stops at byte {n} before the end-of-image marker (truncated)"
            nxt = data[i + 1]
            if nxt == 0x00 or 0xD0 <= nxt <= 0xD7 or nxt == 0xFF:
                i += 1 if nxt == 0xFF else 2
                continue
            break


def _png_problem(data: bytes) -> Optional[str]:
    """Why the PNG bytes ``data`` are incomplete (None when every chunk fits and IEND is reached).

    Walks the chunks after the signature: each ``length, type, data, CRC`` must fit in the file,
    the first chunk must be IHDR, an IDAT must come before IEND. (Chunk CRCs are left to the
    decoder, which rejects a bad one in the image data.)
    """
    n, i, seen_idat, first = len(data), 8, False, True
    while True:
        if i + 8 > n:
            return f"it ends at byte {n} before the IEND chunk (truncated)"
        length = int.from_bytes(data[i:i + 4], "big")
        kind = data[i + 4:i + 8]
        if first and kind != b"IHDR":
            return f"its first chunk is {kind!r}, not IHDR (corrupt)"
        first = False
        end = i + 12 + length
        if end > n:
            return f"chunk {kind.decode('latin1')!r} at byte {i} needs {end} bytes, the file has {n} (truncated)"
        if kind == b"IDAT":
            seen_idat = True
        elif kind == b"IEND":
            return None if seen_idat else "it has no image data (IDAT) before IEND (corrupt)"
        i = end


def _read_checked_image_bytes(path: Union[str, os.PathLike], what: str) -> bytes:
    """The bytes of image file ``path`` after the completeness checks of :func:`read_image_file`."""
    p = os.fspath(path)
    if not os.path.exists(p):
        raise MissingFileError(f"missing {what} file {p!r}")
    if not os.path.isfile(p):
        raise DataError(f"{what} {p!r} is not a file")
    try:
        with open(p, "rb") as f:
            data = f.read()
    except OSError as e:
        raise DataError(f"cannot read {what} file {p!r}: {e.strerror or e}") from e
    if not data:
        raise DataError(f"{what} file {p!r} is empty (0 bytes); re-extract or re-download it")
    problem = None
    if data.startswith(_JPEG_MAGIC):
        problem = _jpeg_problem(data)
        kind = "JPEG"
    elif data.startswith(_PNG_MAGIC):
        problem = _png_problem(data)
        kind = "PNG"
    if problem is not None:
        raise DataError(f"{what} file {p!r} is not a complete {kind} image: {problem}; "
                        "re-extract or re-download it")
    return data


def _decode(data: bytes, path: Union[str, os.PathLike], what: str, flags: int) -> np.ndarray:
    import cv2

    img = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    if img is None or img.size == 0:
        raise DataError(f"{what} file {os.fspath(path)!r} ({len(data)} bytes) cannot be decoded as an image "
                        "(corrupt or not an image format OpenCV reads)")
    return img


def read_image_file(path: Union[str, os.PathLike], what: str = "image") -> np.ndarray:
    """Read an image file completely, as ``(H, W, 3)`` uint8 **RGB** (``[:, :, ::-1]`` for BGR).

    The pixels are exactly those of ``cv2.imread(path, cv2.IMREAD_COLOR)`` in RGB order (EXIF
    orientation applied, grey / palette / alpha images converted to 3 channels, 16-bit scaled to
    8-bit), but a file that ``cv2.imread`` would silently return partly grey is refused: a JPEG
    must reach its end-of-image marker through well-formed segments and scan data, a PNG must
    have every chunk complete up to IEND (see ``_jpeg_problem`` / ``_png_problem``). Other
    formats are only required to decode. The process-wide ``PIL.ImageFile.LOAD_TRUNCATED_IMAGES``
    setting plays no part.

    Args:
        path: the image file.
        what: what the file is, for messages (e.g. ``"DexYCB colour image"``).

    Raises:
        MissingFileError: ``path`` does not exist.
        DataError: naming the file: not a regular file, unreadable, empty, a truncated or
            malformed JPEG / PNG, or not decodable.
    """
    import cv2

    bgr = _decode(_read_checked_image_bytes(path, what), path, what, cv2.IMREAD_COLOR)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)  # a pure channel swap, faster than a flipped copy


def read_mask_file(path: Union[str, os.PathLike], what: str = "mask") -> np.ndarray:
    """Read a single-channel (mask / label / grey) image file completely, as ``(H, W)`` uint8.

    The pixels are those of ``cv2.imread(path, cv2.IMREAD_GRAYSCALE)`` (a colour file is converted
    to grey, 16-bit scaled to 8-bit); the completeness checks and errors are those of
    :func:`read_image_file`.
    """
    import cv2

    return _decode(_read_checked_image_bytes(path, what), path, what, cv2.IMREAD_GRAYSCALE)


def crop_and_resize(image: np.ndarray, box: Sequence[float], size: int, nearest: bool = False) -> np.ndarray:
    """Cut ``box`` out of ``image`` and resize it to ``size x size`` (zeros outside the image).

    Args:
        image: ``(H, W)`` or ``(H, W, C)`` array (uint8 or float).
        box: ``(x0, y0, w, h)`` in continuous coordinates (image spans ``[0, W] x [0, H]``), as
            returned by :func:`hogan.render.camera.square_box`.
        size: output side in pixels.
        nearest: nearest-neighbour interpolation (for masks and label maps) instead of bilinear.

    Returns:
        The crop, same dtype and channel count. It is consistent with
        :func:`hogan.render.camera.crop_intrinsics` for the same ``box`` and ``size``: a point
        that projects to pixel ``u`` of ``image`` with ``K`` projects to the crop pixel where
        ``image[u]`` landed with ``crop_intrinsics(K, box, size)``.
    """
    import cv2

    from hogan.render.camera import crop_affine

    if int(size) <= 0:
        raise ValueError(f"size must be positive, got {size}")
    A = crop_affine(box, int(size))
    flags = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
    return cv2.warpAffine(image, A, (int(size), int(size)), flags=flags,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0)


class FrameDataset(torch.utils.data.Dataset, abc.ABC):
    """Base class for frame datasets: the frame list and the index the pair machinery needs.

    Subclasses fill ``self._frames`` (a list of ``(seq, frame)`` string pairs, one per dataset
    index) and implement ``__getitem__(i) -> sample``. They set ``has_hand_pose`` to ``False``
    when their samples carry no hand parameters. ``skipped`` maps a reason to the number of
    listed frames left out for it; :meth:`_report_skips` logs it once.
    """

    #: Name used in log lines and error messages (subclasses override).
    name = "dataset"
    #: Whether samples carry real hand parameters (pair generation requires it by default).
    has_hand_pose = True

    def __init__(self) -> None:
        self._frames: list = []
        self.skipped: Dict[str, int] = {}
        self._lookup: Dict[tuple, int] = {}

    def __len__(self) -> int:
        return len(self._frames)

    def _finalise_index(self) -> None:
        self._lookup = {fid: i for i, fid in enumerate(self._frames)}
        if len(self._lookup) != len(self._frames):
            raise ValueError(f"{self.name}: duplicate (seq, frame) ids in the frame list")

    def _report_skips(self, total_listed: int) -> None:
        import logging

        log = logging.getLogger("hogan.data")
        parts = ", ".join(f"{k}: {v}" for k, v in sorted(self.skipped.items()) if v)
        if parts:
            log.warning("%s: kept %d of %d listed frames; skipped %s", self.name, len(self._frames), total_listed, parts)
        else:
            log.info("%s: kept all %d listed frames", self.name, len(self._frames))

    def frame_ids(self) -> list:
        """``[(seq, frame), ...]``, one per dataset index, in index order."""
        return list(self._frames)

    def index_of(self, seq: str, frame: str) -> int:
        """The dataset index of frame ``frame`` of sequence ``seq`` (KeyError naming it if absent)."""
        try:
            return self._lookup[(seq, frame)]
        except KeyError:
            raise KeyError(f"{self.name}: no frame {seq!r}/{frame!r} in this dataset (split, filters or skips?)") from None

    def sequence_index(self) -> Dict[str, list]:
        """``{seq: [dataset indices in frame order]}`` for every sequence, sequences sorted."""
        groups: Dict[str, list] = {}
        for i, (seq, _) in enumerate(self._frames):
            groups.setdefault(seq, []).append(i)
        return {k: groups[k] for k in sorted(groups)}

    @abc.abstractmethod
    def __getitem__(self, index: int) -> Dict[str, Any]:
        """The sample (see the module docstring) at dataset index ``index``."""

    def _check_index(self, index: int) -> int:
        if not isinstance(index, (int, np.integer)) or isinstance(index, bool):
            raise TypeError(f"{self.name}: index must be an int, got {type(index).__name__}")
        n = len(self._frames)
        i = int(index)
        if i < -n or i >= n:
            raise IndexError(f"{self.name}: index {index} out of range for {n} frames")
        return i % n
