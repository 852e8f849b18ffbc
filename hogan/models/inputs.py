"""The generator's inputs: what the renderer gives for one pose, and one source/target pair.

All tensors are ``(B, C, H, W)`` floating point on one device, at the full image resolution.
Conventions (see ``hogan.render.warp``): pixel centres at ``(j + 0.5, i + 0.5)``, flows in pixels
of the full-resolution image with channel 0 = dx, ``flow_a<-b`` at pixel ``p`` of ``b`` pointing
to ``p + flow`` in ``a``.

Construction always checks types, shapes, dtypes and devices (tensor metadata only); a failed check
names the field and says what was expected. The value scans (``[-1, 1]`` ranges, binary masks,
finite topology and flow) read every element, so they run only in debug mode
(``HOGAN_DEBUG_CHECKS=1`` or ``hogan.utils.checks.debug_checks()``). These two classes are where
data enters the networks: the generator, its streams and its U-Nets check nothing again except what
depends on their config (see ``Generator.forward``).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Optional

import torch

from hogan.utils.checks import check_binary, check_finite, check_range, check_tensor, debug_checks_enabled

__all__ = ["PoseMaps", "GeneratorInputs", "pose_condition", "pose_condition_channels", "make_dummy_inputs"]

# Renderers interpolate in float; allow a little slack on the [-1, 1] range.
_RANGE_TOL = 1e-4


@dataclass(frozen=True)
class PoseMaps:
    """Everything the renderer gives for ONE pose (source or target), all ``(B, C, H, W)`` float.

    Attributes:
        coarse: ``(B, 3, H, W)`` in [-1, 1], the coarse rendering of hand and object in this pose
            through the UV atlas (source hand texels where visible in the source, occluded
            texels a constant fill; the object from its known texture); 0 off the foreground.
        topo_hand: ``(B, Ch, H, W)``, hand topology map (face-constant code: atlas u, v of the
            face centroid, part indicator); zeros off the hand. Default Ch = 3.
        topo_obj: ``(B, Co, H, W)``, object topology map, same idea. Default Co = 3.
        mask_hand: ``(B, 1, H, W)`` in {0, 1}, visible hand.
        mask_obj: ``(B, 1, H, W)`` in {0, 1}, visible object.
        flow: ``(B, 2, H, W)`` source<-target flow in full-resolution pixels (channel 0 = dx):
            the source location of the surface point seen at pixel ``p`` is ``p + flow``; all
            zeros for the source pose itself.
        flow_valid: ``(B, 1, H, W)`` in {0, 1}, where the hand point at ``p`` is visible in the
            source.
    """

    coarse: torch.Tensor
    topo_hand: torch.Tensor
    topo_obj: torch.Tensor
    mask_hand: torch.Tensor
    mask_obj: torch.Tensor
    flow: torch.Tensor
    flow_valid: torch.Tensor

    def __post_init__(self):
        dims = check_tensor(self.coarse, "PoseMaps.coarse", ("B", 3, "H", "W"), "float")
        check_tensor(self.topo_hand, "PoseMaps.topo_hand", ("B", None, "H", "W"), "float", dims)
        check_tensor(self.topo_obj, "PoseMaps.topo_obj", ("B", None, "H", "W"), "float", dims)
        check_tensor(self.mask_hand, "PoseMaps.mask_hand", ("B", 1, "H", "W"), "float", dims)
        check_tensor(self.mask_obj, "PoseMaps.mask_obj", ("B", 1, "H", "W"), "float", dims)
        check_tensor(self.flow, "PoseMaps.flow", ("B", 2, "H", "W"), "float", dims)
        check_tensor(self.flow_valid, "PoseMaps.flow_valid", ("B", 1, "H", "W"), "float", dims)
        device = self.coarse.device
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if value.device != device:
                raise ValueError(f"PoseMaps.{f.name} is on {value.device}, PoseMaps.coarse on {device}")
        if debug_checks_enabled():
            check_range(self.coarse, "PoseMaps.coarse", -1.0, 1.0, _RANGE_TOL)
            for name in ("topo_hand", "topo_obj", "flow"):
                check_finite(getattr(self, name), f"PoseMaps.{name}")
            for name in ("mask_hand", "mask_obj", "flow_valid"):
                check_binary(getattr(self, name), f"PoseMaps.{name}")

    @property
    def mask_fg(self) -> torch.Tensor:
        """``(B, 1, H, W)`` in {0, 1}: visible hand or object."""
        return torch.maximum(self.mask_hand, self.mask_obj)

    @property
    def shape(self):
        """``(B, H, W)``."""
        b, _, h, w = self.coarse.shape
        return b, h, w

    def to(self, *args, **kwargs) -> "PoseMaps":
        """Move / cast every tensor (arguments as ``Tensor.to``)."""
        return PoseMaps(**{f.name: getattr(self, f.name).to(*args, **kwargs) for f in dataclasses.fields(self)})


@dataclass(frozen=True)
class GeneratorInputs:
    """One batch of source/target pairs for the generator.

    Attributes:
        src_image: ``(B, 3, H, W)`` in [-1, 1], the real source image.
        src: :class:`PoseMaps` of the source pose (its ``flow`` is zero).
        tgt: :class:`PoseMaps` of the target pose (``flow`` = source<-target).
        bg_mask: ``(B, 1, H, W)`` in {0, 1}, 1 where the background stream may treat the source
            as known background (see ``GeometryPipeline``'s ``bg_known``).
        bg_fill: optional ``(B, 3, H, W)`` in [-1, 1], a first guess of the whole background
            (equal to ``src_image`` where ``bg_mask`` is 1; e.g. TELEA); None = the background
            stream's own push-pull fill.
        paste_mask: optional ``(B, 1, H, W)`` in {0, 1}, target background outside the seam band:
            a generator with ``paste_known`` returns its background image there (see
            ``GeneratorConfig.paste_known``).
        aux_known, aux_fill: optional self-supervised background hole for training: a known mask
            ``(B, 1, H, W)`` with extra silhouette-shaped holes cut out of ``bg_mask`` (where the
            truth ``src_image`` is known) and its fill ``(B, 3, H, W)``; both or neither.
    """

    src_image: torch.Tensor
    src: PoseMaps
    tgt: PoseMaps
    bg_mask: torch.Tensor
    bg_fill: Optional[torch.Tensor] = None
    paste_mask: Optional[torch.Tensor] = None
    aux_known: Optional[torch.Tensor] = None
    aux_fill: Optional[torch.Tensor] = None

    def __post_init__(self):
        dims = check_tensor(self.src_image, "GeneratorInputs.src_image", ("B", 3, "H", "W"), "float")
        check_tensor(self.bg_mask, "GeneratorInputs.bg_mask", ("B", 1, "H", "W"), "float", dims)
        for name in ("src", "tgt"):
            maps = getattr(self, name)
            if not isinstance(maps, PoseMaps):
                raise TypeError(f"GeneratorInputs.{name} must be PoseMaps, got {type(maps).__name__}")
            check_tensor(maps.coarse, f"GeneratorInputs.{name}.coarse", ("B", 3, "H", "W"), "float", dims)
            if maps.coarse.device != self.src_image.device:
                raise ValueError(f"GeneratorInputs.{name} is on {maps.coarse.device}, src_image on "
                                 f"{self.src_image.device}")
        for a in ("topo_hand", "topo_obj"):
            cs, ct = getattr(self.src, a).shape[1], getattr(self.tgt, a).shape[1]
            if cs != ct:
                raise ValueError(f"src.{a} has {cs} channels but tgt.{a} has {ct}")
        if self.bg_mask.device != self.src_image.device:
            raise ValueError(f"GeneratorInputs.bg_mask is on {self.bg_mask.device}, src_image on "
                             f"{self.src_image.device}")
        if (self.aux_known is None) != (self.aux_fill is None):
            raise ValueError("GeneratorInputs.aux_known and aux_fill must be given together")
        optional = (("bg_fill", 3), ("paste_mask", 1), ("aux_known", 1), ("aux_fill", 3))
        for name, ch in optional:
            value = getattr(self, name)
            if value is None:
                continue
            check_tensor(value, f"GeneratorInputs.{name}", ("B", ch, "H", "W"), "float", dims)
            if value.device != self.src_image.device:
                raise ValueError(f"GeneratorInputs.{name} is on {value.device}, src_image on {self.src_image.device}")
        if debug_checks_enabled():
            check_range(self.src_image, "GeneratorInputs.src_image", -1.0, 1.0, _RANGE_TOL)
            check_binary(self.bg_mask, "GeneratorInputs.bg_mask")
            for name, ch in optional:
                value = getattr(self, name)
                if value is None:
                    continue
                if ch == 1:
                    check_binary(value, f"GeneratorInputs.{name}")
                else:
                    check_range(value, f"GeneratorInputs.{name}", -1.0, 1.0, _RANGE_TOL)

    @property
    def shape(self):
        """``(B, H, W)``."""
        b, _, h, w = self.src_image.shape
        return b, h, w

    def to(self, *args, **kwargs) -> "GeneratorInputs":
        """Move / cast every tensor (arguments as ``Tensor.to``)."""
        def move(x):
            return None if x is None else x.to(*args, **kwargs)

        return GeneratorInputs(move(self.src_image), self.src.to(*args, **kwargs), self.tgt.to(*args, **kwargs),
                               move(self.bg_mask), move(self.bg_fill), move(self.paste_mask), move(self.aux_known),
                               move(self.aux_fill))


def pose_condition_channels(hand_topo_channels: int = 3, obj_topo_channels: int = 3) -> int:
    """Channels of :func:`pose_condition`: ``Ch + Co + 2``."""
    return hand_topo_channels + obj_topo_channels + 2


def pose_condition(maps: PoseMaps) -> torch.Tensor:
    """The discriminator's pose condition ``c``: ``cat(topo_hand, topo_obj, mask_hand, mask_obj)``.

    Returns ``(B, Ch + Co + 2, H, W)``.
    """
    if not isinstance(maps, PoseMaps):
        raise TypeError(f"pose_condition expects PoseMaps, got {type(maps).__name__}")
    return torch.cat([maps.topo_hand, maps.topo_obj, maps.mask_hand, maps.mask_obj], 1)


def _disc_mask(height: int, width: int, cx: torch.Tensor, cy: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
    ys = torch.arange(height, dtype=torch.float32).view(1, 1, height, 1) + 0.5
    xs = torch.arange(width, dtype=torch.float32).view(1, 1, 1, width) + 0.5
    d2 = (xs - cx.view(-1, 1, 1, 1)) ** 2 + (ys - cy.view(-1, 1, 1, 1)) ** 2
    return (d2 <= r.view(-1, 1, 1, 1) ** 2).float()


def make_dummy_inputs(batch: int, height: int, width: int, hand_topo_channels: int = 3,
                      obj_topo_channels: int = 3, shift: float = 2.0,
                      generator: Optional[torch.Generator] = None, device=None) -> GeneratorInputs:
    """Synthetic, self-consistent :class:`GeneratorInputs` for benchmarks and smoke tests.

    The hand is a disc, the object a disc overlapping it (object in front); the target hand is
    the source hand moved right by ``shift`` pixels, so ``tgt.flow = (-shift, 0)`` on the hand
    and the coarse target is the source image shifted accordingly. Not a rendering: no meshes
    are involved.
    """
    g = generator
    h, w = height, width
    dev = torch.device("cpu") if device is None else torch.device(device)

    def rand(*shape):
        return torch.rand(*shape, generator=g)

    src_image = (rand(batch, 3, h, w) * 2 - 1).clamp(-1, 1)
    cx = (0.35 + 0.1 * rand(batch)) * w
    cy = (0.4 + 0.2 * rand(batch)) * h
    r = (0.18 + 0.05 * rand(batch)) * min(h, w)
    ocx, ocy, orr = cx + r, cy + 0.3 * r, 0.8 * r

    def pose(dx: float):
        obj = _disc_mask(h, w, ocx + dx, ocy, orr)
        hand = _disc_mask(h, w, cx + dx, cy, r) * (1 - obj)
        ys = torch.linspace(0, 1, h).view(1, 1, h, 1).expand(batch, 1, h, w)
        xs = torch.linspace(0, 1, w).view(1, 1, 1, w).expand(batch, 1, h, w)
        part = (xs > 0.5).float()
        topo_h = torch.cat([xs, ys, part] + [xs * ys] * (hand_topo_channels - 3), 1)[:, :hand_topo_channels] * hand
        topo_o = torch.cat([ys, xs, 1 - part] + [xs * ys] * (obj_topo_channels - 3), 1)[:, :obj_topo_channels] * obj
        return hand, obj, topo_h, topo_o

    hand_s, obj_s, th_s, to_s = pose(0.0)
    hand_t, obj_t, th_t, to_t = pose(shift)
    texture = torch.tensor([0.6, -0.2, 0.1]).view(1, 3, 1, 1)
    zeros_flow = torch.zeros(batch, 2, h, w)
    shifted_src = torch.roll(src_image, shifts=int(round(shift)), dims=3)
    src_maps = PoseMaps(coarse=src_image * hand_s + texture * obj_s, topo_hand=th_s, topo_obj=to_s,
                        mask_hand=hand_s, mask_obj=obj_s, flow=zeros_flow, flow_valid=hand_s.clone())
    flow_t = torch.cat([torch.full((batch, 1, h, w), -float(shift)), torch.zeros(batch, 1, h, w)], 1) * hand_t
    valid_t = hand_t * torch.roll(hand_s, shifts=int(round(shift)), dims=3)
    tgt_maps = PoseMaps(coarse=shifted_src * hand_t + texture * obj_t, topo_hand=th_t, topo_obj=to_t,
                        mask_hand=hand_t, mask_obj=obj_t, flow=flow_t, flow_valid=valid_t)
    fg = torch.maximum(torch.maximum(hand_s, obj_s), torch.maximum(hand_t, obj_t))
    bg_mask = 1 - torch.nn.functional.max_pool2d(fg, 5, stride=1, padding=2)
    return GeneratorInputs(src_image, src_maps, tgt_maps, bg_mask).to(dev)
