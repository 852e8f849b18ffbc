"""Feature samplers that move source-branch features onto the target grid along the pose flow.

The flow is the project's pixel flow (``hogan.render.warp``): ``flow`` at target pixel ``p`` says
the same surface point is at ``p + flow`` in the source. It may come at any resolution (the
full image, typically); each sampler resizes it to the feature grid with
:func:`~hogan.render.warp.resize_flow`, which rescales the displacement values, so a shift of
``d`` pixels at full resolution is ``d / 2**l`` pixels at level ``l``. (The official code feeds a
normalised, axis-transposed flow to a kernel that reads pixels; we do not.)

Variants (paper Table 4), registered in ``SAMPLERS``, the one list of sampler kinds (``SAMPLER_KINDS``
and the config checks read it):

- ``attention``: for each target location, a learned softmax over the ``k x k`` integer offsets
  around the flowed source location; output = sum of weights x bilinear source samples.
- ``bilinear``: plain bilinear warp of the source features.
- ``none``: no transfer.

Every sampler returns ``target + valid * transferred``, ``valid`` being ``flow_valid`` resized to
the feature grid (area average, so it is fractional at the border of the visible region).
"""
from __future__ import annotations

from typing import Callable, Dict, Optional, Type

import torch
import torch.nn as nn
import torch.nn.functional as F

from hogan.models.blocks import init_weights
from hogan.models.config import SamplerConfig
from hogan.render.warp import pixel_grid, resize_flow, sample_at, warp_by_flow
from hogan.utils.precision import widen

__all__ = ["SAMPLERS", "SAMPLER_KINDS", "register_sampler", "build_sampler", "resize_mask", "window_offsets",
           "sample_windows", "FeatureSampler", "NoSampler", "BilinearSampler", "AttentionSampler"]

SAMPLERS: Dict[str, Type["FeatureSampler"]] = {}


def register_sampler(name: str) -> Callable[[type], type]:
    """Class decorator adding a :class:`FeatureSampler` subclass to ``SAMPLERS`` under ``name``."""
    def deco(cls):
        if name in SAMPLERS:
            raise ValueError(f"sampler {name!r} already registered")
        SAMPLERS[name] = cls
        cls.kind = name
        return cls
    return deco


def build_sampler(config: SamplerConfig, channels: int) -> "FeatureSampler":
    """The sampler ``config.kind`` for features with ``channels`` channels."""
    if config.kind not in SAMPLERS:
        raise ValueError(f"unknown sampler {config.kind!r}; registered: {sorted(SAMPLERS)}")
    return SAMPLERS[config.kind].from_config(config, channels)


def resize_mask(mask: torch.Tensor, size) -> torch.Tensor:
    """Area-resize a ``(B, 1, H, W)`` mask in [0, 1] to ``size = (h, w)``; values stay in [0, 1]."""
    if tuple(mask.shape[-2:]) == tuple(size):
        return mask
    return F.interpolate(mask, size=tuple(size), mode="area")


def window_offsets(kernel_size: int, device=None, dtype=torch.float32) -> torch.Tensor:
    """The ``K = k*k`` integer offsets ``(dx, dy)`` of a window, ``(K, 2)``, row-major (dy outer).

    Index ``K // 2`` is the centre ``(0, 0)``; index ``(dy + r) * k + (dx + r)`` is ``(dx, dy)``
    with ``r = k // 2``.
    """
    r = kernel_size // 2
    d = torch.arange(-r, r + 1, device=device, dtype=dtype)
    dy, dx = torch.meshgrid(d, d, indexing="ij")
    return torch.stack([dx.reshape(-1), dy.reshape(-1)], 1)


def sample_windows(source: torch.Tensor, flow: torch.Tensor, kernel_size: int) -> torch.Tensor:
    """Bilinear samples of ``source`` at ``p + flow(p) + o`` for each window offset ``o``.

    Args:
        source: ``(B, C, h, w)`` float features.
        flow: ``(B, 2, h, w)`` pixel flow on the same grid.
        kernel_size: odd window size ``k``.

    Returns:
        ``(B, C, K, h, w)`` with ``K = k*k`` in :func:`window_offsets` order; zero outside ``source``.
    """
    b, c, h, w = source.shape
    if flow.shape != (b, 2, h, w):
        raise ValueError(f"flow must be (B, 2, h, w) = {(b, 2, h, w)} on the feature grid, got {tuple(flow.shape)}")
    base = pixel_grid(h, w, device=flow.device, dtype=flow.dtype)[None] + flow.permute(0, 2, 3, 1)
    offsets = window_offsets(kernel_size, device=flow.device, dtype=flow.dtype)
    xy = base[:, None] + offsets[None, :, None, None, :]  # (B, K, h, w, 2)
    # One grid_sample call for all offsets: stack the K sample grids along the height.
    samples = sample_at(source, xy.reshape(b, -1, w, 2))  # (B, C, K*h, w)
    return samples.view(b, c, kernel_size * kernel_size, h, w)


def _check_pair(source: torch.Tensor, target: torch.Tensor, flow: torch.Tensor, valid: torch.Tensor) -> None:
    if source.dim() != 4 or source.shape != target.shape:
        raise ValueError(f"source and target features must be equal (B, C, h, w) shapes, got "
                         f"{tuple(source.shape)} and {tuple(target.shape)}")
    b = source.shape[0]
    if flow.dim() != 4 or flow.shape[:2] != (b, 2):
        raise ValueError(f"flow must be (B={b}, 2, H, W), got {tuple(flow.shape)}")
    if valid.dim() != 4 or valid.shape[:2] != (b, 1):
        raise ValueError(f"valid must be (B={b}, 1, H, W), got {tuple(valid.shape)}")


class FeatureSampler(nn.Module):
    """Base class: ``forward(source, target, flow, valid) -> target + valid * transfer(source, ...)``.

    Args of ``forward``:
        source: ``(B, C, h, w)`` source-branch features.
        target: ``(B, C, h, w)`` target-branch features (same grid).
        flow: ``(B, 2, H, W)`` source<-target pixel flow on its own grid (any resolution).
        valid: ``(B, 1, H, W)`` in [0, 1], where the flow is meaningful.
    Returns ``(B, C, h, w)`` in ``target``'s dtype.
    """

    kind = "base"

    @classmethod
    def from_config(cls, config: SamplerConfig, channels: int) -> "FeatureSampler":
        return cls()

    def forward(self, source, target, flow, valid):
        _check_pair(source, target, flow, valid)
        size = target.shape[-2:]
        flow_s = resize_flow(flow, size)
        valid_s = resize_mask(valid, size).to(target.dtype)
        return target + valid_s * self.transfer(source, target, flow_s).to(target.dtype)

    def transfer(self, source: torch.Tensor, target: torch.Tensor, flow_s: torch.Tensor) -> torch.Tensor:
        """Source features moved to the target grid; ``flow_s`` is already on the feature grid."""
        raise NotImplementedError


@register_sampler("none")
class NoSampler(FeatureSampler):
    """No feature transfer: returns ``target`` unchanged (paper Table 4, "None")."""

    def forward(self, source, target, flow, valid):
        _check_pair(source, target, flow, valid)
        return target


@register_sampler("bilinear")
class BilinearSampler(FeatureSampler):
    """Plain bilinear flow warp of the source features (paper Table 4, "Bilinear"); no parameters."""

    def transfer(self, source, target, flow_s):
        # Sampled in at least float32 (``widen``): the sampling grid is built in the features' dtype.
        source = widen(source)
        return warp_by_flow(source, flow_s.to(source.dtype))


@register_sampler("attention")
class AttentionSampler(FeatureSampler):
    """Local attention over a ``k x k`` window around the flowed location (paper Table 4, "Attention").

    Logits come from a small network on the concatenation of the target's ``k x k`` neighbourhood
    and the ``K = k*k`` sampled source features (the GFLA layout): a ``k x k`` conv on the target
    plus a 1x1 conv on the stacked source window (together one linear map of the concatenation),
    LeakyReLU(0.2), and a 1x1 conv to ``K`` logits; softmax over ``K``. The output is the weighted
    *sum* of the samples (the official code divides it by ``K`` through an average pool; we keep
    the weights a convex combination so a one-hot weight reproduces the sample exactly).

    Args:
        channels: feature channels ``C``.
        kernel_size: odd window size ``k``.
        hidden: width of the logit network.
    """

    def __init__(self, channels: int, kernel_size: int = 5, hidden: int = 128):
        super().__init__()
        if kernel_size % 2 != 1 or kernel_size < 1:
            raise ValueError(f"kernel_size must be a positive odd int, got {kernel_size}")
        self.channels, self.kernel_size = channels, kernel_size
        k2 = kernel_size * kernel_size
        self.target_proj = nn.Conv2d(channels, hidden, kernel_size, padding=kernel_size // 2)
        self.source_proj = nn.Conv2d(channels * k2, hidden, 1, bias=False)
        self.act = nn.LeakyReLU(0.2)
        self.logits = nn.Conv2d(hidden, k2, 1)
        init_weights(self)

    @classmethod
    def from_config(cls, config: SamplerConfig, channels: int) -> "AttentionSampler":
        return cls(channels, config.kernel_size, config.hidden)

    def attention_weights(self, target: torch.Tensor, windows: torch.Tensor) -> torch.Tensor:
        """Softmax weights ``(B, K, h, w)`` (float32 or wider) from target features and ``(B, C, K, h, w)`` windows."""
        b, c, k2, h, w = windows.shape
        hidden = self.target_proj(target) + self.source_proj(windows.reshape(b, c * k2, h, w).to(target.dtype))
        logits = self.logits(self.act(hidden))
        # Softmax in at least float32: under fp16 autocast the K logits can overflow exp.
        return torch.softmax(widen(logits), dim=1)

    def forward(self, source, target, flow, valid, weights: Optional[torch.Tensor] = None):
        """As :class:`FeatureSampler`; ``weights`` ``(B, K, h, w)``, if given, replaces the learned
        softmax (non-negative, summing to 1 over ``K``): a hook to test or probe the sampling."""
        _check_pair(source, target, flow, valid)
        if source.shape[1] != self.channels:
            raise ValueError(f"AttentionSampler built for {self.channels} channels, got {source.shape[1]}")
        size = target.shape[-2:]
        flow_s = resize_flow(flow, size)
        valid_s = resize_mask(valid, size).to(target.dtype)
        # ``sample_at`` builds the sampling grid in the features' dtype; in bfloat16 (8-bit mantissa) a
        # position near pixel 128 is only known to about half a pixel, so sample in at least float32.
        sampled = widen(source)
        windows = sample_windows(sampled, flow_s.to(sampled.dtype), self.kernel_size)
        if weights is None:
            weights = self.attention_weights(target, windows)
        else:
            k2 = self.kernel_size ** 2
            if weights.shape != (target.shape[0], k2, *size):
                raise ValueError(f"weights must be (B, {k2}, h, w) = {(target.shape[0], k2, *size)}, "
                                 f"got {tuple(weights.shape)}")
        out = (weights.unsqueeze(1) * windows).sum(2)
        return target + valid_s * out.to(target.dtype)


#: The kinds registered above, in order: ``("none", "bilinear", "attention")``. The config checks
#: read ``SAMPLERS`` itself, so a kind registered later is accepted too.
SAMPLER_KINDS = tuple(SAMPLERS)
