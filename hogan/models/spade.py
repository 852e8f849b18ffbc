"""Spatially-adaptive normalization (SPADE, Park et al. 2019) and the norm used when it is off."""
from __future__ import annotations

from typing import Optional

import torch
import torch.nn as nn
import torch.nn.functional as F

__all__ = ["InstanceNorm2d", "SPADE", "AdaptiveNorm", "resize_condition"]


class InstanceNorm2d(nn.Module):
    """Instance normalisation (biased variance, eps 1e-5, no running statistics) via ``group_norm``.

    Numerically the same as ``nn.InstanceNorm2d(track_running_stats=False)`` (one group per
    channel normalises each sample's channel on its own), but several times faster on CPU, where
    ``instance_norm`` goes through a reshaped batch norm. ``weight`` / ``bias`` exist when
    ``affine``, initialised to 1 / 0.
    """

    def __init__(self, num_features: int, affine: bool = False, eps: float = 1e-5):
        super().__init__()
        self.num_features, self.affine, self.eps = num_features, affine, eps
        if affine:
            self.weight = nn.Parameter(torch.ones(num_features))
            self.bias = nn.Parameter(torch.zeros(num_features))
        else:
            self.register_parameter("weight", None)
            self.register_parameter("bias", None)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() != 4 or x.shape[1] != self.num_features:
            raise ValueError(f"InstanceNorm2d({self.num_features}) expects (B, {self.num_features}, H, W), "
                             f"got {tuple(x.shape)}")
        return F.group_norm(x, self.num_features, self.weight, self.bias, self.eps)

    def extra_repr(self) -> str:
        return f"{self.num_features}, affine={self.affine}, eps={self.eps}"


def resize_condition(cond: torch.Tensor, size) -> torch.Tensor:
    """Nearest-neighbour resize of a condition map to ``size = (h, w)``.

    Nearest keeps the face-constant topology codes intact; interpolation would invent codes of
    faces that do not exist at face boundaries.
    """
    if tuple(cond.shape[-2:]) == tuple(size):
        return cond
    return F.interpolate(cond, size=tuple(size), mode="nearest")


class SPADE(nn.Module):
    """``IN(x) * (1 + gamma(c)) + beta(c)`` with gamma, beta from a small conv net on the condition.

    Args:
        channels: channels ``C`` of the normalised features.
        cond_channels: channels of the condition map.
        hidden: width of the shared 3x3 conv on the condition.

    Forward:
        x: ``(B, C, h, w)`` float; cond: ``(B, cond_channels, H', W')`` float at any resolution
        (resized to ``h x w`` by nearest). Returns ``(B, C, h, w)``.
    """

    def __init__(self, channels: int, cond_channels: int, hidden: int = 128):
        super().__init__()
        self.norm = InstanceNorm2d(channels, affine=False)
        self.shared = nn.Sequential(nn.Conv2d(cond_channels, hidden, 3, padding=1), nn.ReLU(inplace=True))
        self.gamma = nn.Conv2d(hidden, channels, 3, padding=1)
        self.beta = nn.Conv2d(hidden, channels, 3, padding=1)
        self.cond_channels = cond_channels

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        if cond is None:
            raise ValueError("SPADE needs a condition map, got None")
        if cond.shape[1] != self.cond_channels or cond.shape[0] != x.shape[0]:
            raise ValueError(f"SPADE condition must be (B={x.shape[0]}, {self.cond_channels}, H, W), "
                             f"got {tuple(cond.shape)}")
        hidden = self.shared(resize_condition(cond, x.shape[-2:]).to(x.dtype))
        return self.norm(x) * (1 + self.gamma(hidden)) + self.beta(hidden)


class AdaptiveNorm(nn.Module):
    """SPADE when ``cond_channels > 0``, otherwise an affine InstanceNorm that ignores the condition.

    The uniform ``forward(x, cond)`` lets a block be built with or without topology; with
    ``cond_channels == 0`` the module holds no SPADE layer at all, so no topology can leak in.
    """

    def __init__(self, channels: int, cond_channels: int = 0, hidden: int = 128):
        super().__init__()
        self.uses_condition = cond_channels > 0
        if self.uses_condition:
            self.spade = SPADE(channels, cond_channels, hidden)
        else:
            self.norm = InstanceNorm2d(channels, affine=True)

    def forward(self, x: torch.Tensor, cond: Optional[torch.Tensor] = None) -> torch.Tensor:
        if self.uses_condition:
            return self.spade(x, cond)
        return self.norm(x)
