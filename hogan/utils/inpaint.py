"""Classical (no-learning) hole filling of image batches: OpenCV's TELEA inpainting.

:func:`telea_fill` is the one wrapper around ``cv2.inpaint(..., cv2.INPAINT_TELEA)`` (Telea 2004,
fast marching) used by the geometry pipeline (the background hole, the hand's unseen atlas
texels) and by the ``classical`` baseline of ``test.py``.
"""
from __future__ import annotations

import numpy as np
import torch

from hogan.utils.checks import check_tensor

__all__ = ["telea_fill"]


def telea_fill(image: torch.Tensor, known: torch.Tensor, radius: float = 5.0,
               value_range=(-1.0, 1.0)) -> torch.Tensor:
    """Fill the unknown pixels of each image from its known pixels only (TELEA, per sample).

    OpenCV inpaints 3-channel images in 8 bit, so the image is mapped from ``value_range`` to
    ``[0, 255]``, inpainted, and mapped back; the *known* pixels of the result are the input's
    exactly (never quantised), the filled ones carry the 8-bit quantisation (<= 0.5 / 255 of the
    range). Pixels of the image under the unknown mask are never read.

    Args:
        image: ``(B, C, H, W)`` float in ``value_range``, C = 1 or 3.
        known: ``(B, 1, H, W)`` float or bool, 1 / True where the pixel is known (the source).
        radius: TELEA neighbourhood radius in pixels (> 0).
        value_range: the ``(low, high)`` range of ``image``.

    Returns:
        ``(B, C, H, W)``, same dtype and device as ``image``: ``image`` where known, the fill
        elsewhere. A sample with no known pixel is returned unchanged (nothing to fill from).
    """
    dims = check_tensor(image, "image", ("B", "C", "H", "W"), "float")
    check_tensor(known, "known", ("B", 1, "H", "W"), None, dims)
    if dims["C"] not in (1, 3):
        raise ValueError(f"telea_fill needs 1 or 3 channels, got {dims['C']}")
    if not radius > 0:
        raise ValueError(f"radius must be > 0, got {radius}")
    import cv2

    lo, hi = float(value_range[0]), float(value_range[1])
    known_b = known > 0.5
    img = image.detach().float().cpu()
    u8 = ((img - lo) / (hi - lo) * 255.0 + 0.5).clamp(0, 255).to(torch.uint8).permute(0, 2, 3, 1).numpy()
    holes = (~known_b[:, 0]).cpu().numpy().astype(np.uint8)
    out = img.clone()
    for b in range(img.shape[0]):
        if not holes[b].any() or holes[b].all():
            continue
        src = np.ascontiguousarray(u8[b] if dims["C"] == 3 else u8[b, :, :, 0])
        filled = cv2.inpaint(src, holes[b], float(radius), cv2.INPAINT_TELEA)
        filled = torch.from_numpy(filled.reshape(img.shape[2], img.shape[3], -1)).permute(2, 0, 1).float()
        out[b] = torch.where(known_b[b].cpu(), img[b], filled / 255.0 * (hi - lo) + lo)
    return out.to(device=image.device, dtype=image.dtype)
