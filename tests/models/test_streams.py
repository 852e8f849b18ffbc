"""Each stream's shapes, ranges, masking and conditioning."""
import pytest
import torch

from hogan.models import (
    SPADE,
    BackgroundStream,
    BackgroundStreamConfig,
    HandStream,
    HandStreamConfig,
    ObjectStream,
    ObjectStreamConfig,
    SamplerConfig,
    UNet,
    UNetConfig,
    UNetWidths,
    count_parameters,
    make_dummy_inputs,
)
from hogan.models.spade import InstanceNorm2d

WIDTHS = UNetWidths(base_channels=4, max_channels=16, n_down=2, n_res=2, edge_kernel=3)
TINY = dict(widths=WIDTHS, n_spade_res=1, spade_hidden=8)


@pytest.fixture(scope="module")
def inputs():
    return make_dummy_inputs(2, 32, 32, generator=torch.Generator().manual_seed(0))


def _has_spade(module):
    return any(isinstance(m, SPADE) for m in module.modules())


def test_instance_norm_matches_torch():
    x = torch.randn(3, 5, 7, 6, dtype=torch.float64)
    ours = InstanceNorm2d(5, affine=True).to(torch.float64)
    ref = torch.nn.InstanceNorm2d(5, affine=True).to(torch.float64)
    with torch.no_grad():
        for n in (ours, ref):
            n.weight.copy_(torch.linspace(0.5, 2, 5))
            n.bias.copy_(torch.linspace(-1, 1, 5))
    torch.testing.assert_close(ours(x), ref(x))


def test_unet_shapes():
    # Sizes that are not multiples of 2**n_down and missing topology maps are caught where the data
    # enters (test_generator.test_input_checks, test_model_inputs.test_missing_topology_is_caught_...).
    net = UNet(UNetConfig(in_channels=5, out_channels=2, cond_channels=3, **TINY))
    x, cond = torch.randn(2, 5, 16, 24), torch.randn(2, 3, 16, 24)
    image, feats = net(x, cond)
    assert image.shape == (2, 2, 16, 24) and feats.shape == (2, 4, 16, 24)
    assert image.abs().max() <= 1
    assert [net.stage_channels(i) for i in range(net.num_stages)] == [8, 16, 16, 16]
    assert [net.stage_level(i) for i in range(net.num_stages)] == [1, 2, 2, 2]


def test_unet_widths_checks():
    assert WIDTHS.channels(0) == 4 and WIDTHS.channels(1) == 8 and WIDTHS.channels(5) == 16
    with pytest.raises(ValueError, match="edge_kernel must be odd"):
        UNetWidths(edge_kernel=4)
    with pytest.raises(ValueError, match="max_channels must be >= base_channels"):
        UNetWidths(base_channels=8, max_channels=4)
    with pytest.raises(ValueError, match="upsample must be one of"):
        UNetWidths(upsample="nearest")
    with pytest.raises(ValueError, match="n_spade_res \\(3\\) must be <= widths.n_res \\(2\\)"):
        UNetConfig(widths=WIDTHS, n_spade_res=3)
    with pytest.raises(TypeError, match="widths must be a UNetWidths"):
        ObjectStreamConfig(widths=dict(base_channels=4))


def test_background_stream_reads_only_the_known_background(inputs):
    stream = BackgroundStream(BackgroundStreamConfig(widths=WIDTHS))
    I_b, feats = stream(inputs.src_image, inputs.bg_mask)
    assert I_b.shape == (2, 3, 32, 32) and feats.shape == (2, 4, 32, 32)
    assert I_b.abs().max() <= 1
    # Pixels outside the known background (the foregrounds) must not influence the result.
    scribbled = torch.where(inputs.bg_mask > 0, inputs.src_image, -inputs.src_image)
    torch.testing.assert_close(stream(scribbled, inputs.bg_mask)[0], I_b, rtol=0, atol=0)
    assert not _has_spade(stream)


def test_object_stream_masks_its_input_and_uses_topology(inputs):
    cfg = ObjectStreamConfig(topo_channels=3, **TINY)
    stream = ObjectStream(cfg)
    tgt = inputs.tgt
    I_o, feats = stream(tgt.coarse, tgt.mask_obj, tgt.topo_obj)
    assert I_o.shape == (2, 3, 32, 32) and feats.shape == (2, 4, 32, 32)
    outside = torch.where(tgt.mask_obj > 0, tgt.coarse, torch.ones_like(tgt.coarse))
    torch.testing.assert_close(stream(outside, tgt.mask_obj, tgt.topo_obj)[0], I_o, rtol=0, atol=0)
    assert _has_spade(stream)
    assert not torch.allclose(stream(tgt.coarse, tgt.mask_obj, tgt.topo_obj + 1)[0], I_o)


def test_object_stream_without_topology_has_no_spade_and_ignores_the_map(inputs):
    stream = ObjectStream(ObjectStreamConfig(topo_channels=3, use_topology=False, **TINY))
    tgt = inputs.tgt
    assert not _has_spade(stream)
    a = stream(tgt.coarse, tgt.mask_obj, tgt.topo_obj)[0]
    b = stream(tgt.coarse, tgt.mask_obj, None)[0]
    torch.testing.assert_close(a, b, rtol=0, atol=0)


def _hand_args(inputs, src_image=None):
    s, t = inputs.src, inputs.tgt
    return (inputs.src_image if src_image is None else src_image, s.mask_hand, s.topo_hand, t.coarse,
            t.mask_hand, t.topo_hand, t.flow, t.flow_valid)


def test_hand_stream_shapes_and_sampler_layout(inputs):
    cfg = HandStreamConfig(topo_channels=3, sampler=SamplerConfig("attention", 3, 8), **TINY)
    stream = HandStream(cfg)
    assert len(stream.samplers) == cfg.widths.n_down + cfg.widths.n_res
    seen = []
    hooks = [s.register_forward_hook(lambda m, args, out: seen.append((tuple(args[0].shape), tuple(args[2].shape))))
             for s in stream.samplers]
    out = stream(*_hand_args(inputs))
    for h in hooks:
        h.remove()
    for img in (out.image, out.image_src):
        assert img.shape == (2, 3, 32, 32) and img.abs().max() <= 1
    assert out.features.shape == out.features_src.shape == (2, 4, 32, 32)
    # After each downsampling (levels 1, 2) and each bottleneck block (level 2), full-res flow.
    assert [s[0] for s in seen] == [(2, 8, 16, 16), (2, 16, 8, 8), (2, 16, 8, 8), (2, 16, 8, 8)]
    assert all(s[1] == (2, 2, 32, 32) for s in seen)


def test_hand_stream_transfer_depends_on_sampler(inputs):
    # The target branch sees the source image only through the samplers.
    other_src = torch.flip(inputs.src_image, dims=[2])
    for kind, depends in (("none", False), ("bilinear", True), ("attention", True)):
        torch.manual_seed(0)
        stream = HandStream(HandStreamConfig(topo_channels=3, sampler=SamplerConfig(kind, 3, 8), **TINY))
        a = stream(*_hand_args(inputs)).image
        b = stream(*_hand_args(inputs, other_src)).image
        assert (not torch.allclose(a, b)) == depends, kind
        n_sampler = count_parameters(stream.samplers)
        assert (n_sampler > 0) == (kind == "attention"), kind


def test_hand_stream_without_topology_has_no_spade(inputs):
    stream = HandStream(HandStreamConfig(topo_channels=3, use_topology=False, **TINY))
    assert not _has_spade(stream)
    a = stream(*_hand_args(inputs)).image
    s, t = inputs.src, inputs.tgt
    b = stream(inputs.src_image, s.mask_hand, None, t.coarse, t.mask_hand, None, t.flow, t.flow_valid).image
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    with_topo = HandStream(HandStreamConfig(topo_channels=3, **TINY))
    assert _has_spade(with_topo.target_net) and _has_spade(with_topo.source_net)
