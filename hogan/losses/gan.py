"""Least-squares GAN losses exactly as paper Eq. 8 (targets +1 for real, -1 for fake).

``L_D = E[(1 - D(x_r))^2] + E[(1 + D(x_f))^2]`` and ``L_G = E[(1 - D(x_f))^2]``. (The official
code trains G towards 0 instead of +1; we follow the paper.) Means are over every patch logit of
the batch, computed in at least float32 so that fp16 logits do not overflow when squared.
"""
from __future__ import annotations

import torch

from hogan.utils.precision import widen

__all__ = ["lsgan_real_term", "lsgan_fake_term", "d_loss_lsgan", "g_loss_lsgan"]


def _logits(x: torch.Tensor) -> torch.Tensor:
    """``x`` in at least float32 (:func:`~hogan.utils.precision.widen`); ``TypeError`` unless it is a
    floating-point tensor."""
    if not isinstance(x, torch.Tensor) or not x.is_floating_point():
        raise TypeError(f"logits must be a floating-point tensor, got {type(x).__name__}"
                        + (f" of dtype {x.dtype}" if isinstance(x, torch.Tensor) else ""))
    return widen(x)


def lsgan_real_term(real_logits: torch.Tensor) -> torch.Tensor:
    """``mean((1 - D(real))^2)``: zero when every real logit is +1."""
    return (1 - _logits(real_logits)).pow(2).mean()


def lsgan_fake_term(fake_logits: torch.Tensor) -> torch.Tensor:
    """``mean((1 + D(fake))^2)``: zero when every fake logit is -1."""
    return (1 + _logits(fake_logits)).pow(2).mean()


def d_loss_lsgan(real_logits: torch.Tensor, fake_logits: torch.Tensor) -> torch.Tensor:
    """Discriminator loss (Eq. 8): ``mean((1 - real)^2) + mean((1 + fake)^2)``; logits of any shape."""
    return lsgan_real_term(real_logits) + lsgan_fake_term(fake_logits)


def g_loss_lsgan(fake_logits: torch.Tensor) -> torch.Tensor:
    """Generator loss (Eq. 8): ``mean((1 - D(fake))^2)``, minimised by fake logits at +1."""
    return lsgan_real_term(fake_logits)
