"""Generator: fusion equation, outputs, ablation structure, presets, builder, autocast."""
import pytest
import torch

from hogan.models import (
    SPADE,
    FusionConfig,
    FusionHeads,
    Generator,
    GeneratorConfig,
    GeneratorOutput,
    SingleStreamGenerator,
    build_generator,
    count_parameters,
    fuse,
    make_dummy_inputs,
)

TINY = dict(base_channels=4, max_channels=16, n_down=2, n_res=2, n_spade_res=1, spade_hidden=8, sampler_kernel=3,
            sampler_hidden=8, fusion_kernel=3, edge_kernel=3)


@pytest.fixture(scope="module")
def inputs():
    return make_dummy_inputs(2, 32, 32, generator=torch.Generator().manual_seed(0))


def _images(seed):
    g = torch.Generator().manual_seed(seed)
    return [torch.rand(2, 3, 4, 4, generator=g) * 2 - 1 for _ in range(3)]


def test_fuse_limits_and_a_hand_computed_mixture():
    I_h, I_o, I_b = _images(0)
    one, zero = torch.ones(2, 1, 4, 4), torch.zeros(2, 1, 4, 4)
    assert torch.equal(fuse(I_h, I_o, I_b, one, one), I_h)
    assert torch.equal(fuse(I_h, I_o, I_b, zero, one), I_o)
    assert torch.equal(fuse(I_h, I_o, I_b, one, zero), I_b)
    assert torch.equal(fuse(I_h, I_o, I_b, zero, zero), I_b)
    # M_h = 0.25, M_f = 0.5, I_h = 1, I_o = -1, I_b = 0.2: (0.25 - 0.75) * 0.5 + 0.2 * 0.5 = -0.15
    val = fuse(torch.ones(1, 3, 1, 1), -torch.ones(1, 3, 1, 1), torch.full((1, 3, 1, 1), 0.2),
               torch.full((1, 1, 1, 1), 0.25), torch.full((1, 1, 1, 1), 0.5))
    torch.testing.assert_close(val, torch.full((1, 3, 1, 1), -0.15))


def test_fusion_heads_shapes_and_inputs():
    heads = FusionHeads()
    f = torch.randn(1, 64, 8, 8)
    m_h, m_f = heads(f, f, f)
    assert m_h.shape == m_f.shape == (1, 1, 8, 8)
    assert torch.all((m_h > 0) & (m_h < 1)) and torch.all((m_f > 0) & (m_f < 1))
    # M_h reads only the hand features.
    m_h2, m_f2 = heads(f, torch.zeros_like(f), torch.zeros_like(f))
    torch.testing.assert_close(m_h2, m_h, rtol=0, atol=0)
    assert not torch.allclose(m_f2, m_f)


def test_generator_outputs(inputs):
    torch.manual_seed(0)
    G = build_generator(GeneratorConfig(**TINY))
    assert isinstance(G, Generator)
    out = G(inputs)
    assert isinstance(out, GeneratorOutput) and out.has_masks
    for name in ("image", "image_src", "I_h", "I_o", "I_b", "I_h_src", "I_o_src", "I_b_src"):
        t = getattr(out, name)
        assert t.shape == (2, 3, 32, 32), name
        assert t.abs().max() <= 1, name
    for name in ("M_h", "M_f", "M_h_src", "M_f_src"):
        t = getattr(out, name)
        assert t.shape == (2, 1, 32, 32) and torch.all((t > 0) & (t < 1)), name
    torch.testing.assert_close(out.image, fuse(out.I_h, out.I_o, out.I_b, out.M_h, out.M_f))
    torch.testing.assert_close(out.image_src, fuse(out.I_h_src, out.I_o_src, out.I_b_src, out.M_h_src, out.M_f_src))
    assert out.I_b_src is out.I_b
    # The batched object pass equals a separate pass on the source maps.
    s = inputs.src
    torch.testing.assert_close(G.object(s.coarse, s.mask_obj, s.topo_obj)[0], out.I_o_src)


def test_every_parameter_gets_a_gradient(inputs):
    G = build_generator(GeneratorConfig(**TINY))
    out = G(inputs)
    (out.image.square().mean() + out.image_src.square().mean()).backward()
    missing = [n for n, p in G.named_parameters() if p.grad is None or p.grad.abs().sum() == 0]
    assert not missing


def test_input_checks(inputs):
    """The checks that depend on the generator config run at the entry point, ``forward``: the
    streams and U-Nets inside do not check again."""
    G = build_generator(GeneratorConfig(**dict(TINY, hand_topo_channels=4)))
    with pytest.raises(ValueError, match="topo_hand has 3 channels"):
        G(inputs)
    G = build_generator(GeneratorConfig(**dict(TINY, obj_topo_channels=5)))
    with pytest.raises(ValueError, match="topo_obj has 3 channels"):
        G(inputs)
    odd = make_dummy_inputs(1, 36, 36, generator=torch.Generator().manual_seed(0))
    for split in (True, False):
        G = build_generator(GeneratorConfig(**dict(TINY, n_down=3, split_and_combine=split)))
        with pytest.raises(ValueError, match="multiple of 2\\*\\*n_down = 8"):
            G(odd)
        with pytest.raises(TypeError, match="GeneratorInputs"):
            G(inputs.src)


def _spade_count(module):
    return sum(isinstance(m, SPADE) for m in module.modules())


def test_ablation_switches_change_the_structure():
    full = build_generator(GeneratorConfig(**TINY))
    assert _spade_count(full.hand) > 0 and _spade_count(full.object) > 0
    no_hand = build_generator(GeneratorConfig(**dict(TINY, hand_topology=False)))
    assert _spade_count(no_hand.hand) == 0 and _spade_count(no_hand.object) > 0
    no_obj = build_generator(GeneratorConfig(**dict(TINY, object_topology=False)))
    assert _spade_count(no_obj.object) == 0 and _spade_count(no_obj.hand) > 0
    for kind in ("none", "bilinear"):
        g = build_generator(GeneratorConfig(**dict(TINY, sampler=kind)))
        assert count_parameters(g.hand.samplers) == 0
        assert all(s.kind == kind for s in g.hand.samplers)
        assert count_parameters(full) - count_parameters(g) == count_parameters(full.hand.samplers)
    single = build_generator(GeneratorConfig(**dict(TINY, split_and_combine=False)))
    assert isinstance(single, SingleStreamGenerator) and _spade_count(single) == 0


def test_topology_off_ignores_the_topology_maps(inputs):
    import dataclasses
    G = build_generator(GeneratorConfig(**dict(TINY, hand_topology=False, object_topology=False)))
    scrambled = dataclasses.replace(
        inputs, tgt=dataclasses.replace(inputs.tgt, topo_hand=inputs.tgt.topo_hand + 3, topo_obj=-inputs.tgt.topo_obj))
    torch.testing.assert_close(G(scrambled).image, G(inputs).image, rtol=0, atol=0)


def test_single_stream_generator(inputs):
    G = build_generator(GeneratorConfig(**dict(TINY, split_and_combine=False)))
    out = G(inputs)
    assert out.image.shape == out.image_src.shape == (2, 3, 32, 32)
    assert not out.has_masks and out.I_h is None


def test_presets_parameter_counts():
    with torch.device("meta"):
        paper = build_generator(GeneratorConfig.preset("paper"))
        paper_single = build_generator(GeneratorConfig.preset("paper", split_and_combine=False))
        cpu = build_generator(GeneratorConfig.preset("cpu"))
        cpu_single = build_generator(GeneratorConfig.preset("cpu", split_and_combine=False))
    n = count_parameters(paper)
    assert abs(n - 180e6) / 180e6 < 0.10, n
    # Official layout: 9 samplers, background 31.5 M, object 42.3 M, each hand U-Net 42.2 M, samplers 25.4 M.
    assert len(paper.hand.samplers) == 9
    for part, official in ((paper.background, 31.5e6), (paper.object, 42.3e6), (paper.hand.target_net, 42.2e6),
                           (paper.hand.samplers, 25.4e6)):
        assert abs(count_parameters(part) - official) / official < 0.02
    for split, single in ((paper, paper_single), (cpu, cpu_single)):
        assert abs(count_parameters(single) - count_parameters(split)) / count_parameters(split) < 0.10
    assert count_parameters(cpu) < 3e6


def test_weight_init():
    torch.manual_seed(0)
    G = build_generator(GeneratorConfig(base_channels=16, max_channels=64, n_down=2, n_res=1, n_spade_res=1))
    w = G.background.net.res[0].conv1.weight
    assert abs(w.std().item() - 0.02) < 0.002 and abs(w.mean().item()) < 0.002
    assert torch.count_nonzero(G.background.net.res[0].conv1.bias) == 0


def test_config_from_dict_and_presets():
    cfg = GeneratorConfig.from_dict({"preset": "cpu", "sampler": "bilinear"})
    assert cfg.base_channels == 8 and cfg.sampler == "bilinear"
    with pytest.raises(ValueError, match="unknown GeneratorConfig keys \\['bogus'\\]; valid keys are"):
        GeneratorConfig.from_dict({"bogus": 1})
    with pytest.raises(ValueError, match="sampler must be one of"):
        GeneratorConfig(sampler="nearest")
    with pytest.raises(ValueError, match="unknown generator preset"):
        GeneratorConfig.preset("huge")
    assert GeneratorConfig.from_dict(cfg.to_dict()) == cfg


def test_stream_configs_derive_their_widths_from_the_flat_generator_fields():
    import dataclasses

    from hogan.models import UNetWidths

    cfg = GeneratorConfig.preset("cpu")
    widths = cfg.widths()
    assert widths == UNetWidths(base_channels=8, max_channels=64, n_down=3, n_res=2, edge_kernel=3, upsample="resize")
    for stream in (cfg.background_stream(), cfg.object_stream(), cfg.hand_stream()):
        assert stream.widths == widths and stream.unet().widths == widths
    assert cfg.single_stream().widths == dataclasses.replace(widths, base_channels=19, max_channels=154)
    # The run-facing config stays flat (YAML / CLI keys, the checkpoint's stored dict).
    assert sorted(cfg.to_dict()) == sorted([
        "base_channels", "max_channels", "n_down", "n_res", "n_spade_res", "spade_hidden", "hand_topo_channels",
        "obj_topo_channels", "hand_topology", "object_topology", "sampler", "sampler_kernel", "sampler_hidden",
        "split_and_combine", "background_skips", "refine_coarse", "paste_known", "upsample",
        "single_stream_width_mult", "fusion_kernel", "edge_kernel"])
    with torch.device("meta"):
        G = build_generator(GeneratorConfig(**dict(TINY, base_channels=2, max_channels=6)))
    for net in (G.background.net, G.object.net, G.hand.target_net, G.hand.source_net):
        assert net.stem[0].out_channels == 2 and net.res[0].conv1.out_channels == 6
    with pytest.raises(ValueError, match="edge_kernel must be odd"):
        GeneratorConfig(**dict(TINY, edge_kernel=4))


def test_build_generator_picks_the_class_by_split_and_combine():
    split = build_generator(GeneratorConfig(**TINY))
    single = build_generator(GeneratorConfig(**TINY, split_and_combine=False))
    assert type(split) is Generator and type(single) is SingleStreamGenerator
    assert split.config.split_and_combine and not single.config.split_and_combine
    with pytest.raises(TypeError, match="expects a GeneratorConfig"):
        build_generator(TINY)


def test_autocast_bfloat16(inputs):
    G = build_generator(GeneratorConfig(**TINY))
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = G(inputs)
    assert torch.isfinite(out.image.float()).all() and torch.isfinite(out.M_f.float()).all()


# --- refine_coarse: residual streams, known background, mask prior ---------------------------------

def test_residual_unet_returns_its_base_at_init_and_needs_one():
    from hogan.models import UNet, UNetConfig, UNetWidths
    torch.manual_seed(0)
    net = UNet(UNetConfig(widths=UNetWidths(base_channels=4, max_channels=8, n_down=2, n_res=1, edge_kernel=3),
                          n_spade_res=0, residual=True))
    x = torch.rand(2, 3, 16, 16) * 2 - 1
    base = torch.rand(2, 3, 16, 16) * 1.8 - 0.9
    image, _ = net(x, base=base)
    torch.testing.assert_close(image, base, rtol=0, atol=1e-6)
    # The change is a tanh-space offset: a constant bias b gives tanh(atanh(base) + b).
    with torch.no_grad():
        net.head[0].bias.fill_(0.5)
    image, _ = net(x, base=base)
    torch.testing.assert_close(image, torch.tanh(torch.atanh(base) + 0.5), rtol=0, atol=1e-5)
    with pytest.raises(ValueError, match="needs the base image"):
        net(x)
    with pytest.raises(ValueError, match="residual base must be"):
        net(x, base=base[:, :1])


def test_fusion_mask_prior_follows_the_rendered_masks():
    heads = FusionHeads(FusionConfig(hand_channels=4, object_channels=4, background_channels=4, kernel_size=3,
                                     mask_prior=True, prior_gain=4.0))
    f = torch.zeros(1, 4, 6, 6)
    mask_hand = torch.zeros(1, 1, 6, 6)
    mask_hand[..., :3] = 1
    mask_fg = torch.zeros(1, 1, 6, 6)
    mask_fg[..., :4] = 1
    m_h, m_f = heads(f, f, f, mask_hand, mask_fg)   # zero features: only the prior speaks
    hi, lo = torch.sigmoid(torch.tensor(4.0)), torch.sigmoid(torch.tensor(-4.0))
    torch.testing.assert_close(m_h, torch.where(mask_hand > 0, hi, lo))
    torch.testing.assert_close(m_f, torch.where(mask_fg > 0, hi, lo))
    with pytest.raises(ValueError, match="needs mask_hand and mask_fg"):
        heads(f, f, f)
    with pytest.raises(ValueError, match="prior_gain"):
        FusionConfig(mask_prior=True, prior_gain=0.0)


def test_refine_coarse_generator_starts_at_the_coarse_composite(inputs):
    """At initialisation a refine_coarse generator reproduces the no-learning image: the coarse
    target inside the rendered foreground (up to the mask prior's 1 - sigmoid(gain) leak) and the
    known source background, which the background stream keeps exactly."""
    torch.manual_seed(0)
    cfg = GeneratorConfig(**TINY, refine_coarse=True)
    G = build_generator(cfg)
    with torch.no_grad():
        G.fusion.prior_gain.fill_(30.0)   # a hard prior: the masks are the rendered ones
        out = G(inputs)
    bg = inputs.bg_mask
    torch.testing.assert_close(out.I_b * bg, inputs.src_image * bg, rtol=0, atol=0)
    # ... and starts the hole from the push-pull fill.
    from hogan.models import push_pull_fill
    torch.testing.assert_close(out.I_b, push_pull_fill(inputs.src_image, bg), rtol=0, atol=2e-3)
    fg = inputs.tgt.mask_fg
    known = torch.maximum(fg, bg).expand_as(out.image) > 0   # elsewhere the background is inpainted
    ref = inputs.tgt.coarse * fg + inputs.src_image * (1 - fg)   # the no-learning image, written out
    torch.testing.assert_close(out.image[known], ref[known], rtol=0, atol=2e-3)
    # The single-stream baseline starts at the coarse composite everywhere.
    S = build_generator(GeneratorConfig(**TINY, refine_coarse=True, split_and_combine=False))
    with torch.no_grad():
        torch.testing.assert_close(S(inputs).image, ref, rtol=0, atol=2e-3)
    # ... and it learns: after one optimiser step every parameter has moved or gets a gradient.
    opt = torch.optim.Adam(G.parameters(), lr=1e-3)
    def loss():
        out = G(inputs)
        return out.image.square().mean() + out.image_src.square().mean()
    for _ in range(2):
        opt.zero_grad()
        loss().backward()
        opt.step()
    G.zero_grad()
    loss().backward()
    missing = [n for n, p in G.named_parameters() if p.grad is None or p.grad.abs().sum() == 0]
    assert not missing


def test_cpu_preset_refines_and_paper_preset_is_official():
    assert GeneratorConfig.preset("cpu").refine_coarse
    assert not GeneratorConfig.preset("paper").refine_coarse
    G = build_generator(GeneratorConfig(**TINY))
    assert not hasattr(G.fusion, "prior_gain")


def _classical_inputs(inputs):
    """Dummy inputs with a given hole fill and a paste mask (as the pipeline's telea options make)."""
    import dataclasses

    fill = inputs.src_image * inputs.bg_mask + 0.25 * (1 - inputs.bg_mask)
    return dataclasses.replace(inputs, bg_fill=fill, paste_mask=1 - inputs.tgt.mask_fg)


def test_paste_known_returns_the_background_image_off_the_target_silhouette(inputs):
    torch.manual_seed(0)
    G = build_generator(GeneratorConfig(**TINY, refine_coarse=True, paste_known=True))
    x = _classical_inputs(inputs)
    with torch.no_grad():
        G.background.net.head[0].weight.normal_(0, 0.5)   # a background that changes its hole
        out = G(x)
    paste = x.paste_mask.expand_as(out.image) > 0
    known = paste & (x.bg_mask.expand_as(out.image) > 0)
    hole = paste & ~known
    assert known.any() and hole.any()
    assert torch.equal(out.image[known], x.src_image[known])      # the source, exactly
    assert torch.equal(out.image[hole], out.I_b[hole])            # the background stream, no mask leak
    assert not torch.allclose(out.I_b[hole], x.bg_fill[hole], atol=1e-2)
    plain = build_generator(GeneratorConfig(**TINY, refine_coarse=True))
    plain.load_state_dict(G.state_dict())
    with torch.no_grad():
        ref = plain(x).image
    assert not torch.equal(ref[known], x.src_image[known])        # without pasting M_f mixes the streams in
    torch.testing.assert_close(out.image[~paste], ref[~paste], rtol=0, atol=0)
    # the single-stream baseline pastes the source where it is known
    S = build_generator(GeneratorConfig(**TINY, refine_coarse=True, paste_known=True, split_and_combine=False))
    with torch.no_grad():
        s_out = S(x).image
    assert torch.equal(s_out[known], x.src_image[known])
    with pytest.raises(ValueError, match="paste_mask"):
        G(inputs)   # dummy inputs without paste_mask


def test_background_stream_starts_from_the_given_fill(inputs):
    torch.manual_seed(0)
    G = build_generator(GeneratorConfig(**TINY, refine_coarse=True, paste_known=True))
    x = _classical_inputs(inputs)
    with torch.no_grad():
        out = G(x)
    hole = (1 - x.bg_mask).expand_as(out.I_b) > 0
    torch.testing.assert_close(out.I_b[hole], torch.full_like(out.I_b[hole], 0.25), rtol=0, atol=2e-3)


def test_with_source_false_gives_the_same_target_image(inputs):
    torch.manual_seed(0)
    for kw in (dict(), dict(refine_coarse=True, paste_known=True), dict(split_and_combine=False)):
        G = build_generator(GeneratorConfig(**TINY, **kw)).eval()
        x = _classical_inputs(inputs)
        with torch.no_grad():
            full, fast = G(x), G(x, with_source=False)
        torch.testing.assert_close(fast.image, full.image, rtol=0, atol=1e-6)
        assert fast.image_src is None and full.image_src is not None


def test_resize_decoder_has_no_checkerboard_on_a_constant_input():
    """A transposed 3x3 stride-2 conv of a constant map is periodic with period 2 (uneven kernel
    overlap); bilinear x2 + conv is constant away from the zero-padded border."""
    from hogan.models.blocks import UpBlock

    torch.manual_seed(0)
    x = torch.ones(1, 4, 8, 8)
    for kind, periodic in (("transpose", True), ("resize", False)):
        up = UpBlock(4, 3, upsample=kind)
        with torch.no_grad():
            y = up.up[:-2](x)[0, :, 2:-2, 2:-2]   # before the norm and ReLU
        spread = float((y - y.mean((1, 2), keepdim=True)).abs().max())
        if periodic:
            assert spread > 1e-3
            torch.testing.assert_close(y[:, ::2, ::2], y[:, 2::2, 2::2][:, :1, :1].expand_as(y[:, ::2, ::2]))
        else:
            assert spread < 1e-5
    with pytest.raises(ValueError, match="upsample"):
        GeneratorConfig(**TINY, upsample="pixelshuffle")


def test_cpu_preset_pastes_and_resizes():
    cpu, paper = GeneratorConfig.preset("cpu"), GeneratorConfig.preset("paper")
    assert cpu.paste_known and cpu.upsample == "resize"
    assert not paper.paste_known and paper.upsample == "transpose"
