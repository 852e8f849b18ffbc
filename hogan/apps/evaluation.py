"""Evaluate a checkpoint (or a no-learning baseline) on test pairs: ``test.py`` and the results table.

Resolves the experiment config (the checkpoint's or a YAML, with the dataset switch, overrides and
seed), builds the frame dataset and the model, and runs :func:`hogan.metrics.evaluate.evaluate`.

Every argument is checked before any work (no dataset is generated or read, no image written when
one is wrong): the pair count and batch size are positive, the output is a writable folder, the
checkpoint exists and fits the evaluation config (:func:`check_checkpoint_fits`), and the split is
one the dataset has (:func:`choose_split` picks one when none is given). A mistake is a
:class:`~hogan.utils.errors.HoganError` (a ``ValueError`` or ``FileNotFoundError``), which
``test.py`` prints as one line.
"""
from __future__ import annotations

import os
from typing import Any, Dict, Optional, Sequence, Tuple

from hogan.utils.errors import CheckpointError, ConfigError, MissingFileError

__all__ = ["resolve_test_config", "run_test", "dataset_splits", "choose_split", "check_output_folder",
           "check_checkpoint_fits"]

#: The splits of the built-in datasets (the synthetic set's are fixed by its generator).
_SPLITS = {"synthetic": ("train", "test")}

#: Where ``test.py`` evaluates when ``--split`` is not given and the dataset has no ``test`` split:
#: ``(split, why)``.
_EVAL_SPLITS = {"ho3d": ("train", "HO-3D has no test split and its evaluation split has no hand poses, "
                                  "which pose transfer needs")}


def dataset_splits(name: str) -> Optional[Tuple[str, ...]]:
    """The split names of the registered dataset ``name`` (``SPLITS`` of its class or module), or
    None when the dataset does not declare them."""
    import sys

    import hogan.data  # noqa: F401  (registers the built-in datasets)
    from hogan.data.registry import DATASETS

    if name in _SPLITS:
        return _SPLITS[name]
    factory = DATASETS.get(name)
    if factory is None:
        return None
    splits = getattr(factory, "SPLITS", None) or getattr(sys.modules.get(factory.__module__), "SPLITS", None)
    return tuple(splits) if splits else None


def choose_split(name: str, split: Optional[str] = None) -> Tuple[str, str]:
    """``(split, why)``: the split to evaluate the dataset ``name`` on.

    A given ``split`` must be one of the dataset's (:func:`dataset_splits`). Without one: ``test``
    when the dataset has it (synthetic, DexYCB); HO-3D (``train`` / ``evaluation``): ``train``, as
    its evaluation split has no hand poses; another dataset: its first split.

    Raises:
        ConfigError: ``split`` is not a split of the dataset (the message lists them).
    """
    splits = dataset_splits(name)
    if split is not None:
        if splits is not None and split not in splits:
            raise ConfigError(f"--split {split!r}: the {name} dataset has the splits {list(splits)}")
        return split, "--split"
    if splits is None or "test" in splits:
        return "test", "its test split"
    if name in _EVAL_SPLITS and _EVAL_SPLITS[name][0] in splits:
        return _EVAL_SPLITS[name]
    return splits[0], f"it has no test split (splits: {list(splits)})"


def check_output_folder(out: str) -> None:
    """Raise unless ``out`` is a writable folder or one that can be created (nothing is created).

    Raises:
        ConfigError: ``out`` is empty, is a file, lies under a file, or is (or would be created in)
            a folder this process cannot write to.
    """
    if not out:
        raise ConfigError("--out must name an output folder")
    path = os.path.abspath(os.fspath(out))
    if os.path.exists(path):
        if not os.path.isdir(path):
            raise ConfigError(f"--out {out} is a file, not a folder")
        if not os.access(path, os.W_OK | os.X_OK):
            raise ConfigError(f"--out {out}: the folder is not writable")
        return
    parent = os.path.dirname(path)
    while not os.path.exists(parent):
        parent = os.path.dirname(parent)
    if not os.path.isdir(parent):
        raise ConfigError(f"--out {out}: {parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(f"--out {out}: cannot create it, {parent} is not writable")


def check_checkpoint_fits(checkpoint: str, stored, cfg, label: str) -> None:
    """Raise unless the evaluation config ``cfg`` has the generator and image size the checkpoint
    was trained with (``stored``, its config): the generator is built from the checkpoint, so any
    other ``model.generator`` or ``data.image_size`` would evaluate it under settings it never had.
    The discriminator is not used by the evaluation and is not compared.

    Args:
        checkpoint: the file (for the message).
        stored: the checkpoint's :class:`~hogan.config.ExperimentConfig`.
        cfg: the evaluation's :class:`~hogan.config.ExperimentConfig`.
        label: what ``cfg`` came from, for the message (``"--config X"``, ``"the overrides"``).

    Raises:
        CheckpointError: naming each differing field with both values.
    """
    problems = []
    if stored.data.image_size != cfg.data.image_size:
        problems.append(f"data.image_size {stored.data.image_size} in the checkpoint vs {cfg.data.image_size}")
    ours, theirs = stored.model.generator.to_dict(), cfg.model.generator.to_dict()
    diff = [k for k in ours if ours[k] != theirs.get(k)]
    for k in diff[:4]:
        problems.append(f"model.generator.{k} {ours[k]!r} in the checkpoint vs {theirs.get(k)!r}")
    if len(diff) > 4:
        problems.append(f"and {len(diff) - 4} more generator fields")
    if problems:
        fix = "leave out --config to use the checkpoint's own, or give a config that matches" \
            if label.startswith("--config") else "leave out those overrides"
        raise CheckpointError(f"checkpoint {checkpoint} does not fit {label}: {'; '.join(problems)}; {fix}")


def resolve_test_config(checkpoint: Optional[str], config: Optional[str] = None, data: Optional[str] = None,
                        seed: Optional[int] = None, overrides: Sequence[str] = (), *,
                        stored=None) -> Tuple[Any, Optional[int]]:
    """``(ExperimentConfig, seed)``: the config to evaluate with and the effective data seed.

    The checkpoint's config (``stored``, else read from ``checkpoint``; none: the defaults) or the
    YAML ``config``; then ``data`` switches the dataset (with its default arguments, when it is not
    the config's dataset already); then ``overrides`` are applied, so ``data.args.*`` overrides
    given with ``data`` are kept. The synthetic set gets ``seed`` (default: the config's seed),
    unless it is read from a folder (``data.args.root``): then ``seed`` only draws the pairs.
    For the other datasets the seed is ``seed`` (None: the fixed pair list).
    """
    from hogan.config import DataConfig, ExperimentConfig, apply_overrides, read_config_file
    from hogan.training.checkpoint import read_config

    if config is not None:
        values = read_config_file(config)
    elif stored is not None or checkpoint:
        values = (stored if stored is not None else read_config(checkpoint)).to_dict()
    else:
        values = {}
    if data is not None:
        section = values.get("data")
        section = dict(section) if isinstance(section, dict) else {}
        if data != section.get("name", DataConfig.name):
            section["name"] = data
            section["args"] = {}
        values = {**values, "data": section}
    cfg = ExperimentConfig.from_dict(apply_overrides(values, overrides))
    if cfg.data.name != "synthetic" or cfg.data.args.get("root") is not None:
        return cfg, seed
    default_seed = cfg.data.args.get("seed", 0)
    if seed is None or seed == default_seed:
        return cfg, default_seed
    d = cfg.to_dict()
    d["data"]["args"]["seed"] = seed
    return ExperimentConfig.from_dict(d), seed


def _check_count(value, name: str) -> None:
    if value is not None and (not isinstance(value, int) or isinstance(value, bool) or value < 1):
        raise ConfigError(f"{name} must be a positive int, got {value!r}")


def _target_keypoints(hand_model):
    """``batch -> (B, 21, 2)``: the target side's hand keypoints in image pixels (SNAP order)."""
    from hogan.metrics.keypoints import pose_keypoints_px

    return lambda batch: pose_keypoints_px(hand_model, batch["tgt"])


def run_test(checkpoint: Optional[str], out: str, *, config: Optional[str] = None, data: Optional[str] = None,
             split: Optional[str] = None, seed: Optional[int] = None, num_pairs: Optional[int] = None,
             method: str = "hogan", device: str = "cpu", batch_size: int = 8, write_images: bool = True,
             overrides: Sequence[str] = (), verbose: bool = True, keypoints: bool = True) -> Dict[str, Any]:
    """Evaluate ``method`` on the test pairs and write ``<out>/metrics.json`` (and images); returns its dict.

    ``keypoints`` adds the keypoint metric (:mod:`hogan.metrics.keypoints`): hand landmarks on the
    generated and the ground-truth target from a crop placed by the target pose, whose keypoints
    come from the pipeline's hand model posed with the target annotations.

    ``seed=None`` evaluates the dataset's fixed pair list when it has one; a seed draws the pairs
    (and, for the synthetic set, generates the split) with it. ``split=None`` picks the dataset's
    evaluation split (:func:`choose_split`; printed when ``verbose``). ``checkpoint`` may be missing
    for the no-learning methods when it is the shipped default.

    Everything is checked before any work: ``num_pairs`` and ``batch_size`` positive, ``method``
    known, ``out`` a writable folder, the checkpoint present and, for ``hogan``, fitting the
    evaluation config (:func:`check_checkpoint_fits`), the split one the dataset has.

    Raises:
        ConfigError: a bad argument or config (the message names it).
        MissingFileError: the checkpoint or config file does not exist.
        CheckpointError: the checkpoint's generator or image size differs from the config's.
    """
    from hogan.inference import DEFAULT_CHECKPOINT, METHODS

    _check_count(num_pairs, "--num-pairs")
    _check_count(batch_size, "--batch-size")
    if method not in METHODS:
        raise ConfigError(f"unknown method {method!r}; choose from {list(METHODS)}")
    check_output_folder(out)
    need_g = method == "hogan"
    if need_g and checkpoint is None:
        checkpoint = DEFAULT_CHECKPOINT
    if not need_g and checkpoint == DEFAULT_CHECKPOINT and not os.path.isfile(checkpoint):
        checkpoint = None
    if checkpoint is not None and not os.path.isfile(checkpoint):
        what = "is a folder, not a checkpoint file" if os.path.isdir(checkpoint) else "not found"
        raise MissingFileError(f"checkpoint {checkpoint} {what} (train one with `python train.py`, or use the "
                               f"shipped assets/hogan_synthetic.pt)")

    from hogan.training.checkpoint import read_config

    stored = read_config(checkpoint) if checkpoint is not None and (need_g or config is None) else None
    cfg, data_seed = resolve_test_config(checkpoint, config, data, seed, overrides, stored=stored)
    if need_g:
        if config is not None:
            label = f"--config {config}" + (" with the overrides" if overrides else "")
        else:
            label = "the overrides"
        check_checkpoint_fits(checkpoint, stored, cfg, label)
    split, why = choose_split(cfg.data.name, split)
    if verbose and why != "--split":
        print(f"[hogan] evaluating the {split!r} split of {cfg.data.name} ({why}; --split to choose another)")

    from hogan.apps.common import load_inference
    from hogan.data.factory import build_frame_dataset
    from hogan.metrics.evaluate import choose_pairs, evaluate, make_protocol, summary_lines

    base = build_frame_dataset(cfg.data, split=split)
    pairs, pairs_label = choose_pairs(base, data_seed, num_pairs, use_fixed=seed is None)
    model = load_inference(checkpoint, device=device, config=cfg, method=method, base=base)
    protocol = make_protocol(cfg.data.name, split, cfg.data.image_size, len(pairs), pairs_label, data_seed)
    result = evaluate(lambda batch: model.generate(batch, method=method), base, pairs, out,
                      protocol=protocol, method=method, batch_size=batch_size, write_images=write_images,
                      device=device, checkpoint=checkpoint if need_g else None,
                      data_config=cfg.to_dict()["data"], progress=verbose,
                      keypoints=_target_keypoints(model.pipeline.hand_model) if keypoints else None)
    if verbose:
        for line in summary_lines(result):
            print(line)
        where = f"and {len(pairs)} pairs of images to {os.path.join(out, 'images')}" if write_images else \
            f"({len(pairs)} pairs, no images)"
        print(f"[hogan] wrote {os.path.join(out, 'metrics.json')} {where}")
    return result
