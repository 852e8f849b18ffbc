"""Feature samplers against explicitly shifted tensors, warp_by_flow, and at every scale."""
import pytest
import torch

from hogan.models import AttentionSampler, BilinearSampler, NoSampler, SamplerConfig, build_sampler, count_parameters
from hogan.models.sampler import sample_windows, window_offsets
from hogan.render.warp import warp_by_flow

DT = torch.float64


def _features(b=2, c=3, h=8, w=8, seed=0):
    return torch.randn(b, c, h, w, generator=torch.Generator().manual_seed(seed), dtype=DT)


def _const_flow(b, h, w, dx, dy=0.0):
    flow = torch.zeros(b, 2, h, w, dtype=DT)
    flow[:, 0] = dx
    flow[:, 1] = dy
    return flow


def _one_hot(b, k, h, w, index):
    weights = torch.zeros(b, k * k, h, w, dtype=DT)
    weights[:, index] = 1
    return weights


def _offset_index(k, dx, dy):
    r = k // 2
    return (dy + r) * k + (dx + r)


def test_window_offsets_order():
    offs = window_offsets(5)
    assert offs.shape == (25, 2)
    assert offs[25 // 2].tolist() == [0, 0]
    assert offs[_offset_index(5, 2, -1)].tolist() == [2, -1]
    assert offs[0].tolist() == [-2, -2]


@pytest.mark.parametrize("dx,dy", [(2, 0), (-1, 2), (1, -1)])
def test_attention_one_hot_offset_recovers_integer_shift(dx, dy):
    # Zero flow, all attention on the window offset (dx, dy): out[p] = source[p + (dx, dy)].
    b, c, h, w, k = 2, 3, 8, 8, 5
    src, tgt = _features(b, c, h, w), torch.zeros(b, c, h, w, dtype=DT)
    sampler = AttentionSampler(c, k, hidden=4).to(DT)
    out = sampler(src, tgt, _const_flow(b, h, w, 0.0), torch.ones(b, 1, h, w, dtype=DT),
                  weights=_one_hot(b, k, h, w, _offset_index(k, dx, dy)))
    expected = torch.roll(src, shifts=(-dy, -dx), dims=(2, 3))
    ys = slice(max(0, -dy), h - max(0, dy))
    xs = slice(max(0, -dx), w - max(0, dx))
    torch.testing.assert_close(out[..., ys, xs], expected[..., ys, xs], rtol=0, atol=1e-12)


def test_attention_centre_equals_bilinear_warp_for_integer_and_fractional_flow():
    b, c, h, w, k = 2, 4, 8, 8, 3
    src, tgt = _features(b, c, h, w), torch.zeros(b, c, h, w, dtype=DT)
    flow = torch.randn(b, 2, h, w, generator=torch.Generator().manual_seed(3), dtype=DT) * 2.5
    valid = torch.ones(b, 1, h, w, dtype=DT)
    sampler = AttentionSampler(c, k, hidden=4).to(DT)
    out = sampler(src, tgt, flow, valid, weights=_one_hot(b, k, h, w, k * k // 2))
    torch.testing.assert_close(out, warp_by_flow(src, flow), rtol=0, atol=0)
    torch.testing.assert_close(BilinearSampler()(src, tgt, flow, valid), warp_by_flow(src, flow), rtol=0, atol=0)


def test_flow_shift_integer_and_fractional():
    b, c, h, w = 1, 2, 6, 10
    src, tgt = _features(b, c, h, w), torch.zeros(b, c, h, w, dtype=DT)
    valid = torch.ones(b, 1, h, w, dtype=DT)
    sampler = AttentionSampler(c, 3, hidden=4).to(DT)
    centre = _one_hot(b, 3, h, w, 4)
    out = sampler(src, tgt, _const_flow(b, h, w, 3.0), valid, weights=centre)
    torch.testing.assert_close(out[..., : w - 3], src[..., 3:], rtol=0, atol=1e-12)
    assert torch.all(out[..., w - 3:] == 0)  # sampled outside the source: zero padding
    out = sampler(src, tgt, _const_flow(b, h, w, 0.5), valid, weights=centre)
    torch.testing.assert_close(out[..., : w - 1], 0.5 * (src[..., :-1] + src[..., 1:]), rtol=0, atol=1e-12)
    out = sampler(src, tgt, _const_flow(b, h, w, 0.0, -1.25), valid, weights=centre)
    torch.testing.assert_close(out[..., 2:, :], 0.75 * src[..., 1:-1, :] + 0.25 * src[..., :-2, :],
                               rtol=0, atol=1e-12)


@pytest.mark.parametrize("level", [0, 1, 2, 3])
def test_full_resolution_flow_is_rescaled_at_every_level(level):
    # The flow is given at 32x32 (8 px right); features at level l are 32/2^l: shift 8/2^l.
    b, c, size = 2, 3, 32
    h = size // 2 ** level
    shift = 8 // 2 ** level
    src, tgt = _features(b, c, h, h, seed=level), torch.zeros(b, c, h, h, dtype=DT)
    flow = _const_flow(b, size, size, 8.0)
    valid = torch.ones(b, 1, size, size, dtype=DT)
    expected = torch.roll(src, shifts=-shift, dims=3)
    k = 3
    for sampler, kwargs in ((AttentionSampler(c, k, hidden=4).to(DT), {"weights": _one_hot(b, k, h, h, 4)}),
                            (BilinearSampler(), {})):
        out = sampler(src, tgt, flow, valid, **kwargs)
        torch.testing.assert_close(out[..., : h - shift], expected[..., : h - shift], rtol=0, atol=1e-12)


def test_fractional_shift_at_a_coarse_level():
    # 2 px at 32x32 is half a pixel at 8x8.
    b, c = 1, 2
    src, tgt = _features(b, c, 8, 8), torch.zeros(b, c, 8, 8, dtype=DT)
    out = BilinearSampler()(src, tgt, _const_flow(b, 32, 32, 2.0), torch.ones(b, 1, 32, 32, dtype=DT))
    torch.testing.assert_close(out[..., :7], 0.5 * (src[..., :7] + src[..., 1:]), rtol=0, atol=1e-12)


def test_valid_mask_gates_the_transfer_and_is_added_to_the_target():
    b, c, h, w = 1, 2, 8, 8
    src, tgt = _features(b, c, h, w, 0), _features(b, c, h, w, 1)
    valid = torch.zeros(b, 1, 16, 16, dtype=DT)
    valid[..., :, :8] = 1  # left half at 16x16 = left 4 columns at 8x8
    flow = torch.zeros(b, 2, 16, 16, dtype=DT)
    out = BilinearSampler()(src, tgt, flow, valid)
    torch.testing.assert_close(out[..., :4], tgt[..., :4] + src[..., :4], rtol=0, atol=1e-12)
    torch.testing.assert_close(out[..., 4:], tgt[..., 4:], rtol=0, atol=0)


def test_none_adds_nothing_and_only_attention_has_parameters():
    src, tgt = _features(), _features(seed=1)
    flow, valid = _const_flow(2, 8, 8, 1.0), torch.ones(2, 1, 8, 8, dtype=DT)
    none = build_sampler(SamplerConfig("none"), 3)
    assert isinstance(none, NoSampler) and count_parameters(none) == 0
    assert torch.equal(none(src, tgt, flow, valid), tgt)
    assert count_parameters(build_sampler(SamplerConfig("bilinear"), 3)) == 0
    attn = build_sampler(SamplerConfig("attention", kernel_size=5, hidden=7), 3)
    # A k x k conv on the target plus a 1x1 conv on the K stacked source samples, then 1x1 to K.
    assert count_parameters(attn) == (3 * 25 * 7 + 7) + 3 * 25 * 7 + (7 * 25 + 25)


def test_learned_attention_is_a_convex_combination_and_differentiable():
    b, c, h, w, k = 2, 3, 6, 6, 3
    src = _features(b, c, h, w).requires_grad_()
    tgt = _features(b, c, h, w, 1).requires_grad_()
    sampler = AttentionSampler(c, k, hidden=5).to(DT)
    windows = sample_windows(src, torch.zeros(b, 2, h, w, dtype=DT), k)
    weights = sampler.attention_weights(tgt, windows)
    assert weights.shape == (b, k * k, h, w)
    assert torch.all(weights >= 0)
    torch.testing.assert_close(weights.sum(1), torch.ones(b, h, w, dtype=DT))
    out = sampler(src, tgt, _const_flow(b, h, w, 0.7), torch.ones(b, 1, h, w, dtype=DT))
    out.square().sum().backward()
    assert src.grad.abs().sum() > 0 and tgt.grad.abs().sum() > 0
    assert all(p.grad is not None for p in sampler.parameters())


def test_attention_can_learn_the_right_offset():
    # The flow is off by one pixel; training should move the attention onto offset (+1, 0).
    torch.manual_seed(0)
    b, c, h, w, k = 4, 4, 8, 8, 3
    src = torch.randn(b, c, h, w)
    target_out = torch.roll(src, shifts=-1, dims=3)
    sampler = AttentionSampler(c, k, hidden=16)
    opt = torch.optim.Adam(sampler.parameters(), lr=1e-2)
    flow, valid, zeros = torch.zeros(b, 2, h, w), torch.ones(b, 1, h, w), torch.zeros(b, c, h, w)
    for _ in range(60):
        loss = (sampler(src, zeros, flow, valid) - target_out)[..., :-1].square().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    weights = sampler.attention_weights(zeros, sample_windows(src, flow, k))
    assert weights[:, _offset_index(k, 1, 0), :, :-1].mean() > 0.8


def test_sampler_kinds_are_the_registry():
    from hogan.models import SAMPLER_KINDS, SAMPLERS, GeneratorConfig, register_sampler

    assert SAMPLER_KINDS == tuple(SAMPLERS) == ("none", "bilinear", "attention")
    assert all(SAMPLERS[kind].kind == kind for kind in SAMPLER_KINDS)
    with pytest.raises(ValueError, match="sampler must be one of \\('none', 'bilinear', 'attention'\\)"):
        GeneratorConfig(sampler="nearest")
    # A registered kind is a valid config value at once: the configs read the registry.
    register_sampler("test_identity")(type("IdentitySampler", (NoSampler,), {}))
    try:
        assert GeneratorConfig(sampler="test_identity").hand_stream().sampler.kind == "test_identity"
        assert build_sampler(SamplerConfig("test_identity"), 3).kind == "test_identity"
        with pytest.raises(ValueError, match="already registered"):
            register_sampler("test_identity")(NoSampler)
    finally:
        del SAMPLERS["test_identity"]
    with pytest.raises(ValueError, match="kind must be one of"):
        SamplerConfig("test_identity")


def test_bad_arguments_raise():
    sampler = AttentionSampler(3, 3, hidden=4).to(DT)
    src = _features()
    with pytest.raises(ValueError, match="equal"):
        sampler(src, src[:, :, :4], _const_flow(2, 8, 8, 0), torch.ones(2, 1, 8, 8, dtype=DT))
    with pytest.raises(ValueError, match="weights must be"):
        sampler(src, src, _const_flow(2, 8, 8, 0), torch.ones(2, 1, 8, 8, dtype=DT),
                weights=torch.ones(2, 4, 8, 8, dtype=DT))
    with pytest.raises(ValueError, match="3 channels"):
        sampler(_features(c=4), _features(c=4), _const_flow(2, 8, 8, 0), torch.ones(2, 1, 8, 8, dtype=DT))
    with pytest.raises(ValueError, match="odd"):
        SamplerConfig("attention", kernel_size=4)
    with pytest.raises(ValueError, match="kind"):
        SamplerConfig("nearest")


def test_reduced_precision_features_are_sampled_at_exact_positions():
    # bfloat16 cannot hold x = 150.75 (8-bit mantissa); sampling must not round the positions.
    src = torch.randn(1, 2, 4, 256, generator=torch.Generator().manual_seed(0)).to(torch.bfloat16)
    flow = _const_flow(1, 4, 256, 0.25).float()
    valid = torch.ones(1, 1, 4, 256)
    zeros = torch.zeros(1, 2, 4, 256, dtype=torch.bfloat16)
    expected = warp_by_flow(src.float(), flow)
    for sampler, kwargs in ((BilinearSampler(), {}),
                            (AttentionSampler(2, 3, hidden=4), {"weights": _one_hot(1, 3, 4, 256, 4).float()})):
        out = sampler(src, zeros, flow, valid, **kwargs)
        assert out.dtype == torch.bfloat16
        torch.testing.assert_close(out.float(), expected, rtol=1e-2, atol=1e-2)
