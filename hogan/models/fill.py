"""Push-pull hole filling: a smooth, parameter-free first guess for the background hole.

The background stream (with ``BackgroundStreamConfig.keep_known``) keeps the known source pixels
and predicts the hole as a learned change of this fill, so an untrained or briefly trained
network already shows a smooth continuation of the surrounding background instead of noise.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from hogan.utils.checks import check_range, check_tensor, debug_checks_enabled

__all__ = ["push_pull_fill"]


def push_pull_fill(image: torch.Tensor, mask: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
    """Fill the pixels where ``mask`` is 0 from the known pixels around them (push-pull pyramid).

    *Push*: the known pixels and their mask are averaged (``area`` resampling) into ever coarser
    levels, ``ceil(h / 2) x ceil(w / 2)`` each, down to 1x1. *Pull*: from the coarsest level up,
    each level's colour is ``c_l = sum_l / w_l`` (the mean of the known pixels it covers) blended
    with the bilinearly upsampled (``align_corners=False``) coarser result by the coverage
    ``min(w_l, 1)``: ``out_l = w_l * c_l + (1 - w_l) * up(out_{l+1})``.

    Properties (tested): known pixels (``mask == 1``) are returned unchanged; every filled value
    is a convex combination of known values (so it stays in their range); a constant known image
    gives that constant everywhere; without any known pixel the result is 0.

    Args:
        image: ``(B, C, H, W)`` float, any range.
        mask: ``(B, 1, H, W)`` float in [0, 1], 1 = known. Fractional values weight the pixel. The
            range is checked only in debug mode (``hogan.utils.checks.debug_checks``).
    Returns:
        ``(B, C, H, W)``, same dtype and device as ``image``. Differentiable in ``image``.
    """
    dims = check_tensor(image, "image", ("B", "C", "H", "W"), "float")
    check_tensor(mask, "mask", ("B", 1, "H", "W"), "float", dims)
    if debug_checks_enabled():
        check_range(mask, "mask (1 = known pixel)", 0.0, 1.0)
    mask = mask.to(image.dtype)
    sums, weights = [image * mask], [mask]
    while sums[-1].shape[-2] > 1 or sums[-1].shape[-1] > 1:
        h, w = sums[-1].shape[-2:]
        size = ((h + 1) // 2, (w + 1) // 2)
        sums.append(F.interpolate(sums[-1], size=size, mode="area"))
        weights.append(F.interpolate(weights[-1], size=size, mode="area"))
    out = None
    for s, wgt in zip(reversed(sums), reversed(weights)):
        colour = s / wgt.clamp_min(eps)
        cover = wgt.clamp(0, 1)
        if out is None:
            out = colour * (wgt > 0)      # the 1x1 level: mean of everything known (0 if nothing)
        else:
            up = F.interpolate(out, size=s.shape[-2:], mode="bilinear", align_corners=False)
            out = cover * colour + (1 - cover) * up
    return out
