"""Dataset registry: a dict filled by a decorator, and a builder with clear errors.

Datasets register themselves where they are defined::

    @register_dataset("ho3d")
    class HO3DDataset(FrameDataset): ...

and are built by name from a config: ``build_dataset("ho3d", root=..., split="train")``.
Importing :mod:`hogan.data` imports every built-in dataset module, so :data:`DATASETS` is complete
as soon as this module is usable through the package.
"""
from __future__ import annotations

import inspect
from typing import Any, Callable, Dict

__all__ = ["DATASETS", "register_dataset", "build_dataset"]

#: Registry name -> dataset class (or factory callable).
DATASETS: Dict[str, Callable[..., Any]] = {}


def register_dataset(name: str) -> Callable:
    """Class decorator registering a dataset under ``name``.

    Raises:
        ValueError: ``name`` is empty or already registered to a different object.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"dataset name must be a non-empty str, got {name!r}")

    def deco(cls):
        prev = DATASETS.get(name)
        if prev is not None and "__main__" in (prev.__module__, cls.__module__) and prev.__qualname__ == cls.__qualname__:
            return cls  # the module runs as a script (python -m) and was also imported: keep the first
        if prev is not None and prev is not cls:
            raise ValueError(f"dataset name {name!r} is already registered to {prev!r}")
        DATASETS[name] = cls
        return cls

    return deco


def build_dataset(name: str, **cfg: Any):
    """Build the dataset registered as ``name`` with keyword arguments ``cfg``.

    Raises:
        KeyError: unknown ``name`` (the message lists the registered names).
        TypeError: a key in ``cfg`` that the dataset does not accept (the valid keys are listed).
    """
    import hogan.data  # noqa: F401  (registers the built-in datasets)

    if name not in DATASETS:
        raise KeyError(f"unknown dataset {name!r}; registered datasets: {sorted(DATASETS)}")
    factory = DATASETS[name]
    params = inspect.signature(factory).parameters
    takes_kwargs = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    if not takes_kwargs:
        valid = [k for k, p in params.items() if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
        unknown = sorted(set(cfg) - set(valid))
        if unknown:
            raise TypeError(f"dataset {name!r} got unknown config keys {unknown}; valid keys: {valid}")
    return factory(**cfg)
