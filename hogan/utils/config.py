"""Typed configs from plain mappings: unknown keys are errors that list the valid ones."""
from __future__ import annotations

import dataclasses
from typing import Any, Mapping, Optional

__all__ = ["config_from_dict"]


def config_from_dict(cls, values: Mapping[str, Any], where: Optional[str] = None):
    """Build the dataclass ``cls`` from a mapping.

    Args:
        cls: a dataclass type.
        values: its fields by name.
        where: the config section's dotted name for messages (e.g. ``"train"``); default the class name.

    Raises:
        TypeError: ``values`` is not a mapping.
        ValueError: a key is not a field of ``cls`` (the message lists the valid keys).
    """
    label = where or cls.__name__
    if not isinstance(values, Mapping):
        raise TypeError(f"{label} must be a mapping, got {type(values).__name__}")
    valid = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(values) - set(valid))
    if unknown:
        if where:
            raise ValueError(f"unknown config keys {[f'{where}.{k}' for k in unknown]}; valid keys of {where}: {valid}")
        raise ValueError(f"unknown {cls.__name__} keys {unknown}; valid keys are {valid}")
    return cls(**dict(values))
