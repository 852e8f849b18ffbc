"""GeometryPipeline on real (tiny synthetic) geometry: the classical baseline, the hand-texture
completion, the known-background masks and the generator-input options."""
import os

import pytest
import torch
import torch.nn.functional as F

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = os.path.join(ROOT, "configs", "synthetic_tiny.yaml")


@pytest.fixture(scope="module")
def setup(synthetic_cache):
    from hogan.data import collate_pairs
    from hogan.data.pairs import PairDataset
    from hogan.pipeline import GeometryPipeline
    from hogan.config import load_config
    from hogan.data.factory import build_pair_dataset

    cfg = load_config(TINY, ["data.bg_dilate=3"])
    base, _ = build_pair_dataset(cfg.data, "test")
    pairs = [(0, 3), (1, 2), (4, 6), (5, 7)]
    batch = collate_pairs([PairDataset(base, mode="fixed", pairs=pairs)[i] for i in range(len(pairs))])
    pipe = GeometryPipeline.from_config(cfg.data, base=base)
    maps = pipe.surface_maps(batch)
    return pipe, batch, maps


def _bilinear_footprint(mask_atlas, uv):
    """1 where a bilinear lookup at atlas pixel coords ``uv (B, H, W, 2)`` touches a texel of ``mask_atlas``."""
    from hogan.render.warp import sample_at

    return (sample_at(mask_atlas, uv) > 0).float()


def test_render_texture_of_the_plain_texture_is_the_coarse_target(setup):
    pipe, _, maps = setup
    tgt, src = pipe.render_texture(maps, maps.texture_u)
    assert torch.equal(tgt, maps.coarse_tgt) and torch.equal(src, maps.coarse_src)


def test_hand_completion_changes_only_unseen_hand_texels(setup):
    pipe, _, maps = setup
    done = pipe.complete_hand_texture(maps)
    s = pipe.atlas.size
    unseen = torch.zeros_like(maps.uv_mask)
    unseen[..., :s] = maps.uv_mask[..., :s] * (1 - maps.uv_visible[..., :s])
    assert unseen.sum() > 0
    changed = (done != maps.texture_u).any(1, keepdim=True)
    assert not bool(changed[unseen == 0].any())           # visible texels, gutters, object chart untouched
    assert changed[unseen == 1].float().mean() > 0.9       # the unseen ones no longer hold the constant fill
    assert float(done.min()) >= -1 and float(done.max()) <= 1


def test_classical_equals_the_coarse_composite_outside_the_hole_and_the_unseen_texels(setup):
    pipe, batch, maps = setup
    src = batch["src"]["image"].float()
    out = pipe.classical_image(src, maps)
    fg_t, fg_s = maps.mask_fg_tgt, maps.mask_fg_src
    coarse = maps.coarse_tgt.clamp(-1, 1) * fg_t + src * (1 - fg_t)       # written out, not the helper
    s = pipe.atlas.size
    unseen = torch.zeros_like(maps.uv_mask)
    unseen[..., :s] = maps.uv_mask[..., :s] * (1 - maps.uv_visible[..., :s])
    touches_unseen = _bilinear_footprint(unseen, maps.tgt_to_uv) * fg_t
    hole = (1 - fg_t) * F.max_pool2d(fg_s, 3, stride=1, padding=1)       # seam band 3 in this config
    same = (1 - touches_unseen) * (1 - hole)
    assert same.mean() > 0.5 and hole.sum() > 0 and touches_unseen.sum() > 0
    diff = (out - coarse).abs().amax(1, keepdim=True)
    assert float(diff[same > 0].max()) == 0.0
    assert float(diff[hole > 0].max()) > 0                                 # the hole is filled, not the source
    assert float(out.min()) >= -1 and float(out.max()) <= 1
    # reusing the generator inputs' completions (this config makes the same ones) changes nothing
    inputs, _ = pipe.generator_inputs(batch, maps=maps)
    assert torch.equal(pipe.classical_image(src, maps, inputs), out)


def test_classical_fills_the_hole_from_known_pixels_only(setup):
    pipe, batch, maps = setup
    src = batch["src"]["image"].float()
    known = 1 - F.max_pool2d(maps.mask_fg_src, 3, stride=1, padding=1)
    other = src * known + (torch.rand_like(src) * 2 - 1) * (1 - known)   # new content wherever not known
    bg_t = 1 - maps.mask_fg_tgt
    a, b = pipe.classical_image(src, maps), pipe.classical_image(other, maps)
    assert torch.equal(a * bg_t, b * bg_t)


def test_generator_inputs_options(setup):
    from hogan.pipeline import GeometryPipeline

    pipe, batch, maps = setup
    src = batch["src"]["image"].float()
    fg_s, fg_t = maps.mask_fg_src, maps.mask_fg_tgt
    d_s = F.max_pool2d(fg_s, 3, stride=1, padding=1)
    d_t = F.max_pool2d(fg_t, 3, stride=1, padding=1)
    inputs, _ = pipe.generator_inputs(batch, maps=maps, aux_hole=True)   # tiny config: source / telea / telea
    assert torch.equal(inputs.bg_mask, 1 - d_s)
    assert torch.equal(inputs.paste_mask, 1 - d_t)
    assert torch.equal(inputs.bg_fill * inputs.bg_mask, src * inputs.bg_mask)
    assert torch.equal(inputs.tgt.coarse, pipe.render_texture(maps, pipe.complete_hand_texture(maps))[0].clamp(-1, 1))
    # the auxiliary hole is the previous sample's dilated source silhouette, cut out of the known mask
    assert torch.equal(inputs.aux_known, inputs.bg_mask * (1 - torch.roll(d_s, 1, dims=0)))
    assert float((inputs.bg_mask - inputs.aux_known).sum()) > 0
    official = GeometryPipeline(pipe.hand_model, pipe.objects, atlas_size=pipe.atlas.size, bg_dilate=3)
    plain, _ = official.generator_inputs(batch, maps=maps)
    assert torch.equal(plain.bg_mask, 1 - F.max_pool2d(torch.maximum(fg_s, fg_t), 3, stride=1, padding=1))
    assert plain.bg_fill is None and plain.aux_known is None
    assert torch.equal(plain.tgt.coarse, maps.coarse_tgt.clamp(-1, 1))


def test_pipeline_option_errors(setup):
    from hogan.pipeline import GeometryPipeline

    pipe = setup[0]
    for kw, match in ((dict(bg_known="both"), "bg_known"), (dict(hole_fill="lama"), "hole_fill"),
                      (dict(hand_fill="grey"), "hand_fill"), (dict(inpaint_radius=0), "inpaint_radius"),
                      (dict(bg_dilate=4), "bg_dilate")):
        with pytest.raises(ValueError, match=match):
            GeometryPipeline(pipe.hand_model, pipe.objects, atlas_size=pipe.atlas.size, **kw)


def test_from_config_takes_every_geometry_option_and_the_datasets_assets(synthetic_cache):
    from hogan.config import load_config
    from hogan.data.factory import build_assets, build_frame_dataset
    from hogan.pipeline import GeometryPipeline

    cfg = load_config(TINY, ["data.bg_dilate=5", "data.bg_known=union", "data.hole_fill=push_pull",
                             "data.hand_fill=constant", "data.inpaint_radius=3", "data.atlas_size=32"])
    base = build_frame_dataset(cfg.data, "test")
    pipe = GeometryPipeline.from_config(cfg.data, base=base)
    assert (pipe.bg_dilate, pipe.bg_known, pipe.hole_fill, pipe.hand_fill, pipe.inpaint_radius, pipe.atlas.size) == \
        (5, "union", "push_pull", "constant", 3.0, 32)
    hand, objects = build_assets(cfg.data, base)
    assert pipe.object_names == list(objects) == base.info["objects"]
    assert torch.equal(pipe.hand_model.faces.cpu(), hand.faces.cpu())
