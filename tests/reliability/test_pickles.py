"""Every data pickle is untrusted: HO-3D meta, synthetic frame meta, pose-transfer meta, MANO.

A real malicious pickle (its ``__reduce__`` runs ``touch MARKER`` under plain ``pickle.load``) is
refused everywhere with ``UnsafeFileError`` naming the file and the global, and the marker never
appears; truncated pickles and metas with a missing key or a NaN are ``DataError`` naming the file
(and the key); the pose-transfer CLI turns each into one ``error:`` line, exit status 2, before
anything is written. The files themselves are left untouched (nothing is lost).
"""
from __future__ import annotations

import os
import pickle
import shutil
import subprocess
import sys

import numpy as np
import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
for sub in ("data", "hand"):
    if os.path.join(ROOT, "tests", sub) not in sys.path:
        sys.path.insert(0, os.path.join(ROOT, "tests", sub))

from fixtures import (MALICIOUS_GLOBAL, make_ho3d_fixture, make_mano_dir, malicious_pickle_bytes,  # noqa: E402
                      read_ho3d_meta, write_ho3d_meta)

from hogan.data.ho3d import HO3DDataset, load_ho3d_meta  # noqa: E402
from hogan.data.synthetic import SyntheticConfig, SyntheticDataset, generate_synthetic  # noqa: E402
from hogan.hand.mano import read_mano_pkl  # noqa: E402
from hogan.utils.errors import DataError, UnsafeFileError  # noqa: E402
from conftest import snapshot_files

TINY = dict(seed=2, image_size=32, num_train_sequences=1, num_test_sequences=1, frames_per_sequence=2,
            texture_size=64, obj_max_faces=600, num_test_pairs=2)


def _env():
    return dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))


@pytest.fixture(scope="module")
def ho3d(tmp_path_factory):
    base = tmp_path_factory.mktemp("ho3d")
    make_ho3d_fixture(base / "HO3D_v3")
    make_mano_dir(base / "mano", sides=("right",))
    return {"root": base / "HO3D_v3", "mano_dir": base / "mano"}


@pytest.fixture
def ho3d_copy(ho3d, tmp_path):
    root = tmp_path / "HO3D_v3"
    shutil.copytree(ho3d["root"], root)
    return root


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    root = str(tmp_path_factory.mktemp("syn") / "set")
    generate_synthetic(SyntheticConfig(**TINY), root, progress=False)
    return root


@pytest.fixture
def synthetic_copy(synthetic, tmp_path):
    root = str(tmp_path / "set")
    shutil.copytree(synthetic, root)
    return root


_snapshot = snapshot_files


def _assert_refused(err, path):
    msg = str(err.value)
    assert isinstance(err.value, UnsafeFileError) and isinstance(err.value, pickle.UnpicklingError)
    assert str(path) in msg, msg
    assert MALICIOUS_GLOBAL in msg, msg


def _good_meta(z=0.5):
    """A valid pose-transfer meta (OpenCV frame, the object at depth ``z``)."""
    return {"handPose": np.zeros(48, np.float32), "handBeta": np.zeros(10, np.float32),
            "handTrans": np.array([0.0, 0.0, z], np.float32), "objRot": np.zeros(3, np.float32),
            "objTrans": np.array([0.0, 0.0, z], np.float32), "objName": "soup_can",
            "camMat": np.array([[70.0, 0, 32], [0, 70.0, 32], [0, 0, 1]], np.float32)}


# ------------------------------------------------------------------------------------------
# The payload is real


def test_the_payload_really_runs_code_under_plain_pickle(tmp_path):
    """Control: without the allow-list this file would run code (so the refusals below mean it)."""
    marker = tmp_path / "MARKER"
    obj = pickle.loads(malicious_pickle_bytes(marker))
    assert marker.exists() and obj["handPose"] == 0  # os.system's exit status replaced the value


# ------------------------------------------------------------------------------------------
# HO-3D meta


def test_malicious_ho3d_meta_is_refused_at_construction(ho3d, ho3d_copy, tmp_path):
    marker = tmp_path / "MARKER"
    path = ho3d_copy / "train" / "MC1" / "meta" / "0000.pkl"
    path.write_bytes(malicious_pickle_bytes(marker))
    before = _snapshot(ho3d_copy)
    with pytest.raises(UnsafeFileError) as err:
        HO3DDataset(ho3d_copy, mano_dir=ho3d["mano_dir"])
    _assert_refused(err, path)
    with pytest.raises(UnsafeFileError) as err:
        load_ho3d_meta(path)
    _assert_refused(err, path)
    assert not marker.exists()
    assert _snapshot(ho3d_copy) == before


def test_malicious_ho3d_meta_is_refused_when_read_for_a_sample(ho3d, ho3d_copy, tmp_path):
    ds = HO3DDataset(ho3d_copy, mano_dir=ho3d["mano_dir"], sequences=["MC1"])
    marker = tmp_path / "MARKER"
    path = ho3d_copy / "train" / "MC1" / "meta" / "0001.pkl"
    path.write_bytes(malicious_pickle_bytes(marker, key="camMat"))
    with pytest.raises(UnsafeFileError) as err:
        ds[ds.index_of("MC1", "0001")]
    _assert_refused(err, path)
    assert not marker.exists()
    assert ds[ds.index_of("MC1", "0000")]["obj_name"] == "003_cracker_box"  # the other frame still reads


def test_truncated_ho3d_meta_names_the_file(ho3d, ho3d_copy):
    path = ho3d_copy / "train" / "MC1" / "meta" / "0001.pkl"
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(DataError) as err:
        HO3DDataset(ho3d_copy, mano_dir=ho3d["mano_dir"])
    assert str(path) in str(err.value) and "truncated" in str(err.value)
    assert path.read_bytes() == data[: len(data) // 2]


@pytest.mark.parametrize("key, bad, expect", [
    ("handPose", None, "missing"),  # the key removed
    ("objTrans", np.array([0.1, np.nan, -0.5]), "non-finite"),
    ("handJoints3D", np.full((21, 3), np.inf), "non-finite"),
    ("handBeta", np.zeros(9), "shape (10,)"),
])
def test_bad_ho3d_meta_names_the_file_and_the_key(ho3d, ho3d_copy, key, bad, expect):
    path = ho3d_copy / "train" / "ABF10" / "meta" / "0001.pkl"
    meta = read_ho3d_meta(path)
    if bad is None:
        del meta[key]
    else:
        meta[key] = bad
    write_ho3d_meta(path, meta)
    with pytest.raises(DataError) as err:
        HO3DDataset(ho3d_copy, mano_dir=ho3d["mano_dir"])
    msg = str(err.value)
    assert str(path) in msg and repr(key) in msg and expect in msg, msg
    assert isinstance(err.value, ValueError)  # existing `except ValueError` code keeps working


# ------------------------------------------------------------------------------------------
# Synthetic frame meta


def test_malicious_synthetic_meta_is_refused(synthetic_copy, tmp_path):
    ds = SyntheticDataset(synthetic_copy, "train")
    seq, fid = ds.frame_ids()[0]
    path = os.path.join(synthetic_copy, "train", seq, "meta", fid + ".pkl")
    marker = tmp_path / "MARKER"
    with open(path, "wb") as fh:
        fh.write(malicious_pickle_bytes(marker))
    with pytest.raises(UnsafeFileError) as err:
        ds[0]
    _assert_refused(err, path)
    assert not marker.exists()
    assert ds[1]["frame"] == ds.frame_ids()[1][1]  # the rest of the set is intact


def test_truncated_and_bad_synthetic_meta_name_the_file_and_key(synthetic, synthetic_copy):
    ds = SyntheticDataset(synthetic_copy, "test")
    seq, fid = ds.frame_ids()[0]
    path = os.path.join(synthetic_copy, "test", seq, "meta", fid + ".pkl")
    with open(path, "rb") as fh:
        good = fh.read()
    with open(path, "wb") as fh:
        fh.write(good[:-7])
    with pytest.raises(DataError) as err:
        ds[0]
    assert path in str(err.value)
    meta = pickle.loads(good)
    meta["handTrans"] = np.array([np.nan, 0, 0], np.float32)
    with open(path, "wb") as fh:
        fh.write(pickle.dumps(meta, protocol=4))
    with pytest.raises(DataError) as err:
        ds[0]
    assert path in str(err.value) and "'handTrans'" in str(err.value) and "non-finite" in str(err.value)
    del meta["camMat"]
    with open(path, "wb") as fh:
        fh.write(pickle.dumps(meta, protocol=4))
    with pytest.raises(DataError) as err:
        ds[0]
    assert path in str(err.value) and "'camMat'" in str(err.value) and "missing" in str(err.value)
    with open(path, "wb") as fh:  # a valid file again: the sample is the original one
        fh.write(good)
    ref = SyntheticDataset(synthetic, "test")[0]
    assert all((ds[0][k] == ref[k]).all() for k in ("image", "hand_pose", "K", "mask_hand"))


# ------------------------------------------------------------------------------------------
# pose_transfer --source-meta / --target-meta


def _pose_transfer_inputs(tmp_path):
    import cv2

    image = tmp_path / "src.png"
    cv2.imwrite(str(image), np.full((64, 64, 3), 128, np.uint8))
    good = tmp_path / "good.pkl"
    good.write_bytes(pickle.dumps(_good_meta(), protocol=2))
    return image, good


def test_malicious_pose_transfer_meta_is_refused(tmp_path):
    from hogan.apps.pose_transfer import main

    image, good = _pose_transfer_inputs(tmp_path)
    marker = tmp_path / "MARKER"
    evil = tmp_path / "evil.pkl"
    evil.write_bytes(malicious_pickle_bytes(marker))
    out = tmp_path / "out"
    for args in (["--source-meta", str(evil), "--target-meta", str(good)],
                 ["--source-meta", str(good), "--target-meta", str(good), str(evil)]):
        with pytest.raises(UnsafeFileError) as err:
            main(["--out", str(out), "--source-image", str(image), *args])
        _assert_refused(err, evil)
    assert not marker.exists() and not out.exists()


def test_pose_transfer_cli_refuses_a_malicious_meta_in_one_line(tmp_path):
    image, good = _pose_transfer_inputs(tmp_path)
    marker = tmp_path / "MARKER"
    evil = tmp_path / "evil.pkl"
    evil.write_bytes(malicious_pickle_bytes(marker))
    out = tmp_path / "out"
    res = subprocess.run([sys.executable, "-m", "hogan.apps.pose_transfer", "--out", str(out), "--source-image",
                          str(image), "--source-meta", str(evil), "--target-meta", str(good)],
                         cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=300)
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1 and lines[0].startswith("error:"), res.stderr
    assert str(evil) in lines[0] and MALICIOUS_GLOBAL in lines[0]
    assert not marker.exists() and not out.exists()


@pytest.mark.parametrize("change, key, expect", [
    (lambda m: m.pop("handBeta"), "handBeta", "missing"),
    (lambda m: m.__setitem__("handPose", np.full(48, np.nan)), "handPose", "non-finite"),
    (lambda m: m.__setitem__("objRot", np.eye(3) * 2), "objRot", "not a rotation"),
    (lambda m: m.__setitem__("objTrans", np.array([0.0, 0.0, -0.5])), "objTrans", "behind the camera"),
])
def test_bad_pose_transfer_meta_names_the_file_and_key(tmp_path, change, key, expect):
    from hogan.apps.pose_transfer import _load_meta, main

    image, good = _pose_transfer_inputs(tmp_path)
    assert _load_meta(str(good))["objRot"].shape == (3, 3)  # the good file passes
    meta = _good_meta()
    change(meta)
    bad = tmp_path / "bad.pkl"
    bad.write_bytes(pickle.dumps(meta, protocol=2))
    out = tmp_path / "out"
    with pytest.raises(DataError) as err:
        main(["--out", str(out), "--source-image", str(image), "--source-meta", str(good), "--target-meta", str(bad)])
    msg = str(err.value)
    assert str(bad) in msg and repr(key) in msg and expect in msg, msg
    assert not out.exists()


def test_truncated_pose_transfer_meta_names_the_file(tmp_path):
    from hogan.apps.pose_transfer import main

    image, good = _pose_transfer_inputs(tmp_path)
    bad = tmp_path / "cut.pkl"
    bad.write_bytes(good.read_bytes()[:40])
    with pytest.raises(DataError) as err:
        main(["--out", str(tmp_path / "out"), "--source-image", str(image), "--source-meta", str(bad),
              "--target-meta", str(good)])
    assert str(bad) in str(err.value)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("fps", ["0", "-2", "nan"])
def test_pose_transfer_fps_must_be_positive_before_any_work(tmp_path, fps):
    out = tmp_path / "out"
    res = subprocess.run([sys.executable, "-m", "hogan.apps.pose_transfer", "--fps", fps, "--frames", "2",
                          "--out", str(out)], cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=300)
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2, res.stderr
    assert len(lines) == 1 and lines[0].startswith("error:") and "--fps" in lines[0], res.stderr
    assert not out.exists()  # nothing was written (the model was not even loaded)


def test_pose_transfer_fps_in_process(tmp_path):
    from hogan.apps.pose_transfer import run
    from hogan.utils.errors import ConfigError

    with pytest.raises(ConfigError, match="--fps"):
        run("no-such-checkpoint.pt", str(tmp_path / "out"), fps=0)  # checked before the checkpoint is read
    with pytest.raises(ConfigError, match="--frames"):
        run("no-such-checkpoint.pt", str(tmp_path / "out"), frames=0)
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------------------------------
# MANO


def test_malicious_mano_pickle_is_refused(ho3d, tmp_path):
    marker = tmp_path / "MARKER"
    mano_dir = tmp_path / "mano"
    mano_dir.mkdir()
    path = mano_dir / "MANO_RIGHT.pkl"
    path.write_bytes(malicious_pickle_bytes(marker, key="shapedirs"))
    with pytest.raises(UnsafeFileError) as err:
        read_mano_pkl(path)
    _assert_refused(err, path)
    assert "MANO" in str(err.value)
    with pytest.raises(UnsafeFileError) as err:  # the HO-3D train split reads MANO at construction
        HO3DDataset(ho3d["root"], mano_dir=mano_dir)
    _assert_refused(err, path)
    assert not marker.exists()
    ds = HO3DDataset(ho3d["root"], mano_dir=mano_dir, need_hand=False)  # object-only use never reads it
    assert not marker.exists() and ds.has_hand_pose is False


def test_truncated_mano_pickle_names_the_file(ho3d, tmp_path):
    path = tmp_path / "MANO_RIGHT.pkl"
    data = (ho3d["mano_dir"] / "MANO_RIGHT.pkl").read_bytes()
    path.write_bytes(data[: len(data) // 3])
    with pytest.raises(DataError) as err:
        read_mano_pkl(path)
    assert str(path) in str(err.value) and "not a readable MANO pickle" in str(err.value)
