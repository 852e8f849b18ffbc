"""The exported inference file (``export.pt``) written at the end of training, and its loader."""
from __future__ import annotations

import os
from typing import Any, Dict, Tuple

import torch

__all__ = ["load_export", "export_checkpoint", "checkpoint_generator_config"]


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
        gcfg = checkpoint_generator_config(payload)
        state = payload["generator"]
        info = {"config": payload["config"], "objects": None, "step": payload.get("step")}
    else:
        raise ValueError(f"{path} is neither a hogan export nor a hogan checkpoint (format {fmt!r})")
    gen = build_generator(gcfg)
    gen.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in state.items()})
    return gen.to(device).eval(), info


def checkpoint_generator_config(ck: dict):
    """The :class:`~hogan.models.GeneratorConfig` a training checkpoint was trained with: its recorded
    ``generator_config`` or, for checkpoints written before that was recorded, the one its
    experiment config resolves to now."""
    from hogan.models import GeneratorConfig
    from hogan.training.config import ExperimentConfig

    if "generator_config" in ck:
        return GeneratorConfig.from_dict(ck["generator_config"])
    gcfg, _ = ExperimentConfig.from_dict(ck["config"]).model.build_configs()
    return gcfg


def export_checkpoint(checkpoint: str, out: str, half: bool = True) -> str:
    """Turn a training checkpoint into a light export file (generator weights and configs)."""
    import hogan
    from hogan.training.trainer import EXPORT_FORMAT
    from hogan.utils.io import atomic_torch_save

    ck = torch.load(checkpoint, map_location="cpu", weights_only=False)
    if ck.get("format") != "hogan-checkpoint":
        raise ValueError(f"{checkpoint} is not a hogan training checkpoint")
    gcfg = checkpoint_generator_config(ck)
    sd = {k: (v.half() if half and v.is_floating_point() else v) for k, v in ck["generator"].items()}
    payload = {"format": "hogan-export", "format_version": EXPORT_FORMAT, "hogan_version": hogan.__version__,
               "generator_config": gcfg.to_dict(), "generator": sd, "config": ck["config"], "step": ck["step"],
               "objects": None}
    atomic_torch_save(payload, out)
    return out


def main(argv=None) -> int:
    """CLI: ``python -m hogan.training.export --checkpoint runs/x/checkpoints/step_0001000.pt --out model.pt``."""
    import argparse

    p = argparse.ArgumentParser(prog="python -m hogan.training.export", description=export_checkpoint.__doc__)
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--float32", action="store_true", help="keep float32 weights (default: float16)")
    args = p.parse_args(argv)
    path = export_checkpoint(args.checkpoint, args.out, half=not args.float32)
    print(f"[hogan] wrote {path} ({os.path.getsize(path) / 2**20:.1f} MiB)")
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
