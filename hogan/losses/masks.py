"""Supervision of the fusion masks: BCE against the rendered masks and TV smoothness (the two mask
terms of the official training objective).

``M_h`` (visible hand) only matters inside the foreground (Eq. 7 multiplies it by ``M_f``), so its
BCE is averaged over the rendered foreground only; ``M_f`` is supervised everywhere.
"""
from __future__ import annotations

from typing import Optional

import torch

from hogan.utils.checks import check_tensor
from hogan.utils.precision import widen

__all__ = ["binary_cross_entropy", "mask_bce_loss", "tv_loss"]

_EPS = 1e-6


def binary_cross_entropy(pred: torch.Tensor, target: torch.Tensor,
                         weight: Optional[torch.Tensor] = None) -> torch.Tensor:
    """Mean of ``-(t log p + (1 - t) log(1 - p))``, optionally weighted (``sum(w * bce) / sum(w)``).

    Args:
        pred: probabilities in [0, 1], any shape; clamped to ``[1e-6, 1 - 1e-6]``.
        target: same shape, in [0, 1].
        weight: broadcastable to ``pred``, non-negative; a zero total weight gives 0.

    Written out (not ``F.binary_cross_entropy``) because that op refuses to run under autocast;
    computed in at least float32.
    """
    p = widen(pred).clamp(_EPS, 1 - _EPS)
    t = widen(target).to(p.dtype)
    loss = -(t * torch.log(p) + (1 - t) * torch.log1p(-p))
    if weight is None:
        return loss.mean()
    w = widen(weight).to(p.dtype).expand_as(loss)
    return (loss * w).sum() / w.sum().clamp_min(_EPS)


def mask_bce_loss(M_h: torch.Tensor, M_f: torch.Tensor, mask_hand: torch.Tensor,
                  mask_fg: torch.Tensor) -> torch.Tensor:
    """``BCE(M_f, mask_fg) + BCE(M_h, mask_hand | within mask_fg)``; all ``(B, 1, H, W)``, masks in {0, 1}."""
    dims = check_tensor(M_h, "M_h", ("B", 1, "H", "W"), "float")
    check_tensor(M_f, "M_f", ("B", 1, "H", "W"), "float", dims)
    check_tensor(mask_hand, "mask_hand", ("B", 1, "H", "W"), "float", dims)
    check_tensor(mask_fg, "mask_fg", ("B", 1, "H", "W"), "float", dims)
    return binary_cross_entropy(M_f, mask_fg) + binary_cross_entropy(M_h, mask_hand, weight=mask_fg)


def tv_loss(mask: torch.Tensor) -> torch.Tensor:
    """Anisotropic total variation ``mean|d/dx| + mean|d/dy|`` of a ``(B, C, H, W)`` map."""
    check_tensor(mask, "mask", (None, None, None, None), "float")
    m = widen(mask)
    return (m[..., :, 1:] - m[..., :, :-1]).abs().mean() + (m[..., 1:, :] - m[..., :-1, :]).abs().mean()
