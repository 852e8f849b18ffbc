"""Evaluate a checkpoint (or a no-learning baseline) on test pairs: ``test.py`` and the results table.

Resolves the experiment config (the checkpoint's or a YAML, with overrides, dataset and seed),
builds the frame dataset and the model, and runs :func:`hogan.metrics.evaluate.evaluate`.
"""
from __future__ import annotations

import os
from typing import Any, Dict, Optional, Sequence, Tuple

__all__ = ["resolve_test_config", "run_test"]


def resolve_test_config(checkpoint: Optional[str], config: Optional[str] = None, data: Optional[str] = None,
                        seed: Optional[int] = None, overrides: Sequence[str] = ()) -> Tuple[Any, Optional[int]]:
    """``(ExperimentConfig, seed)``: the config to evaluate with and the effective data seed.

    The checkpoint's config (or the YAML ``config``) with ``overrides``; ``data`` switches the dataset
    (with its default arguments); the synthetic set gets ``seed`` (default: the config's).
    """
    from hogan.config import ExperimentConfig, apply_overrides, load_config
    from hogan.training.checkpoint import read_config

    if config is not None:
        cfg = load_config(config, overrides)
    else:
        stored = read_config(checkpoint).to_dict() if checkpoint else {}
        cfg = ExperimentConfig.from_dict(apply_overrides(stored, overrides))
    d = cfg.to_dict()
    if data is not None and data != cfg.data.name:
        d["data"]["name"] = data
        d["data"]["args"] = {}
    default_seed = cfg.data.args.get("seed", 0) if cfg.data.name == "synthetic" else None
    seed = default_seed if seed is None else seed
    if d["data"]["name"] == "synthetic" and seed is not None:
        d["data"]["args"]["seed"] = seed
    return ExperimentConfig.from_dict(d), seed


def run_test(checkpoint: Optional[str], out: str, *, config: Optional[str] = None, data: Optional[str] = None,
             split: str = "test", seed: Optional[int] = None, num_pairs: Optional[int] = None,
             method: str = "hogan", device: str = "cpu", batch_size: int = 8, write_images: bool = True,
             overrides: Sequence[str] = (), verbose: bool = True) -> Dict[str, Any]:
    """Evaluate ``method`` on the test pairs and write ``<out>/metrics.json`` (and images); returns its dict.

    ``seed=None`` evaluates the dataset's fixed pair list when it has one; a seed draws the pairs
    (and, for the synthetic set, generates the split) with it. ``checkpoint`` may be missing for
    the no-learning methods when it is the shipped default.
    """
    from hogan.apps.common import load_inference
    from hogan.data.factory import build_frame_dataset
    from hogan.inference import DEFAULT_CHECKPOINT
    from hogan.metrics.evaluate import choose_pairs, evaluate, make_protocol, summary_lines

    need_g = method == "hogan"
    if not need_g and checkpoint == DEFAULT_CHECKPOINT and not os.path.isfile(checkpoint):
        checkpoint = None
    cfg, data_seed = resolve_test_config(checkpoint, config, data, seed, overrides)
    base = build_frame_dataset(cfg.data, split=split)
    pairs, pairs_label = choose_pairs(base, data_seed, num_pairs, use_fixed=seed is None)
    model = load_inference(checkpoint, device=device, config=cfg, method=method, base=base)
    protocol = make_protocol(cfg.data.name, split, cfg.data.image_size, len(pairs), pairs_label, data_seed)
    result = evaluate(lambda batch: model.generate(batch, method=method), base, pairs, out,
                      protocol=protocol, method=method, batch_size=batch_size, write_images=write_images,
                      device=device, checkpoint=checkpoint if need_g else None,
                      data_config=cfg.to_dict()["data"], progress=verbose)
    if verbose:
        for line in summary_lines(result):
            print(line)
        where = f"and {len(pairs)} pairs of images to {os.path.join(out, 'images')}" if write_images else \
            f"({len(pairs)} pairs, no images)"
        print(f"[hogan] wrote {os.path.join(out, 'metrics.json')} {where}")
    return result
