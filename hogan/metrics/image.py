"""Weight-free per-image metrics: PSNR, SSIM, L1, and their masked variants.

All functions take images ``(B, 3, H, W)`` float in ``[0, 1]`` and an optional mask ``(B, 1, H, W)``
with values in ``{0, 1}`` (float or bool), and return one value per image, ``(B,)`` float64.
Computation runs in float64 on the inputs' device whatever the input dtype, so results do not depend
on whether a batch was evaluated in half or single precision.

An image whose mask is empty has no defined masked value: it gets NaN, which callers averaging
over a data set skip (see :mod:`hogan.metrics.suite`).
"""
from __future__ import annotations

from typing import Optional, Tuple

import torch
import torch.nn.functional as F

from hogan.utils.checks import check_binary, check_tensor

__all__ = [
    "SSIM_WINDOW", "SSIM_SIGMA", "SSIM_K1", "SSIM_K2",
    "check_images", "psnr", "ssim", "ssim_map", "l1", "gaussian_window_1d",
]

SSIM_WINDOW = 11
SSIM_SIGMA = 1.5
SSIM_K1 = 0.01
SSIM_K2 = 0.03


def check_images(
    pred: torch.Tensor,
    target: torch.Tensor,
    mask: Optional[torch.Tensor] = None,
    value_range: Tuple[float, float] = (0.0, 1.0),
) -> None:
    """Check a prediction/target pair ``(B, 3, H, W)`` float in ``value_range`` and an optional mask.

    Args:
        pred, target: ``(B, 3, H, W)`` floating tensors of the same shape, finite, in ``value_range``.
        mask: ``(B, 1, H, W)`` float or bool with values in ``{0, 1}``, or ``None``.
        value_range: inclusive ``(low, high)`` bounds the image values must lie in.

    Raises:
        TypeError / ValueError naming the argument and what is wrong with it.
    """
    dims = check_tensor(pred, "pred", ("B", 3, "H", "W"), dtype="float")
    check_tensor(target, "target", ("B", 3, "H", "W"), dtype="float", dims=dims)
    lo, hi = value_range
    for name, x in (("pred", pred), ("target", target)):
        if not torch.isfinite(x).all():
            raise ValueError(f"{name} contains NaN or inf values")
        x_min, x_max = float(x.min()), float(x.max())
        if x_min < lo or x_max > hi:
            raise ValueError(
                f"{name} must have values in [{lo:g}, {hi:g}], got range [{x_min:.6g}, {x_max:.6g}]"
                + (" (convert from [-1, 1] with (x + 1) / 2)" if (lo, hi) == (0.0, 1.0) and x_min < 0 else "")
            )
    if mask is not None:
        check_tensor(mask, "mask", ("B", 1, "H", "W"), dtype=(torch.bool, torch.float16, torch.bfloat16,
                                                               torch.float32, torch.float64), dims=dims)
        check_binary(mask, "mask")


def _masked_mean(values: torch.Tensor, mask: Optional[torch.Tensor]) -> torch.Tensor:
    """Mean of ``values`` ``(B, C, H, W)`` per image over all channels, restricted to ``mask`` pixels.

    ``mask`` is ``(B, 1, H, W)`` (any 0/1 dtype) and broadcasts over channels; an image with an empty
    mask gets NaN.
    """
    if mask is None:
        return values.flatten(1).mean(dim=1)
    m = mask.to(values.dtype).expand_as(values)
    count = m.flatten(1).sum(dim=1)
    total = (values * m).flatten(1).sum(dim=1)
    return torch.where(count > 0, total / count.clamp_min(1), torch.full_like(total, float("nan")))


def psnr(pred: torch.Tensor, target: torch.Tensor, mask: Optional[torch.Tensor] = None,
         data_range: float = 1.0) -> torch.Tensor:
    """Peak signal-to-noise ratio per image, in dB: ``10 log10(data_range^2 / MSE)``.

    Args:
        pred, target: ``(B, 3, H, W)`` float in ``[0, 1]``.
        mask: optional ``(B, 1, H, W)`` in ``{0, 1}``; the MSE is then the mean squared error over
            the mask pixels (all three channels), i.e. masked PSNR is the PSNR of that MSE.
        data_range: peak value of the signal (1 for images in ``[0, 1]``).

    Returns:
        ``(B,)`` float64; ``inf`` for identical images, NaN for an empty mask.
    """
    check_images(pred, target, mask)
    mse = _masked_mean((pred.double() - target.double()) ** 2, mask)
    return 10.0 * torch.log10(data_range ** 2 / mse)


def l1(pred: torch.Tensor, target: torch.Tensor, mask: Optional[torch.Tensor] = None) -> torch.Tensor:
    """Mean absolute error per image.

    Args:
        pred, target: ``(B, 3, H, W)`` float in ``[0, 1]``.
        mask: optional ``(B, 1, H, W)`` in ``{0, 1}``; the mean then runs over mask pixels only.

    Returns:
        ``(B,)`` float64 in ``[0, 1]``; NaN for an empty mask.
    """
    check_images(pred, target, mask)
    return _masked_mean((pred.double() - target.double()).abs(), mask)


def gaussian_window_1d(size: int = SSIM_WINDOW, sigma: float = SSIM_SIGMA,
                       dtype: torch.dtype = torch.float64, device=None) -> torch.Tensor:
    """Normalised 1-D Gaussian ``(size,)``, centred on index ``(size - 1) / 2``, summing to 1."""
    k = torch.arange(size, dtype=dtype, device=device) - (size - 1) / 2.0
    g = torch.exp(-(k ** 2) / (2.0 * sigma ** 2))
    return g / g.sum()


def _filter_valid(x: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
    """Separable Gaussian filter per channel without padding: ``(B, C, H, W) -> (B, C, H-k+1, W-k+1)``."""
    c = x.shape[1]
    k = g.numel()
    x = F.conv2d(x, g.view(1, 1, k, 1).expand(c, 1, k, 1), groups=c)
    return F.conv2d(x, g.view(1, 1, 1, k).expand(c, 1, 1, k), groups=c)


def ssim_map(pred: torch.Tensor, target: torch.Tensor, data_range: float = 1.0) -> torch.Tensor:
    """The SSIM map of Wang et al. (2004), per channel, 'valid' windows only.

    Local statistics use an 11x11 Gaussian window (sigma 1.5), with ``C1 = (0.01 L)^2`` and
    ``C2 = (0.03 L)^2``, ``L = data_range``:
    ``((2 mu_x mu_y + C1)(2 sigma_xy + C2)) / ((mu_x^2 + mu_y^2 + C1)(sigma_x^2 + sigma_y^2 + C2))``.
    Windows never leave the image (no padding, as in Wang et al.'s reference code), so entry
    ``[i, j]`` belongs to the window centred on pixel ``(i + 5, j + 5)``.

    Args:
        pred, target: ``(B, C, H, W)`` float, ``H, W >= 11`` (range not checked here).
        data_range: dynamic range ``L`` of the pixel values.

    Returns:
        ``(B, C, H - 10, W - 10)`` float64.
    """
    h, w = pred.shape[-2:]
    if h < SSIM_WINDOW or w < SSIM_WINDOW:
        raise ValueError(f"SSIM needs images of at least {SSIM_WINDOW}x{SSIM_WINDOW} pixels, got {h}x{w}")
    x = pred.double()
    y = target.double()
    g = gaussian_window_1d(device=x.device)
    mu_x = _filter_valid(x, g)
    mu_y = _filter_valid(y, g)
    # Variances from E[x^2] - E[x]^2; float64 keeps the cancellation error far below the constants.
    var_x = _filter_valid(x * x, g) - mu_x ** 2
    var_y = _filter_valid(y * y, g) - mu_y ** 2
    cov = _filter_valid(x * y, g) - mu_x * mu_y
    c1 = (SSIM_K1 * data_range) ** 2
    c2 = (SSIM_K2 * data_range) ** 2
    num = (2 * mu_x * mu_y + c1) * (2 * cov + c2)
    den = (mu_x ** 2 + mu_y ** 2 + c1) * (var_x + var_y + c2)
    return num / den


def ssim(pred: torch.Tensor, target: torch.Tensor, mask: Optional[torch.Tensor] = None) -> torch.Tensor:
    """Structural similarity per image: the mean of :func:`ssim_map` over channels and positions.

    Args:
        pred, target: ``(B, 3, H, W)`` float in ``[0, 1]``, ``H, W >= 11``.
        mask: optional ``(B, 1, H, W)`` in ``{0, 1}``. The masked SSIM is the mean of the SSIM map
            over the map positions whose window centre pixel lies in the mask (the mask cropped by
            5 pixels on each side to match the 'valid' map); windows may reach outside the mask.
            Mask pixels within 5 pixels of the image border have no window and do not count.

    Returns:
        ``(B,)`` float64, 1 for identical images; NaN when no window centre lies in the mask.
    """
    check_images(pred, target, mask)
    smap = ssim_map(pred, target, data_range=1.0)
    if mask is None:
        return _masked_mean(smap, None)
    r = (SSIM_WINDOW - 1) // 2
    return _masked_mean(smap, mask[:, :, r:-r, r:-r])

