"""The exported inference file (``export.pt``) written at the end of training, and its loader."""
from __future__ import annotations

import os
from typing import Any, Dict, Tuple

import torch

__all__ = ["load_export"]


def load_export(path: str, device="cpu") -> Tuple[torch.nn.Module, Dict[str, Any]]:
    """Load an exported generator.

    Args:
        path: an ``export.pt`` written by :meth:`hogan.training.Trainer.export` (or a full training
            checkpoint, whose generator is used).
        device: where to put the generator.

    Returns:
        ``(generator in eval mode, float32, info)`` where ``info`` holds ``config`` (the resolved
        experiment config dict), ``objects`` (atlas object order) and ``step``.
    """
    from hogan.models import GeneratorConfig, build_generator

    if not os.path.isfile(path):
        raise FileNotFoundError(f"checkpoint {path} not found (train one with `python train.py`, or use the shipped "
                                f"assets/hogan_synthetic.pt)")
    payload = torch.load(path, map_location="cpu", weights_only=False)
    fmt = payload.get("format") if isinstance(payload, dict) else None
    if fmt == "hogan-export":
        gcfg = GeneratorConfig.from_dict(payload["generator_config"])
        state = payload["generator"]
        info = {"config": payload["config"], "objects": payload.get("objects"), "step": payload.get("step")}
    elif fmt == "hogan-checkpoint":
        from hogan.training.config import ExperimentConfig

        cfg = ExperimentConfig.from_dict(payload["config"])
        gcfg, _ = cfg.model.build_configs()
        state = payload["generator"]
        info = {"config": payload["config"], "objects": None, "step": payload.get("step")}
    else:
        raise ValueError(f"{path} is neither a hogan export nor a hogan checkpoint (format {fmt!r})")
    gen = build_generator(gcfg)
    gen.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in state.items()})
    return gen.to(device).eval(), info
