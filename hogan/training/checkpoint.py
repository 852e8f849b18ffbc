"""The one owner of the checkpoint and export file formats: save, load, export, load_export, convert.

Two kinds of file, both a ``torch.save``'d dict with ``format`` and ``format_version``:

- **checkpoint** (``format = "hogan-checkpoint"``, ``runs/<run>/checkpoints/step_XXXXXXX.pt``):
  everything needed to continue a run exactly: the resolved experiment ``config`` (every field,
  see :mod:`hogan.config`), ``step`` / ``epoch`` / ``pos`` (samples of this rank consumed in the
  epoch), ``world_size``, ``generator`` / ``discriminator`` / ``opt_g`` / ``opt_d`` state dicts,
  the RNG states (``rng``) and ``param_counts``. ``latest.json`` next to them names the newest.
- **export** (``format = "hogan-export"``, ``runs/<run>/export.pt``, the shipped
  ``assets/hogan_synthetic.pt``): what inference needs: the resolved ``config``, the
  ``generator`` weights (float16 unless ``train.export_half=false``), ``step`` and ``objects``
  (the surface-atlas object order it was trained with, or None).

Format 2 (this version) stores the generator's config once, inside ``config.model.generator``.
Format 1 (earlier versions) stored the experiment config as written (``{preset: cpu}``) plus a
second, resolved ``generator_config``; :func:`upgrade` turns a format-1 payload into format 2
(fields the old file lacks take their defaults, which are the official forms) and every reader
here accepts both. ``python -m hogan.training.checkpoint convert OLD.pt NEW.pt`` rewrites a file
in the current format.
"""
from __future__ import annotations

import copy
import json
import os
import random
from typing import Any, Dict, Tuple

import numpy as np
import torch

from hogan.config import ExperimentConfig
from hogan.utils.io import atomic_torch_save, atomic_write_bytes

__all__ = ["CHECKPOINT_FORMAT", "EXPORT_FORMAT", "upgrade", "read_payload", "read_config", "checkpoint_payload",
           "save_checkpoint", "resolve_resume", "load_checkpoint", "export_payload", "load_export",
           "export_checkpoint", "convert_file", "rng_state", "set_rng_state"]

CHECKPOINT_FORMAT = 2
EXPORT_FORMAT = 2
_KINDS = {"hogan-checkpoint": CHECKPOINT_FORMAT, "hogan-export": EXPORT_FORMAT}


# ----------------------------------------------------------------------------------------------
# reading any version

def upgrade(payload: Dict[str, Any], where: str = "payload") -> Dict[str, Any]:
    """A checkpoint / export payload in the current format (a shallow copy when it is converted).

    Format 1 -> 2: ``config.model.generator`` becomes the recorded ``generator_config`` (or, for
    the oldest files without one, what the stored model config resolves to now), the whole config
    is resolved (:meth:`ExperimentConfig.from_dict`), ``generator_config`` is dropped and
    ``upgraded_from = 1`` is set.

    Raises:
        ValueError: not a hogan file, or written by a newer version of this format.
    """
    fmt = payload.get("format") if isinstance(payload, dict) else None
    if fmt not in _KINDS:
        raise ValueError(f"{where} is neither a hogan export nor a hogan checkpoint (format {fmt!r})")
    version = payload.get("format_version")
    if version == _KINDS[fmt]:
        return payload
    if version != 1:
        raise ValueError(f"{where} is a {fmt} of format version {version!r}; this version of hogan reads "
                         f"versions 1-{_KINDS[fmt]} (update hogan to read it)")
    out = dict(payload)
    cfg = copy.deepcopy(payload.get("config") or {})
    if payload.get("generator_config") is not None:
        cfg.setdefault("model", {})["generator"] = dict(payload["generator_config"])
    out["config"] = ExperimentConfig.from_dict(cfg).to_dict()
    out.pop("generator_config", None)
    out["format_version"] = _KINDS[fmt]
    out["upgraded_from"] = 1
    return out


def _torch_load(path: str, map_location="cpu") -> Dict[str, Any]:
    if not os.path.isfile(path):
        raise FileNotFoundError(f"checkpoint {path} not found (train one with `python train.py`, or use the shipped "
                                f"assets/hogan_synthetic.pt)")
    return torch.load(path, map_location=map_location, weights_only=False)


def read_payload(path: str, map_location="cpu") -> Dict[str, Any]:
    """The payload of a checkpoint or export file of any supported version, upgraded (see :func:`upgrade`)."""
    return upgrade(_torch_load(path, map_location), where=path)


def read_config(path: str) -> ExperimentConfig:
    """The resolved experiment config a checkpoint or export file was trained with."""
    return ExperimentConfig.from_dict(read_payload(path)["config"])


# ----------------------------------------------------------------------------------------------
# RNG state

def rng_state() -> Dict[str, Any]:
    """The Python, NumPy, torch CPU and (when available) CUDA RNG states."""
    state = {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: Dict[str, Any]) -> None:
    """Restore what :func:`rng_state` returned (the CUDA part only where CUDA is available)."""
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


# ----------------------------------------------------------------------------------------------
# checkpoints

def checkpoint_payload(cfg: ExperimentConfig, *, step: int, epoch: int, pos: int, world_size: int,
                       generator: torch.nn.Module, discriminator: torch.nn.Module, opt_g, opt_d,
                       param_counts: Dict[str, int]) -> Dict[str, Any]:
    """The dict a training checkpoint holds (see the module docstring); RNG states are taken now."""
    import hogan

    return {
        "format": "hogan-checkpoint", "format_version": CHECKPOINT_FORMAT, "hogan_version": hogan.__version__,
        "config": cfg.to_dict(), "step": int(step), "epoch": int(epoch), "pos": int(pos), "world_size": int(world_size),
        "generator": generator.state_dict(), "discriminator": discriminator.state_dict(),
        "opt_g": opt_g.state_dict(), "opt_d": opt_d.state_dict(), "rng": rng_state(), "param_counts": param_counts,
    }


def save_checkpoint(ckpt_dir: str, payload: Dict[str, Any], keep_last: int) -> str:
    """Write ``ckpt_dir/step_XXXXXXX.pt`` and ``latest.json`` atomically; keep the newest ``keep_last``."""
    name = f"step_{payload['step']:07d}.pt"
    path = os.path.join(ckpt_dir, name)
    atomic_torch_save(payload, path)
    atomic_write_bytes(os.path.join(ckpt_dir, "latest.json"), json.dumps({"file": name, "step": payload["step"]}).encode())
    kept = sorted(f for f in os.listdir(ckpt_dir) if f.startswith("step_") and f.endswith(".pt"))
    for old in kept[:-keep_last]:
        os.unlink(os.path.join(ckpt_dir, old))
    return path


def resolve_resume(ckpt_dir: str, resume: str) -> str:
    """The checkpoint file ``--resume`` names: a path, or ``"latest"`` (``ckpt_dir/latest.json``)."""
    if resume != "latest":
        if not os.path.isfile(resume):
            raise FileNotFoundError(f"--resume {resume}: no such checkpoint file")
        return resume
    latest = os.path.join(ckpt_dir, "latest.json")
    if not os.path.isfile(latest):
        raise FileNotFoundError(f"--resume latest: no checkpoint in {ckpt_dir} (no latest.json)")
    with open(latest) as fh:
        return os.path.join(ckpt_dir, json.load(fh)["file"])


def _override_text(value: Any) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if value is None:
        return "null"
    return json.dumps(value) if isinstance(value, (list, dict)) else str(value)


def load_checkpoint(path: str, cfg: ExperimentConfig, world_size: int, generator_keys, map_location="cpu"
                    ) -> Dict[str, Any]:
    """Read a training checkpoint to resume the run of ``cfg`` and check that it fits.

    Args:
        path: the checkpoint (any supported format version).
        cfg: the resolved config of the run that resumes.
        world_size: its number of processes.
        generator_keys: the state-dict keys of the generator ``cfg`` builds.

    Returns:
        The upgraded payload.

    Raises:
        ValueError: not a checkpoint; trained with another model config (the message lists the
            overrides that restore it); written by another number of processes; generator
            weights of another layout.
    """
    ck = read_payload(path, map_location)
    if ck["format"] != "hogan-checkpoint":
        raise ValueError(f"{path} is an inference export, not a training checkpoint: it cannot be resumed")
    stored, now = ck["config"]["model"], cfg.to_dict()["model"]
    changed = [(f"model.{part}.{k}", stored[part].get(k), v) for part in ("generator", "discriminator")
               for k, v in now[part].items() if stored[part].get(k) != v]
    if changed:
        was = ", ".join(f"{k}: {o!r} then, {n!r} now" for k, o, n in changed)
        fix = " ".join(f"{k}={_override_text(o)}" for k, o, _ in changed)
        note = " (converted from format 1)" if ck.get("upgraded_from") else ""
        raise ValueError(f"{path}{note} was trained with another model config than this run's ({was}); to resume "
                         f"it, add the overrides: {fix}")
    if ck.get("world_size", 1) != world_size:
        raise ValueError(f"{path} was written by {ck.get('world_size')} processes; resume with the same number")
    have, want = set(ck["generator"]), set(generator_keys)
    if have != want:
        raise ValueError(f"{path}: its generator weights do not fit the generator this version builds from the "
                         f"same model config (missing {sorted(want - have)[:5]}, unexpected "
                         f"{sorted(have - want)[:5]}); it was probably written by an older version — with "
                         f"model.generator.refine_coarse=false if it predates that option")
    return ck


# ----------------------------------------------------------------------------------------------
# exports

def export_payload(cfg_dict: Dict[str, Any], generator_state: Dict[str, torch.Tensor], step: int,
                   objects=None, half: bool = True) -> Dict[str, Any]:
    """The dict an export file holds: resolved config, generator weights (CPU; floats in float16
    when ``half``), step and the atlas object order (or None)."""
    import hogan

    state = {k: (v.half() if half and v.is_floating_point() else v).detach().cpu() for k, v in generator_state.items()}
    return {"format": "hogan-export", "format_version": EXPORT_FORMAT, "hogan_version": hogan.__version__,
            "config": cfg_dict, "generator": state, "step": int(step),
            "objects": None if objects is None else list(objects)}


def load_export(path: str, device="cpu") -> Tuple[torch.nn.Module, Dict[str, Any]]:
    """Load the generator of an export file or of a training checkpoint (any supported version).

    Returns:
        ``(generator in eval mode, float32 weights, on device, info)`` with ``info = {"config":
        the resolved experiment config dict, "objects": the atlas object order or None, "step"}``.
    """
    from hogan.models import build_generator

    payload = read_payload(path)
    gcfg = ExperimentConfig.from_dict(payload["config"]).model.generator
    gen = build_generator(gcfg)
    gen.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in payload["generator"].items()})
    info = {"config": payload["config"], "objects": payload.get("objects"), "step": payload.get("step")}
    return gen.to(device).eval(), info


def export_checkpoint(checkpoint: str, out: str, half: bool = True) -> str:
    """Turn a training checkpoint (any supported version) into an export file at ``out`` (atomic)."""
    ck = read_payload(checkpoint)
    if ck["format"] != "hogan-checkpoint":
        raise ValueError(f"{checkpoint} is not a hogan training checkpoint")
    atomic_torch_save(export_payload(ck["config"], ck["generator"], ck["step"], None, half), out)
    return out


def convert_file(path: str, out: str) -> str:
    """Rewrite a checkpoint or export of an older format version in the current one (atomic; the
    tensors are kept as they are)."""
    atomic_torch_save(read_payload(path), out)
    return out


def main(argv=None) -> int:
    """CLI: ``python -m hogan.training.checkpoint export --checkpoint CK --out model.pt [--float32]``
    or ``python -m hogan.training.checkpoint convert OLD.pt NEW.pt``."""
    import argparse

    p = argparse.ArgumentParser(prog="python -m hogan.training.checkpoint", description=main.__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    e = sub.add_parser("export", help=export_checkpoint.__doc__)
    e.add_argument("--checkpoint", required=True)
    e.add_argument("--out", required=True)
    e.add_argument("--float32", action="store_true", help="keep float32 weights (default: float16)")
    c = sub.add_parser("convert", help=convert_file.__doc__)
    c.add_argument("src")
    c.add_argument("out")
    args = p.parse_args(argv)
    if args.command == "export":
        path = export_checkpoint(args.checkpoint, args.out, half=not args.float32)
    else:
        path = convert_file(args.src, args.out)
    print(f"[hogan] wrote {path} ({os.path.getsize(path) / 2**20:.1f} MiB)")
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
