"""Conditional PatchGAN discriminator (the official code's layout) on the target image and its pose condition."""
from __future__ import annotations

from typing import List, Tuple, Union

import torch
import torch.nn as nn

from hogan.models.blocks import init_weights
from hogan.models.config import DiscriminatorConfig
from hogan.models.spade import InstanceNorm2d
from hogan.utils.checks import check_tensor

__all__ = ["PatchDiscriminator"]


class PatchDiscriminator(nn.Module):
    """PatchGAN judging ``cat(image, cond)``; no sigmoid (LSGAN logits).

    Layers (see :class:`DiscriminatorConfig`): conv4x4 stride 2 + LeakyReLU(0.2); then stride-2
    and stride-1 conv4x4 layers with InstanceNorm (no affine) + LeakyReLU(0.2); then conv4x4
    stride 1 to 1 channel. With the ``paper`` preset a 256x256 input gives 14x14 logits.

    Forward:
        image: ``(B, 3, H, W)`` in [-1, 1]; cond: ``(B, cond_channels, H, W)`` (see
        ``hogan.models.inputs.pose_condition``); ``H, W >= config.min_size``.
        return_features: also return the activations after every hidden layer (for the
        discriminator feature-matching loss), a list of ``(B, C_i, h_i, w_i)``.
        Returns ``logits (B, 1, h, w)``, or ``(logits, features)``.
    """

    def __init__(self, config: DiscriminatorConfig = DiscriminatorConfig()):
        super().__init__()
        self.config = c = config
        widths = [min(c.base_channels * 2 ** i, c.max_channels) for i in range(c.n_down)]
        widths += [widths[-1]] * c.n_extra
        layers = []
        cin = c.image_channels + c.cond_channels
        for i, cout in enumerate(widths):
            stride = 2 if i < c.n_down else 1
            block = [nn.Conv2d(cin, cout, 4, stride=stride, padding=1)]
            if i > 0:
                block.append(InstanceNorm2d(cout, affine=False))
            block.append(nn.LeakyReLU(0.2))
            layers.append(nn.Sequential(*block))
            cin = cout
        self.layers = nn.ModuleList(layers)
        self.out = nn.Conv2d(cin, 1, 4, stride=1, padding=1)
        init_weights(self)

    def forward(self, image: torch.Tensor, cond: torch.Tensor,
                return_features: bool = False) -> Union[torch.Tensor, Tuple[torch.Tensor, List[torch.Tensor]]]:
        c = self.config
        dims = check_tensor(image, "image", ("B", c.image_channels, "H", "W"), "float")
        check_tensor(cond, "cond", ("B", c.cond_channels, "H", "W"), "float", dims)
        if min(dims["H"], dims["W"]) < c.min_size:
            raise ValueError(f"discriminator input {dims['H']}x{dims['W']} is smaller than its minimum "
                             f"{c.min_size}x{c.min_size} (n_down={c.n_down}, n_extra={c.n_extra})")
        x = torch.cat([image, cond.to(image.dtype)], 1)
        features = []
        for layer in self.layers:
            x = layer(x)
            features.append(x)
        logits = self.out(x)
        return (logits, features) if return_features else logits
