"""Checkpoints and run folders: untrusted files are refused, run folders never lose data.

Each test sets up the real situation (a malicious ``.pt``, a truncated checkpoint, a second run
into a used folder, weights that blow up) and checks the one clear message and that nothing was
executed, lost or half-written.
"""
import hashlib
import json
import os
import subprocess
import sys

import pytest
import torch

from hogan.config import load_config
from hogan.training import NonFiniteLossError, Trainer
from hogan.training.checkpoint import (checkpoint_files, load_export, read_payload, resolve_resume,
                                       save_checkpoint)
from hogan.utils.errors import CheckpointError, ConfigError, UnsafeFileError

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TINY = os.path.join(ROOT, "configs", "synthetic_tiny.yaml")


def tiny(out_dir, *extra):
    return load_config(TINY, [f"train.out_dir={out_dir}", "data.num_workers=0", *extra])


def folder_digest(folder):
    """sha256 of every file (name and bytes) below ``folder``: equal digests = nothing changed."""
    h = hashlib.sha256()
    for base, _, files in sorted(os.walk(folder)):
        for name in sorted(files):
            path = os.path.join(base, name)
            h.update(os.path.relpath(path, folder).encode())
            h.update(open(path, "rb").read())
    return h.hexdigest()


class _Marker:
    """Unpickling this calls ``open(path, "w")``: a real payload that leaves a file behind if it runs."""

    def __init__(self, path):
        self.path = path

    def __reduce__(self):
        return (open, (self.path, "w"))


@pytest.fixture(scope="module")
def run4(tmp_path_factory, synthetic_cache):
    """A finished 4-step tiny run with a checkpoint every step (keep_last 3)."""
    out = tmp_path_factory.mktemp("run4") / "run"
    Trainer(tiny(out, "train.max_steps=4", "train.ckpt_every=1"), progress=False).fit()
    return out


def _copy(src, dst):
    import shutil

    shutil.copytree(src, dst)
    return dst


def test_a_malicious_checkpoint_is_refused_and_runs_nothing(tmp_path, run4):
    marker = tmp_path / "MARKER"
    export = torch.load(run4 / "export.pt", weights_only=True)
    export["objects"] = [_Marker(str(marker))]
    evil = tmp_path / "evil.pt"
    torch.save(export, evil)
    with pytest.raises(UnsafeFileError, match=r"evil.pt: refusing to load it: it holds the global .*open"):
        load_export(str(evil))
    assert not marker.exists()
    # The command-line tools say it in one line and exit 2, and nothing runs either.
    env = dict(os.environ, OMP_NUM_THREADS="1")
    res = subprocess.run([sys.executable, os.path.join(ROOT, "test.py"), "--checkpoint", str(evil), "--out",
                          str(tmp_path / "res"), "--num-pairs", "1", "--no-images"], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 2, res.stderr[-2000:]
    assert [l for l in res.stderr.splitlines() if l.strip()][-1].startswith("error: ")
    assert "refusing to load" in res.stderr and "Traceback" not in res.stderr
    assert not marker.exists()
    # As a training checkpoint to resume from.
    run = _copy(run4, tmp_path / "run")
    ck = torch.load(run / "checkpoints" / "step_0000004.pt", weights_only=True)
    ck["rng"]["python"] = _Marker(str(marker))
    torch.save(ck, run / "checkpoints" / "step_0000004.pt")
    with pytest.raises(UnsafeFileError, match="step_0000004.pt: refusing"):
        Trainer(tiny(run, "train.max_steps=5"), resume=str(run / "checkpoints" / "step_0000004.pt"), progress=False)
    assert not marker.exists()


def test_checkpoints_load_with_weights_only_and_the_shipped_model_too(run4):
    for path in [p for _, p in checkpoint_files(str(run4 / "checkpoints"))] + [str(run4 / "export.pt"),
                                                                               os.path.join(ROOT, "assets", "hogan_synthetic.pt")]:
        payload = torch.load(path, weights_only=True)       # raises if anything but tensors / plain data
        assert payload["format_version"] == 2


def test_a_new_run_into_a_used_folder_refuses_and_changes_nothing(run4):
    before = folder_digest(run4)
    with pytest.raises(ConfigError, match=r"already holds a run \(checkpoints/step_0000004.pt\); continue it with "
                                          r"--resume, or give a new train.out_dir"):
        Trainer(tiny(run4, "train.max_steps=2"), progress=False)
    assert folder_digest(run4) == before


def test_a_failed_resume_writes_nothing(tmp_path, run4):
    run = _copy(run4, tmp_path / "run")
    before = folder_digest(run)
    with pytest.raises(CheckpointError, match="model.generator.sampler=attention"):
        Trainer(tiny(run, "train.max_steps=6", "model.generator.sampler=none"), resume="latest", progress=False)
    assert folder_digest(run) == before                     # config.yaml included


def test_resume_skips_a_truncated_newest_checkpoint(tmp_path, run4, caplog):
    run = _copy(run4, tmp_path / "run")
    newest = run / "checkpoints" / "step_0000004.pt"
    data = newest.read_bytes()
    newest.write_bytes(data[: len(data) // 3])
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        read_payload(str(newest))
    with caplog.at_level("WARNING", logger="hogan.train"):
        tr = Trainer(tiny(run, "train.max_steps=4"), resume="latest", progress=False)
    assert tr.state.step == 3
    assert any("skipping" in r.getMessage() and "step_0000004.pt" in r.getMessage() for r in caplog.records)
    assert newest.read_bytes() == data[: len(data) // 3]     # the bad file is left for the user to look at
    # An explicit path is read as given: an unreadable one is an error.
    with pytest.raises(CheckpointError, match="step_0000004.pt: not a readable checkpoint"):
        resolve_resume(str(run / "checkpoints"), str(newest))


def test_stale_temp_files_are_removed_at_start(tmp_path, run4):
    run = _copy(run4, tmp_path / "run")
    stale = [run / ".tmp_abcexport.pt", run / "checkpoints" / ".tmp_xyzstep_0000005.pt"]
    for p in stale:
        p.write_bytes(b"half a checkpoint")
    Trainer(tiny(run, "train.max_steps=4"), resume="latest", progress=False)
    assert not any(p.exists() for p in stale)


def test_pruning_is_by_step_number_and_never_removes_a_later_step(tmp_path):
    ck = tmp_path / "checkpoints"
    ck.mkdir()
    for step in (9_999_998, 9_999_999, 10_000_001):          # 8 digits sort before 7 by name
        (ck / f"step_{step:07d}.pt").write_bytes(b"x")
    save_checkpoint(str(ck), {"step": 10_000_000}, keep_last=2)
    names = sorted(p.name for p in ck.iterdir())
    assert names == ["latest.json", "step_10000000.pt", "step_10000001.pt", "step_9999999.pt"]
    assert json.load(open(ck / "latest.json")) == {"file": "step_10000000.pt", "step": 10_000_000}


def test_weights_that_blow_up_leave_no_bad_checkpoint_or_export(tmp_path, synthetic_cache):
    # Finite but huge weights after step 1 (lr 1e30): step 2 is non-finite, so the step-1 checkpoint
    # that led there is set aside and latest.json is removed (no checkpoint of this run trained on).
    out = tmp_path / "huge"
    tr = Trainer(tiny(out, "train.max_steps=3", "train.ckpt_every=1", "optim.lr=1e30"), progress=False)
    with pytest.raises(NonFiniteLossError, match="non-finite .* at step 2.*no checkpoint of this run"):
        tr.fit()
    assert sorted(os.listdir(out / "checkpoints")) == ["step_0000001.pt.nonfinite"]
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        Trainer(tiny(out, "train.max_steps=3"), resume="latest", progress=False)
    # One step to weights of 1e30: finite, so the step-1 checkpoint is written, but they overflow the
    # float16 export; train.py refuses to write it and exits non-zero with one line.
    env = dict(os.environ, OMP_NUM_THREADS="1")
    one = tmp_path / "one"
    res = subprocess.run([sys.executable, os.path.join(ROOT, "train.py"), "--config", TINY, "--no-progress",
                          f"train.out_dir={one}", "train.max_steps=1", "optim.lr=1e30", "data.num_workers=0"],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 2, res.stdout[-1500:] + res.stderr[-1500:]
    last = [l for l in res.stderr.splitlines() if l.strip()][-1]
    assert last.startswith("error: the exported generator weights overflow float16") and "Traceback" not in res.stderr
    assert not os.path.exists(one / "export.pt")
    [(step, path)] = checkpoint_files(str(one / "checkpoints"))
    weights = torch.load(path, weights_only=True)["generator"]
    assert step == 1 and all(torch.isfinite(v).all() for v in weights.values() if v.is_floating_point())


def test_written_files_follow_the_umask(tmp_path, run4):
    old = os.umask(0o027)
    try:
        run = _copy(run4, tmp_path / "run")
        os.unlink(run / "export.pt")
        tr = Trainer(tiny(run, "train.max_steps=5", "train.ckpt_every=1"), resume="latest", progress=False)
        tr.fit()
    finally:
        os.umask(old)
    for path in (run / "checkpoints" / "step_0000005.pt", run / "export.pt", run / "config.yaml",
                 run / "checkpoints" / "latest.json"):
        assert os.stat(path).st_mode & 0o777 == 0o640, (path, oct(os.stat(path).st_mode))
