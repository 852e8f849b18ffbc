"""The HOGAN generator (paper Fig. 2, Eq. 7) and its single-stream baseline.

``build_generator(config)`` returns, by ``config.split_and_combine``:

- True: :class:`Generator`, background, object and hand streams, fused by two learned
  masks. The source reconstruction reuses the streams with the source pose maps: the object
  stream on the source rendering, the hand stream's source branch (which sees the real source
  hand, so it needs no transfer: the source<-source flow is zero) and the same background.
- False: :class:`SingleStreamGenerator`, the paper's "without S&C" baseline (Table 5), one plain
  U-Net on every input concatenated, about as many parameters.

Input checks: :class:`~hogan.models.inputs.GeneratorInputs` checks shapes, dtypes and devices when
it is built (and values in debug mode); ``forward`` adds, once, only what depends on the generator
config (``_check_inputs``). The streams and U-Nets check nothing.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import torch
import torch.nn as nn

from hogan.models.blocks import UNet, init_weights
from hogan.models.config import FusionConfig, GeneratorConfig
from hogan.models.inputs import GeneratorInputs
from hogan.models.streams import BackgroundStream, HandStream, ObjectStream

__all__ = ["build_generator", "fuse", "FusionHeads", "coarse_composite",
           "GeneratorOutput", "Generator", "SingleStreamGenerator"]


def build_generator(config: GeneratorConfig) -> nn.Module:
    """:class:`Generator` when ``config.split_and_combine`` is true, else :class:`SingleStreamGenerator`."""
    if not isinstance(config, GeneratorConfig):
        raise TypeError(f"build_generator expects a GeneratorConfig, got {type(config).__name__}")
    if config.split_and_combine:
        return Generator(config)
    return SingleStreamGenerator(config)


def fuse(I_h: torch.Tensor, I_o: torch.Tensor, I_b: torch.Tensor, M_h: torch.Tensor,
         M_f: torch.Tensor) -> torch.Tensor:
    """Paper Eq. 7: ``I = (I_h * M_h + I_o * (1 - M_h)) * M_f + I_b * (1 - M_f)``.

    ``M_h`` is the visible-hand mask and ``M_f`` the hand-object foreground mask, both
    ``(B, 1, H, W)`` in [0, 1] (1 = hand / foreground; the official code uses the complements).
    Images ``(B, 3, H, W)``. Broadcasting follows torch rules.
    """
    return (I_h * M_h + I_o * (1 - M_h)) * M_f + I_b * (1 - M_f)


class FusionHeads(nn.Module):
    """The two mask convolutions: ``M_h = sigmoid(conv(f_h))``, ``M_f = sigmoid(conv([f_h, f_o, f_b]))``.

    Forward: last-layer features of the hand, object and background streams, ``(B, C_*, H, W)``;
    with ``config.mask_prior`` also the rendered visible-hand mask ``mask_hand`` and hand-object
    mask ``mask_fg`` (``(B, 1, H, W)`` in [0, 1]), whose logits ``g * (2m - 1)`` (``g`` learned)
    are added to the convolutions'. Returns ``(M_h, M_f)``, each ``(B, 1, H, W)`` in (0, 1).
    """

    def __init__(self, config: FusionConfig = FusionConfig()):
        super().__init__()
        self.config = c = config
        pad = c.kernel_size // 2
        self.hand = nn.Conv2d(c.hand_channels, 1, c.kernel_size, padding=pad)
        self.foreground = nn.Conv2d(c.hand_channels + c.object_channels + c.background_channels, 1,
                                    c.kernel_size, padding=pad)
        init_weights(self)
        if c.mask_prior:
            self.prior_gain = nn.Parameter(torch.tensor(float(c.prior_gain)))

    def forward(self, f_h: torch.Tensor, f_o: torch.Tensor, f_b: torch.Tensor,
                mask_hand: Optional[torch.Tensor] = None, mask_fg: Optional[torch.Tensor] = None):
        l_h = self.hand(f_h)
        l_f = self.foreground(torch.cat([f_h, f_o, f_b], 1))
        if self.config.mask_prior:
            if mask_hand is None or mask_fg is None:
                raise ValueError("FusionHeads with mask_prior=True needs mask_hand and mask_fg")
            l_h = l_h + self.prior_gain * (2 * mask_hand - 1)
            l_f = l_f + self.prior_gain * (2 * mask_fg - 1)
        return torch.sigmoid(l_h), torch.sigmoid(l_f)


@dataclass(frozen=True)
class GeneratorOutput:
    """Generator results. Images ``(B, 3, H, W)`` in [-1, 1], masks ``(B, 1, H, W)`` in (0, 1).

    Attributes:
        image: fused target image (Eq. 7; with ``paste_known`` ``I_b`` where ``paste_mask``).
        image_src: fused source reconstruction (None when the forward ran with ``with_source=False``).
        I_b_aux: the background stream's output on the self-supervised hole
            (``inputs.aux_known`` / ``aux_fill``), None without one.
        I_h, I_o, I_b, M_h, M_f: target stream images and fusion masks;
        I_h_src, I_o_src, I_b_src, M_h_src, M_f_src: the same for the source reconstruction
        (``I_b_src`` is ``I_b``: one background serves both poses).
        The single-stream baseline has no streams: these are then None.
    """

    image: torch.Tensor
    image_src: Optional[torch.Tensor]
    I_h: Optional[torch.Tensor] = None
    I_o: Optional[torch.Tensor] = None
    I_b: Optional[torch.Tensor] = None
    M_h: Optional[torch.Tensor] = None
    M_f: Optional[torch.Tensor] = None
    I_h_src: Optional[torch.Tensor] = None
    I_o_src: Optional[torch.Tensor] = None
    I_b_src: Optional[torch.Tensor] = None
    M_h_src: Optional[torch.Tensor] = None
    M_f_src: Optional[torch.Tensor] = None
    I_b_aux: Optional[torch.Tensor] = None

    @property
    def has_masks(self) -> bool:
        return self.M_h is not None


def _check_inputs(inputs: GeneratorInputs, config: GeneratorConfig) -> None:
    """The checks of ``inputs`` that depend on the generator ``config``; everything else
    (shapes, dtypes, devices, and values in debug mode) :class:`GeneratorInputs` checked when it was built.

    Raises ``TypeError`` unless ``inputs`` is a :class:`GeneratorInputs`; ``ValueError`` when the image
    height or width is not a multiple of ``config.downsample_factor`` (``2**n_down``), when
    ``config.paste_known`` is set and ``inputs.paste_mask`` is None, or when the topology maps' channel
    counts differ from ``config.hand_topo_channels`` / ``obj_topo_channels``.
    """
    if not isinstance(inputs, GeneratorInputs):
        raise TypeError(f"generator expects GeneratorInputs, got {type(inputs).__name__}")
    _, h, w = inputs.shape
    f = config.downsample_factor
    if h % f or w % f:
        raise ValueError(f"image size {h}x{w} must be a multiple of 2**n_down = {f}")
    if config.paste_known and inputs.paste_mask is None:
        raise ValueError("this generator has paste_known=True: its inputs need paste_mask (GeometryPipeline "
                         "provides it)")
    for name, want in (("topo_hand", config.hand_topo_channels), ("topo_obj", config.obj_topo_channels)):
        got = getattr(inputs.tgt, name).shape[1]
        if got != want:
            raise ValueError(f"inputs.tgt.{name} has {got} channels, the generator config expects {want} "
                             f"({'hand' if name == 'topo_hand' else 'obj'}_topo_channels)")


class Generator(nn.Module):
    """HOGAN's split-and-combine generator.

    ``forward(inputs: GeneratorInputs, with_source=True) -> GeneratorOutput``. Topology maps enter
    only through SPADE (and are ignored where the config switches topology off); the sampler
    follows ``config.sampler``. ``with_source=False`` (inference) skips the source reconstruction
    (the source object pass, the hand source decoder and the source fusion); the target image is
    the same. The background stream starts its hole from ``inputs.bg_fill`` when given; with
    ``inputs.aux_known`` it also inpaints that self-supervised hole (``I_b_aux``).
    """

    def __init__(self, config: GeneratorConfig = GeneratorConfig()):
        super().__init__()
        self.config = config
        self.background = BackgroundStream(config.background_stream())
        self.object = ObjectStream(config.object_stream())
        self.hand = HandStream(config.hand_stream())
        self.fusion = FusionHeads(config.fusion())

    def forward(self, inputs: GeneratorInputs, with_source: bool = True) -> GeneratorOutput:
        _check_inputs(inputs, self.config)
        src, tgt = inputs.src, inputs.tgt
        b = inputs.shape[0]
        I_b_aux = None
        if inputs.aux_known is not None:
            # The real and the self-supervised hole in one pass (the stream is per sample).
            I_b_all, f_b_all = self.background(torch.cat([inputs.src_image, inputs.src_image]),
                                               torch.cat([inputs.bg_mask, inputs.aux_known]),
                                               _cat_fill(inputs.bg_fill, inputs.aux_fill, inputs, self.background))
            I_b, I_b_aux, f_b = I_b_all[:b], I_b_all[b:], f_b_all[:b]
        else:
            I_b, f_b = self.background(inputs.src_image, inputs.bg_mask, inputs.bg_fill)
        topo_obj = None
        if with_source:
            # Source and target object passes share weights and InstanceNorm is per sample, so one
            # pass on the stacked batch gives exactly the two separate results.
            if self.config.object_topology:
                topo_obj = torch.cat([tgt.topo_obj, src.topo_obj])
            I_o_all, f_o_all = self.object(torch.cat([tgt.coarse, src.coarse]),
                                           torch.cat([tgt.mask_obj, src.mask_obj]), topo_obj)
            I_o, I_o_src = I_o_all[:b], I_o_all[b:]
            f_o, f_o_src = f_o_all[:b], f_o_all[b:]
        else:
            I_o, f_o = self.object(tgt.coarse, tgt.mask_obj, tgt.topo_obj if self.config.object_topology else None)
        hand = self.hand(inputs.src_image, src.mask_hand, src.topo_hand, tgt.coarse, tgt.mask_hand,
                         tgt.topo_hand, tgt.flow, tgt.flow_valid, with_source=with_source)
        M_h, M_f = self.fusion(hand.features, f_o, f_b, tgt.mask_hand, tgt.mask_fg)
        image = fuse(hand.image, I_o, I_b, M_h, M_f)
        if self.config.paste_known:
            keep = inputs.paste_mask
            image = I_b * keep + image * (1 - keep)
        if not with_source:
            return GeneratorOutput(image=image, image_src=None, I_h=hand.image, I_o=I_o, I_b=I_b, M_h=M_h, M_f=M_f,
                                   I_b_aux=I_b_aux)
        M_h_src, M_f_src = self.fusion(hand.features_src, f_o_src, f_b, src.mask_hand, src.mask_fg)
        return GeneratorOutput(
            image=image,
            image_src=fuse(hand.image_src, I_o_src, I_b, M_h_src, M_f_src),
            I_h=hand.image, I_o=I_o, I_b=I_b, M_h=M_h, M_f=M_f,
            I_h_src=hand.image_src, I_o_src=I_o_src, I_b_src=I_b, M_h_src=M_h_src, M_f_src=M_f_src,
            I_b_aux=I_b_aux)


def _cat_fill(bg_fill, aux_fill, inputs: GeneratorInputs, stream: BackgroundStream):
    """Stacked fills of the real and the auxiliary hole (push-pull where ``bg_fill`` is None)."""
    if not stream.config.keep_known:
        return None
    from hogan.models.fill import push_pull_fill

    first = bg_fill if bg_fill is not None else push_pull_fill(inputs.src_image, inputs.bg_mask)
    return torch.cat([first, aux_fill])


def coarse_composite(inputs: GeneratorInputs, maps) -> torch.Tensor:
    """The no-learning image of one pose: ``maps.coarse`` inside the rendered hand-object mask,
    elsewhere ``inputs.bg_fill`` when the inputs carry one, else the source image;
    ``(B, 3, H, W)`` in [-1, 1] (the single-stream baseline's starting point)."""
    fg = maps.mask_fg
    background = inputs.src_image if inputs.bg_fill is None else inputs.bg_fill
    return maps.coarse * fg + background * (1 - fg)


def single_stream_input(inputs: GeneratorInputs, maps) -> torch.Tensor:
    """``cat(src_image * bg_mask, bg_mask, coarse, topo_hand, topo_obj, mask_hand, mask_obj)`` for one pose."""
    return torch.cat([inputs.src_image * inputs.bg_mask, inputs.bg_mask, maps.coarse, maps.topo_hand,
                      maps.topo_obj, maps.mask_hand, maps.mask_obj], 1)


class SingleStreamGenerator(nn.Module):
    """The "without split-and-combine" baseline: one plain U-Net on all inputs of one pose.

    The width is ``config.single_stream_width_mult`` times the streams' width, so its parameter
    count is comparable to :class:`Generator`'s. It reconstructs the source from the source pose
    maps with the same weights. With ``config.refine_coarse`` it predicts a change of
    :func:`coarse_composite`. ``forward(inputs) -> GeneratorOutput`` with no stream fields.
    """

    def __init__(self, config: GeneratorConfig = GeneratorConfig(split_and_combine=False)):
        super().__init__()
        self.config = config
        self.net = UNet(config.single_stream())

    def forward(self, inputs: GeneratorInputs, with_source: bool = True) -> GeneratorOutput:
        _check_inputs(inputs, self.config)
        b = inputs.shape[0]
        poses = (inputs.tgt, inputs.src) if with_source else (inputs.tgt,)
        x = torch.cat([single_stream_input(inputs, m) for m in poses])
        base = None
        if self.config.refine_coarse:
            base = torch.cat([coarse_composite(inputs, m) for m in poses])
        images, _ = self.net(x, base=base)
        image = images[:b]
        if self.config.paste_known:
            keep = inputs.paste_mask * inputs.bg_mask
            image = inputs.src_image * keep + image * (1 - keep)
        return GeneratorOutput(image=image, image_src=images[b:] if with_source else None)
