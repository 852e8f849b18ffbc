"""Numeric precision helpers shared by the losses and the samplers."""
from __future__ import annotations

import torch

__all__ = ["widen"]


def widen(x: torch.Tensor) -> torch.Tensor:
    """``x`` in at least float32: float16 / bfloat16 tensors become float32, every other dtype is returned
    unchanged (the same tensor). Losses and grid sampling under autocast are computed this way: in
    bfloat16 (8-bit mantissa) a sampling position near pixel 128 is only known to about half a pixel."""
    return x.float() if x.dtype in (torch.float16, torch.bfloat16) else x
