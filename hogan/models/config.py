"""Typed configurations of the generator streams and the discriminator, and the width presets.

Every network takes its own small frozen dataclass. :class:`GeneratorConfig` is the one a run
sets (from YAML / CLI through :meth:`GeneratorConfig.from_dict`); it derives the per-stream
configs (:meth:`GeneratorConfig.background_stream`, :meth:`~GeneratorConfig.object_stream`,
:meth:`~GeneratorConfig.hand_stream`, :meth:`~GeneratorConfig.fusion`,
:meth:`~GeneratorConfig.single_stream`), so the streams never see a
global options object. The widths and depth the streams share are one :class:`UNetWidths`
(:meth:`GeneratorConfig.widths`), held by each stream config and passed on to its :class:`UNetConfig`.

Presets (``GENERATOR_PRESETS`` / ``DISCRIMINATOR_PRESETS``):

- ``paper``: the layout of the official code: base width 64, three stride-2
  downsamplings to 512 channels, six bottleneck residual blocks (the first three with SPADE),
  nine feature samplers (after each downsampling and each residual block), SPADE hidden width
  128; PatchGAN with ndf 64, four stride-2 and one stride-1 layer. 183.4 M generator and
  7.0 M discriminator parameters (official: 183.5 M and 6.98 M; ``benchmarks/bench_models.py``
  prints the exact counts).
- ``cpu``: the same topology, narrow, for training on a small CPU at 128x128: base width 8 up
  to 64 channels, two bottleneck blocks (one with SPADE), 3x3 stem / output / mask convs, SPADE
  and attention hidden width 16; PatchGAN with ndf 8 and three stride-2 layers. About 1.3 M
  generator parameters; one full training step at 128x128, batch 4, takes about half a second
  on two otherwise idle cores (see the benchmark). It also sets ``refine_coarse=True``: the
  streams refine the geometry's coarse images instead of redrawing them (see
  :class:`GeneratorConfig`), which a network this small needs to beat the coarse rendering
  within a CPU budget; ``model.generator.refine_coarse=false`` gives the official formulation.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Dict, Mapping

from hogan.utils.config import config_from_dict  # noqa: E402  (re-exported)

__all__ = [
    "UPSAMPLE_KINDS",
    "UNetWidths",
    "UNetConfig",
    "BackgroundStreamConfig",
    "ObjectStreamConfig",
    "SamplerConfig",
    "HandStreamConfig",
    "FusionConfig",
    "GeneratorConfig",
    "DiscriminatorConfig",
    "GENERATOR_PRESETS",
    "DISCRIMINATOR_PRESETS",
    "config_from_dict",
]

#: Decoder upsampling of a U-Net (see :class:`UNetWidths`); ``hogan.models.blocks.UpBlock`` builds them.
UPSAMPLE_KINDS = ("transpose", "resize")


def _sampler_kinds():
    """The names in the sampler registry ``hogan.models.sampler.SAMPLERS`` (the one list of sampler
    kinds). Imported when a config is checked, not when this module loads: sampler.py imports this
    module."""
    from hogan.models.sampler import SAMPLERS

    return tuple(SAMPLERS)


def _check_positive(obj, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"{type(obj).__name__}.{name} must be a positive int, got {value!r}")


def _check_non_negative(obj, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not isinstance(value, int) or isinstance(value, bool) or value < 0:
            raise ValueError(f"{type(obj).__name__}.{name} must be a non-negative int, got {value!r}")


class _PresetConfig:
    """``preset(name, **overrides)`` and ``from_dict`` (with an optional ``preset`` key) for configs
    whose presets live in the class attribute ``_presets``."""

    _presets: Dict[str, Dict[str, Any]] = {}
    _kind = "config"

    @classmethod
    def preset(cls, name: str, **overrides):
        """The named width preset (``"paper"`` or ``"cpu"``) with field overrides."""
        if name not in cls._presets:
            raise ValueError(f"unknown {cls._kind} preset {name!r}; choose from {sorted(cls._presets)}")
        values = dict(cls._presets[name])
        values.update(overrides)
        return config_from_dict(cls, values)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]):
        """From a mapping; a ``preset`` key selects the starting preset. Unknown keys are errors."""
        values = dict(values)
        preset = values.pop("preset", None)
        if preset is not None:
            return cls.preset(preset, **values)
        return config_from_dict(cls, values)

    def to_dict(self) -> Dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class UNetWidths:
    """Widths and depth of one encoder / residual bottleneck / decoder network.

    Channel width at level ``l`` (resolution ``H / 2**l``) is ``min(base_channels * 2**l,
    max_channels)``, :meth:`channels`. Every stream of a generator has the same widths, which
    :meth:`GeneratorConfig.widths` derives from the generator's flat fields.

    Attributes:
        base_channels: width at full resolution (level 0), a positive int.
        max_channels: the widest level, an int ``>= base_channels``.
        n_down: stride-2 encoder downsamplings (and decoder upsamplings), a non-negative int; image
            height and width must be multiples of ``2**n_down``.
        n_res: residual blocks in the bottleneck, a non-negative int.
        edge_kernel: odd kernel of the full-resolution stem and output convs (7 officially).
        upsample: decoder upsampling, one of :data:`UPSAMPLE_KINDS`: ``"transpose"`` (official:
            ConvTranspose 3x3 stride 2) or ``"resize"`` (bilinear x2, ``align_corners=False``, then
            conv 3x3): the latter has no uneven kernel overlap, hence no checkerboard pattern.
    """

    base_channels: int = 64
    max_channels: int = 512
    n_down: int = 3
    n_res: int = 6
    edge_kernel: int = 7
    upsample: str = "transpose"

    def __post_init__(self):
        if self.upsample not in UPSAMPLE_KINDS:
            raise ValueError(f"UNetWidths.upsample must be one of {UPSAMPLE_KINDS}, got {self.upsample!r}")
        _check_positive(self, "base_channels", "max_channels", "edge_kernel")
        if self.edge_kernel % 2 != 1:
            raise ValueError(f"UNetWidths.edge_kernel must be odd, got {self.edge_kernel}")
        _check_non_negative(self, "n_down", "n_res")
        if self.max_channels < self.base_channels:
            raise ValueError("UNetWidths.max_channels must be >= base_channels")

    def channels(self, level: int) -> int:
        """Feature channels at encoder level ``level`` (0 = full resolution)."""
        return min(self.base_channels * 2 ** level, self.max_channels)


@dataclass(frozen=True)
class UNetConfig:
    """An encoder / residual bottleneck / decoder network, optionally SPADE-modulated.

    The encoder is a stem conv (``widths.edge_kernel``) at level 0 then ``widths.n_down`` stride-2
    blocks; the bottleneck is ``widths.n_res`` residual blocks, the first ``n_spade_res`` of them
    SPADE blocks; the decoder mirrors the encoder and, when ``skips`` is true, concatenates the
    same-level encoder output followed by a 3x3 conv (the U-Net form). Widths per level:
    :meth:`UNetWidths.channels`.

    Attributes:
        in_channels: input image channels.
        out_channels: output image channels (tanh).
        cond_channels: SPADE condition channels; 0 means no SPADE at all (plain affine
            InstanceNorm everywhere), which is how the topology ablations switch SPADE off.
        widths: the :class:`UNetWidths` (channels, depth, edge kernel, upsampling).
        n_spade_res: how many of the ``widths.n_res`` bottleneck blocks are SPADE blocks.
        spade_hidden: width of SPADE's shared condition conv.
        skips: U-Net skip connections (False gives the ResNet encoder-decoder of the background).
        residual: the output conv predicts a change of a given base image instead of the image
            (see :meth:`hogan.models.blocks.UNet.to_image`); its weights start at zero.
    """

    in_channels: int = 3
    out_channels: int = 3
    cond_channels: int = 0
    widths: UNetWidths = field(default_factory=UNetWidths)
    n_spade_res: int = 3
    spade_hidden: int = 128
    skips: bool = True
    residual: bool = False

    def __post_init__(self):
        _check_widths(self)
        _check_positive(self, "in_channels", "out_channels", "spade_hidden")
        _check_non_negative(self, "cond_channels", "n_spade_res")
        if self.n_spade_res > self.widths.n_res:
            raise ValueError(f"UNetConfig.n_spade_res ({self.n_spade_res}) must be <= widths.n_res "
                             f"({self.widths.n_res})")


def _check_widths(obj) -> None:
    if not isinstance(obj.widths, UNetWidths):
        raise TypeError(f"{type(obj).__name__}.widths must be a UNetWidths, got {type(obj.widths).__name__}")


@dataclass(frozen=True)
class BackgroundStreamConfig:
    """Background inpainting stream: ResNet encoder-decoder on ``(src_image * bg_mask, bg_mask)``.

    ``widths`` as in :class:`UNetConfig` (no SPADE). ``skips`` adds U-Net skip connections so that
    the known background can pass at full resolution (off = the official ResNet generator).
    ``keep_known`` returns the known source pixels unchanged and fills only the hole, with a
    learned change (residual U-Net head) of a parameter-free push-pull fill
    (:func:`hogan.models.fill.push_pull_fill`): ``I_b = src * bg_mask + net(fill) * (1 - bg_mask)``
    (off = the network's output everywhere).
    """

    widths: UNetWidths = field(default_factory=UNetWidths)
    skips: bool = False
    keep_known: bool = False

    def __post_init__(self):
        _check_widths(self)

    def unet(self) -> UNetConfig:
        """The stream's U-Net: 4 input channels (masked image and mask), 3 output, no SPADE."""
        return UNetConfig(in_channels=4, out_channels=3, cond_channels=0, widths=self.widths, n_spade_res=0,
                          skips=self.skips, residual=self.keep_known)


@dataclass(frozen=True)
class _SpadeStreamConfig:
    """Fields shared by the object and hand streams: a SPADE U-Net on a topology map.

    ``use_topology=False`` is the "no topology" ablation: no SPADE layers, plain norm.
    ``topo_channels`` is the channel count of the topology map; ``residual`` makes the U-Net
    predict a change of its input image; ``widths``, ``n_spade_res`` and ``spade_hidden`` as in
    :class:`UNetConfig`.
    """

    topo_channels: int = 3
    use_topology: bool = True
    widths: UNetWidths = field(default_factory=UNetWidths)
    n_spade_res: int = 3
    spade_hidden: int = 128
    residual: bool = False

    def __post_init__(self):
        _check_widths(self)
        _check_positive(self, "topo_channels", "spade_hidden")
        _check_non_negative(self, "n_spade_res")

    def unet(self) -> UNetConfig:
        """The stream's U-Net (SPADE only with ``use_topology``), 3 input and 3 output channels."""
        topo = self.use_topology
        return UNetConfig(in_channels=3, out_channels=3, cond_channels=self.topo_channels if topo else 0,
                          widths=self.widths, n_spade_res=self.n_spade_res if topo else 0,
                          spade_hidden=self.spade_hidden, skips=True, residual=self.residual)


@dataclass(frozen=True)
class ObjectStreamConfig(_SpadeStreamConfig):
    """Object stream: SPADE U-Net on the coarse object rendering, modulated by the object topology.

    ``use_topology=False`` is the "no object topology" ablation: no SPADE layers, plain norm.
    ``topo_channels`` is the channel count of ``PoseMaps.topo_obj``; ``residual`` makes the
    U-Net predict a change of its input ``coarse * mask_obj``; ``widths``, ``n_spade_res`` and
    ``spade_hidden`` as in :class:`UNetConfig`.
    """


@dataclass(frozen=True)
class SamplerConfig:
    """A feature sampler moving source-branch features to the target along the flow.

    Attributes:
        kind: a name in the sampler registry ``hogan.models.sampler.SAMPLERS``: ``"attention"``
            (learned softmax over a ``kernel_size`` x ``kernel_size`` window around the flowed
            location), ``"bilinear"`` (plain flow warp) or ``"none"``.
        kernel_size: odd window size of the attention sampler.
        hidden: width of the attention sampler's logit network.
    """

    kind: str = "attention"
    kernel_size: int = 5
    hidden: int = 128

    def __post_init__(self):
        kinds = _sampler_kinds()
        if self.kind not in kinds:
            raise ValueError(f"SamplerConfig.kind must be one of {kinds}, got {self.kind!r}")
        _check_positive(self, "kernel_size", "hidden")
        if self.kernel_size % 2 != 1:
            raise ValueError(f"SamplerConfig.kernel_size must be odd, got {self.kernel_size}")


@dataclass(frozen=True)
class HandStreamConfig(_SpadeStreamConfig):
    """Hand stream: target and source SPADE U-Nets (separate weights) plus feature samplers.

    A sampler sits after each of the ``n_down`` encoder downsamplings and after each of the
    ``n_res`` bottleneck blocks (``n_down + n_res`` samplers; 9 in the paper layout).
    ``use_topology=False`` is the "no hand topology" ablation (no SPADE in either branch).
    ``topo_channels`` is the channel count of ``PoseMaps.topo_hand``; ``sampler`` configures every
    sampler; ``residual`` makes each branch predict a change of its input (the masked coarse target
    / the masked source hand); ``widths``, ``n_spade_res`` and ``spade_hidden`` as in
    :class:`UNetConfig`.
    """

    sampler: SamplerConfig = field(default_factory=SamplerConfig)

    def __post_init__(self):
        super().__post_init__()
        if not isinstance(self.sampler, SamplerConfig):
            raise TypeError(f"HandStreamConfig.sampler must be a SamplerConfig, got {type(self.sampler).__name__}")


@dataclass(frozen=True)
class FusionConfig:
    """Fusion heads: ``M_h`` from the hand stream's last features, ``M_f`` from all three streams'.

    Attributes:
        hand_channels, object_channels, background_channels: last-layer feature widths.
        kernel_size: odd kernel of the two mask convolutions (7 in the official code).
        mask_prior: the convolutions predict a correction of the rendered masks' logits:
            ``M = sigmoid(conv(f) + g * (2 * m - 1))`` with ``m`` the rendered visible-hand /
            hand-object mask and ``g`` a learned scalar starting at ``prior_gain``.
        prior_gain: initial ``g`` (4 gives 0.98 / 0.02 at initialisation).
    """

    hand_channels: int = 64
    object_channels: int = 64
    background_channels: int = 64
    kernel_size: int = 7
    mask_prior: bool = False
    prior_gain: float = 4.0

    def __post_init__(self):
        _check_positive(self, "hand_channels", "object_channels", "background_channels", "kernel_size")
        if self.kernel_size % 2 != 1:
            raise ValueError(f"FusionConfig.kernel_size must be odd, got {self.kernel_size}")
        if not (isinstance(self.prior_gain, (int, float)) and self.prior_gain > 0):
            raise ValueError(f"FusionConfig.prior_gain must be a positive number, got {self.prior_gain!r}")


@dataclass(frozen=True)
class GeneratorConfig(_PresetConfig):
    """The whole generator: widths, input channels and the ablation switches of paper §4.4.

    Attributes:
        base_channels, max_channels, n_down, n_res, edge_kernel, upsample: shared by all
            streams, which get them as one :class:`UNetWidths` (:meth:`widths`).
        n_spade_res, spade_hidden: SPADE blocks and width of the object and hand U-Nets (see
            :class:`UNetConfig`).
        hand_topo_channels, obj_topo_channels: channels of ``PoseMaps.topo_hand`` / ``topo_obj``.
        hand_topology, object_topology: SPADE on the hand / object topology (off = plain norm,
            the topology maps are not read).
        sampler: ``"attention"`` | ``"bilinear"`` | ``"none"`` (paper Table 4), a name in
            ``hogan.models.sampler.SAMPLERS``.
        sampler_kernel, sampler_hidden: attention sampler window and logit-net width.
        split_and_combine: three streams + fusion (True) or the single-stream U-Net baseline of
            paper Table 5 (False).
        background_skips: U-Net skips in the background stream (False = the official ResNet
            generator, whose 8x bottleneck blurs the known background).
        refine_coarse: every stream refines what the geometry already gives instead of drawing
            from scratch: the object and hand U-Nets predict a change of their (masked coarse /
            source) input image, the background keeps the known source pixels and inpaints only
            the hole, the fusion masks correct the rendered masks, and the single-stream baseline
            predicts a change of the ``coarse`` baseline image. Off = the official formulation.
            A small network on a short CPU budget cannot learn to copy the warped texture
            through its bottleneck; this is why the ``cpu`` preset turns it on (see README).
        paste_known: outside the target silhouette (dilated by the seam band ``data.bg_dilate``:
            ``GeneratorInputs.paste_mask``) the returned target image is the background stream's
            ``I_b`` itself, ``paste_mask * I_b + (1 - paste_mask) * fused``; with ``refine_coarse``
            ``I_b`` is the source exactly wherever the source shows background, so that background
            is never repainted and the hole does not depend on the target's soft masks (the
            single-stream baseline pastes the source on ``paste_mask * bg_mask``). Needs inputs
            with ``paste_mask``. Off = the official fused image everywhere.
        upsample: decoder upsampling of every U-Net, ``"transpose"`` (official) or ``"resize"``
            (bilinear x2 + conv, no checkerboards); see :class:`UNetWidths`.
        single_stream_width_mult: width multiplier of the single-stream U-Net, chosen so that its
            parameter count is comparable to the split generator's (within ~10% for both presets).
        fusion_kernel: kernel of the two mask convolutions.
        edge_kernel: kernel of every stream's full-resolution stem and output conv.
    """

    base_channels: int = 64
    max_channels: int = 512
    n_down: int = 3
    n_res: int = 6
    n_spade_res: int = 3
    spade_hidden: int = 128
    hand_topo_channels: int = 3
    obj_topo_channels: int = 3
    hand_topology: bool = True
    object_topology: bool = True
    sampler: str = "attention"
    sampler_kernel: int = 5
    sampler_hidden: int = 128
    split_and_combine: bool = True
    background_skips: bool = False
    refine_coarse: bool = False
    paste_known: bool = False
    upsample: str = "transpose"
    single_stream_width_mult: float = 2.3
    fusion_kernel: int = 7
    edge_kernel: int = 7

    def __post_init__(self):
        _check_positive(self, "base_channels", "max_channels", "spade_hidden", "hand_topo_channels",
                        "obj_topo_channels", "sampler_kernel", "sampler_hidden", "fusion_kernel",
                        "edge_kernel")
        _check_non_negative(self, "n_down", "n_res", "n_spade_res")
        kinds = _sampler_kinds()
        if self.sampler not in kinds:
            raise ValueError(f"GeneratorConfig.sampler must be one of {kinds}, got {self.sampler!r}")
        if self.upsample not in UPSAMPLE_KINDS:
            raise ValueError(f"GeneratorConfig.upsample must be one of {UPSAMPLE_KINDS}, got {self.upsample!r}")
        if not self.single_stream_width_mult > 0:
            raise ValueError("GeneratorConfig.single_stream_width_mult must be > 0")
        # Build the derived configs once so that inconsistent combinations fail at construction.
        self.background_stream()
        self.object_stream()
        self.hand_stream()
        self.fusion()

    @property
    def downsample_factor(self) -> int:
        """Image height and width must be multiples of this."""
        return 2 ** self.n_down

    def widths(self) -> UNetWidths:
        """The :class:`UNetWidths` every stream gets, from the flat fields ``base_channels``,
        ``max_channels``, ``n_down``, ``n_res``, ``edge_kernel`` and ``upsample``."""
        return UNetWidths(base_channels=self.base_channels, max_channels=self.max_channels, n_down=self.n_down,
                          n_res=self.n_res, edge_kernel=self.edge_kernel, upsample=self.upsample)

    def background_stream(self) -> BackgroundStreamConfig:
        return BackgroundStreamConfig(widths=self.widths(), skips=self.background_skips,
                                      keep_known=self.refine_coarse)

    def object_stream(self) -> ObjectStreamConfig:
        return ObjectStreamConfig(topo_channels=self.obj_topo_channels, use_topology=self.object_topology,
                                  widths=self.widths(), n_spade_res=self.n_spade_res,
                                  spade_hidden=self.spade_hidden, residual=self.refine_coarse)

    def hand_stream(self) -> HandStreamConfig:
        return HandStreamConfig(topo_channels=self.hand_topo_channels, use_topology=self.hand_topology,
                                widths=self.widths(), n_spade_res=self.n_spade_res,
                                spade_hidden=self.spade_hidden, residual=self.refine_coarse,
                                sampler=SamplerConfig(self.sampler, self.sampler_kernel, self.sampler_hidden))

    def fusion(self) -> FusionConfig:
        return FusionConfig(hand_channels=self.base_channels, object_channels=self.base_channels,
                            background_channels=self.base_channels, kernel_size=self.fusion_kernel,
                            mask_prior=self.refine_coarse)

    def single_stream(self) -> UNetConfig:
        """The single-stream baseline: a plain U-Net on all inputs concatenated (see generator.py)."""
        in_channels = 3 + 1 + 3 + self.hand_topo_channels + self.obj_topo_channels + 2
        base = max(1, round(self.base_channels * self.single_stream_width_mult))
        top = max(base, round(self.max_channels * self.single_stream_width_mult))
        widths = dataclasses.replace(self.widths(), base_channels=base, max_channels=top)
        return UNetConfig(in_channels=in_channels, out_channels=3, cond_channels=0, widths=widths, n_spade_res=0,
                          skips=True, residual=self.refine_coarse)



@dataclass(frozen=True)
class DiscriminatorConfig(_PresetConfig):
    """Conditional PatchGAN, the official code's discriminator layout.

    ``n_down`` conv4x4 stride-2 layers (the first without norm) then ``n_extra`` conv4x4 stride-1
    layers, each with InstanceNorm (no affine) and LeakyReLU(0.2), then a conv4x4 stride-1 to one
    logit channel; all with padding 1. Widths ``min(base_channels * 2**i, max_channels)``.

    Attributes:
        image_channels: channels of the judged image (3).
        cond_channels: channels of the pose condition (see ``inputs.pose_condition``:
            ``topo_hand + topo_obj + 2`` masks; 3 + 3 + 2 = 8 by default).
    """

    image_channels: int = 3
    cond_channels: int = 8
    base_channels: int = 64
    max_channels: int = 512
    n_down: int = 4
    n_extra: int = 1

    def __post_init__(self):
        _check_positive(self, "image_channels", "base_channels", "max_channels", "n_down")
        _check_non_negative(self, "cond_channels", "n_extra")

    @property
    def min_size(self) -> int:
        """Smallest input side giving at least a 1x1 logit map."""
        size = 1
        for _ in range(self.n_extra + 1):  # stride-1 k4 p1 layers shrink by one pixel each
            size += 1
        for _ in range(self.n_down):
            size *= 2
        return size



GENERATOR_PRESETS: Dict[str, Dict[str, Any]] = {
    "paper": dict(base_channels=64, max_channels=512, n_down=3, n_res=6, n_spade_res=3,
                  spade_hidden=128, sampler_kernel=5, sampler_hidden=128, fusion_kernel=7, edge_kernel=7,
                  single_stream_width_mult=2.3),
    "cpu": dict(base_channels=8, max_channels=64, n_down=3, n_res=2, n_spade_res=1,
                spade_hidden=16, sampler_kernel=5, sampler_hidden=16, fusion_kernel=3, edge_kernel=3,
                single_stream_width_mult=2.4, refine_coarse=True, paste_known=True, upsample="resize"),
}

DISCRIMINATOR_PRESETS: Dict[str, Dict[str, Any]] = {
    "paper": dict(base_channels=64, max_channels=512, n_down=4, n_extra=1),
    "cpu": dict(base_channels=8, max_channels=64, n_down=3, n_extra=1),
}

GeneratorConfig._presets, GeneratorConfig._kind = GENERATOR_PRESETS, "generator"
DiscriminatorConfig._presets, DiscriminatorConfig._kind = DISCRIMINATOR_PRESETS, "discriminator"
