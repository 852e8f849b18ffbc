"""Unified UV surface space: round trips, flows, occlusion and the object texture."""
import math

import pytest
import torch

from hogan.render import interpolate_face_attrs, project, rasterize, sample_at
from hogan.render.atlas import AtlasPart, SurfaceAtlas, face_topology_codes, texture_to_chart
from hogan.render.surface import (
    SurfaceMaps,
    atlas_to_image,
    build_surface_maps,
    flow_maps,
    part_masks,
    rasterize_posed,
    source_to_atlas,
    topology_maps,
)

H = W = 64
F_PIX = 300.0


def grid_part(n, half, z, centre=(0.0, 0.0), texture=None, name="part", bump=0.0):
    """A (n x n)-vertex grid facing the camera with UVs = normalised grid coordinates."""
    t = torch.linspace(0, 1, n)
    v, u = torch.meshgrid(t, t, indexing="ij")
    x = centre[0] + (u - 0.5) * 2 * half
    y = centre[1] + (0.5 - v) * 2 * half  # v up -> y (image down) decreases with v
    zz = z + bump * torch.sin(math.pi * u) * torch.sin(math.pi * v)
    verts = torch.stack([x, y, zz], -1).reshape(-1, 3)
    uvs = torch.stack([u, v], -1).reshape(-1, 2)
    faces = []
    for i in range(n - 1):
        for j in range(n - 1):
            a, b, c, d = i * n + j, i * n + j + 1, (i + 1) * n + j, (i + 1) * n + j + 1
            faces += [[a, b, d], [a, d, c]]
    faces = torch.tensor(faces)
    part = AtlasPart(faces=faces, uvs=uvs, face_uvs=faces.clone(), num_verts=n * n, texture=texture, name=name)
    return part, verts


def smooth_texture(size=64, phase=0.0):
    t = torch.linspace(0, 1, size)
    yy, xx = torch.meshgrid(t, t, indexing="ij")
    r = 0.5 + 0.35 * torch.sin(2 * math.pi * (1.5 * xx + phase))
    g = 0.5 + 0.35 * torch.cos(2 * math.pi * (1.0 * yy - phase))
    b = 0.5 + 0.3 * torch.sin(2 * math.pi * (xx + yy))
    return torch.stack([r, g, b])


def K_of(bsz=1, cx=W / 2, cy=H / 2):
    K = torch.tensor([[F_PIX, 0.0, cx], [0.0, F_PIX, cy], [0.0, 0.0, 1.0]])
    return K[None].repeat(bsz, 1, 1)


def render_textured(verts, part, texture, K):
    """Independent renderer: rasterize, interpolate UVs, sample the texture. Output in [-1, 1]."""
    scr = project(verts[None], K)
    frag = rasterize(scr, part.faces, (H, W))
    uv = interpolate_face_attrs(frag, part.uvs[part.face_uvs])  # (1, H, W, 2)
    xy = torch.stack([uv[..., 0] * texture.shape[2], (1 - uv[..., 1]) * texture.shape[1]], -1)
    img = sample_at(texture[None], xy, padding_mode="border") * 2 - 1
    return img * frag.mask[:, None].float(), frag


@pytest.fixture()
def scene():
    hand, hv = grid_part(13, 0.04, 0.5, name="hand", bump=-0.01)
    obj, ov = grid_part(7, 0.015, 0.45, centre=(0.02, 0.0), texture=smooth_texture(32, 0.3), name="obj")
    atlas = SurfaceAtlas(hand, [obj], size=64)
    return atlas, hand, hv, obj, ov


def test_identity_pose_round_trip_reproduces_visible_source(scene):
    atlas, hand, hv, obj, ov = scene
    hand_tex = smooth_texture(64)
    img, frag = render_textured(hv, hand, hand_tex, K_of())
    far = ov + torch.tensor([1.0, 0.0, 0.0])  # object out of view: only the hand is seen
    verts = atlas.combine_vertices(hv[None], [far], torch.tensor([0]))
    maps = build_surface_maps(atlas, verts, verts, K_of(), K_of(), img, torch.tensor([0]))
    m = maps.mask_hand_tgt[0, 0] > 0
    inner = -torch.nn.functional.max_pool2d(-m.float()[None, None], 5, 1, 2)[0, 0] > 0  # erode 2 px
    err = (maps.coarse_tgt[0][:, inner] - img[0][:, inner]) ** 2
    psnr = 10 * math.log10(4.0 / err.mean().item())  # images in [-1, 1]: peak-to-peak 2
    assert psnr > 32, psnr
    s = atlas.size
    hand_chart = maps.uv_mask[0, 0, :, :s] > 0
    assert maps.uv_visible[0, 0, :, :s][hand_chart].mean() > 0.95


def test_image_plane_shift_gives_known_flow(scene):
    atlas, hand, hv, obj, ov = scene
    img, _ = render_textured(hv, hand, smooth_texture(64), K_of())
    verts = atlas.combine_vertices(hv[None], [ov], torch.tensor([0]))
    dx, dy = 3.0, -2.0
    # Moving the principal point shifts every projected point by exactly (dx, dy) pixels.
    maps = build_surface_maps(atlas, verts, verts, K_of(), K_of(cx=W / 2 + dx, cy=H / 2 + dy), img,
                              torch.tensor([0]))
    valid = maps.flow_valid[0, 0] > 0
    assert valid.sum() > 300
    torch.testing.assert_close(maps.flow_src_from_tgt[0, 0][valid], torch.full((int(valid.sum()),), -dx), atol=1e-3, rtol=0)
    torch.testing.assert_close(maps.flow_src_from_tgt[0, 1][valid], torch.full((int(valid.sum()),), -dy), atol=1e-3, rtol=0)
    # flow_valid lies on target hand pixels only; the flow is zero on the background.
    assert (maps.mask_hand_tgt[0, 0][valid] == 1).all()
    bg = (maps.mask_hand_tgt + maps.mask_obj_tgt)[0, 0] == 0
    assert (maps.flow_src_from_tgt[0][:, bg] == 0).all()
    # The coarse target is the source shifted by (dx, dy) on hand pixels seen in both.
    shifted = torch.roll(img, shifts=(int(dy), int(dx)), dims=(2, 3))
    inner = -torch.nn.functional.max_pool2d(-valid.float()[None, None], 5, 1, 2)[0, 0] > 0
    assert (maps.coarse_tgt[0][:, inner] - shifted[0][:, inner]).abs().mean() < 0.03


def test_face_hidden_in_source_is_occluded_and_filled(scene):
    atlas, hand, hv, obj, ov = scene
    img, _ = render_textured(hv, hand, smooth_texture(64), K_of())
    src = atlas.combine_vertices(hv[None], [ov], torch.tensor([0]))          # object in front of the hand
    tgt = atlas.combine_vertices(hv[None], [ov + torch.tensor([1.0, 0.0, 0.0])], torch.tensor([0]))  # object gone
    fill = -0.75
    maps = build_surface_maps(atlas, src, tgt, K_of(), K_of(), img, torch.tensor([0]), fill_value=fill)
    # Hand faces behind the object in the source: their texels are not visible.
    behind = (maps.mask_hand_tgt[0, 0] > 0) & (maps.mask_obj_src[0, 0] > 0)
    seen = (maps.mask_hand_tgt[0, 0] > 0) & (maps.mask_hand_src[0, 0] > 0)
    assert behind.sum() > 40
    inner_behind = -torch.nn.functional.max_pool2d(-behind.float()[None, None], 5, 1, 2)[0, 0] > 0
    torch.testing.assert_close(maps.coarse_tgt[0][:, inner_behind], torch.full((3, int(inner_behind.sum())), fill))
    # Texel visibility agrees with an independent depth test in the source: a texel of the hand
    # chart is hidden exactly when its source pixel shows the object.
    n_hand = atlas._hand_tex_idx.numel()
    vis = maps.uv_visible[0, 0].reshape(-1)[atlas._hand_tex_idx]
    xy = maps.uv_to_src[0].reshape(-1, 2)[atlas._hand_tex_idx]
    i, j = xy[:, 1].floor().long().clamp(0, H - 1), xy[:, 0].floor().long().clamp(0, W - 1)
    shows_obj = maps.mask_obj_src[0, 0][i, j] > 0
    agree = (vis > 0) == ~shows_obj
    assert agree.float().mean() > 0.97 and n_hand > 1000
    # Seen parts keep the source appearance.
    inner_seen = -torch.nn.functional.max_pool2d(-seen.float()[None, None], 5, 1, 2)[0, 0] > 0
    assert (maps.coarse_tgt[0][:, inner_seen] - img[0][:, inner_seen]).abs().mean() < 0.03


def test_object_chart_carries_the_known_texture(scene):
    atlas, hand, hv, obj, ov = scene
    img = torch.zeros(1, 3, H, W)
    verts = atlas.combine_vertices(hv[None], [ov], torch.tensor([0]))
    maps = build_surface_maps(atlas, verts, verts, K_of(), K_of(), img, torch.tensor([0]))
    x0 = atlas.size + atlas.gap
    chart = maps.texture_u[0, :, :, x0:]
    torch.testing.assert_close(chart, atlas.chart_textures[0] * maps.uv_mask[0, :, :, x0:])
    # The coarse object pixels equal an independent rendering of the object with its texture.
    ref, frag = render_textured(ov, obj, obj.texture, K_of())
    m = (maps.mask_obj_tgt[0, 0] > 0) & frag.mask[0]
    inner = -torch.nn.functional.max_pool2d(-m.float()[None, None], 3, 1, 1)[0, 0] > 0
    assert inner.sum() > 50
    assert (maps.coarse_tgt[0][:, inner] - ref[0][:, inner]).abs().max() < 0.08
    # Texture editing: an explicit texture replaces the chart.
    red = torch.zeros(1, 3, 16, 16)
    red[:, 0] = 1.0
    maps2 = build_surface_maps(atlas, verts, verts, K_of(), K_of(), img, torch.tensor([0]), object_texture=red)
    obj_px = maps2.mask_obj_tgt[0, 0] > 0
    expect = torch.tensor([1.0, -1.0, -1.0])[:, None].expand(3, int(inner.sum()))
    torch.testing.assert_close(maps2.coarse_tgt[0][:, inner], expect, atol=1e-5, rtol=0)
    assert obj_px.sum() > 0


def test_topology_maps_are_face_constant_centroid_codes(scene):
    atlas, hand, hv, obj, ov = scene
    verts = atlas.combine_vertices(hv[None], [ov], torch.tensor([0]))
    maps = build_surface_maps(atlas, verts, verts, K_of(), K_of(), torch.zeros(1, 3, H, W), torch.tensor([0]))
    p2f = maps.frag_tgt.pix_to_face[0]
    fh = atlas.num_hand_faces
    for f in torch.unique(p2f[p2f >= 0])[:40].tolist():
        codes = maps.topo_tgt[0][:, p2f == f].T
        if f < fh:
            uv = hand.uvs[hand.face_uvs[f]].mean(0)
            want = torch.tensor([uv[0], 1 - uv[1], 1.0, 0.0])
        else:
            uv = obj.uvs[obj.face_uvs[f - fh]].mean(0)
            want = torch.tensor([uv[0], 1 - uv[1], 0.0, 1.0])
        torch.testing.assert_close(codes, want[None].expand_as(codes), atol=1e-5, rtol=0)
    bg = p2f < 0
    assert (maps.topo_tgt[0][:, bg] == 0).all()
    th, to = SurfaceMaps.topo_hand(maps.topo_tgt), SurfaceMaps.topo_obj(maps.topo_tgt)
    assert ((th[:, 2] > 0) == (maps.mask_hand_tgt[:, 0] > 0)).all()
    assert ((to[:, 2] > 0) == (maps.mask_obj_tgt[:, 0] > 0)).all()
    assert (th[:, :2][(th[:, 2:3] == 0).expand(-1, 2, -1, -1)] == 0).all()


def test_several_objects_per_atlas_and_batch():
    hand, hv = grid_part(9, 0.04, 0.5, name="hand")
    o0, v0 = grid_part(5, 0.015, 0.45, centre=(0.02, 0.0), texture=smooth_texture(16), name="o0")
    o1, v1 = grid_part(6, 0.02, 0.45, centre=(-0.02, 0.0), texture=smooth_texture(16, 0.5), name="o1")
    atlas = SurfaceAtlas(hand, [o0, o1], size=32)
    idx = torch.tensor([1, 0])
    verts = atlas.combine_vertices(hv[None].repeat(2, 1, 1), [v1, v0], idx)
    maps = build_surface_maps(atlas, verts, verts, K_of(2), K_of(2), torch.zeros(2, 3, H, W), idx)
    p2f = maps.frag_tgt.pix_to_face
    f0, f1, f2 = atlas.obj_face_offsets
    seen0 = p2f[0][p2f[0] >= f0]
    assert seen0.numel() > 0 and (seen0 >= f1).all()          # sample 0 shows object 1 only
    seen1 = p2f[1][p2f[1] >= f0]
    assert seen1.numel() > 0 and (seen1 < f1).all()           # sample 1 shows object 0 only
    x0 = atlas.size + atlas.gap
    torch.testing.assert_close(maps.texture_u[0, :, :, x0:], atlas.chart_textures[1] * maps.uv_mask[0, :, :, x0:])
    with pytest.raises(ValueError, match="obj_idx"):
        atlas.combine_vertices(hv[None], [v0], torch.tensor([2]))


def test_input_checks(scene):
    atlas, hand, hv, obj, ov = scene
    verts = atlas.combine_vertices(hv[None], [ov], torch.tensor([0]))
    with pytest.raises(ValueError, match="src_verts"):
        build_surface_maps(atlas, verts[:, :-1], verts, K_of(), K_of(), torch.zeros(1, 3, H, W), torch.tensor([0]))
    with pytest.raises(ValueError, match="src_image"):
        build_surface_maps(atlas, verts, verts, K_of(), K_of(), torch.zeros(1, 4, H, W), torch.tensor([0]))
    with pytest.raises(ValueError, match="uvs"):
        AtlasPart(faces=hand.faces, uvs=hand.uvs * 2, face_uvs=hand.face_uvs, num_verts=hand.num_verts)
    with pytest.raises(ValueError, match="texture"):
        SurfaceAtlas(hand, [AtlasPart(obj.faces, obj.uvs, obj.face_uvs, obj.num_verts)])


# -- the per-equation functions -------------------------------------------------------------------

def test_part_masks_match_a_naive_loop():
    g = torch.Generator().manual_seed(0)
    p2f = torch.randint(-8, 30, (2, 5, 7), generator=g).clamp_min(-1)  # about 1 in 5 empty
    fh = 11
    m = part_masks(p2f, fh)
    for b in range(2):
        for i in range(5):
            for j in range(7):
                f = int(p2f[b, i, j])
                assert bool(m.hand[b, i, j]) == (0 <= f < fh)
                assert bool(m.obj[b, i, j]) == (f >= fh)
                assert bool(m.fg[b, i, j]) == (f != -1)
    assert m.hand.dtype == torch.bool and m.hand.shape == p2f.shape
    assert m.hand.any() and m.obj.any() and (~m.fg).any()


def test_texture_to_chart_constant_and_linear_textures():
    size, ht, wt = 8, 12, 20
    const = torch.tensor([0.2, 0.5, 0.9])[None, :, None, None].expand(2, 3, ht, wt).contiguous()
    torch.testing.assert_close(texture_to_chart(const, size), const[:, :, :size, :size], atol=1e-6, rtol=0)
    # A texture linear in its pixel centres: chart texel (x, y) reads it at (x Wt / S, y Ht / S),
    # all at least half a pixel inside here, where bilinear sampling is exact.
    yy, xx = torch.meshgrid(torch.arange(ht) + 0.5, torch.arange(wt) + 0.5, indexing="ij")
    lin = torch.stack([0.03 * xx + 0.01 * yy, -0.02 * yy + 0.5])[None]  # (1, 2, Ht, Wt)
    cy, cx = torch.meshgrid(torch.arange(size) + 0.5, torch.arange(size) + 0.5, indexing="ij")
    px, py = cx * wt / size, cy * ht / size
    want = torch.stack([0.03 * px + 0.01 * py, -0.02 * py + 0.5])[None]
    got = texture_to_chart(lin, size)
    assert got.shape == (1, 2, size, size)
    torch.testing.assert_close(got, want, atol=1e-5, rtol=0)
    # Chart row 0 is v = 1, i.e. the texture's top row: a top-bright texture stays top-bright.
    top = torch.zeros(1, 1, 4, 4)
    top[:, :, 0] = 1.0
    chart = texture_to_chart(top, 4)
    assert chart[0, 0, 0].min() == 1.0 and chart[0, 0, 3].max() == 0.0


def test_face_topology_codes_and_topology_maps_on_a_hand_built_case():
    corners = torch.tensor([[[0.0, 0.0], [3.0, 0.0], [0.0, 6.0]],
                            [[13.0, 3.0], [16.0, 3.0], [16.0, 6.0]]])
    hand = face_topology_codes(corners[:1], size=6, x_offset=0.0, is_hand=True)
    obj = face_topology_codes(corners[1:], size=6, x_offset=10.0, is_hand=False)
    torch.testing.assert_close(hand, torch.tensor([[1 / 6, 2 / 6, 1.0, 0.0]]))
    torch.testing.assert_close(obj, torch.tensor([[5 / 6, 4 / 6, 0.0, 1.0]]))
    code = torch.cat([hand, obj])
    p2f = torch.tensor([[[-1, 0, 1], [1, 1, -1]]])
    topo = topology_maps(p2f, code)
    assert topo.shape == (1, 4, 2, 3)
    want = torch.zeros(1, 4, 2, 3)
    for (i, j), f in {(0, 1): 0, (0, 2): 1, (1, 0): 1, (1, 1): 1}.items():
        want[0, :, i, j] = code[f]
    assert torch.equal(topo, want)
    th, to = SurfaceMaps.topo_hand(topo), SurfaceMaps.topo_obj(topo)
    assert torch.equal(th[0, :, 0, 1], torch.tensor([1 / 6, 2 / 6, 1.0])) and (th[0, :, 1] == 0).all()
    assert torch.equal(to[0, :, 1, 0], torch.tensor([5 / 6, 4 / 6, 1.0])) and (to[0, :, 0, 1] == 0).all()


def test_source_to_atlas_projects_each_texel_point(scene):
    """``T_{u<-s}`` on the hand chart equals the projection of the texel's surface point taken
    from an independent route (:meth:`SurfaceAtlas.hand_chart_points`), and the chart masks agree
    with ``F^u``."""
    atlas, hand, hv, obj, ov = scene
    verts = atlas.combine_vertices(hv[None], [ov + torch.tensor([1.0, 0.0, 0.0])], torch.tensor([0]))
    img = torch.rand(1, 3, H, W, generator=torch.Generator().manual_seed(1)) * 2 - 1
    frag = rasterize_posed(atlas, verts, K_of(), (H, W))
    tex = source_to_atlas(atlas, verts, K_of(), frag, img, torch.tensor([0]), fill_value=-0.5)
    s = atlas.size
    pts, mask = atlas.hand_chart_points(hv)
    want = project(pts[mask][None], K_of())[0, :, :2]
    torch.testing.assert_close(tex.uv_to_src[0, :, :s][mask], want, atol=1e-4, rtol=0)
    assert torch.equal(tex.uv_mask[0, 0] > 0, atlas.face_index_map(0) >= 0)
    # The hand faces the camera, nothing hides it: every hand texel is visible and holds the
    # source colour at its projection (not the fill value).
    vis = tex.uv_visible[0, 0, :, :s][mask]
    assert vis.mean() > 0.95
    colour = sample_at(img, want[None, :, None, :])[0, :, :, 0]
    torch.testing.assert_close(tex.texture_u[0, :, :, :s][:, mask][:, vis > 0], colour[:, vis > 0], atol=1e-5, rtol=0)
    assert (tex.texture_u[0, :, :, :s][:, mask][:, vis == 0] == -0.5).all()


def test_atlas_to_image_interpolates_corner_positions_and_samples_the_texture(scene):
    atlas, hand, hv, obj, ov = scene
    verts = atlas.combine_vertices(hv[None], [ov], torch.tensor([0]))
    frag = rasterize_posed(atlas, verts, K_of(), (H, W))
    # A texture linear in atlas pixel coordinates: Eq. 5 must give back T_{t<-u} (Eq. 4).
    yy, xx = torch.meshgrid(torch.arange(atlas.size) + 0.5, torch.arange(atlas.width) + 0.5, indexing="ij")
    tex = torch.stack([xx / atlas.width, yy / atlas.size])[None]
    out = atlas_to_image(atlas, frag, tex)
    want_uv = interpolate_face_attrs(frag, atlas.face_corner_uv)  # independent interpolation
    torch.testing.assert_close(out.to_uv, want_uv, atol=1e-4, rtol=0)
    fg = frag.pix_to_face[0] >= 0
    inner = (out.to_uv[0, ..., 0] > 1) & (out.to_uv[0, ..., 0] < atlas.width - 1) & \
        (out.to_uv[0, ..., 1] > 1) & (out.to_uv[0, ..., 1] < atlas.size - 1) & fg
    assert inner.sum() > 200
    torch.testing.assert_close(out.image[0, 0][inner], out.to_uv[0, ..., 0][inner] / atlas.width, atol=1e-5, rtol=0)
    torch.testing.assert_close(out.image[0, 1][inner], out.to_uv[0, ..., 1][inner] / atlas.size, atol=1e-5, rtol=0)
    assert (out.image[0][:, ~fg] == 0).all() and (out.to_uv[0][~fg] == 0).all()
    m = part_masks(frag.pix_to_face, atlas.num_hand_faces)
    assert torch.equal(out.mask_hand[:, 0] > 0, m.hand) and torch.equal(out.mask_obj[:, 0] > 0, m.obj)


def test_flow_maps_vanish_for_an_unchanged_pose(scene):
    atlas, hand, hv, obj, ov = scene
    verts = atlas.combine_vertices(hv[None], [ov], torch.tensor([0]))
    frag = rasterize_posed(atlas, verts, K_of(), (H, W))
    flow = flow_maps(atlas, verts, K_of(), frag, frag)
    m = part_masks(frag.pix_to_face, atlas.num_hand_faces)
    assert flow.flow_src_from_tgt.abs().max() < 1e-3
    assert torch.equal(flow.tgt_visible[:, 0] > 0, m.fg)  # every seen point is seen where it is
    assert torch.equal(flow.flow_valid[:, 0] > 0, m.hand)


def test_atlas_image_lays_out_hand_gap_and_object_chart(scene):
    atlas, *_ = scene
    s, g = atlas.size, atlas.gap
    skin = torch.rand(3, s, s, generator=torch.Generator().manual_seed(2))
    img = atlas.atlas_image(skin, 0)
    assert img.shape == (3, s, atlas.width)
    assert torch.equal(img[:, :, :s], skin) and (img[:, :, s:s + g] == 0).all()
    assert torch.equal(img[:, :, s + g:], (atlas.chart_textures[0] + 1) / 2)
    with pytest.raises(ValueError, match="obj_idx"):
        atlas.atlas_image(skin, 1)


def test_atlas_parts_live_in_the_render_layer():
    import hogan.pipeline
    import hogan.render.atlas as atlas_mod

    assert hogan.pipeline.hand_atlas_part is atlas_mod.hand_atlas_part
    assert hogan.pipeline.object_atlas_part is atlas_mod.object_atlas_part


# -- the covered-pixel / cached-table implementations against the plain full-map formulas --------

def _ref_project(points, K):
    cam = torch.matmul(points, K.transpose(1, 2))
    z = points[..., 2:3]
    denom = torch.where(z.abs() < 1e-9, torch.full_like(z, 1e-9), z)
    return torch.cat([cam[..., :2] / denom + 0.5, z], -1)


def _ref_points(verts, faces, face, bary):
    corners = faces[face.clamp_min(0)]
    out = None
    for k in range(3):
        term = torch.gather(verts, 1, corners[..., k:k + 1].expand(-1, -1, 3)) * bary[..., k:k + 1]
        out = term if out is None else out.add_(term)
    return out * (face >= 0)[..., None].to(out.dtype)


def _ref_visible(face, z, xy, frag, fh, tol):
    bsz, h, w = frag.pix_to_face.shape
    j, i = torch.floor(xy[..., 0]).long(), torch.floor(xy[..., 1]).long()
    inside = (j >= 0) & (j < w) & (i >= 0) & (i < h)
    lin = torch.where(inside, i * w + j, torch.zeros_like(i))
    seen = torch.gather(frag.pix_to_face.reshape(bsz, -1), 1, lin)
    zseen = torch.gather(frag.zbuf.reshape(bsz, -1), 1, lin)
    same_part = (seen >= 0) & ((seen < fh) == (face < fh))
    return inside & (face >= 0) & ((seen == face) | (same_part & ((z - zseen).abs() <= tol)))


def _reference_maps(atlas, src_verts, tgt_verts, K, image, obj_idx, fill=0.25, tol=0.004):
    """Every map with full-size tensors and the formulas of the module docs, one step at a time."""
    bsz, _, h, w = image.shape
    fh, size, aw = atlas.num_hand_faces, atlas.size, atlas.width
    frag_s = rasterize(_ref_project(src_verts, K), atlas.faces, (h, w))
    frag_t = rasterize(_ref_project(tgt_verts, K), atlas.faces, (h, w))
    t_idx, t_face, t_bary = atlas.texel_tables(obj_idx)
    pts = _ref_points(src_verts, atlas.faces, t_face, t_bary)
    xy = _ref_project(pts, K)[..., :2]
    vis = _ref_visible(t_face, pts[..., 2], xy, frag_s, fh, tol)
    colour = sample_at(image, xy[:, :, None, :])[..., 0].transpose(1, 2)
    colour = torch.where((vis & (t_face < fh))[..., None], colour, torch.full_like(colour, fill))
    valid = t_face >= 0
    flat = torch.where(valid, t_idx, torch.full_like(t_idx, size * aw))
    out = {}
    xy0 = torch.where(valid[..., None], xy, torch.zeros_like(xy))
    for name, val, ch in [("texture_u", colour, 3), ("uv_to_src", xy0, 2), ("uv_visible", vis.float()[..., None], 1),
                          ("uv_mask", valid.float()[..., None], 1)]:
        buf = torch.zeros(bsz, size * aw + 1, ch).scatter_(1, flat[..., None].expand(-1, -1, ch), val)
        out[name] = buf[:, :-1].view(bsz, size, aw, ch)
    tex = out["texture_u"].permute(0, 3, 1, 2).clone()
    x0 = size + atlas.gap
    tex[:, :, :, x0:x0 + size] = atlas.chart_textures[obj_idx]
    mask = out["uv_mask"].permute(0, 3, 1, 2)
    out["texture_u"], out["uv_mask"] = tex * mask, mask
    out["uv_visible"] = out["uv_visible"].permute(0, 3, 1, 2)
    for side, frag in (("tgt", frag_t), ("src", frag_s)):
        face, bary = frag.pix_to_face.reshape(bsz, -1), frag.bary.reshape(bsz, -1, 3)
        cuv = atlas.face_corner_uv[face.clamp_min(0)]
        uv = cuv[:, :, 0] * bary[..., 0:1] + cuv[:, :, 1] * bary[..., 1:2] + cuv[:, :, 2] * bary[..., 2:3]
        fg = (face >= 0)[..., None]
        uv = (uv * fg).view(bsz, h, w, 2)
        out[f"{side}_to_uv"] = uv
        out[f"coarse_{side}"] = sample_at(out["texture_u"], uv) * fg.view(bsz, 1, h, w)
        topo = torch.where(fg, atlas.face_code[face.clamp_min(0)], torch.zeros(1))
        out[f"topo_{side}"] = topo.view(bsz, h, w, 4).permute(0, 3, 1, 2)
    face_t, bary_t = frag_t.pix_to_face.reshape(bsz, -1), frag_t.bary.reshape(bsz, -1, 3)
    pts_t = _ref_points(src_verts, atlas.faces, face_t, bary_t)
    xy_t = _ref_project(pts_t, K)[..., :2]
    ii, jj = torch.meshgrid(torch.arange(h) + 0.5, torch.arange(w) + 0.5, indexing="ij")
    base = torch.stack([jj, ii], -1).view(1, -1, 2)
    fg_t = (face_t >= 0)[..., None]
    flow = torch.where(fg_t, xy_t - base, torch.zeros_like(xy_t))
    out["flow_src_from_tgt"] = flow.view(bsz, h, w, 2).permute(0, 3, 1, 2)
    fg_vis = _ref_visible(face_t, pts_t[..., 2], xy_t, frag_s, fh, tol)
    out["tgt_visible"] = fg_vis.view(bsz, 1, h, w).float()
    out["flow_valid"] = (fg_vis & (face_t < fh)).view(bsz, 1, h, w).float()
    return out, frag_s, frag_t


def test_maps_equal_the_full_map_formulas_bit_for_bit():
    # Two samples showing different objects (texel lists of different lengths: padding), a
    # target pose that moves and tilts the meshes (flow, occlusion, parts leaving the image).
    hand, hv = grid_part(11, 0.04, 0.5, name="hand", bump=-0.01)
    o0, v0 = grid_part(5, 0.015, 0.45, centre=(0.02, 0.0), texture=smooth_texture(16), name="o0")
    o1, v1 = grid_part(8, 0.025, 0.47, centre=(-0.015, 0.01), texture=smooth_texture(16, 0.5), name="o1", bump=0.01)
    atlas = SurfaceAtlas(hand, [o0, o1], size=48)
    idx = torch.tensor([1, 0])
    src = atlas.combine_vertices(hv[None].repeat(2, 1, 1), [v1, v0], idx)
    c, s = math.cos(0.3), math.sin(0.3)
    rot = torch.tensor([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    centre = torch.tensor([0.0, 0.0, 0.48])
    tgt = (src - centre) @ rot.T + centre + torch.tensor([0.012, -0.004, 0.0])
    image = torch.rand(2, 3, H, W, generator=torch.Generator().manual_seed(0)) * 2 - 1
    ref, frag_s, frag_t = _reference_maps(atlas, src, tgt, K_of(2), image, idx)
    maps = build_surface_maps(atlas, src, tgt, K_of(2), K_of(2), image, idx, fill_value=0.25)
    for name, want in ref.items():
        got = getattr(maps, name)
        assert got.shape == want.shape and torch.equal(got, want), name
    for got, want in ((maps.frag_src, frag_s), (maps.frag_tgt, frag_t)):
        assert torch.equal(got.pix_to_face, want.pix_to_face) and torch.equal(got.bary, want.bary)
        assert torch.equal(got.zbuf, want.zbuf)
    # the per-equation entry points give the same maps
    assert torch.equal(topology_maps(frag_t.pix_to_face, atlas.face_code), ref["topo_tgt"])
    assert torch.equal(atlas_to_image(atlas, frag_s, ref["texture_u"]).image, ref["coarse_src"])
    flow = flow_maps(atlas, src, K_of(2), frag_s, frag_t)
    assert torch.equal(flow.flow_src_from_tgt, ref["flow_src_from_tgt"])
    assert torch.equal(flow.tgt_visible, ref["tgt_visible"])
    assert maps.tgt_visible.sum() > 50 and (maps.tgt_visible < (maps.frag_tgt.mask[:, None].float())).any()
    assert (maps.frag_tgt.mask.float().mean(dim=(1, 2)) < 0.9).all()


def test_project_without_autograd_equals_the_autograd_path():
    g = torch.Generator().manual_seed(1)
    pts = torch.randn(3, 5000, 3, generator=g) * 0.1 + torch.tensor([0.0, 0.0, 0.4])
    pts[0, :7, 2] = torch.tensor([0.0, -0.0, 1e-12, -1e-12, -0.3, float("nan"), 2.0])
    K = K_of(3) + torch.randn(3, 3, 3, generator=g) * torch.tensor([[1.0, 0.1, 1.0], [0.0, 1.0, 1.0], [0.0, 0.0, 0.0]])
    fast = project(pts, K)
    slow = project(pts.clone().requires_grad_(True), K).detach()
    assert torch.equal(fast.nan_to_num(123.0), slow.nan_to_num(123.0))
    assert torch.equal(fast[..., 2].nan_to_num(123.0), pts[..., 2].nan_to_num(123.0))
