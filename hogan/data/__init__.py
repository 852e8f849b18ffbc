"""Datasets: the common sample contract, the HO3Dv3 and DexYCB loaders, pairs and the registry.

- :mod:`hogan.data.sample`   -- the sample dict every dataset returns, ``validate_sample``,
  ``collate_samples`` and the ``FrameDataset`` base class.
- :mod:`hogan.data.paths`    -- dataset / model roots from arguments or environment variables.
- :mod:`hogan.data.ho3d`     -- HO-3D v3 (registered as ``"ho3d"``).
- :mod:`hogan.data.dexycb`   -- DexYCB (registered as ``"dexycb"``).
- :mod:`hogan.data.synthetic` -- the embedded synthetic set (registered as ``"synthetic"``).
- :mod:`hogan.data.pairs`    -- source/target pairs (random for training, fixed for evaluation).
- :mod:`hogan.data.registry` -- ``DATASETS``, ``register_dataset``, ``build_dataset``.

Importing this package imports every dataset module so that the registry is complete; a new
dataset module (e.g. the synthetic one) is added to the imports below.
"""
from hogan.data.registry import DATASETS, build_dataset, register_dataset
from hogan.data.sample import FrameDataset, collate_samples, validate_sample
from hogan.data.pairs import PairDataset, collate_pairs, load_pairs, make_test_pairs, save_pairs
from hogan.data import ho3d, dexycb, synthetic  # noqa: F401,E402  (register the datasets)
from hogan.data.ho3d import HO3DDataset
from hogan.data.dexycb import DexYCBDataset
from hogan.data.synthetic import SyntheticConfig, SyntheticDataset

__all__ = [
    "DATASETS",
    "build_dataset",
    "register_dataset",
    "FrameDataset",
    "validate_sample",
    "collate_samples",
    "PairDataset",
    "collate_pairs",
    "make_test_pairs",
    "save_pairs",
    "load_pairs",
    "HO3DDataset",
    "DexYCBDataset",
    "SyntheticConfig",
    "SyntheticDataset",
]
