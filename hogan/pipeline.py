"""From annotated source/target samples to generator inputs: posing, surface maps, masks.

This is the geometry half of HOGAN that training, evaluation and the tools share. It knows the
hand model and the objects, poses them from the sample dicts (:mod:`hogan.data.sample`), builds
the unified-surface-space maps (:func:`hogan.render.surface.build_surface_maps`) and packs them
into :class:`hogan.models.inputs.GeneratorInputs`. It has no learnable parameters.
"""
from __future__ import annotations

from typing import Mapping, Optional, Sequence

import torch
import torch.nn.functional as F

from hogan.models.fill import push_pull_fill
from hogan.render.atlas import SurfaceAtlas, hand_atlas_part, object_atlas_part
from hogan.render.surface import SurfaceMaps, build_surface_maps
from hogan.render.warp import sample_at
from hogan.utils.errors import DataError
from hogan.utils.inpaint import telea_fill

__all__ = ["GeometryPipeline", "UnknownObjectError", "hand_atlas_part", "object_atlas_part", "BG_KNOWN", "HOLE_FILLS",
           "HAND_FILLS"]

#: How the background stream's known-background mask is made (see :class:`GeometryPipeline`).
BG_KNOWN = ("union", "source")
#: The first guess of the background hole: push-pull (inside the background stream) or TELEA.
HOLE_FILLS = ("push_pull", "telea")
#: What the hand texels not visible in the source hold: the constant ``fill_value`` or a TELEA
#: completion in atlas space from the visible texels.
HAND_FILLS = ("constant", "telea")


class UnknownObjectError(DataError, KeyError):
    """A batch names an object the pipeline has no mesh for (:meth:`GeometryPipeline.object_indices`).

    A ``KeyError`` (what the lookup raised before) and a ``DataError``; ``str()`` is the plain
    sentence listing the known objects, without the quotes ``KeyError`` adds.
    """

    __str__ = Exception.__str__


class GeometryPipeline:
    """Poses hands and objects from samples and builds the generator's inputs.

    Args:
        hand_model: an ``nn.Module`` with the MANO layer's ``forward(global_orient, hand_pose,
            betas, transl) -> HandOutput`` (the MANO layer or the procedural hand).
        objects: ``{obj_name: ObjectMesh}``; a batch may only use these names.
        atlas_size: chart side ``S`` of the unified surface space (default: the image size
            given at the first call is not known here, so it must be set; 128 by default).
        bg_dilate: odd square kernel (pixels) of the seam band: silhouettes are dilated by it
            before masking the known background (1 = no band: right for exact masks such as the
            synthetic set's; real data with imperfect masks may want 3-9).
        bg_known: ``"union"`` (the official form): the background stream's known mask is
            ``1 - dilate(fg_src | fg_tgt)``; ``"source"``: ``1 - dilate(fg_src)`` -- everything the
            source shows as background is known, also under the target foreground.
        hole_fill: ``"push_pull"``: no fill is passed (the background stream starts its hole from
            :func:`~hogan.models.fill.push_pull_fill`); ``"telea"``: ``GeneratorInputs.bg_fill`` is
            the TELEA inpainting of the source from the known background only.
        hand_fill: ``"constant"``: hand texels not visible in the source hold ``fill_value``;
            ``"telea"``: they are filled in atlas space by TELEA from the visible hand texels
            and the coarse images are rendered from that completed texture.
        inpaint_radius: TELEA radius (pixels / texels).
        fill_value: value in ``[-1, 1]`` of hand texels not visible in the source.
        depth_tol: visibility depth tolerance (metres), see :mod:`hogan.render.surface`.
        device: where posing and rasterization run.

    Whatever the options, :meth:`generator_inputs` also returns ``paste_mask = 1 - dilate(fg_tgt)``:
    the target background outside the seam band, where a generator with ``paste_known`` returns
    its background image (the source exactly where the source shows background, the filled hole
    elsewhere).
    """

    def __init__(self, hand_model, objects: Mapping[str, object], atlas_size: int = 128, bg_dilate: int = 9,
                 fill_value: float = 0.0, depth_tol: float = 0.004, device="cpu", bg_known: str = "union",
                 hole_fill: str = "push_pull", hand_fill: str = "constant", inpaint_radius: float = 5.0):
        if not objects:
            raise ValueError("GeometryPipeline needs at least one object")
        if bg_dilate < 1 or bg_dilate % 2 == 0:
            raise ValueError(f"bg_dilate must be a positive odd number, got {bg_dilate}")
        for name, value, allowed in (("bg_known", bg_known, BG_KNOWN), ("hole_fill", hole_fill, HOLE_FILLS),
                                     ("hand_fill", hand_fill, HAND_FILLS)):
            if value not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {value!r}")
        if not inpaint_radius > 0:
            raise ValueError(f"inpaint_radius must be > 0, got {inpaint_radius}")
        self.bg_known, self.hole_fill, self.hand_fill = bg_known, hole_fill, hand_fill
        self.inpaint_radius = float(inpaint_radius)
        self.device = torch.device(device)
        self.hand_model = hand_model.to(self.device).eval()
        self.object_names = list(objects)
        self.objects = {k: v.to(self.device) for k, v in objects.items()}
        self.obj_index = {k: i for i, k in enumerate(self.object_names)}
        self.atlas = SurfaceAtlas(hand_atlas_part(hand_model), [object_atlas_part(objects[k]) for k in self.object_names],
                                  size=atlas_size, device=self.device)
        self.bg_dilate = int(bg_dilate)
        self.fill_value = float(fill_value)
        self.depth_tol = float(depth_tol)

    @classmethod
    def from_config(cls, data, base=None, device="cpu") -> "GeometryPipeline":
        """The pipeline a data config (:class:`hogan.config.DataConfig`) describes: its hand model and
        objects (:func:`hogan.data.factory.build_assets`, listed from ``base`` for real data
        without ``data.objects``) and its ``atlas_size``, ``bg_dilate``, ``bg_known``, ``hole_fill``,
        ``hand_fill`` and ``inpaint_radius``."""
        from hogan.data.factory import build_assets

        hand, objects = build_assets(data, base)
        return cls(hand, objects, atlas_size=data.atlas_size, bg_dilate=data.bg_dilate, bg_known=data.bg_known,
                   hole_fill=data.hole_fill, hand_fill=data.hand_fill, inpaint_radius=float(data.inpaint_radius),
                   device=device)

    # -- posing ---------------------------------------------------------------------------------
    def object_indices(self, names: Sequence[str]) -> torch.Tensor:
        """``(B,)`` int64 atlas object index of each name.

        Raises:
            UnknownObjectError (a ``KeyError`` and a :class:`~hogan.utils.errors.DataError`): a
            name the pipeline has no object for; the sentence names it, its batch position and
            the known objects.
        """
        out = []
        for b, n in enumerate(names):
            if not isinstance(n, str) or n not in self.obj_index:
                raise UnknownObjectError(
                    f"the batch names the object {n!r} (sample {b}), which this pipeline does not know; its "
                    f"known objects are {', '.join(self.object_names)} (the objects it was built with, e.g. "
                    "data.objects or those of the checkpoint's dataset)")
            out.append(self.obj_index[n])
        return torch.tensor(out, dtype=torch.long, device=self.device)

    @torch.no_grad()
    def pose(self, side: Mapping[str, object]) -> torch.Tensor:
        """Combined camera-space vertices ``(B, Vtot, 3)`` of a collated batch of samples.

        ``side`` holds ``hand_pose (B, 48)``, ``hand_betas (B, 10)``, ``hand_trans (B, 3)``,
        ``obj_rot (B, 3, 3)``, ``obj_trans (B, 3)`` and ``obj_name`` (list of str), OpenCV frame.
        """
        dev = self.device
        pose = side["hand_pose"].to(dev).float()
        out = self.hand_model(global_orient=pose[:, :3], hand_pose=pose[:, 3:], betas=side["hand_betas"].to(dev).float(),
                              transl=side["hand_trans"].to(dev).float())
        names = list(side["obj_name"])
        index = self.object_indices(names)  # first: an unknown name gets its sentence, not a bare KeyError
        rot = side["obj_rot"].to(dev).float()
        trans = side["obj_trans"].to(dev).float()
        obj_verts = [self.objects[n].verts @ rot[b].T + trans[b] for b, n in enumerate(names)]
        return self.atlas.combine_vertices(out.vertices, obj_verts, index)

    # -- surface maps and generator inputs ---------------------------------------------------------
    @torch.no_grad()
    def surface_maps(self, batch: Mapping[str, Mapping[str, object]],
                     object_texture: Optional[torch.Tensor] = None) -> SurfaceMaps:
        """Surface maps of a collated pair batch ``{"src": ..., "tgt": ...}`` (see :mod:`hogan.data.pairs`)."""
        src, tgt = batch["src"], batch["tgt"]
        if list(src["obj_name"]) != list(tgt["obj_name"]):
            raise ValueError("source and target of a pair must show the same object")
        return build_surface_maps(
            self.atlas, self.pose(src), self.pose(tgt), src["K"].to(self.device).float(), tgt["K"].to(self.device).float(),
            src["image"].to(self.device).float(), self.object_indices(list(src["obj_name"])),
            object_texture=object_texture, fill_value=self.fill_value, depth_tol=self.depth_tol)

    # -- classical (no-learning) completions ---------------------------------------------------------
    def complete_hand_texture(self, maps: SurfaceMaps) -> torch.Tensor:
        """``I_u`` with the hand texels not visible in the source filled by TELEA in atlas space.

        Only the hand chart (atlas columns ``[0, S)``) is touched, and only its covered texels
        that are not visible in the source (``uv_mask & ~uv_visible``); the fill reads the
        visible hand texels only (chart gutters and unseen texels are unknown to it). A hand
        with no visible texel keeps ``fill_value``. Returns ``(B, 3, S, Wa)`` in [-1, 1].
        """
        s = self.atlas.size
        tex = maps.texture_u
        vis = maps.uv_visible[..., :s]
        filled = telea_fill(tex[..., :s], vis, self.inpaint_radius)
        unseen = maps.uv_mask[..., :s] * (1 - vis)
        out = tex.clone()
        out[..., :s] = tex[..., :s] * (1 - unseen) + filled * unseen
        return out

    @staticmethod
    def render_texture(maps: SurfaceMaps, texture: torch.Tensor):
        """Coarse target and source images ``(B, 3, H, W)`` rendered from an atlas texture
        ``(B, 3, S, Wa)`` through the maps' ``tgt_to_uv`` / ``src_to_uv`` (bilinear, as Eq. 5;
        0 on the background). With ``texture = maps.texture_u`` this gives ``coarse_tgt`` /
        ``coarse_src`` exactly."""
        tgt = sample_at(texture, maps.tgt_to_uv) * maps.mask_fg_tgt
        src = sample_at(texture, maps.src_to_uv) * maps.mask_fg_src
        return tgt, src

    def dilate(self, mask: torch.Tensor) -> torch.Tensor:
        """``mask (B, 1, H, W)`` dilated by the seam kernel ``bg_dilate`` (identity for 1)."""
        k = self.bg_dilate
        return mask if k == 1 else F.max_pool2d(mask, k, stride=1, padding=k // 2)

    def source_known(self, maps: SurfaceMaps) -> torch.Tensor:
        """``(B, 1, H, W)`` {0, 1}: background in the source, outside the seam band."""
        return 1.0 - self.dilate(maps.mask_fg_src)

    def classical_image(self, src_image: torch.Tensor, maps: SurfaceMaps, inputs=None) -> torch.Tensor:
        """The ``classical`` no-learning baseline of one batch, ``(B, 3, H, W)`` in [-1, 1].

        Target foreground: the coarse target rendered from :meth:`complete_hand_texture` (so it
        equals the plain coarse target wherever the bilinear lookup touches no unseen hand
        texel). Target background: the source where it is background in the source outside the
        seam band (:meth:`source_known`), elsewhere (the hole) TELEA from those known pixels only.
        Independent of the pipeline's ``bg_known`` / ``hole_fill`` / ``hand_fill`` options; pass
        the :meth:`generator_inputs` of the same batch as ``inputs`` to reuse the completions they
        already hold when those options make the same ones (the result is identical).
        """
        if inputs is not None and self.hand_fill == "telea":
            coarse = inputs.tgt.coarse
        else:
            coarse = self.render_texture(maps, self.complete_hand_texture(maps))[0].clamp(-1, 1)
        if inputs is not None and inputs.bg_fill is not None and self.bg_known == "source":
            fill = inputs.bg_fill
        else:
            fill = telea_fill(src_image, self.source_known(maps), self.inpaint_radius)
        fg = maps.mask_fg_tgt
        return coarse * fg + fill * (1 - fg)

    def generator_inputs(self, batch, maps: Optional[SurfaceMaps] = None, object_texture: Optional[torch.Tensor] = None,
                         aux_hole: bool = False):
        """:class:`hogan.models.inputs.GeneratorInputs` of a collated pair batch.

        Returns ``(inputs, maps)``; pass ``maps`` to reuse already built surface maps. With
        ``aux_hole`` (training) the inputs also carry a self-supervised background hole: the
        source silhouette of the previous sample in the batch cut into this sample's known
        background (``aux_known``, ``aux_fill``; see :class:`~hogan.models.inputs.GeneratorInputs`).
        """
        from hogan.models.inputs import GeneratorInputs, PoseMaps

        if maps is None:
            maps = self.surface_maps(batch, object_texture=object_texture)
        coarse_tgt, coarse_src = maps.coarse_tgt, maps.coarse_src
        if self.hand_fill == "telea":
            coarse_tgt, coarse_src = self.render_texture(maps, self.complete_hand_texture(maps))
        zeros_flow = torch.zeros_like(maps.flow_src_from_tgt)
        src = PoseMaps(coarse=coarse_src.clamp(-1, 1), topo_hand=SurfaceMaps.topo_hand(maps.topo_src),
                       topo_obj=SurfaceMaps.topo_obj(maps.topo_src), mask_hand=maps.mask_hand_src,
                       mask_obj=maps.mask_obj_src, flow=zeros_flow, flow_valid=maps.mask_hand_src)
        tgt = PoseMaps(coarse=coarse_tgt.clamp(-1, 1), topo_hand=SurfaceMaps.topo_hand(maps.topo_tgt),
                       topo_obj=SurfaceMaps.topo_obj(maps.topo_tgt), mask_hand=maps.mask_hand_tgt,
                       mask_obj=maps.mask_obj_tgt, flow=maps.flow_src_from_tgt, flow_valid=maps.flow_valid)
        known_src = self.source_known(maps)
        paste = 1.0 - self.dilate(maps.mask_fg_tgt)
        bg_mask = known_src if self.bg_known == "source" else known_src * paste
        src_image = batch["src"]["image"].to(self.device).float()
        bg_fill = telea_fill(src_image, bg_mask, self.inpaint_radius) if self.hole_fill == "telea" else None
        aux_known = aux_fill = None
        if aux_hole:
            other = torch.roll(self.dilate(maps.mask_fg_src), 1, dims=0)
            aux_known = bg_mask * (1.0 - other)
            aux_fill = (telea_fill(src_image, aux_known, self.inpaint_radius) if self.hole_fill == "telea"
                        else push_pull_fill(src_image, aux_known))
        return GeneratorInputs(src_image=src_image, src=src, tgt=tgt, bg_mask=bg_mask, bg_fill=bg_fill,
                               paste_mask=paste, aux_known=aux_known, aux_fill=aux_fill), maps
