"""MANO UV maps: the official OBJ reader, the computed xatlas atlas and the fallback logic."""
from __future__ import annotations

import os
import sys

import numpy as np
import pytest
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from mano_fixture import fake_mano_arrays, fake_mano_faces, write_fake_mano_pkl, write_fake_mano_uv_obj  # noqa: E402

from hogan.hand import uv as uvmod  # noqa: E402
from hogan.hand.mano import load_mano  # noqa: E402
from hogan.hand.uv import compute_uv_atlas, mano_uv, read_mano_uv_obj  # noqa: E402
from hogan.render import rasterize  # noqa: E402

pytest.importorskip("xatlas")


@pytest.fixture(scope="module")
def uv_obj(tmp_path_factory):
    path = tmp_path_factory.mktemp("uv") / "MANO_UV_right.obj"
    return path, write_fake_mano_uv_obj(path)


@pytest.fixture(scope="module")
def atlas():
    arrays = fake_mano_arrays()
    return arrays, compute_uv_atlas(arrays["v_template"], arrays["f"], use_cache=False)


# ------------------------------------------------------------------------------------------
# Official OBJ


def test_obj_round_trip(uv_obj):
    path, want = uv_obj
    text = path.read_text().splitlines()
    assert sum(line.startswith("v ") for line in text) == 778
    assert sum(line.startswith("vt ") for line in text) == 891
    assert sum(line.startswith("f ") for line in text) == 1538
    uvs, face_uvs, faces = read_mano_uv_obj(path, faces=torch.as_tensor(fake_mano_faces()))
    assert uvs.dtype == np.float32 and face_uvs.dtype == np.int64 and faces.dtype == np.int64
    np.testing.assert_array_equal(uvs, want["uvs"])
    np.testing.assert_array_equal(face_uvs, want["face_uvs"])
    np.testing.assert_array_equal(faces, want["faces"])
    assert uvs.shape == (891, 2) and face_uvs.max() == 890


def test_obj_faces_must_match(uv_obj):
    path, want = uv_obj
    other = want["faces"][:, [0, 2, 1]]
    with pytest.raises(ValueError, match="does not belong"):
        read_mano_uv_obj(path, faces=other)


def test_obj_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="MANO_UV_right.obj"):
        read_mano_uv_obj(tmp_path / "missing.obj")
    cases = {
        "quad": ("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nf 1/1 2/1 3/1 4/1\n", "triangles"),
        "no_vt": ("v 0 0 0\nv 1 0 0\nv 1 1 0\nvt 0 0\nf 1 2 3\n", "no UV index"),
        "range": ("v 0 0 0\nv 1 0 0\nv 1 1 0\nvt 0 0\nf 1/1 2/2 3/1\n", "out of range"),
        "uv01": ("v 0 0 0\nv 1 0 0\nv 1 1 0\nvt 0 1.5\nf 1/1 2/1 3/1\n", "[0, 1]"),
    }
    for name, (text, expect) in cases.items():
        path = tmp_path / f"{name}.obj"
        path.write_text(text)
        with pytest.raises(ValueError) as err:
            read_mano_uv_obj(path)
        assert expect in str(err.value) and str(path) in str(err.value), name


def test_obj_negative_indices_and_comments(tmp_path):
    path = tmp_path / "tri.obj"
    path.write_text("# c\no tri\nv 0 0 0\nv 1 0 0\nv 1 1 0\nvn 0 0 1\nvt 0 0\nvt 1 0\nvt 1 1\n\n"
                    "s off\nf -3/-3/1 -2/-2/1 -1/-1/1\n")
    uvs, face_uvs, faces = read_mano_uv_obj(path)
    assert faces.tolist() == [[0, 1, 2]] and face_uvs.tolist() == [[0, 1, 2]]
    assert uvs.tolist() == [[0, 0], [1, 0], [1, 1]]


# ------------------------------------------------------------------------------------------
# Computed atlas


def _coverage_ratio(uvs, face_uvs, size=256):
    """Covered texels / summed triangle areas in texels; < 1 where charts overlap."""
    px = np.concatenate([uvs[:, :1] * size, (1.0 - uvs[:, 1:]) * size, np.ones((len(uvs), 1))], axis=1)
    frags = rasterize(torch.as_tensor(px[None], dtype=torch.float64), torch.as_tensor(face_uvs),
                      (size, size), perspective_correct=False)
    tri = px[face_uvs][:, :, :2]
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum()
    return int(frags.mask.sum()) / area


def test_atlas_is_valid_and_without_overlap(atlas):
    arrays, (uvs, face_uvs) = atlas
    faces = arrays["f"].astype(np.int64)
    assert uvs.dtype == np.float32 and face_uvs.dtype == np.int64
    assert face_uvs.shape == faces.shape and uvs.shape[0] >= 778 and face_uvs.max() == len(uvs) - 1
    assert uvs.min() >= 0.0 and uvs.max() <= 1.0
    assert uvs.min() >= 0.01 - 1e-6 and uvs.max() <= 0.99 + 1e-6  # the padding
    # Each UV vertex belongs to exactly one mesh vertex (a seam splits vertices, never merges them).
    owner = np.full(len(uvs), -1)
    owner[face_uvs.ravel()] = faces.ravel()
    assert np.array_equal(owner[face_uvs], faces)
    ratio = _coverage_ratio(uvs, face_uvs)
    assert abs(ratio - 1.0) < 0.03, ratio


def test_overlap_check_detects_overlap(atlas):
    # Negative control for the coverage test: the same charts drawn twice on top of each other.
    _, (uvs, face_uvs) = atlas
    doubled = np.concatenate([face_uvs, face_uvs[:, [0, 2, 1]]])
    assert _coverage_ratio(uvs, doubled) < 0.6


def test_atlas_is_deterministic(atlas):
    arrays, (uvs, face_uvs) = atlas
    again = compute_uv_atlas(torch.as_tensor(arrays["v_template"]), torch.as_tensor(arrays["f"].astype(np.int64)),
                             use_cache=False)
    np.testing.assert_array_equal(again[0], uvs)
    np.testing.assert_array_equal(again[1], face_uvs)


def test_atlas_cache(atlas, tmp_path, monkeypatch):
    arrays, (uvs, face_uvs) = atlas
    first = compute_uv_atlas(arrays["v_template"], arrays["f"], cache_dir=tmp_path)
    files = os.listdir(tmp_path)
    assert len(files) == 1 and files[0].endswith(".npz")
    np.testing.assert_array_equal(first[0], uvs)

    def no_compute(*args, **kwargs):
        raise AssertionError("the cache was not used")

    monkeypatch.setattr(uvmod, "_run_xatlas", no_compute)
    hit = compute_uv_atlas(arrays["v_template"], arrays["f"], cache_dir=tmp_path)
    np.testing.assert_array_equal(hit[0], uvs)
    np.testing.assert_array_equal(hit[1], face_uvs)
    with pytest.raises(AssertionError, match="cache"):  # other vertices, other key
        compute_uv_atlas(arrays["v_template"] * 1.01, arrays["f"], cache_dir=tmp_path)


def test_atlas_input_errors():
    v = np.zeros((4, 3))
    with pytest.raises(ValueError, match="faces"):
        compute_uv_atlas(v, np.array([[0, 1, 4]]), use_cache=False)
    with pytest.raises(ValueError, match="verts"):
        compute_uv_atlas(np.zeros((4, 2)), np.array([[0, 1, 2]]), use_cache=False)
    with pytest.raises(ValueError, match="padding"):
        compute_uv_atlas(v, np.array([[0, 1, 2]]), padding=0.3, use_cache=False)


# ------------------------------------------------------------------------------------------
# mano_uv: prefer the official file, fall back to the atlas


@pytest.fixture(scope="module")
def layer(tmp_path_factory):
    path = tmp_path_factory.mktemp("mano_uv") / "MANO_RIGHT.pkl"
    write_fake_mano_pkl(path, with_chumpy_objects=False)
    return load_mano(path)


def test_mano_uv_prefers_the_obj(layer, uv_obj, tmp_path, monkeypatch):
    path, want = uv_obj
    uvs, face_uvs = mano_uv(layer, uv_obj_path=path)
    np.testing.assert_array_equal(uvs, want["uvs"])
    np.testing.assert_array_equal(face_uvs, want["face_uvs"])
    monkeypatch.setenv("HOGAN_MANO_DIR", str(path.parent))  # found by name under the MANO folder
    np.testing.assert_array_equal(mano_uv(layer)[1], want["face_uvs"])
    with pytest.raises(FileNotFoundError):
        mano_uv(layer, uv_obj_path=tmp_path / "MANO_UV_right.obj")


def test_mano_uv_falls_back_to_the_atlas(layer, tmp_path, monkeypatch):
    monkeypatch.delenv("HOGAN_MANO_DIR", raising=False)
    uvs, face_uvs = mano_uv(layer, cache_dir=tmp_path)
    want = compute_uv_atlas(layer.v_template, layer.faces, use_cache=False)
    np.testing.assert_array_equal(uvs, want[0])
    np.testing.assert_array_equal(face_uvs, want[1])
    with pytest.raises(ValueError, match="verts"):
        mano_uv(layer.faces)
