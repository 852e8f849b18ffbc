"""Training: the experiment config, the loop (checkpoints, resume, logging, DDP) and exports."""
from hogan.training.config import ExperimentConfig, apply_overrides, load_config
from hogan.training.export import load_export
from hogan.training.trainer import EpochSampler, NonFiniteLossError, Trainer, lr_at

__all__ = ["ExperimentConfig", "apply_overrides", "load_config", "Trainer", "EpochSampler", "lr_at",
           "NonFiniteLossError", "load_export"]
