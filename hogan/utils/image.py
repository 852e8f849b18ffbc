"""Image conversion and PNG encoding shared by every writer (evaluation, training grids, tools, assets).

Conventions: tensors are ``(C, H, W)`` (C = 1 or 3) floats in a stated value range, arrays are
``(H, W)`` / ``(H, W, 3)`` uint8. Quantisation is ``floor(v * 255 + 0.5)`` after clamping to the
range (round half up), the same everywhere so that a written PNG reads back to the nearest level.
"""
from __future__ import annotations

import io
from typing import Tuple, Union

import numpy as np
import torch

from hogan.utils.io import atomic_write_bytes

__all__ = ["VALUE_RANGES", "to_uint8", "encode_png", "write_png"]

#: The two float ranges images are kept in: the networks' ``[-1, 1]`` and the metrics' ``[0, 1]``.
VALUE_RANGES = ((-1.0, 1.0), (0.0, 1.0))


def to_uint8(image: Union[torch.Tensor, np.ndarray], value_range: Tuple[float, float] = (-1.0, 1.0)) -> np.ndarray:
    """A float image as uint8.

    Args:
        image: a ``(C, H, W)`` tensor (C = 1 or 3) or an ``(H, W)`` / ``(H, W, 3)`` float array,
            with values in ``value_range`` (clamped to it).
        value_range: ``(-1, 1)`` or ``(0, 1)``.

    Returns:
        ``(H, W, 3)`` or, for one channel, ``(H, W)`` uint8.
    """
    value_range = tuple(float(v) for v in value_range)
    if value_range not in VALUE_RANGES:
        raise ValueError(f"value_range must be one of {VALUE_RANGES}, got {value_range}")
    if isinstance(image, torch.Tensor):
        if image.dim() != 3 or image.shape[0] not in (1, 3):
            raise ValueError(f"image tensor must be (C, H, W) with C = 1 or 3, got {tuple(image.shape)}")
        arr = image.detach().float().cpu().permute(1, 2, 0).numpy()
    else:
        arr = np.asarray(image, dtype=np.float64 if np.asarray(image).dtype == np.float64 else np.float32)
        if arr.ndim not in (2, 3) or (arr.ndim == 3 and arr.shape[2] not in (1, 3)):
            raise ValueError(f"image array must be (H, W) or (H, W, 1|3), got {arr.shape}")
    low, high = value_range
    if low == -1.0:
        out = (np.clip(arr, -1, 1) + 1) * 127.5 + 0.5
    else:
        out = np.clip(arr, 0, 1) * 255 + 0.5
    out = out.astype(np.uint8)
    if out.ndim == 3 and out.shape[2] == 1:
        out = out[:, :, 0]
    return out


def encode_png(image: Union[torch.Tensor, np.ndarray], value_range: Tuple[float, float] = (-1.0, 1.0),
               optimize: bool = False) -> bytes:
    """PNG bytes of an image (no metadata chunks).

    Args:
        image: uint8 ``(H, W)`` / ``(H, W, 3)`` array (written as is), or a float tensor / array
            converted by :func:`to_uint8` with ``value_range``.
        optimize: let PIL search for the smallest encoding (slower; used for committed assets).
    """
    from PIL import Image

    arr = image if isinstance(image, np.ndarray) and image.dtype == np.uint8 else to_uint8(image, value_range)
    if arr.ndim not in (2, 3) or (arr.ndim == 3 and arr.shape[2] != 3):
        raise ValueError(f"uint8 image must be (H, W) or (H, W, 3), got {arr.shape}")
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(arr)).save(buf, format="PNG", optimize=optimize)
    return buf.getvalue()


def write_png(path: str, image: Union[torch.Tensor, np.ndarray], value_range: Tuple[float, float] = (-1.0, 1.0),
              optimize: bool = False) -> None:
    """Write :func:`encode_png` of ``image`` to ``path`` atomically (temp file, then ``os.replace``)."""
    atomic_write_bytes(path, encode_png(image, value_range, optimize))

