"""Rasterizer: vectorised path against the naive reference and against analytic cases."""

import pytest
import torch

from hogan.render import Fragments, interpolate, interpolate_face_attrs, rasterize, rasterize_naive

from conftest import DEVICES


def _compare(verts, faces, size, perspective_correct=True, atol=1e-5):
    fast = rasterize(verts, faces, size, perspective_correct=perspective_correct)
    ref, amb = rasterize_naive(verts, faces, size, perspective_correct=perspective_correct)
    ok = ~amb.to(fast.pix_to_face.device)
    assert torch.equal(fast.pix_to_face[ok], ref.pix_to_face.to(fast.pix_to_face.device)[ok])
    torch.testing.assert_close(fast.bary[ok], ref.bary.to(fast.bary.device)[ok], atol=atol, rtol=0)
    torch.testing.assert_close(fast.zbuf[ok], ref.zbuf.to(fast.zbuf.device)[ok], atol=atol, rtol=1e-5)
    return fast, ref, amb


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("perspective_correct", [True, False])
def test_single_triangle_matches_naive(device, perspective_correct):
    verts = torch.tensor([[[2.2, 1.7, 1.0], [13.4, 3.1, 2.0], [4.3, 12.6, 3.0]]], device=device)
    faces = torch.tensor([[0, 1, 2]], device=device)
    fast, ref, amb = _compare(verts, faces, (16, 16), perspective_correct)
    assert fast.mask.sum() > 30
    # Empty-pixel padding values.
    empty = ~fast.mask
    assert (fast.zbuf[empty] == -1).all() and (fast.bary[empty] == 0).all()
    assert (fast.pix_to_face[empty] == -1).all()


def test_winding_does_not_matter():
    verts = torch.tensor([[[2.2, 1.7, 1.0], [13.4, 3.1, 2.0], [4.3, 12.6, 3.0]]])
    a = rasterize(verts, torch.tensor([[0, 1, 2]]), (16, 16))
    b = rasterize(verts, torch.tensor([[0, 2, 1]]), (16, 16))
    assert torch.equal(a.pix_to_face, b.pix_to_face)
    torch.testing.assert_close(a.bary, b.bary[..., [0, 2, 1]])


@pytest.mark.parametrize("device", DEVICES)
def test_overlapping_faces_nearest_wins(device):
    # Face 1 is nearer (z=1) than face 0 (z=2) where they overlap; face 2 crosses both in depth.
    verts = torch.tensor([[
        [1.0, 1.0, 2.0], [15.0, 1.0, 2.0], [1.0, 15.0, 2.0],
        [3.0, 3.0, 1.0], [18.0, 3.0, 1.0], [3.0, 18.0, 1.0],
        [0.0, 8.0, 0.5], [16.0, 6.0, 3.0], [8.0, 16.0, 3.0],
    ]], device=device)
    faces = torch.tensor([[0, 1, 2], [3, 4, 5], [6, 7, 8]], device=device)
    fast, _, _ = _compare(verts, faces, (16, 16))
    assert fast.pix_to_face[0, 4, 4] == 1  # inside faces 0 and 1: face 1 is nearer
    assert fast.pix_to_face[0, 1, 1] == 0  # only face 0


def test_identical_faces_tie_goes_to_smaller_index():
    verts = torch.tensor([[[1.0, 1.0, 1.0], [14.0, 2.0, 1.0], [3.0, 14.0, 1.0]]])
    faces = torch.tensor([[0, 1, 2], [1, 2, 0], [0, 1, 2]])
    faces = faces[[2, 1, 0]]  # the same triangle three times
    frag = rasterize(verts, faces, (16, 16))
    assert set(frag.pix_to_face[frag.mask].tolist()) == {0}


def test_shared_edge_and_vertices_on_pixel_centres_no_cracks():
    # A planar grid whose vertices sit exactly on pixel centres: every pixel centre lies on an
    # edge or a vertex of the grid, and all of them must be covered (inclusive edges, no cracks).
    n = 9
    ii, jj = torch.meshgrid(torch.arange(n), torch.arange(n), indexing="ij")
    xy = torch.stack([jj, ii], -1).reshape(-1, 2).float() * 2 + 0.5  # spacing 2 px
    z = 1.0 + 0.01 * torch.rand(n * n, generator=torch.Generator().manual_seed(0))
    verts = torch.cat([xy, z[:, None]], -1)[None]
    faces = []
    for i in range(n - 1):
        for j in range(n - 1):
            a, b, c, d = i * n + j, i * n + j + 1, (i + 1) * n + j, (i + 1) * n + j + 1
            faces += [[a, b, d], [a, d, c]] if (i + j) % 2 else [[a, b, c], [b, d, c]]
    faces = torch.tensor(faces)
    size = 2 * (n - 1) + 1
    frag = rasterize(verts, faces, (size, size))
    assert frag.mask.all(), f"{(~frag.mask).sum()} uncovered pixel centres inside a closed grid"
    again = rasterize(verts, faces, (size, size))
    assert torch.equal(frag.pix_to_face, again.pix_to_face)  # deterministic ties


def test_closed_sphere_has_no_cracks():
    trimesh = pytest.importorskip("trimesh")
    mesh = trimesh.creation.icosphere(subdivisions=4)
    v = torch.tensor(mesh.vertices, dtype=torch.float32)
    f = torch.tensor(mesh.faces)
    r = 27.3
    verts = torch.stack([v[:, 0] * r + 32.1, v[:, 1] * r + 31.7, v[:, 2] * r + 100.0], -1)[None]
    frag = rasterize(verts, f, (64, 64))
    # Independent expectation: pixel centres well inside the silhouette (a polygon inscribed in
    # the circle of radius r, deviating from it by < r (1 - cos(pi / 80))) must all be covered.
    ys, xs = torch.meshgrid(torch.arange(64) + 0.5, torch.arange(64) + 0.5, indexing="ij")
    dist = torch.sqrt((xs - 32.1) ** 2 + (ys - 31.7) ** 2)
    inner = dist < r * 0.97
    outer = dist > r * 1.001
    assert frag.mask[0][inner].all()
    assert not frag.mask[0][outer].any()
    # Both the front and back layers exist: the visible one is the nearer (z < 100).
    assert (frag.zbuf[0][inner] < 100.0).all()


@pytest.mark.parametrize("device", DEVICES)
def test_partly_outside_image(device):
    verts = torch.tensor([[[-10.0, -5.0, 1.0], [30.0, 4.0, 1.5], [6.0, 40.0, 2.0]]], device=device)
    faces = torch.tensor([[0, 1, 2]], device=device)
    fast, _, _ = _compare(verts, faces, (12, 20))
    assert fast.mask.any()


def test_behind_camera_and_degenerate_faces_skipped():
    verts = torch.tensor([[
        [1.0, 1.0, 1.0], [14.0, 1.0, -0.5], [1.0, 14.0, 1.0],  # one vertex behind the camera
        [2.0, 2.0, 1.0], [8.0, 8.0, 1.0], [14.0, 14.0, 1.0],   # collinear: zero area
        [3.0, 3.0, 1.0], [3.0, 3.0, 1.0], [9.0, 3.0, 1.0],     # repeated vertex
        [1.0, 1.0, 0.0], [14.0, 1.0, 1.0], [1.0, 14.0, 1.0],   # vertex at z = 0
    ]])
    faces = torch.arange(12).view(4, 3)
    frag = rasterize(verts, faces, (16, 16))
    assert not frag.mask.any()
    ref, _ = rasterize_naive(verts, faces, (16, 16))
    assert not ref.mask.any()


def test_nonfinite_vertices_skipped():
    verts = torch.tensor([[[1.0, 1.0, 1.0], [float("nan"), 1.0, 1.0], [1.0, 14.0, 1.0],
                           [1.0, 1.0, 1.0], [14.0, 1.0, 1.0], [1.0, 14.0, 1.0]]])
    frag = rasterize(verts, torch.tensor([[0, 1, 2], [3, 4, 5]]), (16, 16))
    assert set(frag.pix_to_face[frag.mask].tolist()) == {1}


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_random_meshes_match_naive(seed, dtype):
    g = torch.Generator().manual_seed(seed)
    bsz, nv, nf = 2, 40, 30
    verts = torch.rand(bsz, nv, 3, generator=g, dtype=dtype)
    verts = verts * torch.tensor([34.0, 30.0, 4.0], dtype=dtype) + torch.tensor([-3.0, -3.0, 0.5], dtype=dtype)
    faces = torch.stack([torch.randperm(nv, generator=g)[:3] for _ in range(nf)])
    fast, ref, amb = _compare(verts, faces, (24, 28))
    assert amb.float().mean() < 0.05
    assert fast.mask.sum() > 100
    _compare(verts, faces, (24, 28), perspective_correct=False)


def test_chunking_gives_identical_results():
    g = torch.Generator().manual_seed(3)
    verts = torch.rand(3, 60, 3, generator=g) * torch.tensor([40.0, 40.0, 3.0]) + torch.tensor([0.0, 0.0, 0.5])
    faces = torch.randint(0, 60, (80, 3), generator=g)
    a = rasterize(verts, faces, (40, 40))
    b = rasterize(verts, faces, (40, 40), max_candidates=7)
    assert torch.equal(a.pix_to_face, b.pix_to_face)
    assert torch.equal(a.bary, b.bary) and torch.equal(a.zbuf, b.zbuf)


def test_barycentrics_sum_to_one_and_depth_is_perspective_correct():
    # A tilted plane in camera space, projected with a pinhole: perspective-correct barycentrics
    # must reproduce the camera-space point where the pixel's ray meets the plane.
    f, c = 40.0, 16.0
    cam = torch.tensor([[-0.3, -0.25, 1.0], [0.35, -0.2, 3.0], [-0.1, 0.4, 2.0]], dtype=torch.float64)
    scr = torch.stack([f * cam[:, 0] / cam[:, 2] + c, f * cam[:, 1] / cam[:, 2] + c, cam[:, 2]], -1)[None]
    faces = torch.tensor([[0, 1, 2]])
    frag = rasterize(scr, faces, (32, 32))
    m = frag.mask[0]
    assert m.sum() > 50
    torch.testing.assert_close(frag.bary[0][m].sum(-1), torch.ones(int(m.sum()), dtype=torch.float64))
    pts = interpolate(frag, faces, cam[None])[0][m]  # (N, 3) camera-space points
    torch.testing.assert_close(pts[:, 2], frag.zbuf[0][m])
    ys, xs = torch.meshgrid(torch.arange(32.0) + 0.5, torch.arange(32.0) + 0.5, indexing="ij")
    # The interpolated point projects back to its own pixel centre...
    torch.testing.assert_close(f * pts[:, 0] / pts[:, 2] + c, xs[m].double(), atol=1e-9, rtol=0)
    torch.testing.assert_close(f * pts[:, 1] / pts[:, 2] + c, ys[m].double(), atol=1e-9, rtol=0)
    # ... and lies on the plane of the triangle.
    normal = torch.linalg.cross(cam[1] - cam[0], cam[2] - cam[0])
    torch.testing.assert_close((pts - cam[0]) @ normal, torch.zeros(pts.shape[0], dtype=torch.float64), atol=1e-12, rtol=0)


def test_interpolate_is_differentiable():
    verts = torch.tensor([[[1.5, 1.2, 1.0], [7.3, 2.0, 2.0], [2.1, 7.6, 1.5]]], dtype=torch.float64)
    faces = torch.tensor([[0, 1, 2]])
    frag = rasterize(verts, faces, (8, 8))
    attrs = torch.rand(1, 3, 2, dtype=torch.float64, requires_grad=True)
    torch.autograd.gradcheck(lambda a: interpolate(frag, faces, a), (attrs,))
    face_attrs = torch.rand(1, 1, 3, 2, dtype=torch.float64, requires_grad=True)
    torch.autograd.gradcheck(lambda a: interpolate_face_attrs(frag, a), (face_attrs,))
    # Vertex attributes equal to the vertices' own screen coordinates interpolate (screen-space
    # barycentrics) to the pixel centres.
    frag_lin = rasterize(verts, faces, (8, 8), perspective_correct=False)
    xy = interpolate(frag_lin, faces, verts[..., :2])
    m = frag_lin.mask[0]
    ys, xs = torch.meshgrid(torch.arange(8.0) + 0.5, torch.arange(8.0) + 0.5, indexing="ij")
    torch.testing.assert_close(xy[0][m], torch.stack([xs[m], ys[m]], -1).double())


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_cpu():
    g = torch.Generator().manual_seed(5)
    verts = torch.rand(2, 50, 3, generator=g) * torch.tensor([64.0, 64.0, 3.0]) + torch.tensor([0.0, 0.0, 0.5])
    faces = torch.randint(0, 50, (70, 3), generator=g)
    a = rasterize(verts, faces, (64, 64))
    b = rasterize(verts.cuda(), faces.cuda(), (64, 64))
    assert torch.equal(a.pix_to_face, b.pix_to_face.cpu())
    torch.testing.assert_close(a.bary, b.bary.cpu())


def test_bad_inputs_give_clear_errors():
    v = torch.rand(1, 3, 3)
    with pytest.raises(ValueError, match="verts"):
        rasterize(torch.rand(3, 3), torch.tensor([[0, 1, 2]]), (4, 4))
    with pytest.raises(ValueError, match="faces index"):
        rasterize(v, torch.tensor([[0, 1, 3]]), (4, 4))
    with pytest.raises(TypeError, match="faces"):
        rasterize(v, torch.tensor([[0.0, 1.0, 2.0]]), (4, 4))
    with pytest.raises(ValueError, match="image_size"):
        rasterize(v, torch.tensor([[0, 1, 2]]), (4,))
    assert isinstance(rasterize(v, torch.zeros(0, 3, dtype=torch.long), (4, 4)), Fragments)


# -- the row-span path: exactness against the column-by-column fallback and the naive reference --

def _equal(a, b):
    return torch.equal(a.pix_to_face, b.pix_to_face) and torch.equal(a.bary, b.bary) and torch.equal(a.zbuf, b.zbuf)


def _hard_scene(seed, bsz=2, nv=90, nf=400, size=(37, 53), dtype=torch.float32):
    """Many overlapping faces, faces crossing the image border (and far outside it), degenerate
    faces, faces behind the camera, axis-aligned and nearly horizontal edges, vertices on pixel
    centres and edges."""
    g = torch.Generator().manual_seed(seed)
    h, w = size
    v = torch.rand(bsz, nv, 3, generator=g, dtype=dtype) * torch.tensor([w * 1.5, h * 1.5, 3.0], dtype=dtype)
    v = v - torch.tensor([w * 0.25, h * 0.25, 0.2], dtype=dtype)  # some z <= 0: behind the camera
    v[:, : nv // 3, :2] = torch.round(v[:, : nv // 3, :2] * 2) / 2  # on pixel centres / edges: A == 0 edges, ties
    v[:, nv // 3: nv // 3 + 6, 1] = v[:, nv // 3 + 6: nv // 3 + 12, 1] + 1e-4  # nearly horizontal edges
    v[:, -3:, :2] *= 1e4  # huge coordinates
    faces = torch.randint(0, nv, (nf, 3), generator=g)
    faces[:12, 2] = faces[:12, 1]  # repeated vertex: degenerate
    faces[12:24] = torch.stack([torch.arange(nv // 3, nv // 3 + 12), torch.arange(nv // 3 + 6, nv // 3 + 18) % nv,
                                torch.randint(0, nv, (12,), generator=g)], 1)
    return v, faces


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("perspective_correct", [True, False])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_span_estimates_match_the_exact_column_scan(seed, perspective_correct, dtype, monkeypatch):
    # With every tolerance at -1 each row goes through ``_exact_spans`` (every column of the box
    # evaluated with the edge expression itself); the estimated spans must give the very same bits.
    import hogan.render.raster as raster

    verts, faces = _hard_scene(seed, dtype=dtype)
    fast = rasterize(verts, faces, (37, 53), perspective_correct=perspective_correct)
    setup = raster._span_setup

    def all_exact(*args):
        out = setup(*args)
        out[8:10] = -1.0
        return out

    monkeypatch.setattr(raster, "_span_setup", all_exact)
    exact = rasterize(verts, faces, (37, 53), perspective_correct=perspective_correct)
    assert fast.mask.float().mean() > 0.3
    assert _equal(fast, exact)


@pytest.mark.parametrize("seed", [0, 1])
def test_dense_overlapping_scene_matches_naive(seed):
    # float64: the huge coordinates leave float32 barycentrics only ~1e-5 accurate.
    verts, faces = _hard_scene(seed, nf=150, size=(21, 26), dtype=torch.float64)
    fast, ref, amb = _compare(verts, faces, (21, 26))
    assert (~amb).float().mean() > 0.8
    assert fast.pix_to_face[fast.mask].unique().numel() > 20  # many faces win somewhere
    _compare(verts, faces, (21, 26), perspective_correct=False)


def test_step_sizes_and_max_candidates_do_not_change_the_result(monkeypatch):
    import hogan.render.raster as raster

    verts, faces = _hard_scene(5, bsz=3)
    ref = rasterize(verts, faces, (37, 53))
    for cand, piece, max_candidates in [(7, 3, 1 << 22), (1, 1, 1 << 22), (1 << 22, 1 << 22, 5), (64, 16, 1000)]:
        monkeypatch.setattr(raster, "_CAND_STEP", cand)
        monkeypatch.setattr(raster, "_PIECE_STEP", piece)
        assert _equal(ref, rasterize(verts, faces, (37, 53), max_candidates=max_candidates))


def test_faces_far_outside_and_tiny_faces():
    # A face far larger than the image, a face entirely outside it, sub-pixel faces between
    # pixel centres (no centre: nothing) and on one (exactly that pixel).
    verts = torch.tensor([[[-1e5, -1e5, 2.0], [1e5, -1e5, 2.0], [0.0, 1e5, 2.0],
                           [50.0, 50.0, 1.0], [60.0, 50.0, 1.0], [50.0, 60.0, 1.0],
                           [3.1, 3.1, 1.0], [3.4, 3.1, 1.0], [3.1, 3.4, 1.0],
                           [5.4, 5.4, 1.0], [5.7, 5.4, 1.0], [5.4, 5.7, 1.0]]])
    faces = torch.arange(12).view(4, 3)
    frag = rasterize(verts, faces, (16, 12))
    p2f = frag.pix_to_face[0]
    assert p2f[5, 5] == 3
    assert (p2f[p2f != 3] == 0).all() and (p2f == 3).sum() == 1
    ref, amb = rasterize_naive(verts, faces, (16, 12))
    assert torch.equal(frag.pix_to_face[~amb], ref.pix_to_face[~amb])


def test_image_side_limit():
    with pytest.raises(ValueError, match="at most"):
        rasterize(torch.rand(1, 3, 3), torch.tensor([[0, 1, 2]]), (4, (1 << 22) + 1))
