"""hogan.objects.decimate and ObjectMesh.decimate: face budget, surface kept, seams kept, UVs
still valid; the closest-point query, seam detection and plane quadrics it is built on."""
import itertools

import numpy as np
import pytest
import torch
import trimesh

from hogan.objects import ObjectMesh, generate_procedural_object
from hogan.objects.decimate import _plane_quadrics, _uv_charts_and_seams, closest_points_on_faces, decimate_mesh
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


def test_decimate_mesh_is_what_the_method_runs_and_checks_arguments():
    m = generate_procedural_object("banana")
    d = m.decimate(600)
    arrays = (m.verts.numpy(), m.faces.numpy(), m.uvs.numpy(), m.face_uvs.numpy())
    v, f, uv, fuv = decimate_mesh(*arrays, 600, name="banana")
    assert (v.dtype, f.dtype, uv.dtype, fuv.dtype) == (np.float64, np.int64, np.float64, np.int64)
    assert np.array_equal(v.astype(np.float32), d.verts.numpy()) and np.array_equal(f, d.faces.numpy())
    assert np.array_equal(uv.astype(np.float32), d.uvs.numpy()) and np.array_equal(fuv, d.face_uvs.numpy())
    same = decimate_mesh(*arrays, m.num_faces)  # within budget: the inputs, as float64 / int64
    assert all(np.array_equal(a, b) for a, b in zip(same, arrays)) and same[0].dtype == np.float64
    verts, faces, uvs, face_uvs = arrays
    with pytest.raises(ValueError, match="max_faces"):
        decimate_mesh(*arrays, 3)
    with pytest.raises(ValueError, match="max_faces"):
        decimate_mesh(*arrays, True)
    with pytest.raises(ValueError, match=r"verts must be a non-empty \(V, 3\)"):
        decimate_mesh(verts[:, :2], faces, uvs, face_uvs, 100)
    with pytest.raises(ValueError, match=r"uvs must be a non-empty \(T, 2\)"):
        decimate_mesh(verts, faces, uvs[:, :1], face_uvs, 100)
    with pytest.raises(ValueError, match="face_uvs must have the shape of faces"):
        decimate_mesh(verts, faces, uvs, face_uvs[:-1], 100)
    with pytest.raises(ValueError, match=r"faces must lie in \[0, "):
        decimate_mesh(verts, np.where(faces == 0, len(verts), faces), uvs, face_uvs, 100)
    with pytest.raises(ValueError, match="non-finite"):
        decimate_mesh(np.where(np.arange(len(verts))[:, None] == 5, np.nan, verts), faces, uvs, face_uvs, 100)
    box = generate_procedural_object("cracker_box")
    with pytest.raises(RuntimeError, match="of 'box' stopped at"):
        decimate_mesh(box.verts.numpy(), box.faces.numpy(), box.uvs.numpy(), box.face_uvs.numpy(), 8, name="box")


def _unit_cube():
    """Vertices ``4x + 2y + z`` of the unit cube; each side two triangles ``(q0, q1, q2), (q0, q2, q3)``."""
    verts = np.array(list(itertools.product((0.0, 1.0), repeat=3)))
    faces = []
    for axis in range(3):
        b, c = [k for k in range(3) if k != axis]
        for side in (0, 1):
            quad = []
            for pb, pc in ((0, 0), (1, 0), (1, 1), (0, 1)):
                coord = [0, 0, 0]
                coord[axis], coord[b], coord[c] = side, pb, pc
                quad.append(4 * coord[0] + 2 * coord[1] + coord[2])
            faces += [(quad[0], quad[1], quad[2]), (quad[0], quad[2], quad[3])]
    return verts, np.array(faces)


def test_seams_and_charts_of_a_cube():
    verts, faces = _unit_cube()
    cube_edges = {(i, j) for i in range(8) for j in range(i + 1, 8) if bin(i ^ j).count("1") == 1}
    # Every side has its own UV square (a box unwrap): the 12 cube edges are seams, the side
    # diagonals are not, and each side is one chart.
    corner = np.array([[0.0, 0.0], [0.3, 0.0], [0.3, 0.3], [0.0, 0.3]])
    offsets = np.array([[0.33 * (k % 3), 0.5 * (k // 3)] for k in range(6)])
    corner_uv = np.empty((12, 3, 2))
    for k in range(6):
        corner_uv[2 * k] = offsets[k] + corner[[0, 1, 2]]
        corner_uv[2 * k + 1] = offsets[k] + corner[[0, 2, 3]]
    chart, seams = _uv_charts_and_seams(faces, corner_uv, len(verts))
    assert {tuple(e) for e in seams.tolist()} == cube_edges and len(seams) == 12
    assert len(set(chart.tolist())) == 6 and (chart[0::2] == chart[1::2]).all()
    # One UV per vertex (continuous everywhere): no seam on the closed cube, a single chart ...
    per_vertex = verts[:, :2] * 0.5 + verts[:, 2:] * 0.25
    chart, seams = _uv_charts_and_seams(faces, per_vertex[faces], len(verts))
    assert len(seams) == 0 and (chart == 0).all()
    # ... and without the last side its four border edges become seams (open boundary).
    chart, seams = _uv_charts_and_seams(faces[:10], per_vertex[faces[:10]], len(verts))
    last_side = {tuple(sorted(e)) for e in ((faces[10][0], faces[10][1]), (faces[10][1], faces[10][2]),
                                             (faces[11][1], faces[11][2]), (faces[11][2], faces[11][0]))}
    assert {tuple(e) for e in seams.tolist()} == last_side


def test_plane_quadric_is_weighted_squared_distance():
    rng = np.random.default_rng(3)
    normal = rng.normal(size=3)
    normal /= np.linalg.norm(normal)
    point, weight = rng.normal(size=3), 2.5
    q = _plane_quadrics(normal[None], point[None], np.array([weight]))[0]
    assert q.shape == (4, 4) and np.allclose(q, q.T)
    for p in rng.normal(size=(20, 3)):
        h = np.append(p, 1.0)
        assert h @ q @ h == pytest.approx(weight * float((p - point) @ normal) ** 2, rel=1e-12, abs=1e-14)


def test_closest_points_against_dense_sampling():
    rng = np.random.default_rng(0)
    tri = np.array([[0.0, 0, 0], [1, 0, 0], [0.2, 0.8, 0]])
    pts = rng.normal(scale=1.0, size=(300, 3))
    closest, bary = closest_points_on_faces(pts, *(np.repeat(tri[k][None], len(pts), 0) for k in range(3)))
    assert (bary >= 0).all() and np.allclose(bary.sum(1), 1.0)
    np.testing.assert_allclose(closest, bary @ tri, atol=1e-12)
    # Independent expectation: the minimum over a dense barycentric sample of the triangle.
    n = 200
    ab = np.array([(i / n, j / n) for i, j in itertools.product(range(n + 1), repeat=2) if i + j <= n])
    dense = (1 - ab.sum(1))[:, None] * tri[0] + ab[:, :1] * tri[1] + ab[:, 1:] * tri[2]
    dmin = np.sqrt(((pts[:, None] - dense[None]) ** 2).sum(-1)).min(1)
    dgot = np.linalg.norm(closest - pts, axis=1)
    assert (dgot <= dmin + 1e-12).all()
    assert (dmin - dgot).max() < 0.01  # the sample spacing bounds how much closer the exact point can be


def test_closest_points_degenerate_triangle():
    a, b, c = np.zeros((1, 3)), np.array([[1.0, 0, 0]]), np.array([[2.0, 0, 0]])
    closest, bary = closest_points_on_faces(np.array([[1.5, 1.0, 0.0]]), a, b, c)
    np.testing.assert_allclose(closest, [[1.5, 0.0, 0.0]], atol=1e-12)
    assert (bary >= 0).all()
