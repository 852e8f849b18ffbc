"""Helpers shared by the applications: loading a model, the demo scene, image output, GIF writing."""
from __future__ import annotations

import io
import os
from typing import List, Optional

import torch

from hogan.utils.image import to_uint8
from hogan.utils.image import write_png as write_png_image
from hogan.utils.io import atomic_write_bytes

__all__ = ["load_inference", "synthetic_config_of", "write_png", "write_gif", "hstack", "vstack"]


def load_inference(checkpoint: Optional[str] = None, device="cpu", config=None, method: str = "hogan", base=None):
    """A :class:`hogan.inference.HOGANInference` from a checkpoint or export file.

    Args:
        checkpoint: an ``export.pt`` / training checkpoint of any supported format version
            (default: the shipped ``assets/hogan_synthetic.pt``). For the no-learning methods it
            may be None or missing (then ``config`` or the defaults are used).
        device: ``"cpu"``, ``"cuda"``...
        config: an :class:`~hogan.config.ExperimentConfig` (or dict) replacing the file's config.
        method: ``"hogan"`` loads the generator; the baselines (:data:`hogan.inference.METHODS`)
            only read the file's config.
        base: the frame dataset (lets real-data configs list their objects from it).
    """
    from hogan.inference import DEFAULT_CHECKPOINT, METHODS, HOGANInference
    from hogan.training.checkpoint import load_export, read_config

    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose from {METHODS}")
    checkpoint = DEFAULT_CHECKPOINT if checkpoint is None and method == "hogan" else checkpoint
    generator = None
    if method == "hogan":
        generator, info = load_export(checkpoint, device=device)
        stored = info["config"]
    elif checkpoint is not None and os.path.isfile(checkpoint):
        stored = read_config(checkpoint)
    else:
        stored = None
    return HOGANInference(config if config is not None else stored, generator=generator, device=device, base=base,
                          checkpoint=checkpoint if method == "hogan" else None)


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


def hstack(images: List[torch.Tensor]) -> torch.Tensor:
    return torch.cat([i.float().cpu() for i in images], dim=2)


def vstack(images: List[torch.Tensor]) -> torch.Tensor:
    return torch.cat([i.float().cpu() for i in images], dim=1)


def write_png(path: str, img: torch.Tensor) -> None:
    """Write ``(3, H, W)`` in [-1, 1] as PNG (atomically)."""
    write_png_image(path, img, (-1, 1))


def write_gif(path: str, frames: List[torch.Tensor], fps: float = 8.0) -> None:
    """Write ``(3, H, W)`` frames in [-1, 1] as a looping GIF (atomically)."""
    from PIL import Image

    pics = [Image.fromarray(to_uint8(f, (-1, 1))) for f in frames]
    buf = io.BytesIO()
    pics[0].save(buf, format="GIF", save_all=True, append_images=pics[1:], duration=int(1000 / fps), loop=0)
    atomic_write_bytes(path, buf.getvalue())
