"""YCB-Video model loading on a fixture written in the real file syntax."""
import os
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh
from PIL import Image

from hogan.objects import (
    DEXYCB_OBJECTS, DEXYCB_YCB_CLASSES, HO3D_OBJECTS, HOGAN_HO3D_OBJECTS, YCB_ROOT_ENV,
    generate_procedural_object, load_object, load_ycb_object, load_ycb_points, save_ycb_object,
)

H = 0.05  # half side of the fixture cube, metres
CUBE_V = [(-H, -H, -H), (H, -H, -H), (H, H, -H), (-H, H, -H), (-H, -H, H), (H, -H, H), (H, H, H), (-H, H, H)]
# Outward triangles (1-based, as in the file).
CUBE_F = [(1, 4, 3), (1, 3, 2), (5, 6, 7), (5, 7, 8), (1, 2, 6), (1, 6, 5),
          (4, 8, 7), (4, 7, 3), (1, 5, 8), (1, 8, 4), (2, 3, 7), (2, 7, 6)]
# 14 texture coordinates (a cube net needs 14) and the vt index of every face corner.
CUBE_VT = [(0.25, 0.0), (0.5, 0.0), (0.0, 1 / 3), (0.25, 1 / 3), (0.5, 1 / 3), (0.75, 1 / 3), (1.0, 1 / 3),
           (0.0, 2 / 3), (0.25, 2 / 3), (0.5, 2 / 3), (0.75, 2 / 3), (1.0, 2 / 3), (0.25, 1.0), (0.5, 1.0)]
CUBE_FT = [(4, 1, 2), (4, 2, 5), (9, 10, 14), (9, 14, 13), (4, 5, 10), (4, 10, 9),
           (3, 8, 9), (3, 9, 4), (6, 11, 12), (6, 12, 7), (5, 6, 11), (5, 11, 10)]
TEX = np.array([[[255, 0, 0], [0, 255, 0], [0, 0, 255]],
                [[10, 20, 30], [200, 100, 50], [255, 255, 255]]], dtype=np.uint8)  # 2 x 3, row 0 = top
POINTS = np.array([[0.01, 0.02, 0.03], [-0.04, 0.0, 0.05], [0.05, -0.05, 0.0]])


def _write_fixture(folder: Path, scale: float = 1.0, texture: bool = True) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    lines = ["# Fixture in the layout of YCB-Video textured_simple.obj", "mtllib ./textured_simple.obj.mtl"]
    lines += [f"v {x * scale:.6f} {y * scale:.6f} {z * scale:.6f}" for x, y, z in CUBE_V]
    lines += [f"vn {x / H:.6f} {y / H:.6f} {z / H:.6f}" for x, y, z in CUBE_V]
    lines += [f"vt {u:.6f} {v:.6f}" for u, v in CUBE_VT]
    lines.append("usemtl material_0")
    lines += [f"f {a}/{ta}/{a} {b}/{tb}/{b} {c}/{tc}/{c}" for (a, b, c), (ta, tb, tc) in zip(CUBE_F, CUBE_FT)]
    (folder / "textured_simple.obj").write_text("\n".join(lines) + "\n")
    (folder / "textured_simple.obj.mtl").write_text(
        "newmtl material_0\nKa 0.2 0.2 0.2\nKd 0.8 0.8 0.8\nmap_Kd texture_map.png\n")
    if texture:
        Image.fromarray(TEX).save(folder / "texture_map.png")
    np.savetxt(folder / "points.xyz", POINTS, fmt="%.6f")
    return folder


@pytest.fixture
def ycb_root(tmp_path):
    _write_fixture(tmp_path / "models" / "061_foam_brick")
    return tmp_path


def test_fixture_loads_with_known_values(ycb_root):
    m = load_ycb_object("061_foam_brick", root=ycb_root)
    assert m.name == "061_foam_brick"
    assert m.num_verts == 8 and m.num_faces == 12  # trimesh's per-UV split vertices merged back
    assert m.uvs.shape[0] == 14
    tm = trimesh.Trimesh(m.verts.double().numpy(), m.faces.numpy(), process=False)
    assert tm.is_watertight and tm.volume == pytest.approx(0.1 ** 3, rel=1e-5)
    # Metres, positions as written.
    np.testing.assert_allclose(m.verts.numpy().min(0), [-H] * 3, atol=1e-7)
    np.testing.assert_allclose(m.verts.numpy().max(0), [H] * 3, atol=1e-7)
    # Every face corner keeps the file's position and its own vt (seams kept via face_uvs).
    fv = m.face_vertex_coords().double().numpy()
    fu = m.face_uv_coords().double().numpy()
    np.testing.assert_allclose(fv, np.array(CUBE_V)[np.array(CUBE_F) - 1], atol=1e-7)
    np.testing.assert_allclose(fu, np.array(CUBE_VT)[np.array(CUBE_FT) - 1], atol=1e-6)
    assert fu[2, 2].tolist() == pytest.approx([0.5, 1.0])
    # Texture: (3, H, W) float in [0, 1], row 0 = top row of the PNG.
    assert m.texture.shape == (3, 2, 3)
    assert m.texture[:, 0, 0].tolist() == [1.0, 0.0, 0.0]
    np.testing.assert_allclose(m.texture[:, 1, 1].numpy(), np.array([200, 100, 50]) / 255.0, atol=1e-7)
    # The convention of sample_texture: v = 1 is the top row.
    top_left = m.sample_texture(torch.tensor([[1 / 6, 0.75]]), mode="nearest")[0]
    assert top_left.tolist() == [1.0, 0.0, 0.0]
    pts = load_ycb_points("061_foam_brick", root=ycb_root)
    assert pts.dtype == torch.float32 and pts.shape == (3, 3)
    np.testing.assert_allclose(pts.numpy(), POINTS, atol=1e-6)


def test_root_forms_and_env_var(ycb_root, monkeypatch):
    by_folder = load_ycb_object(ycb_root / "models" / "061_foam_brick")
    by_models = load_ycb_object("061_foam_brick", root=ycb_root / "models")
    monkeypatch.setenv(YCB_ROOT_ENV, str(ycb_root))
    by_env = load_ycb_object("061_foam_brick")
    via_dispatch = load_object("061_foam_brick")
    for m in (by_models, by_env, via_dispatch):
        assert torch.equal(m.faces, by_folder.faces) and torch.equal(m.verts, by_folder.verts)


def test_texture_resize(ycb_root):
    m = load_ycb_object("061_foam_brick", root=ycb_root, texture_size=8)
    assert m.texture.shape == (3, 8, 8)


def test_missing_files_name_the_path(ycb_root, tmp_path, monkeypatch):
    folder = ycb_root / "models" / "061_foam_brick"
    with pytest.raises(FileNotFoundError) as info:
        load_ycb_object("003_cracker_box", root=ycb_root)
    msg = str(info.value)
    assert str(ycb_root / "models" / "003_cracker_box") in msg and "YCB-Video" in msg
    os.remove(folder / "texture_map.png")
    with pytest.raises(FileNotFoundError, match="missing YCB model file") as info:
        load_ycb_object("061_foam_brick", root=ycb_root)
    assert str(folder / "texture_map.png") in str(info.value)
    os.remove(folder / "textured_simple.obj")
    with pytest.raises(FileNotFoundError) as info:
        load_ycb_object(folder)
    assert str(folder / "textured_simple.obj") in str(info.value)
    with pytest.raises(FileNotFoundError, match="points.xyz|does not exist"):
        load_ycb_points(tmp_path / "nowhere" / "x")
    monkeypatch.delenv(YCB_ROOT_ENV, raising=False)
    with pytest.raises(FileNotFoundError, match=YCB_ROOT_ENV):
        load_ycb_object("061_foam_brick")


def test_millimetre_models_rejected(tmp_path):
    folder = _write_fixture(tmp_path / "models" / "bop_like", scale=1000.0)
    with pytest.raises(ValueError, match="metres"):
        load_ycb_object(folder)


def test_object_lists():
    assert len(DEXYCB_YCB_CLASSES) == 21 and DEXYCB_YCB_CLASSES[1] == "002_master_chef_can"
    assert DEXYCB_YCB_CLASSES[21] == "061_foam_brick" and DEXYCB_YCB_CLASSES[14] == "025_mug"
    assert len(DEXYCB_OBJECTS) == 20 and "051_large_clamp" not in DEXYCB_OBJECTS
    assert len(HO3D_OBJECTS) == 10 and set(HO3D_OBJECTS) <= set(DEXYCB_YCB_CLASSES.values())
    assert len(HOGAN_HO3D_OBJECTS) == 9 and "019_pitcher_base" not in HOGAN_HO3D_OBJECTS


def test_save_and_load_round_trip_with_decimation(tmp_path):
    m = generate_procedural_object("mug")
    save_ycb_object(m, tmp_path / "models" / "025_mug", num_points=50)
    back = load_ycb_object("025_mug", root=tmp_path)
    assert torch.equal(back.faces, m.faces)
    assert torch.allclose(back.verts, m.verts, atol=1e-8)
    assert torch.allclose(back.face_uv_coords(), m.face_uv_coords(), atol=1e-7)
    assert torch.equal(back.texture, m.texture)
    assert load_ycb_points("025_mug", root=tmp_path).shape == (50, 3)
    small = load_ycb_object("025_mug", root=tmp_path, max_faces=1000)
    assert small.num_faces <= 1000
