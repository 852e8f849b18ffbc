"""hogan.render.shading: vertex normals and the textured Lambert renderer against analytic values
and a naive per-pixel reference."""
import math
from types import SimpleNamespace

import pytest
import torch

from conftest import DEVICES
from hogan.render.shading import Light, render_textured, vertex_normals

NAN = float("nan")


# ------------------------------------------------------------------------------------ vertex normals
def test_vertex_normals_of_one_triangle_follow_the_winding():
    verts = torch.tensor([[[0.0, 0, 0], [2, 0, 0], [0, 1, 0]]], dtype=torch.float64)
    ccw = vertex_normals(verts, torch.tensor([[0, 1, 2]]))
    cw = vertex_normals(verts, torch.tensor([[0, 2, 1]]))
    expected = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64).expand(1, 3, 3)
    assert ccw.shape == (1, 3, 3) and ccw.dtype == torch.float64
    torch.testing.assert_close(ccw, expected, atol=1e-15, rtol=0)
    torch.testing.assert_close(cw, -expected, atol=1e-15, rtol=0)


def test_vertex_normals_are_area_weighted():
    # Vertex 0 is shared by a face of area 1 with normal +z and a face of area 3 with normal +x:
    # the area-weighted mean is (3, 0, 1) / sqrt(10). The other vertices see one face each.
    verts = torch.tensor([[[0.0, 0, 0], [2, 0, 0], [0, 1, 0], [0, 3, 0], [0, 0, 2]]])
    faces = torch.tensor([[0, 1, 2], [0, 3, 4]])
    n = vertex_normals(verts, faces)[0]
    r = math.sqrt(10.0)
    expected = torch.tensor([[3 / r, 0, 1 / r], [0, 0, 1], [0, 0, 1], [1, 0, 0], [1, 0, 0]])
    torch.testing.assert_close(n, expected, atol=1e-6, rtol=0)


def test_vertex_normals_rotate_with_the_mesh_and_ignore_unused_nan_vertices():
    verts = torch.tensor([[0.0, 0, 0], [1, 0, 0], [1, 1, 0.5], [0, 1, 0.5], [NAN, NAN, NAN]], dtype=torch.float64)
    faces = torch.tensor([[0, 1, 2], [0, 2, 3]])
    a = 0.7
    rot = torch.tensor([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]], dtype=torch.float64)
    batch = torch.stack([verts, verts @ rot.T])
    n = vertex_normals(batch, faces)
    # A planar quad: every used vertex gets the plane normal (0, -0.5, 1) / |.|.
    plane = torch.tensor([0.0, -0.5, 1.0], dtype=torch.float64) / math.sqrt(1.25)
    torch.testing.assert_close(n[0, :4], plane.expand(4, 3), atol=1e-12, rtol=0)
    torch.testing.assert_close(n[1, :4], (rot @ plane).expand(4, 3), atol=1e-12, rtol=0)
    assert torch.equal(n[:, 4], torch.zeros(2, 3, dtype=torch.float64))  # unused NaN vertex


def test_vertex_normals_check_the_shape():
    with pytest.raises(ValueError, match="verts"):
        vertex_normals(torch.zeros(4, 3), torch.tensor([[0, 1, 2]]))
    with pytest.raises(TypeError, match="verts"):
        vertex_normals(torch.zeros(1, 4, 3, dtype=torch.int64), torch.tensor([[0, 1, 2]]))


# ------------------------------------------------------------------------------------ render_textured
def _atlas(faces, corner_uv, size=4, gap=2):
    """The attributes of a SurfaceAtlas that render_textured reads."""
    return SimpleNamespace(faces=faces, face_corner_uv=corner_uv, size=size, width=2 * size + gap)


def _square(z=1.0, half=0.3, tilt=0.0, dtype=torch.float64, device="cpu"):
    """A square of side 2 * half centred on the optical axis at depth z, turned by ``tilt`` about x."""
    c, s = math.cos(tilt), math.sin(tilt)
    pts = [(-half, -half), (half, -half), (half, half), (-half, half)]
    verts = torch.tensor([[x, y * c, z + y * s] for x, y in pts], dtype=dtype, device=device)
    faces = torch.tensor([[0, 1, 2], [0, 2, 3]], device=device)
    return verts[None], faces


def _k(f, cx, cy, dtype=torch.float64, device="cpu"):
    return torch.tensor([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]], dtype=dtype, device=device)[None]


def _uniform(colour, size=4, gap=2, dtype=torch.float64, device="cpu"):
    return torch.tensor(colour, dtype=dtype, device=device)[None, :, None, None].expand(1, 3, size, 2 * size + gap)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("direction,cosine", [((0.0, 0.0, 1.0), 1.0), ((0.0, 3.0, 4.0), 0.8), ((0.0, 0.0, -2.0), 1.0)])
def test_flat_face_gives_the_analytic_lambert_value(device, direction, cosine):
    verts, faces = _square(device=device)
    corner = torch.tensor([[[0.5, 0.5], [3.5, 0.5], [3.5, 3.5]], [[0.5, 0.5], [3.5, 3.5], [0.5, 3.5]]],
                          dtype=torch.float64, device=device)
    colour = (0.8, 0.4, 0.2)
    light = Light(direction=direction, ambient=0.2, diffuse=0.5)
    img, frag = render_textured(_atlas(faces, corner), verts, _k(8.0, 3.5, 3.5, device=device),
                                _uniform(colour, device=device), (8, 8), light=light)
    assert img.shape == (1, 3, 8, 8) and img.dtype == torch.float64 and img.device.type == torch.device(device).type
    # Screen x = 8 X + 4 spans [1.6, 6.4]: pixel centres 2.5 .. 5.5, i.e. columns (and rows) 2-5.
    inside = torch.zeros(8, 8, dtype=torch.bool, device=device)
    inside[2:6, 2:6] = True
    assert torch.equal(frag.mask[0], inside)
    shade = 0.2 + 0.5 * cosine  # two-sided: |n . l|, whichever way the light points
    expected = torch.tensor(colour, dtype=torch.float64, device=device)[:, None] * shade
    torch.testing.assert_close(img[0][:, inside], expected.expand(3, 16), atol=1e-12, rtol=0)
    assert torch.equal(img[0][:, ~inside], torch.zeros(3, 48, dtype=torch.float64, device=device))


def test_tilted_face_is_shaded_by_the_cosine_of_its_tilt():
    tilt = math.radians(40.0)
    verts, faces = _square(tilt=tilt)
    corner = torch.full((2, 3, 2), 2.0, dtype=torch.float64)
    light = Light(direction=(0.0, 0.0, 1.0), ambient=0.1, diffuse=0.7)
    img, frag = render_textured(_atlas(faces, corner), verts, _k(8.0, 3.5, 3.5), _uniform((1.0, 0.5, 0.25)),
                                (8, 8), light=light)
    mask = frag.mask[0]
    assert int(mask.sum()) >= 12
    expected = torch.tensor([1.0, 0.5, 0.25], dtype=torch.float64)[:, None] * (0.1 + 0.7 * math.cos(tilt))
    torch.testing.assert_close(img[0][:, mask], expected.expand(3, int(mask.sum())), atol=1e-12, rtol=0)


def test_background_fills_the_uncovered_pixels_and_the_result_is_clamped():
    verts, faces = _square()
    corner = torch.full((2, 3, 2), 1.0, dtype=torch.float64)
    background = torch.rand(1, 3, 8, 8, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    light = Light(direction=(0.0, 0.0, 1.0), ambient=0.9, diffuse=0.9)  # shade 1.8: clamped to 1
    img, frag = render_textured(_atlas(faces, corner), verts, _k(8.0, 3.5, 3.5), _uniform((1.0, 0.5, 0.25)),
                                (8, 8), background=background, light=light)
    mask = frag.mask[0]
    assert torch.equal(img[0][:, ~mask], background[0][:, ~mask])
    expected = torch.tensor([1.0, 0.9, 0.45], dtype=torch.float64)[:, None].expand(3, int(mask.sum()))
    torch.testing.assert_close(img[0][:, mask], expected, atol=1e-12, rtol=0)


def _bilinear_border(image, x, y):
    """``grid_sample`` bilinear, ``align_corners=False``, border padding, at pixel position (x, y)."""
    _, h, w = image.shape
    tx, ty = min(max(x - 0.5, 0.0), w - 1.0), min(max(y - 0.5, 0.0), h - 1.0)
    x0, y0 = int(math.floor(tx)), int(math.floor(ty))
    x1, y1 = min(x0 + 1, w - 1), min(y0 + 1, h - 1)
    wx, wy = tx - x0, ty - y0
    return ((1 - wy) * ((1 - wx) * image[:, y0, x0] + wx * image[:, y0, x1])
            + wy * ((1 - wx) * image[:, y1, x0] + wx * image[:, y1, x1]))


def _naive_render(verts, faces, corner_uv, atlas_image, frag, light):
    """Per-pixel Python loops: corner-UV interpolation, texture lookup, normals, Lambert, compositing."""
    bsz, _, h, w = frag.pix_to_face.shape[0], 3, frag.pix_to_face.shape[1], frag.pix_to_face.shape[2]
    lx, ly, lz = light.direction
    norm = math.sqrt(lx * lx + ly * ly + lz * lz)
    ldir = (lx / norm, ly / norm, lz / norm)
    out = torch.zeros(bsz, 3, h, w, dtype=torch.float64)
    for b in range(bsz):
        vn = [[0.0, 0.0, 0.0] for _ in range(verts.shape[1])]
        for tri in faces.tolist():
            p = [verts[b, k].tolist() for k in tri]
            e1 = [p[1][d] - p[0][d] for d in range(3)]
            e2 = [p[2][d] - p[0][d] for d in range(3)]
            cross = [e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0]]
            for k in tri:
                vn[k] = [vn[k][d] + cross[d] for d in range(3)]
        vn = [[c / math.sqrt(sum(x * x for x in n)) for c in n] for n in vn]
        for i in range(h):
            for j in range(w):
                f = int(frag.pix_to_face[b, i, j])
                if f < 0:
                    continue
                bary = frag.bary[b, i, j].tolist()
                u = sum(bary[k] * float(corner_uv[f, k, 0]) for k in range(3))
                v = sum(bary[k] * float(corner_uv[f, k, 1]) for k in range(3))
                colour = _bilinear_border(atlas_image[b], u, v)
                n = [sum(bary[k] * vn[faces[f, k]][d] for k in range(3)) for d in range(3)]
                length = math.sqrt(sum(x * x for x in n))
                cosine = abs(sum(n[d] / length * ldir[d] for d in range(3)))
                out[b, :, i, j] = (colour * (light.ambient + light.diffuse * cosine)).clamp(0, 1)
    return out


def test_matches_a_naive_per_pixel_reference():
    # A pyramid seen from its apex (normals vary per vertex), two poses, a random texture and
    # corner UVs reaching past the atlas border (border padding).
    g = torch.Generator().manual_seed(1)
    base = torch.tensor([[0.0, 0.0, 0.8], [-0.4, -0.35, 1.1], [0.4, -0.35, 1.1], [0.4, 0.35, 1.2], [-0.4, 0.35, 1.1]],
                        dtype=torch.float64)
    verts = torch.stack([base, base + torch.tensor([0.05, -0.03, 0.1], dtype=torch.float64)])
    faces = torch.tensor([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1]])
    size, gap = 4, 2
    corner = torch.rand(4, 3, 2, dtype=torch.float64, generator=g) * torch.tensor([2 * size + gap + 2.0, size + 2.0],
                                                                                    dtype=torch.float64) - 1.0
    atlas_image = torch.rand(2, 3, size, 2 * size + gap, dtype=torch.float64, generator=g)
    light = Light(direction=(0.3, -0.5, 1.0), ambient=0.3, diffuse=0.8)
    img, frag = render_textured(_atlas(faces, corner, size, gap), verts, _k(9.0, 4.2, 3.1)[0], atlas_image, (7, 9),
                                light=light)
    assert img.shape == (2, 3, 7, 9)
    assert int(frag.mask.sum()) >= 40 and len(set(frag.pix_to_face[frag.mask].tolist())) == 4
    ref = _naive_render(verts, faces, corner, atlas_image, frag, light)
    torch.testing.assert_close(img, ref, atol=1e-10, rtol=0)


def test_atlas_image_shape_and_dtype_are_checked():
    verts, faces = _square()
    atlas = _atlas(faces, torch.zeros(2, 3, 2, dtype=torch.float64))
    good = _uniform((0.5, 0.5, 0.5))
    with pytest.raises(ValueError, match="atlas_image"):
        render_textured(atlas, verts, _k(8.0, 3.5, 3.5), good[:, :, :, :-1], (8, 8))  # width is 2 S + G
    with pytest.raises(ValueError, match="atlas_image"):
        render_textured(atlas, verts, _k(8.0, 3.5, 3.5), good.expand(2, -1, -1, -1), (8, 8))  # batch of 2
    with pytest.raises(TypeError, match="atlas_image"):
        render_textured(atlas, verts, _k(8.0, 3.5, 3.5), (good * 255).to(torch.uint8), (8, 8))
