"""The synthetic set's cache is safe: concurrent creation, umask modes, corrupt files named, CLI errors.

* two real processes creating the same cache at once both succeed and see the same dataset (one
  generates, the other waits on the lock and uses it); with locking unavailable, a process whose
  copy loses the rename race uses the finished one and leaves no temporary folder behind;
* the folders and files of a generated set have the modes the user's umask gives;
* a corrupt or truncated PNG names the file (it used to say "missing image or segmentation");
* ``python -m hogan.data.synthetic`` prints a mistake as one ``error:`` line, exit status 2.
"""
from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys
import textwrap

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))

from hogan.data.synthetic import SyntheticConfig, SyntheticDataset, ensure_synthetic, generate_synthetic  # noqa: E402
from hogan.data.synthetic import dataset as syn_dataset  # noqa: E402
from hogan.utils.errors import DataError, MissingFileError  # noqa: E402
from conftest import snapshot_files

TINY = dict(seed=2, image_size=32, num_train_sequences=1, num_test_sequences=1, frames_per_sequence=2,
            texture_size=64, obj_max_faces=600, num_test_pairs=2)


def _env():
    return dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))


_files = snapshot_files


def _modes(root):
    """``{relative path: permission bits}`` of ``root`` itself and everything under it."""
    out = {".": stat.S_IMODE(os.stat(root).st_mode)}
    for d, dirs, names in os.walk(root):
        for n in dirs + names:
            p = os.path.join(d, n)
            out[os.path.relpath(p, root)] = stat.S_IMODE(os.stat(p).st_mode)
    return out


def _assert_modes(root, umask):
    modes = _modes(root)
    for rel, mode in modes.items():
        want = (0o777 if os.path.isdir(os.path.join(root, rel)) else 0o666) & ~umask
        assert mode == want, f"{rel}: {oct(mode)}, expected {oct(want)} for umask {oct(umask)}"
    return modes


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The tiny set generated through the cache with umask 0o022: ``(cache_root, dataset root)``."""
    cache = str(tmp_path_factory.mktemp("cache_ref"))
    old = os.umask(0o022)
    try:
        root = ensure_synthetic(SyntheticConfig(**TINY), cache, progress=False)
    finally:
        os.umask(old)
    return cache, root


def test_created_folders_and_files_follow_the_umask(reference):
    cache, root = reference
    modes = _assert_modes(root, 0o022)
    assert modes["."] == 0o755  # the renamed temporary folder is not private (mkdtemp's 0o700)
    assert modes[os.path.join("train", "T0000", "meta", "0000.pkl")] == 0o644
    lock = os.path.join(cache, f".synthetic_{SyntheticConfig(**TINY).digest()}.lock")
    assert stat.S_IMODE(os.stat(lock).st_mode) == 0o644
    assert not [n for n in os.listdir(cache) if n.startswith(".tmp_synthetic_")]


_CHILD = textwrap.dedent("""
    import json, logging, os, sys, time
    os.umask(0o027)
    from hogan.data.synthetic import SyntheticConfig, SyntheticDataset, ensure_synthetic
    cache, me, other, tiny = sys.argv[1], sys.argv[2], sys.argv[3], json.loads(sys.argv[4])
    records = []
    class Keep(logging.Handler):
        def emit(self, record):
            records.append(record.getMessage())
    logging.getLogger("hogan.data").addHandler(Keep())
    logging.getLogger("hogan.data").setLevel(logging.INFO)
    open(me, "w").close()
    deadline = time.time() + 120
    while not os.path.exists(other) and time.time() < deadline:  # start together
        time.sleep(0.01)
    root = ensure_synthetic(SyntheticConfig(**tiny), cache, progress=False)
    ds = SyntheticDataset(root, "train")
    print(json.dumps({"root": root, "frames": ds.frame_ids(), "obj": ds[0]["obj_name"],
                      "generated": any(m.startswith("generating") for m in records)}))
""")


def test_two_processes_create_the_same_cache_at_once(reference, tmp_path):
    cache = str(tmp_path / "cache")
    script = tmp_path / "child.py"
    script.write_text(_CHILD)
    ready = [str(tmp_path / "ready0"), str(tmp_path / "ready1")]
    procs = [subprocess.Popen([sys.executable, str(script), cache, ready[i], ready[1 - i], json.dumps(TINY)],
                              cwd=ROOT, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for i in range(2)]
    results = []
    for p in procs:
        out, err = p.communicate(timeout=600)
        assert p.returncode == 0, err
        results.append(json.loads(out.strip().splitlines()[-1]))
    a, b = results
    assert a["root"] == b["root"] and a["frames"] == b["frames"] and a["obj"] == b["obj"]
    assert sorted(r["generated"] for r in results) == [False, True]  # one generated, the other waited
    # The same dataset as a generation on its own, no temporary copies left, modes from umask 0o027.
    assert _files(a["root"]) == _files(reference[1])
    assert [n for n in os.listdir(cache) if not n.startswith(".synthetic_")] == [os.path.basename(a["root"])]
    _assert_modes(a["root"], 0o027)


def test_losing_the_rename_race_uses_the_finished_copy(reference, tmp_path, monkeypatch):
    """Without a lock (e.g. a file system without flock), the process whose copy finishes second
    finds the folder complete when renaming: it discards its copy and uses the existing one."""
    import contextlib

    cfg = SyntheticConfig(**TINY)
    cache = str(tmp_path / "cache")
    root = os.path.join(cache, f"synthetic_{cfg.digest()}")
    real = syn_dataset._generate_sequence

    def other_process_finishes_meanwhile(ctx, cfg_, rng, folder):
        if not os.path.exists(root):
            shutil.copytree(reference[1], root)
        return real(ctx, cfg_, rng, folder)

    monkeypatch.setattr(syn_dataset, "_cache_lock", lambda path: contextlib.nullcontext())
    monkeypatch.setattr(syn_dataset, "_generate_sequence", other_process_finishes_meanwhile)
    assert ensure_synthetic(cfg, cache, progress=False) == root
    assert os.listdir(cache) == [os.path.basename(root)]  # the temporary copy is gone
    assert _files(root) == _files(reference[1])
    # generate_synthetic (an explicit --out) never adopts a folder it did not make.
    out = str(tmp_path / "explicit" / "set")

    def appears_meanwhile(ctx, cfg_, rng, folder):
        os.makedirs(os.path.join(out, "other"), exist_ok=True)
        return real(ctx, cfg_, rng, folder)

    monkeypatch.setattr(syn_dataset, "_generate_sequence", appears_meanwhile)
    with pytest.raises(FileExistsError, match="appeared while"):
        generate_synthetic(cfg, out, progress=False)
    assert os.listdir(os.path.dirname(out)) == ["set"] and os.listdir(out) == ["other"]


def test_a_cache_folder_of_another_digest_is_a_clear_error(reference, tmp_path):
    cfg = SyntheticConfig(**TINY)
    cache = str(tmp_path / "cache")
    root = os.path.join(cache, f"synthetic_{cfg.digest()}")
    shutil.copytree(reference[1], root)
    info = os.path.join(root, "info.json")
    doc = json.load(open(info))
    doc["digest"] = "0123456789ab"
    with open(info, "w") as fh:
        json.dump(doc, fh)
    with pytest.raises(DataError, match="digest 0123456789ab"):
        ensure_synthetic(cfg, cache, progress=False)
    with open(info, "w") as fh:
        fh.write('{"digest": ')  # truncated
    with pytest.raises(DataError) as err:
        ensure_synthetic(cfg, cache, progress=False)
    assert info in str(err.value)
    assert os.path.isfile(os.path.join(root, "test_pairs.json"))  # nothing was removed


@pytest.mark.parametrize("kind", ["rgb", "seg"])
def test_a_corrupt_png_names_the_file(reference, tmp_path, kind):
    root = str(tmp_path / "set")
    shutil.copytree(reference[1], root)
    ds = SyntheticDataset(root, "train")
    seq, fid = ds.frame_ids()[0]
    path = os.path.join(root, "train", seq, kind, fid + ".png")
    with open(path, "rb") as fh:
        data = fh.read()
    with open(path, "wb") as fh:
        fh.write(data[: len(data) // 2])  # truncated in the middle of the image data
    with pytest.raises(DataError) as err:
        ds[0]
    msg = str(err.value)
    assert path in msg and "missing" not in msg, msg
    assert ds[1]["image"].shape == (3, 32, 32)  # the other frame still reads
    os.remove(path)
    with pytest.raises(MissingFileError) as err:
        ds[0]
    assert path in str(err.value)


def test_synthetic_cli_error_is_one_line(tmp_path):
    out = tmp_path / "exists"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    res = subprocess.run([sys.executable, "-m", "hogan.data.synthetic", "--out", str(out), "--image-size", "32"],
                         cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=300)
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1 and lines[0].startswith("error:"), res.stderr
    assert str(out) in lines[0] and "already exists" in lines[0]
    assert os.listdir(out) == ["keep.txt"] and (out / "keep.txt").read_text() == "mine"
    assert os.listdir(tmp_path) == ["exists"]  # no temporary folder left
    res = subprocess.run([sys.executable, "-m", "hogan.data.synthetic", "--out", str(tmp_path / "x"),
                          "--image-size", "8"], cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=300)
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1 and "image_size must be >= 16" in lines[0], res.stderr
    assert not (tmp_path / "x").exists()
