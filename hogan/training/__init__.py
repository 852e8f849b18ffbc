"""Training: the loop (:mod:`~hogan.training.loop`), the checkpoint and export formats
(:mod:`~hogan.training.checkpoint`), run logs (:mod:`~hogan.training.logging`) and DDP set-up
(:mod:`~hogan.training.distributed`). The experiment config is :mod:`hogan.config`.

The names below are imported on first use, so that ``python -m hogan.training.checkpoint`` runs
its module once (not also as a package member imported beforehand).
"""
import importlib

_EXPORTS = {
    "ExperimentConfig": "hogan.config", "apply_overrides": "hogan.config", "load_config": "hogan.config",
    "Trainer": "hogan.training.loop", "EpochSampler": "hogan.training.loop", "lr_at": "hogan.training.loop",
    "NonFiniteLossError": "hogan.training.loop",
    "load_export": "hogan.training.checkpoint", "export_checkpoint": "hogan.training.checkpoint",
    "read_config": "hogan.training.checkpoint",
}
__all__ = list(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'hogan.training' has no attribute {name!r}")
