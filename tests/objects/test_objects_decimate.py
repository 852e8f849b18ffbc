"""ObjectMesh.decimate: face budget, surface kept, seams kept, UVs still valid."""
import numpy as np
import pytest
import torch
import trimesh

from hogan.objects import ObjectMesh, generate_procedural_object
from hogan.render import interpolate_face_attrs, rasterize


def _trimesh(m):
    return trimesh.Trimesh(m.verts.double().numpy(), m.faces.numpy(), process=False)


def _uv_area(m):
    fu = m.face_uv_coords().double()
    return (fu[:, 1, 0] - fu[:, 0, 0]) * (fu[:, 2, 1] - fu[:, 0, 1]) - (fu[:, 1, 1] - fu[:, 0, 1]) * (fu[:, 2, 0] - fu[:, 0, 0])


def _ortho_render(m, rot, size=96, extent=0.15):
    """Textured orthographic view along +z of the rotated mesh: (size, size, 3) and a coverage mask."""
    v = m.verts.double() @ torch.as_tensor(rot, dtype=torch.float64).T
    scale = size / extent
    xy = v[:, :2] * scale + size / 2
    sv = torch.cat([xy, (v[:, 2:] + 1.0)], 1)[None]
    frag = rasterize(sv, m.faces, (size, size), perspective_correct=False)
    uv = interpolate_face_attrs(frag, m.face_uv_coords().double())[0]
    return m.sample_texture(uv.float()), frag.pix_to_face[0] >= 0


def _rotation(ax, ang):
    ax = np.asarray(ax, float) / np.linalg.norm(ax)
    k = np.array([[0, -ax[2], ax[1]], [ax[2], 0, -ax[0]], [-ax[1], ax[0], 0]])
    return np.eye(3) + np.sin(ang) * k + (1 - np.cos(ang)) * k @ k


@pytest.mark.parametrize("name,budget", [("soup_can", 500), ("mug", 900), ("ball", 400)])
def test_decimation_budget_surface_and_appearance(name, budget):
    m = generate_procedural_object(name)
    d = m.decimate(budget)
    assert d.num_faces <= budget and d.num_faces >= 0.9 * budget
    a, b = _trimesh(m), _trimesh(d)
    assert b.is_watertight and b.is_winding_consistent and b.euler_number == a.euler_number
    assert b.area == pytest.approx(a.area, rel=0.03)
    np.testing.assert_allclose(b.bounds, a.bounds, atol=0.02 * a.extents.max())
    assert float(d.uvs.min()) >= 0 and float(d.uvs.max()) <= 1
    assert (_uv_area(d) > 0).float().mean() >= 0.99  # charts stay un-mirrored, no folds
    assert d.texture is m.texture
    # Independent check of the re-derived UVs: textured renders of both meshes agree.
    for rot in (_rotation([1, 0, 0], -1.2), _rotation([0, 1, 1], 2.4)):
        img_a, mask_a = _ortho_render(m, rot)
        img_b, mask_b = _ortho_render(d, rot)
        both = mask_a & mask_b
        assert (mask_a ^ mask_b).sum() <= 0.05 * mask_a.sum()
        err = (img_a - img_b).abs().sum(-1)[both]
        assert float(err.median()) < 0.05 and float((err > 0.5).float().mean()) < 0.05


def test_decimation_keeps_open_boundary_and_affine_uvs():
    # An open, flat 12 x 8 grid whose UVs are an affine function of position: the closest-point
    # re-projection must reproduce that function exactly, and the border must stay in place.
    nx, ny = 12, 8
    xs, ys = np.meshgrid(np.linspace(0, 0.12, nx + 1), np.linspace(0, 0.08, ny + 1), indexing="ij")
    pos = np.stack([xs, ys, np.zeros_like(xs)], -1).reshape(-1, 3)
    idx = np.arange((nx + 1) * (ny + 1)).reshape(nx + 1, ny + 1)
    quads = [idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]]
    faces = np.concatenate([np.stack([quads[0], quads[1], quads[2]], -1).reshape(-1, 3),
                            np.stack([quads[0], quads[2], quads[3]], -1).reshape(-1, 3)])
    uv = pos[:, :2] / np.array([0.12, 0.08]) * 0.8 + 0.1
    m = ObjectMesh("plane", torch.tensor(pos, dtype=torch.float32), torch.tensor(faces),
                   torch.tensor(uv, dtype=torch.float32), torch.tensor(faces), torch.rand(3, 8, 8))
    d = m.decimate(40)
    assert d.num_faces <= 40
    fv = d.face_vertex_coords().double().numpy()
    fu = d.face_uv_coords().double().numpy()
    np.testing.assert_allclose(fu, fv[..., :2] / np.array([0.12, 0.08]) * 0.8 + 0.1, atol=1e-6)
    b = _trimesh(d)
    assert b.area == pytest.approx(0.12 * 0.08, rel=1e-6)
    corners = {(0.0, 0.0), (0.12, 0.0), (0.0, 0.08), (0.12, 0.08)}
    got = {tuple(np.round(p[:2], 6)) for p in d.verts.double().numpy()}
    assert corners <= got


def test_decimate_is_deterministic_and_checks_arguments():
    m = generate_procedural_object("banana")
    a, b = m.decimate(600), m.decimate(600)
    for key in ("verts", "faces", "uvs", "face_uvs"):
        assert torch.equal(getattr(a, key), getattr(b, key))
    assert m.decimate(m.num_faces) is m
    with pytest.raises(ValueError, match="max_faces"):
        m.decimate(3)
    with pytest.raises(ValueError, match="max_faces"):
        m.decimate(100.0)


def test_decimate_box_keeps_every_face_chart():
    # Six charts meet at the 12 box edges (seams) and 8 corners: even a coarse budget keeps
    # each face in its own chart, so the UV islands of the six sides stay separate.
    m = generate_procedural_object("cracker_box")
    d = m.decimate(100)
    assert d.num_faces <= 100
    n = d.face_vertex_coords().double()
    normal = torch.linalg.cross(n[:, 1] - n[:, 0], n[:, 2] - n[:, 0], dim=1)
    axis = normal.abs().argmax(1) * 2 + (normal.gather(1, normal.abs().argmax(1, keepdim=True))[:, 0] > 0).long()
    centroid_u = d.face_uv_coords().mean(1)
    for side in range(6):
        sel = axis == side
        assert sel.any()
        span = centroid_u[sel].max(0).values - centroid_u[sel].min(0).values
        assert float(span.max()) < 0.7  # a side's faces stay inside that side's UV rectangle
    np.testing.assert_allclose(_trimesh(d).volume, 0.06 * 0.16 * 0.21, rtol=1e-4)
    # 8 fixed chart corners and 12 seam edges need at least 12 triangles.
    with pytest.raises(RuntimeError, match="larger budget"):
        m.decimate(8)
