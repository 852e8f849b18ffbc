"""The full objective (paper Eq. 8-10 plus the official mask terms), as dicts of named scalars.

Generator: ``lambda_adv * L_adv^G + lambda_rec * L_rec + lambda_perc * L_perc
+ lambda_mask * L_mask + lambda_tv * L_tv``, where

- ``L_adv^G = mean((1 - D(I | c))^2)`` on the generated target (Eq. 8; c = target pose condition);
- ``L_rec = mean|I_src - x_s|``, the source reconstruction (Eq. 9);
- ``L_perc``: perceptual distance of the generated and real target (Eq. 9; see ``perceptual.py``);
- ``L_mask``: BCE of ``M_f`` to the rendered foreground and of ``M_h`` to the rendered visible
  hand inside it, for the target and (``mask_on_source``) the source;
- ``L_tv``: total variation of the masks.

The paper's Eq. 10 has only the first three terms (lambda_1 = lambda_rec, lambda_2 = lambda_perc,
values from the official train script); the mask terms and their weights (1, 1) come from the
official code (its train script sets both to 1). Discriminator: ``lambda_d * (mean((1 - D(x_t))^2) + mean((1 + D(I))^2))``.
"""
from __future__ import annotations

import contextlib
import dataclasses
from dataclasses import dataclass
from typing import Any, Dict, Mapping

import torch
import torch.nn as nn

from hogan.losses.gan import g_loss_lsgan, lsgan_fake_term, lsgan_real_term
from hogan.losses.masks import mask_bce_loss, tv_loss
from hogan.losses.perceptual import PERCEPTUAL_BACKENDS, PerceptualLoss
from hogan.models.generator import GeneratorOutput
from hogan.models.inputs import GeneratorInputs, pose_condition
from hogan.utils.checks import check_tensor

__all__ = ["LossConfig", "reconstruction_l1", "compute_generator_losses", "compute_discriminator_loss"]


@dataclass(frozen=True)
class LossConfig:
    """Loss weights (defaults: the values of the official train script).

    Attributes:
        lambda_adv: adversarial term of G (1).
        lambda_rec: L1 source reconstruction, the paper's lambda_1 (10).
        lambda_perc: perceptual term on the target, the paper's lambda_2 (10).
        lambda_mask: BCE mask supervision (1).
        lambda_tv: TV smoothness of the masks (1; 0 disables).
        lambda_d: scale of the discriminator loss (1).
        lambda_l1: L1 between the generated and the real *target* image (0 = the paper's
            objective, which supervises the target only through the perceptual and adversarial
            terms). A pixel term gives the small CPU model a direct signal everywhere.
        lambda_hole: L1 of the background stream on the self-supervised holes
            (``GeneratorInputs.aux_known``) against the source, mean over hole pixels (0 = off).
        perceptual: perceptual backend ``"auto"`` | ``"vgg19"`` | ``"dfeat"``.
        mask_on_source: also supervise the source reconstruction's masks (as the official code).
    """

    lambda_adv: float = 1.0
    lambda_rec: float = 10.0
    lambda_perc: float = 10.0
    lambda_mask: float = 1.0
    lambda_tv: float = 1.0
    lambda_d: float = 1.0
    lambda_l1: float = 0.0
    lambda_hole: float = 0.0
    perceptual: str = "auto"
    mask_on_source: bool = True

    def __post_init__(self):
        for f in dataclasses.fields(self):
            if f.name.startswith("lambda_"):
                value = getattr(self, f.name)
                if not isinstance(value, (int, float)) or isinstance(value, bool) or value < 0:
                    raise ValueError(f"LossConfig.{f.name} must be a non-negative number, got {value!r}")
        if self.perceptual not in PERCEPTUAL_BACKENDS:
            raise ValueError(f"LossConfig.perceptual must be one of {PERCEPTUAL_BACKENDS}, got {self.perceptual!r}")

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> "LossConfig":
        from hogan.utils.config import config_from_dict

        return config_from_dict(cls, values)

    def to_dict(self) -> Dict[str, Any]:
        return dataclasses.asdict(self)


def reconstruction_l1(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """``mean|pred - target|`` over all elements (Eq. 9, L_rec), in at least float32."""
    dims = check_tensor(pred, "pred", ("B", "C", "H", "W"), "float")
    check_tensor(target, "target", ("B", "C", "H", "W"), "float", dims)
    return (pred.float() - target.float()).abs().mean()


@contextlib.contextmanager
def _no_param_grads(module: nn.Module):
    """Record the graph without ``module``'s parameters as leaves: gradients still flow through
    it to its inputs (the generator), but none is accumulated into the discriminator."""
    flags = [(p, p.requires_grad) for p in module.parameters()]
    for p, _ in flags:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p, flag in flags:
            p.requires_grad_(flag)


def compute_generator_losses(output: GeneratorOutput, inputs: GeneratorInputs, target_image: torch.Tensor,
                             discriminator: nn.Module, perceptual: PerceptualLoss,
                             config: LossConfig = LossConfig()) -> Dict[str, torch.Tensor]:
    """Generator objective for one batch.

    Args:
        output: the generator's output on ``inputs``.
        inputs: the batch (its ``tgt`` gives the condition and mask targets, ``src_image`` the
            reconstruction target).
        target_image: ``(B, 3, H, W)`` in [-1, 1], the real target image.
        discriminator: a ``PatchDiscriminator``; its parameters get no gradient from this loss.
        perceptual: a :class:`PerceptualLoss` (``dfeat`` uses the discriminator's features).
        config: the weights.

    Returns:
        ``{"adv", "rec", "perc", "mask", "tv", "l1", "hole", "total"}``: unweighted scalar terms
        and the weighted sum (the only one to backpropagate). Mask terms are 0 for generators
        without fusion masks (the single-stream baseline); ``hole`` is 0 without an auxiliary hole.
    """
    if not isinstance(output, GeneratorOutput):
        raise TypeError(f"output must be a GeneratorOutput, got {type(output).__name__}")
    if output.image_src is None:
        raise ValueError("the generator ran with with_source=False: training needs the source reconstruction")
    check_tensor(target_image, "target_image", tuple(output.image.shape), "float")
    cond = pose_condition(inputs.tgt)
    with _no_param_grads(discriminator):
        fake_logits, fake_feats = discriminator(output.image, cond, return_features=True)
    adv = g_loss_lsgan(fake_logits)
    rec = reconstruction_l1(output.image_src, inputs.src_image)
    if perceptual.needs_discriminator_features:
        with torch.no_grad():
            _, real_feats = discriminator(target_image, cond, return_features=True)
        perc = perceptual(output.image, target_image, fake_feats, real_feats)
    else:
        perc = perceptual(output.image, target_image)

    zero = adv.new_zeros(())
    mask, tv = zero, zero
    if output.has_masks:
        pairs = [(output.M_h, output.M_f, inputs.tgt)]
        if config.mask_on_source:
            pairs.append((output.M_h_src, output.M_f_src, inputs.src))
        for m_h, m_f, maps in pairs:
            mask = mask + mask_bce_loss(m_h, m_f, maps.mask_hand, maps.mask_fg)
            if config.lambda_tv > 0:
                tv = tv + tv_loss(m_h) + tv_loss(m_f)
    l1 = reconstruction_l1(output.image, target_image) if config.lambda_l1 > 0 else zero
    hole = zero
    if config.lambda_hole > 0 and output.I_b_aux is not None:
        region = inputs.bg_mask * (1 - inputs.aux_known)
        err = (output.I_b_aux.float() - inputs.src_image.float()).abs() * region
        hole = err.sum() / (3 * region.sum()).clamp_min(1.0)
    total = (config.lambda_adv * adv + config.lambda_rec * rec + config.lambda_perc * perc
             + config.lambda_mask * mask + config.lambda_tv * tv + config.lambda_l1 * l1
             + config.lambda_hole * hole)
    return {"adv": adv, "rec": rec, "perc": perc, "mask": mask, "tv": tv, "l1": l1, "hole": hole, "total": total}


def compute_discriminator_loss(discriminator: nn.Module, real_image: torch.Tensor, fake_image: torch.Tensor,
                               cond: torch.Tensor, config: LossConfig = LossConfig()) -> Dict[str, torch.Tensor]:
    """Discriminator objective (Eq. 8) on real and generated targets under the same condition.

    Args:
        discriminator: ``D(image, cond) -> logits`` (per-sample normalisation only, e.g. the
            PatchGAN with InstanceNorm, so that judging ``[real; fake]`` in one forward equals two
            calls); may be DDP-wrapped.
        real_image, fake_image: ``(B, 3, H, W)`` float in ``[-1, 1]``; ``fake_image`` is detached here.
        cond: ``(B, C, H, W)`` pose condition, ``pose_condition(inputs.tgt)``.
        config: ``lambda_d``.

    Returns:
        ``{"d_real", "d_fake", "total"}`` (float32 scalars) with ``d_real = mean((1 - D(real))^2)``,
        ``d_fake = mean((1 + D(fake))^2)`` and ``total = lambda_d * (d_real + d_fake)``.
    """
    dims = check_tensor(real_image, "real_image", ("B", 3, "H", "W"), "float")
    check_tensor(fake_image, "fake_image", ("B", 3, "H", "W"), "float", dims)
    logits = discriminator(torch.cat([real_image, fake_image.detach()]), torch.cat([cond, cond]))
    real_logits, fake_logits = logits.float().chunk(2)
    d_real = lsgan_real_term(real_logits)
    d_fake = lsgan_fake_term(fake_logits)
    return {"d_real": d_real, "d_fake": d_fake, "total": config.lambda_d * (d_real + d_fake)}
