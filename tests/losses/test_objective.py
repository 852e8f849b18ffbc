"""The full generator / discriminator objectives on a tiny model."""
import pytest
import torch

from hogan.losses import (
    LossConfig,
    PerceptualLoss,
    compute_discriminator_loss,
    compute_generator_losses,
    d_loss_lsgan,
    reconstruction_l1,
)
from hogan.models import (
    DiscriminatorConfig,
    GeneratorConfig,
    PatchDiscriminator,
    build_generator,
    make_dummy_inputs,
    pose_condition,
)

TINY = dict(base_channels=4, max_channels=16, n_down=2, n_res=2, n_spade_res=1, spade_hidden=8, sampler_kernel=3,
            sampler_hidden=8, fusion_kernel=3, edge_kernel=3)


def _setup(seed=0, **gen):
    torch.manual_seed(seed)
    G = build_generator(GeneratorConfig(**dict(TINY, **gen)))
    D = PatchDiscriminator(DiscriminatorConfig(base_channels=4, max_channels=16, n_down=3, n_extra=1))
    inputs = make_dummy_inputs(2, 32, 32, generator=torch.Generator().manual_seed(seed))
    target = torch.rand(2, 3, 32, 32, generator=torch.Generator().manual_seed(seed + 1)) * 2 - 1
    return G, D, inputs, target


def test_generator_losses_terms_and_total():
    G, D, inputs, target = _setup()
    cfg = LossConfig(perceptual="dfeat", lambda_adv=0.5, lambda_rec=3.0, lambda_perc=2.0, lambda_mask=0.7,
                     lambda_tv=0.1)
    out = G(inputs)
    losses = compute_generator_losses(out, inputs, target, D, PerceptualLoss("dfeat"), cfg)
    assert set(losses) == {"adv", "rec", "perc", "mask", "tv", "l1", "hole", "total"}
    assert float(losses["l1"]) == 0 and float(losses["hole"]) == 0  # off by default (the paper's Eq. 10)
    assert all(v.dim() == 0 and torch.isfinite(v) for v in losses.values())
    expected = 0.5 * losses["adv"] + 3 * losses["rec"] + 2 * losses["perc"] + 0.7 * losses["mask"] + 0.1 * losses["tv"]
    torch.testing.assert_close(losses["total"], expected)
    torch.testing.assert_close(losses["rec"], (out.image_src - inputs.src_image).abs().mean())
    cond = pose_condition(inputs.tgt)
    torch.testing.assert_close(losses["adv"], (1 - D(out.image, cond)).square().mean())
    losses["total"].backward()
    assert all(p.grad is None for p in D.parameters())  # D gets nothing from the G step
    assert all(p.requires_grad for p in D.parameters())  # and is left trainable
    assert sum(p.grad.abs().sum() for p in G.parameters() if p.grad is not None) > 0


def _with_aux_hole(inputs):
    import dataclasses

    from hogan.models import push_pull_fill

    cut = torch.zeros_like(inputs.bg_mask)
    cut[..., 2:10, 3:12] = 1
    aux_known = inputs.bg_mask * (1 - cut)
    return dataclasses.replace(inputs, aux_known=aux_known, aux_fill=push_pull_fill(inputs.src_image, aux_known))


def test_target_l1_and_self_supervised_hole_terms():
    G, D, inputs, target = _setup(refine_coarse=True)
    inputs = _with_aux_hole(inputs)
    cfg = LossConfig(perceptual="dfeat", lambda_l1=4.0, lambda_hole=3.0)
    out = G(inputs)
    assert out.I_b_aux is not None
    # the auxiliary pass is the background stream on the cut mask, independent of the real pass
    alone, _ = G.background(inputs.src_image, inputs.aux_known, inputs.aux_fill)
    torch.testing.assert_close(out.I_b_aux, alone, rtol=0, atol=1e-6)
    losses = compute_generator_losses(out, inputs, target, D, PerceptualLoss("dfeat"), cfg)
    torch.testing.assert_close(losses["l1"], (out.image - target).abs().mean())
    region = (inputs.bg_mask - inputs.aux_known).expand(-1, 3, -1, -1) > 0
    naive = (out.I_b_aux - inputs.src_image).abs()[region].mean()
    torch.testing.assert_close(losses["hole"], naive)
    expected = (losses["adv"] + 10 * losses["rec"] + 10 * losses["perc"] + losses["mask"] + losses["tv"]
                + 4 * losses["l1"] + 3 * losses["hole"])
    torch.testing.assert_close(losses["total"], expected)
    losses["hole"].backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in G.background.parameters())
    assert all(p.grad is None for p in G.hand.parameters())  # the hole term reaches the background only


def test_losses_refuse_an_output_without_source_reconstruction():
    G, D, inputs, target = _setup()
    with torch.no_grad():
        out = G(inputs, with_source=False)
    with pytest.raises(ValueError, match="with_source=False"):
        compute_generator_losses(out, inputs, target, D, PerceptualLoss("dfeat"), LossConfig(perceptual="dfeat"))


def test_discriminator_loss_detaches_the_fake():
    G, D, inputs, target = _setup()
    out = G(inputs)
    cond = pose_condition(inputs.tgt)
    losses = compute_discriminator_loss(D, target, out.image, cond, LossConfig(lambda_d=0.5))
    assert set(losses) == {"d_real", "d_fake", "total"}
    torch.testing.assert_close(losses["d_real"] + losses["d_fake"], d_loss_lsgan(D(target, cond), D(out.image, cond)))
    torch.testing.assert_close(losses["total"], 0.5 * (losses["d_real"] + losses["d_fake"]))
    losses["total"].backward()
    assert all(p.grad is None for p in G.parameters())
    assert all(p.grad is not None for p in D.parameters())


def test_one_adam_step_lowers_the_generator_loss():
    G, D, inputs, target = _setup(seed=3)
    perceptual, cfg = PerceptualLoss("dfeat"), LossConfig(perceptual="dfeat")
    opt = torch.optim.Adam(G.parameters(), lr=1e-4, betas=(0.5, 0.999))
    before = compute_generator_losses(G(inputs), inputs, target, D, perceptual, cfg)["total"]
    opt.zero_grad()
    before.backward()
    opt.step()
    with torch.no_grad():
        after = compute_generator_losses(G(inputs), inputs, target, D, perceptual, cfg)["total"]
    assert after < before


def test_single_stream_has_zero_mask_terms():
    G, D, inputs, target = _setup(split_and_combine=False)
    losses = compute_generator_losses(G(inputs), inputs, target, D, PerceptualLoss("dfeat"), LossConfig())
    assert losses["mask"].item() == 0 and losses["tv"].item() == 0


def test_mask_terms_follow_the_rendered_masks():
    G, D, inputs, target = _setup()
    out = G(inputs)
    perceptual = PerceptualLoss("dfeat")
    both = compute_generator_losses(out, inputs, target, D, perceptual, LossConfig(mask_on_source=True))
    tgt_only = compute_generator_losses(out, inputs, target, D, perceptual, LossConfig(mask_on_source=False))
    assert both["mask"] > tgt_only["mask"] > 0
    no_tv = compute_generator_losses(out, inputs, target, D, perceptual, LossConfig(lambda_tv=0))
    assert no_tv["tv"].item() == 0


def test_config_checks():
    with pytest.raises(ValueError, match="unknown LossConfig keys \\['lambda_vgg'\\]"):
        LossConfig.from_dict({"lambda_vgg": 1})
    with pytest.raises(ValueError, match="non-negative"):
        LossConfig(lambda_rec=-1)
    with pytest.raises(ValueError, match="perceptual must be one of"):
        LossConfig(perceptual="vgg16")
    assert LossConfig.from_dict(LossConfig().to_dict()) == LossConfig()
    with pytest.raises(ValueError, match="target"):
        reconstruction_l1(torch.zeros(1, 3, 4, 4), torch.zeros(1, 3, 4, 5))
