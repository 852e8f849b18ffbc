"""The three generator streams (paper Fig. 2): background, object and hand.

Each stream is its own module built from its own config. Inputs are plain tensors at the full
image resolution ``H x W`` (multiples of ``2**n_down``); images are in [-1, 1]. The streams are
internal to the generator and do not check their arguments: ``GeneratorInputs`` and
``Generator.forward`` did (shapes, dtypes and, in debug mode, values).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import List, Optional, Tuple

import torch
import torch.nn as nn

from hogan.models.blocks import UNet
from hogan.models.config import BackgroundStreamConfig, HandStreamConfig, ObjectStreamConfig
from hogan.models.fill import push_pull_fill
from hogan.models.sampler import build_sampler

__all__ = ["BackgroundStream", "ObjectStream", "HandStream", "HandStreamOutput"]


class BackgroundStream(nn.Module):
    """Inpaints the known background into a full background image ``I_b``.

    The official background network is a ResNet encoder / residual blocks / decoder without SPADE
    and without skip connections; ``config.skips`` adds U-Net skips.

    Forward:
        src_image: ``(B, 3, H, W)`` in [-1, 1]; bg_mask: ``(B, 1, H, W)`` in {0, 1}, 1 where the
        background is known. The network sees ``cat(src_image * bg_mask, bg_mask)``.
        fill: optional ``(B, 3, H, W)`` in [-1, 1], the hole's first guess (e.g. TELEA); None =
        :func:`~hogan.models.fill.push_pull_fill` of the known pixels. Only read with ``keep_known``.
        Returns ``(I_b, features)``: ``(B, 3, H, W)`` in [-1, 1] and ``(B, base, H, W)``. With
        ``config.keep_known`` ``I_b`` equals ``src_image`` where ``bg_mask`` is 1 and, in the hole, a
        learned change of the fill (exactly the fill at init).
    """

    def __init__(self, config: BackgroundStreamConfig = BackgroundStreamConfig()):
        super().__init__()
        self.config = config
        self.net = UNet(config.unet())

    def forward(self, src_image: torch.Tensor, bg_mask: torch.Tensor,
                fill: Optional[torch.Tensor] = None) -> Tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat([src_image * bg_mask, bg_mask], 1)
        if not self.config.keep_known:
            return self.net(x)
        if fill is None:
            fill = push_pull_fill(src_image, bg_mask)
        image, features = self.net(x, base=fill)
        return src_image * bg_mask + image * (1 - bg_mask), features


class ObjectStream(nn.Module):
    """Refines the coarse object rendering into ``I_o``; a SPADE U-Net on the object topology.

    With ``config.use_topology`` off the U-Net has no SPADE layer and ``topo_obj`` is not read.

    Forward:
        coarse: ``(B, 3, H, W)`` in [-1, 1]; mask_obj: ``(B, 1, H, W)`` in {0, 1};
        topo_obj: ``(B, Co, H, W)``. The network sees ``coarse * mask_obj`` (and, with
        ``config.residual``, predicts a change of it).
        Returns ``(I_o, features)``: ``(B, 3, H, W)`` in [-1, 1] and ``(B, base, H, W)``.
    """

    def __init__(self, config: ObjectStreamConfig = ObjectStreamConfig()):
        super().__init__()
        self.config = config
        self.net = UNet(config.unet())

    def forward(self, coarse: torch.Tensor, mask_obj: torch.Tensor,
                topo_obj: Optional[torch.Tensor]) -> Tuple[torch.Tensor, torch.Tensor]:
        cond = topo_obj if self.config.use_topology else None
        x = coarse * mask_obj
        return self.net(x, cond, base=x if self.config.residual else None)


@dataclass(frozen=True)
class HandStreamOutput:
    """Hand stream results; images ``(B, 3, H, W)`` in [-1, 1], features ``(B, base, H, W)``."""

    image: torch.Tensor
    features: torch.Tensor
    image_src: Optional[torch.Tensor]
    features_src: Optional[torch.Tensor]


class HandStream(nn.Module):
    """Target hand refinement with source-feature transfer (paper §3.2).

    Two U-Nets of the same design with separate weights run in lock-step:

    - the *source branch* reconstructs the source hand from ``src_image * src_mask_hand``,
      modulated by ``src_topo_hand``;
    - the *target branch* refines ``tgt_coarse * tgt_mask_hand``, modulated by ``tgt_topo_hand``.

    After every encoder stage except the full-resolution stem (each downsampling and each
    bottleneck residual block) a sampler moves the source features to the target grid along
    ``flow`` and adds them to the target features where ``flow_valid``. The target decoder's skips
    are the updated target features. With ``config.residual`` each branch predicts a change of
    its own input image.

    Forward args (all ``(B, C, H, W)``):
        src_image: 3 ch in [-1, 1]; src_mask_hand: 1 ch {0, 1}; src_topo_hand: Ch ch;
        tgt_coarse: 3 ch in [-1, 1]; tgt_mask_hand: 1 ch {0, 1}; tgt_topo_hand: Ch ch;
        flow: 2 ch source<-target pixel flow (full resolution); flow_valid: 1 ch {0, 1}.
        The topology maps are not read when ``config.use_topology`` is off (may be None).
        with_source: decode the source branch's own image (training: source reconstruction);
            False skips that decoder (inference) and leaves ``image_src`` / ``features_src`` None.
    Returns :class:`HandStreamOutput`.
    """

    def __init__(self, config: HandStreamConfig = HandStreamConfig()):
        super().__init__()
        self.config = config
        unet = config.unet()
        self.target_net = UNet(unet)
        self.source_net = UNet(unet)
        self.samplers = nn.ModuleList(
            build_sampler(config.sampler, self.target_net.stage_channels(i))
            for i in range(self.target_net.num_stages))

    def encode_source(self, src_image, src_mask_hand, src_topo_hand) -> List[torch.Tensor]:
        """The source branch's encoder outputs ``[stem, stage 0, ..., stage S-1]`` (what the samplers
        read; they depend on the source only, so a caller may compute them once per source)."""
        cond_s = src_topo_hand if self.config.use_topology else None
        h = self.source_net.encode_stem(src_image * src_mask_hand)
        feats = [h]
        for i in range(len(self.samplers)):
            h = self.source_net.encode_stage(i, h, cond_s)
            feats.append(h)
        return feats

    def target_branch(self, source_features: List[torch.Tensor], tgt_coarse, tgt_mask_hand, tgt_topo_hand,
                      flow, flow_valid):
        """The target branch on :meth:`encode_source`'s features: ``(image_t, features_t)``."""
        cond_t = tgt_topo_hand if self.config.use_topology else None
        x_t = tgt_coarse * tgt_mask_hand
        n_down = self.config.widths.n_down
        h_t = self.target_net.encode_stem(x_t)
        skips_t: List[torch.Tensor] = [h_t]
        for i, sampler in enumerate(self.samplers):
            h_t = self.target_net.encode_stage(i, h_t, cond_t)
            h_t = sampler(source_features[i + 1], h_t, flow, flow_valid)
            if i < n_down - 1:
                skips_t.append(h_t)
        feat_t = self.target_net.decode(h_t, skips_t)
        return self.target_net.to_image(feat_t, x_t if self.config.residual else None), feat_t

    def forward(self, src_image, src_mask_hand, src_topo_hand, tgt_coarse, tgt_mask_hand, tgt_topo_hand,
                flow, flow_valid, with_source: bool = True) -> HandStreamOutput:
        feats_s = self.encode_source(src_image, src_mask_hand, src_topo_hand)
        image_t, feat_t = self.target_branch(feats_s, tgt_coarse, tgt_mask_hand, tgt_topo_hand, flow, flow_valid)
        if not with_source:
            return HandStreamOutput(image_t, feat_t, None, None)
        # The source decoder's skips are the stem and the encoder outputs above each downsampling
        # but the last (the same levels as the target's), its input the deepest features.
        feat_s = self.source_net.decode(feats_s[-1], feats_s[:self.config.widths.n_down])
        x_s = src_image * src_mask_hand
        return HandStreamOutput(image_t, feat_t, self.source_net.to_image(feat_s, x_s if self.config.residual else None),
                                feat_s)
