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
import logging
import os
import random
import re
from typing import Any, Dict, List, Optional, Tuple

import numpy as np
import torch

from hogan.config import ExperimentConfig
from hogan.utils.errors import CheckpointError
from hogan.utils.io import atomic_torch_save, atomic_write_bytes

__all__ = ["CHECKPOINT_FORMAT", "EXPORT_FORMAT", "upgrade", "read_payload", "read_config", "checkpoint_payload",
           "checkpoint_files", "save_checkpoint", "point_latest_at", "resolve_resume", "check_resumable",
           "non_finite_entries", "existing_run", "remove_stale_temp_files", "export_payload", "load_export",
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
        CheckpointError: not a hogan file, or written by a newer version of this format.
    """
    fmt = payload.get("format") if isinstance(payload, dict) else None
    if fmt not in _KINDS:
        raise CheckpointError(f"{where} is neither a hogan export nor a hogan checkpoint (format {fmt!r})")
    version = payload.get("format_version")
    if version == _KINDS[fmt]:
        return payload
    if version != 1:
        raise CheckpointError(f"{where} is a {fmt} of format version {version!r}; this version of hogan reads "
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


def _numpy_rng_globals():
    """The numpy globals a format-1 checkpoint's pickled NumPy RNG state (an ndarray of uint32) needs."""
    import numpy as np

    core = getattr(np, "_core", None)
    multiarray = getattr(core, "multiarray", None) if core is not None else None
    multiarray = multiarray if multiarray is not None else np.core.multiarray
    allowed = [multiarray._reconstruct, np.ndarray, np.dtype]
    dtypes = getattr(np, "dtypes", None)
    if dtypes is not None:
        allowed.append(dtypes.UInt32DType)
    return allowed


def _torch_load(path: str, map_location="cpu", mmap: bool = False) -> Dict[str, Any]:
    """``torch.load(path, weights_only=True)``: tensors and plain Python data only.

    Format-1 training checkpoints also hold the NumPy RNG state as an ndarray; its numpy globals
    (array reconstruction, ``ndarray``, ``dtype``, ``UInt32DType``) are allow-listed for them, and
    nothing else. A file that needs any other object is refused before it is built.

    Raises:
        MissingFileError: no such file.
        UnsafeFileError: the file references a global outside the allow-list (the message names it).
        CheckpointError: the file is not a readable ``torch.save`` archive (truncated, corrupt).
    """
    import pickle

    from hogan.utils.errors import MissingFileError, UnsafeFileError

    if not os.path.isfile(path):
        raise MissingFileError(f"checkpoint {path} not found (train one with `python train.py`, or use the shipped "
                               f"assets/hogan_synthetic.pt)")
    try:
        with torch.serialization.safe_globals(_numpy_rng_globals()):
            return torch.load(path, map_location=map_location, weights_only=True, mmap=mmap)
    except pickle.UnpicklingError as exc:
        text = str(exc)
        marker = "Unsupported global: GLOBAL "
        name = text.split(marker, 1)[1].split()[0] if marker in text else None
        if name is not None or "weights_only" in text.lower() or "Weights only" in text:
            raise UnsafeFileError(f"{path}: refusing to load it: it holds "
                                  f"{f'the global {name!r}' if name else 'objects'} besides tensors and plain data "
                                  f"(a hogan checkpoint or export never does; the file was not written by hogan or "
                                  f"was altered to run code when loaded)") from None
        raise CheckpointError(f"{path}: not a readable checkpoint ({text.splitlines()[0][:200]}); the file is "
                              f"truncated or corrupt") from None
    except (RuntimeError, EOFError, OSError, ValueError) as exc:
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(exc).__name__}: "
                              f"{str(exc).splitlines()[0][:200] if str(exc) else ''}); the file is truncated or "
                              f"corrupt") from None


def read_payload(path: str, map_location="cpu", mmap: bool = False) -> Dict[str, Any]:
    """The payload of a checkpoint or export file of any supported version, upgraded (see :func:`upgrade`).
    ``mmap`` maps the tensors from the file instead of reading them (for callers that need only the
    plain fields)."""
    return upgrade(_torch_load(path, map_location, mmap), where=path)


def read_config(path: str) -> ExperimentConfig:
    """The resolved experiment config a checkpoint or export file was trained with."""
    return ExperimentConfig.from_dict(read_payload(path, mmap=True)["config"])


# ----------------------------------------------------------------------------------------------
# RNG state

def rng_state() -> Dict[str, Any]:
    """The Python, NumPy, torch CPU and (when available) CUDA RNG states, as tensors and plain data
    (so that a checkpoint loads with ``weights_only=True``): Python's state as nested lists of
    ints, NumPy's MT19937 key as an int64 tensor plus its position and Gaussian cache."""
    py_version, py_state, py_gauss = random.getstate()
    np_name, np_keys, np_pos, np_has_gauss, np_cached = np.random.get_state()
    state = {"python": [int(py_version), [int(v) for v in py_state], py_gauss],
             "numpy": {"bit_generator": str(np_name), "keys": torch.from_numpy(np.asarray(np_keys, dtype=np.int64)),
                       "pos": int(np_pos), "has_gauss": int(np_has_gauss), "cached_gaussian": float(np_cached)},
             "torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: Dict[str, Any]) -> None:
    """Restore what :func:`rng_state` returned (also the format-1 layout with pickled NumPy state);
    the CUDA part only where CUDA is available."""
    py = state["python"]
    random.setstate((int(py[0]), tuple(int(v) for v in py[1]), py[2]))
    npst = state["numpy"]
    if isinstance(npst, dict):
        keys = npst["keys"].numpy() if isinstance(npst["keys"], torch.Tensor) else np.asarray(npst["keys"])
        np.random.set_state((npst["bit_generator"], keys.astype(np.uint32), npst["pos"], npst["has_gauss"],
                             npst["cached_gaussian"]))
    else:
        np.random.set_state(npst)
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


_STEP_FILE = re.compile(r"^step_(\d+)\.pt$")


def checkpoint_files(ckpt_dir: str) -> List[Tuple[int, str]]:
    """``[(step, path)]`` of the ``step_XXXXXXX.pt`` files in ``ckpt_dir``, by step (oldest first)."""
    if not os.path.isdir(ckpt_dir):
        return []
    found = []
    for name in os.listdir(ckpt_dir):
        m = _STEP_FILE.match(name)
        if m:
            found.append((int(m.group(1)), os.path.join(ckpt_dir, name)))
    return sorted(found)


def save_checkpoint(ckpt_dir: str, payload: Dict[str, Any], keep_last: int) -> str:
    """Write ``ckpt_dir/step_XXXXXXX.pt`` and ``latest.json`` atomically, then prune.

    Pruning is by step number and only among checkpoints *older* than this one: the newest
    ``keep_last`` of those up to this step are kept, and a checkpoint of a later step (left by a
    run that was resumed from an earlier one) is never deleted.
    """
    step = int(payload["step"])
    name = f"step_{step:07d}.pt"
    path = os.path.join(ckpt_dir, name)
    atomic_torch_save(payload, path)
    atomic_write_bytes(os.path.join(ckpt_dir, "latest.json"), json.dumps({"file": name, "step": step}).encode())
    upto = [p for s, p in checkpoint_files(ckpt_dir) if s <= step]
    for old in upto[:-keep_last]:
        os.unlink(old)
    return path


def point_latest_at(ckpt_dir: str, path: Optional[str]) -> None:
    """Rewrite ``latest.json`` to name ``path`` (a checkpoint in ``ckpt_dir``), or remove it when None."""
    latest = os.path.join(ckpt_dir, "latest.json")
    if path is None:
        if os.path.exists(latest):
            os.unlink(latest)
        return
    m = _STEP_FILE.match(os.path.basename(path))
    atomic_write_bytes(latest, json.dumps({"file": os.path.basename(path), "step": int(m.group(1)) if m else None}).encode())


def resolve_resume(ckpt_dir: str, resume: str, warn=None) -> Tuple[str, Dict[str, Any]]:
    """The checkpoint ``--resume`` names, read: ``(path, upgraded payload)``.

    ``resume`` is a file path (read as is: an unreadable file is an error), or ``"latest"``: the
    file ``latest.json`` names, then every ``step_*.pt`` from the newest step down; an unreadable
    one (truncated, corrupt) is skipped with a warning through ``warn`` (default: the
    ``hogan.train`` logger) and the newest readable one is taken.

    Raises:
        MissingFileError: no such file / no checkpoint in ``ckpt_dir``.
        CheckpointError: ``"latest"`` and no checkpoint there is readable.
    """
    from hogan.utils.errors import MissingFileError

    if resume != "latest":
        if not os.path.isfile(resume):
            raise MissingFileError(f"--resume {resume}: no such checkpoint file")
        return resume, read_payload(resume)
    warn = warn or logging.getLogger("hogan.train").warning
    candidates: List[str] = []
    latest = os.path.join(ckpt_dir, "latest.json")
    if os.path.isfile(latest):
        try:
            with open(latest) as fh:
                candidates.append(os.path.join(ckpt_dir, json.load(fh)["file"]))
        except (ValueError, KeyError, TypeError, OSError):
            warn(f"{latest} is unreadable; looking for the newest readable checkpoint instead")
    candidates += [p for _, p in reversed(checkpoint_files(ckpt_dir)) if p not in candidates]
    if not candidates:
        raise MissingFileError(f"--resume: no checkpoint in {ckpt_dir} (no latest.json, no step_*.pt); start the run "
                               f"without --resume")
    skipped = []
    for path in candidates:
        if not os.path.isfile(path):
            skipped.append(f"{os.path.basename(path)} (missing)")
            continue
        try:
            payload = read_payload(path)
        except CheckpointError as exc:
            warn(f"skipping {path}: {exc}")
            skipped.append(os.path.basename(path))
            continue
        if skipped:
            warn(f"resuming from {path}, the newest readable checkpoint (skipped: {', '.join(skipped)})")
        return path, payload
    raise CheckpointError(f"--resume: no readable checkpoint in {ckpt_dir} (tried {', '.join(skipped)})")


def non_finite_entries(state: Dict[str, torch.Tensor]) -> List[str]:
    """Names of the floating-point tensors of a state dict that hold NaN or infinity."""
    return [k for k, v in state.items() if isinstance(v, torch.Tensor) and v.is_floating_point()
            and not bool(torch.isfinite(v).all())]


def existing_run(out_dir: str) -> Optional[str]:
    """What in ``out_dir`` shows that it holds a training run (checkpoints, ``latest.json``,
    ``export.pt`` or ``stats.jsonl``), or None for a new / empty folder."""
    ckpts = checkpoint_files(os.path.join(out_dir, "checkpoints"))
    if ckpts:
        return os.path.relpath(ckpts[-1][1], out_dir)
    for rel in (os.path.join("checkpoints", "latest.json"), "export.pt", "stats.jsonl"):
        if os.path.exists(os.path.join(out_dir, rel)):
            return rel
    return None


def remove_stale_temp_files(*folders: str) -> List[str]:
    """Delete the ``.tmp_*`` files an interrupted atomic write left in ``folders``; returns them."""
    removed = []
    for folder in folders:
        if not os.path.isdir(folder):
            continue
        for name in os.listdir(folder):
            path = os.path.join(folder, name)
            if name.startswith(".tmp_") and os.path.isfile(path):
                os.unlink(path)
                removed.append(path)
    return removed


def _override_text(value: Any) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if value is None:
        return "null"
    return json.dumps(value) if isinstance(value, (list, dict)) else str(value)


def check_resumable(ck: Dict[str, Any], path: str, cfg: ExperimentConfig, world_size: int, generator_keys
                    ) -> Dict[str, Any]:
    """Check that the (upgraded) checkpoint payload ``ck`` read from ``path`` can continue the run of
    ``cfg``; returns ``ck``.

    Args:
        ck: the payload (:func:`read_payload` / :func:`resolve_resume`).
        path: where it was read (for messages).
        cfg: the resolved config of the run that resumes.
        world_size: its number of processes.
        generator_keys: the state-dict keys of the generator ``cfg`` builds.

    Raises:
        CheckpointError: not a checkpoint; trained with another model config (the message lists
            the overrides that restore it); written by another number of processes; generator
            weights of another layout; non-finite weights.
    """
    if ck["format"] != "hogan-checkpoint":
        raise CheckpointError(f"{path} is an inference export, not a training checkpoint: it cannot be resumed")
    stored, now = ck["config"]["model"], cfg.to_dict()["model"]
    changed = [(f"model.{part}.{k}", stored[part].get(k), v) for part in ("generator", "discriminator")
               for k, v in now[part].items() if stored[part].get(k) != v]
    if changed:
        was = ", ".join(f"{k}: {o!r} then, {n!r} now" for k, o, n in changed)
        fix = " ".join(f"{k}={_override_text(o)}" for k, o, _ in changed)
        note = " (converted from format 1)" if ck.get("upgraded_from") else ""
        raise CheckpointError(f"{path}{note} was trained with another model config than this run's ({was}); to resume "
                         f"it, add the overrides: {fix}")
    if ck.get("world_size", 1) != world_size:
        raise CheckpointError(f"{path} was written by {ck.get('world_size')} processes; resume with the same number")
    have, want = set(ck["generator"]), set(generator_keys)
    if have != want:
        raise CheckpointError(f"{path}: its generator weights do not fit the generator this version builds from the "
                         f"same model config (missing {sorted(want - have)[:5]}, unexpected "
                         f"{sorted(have - want)[:5]}); it was probably written by an older version — with "
                         f"model.generator.refine_coarse=false if it predates that option")
    bad = non_finite_entries(ck["generator"]) + non_finite_entries(ck["discriminator"])
    if bad:
        raise CheckpointError(f"{path} holds non-finite weights ({', '.join(bad[:3])}); resume from an earlier "
                              f"checkpoint (--resume PATH)")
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
    bad = non_finite_entries(payload["generator"])
    if bad:
        raise CheckpointError(f"{path}: the generator holds non-finite weights ({', '.join(bad[:3])}); it cannot "
                              f"generate images — use an earlier checkpoint")
    gcfg = ExperimentConfig.from_dict(payload["config"]).model.generator
    gen = build_generator(gcfg)
    gen.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in payload["generator"].items()})
    info = {"config": payload["config"], "objects": payload.get("objects"), "step": payload.get("step")}
    return gen.to(device).eval(), info


def export_checkpoint(checkpoint: str, out: str, half: bool = True) -> str:
    """Turn a training checkpoint (any supported version) into an export file at ``out`` (atomic)."""
    ck = read_payload(checkpoint)
    if ck["format"] != "hogan-checkpoint":
        raise CheckpointError(f"{checkpoint} is not a hogan training checkpoint")
    payload = export_payload(ck["config"], ck["generator"], ck["step"], None, half)
    bad = non_finite_entries(payload["generator"])
    if bad:
        raise CheckpointError(f"{checkpoint}: the exported generator weights are not finite ({', '.join(bad[:3])})"
                              + ("; they overflow float16: use --float32" if half else ""))
    atomic_torch_save(payload, out)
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

    from hogan.utils.cli import run_cli

    sys.exit(run_cli(main))
