"""Procedural YCB-like objects: closed, outward, non-overlapping UV charts, informative textures."""
import math

import numpy as np
import pytest
import torch
import trimesh

from hogan.objects import (
    PROCEDURAL_OBJECTS, ObjectMesh, generate_procedural_object, list_procedural_objects, load_object,
    load_procedural_object, register_procedural,
)
from hogan.render import rasterize

NAMES = list_procedural_objects()
REQUIRED = {"cracker_box", "soup_can", "mustard_bottle", "mug", "banana", "ball"}
# Analytic volumes (m^3) of the primitives: box, cylinder, sphere.
ANALYTIC_VOLUME = {
    "cracker_box": 0.06 * 0.16 * 0.21,
    "soup_can": math.pi * 0.0335 ** 2 * 0.102,
    "ball": 4.0 / 3.0 * math.pi * 0.035 ** 3,
}


@pytest.fixture(scope="module")
def meshes():
    return {n: generate_procedural_object(n) for n in NAMES}


def _trimesh(m):
    return trimesh.Trimesh(m.verts.double().numpy(), m.faces.numpy(), process=False)


def test_registry_contents_and_errors():
    assert REQUIRED <= set(NAMES) and NAMES == sorted(PROCEDURAL_OBJECTS)
    with pytest.raises(KeyError, match="soup_can"):
        generate_procedural_object("no_such_object")
    with pytest.raises(ValueError, match="already registered"):
        register_procedural("soup_can")(lambda res, size: None)
    with pytest.raises(ValueError, match="resolution"):
        generate_procedural_object("ball", resolution=0.0)
    with pytest.raises(ValueError, match="texture_size"):
        generate_procedural_object("ball", texture_size=8)
    with pytest.raises(ValueError, match="max_faces"):
        load_procedural_object("ball", max_faces=2)


@pytest.mark.parametrize("name", NAMES)
def test_closed_outward_surface(meshes, name):
    m = meshes[name]
    tm = _trimesh(m)
    assert tm.is_watertight and tm.is_winding_consistent
    # Genus 0 everywhere except the mug, whose handle makes a torus-like surface.
    assert tm.euler_number == (0 if name == "mug" else 2)
    assert tm.volume > 0  # outward normals
    assert 500 <= m.num_faces <= 3000
    ext = tm.extents
    assert ext.max() <= 0.25 + 1e-6 and ext.max() >= 0.05
    np.testing.assert_allclose(0.5 * (tm.bounds[0] + tm.bounds[1]), 0.0, atol=1e-6)
    if name in ANALYTIC_VOLUME:
        assert tm.volume == pytest.approx(ANALYTIC_VOLUME[name], rel=0.02)


@pytest.mark.parametrize("name", NAMES)
def test_uvs_in_range_and_not_mirrored(meshes, name):
    m = meshes[name]
    uv = m.uvs.double()
    assert float(uv.min()) >= 0.0 and float(uv.max()) <= 1.0
    fu = m.face_uv_coords().double()
    area = (fu[:, 1, 0] - fu[:, 0, 0]) * (fu[:, 2, 1] - fu[:, 0, 1]) - (fu[:, 1, 1] - fu[:, 0, 1]) * (fu[:, 2, 0] - fu[:, 0, 0])
    # Faces are wound outward, so a positive UV area means the texture is seen un-mirrored from outside.
    assert (area > 0).all()


def _uv_cover(m, size, near_first):
    """Rasterize the UV triangles into a size x size image; depth orders faces by index."""
    fu = m.face_uv_coords().double().reshape(-1, 2)
    nf = m.num_faces
    order = torch.arange(nf, dtype=torch.float64) / nf
    z = (1.0 + order) if near_first else (2.0 - order)
    # An odd offset keeps pixel centres off the (shared) chart edges.
    x = fu[:, 0] * size + 0.1234
    y = (1.0 - fu[:, 1]) * size + 0.0567
    verts = torch.stack([x, y, z.repeat_interleave(3)], -1)[None]
    faces = torch.arange(3 * nf).reshape(nf, 3)
    return rasterize(verts, faces, (size, size), perspective_correct=False).pix_to_face[0]


def _uv_overlap(m, size=512):
    """(texels covered by two or more faces, texels covered, summed UV triangle area in texels)."""
    lo_first, hi_first = _uv_cover(m, size, True), _uv_cover(m, size, False)
    assert torch.equal(lo_first >= 0, hi_first >= 0)
    fu = m.face_uv_coords().double() * size
    area = 0.5 * ((fu[:, 1, 0] - fu[:, 0, 0]) * (fu[:, 2, 1] - fu[:, 0, 1])
                  - (fu[:, 1, 1] - fu[:, 0, 1]) * (fu[:, 2, 0] - fu[:, 0, 0])).abs()
    # With opposite depth orders a texel covered by two faces reports two different faces.
    return int((lo_first != hi_first).sum()), int((lo_first >= 0).sum()), float(area.sum())


@pytest.mark.parametrize("name", NAMES)
def test_uv_islands_do_not_overlap(meshes, name):
    overlap, covered, area = _uv_overlap(meshes[name])
    assert overlap == 0
    assert covered == pytest.approx(area, rel=0.02)


def test_uv_overlap_check_detects_shared_texels(meshes):
    m = meshes["soup_can"]
    doubled = ObjectMesh(m.name, m.verts, torch.cat([m.faces, m.faces]), m.uvs,
                         torch.cat([m.face_uvs, m.face_uvs]), m.texture)
    overlap, covered, area = _uv_overlap(doubled)
    assert overlap >= 0.95 * covered and area == pytest.approx(2 * covered, rel=0.02)


@pytest.mark.parametrize("name", NAMES)
def test_texture_round_trip_at_uv_centroids(meshes, name):
    m = meshes[name]
    idx = torch.linspace(0, m.num_faces - 1, 64).long()
    uv = m.face_uv_coords()[idx].mean(1).double()  # (64, 2)
    got = m.sample_texture(uv.float()).double()
    # Independent bilinear lookup at pixel (x, y) = (u W, (1 - v) H), texel centres at +0.5.
    tex = m.texture.double().permute(1, 2, 0).numpy()
    h, w = tex.shape[:2]
    x = uv[:, 0].numpy() * w - 0.5
    y = (1.0 - uv[:, 1].numpy()) * h - 0.5
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]

    def at(yy, xx):
        return tex[np.clip(yy, 0, h - 1), np.clip(xx, 0, w - 1)]

    want = (at(y0, x0) * (1 - fx) * (1 - fy) + at(y0, x0 + 1) * fx * (1 - fy)
            + at(y0 + 1, x0) * (1 - fx) * fy + at(y0 + 1, x0 + 1) * fx * fy)
    np.testing.assert_allclose(got.numpy(), want, atol=1e-5)


@pytest.mark.parametrize("name", NAMES)
def test_texture_is_informative(meshes, name):
    tex = (meshes[name].texture * 255).round().to(torch.int64)
    assert tex.float().std() > 40
    colours = torch.unique(tex[0] * 65536 + tex[1] * 256 + tex[2])
    assert colours.numel() > 100
    # Asymmetric: mirroring the atlas left-right or top-bottom changes a large part of it.
    for dim in (1, 2):
        flipped = torch.flip(tex, dims=[dim])
        assert (tex - flipped).abs().sum(0).gt(60).float().mean() > 0.2


def _surface_colour(m, face_mask, samples=7):
    """Mean texture colour over barycentric samples of the selected faces."""
    fu = m.face_uv_coords()[face_mask].double()
    ws = torch.tensor([(i, j, samples - i - j) for i in range(samples + 1) for j in range(samples + 1 - i)],
                      dtype=torch.float64) / samples
    uv = torch.einsum("sk,fkd->fsd", ws, fu).reshape(-1, 2)
    return m.sample_texture(uv.float()).mean(0)


def test_texture_lands_where_painted(meshes):
    # Soup can: the upper half of the label is red, the lower half white (v up, text upright).
    can = meshes["soup_can"]
    fv = can.face_vertex_coords().double()
    cen = fv.mean(1)
    radial = cen[:, :2].norm(dim=1) > 0.0335 * 0.95
    top = _surface_colour(can, radial & (cen[:, 2] > 0.02))
    bottom = _surface_colour(can, radial & (cen[:, 2] < -0.02))
    assert top[0] - top[1] > 0.3 and top[0] - top[2] > 0.3
    assert bottom.min() > 0.6
    # Cracker box: the front (+x) face has a yellow band across its top.
    box = meshes["cracker_box"]
    bc = box.face_vertex_coords().double().mean(1)
    band = _surface_colour(box, (bc[:, 0] > 0.029) & (bc[:, 2] > 0.07))
    assert band[0] > 0.6 and band[1] > 0.5 and band[2] < 0.35
    back = _surface_colour(box, (bc[:, 0] < -0.029) & (bc[:, 2] > 0.07))
    assert back.min() > 0.6  # the back is a white panel


def test_generation_is_deterministic(meshes):
    for name in NAMES:
        again = generate_procedural_object(name)
        for key in ("verts", "faces", "uvs", "face_uvs", "texture"):
            assert torch.equal(getattr(again, key), getattr(meshes[name], key)), (name, key)


def test_face_budget_and_texture_size():
    coarse = load_procedural_object("soup_can", max_faces=800, texture_size=128, use_cache=False)
    assert coarse.num_faces <= 800 and coarse.texture.shape == (3, 128, 128)
    assert _trimesh(coarse).is_watertight
    tiny = load_procedural_object("mug", max_faces=120, use_cache=False)
    assert tiny.num_faces <= 120 and _trimesh(tiny).is_watertight
    fine = generate_procedural_object("ball", resolution=1.5)
    assert fine.num_faces > 1.8 * generate_procedural_object("ball").num_faces


def test_load_object_dispatches_procedural_names():
    m = load_object("banana", max_faces=1000)
    assert m.name == "banana" and m.num_faces <= 1000
