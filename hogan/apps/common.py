"""Helpers shared by the applications: the demo scene, image output, GIF writing."""
from __future__ import annotations

import io
from typing import List, Optional

import numpy as np
import torch

from hogan.utils.io import atomic_write_bytes

__all__ = ["synthetic_config_of", "to_uint8", "write_png", "write_gif", "hstack", "vstack"]


def synthetic_config_of(experiment_cfg, image_size: Optional[int] = None):
    """The :class:`hogan.data.synthetic.SyntheticConfig` a model was trained on (from its experiment config)."""
    import dataclasses

    from hogan.data.synthetic import SyntheticConfig

    if experiment_cfg.data.name != "synthetic":
        raise ValueError(f"this model was trained on {experiment_cfg.data.name!r}, not the synthetic set; give your own "
                         f"source image and annotations (see --help)")
    names = {f.name for f in dataclasses.fields(SyntheticConfig)}
    args = {k: v for k, v in experiment_cfg.data.args.items() if k in names}
    args.setdefault("image_size", experiment_cfg.data.image_size)
    if image_size is not None:
        args["image_size"] = image_size
    return SyntheticConfig(**args)


def to_uint8(img: torch.Tensor) -> np.ndarray:
    """``(3, H, W)`` in [-1, 1] -> ``(H, W, 3)`` uint8."""
    return ((img.detach().float().clamp(-1, 1).cpu().permute(1, 2, 0).numpy() + 1) * 127.5 + 0.5).astype(np.uint8)


def hstack(images: List[torch.Tensor]) -> torch.Tensor:
    return torch.cat([i.float().cpu() for i in images], dim=2)


def vstack(images: List[torch.Tensor]) -> torch.Tensor:
    return torch.cat([i.float().cpu() for i in images], dim=1)


def write_png(path: str, img: torch.Tensor) -> None:
    """Write ``(3, H, W)`` in [-1, 1] as PNG (atomically)."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(to_uint8(img)).save(buf, format="PNG")
    atomic_write_bytes(path, buf.getvalue())


def write_gif(path: str, frames: List[torch.Tensor], fps: float = 8.0) -> None:
    """Write ``(3, H, W)`` frames in [-1, 1] as a looping GIF (atomically)."""
    from PIL import Image

    pics = [Image.fromarray(to_uint8(f)) for f in frames]
    buf = io.BytesIO()
    pics[0].save(buf, format="GIF", save_all=True, append_images=pics[1:], duration=int(1000 / fps), loop=0)
    atomic_write_bytes(path, buf.getvalue())
