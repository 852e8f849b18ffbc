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
