"""Region metrics: where in a generated target image the error sits.

A HOGAN sample turns a source image (hand and object seen from one view) into a target image (the
same hand-object pair in a new pose or view). Each target pixel falls in exactly one of five regions,
which differ in how much the source tells the generator about it:

``fg_visible``
    Target foreground (hand or object) whose surface point is also visible in the source. The
    generator only has to move known appearance.
``hand_unseen``
    Target hand pixels whose surface point is not visible in the source (self-occluded, occluded by
    the object, or out of view there). Appearance has to be hallucinated.
``object_unseen``
    The same for the object.
``hole``
    Target background that the source foreground covers: background the source hides and the target
    uncovers, so it has to be inpainted.
``known_bg``
    Target background that the source shows as background too: in a fixed-camera setting it is an
    exact copy of the source.

:func:`region_masks` builds the five disjoint masks, :class:`RegionMetrics` accumulates pooled PSNR
and L1 per region over a data set, and :func:`period2_energy` measures the period-2 (checkerboard)
spectral energy that transposed-convolution decoders tend to leave behind.
"""
from __future__ import annotations

import math
from typing import Dict, Mapping, Optional

import torch

from hogan.utils.checks import check_binary, check_tensor

__all__ = ["REGIONS", "PSNR_CAP_DB", "MSE_FLOOR", "RANGE_TOL", "region_masks", "RegionMetrics",
           "period2_energy"]

REGIONS = ("fg_visible", "hand_unseen", "object_unseen", "hole", "known_bg")
MSE_FLOOR = 1e-10
PSNR_CAP_DB = 100.0  # = 10 * log10(1 / MSE_FLOOR)
RANGE_TOL = 1e-4

_MASK_DTYPES = (torch.bool, torch.float16, torch.bfloat16, torch.float32, torch.float64)


def region_masks(
    mask_hand_tgt: torch.Tensor,
    mask_obj_tgt: torch.Tensor,
    mask_fg_src: torch.Tensor,
    tgt_visible: torch.Tensor,
) -> Dict[str, torch.Tensor]:
    """Split every target pixel into exactly one of :data:`REGIONS`.

    Args:
        mask_hand_tgt: ``(B, 1, H, W)`` float (or bool) in ``{0, 1}``: visible target hand pixels.
        mask_obj_tgt: ``(B, 1, H, W)`` float (or bool) in ``{0, 1}``: visible target object pixels;
            must be disjoint from ``mask_hand_tgt``.
        mask_fg_src: ``(B, 1, H, W)`` float (or bool) in ``{0, 1}``: source foreground (hand or
            object) pixels, on the same pixel grid as the target.
        tgt_visible: ``(B, 1, H, W)`` float (or bool) in ``{0, 1}``: target foreground pixels whose
            surface point is visible in the source image. Values on target background are ignored.

    Returns:
        Dict from each name in :data:`REGIONS` (in that order) to a ``(B, 1, H, W)`` mask with values
        in ``{0, 1}``, of the dtype of ``mask_hand_tgt`` if that is floating point, else float32.
        The masks are disjoint and their sum is 1 at every pixel:

        - ``fg_visible`` = (hand or object) and tgt_visible
        - ``hand_unseen`` = hand and not tgt_visible
        - ``object_unseen`` = object and not tgt_visible
        - ``hole`` = not (hand or object) and source foreground
        - ``known_bg`` = not (hand or object) and not source foreground

    Raises:
        TypeError / ValueError if an input is not a ``(B, 1, H, W)`` tensor of a float or bool dtype,
        the shapes differ, a value is not 0 or 1, or the hand and object masks overlap.
    """
    named = (("mask_hand_tgt", mask_hand_tgt), ("mask_obj_tgt", mask_obj_tgt),
             ("mask_fg_src", mask_fg_src), ("tgt_visible", tgt_visible))
    dims: dict = {}
    for name, x in named:
        check_tensor(x, name, ("B", 1, "H", "W"), dtype=_MASK_DTYPES, dims=dims)
    for name, x in named:  # always scanned: a soft mask would silently skew every region metric
        check_binary(x, name)
    hand, obj, src, vis = (x.bool() for _, x in named)
    overlap = hand & obj
    if bool(overlap.any()):
        raise ValueError(
            f"mask_hand_tgt and mask_obj_tgt must be disjoint, but {int(overlap.sum())} pixels are "
            "set in both (give occluded pixels to the front-most surface only)"
        )
    fg = hand | obj
    bools = {
        "fg_visible": fg & vis,
        "hand_unseen": hand & ~vis,
        "object_unseen": obj & ~vis,
        "hole": ~fg & src,
        "known_bg": ~fg & ~src,
    }
    dtype = mask_hand_tgt.dtype if mask_hand_tgt.is_floating_point() else torch.float32
    return {name: bools[name].to(dtype) for name in REGIONS}


class RegionMetrics:
    """Accumulate pooled PSNR and L1 per region over any number of batches.

    Pooling: for each region the squared error, the absolute error and the pixel count are summed
    (in float64) over all pixels of that region in all images passed to :meth:`update`; the metrics
    come from those sums. So PSNR is ``10 * log10(1 / MSE)`` of the pooled MSE, *not* the mean of
    per-image PSNRs: an image with many pixels in a region weighs more than one with few, and an
    image with no pixel in a region contributes nothing to it (instead of a NaN or an infinite PSNR).

    Cap: the pooled MSE is floored at :data:`MSE_FLOOR` (1e-10), so PSNR is at most
    :data:`PSNR_CAP_DB` (100 dB). An exact copy reads 100.0 and the result stays valid JSON.

    Example::

        rm = RegionMetrics()
        for batch in loader:
            masks = region_masks(batch.hand_tgt, batch.obj_tgt, batch.fg_src, batch.tgt_visible)
            rm.update((fake + 1) / 2, (real + 1) / 2, masks)
        print(rm.compute()["hand_unseen"]["psnr"])
    """

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget everything accumulated so far."""
        self._sse = torch.zeros(len(REGIONS), dtype=torch.float64)
        self._sae = torch.zeros(len(REGIONS), dtype=torch.float64)
        self._pixels = torch.zeros(len(REGIONS), dtype=torch.int64)
        self._total_pixels = 0
        self._images = 0

    @property
    def num_images(self) -> int:
        """Number of images accumulated since construction or the last :meth:`reset`."""
        return self._images

    def update(self, pred01: torch.Tensor, target01: torch.Tensor,
               masks: Mapping[str, torch.Tensor]) -> None:
        """Add one batch.

        Args:
            pred01: ``(B, 3, H, W)`` float, generated image with values in ``[0, 1]`` (values up to
                :data:`RANGE_TOL` = 1e-4 outside are accepted as rounding and used as they are).
            target01: ``(B, 3, H, W)`` float, ground-truth target image, same shape and range.
            masks: the dict returned by :func:`region_masks`: every name in :data:`REGIONS` mapped to
                a ``(B, 1, H, W)`` float (or bool) mask in ``{0, 1}``; together they must cover every
                pixel exactly once. Extra keys are ignored.

        Raises:
            TypeError / ValueError naming the argument if a shape, dtype or value range is wrong,
            a region is missing, or the masks do not partition the image.
        """
        dims = check_tensor(pred01, "pred01", ("B", 3, "H", "W"), dtype="float")
        check_tensor(target01, "target01", ("B", 3, "H", "W"), dtype="float", dims=dims)
        for name, x in (("pred01", pred01), ("target01", target01)):
            if not bool(torch.isfinite(x).all()):
                raise ValueError(f"{name} contains NaN or inf values")
            lo, hi = float(x.min()), float(x.max())
            if lo < -RANGE_TOL or hi > 1.0 + RANGE_TOL:
                hint = " (convert from [-1, 1] with (x + 1) / 2)" if lo < -RANGE_TOL else ""
                raise ValueError(
                    f"{name} must have values in [0, 1] (tolerance {RANGE_TOL:g}), got range "
                    f"[{lo:.6g}, {hi:.6g}]{hint}"
                )
        if not isinstance(masks, Mapping):
            raise TypeError(f"masks must be the dict returned by region_masks, got {type(masks).__name__}")
        missing = [r for r in REGIONS if r not in masks]
        if missing:
            raise ValueError(f"masks is missing regions {missing}; expected keys {list(REGIONS)}")
        for r in REGIONS:
            check_tensor(masks[r], f"masks[{r!r}]", ("B", 1, "H", "W"), dtype=_MASK_DTYPES, dims=dims)
            check_binary(masks[r], f"masks[{r!r}]")

        m = torch.cat([masks[r].to(device=pred01.device, dtype=torch.float64) for r in REGIONS], dim=1)
        cover = m.sum(dim=1)
        if not bool((cover == 1).all()):
            raise ValueError(
                f"masks must cover every pixel exactly once, but {int((cover != 1).sum())} pixels are "
                "in zero or several regions; build them with region_masks"
            )
        diff = pred01.to(torch.float64) - target01.to(device=pred01.device, dtype=torch.float64)
        sq = (diff * diff).sum(dim=1, keepdim=True)  # (B, 1, H, W), summed over channels
        ab = diff.abs().sum(dim=1, keepdim=True)
        stats = torch.stack([(m * sq).sum(dim=(0, 2, 3)), (m * ab).sum(dim=(0, 2, 3)),
                             m.sum(dim=(0, 2, 3))]).cpu()
        self._sse += stats[0]
        self._sae += stats[1]
        self._pixels += stats[2].round().to(torch.int64)
        b, _, h, w = pred01.shape
        self._total_pixels += b * h * w
        self._images += b

    def compute(self) -> Dict[str, Dict[str, Optional[float]]]:
        """Pooled metrics per region.

        Returns:
            Dict from each name in :data:`REGIONS` to ``{"psnr", "l1", "fraction", "pixels"}``:

            - ``psnr``: float dB, ``10 * log10(1 / max(MSE, 1e-10))`` in ``(-inf, 100]`` (at least
              0 for images in [0, 1]), with MSE the pooled mean squared error over all pixels and
              channels of the region; ``None`` if the region has no pixel.
            - ``l1``: float in ``[0, 1]``, pooled mean absolute error over pixels and channels;
              ``None`` if the region has no pixel.
            - ``fraction``: float in ``[0, 1]``, region pixels / all pixels seen (sums to 1).
            - ``pixels``: int, number of pixels (not pixels x channels) in the region.

        Raises:
            RuntimeError if :meth:`update` has not been called since construction / :meth:`reset`.
        """
        if self._total_pixels == 0:
            raise RuntimeError("RegionMetrics.compute() called before any update()")
        out: Dict[str, Dict[str, Optional[float]]] = {}
        for i, r in enumerate(REGIONS):
            n = int(self._pixels[i])
            if n == 0:
                psnr = l1 = None
            else:
                mse = max(float(self._sse[i]) / (3 * n), MSE_FLOOR)
                psnr = min(PSNR_CAP_DB, 10.0 * math.log10(1.0 / mse))
                l1 = float(self._sae[i]) / (3 * n)
            out[r] = {"psnr": psnr, "l1": l1, "fraction": n / self._total_pixels, "pixels": n}
        return out


def period2_energy(image: torch.Tensor) -> torch.Tensor:
    """Fraction of an image's spectral energy at period 2 (checkerboard / decoder artefacts).

    The image is made zero-mean per channel, transformed with ``torch.fft.fft2`` (in float64), and
    the power ``|F(u, v)|^2`` summed over channels. The result is the power in the Nyquist bins —
    row ``u == H / 2`` (only if ``H`` is even) and column ``v == W / 2`` (only if ``W`` is even),
    their crossing counted once — divided by the total power. For odd ``H`` and odd ``W`` there is
    no such bin and the result is 0.

    Reference values: a constant image gives 0 (0 / 0 is defined as 0; so is a mean-removed energy
    at float64 rounding level, below ``(64 eps)^2`` of the raw energy); a checkerboard
    ``(-1)^(i + j)`` gives 1, so do horizontal stripes ``(-1)^i`` and vertical stripes ``(-1)^j``
    (for even H, W); a smooth low-frequency image gives about 0.

    Args:
        image: ``(B, C, H, W)`` float, any value range; ``H`` and ``W`` need not be even.

    Returns:
        ``(B,)`` float64 in ``[0, 1]``, on the input's device.

    Raises:
        TypeError / ValueError if ``image`` is not a 4-D floating tensor or is not finite.
    """
    check_tensor(image, "image", (None, None, None, None), dtype="float")
    if not bool(torch.isfinite(image).all()):
        raise ValueError("image contains NaN or inf values")
    b, _, h, w = image.shape
    x = image.to(torch.float64)
    xc = x - x.mean(dim=(2, 3), keepdim=True)
    power = torch.fft.fft2(xc).abs().square().sum(dim=1)  # (B, H, W)
    nyq = torch.zeros(h, w, dtype=torch.bool, device=image.device)
    if h % 2 == 0:
        nyq[h // 2, :] = True
    if w % 2 == 0:
        nyq[:, w // 2] = True
    total = power.sum(dim=(1, 2))
    at_nyq = (power * nyq).sum(dim=(1, 2))
    # Parseval: total = H*W * sum(xc^2). Treat rounding-level residual energy as a constant image.
    eps = torch.finfo(torch.float64).eps
    floor = (64 * eps) ** 2 * (h * w) * x.square().sum(dim=(1, 2, 3))
    zero = total <= floor
    ratio = at_nyq / torch.where(zero, torch.ones_like(total), total)
    return torch.where(zero, torch.zeros_like(ratio), ratio).clamp(0.0, 1.0)
