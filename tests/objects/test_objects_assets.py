"""Cached procedural assets in assets/objects/: present, current, exact and deterministic."""
import json
import shutil

import numpy as np
import torch

from hogan.objects import generate_procedural_object, list_procedural_objects, load_procedural_object
from hogan.objects import make_assets
from hogan.objects.procedural import DEFAULT_ASSET_DIR, asset_paths, procedural_source_hash

KEYS = ("verts", "faces", "uvs", "face_uvs", "texture")


def test_shipped_assets_are_current_and_small():
    stale = make_assets.stale_assets(DEFAULT_ASSET_DIR)
    assert not stale, f"stale assets {stale}: run python -m hogan.objects.make_assets"
    total = sum(p.stat().st_size for n in list_procedural_objects() for p in asset_paths(n, DEFAULT_ASSET_DIR))
    assert total < 3 * 1024 * 1024


def test_cached_equals_generated():
    for name in list_procedural_objects():
        cached = load_procedural_object(name)
        fresh = generate_procedural_object(name)
        for key in KEYS:
            assert torch.equal(getattr(cached, key), getattr(fresh, key)), (name, key)


def test_writer_is_byte_deterministic(tmp_path):
    names = ["soup_can", "banana"]
    make_assets.write_assets(tmp_path / "a", names)
    make_assets.write_assets(tmp_path / "b", names)
    for name in names:
        for pa, pb in zip(asset_paths(name, tmp_path / "a"), asset_paths(name, tmp_path / "b")):
            assert pa.read_bytes() == pb.read_bytes()
    with np.load(asset_paths("soup_can", tmp_path / "a")[0]) as data:
        meta = json.loads(str(data["meta"]))
    assert meta["source_hash"] == procedural_source_hash() and meta["name"] == "soup_can"


def test_stale_or_tampered_cache_is_ignored(tmp_path):
    name = "ball"
    for src in asset_paths(name, DEFAULT_ASSET_DIR):
        shutil.copy(src, tmp_path / src.name)
    npz, png = asset_paths(name, tmp_path)
    with np.load(npz) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(str(arrays["meta"]))
    # Same hash but shifted vertices: the loader must use it (it trusts a matching cache) ...
    arrays["verts"] = arrays["verts"] + np.float32(0.5)
    npz.write_bytes(make_assets.npz_bytes(arrays))
    assert float(load_procedural_object(name, asset_dir=tmp_path).verts.min()) > 0.4
    # ... and must ignore it once the hash no longer matches the generator code.
    meta["source_hash"] = "0" * 64
    arrays["meta"] = np.array(json.dumps(meta))
    npz.write_bytes(make_assets.npz_bytes(arrays))
    fresh = generate_procedural_object(name)
    assert torch.equal(load_procedural_object(name, asset_dir=tmp_path).verts, fresh.verts)
    assert make_assets.stale_assets(tmp_path, [name]) == [name]
    assert make_assets.main(["--out", str(tmp_path), "--check", "--names", name]) == 1
    assert make_assets.main(["--out", str(DEFAULT_ASSET_DIR), "--check"]) == 0
