"""Convolutional building blocks shared by the streams (downsampling, residual and upsampling
blocks, and the :class:`UNet` built from them) and the weight init.

The blocks are internal to the generator and do not check their inputs: ``GeneratorInputs`` (shapes,
dtypes; values in debug mode) and ``Generator.forward`` (what depends on the config) did.
"""
from __future__ import annotations

from typing import List, Optional, Sequence, Tuple

import torch
import torch.nn as nn

from hogan.models.config import UPSAMPLE_KINDS, UNetConfig
from hogan.models.spade import AdaptiveNorm, InstanceNorm2d

__all__ = ["init_weights", "count_parameters", "ResidualBlock", "DownBlock", "UpBlock", "UNet"]


def init_weights(module: nn.Module, std: float = 0.02) -> nn.Module:
    """N(0, std) on every Conv / ConvTranspose weight, zero bias (norm layers keep their defaults)."""
    for m in module.modules():
        if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d)):
            nn.init.normal_(m.weight, 0.0, std)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
    return module


def count_parameters(module: nn.Module, trainable_only: bool = False) -> int:
    """Number of parameters of ``module`` (shared parameters counted once)."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad or not trainable_only)


class ResidualBlock(nn.Module):
    """Pre-norm residual block at constant width: ``x + conv(relu(norm(conv(relu(norm(x))))))``.

    With ``cond_channels > 0`` the two norms are SPADE (the official ``SPADEResidualBlock``:
    norm -> ReLU -> conv, twice); without, affine InstanceNorm. Forward ``(x, cond)`` with ``x``
    ``(B, C, h, w)``; ``cond`` is ignored when there is no SPADE.
    """

    def __init__(self, channels: int, cond_channels: int = 0, hidden: int = 128):
        super().__init__()
        self.norm1 = AdaptiveNorm(channels, cond_channels, hidden)
        self.conv1 = nn.Conv2d(channels, channels, 3, padding=1)
        self.norm2 = AdaptiveNorm(channels, cond_channels, hidden)
        self.conv2 = nn.Conv2d(channels, channels, 3, padding=1)
        self.act = nn.ReLU()

    def forward(self, x: torch.Tensor, cond: Optional[torch.Tensor] = None) -> torch.Tensor:
        h = self.conv1(self.act(self.norm1(x, cond)))
        h = self.conv2(self.act(self.norm2(h, cond)))
        return x + h


class DownBlock(nn.Module):
    """conv3x3 stride 2 (no bias: the norm removes it) -> SPADE or affine IN -> ReLU; halves h, w."""

    def __init__(self, in_channels: int, out_channels: int, cond_channels: int = 0, hidden: int = 128):
        super().__init__()
        self.conv = nn.Conv2d(in_channels, out_channels, 3, stride=2, padding=1, bias=False)
        self.norm = AdaptiveNorm(out_channels, cond_channels, hidden)
        self.act = nn.ReLU()

    def forward(self, x: torch.Tensor, cond: Optional[torch.Tensor] = None) -> torch.Tensor:
        return self.act(self.norm(self.conv(x), cond))


class UpBlock(nn.Module):
    """Upsample x2 -> IN -> ReLU, then (U-Net) concat with the skip and conv3x3 -> IN -> ReLU.

    ``upsample="transpose"``: ConvTranspose3x3 stride 2 (official); ``"resize"``: bilinear x2
    (``align_corners=False``) then conv3x3, which spreads every input pixel evenly and so has no
    period-2 (checkerboard) pattern.
    """

    def __init__(self, in_channels: int, out_channels: int, skip_channels: int = 0, upsample: str = "transpose"):
        super().__init__()
        if upsample == "transpose":
            conv = [nn.ConvTranspose2d(in_channels, out_channels, 3, stride=2, padding=1, output_padding=1, bias=False)]
        elif upsample == "resize":
            conv = [nn.Upsample(scale_factor=2, mode="bilinear", align_corners=False),
                    nn.Conv2d(in_channels, out_channels, 3, padding=1, bias=False)]
        else:
            raise ValueError(f"upsample must be one of {UPSAMPLE_KINDS}, got {upsample!r}")
        self.up = nn.Sequential(*conv, InstanceNorm2d(out_channels, affine=True), nn.ReLU())
        self.skip_channels = skip_channels
        if skip_channels:
            self.merge = nn.Sequential(
                nn.Conv2d(out_channels + skip_channels, out_channels, 3, padding=1, bias=False),
                InstanceNorm2d(out_channels, affine=True), nn.ReLU())

    def forward(self, x: torch.Tensor, skip: Optional[torch.Tensor] = None) -> torch.Tensor:
        x = self.up(x)
        if self.skip_channels:
            x = self.merge(torch.cat([x, skip], 1))
        return x


class UNet(nn.Module):
    """Encoder (stem + ``n_down`` downsamplings) / residual bottleneck / decoder, per :class:`UNetConfig`
    (``n_down``, ``n_res`` and the widths are ``config.widths``'s).

    The encoder is exposed stage by stage so that the hand stream can run two of them in lock-step
    and edit the target's features between stages: stage ``i < n_down`` is the ``i``-th
    downsampling (output at level ``i + 1``), stage ``n_down + j`` the ``j``-th residual block.

    Forward:
        x: ``(B, in_channels, H, W)`` float, H and W multiples of ``2**n_down`` (not checked);
        cond: ``(B, cond_channels, H', W')`` or None when ``cond_channels == 0``.
        Returns ``(image, features)``: ``(B, out_channels, H, W)`` in [-1, 1] (tanh) and the last
        decoder features ``(B, base_channels, H, W)``.
    """

    def __init__(self, config: UNetConfig):
        super().__init__()
        self.config = c = config
        w = c.widths
        cc, hid = c.cond_channels, c.spade_hidden
        k = w.edge_kernel
        self.stem = nn.Sequential(nn.Conv2d(c.in_channels, w.base_channels, k, padding=k // 2, bias=False),
                                  InstanceNorm2d(w.base_channels, affine=True), nn.ReLU())
        self.downs = nn.ModuleList(
            DownBlock(w.channels(l), w.channels(l + 1), cc, hid) for l in range(w.n_down))
        width = w.channels(w.n_down)
        self.res = nn.ModuleList(
            ResidualBlock(width, cc if j < c.n_spade_res else 0, hid) for j in range(w.n_res))
        self.ups = nn.ModuleList(
            UpBlock(w.channels(l + 1), w.channels(l), w.channels(l) if c.skips else 0, w.upsample)
            for l in reversed(range(w.n_down)))
        self.head = nn.Sequential(nn.Conv2d(w.base_channels, c.out_channels, k, padding=k // 2), nn.Tanh())
        init_weights(self)
        if c.residual:
            # Identity at initialisation: the network starts from its base image and learns the change.
            nn.init.zeros_(self.head[0].weight)

    @property
    def num_stages(self) -> int:
        """Encoder stages after the stem: ``n_down`` downsamplings then ``n_res`` residual blocks."""
        return self.config.widths.n_down + self.config.widths.n_res

    def stage_channels(self, i: int) -> int:
        """Channels of the output of encoder stage ``i``."""
        return self.config.widths.channels(self.stage_level(i))

    def stage_level(self, i: int) -> int:
        """Resolution level (downsampling exponent) of the output of encoder stage ``i``."""
        return min(i + 1, self.config.widths.n_down)

    def encode_stem(self, x: torch.Tensor) -> torch.Tensor:
        return self.stem(x)

    def encode_stage(self, i: int, x: torch.Tensor, cond: Optional[torch.Tensor]) -> torch.Tensor:
        n_down = self.config.widths.n_down
        if i < n_down:
            return self.downs[i](x, cond)
        return self.res[i - n_down](x, cond)

    def decode(self, bottleneck: torch.Tensor, skips: Sequence[torch.Tensor]) -> torch.Tensor:
        """Decoder from the bottleneck; ``skips[l]`` is the encoder output at level ``l < n_down``."""
        x = bottleneck
        for k, up in enumerate(self.ups):
            level = self.config.widths.n_down - 1 - k
            x = up(x, skips[level] if self.config.skips else None)
        return x

    def to_image(self, features: torch.Tensor, base: Optional[torch.Tensor] = None) -> torch.Tensor:
        """The output image from the last decoder features ``(B, base_channels, H, W)``.

        Plain: ``tanh(conv(features))``. With ``config.residual`` the conv predicts a change of
        ``base`` (``(B, out_channels, H, W)`` in [-1, 1]) in tanh space:
        ``tanh(atanh(clamp(base, -1 + 1e-3, 1 - 1e-3)) + conv(features))``, so a zero conv
        returns ``base`` (to 1e-3) and the result stays in (-1, 1).
        """
        if not self.config.residual:
            return self.head(features)
        if base is None:
            raise ValueError("this UNet is residual (config.residual=True): to_image needs the base image")
        if base.shape[1] != self.config.out_channels or base.shape[-2:] != features.shape[-2:]:
            raise ValueError(f"residual base must be (B, {self.config.out_channels}, "
                             f"{features.shape[-2]}, {features.shape[-1]}), got {tuple(base.shape)}")
        eps = 1e-3
        return torch.tanh(torch.atanh(base.clamp(-1 + eps, 1 - eps)) + self.head[0](features))

    def forward(self, x: torch.Tensor, cond: Optional[torch.Tensor] = None,
                base: Optional[torch.Tensor] = None) -> Tuple[torch.Tensor, torch.Tensor]:
        """See the class docstring; ``base`` is the residual base image (only with ``config.residual``)."""
        h = self.encode_stem(x)
        skips: List[torch.Tensor] = [h]
        for i in range(self.num_stages):
            h = self.encode_stage(i, h, cond)
            if i < self.config.widths.n_down - 1:
                skips.append(h)
        features = self.decode(h, skips)
        return self.to_image(features, base), features
