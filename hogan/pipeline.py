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

from hogan.render.surface import AtlasPart, SurfaceAtlas, SurfaceMaps, build_surface_maps

__all__ = ["GeometryPipeline", "hand_atlas_part", "object_atlas_part"]


def hand_atlas_part(hand_model) -> AtlasPart:
    """The hand's :class:`AtlasPart` (faces and UV chart) of a hand model.

    Uses the model's own ``uvs`` / ``face_uvs`` when it has them (the procedural hand), else the
    MANO UV map from :func:`hogan.hand.uv.mano_uv` (the user's ``MANO_UV_right.obj`` or the
    computed atlas).
    """
    faces = hand_model.faces.detach().cpu().long()
    if getattr(hand_model, "uvs", None) is not None and getattr(hand_model, "face_uvs", None) is not None:
        uvs, face_uvs = hand_model.uvs, hand_model.face_uvs
    else:
        from hogan.hand.uv import mano_uv

        uvs, face_uvs = mano_uv(hand_model)
    uvs = torch.as_tensor(uvs).detach().cpu().float()
    face_uvs = torch.as_tensor(face_uvs).detach().cpu().long()
    return AtlasPart(faces=faces, uvs=uvs, face_uvs=face_uvs, num_verts=int(hand_model.num_verts), name="hand")


def object_atlas_part(mesh) -> AtlasPart:
    """The :class:`AtlasPart` of an :class:`hogan.objects.mesh.ObjectMesh`."""
    return AtlasPart(faces=mesh.faces.cpu().long(), uvs=mesh.uvs.cpu().float(), face_uvs=mesh.face_uvs.cpu().long(),
                     num_verts=int(mesh.verts.shape[0]), texture=mesh.texture.cpu().float(), name=mesh.name)


class GeometryPipeline:
    """Poses hands and objects from samples and builds the generator's inputs.

    Args:
        hand_model: an ``nn.Module`` with the MANO layer's ``forward(global_orient, hand_pose,
            betas, transl) -> HandOutput`` (the MANO layer or the procedural hand).
        objects: ``{obj_name: ObjectMesh}``; a batch may only use these names.
        atlas_size: chart side ``S`` of the unified surface space (default: the image size
            given at the first call is not known here, so it must be set; 128 by default).
        bg_dilate: the background-known mask is ``1 - dilate(fg_src | fg_tgt)`` with a square
            kernel of this odd size (pixels).
        fill_value: value in ``[-1, 1]`` of hand texels not visible in the source.
        depth_tol: visibility depth tolerance (metres), see :mod:`hogan.render.surface`.
        device: where posing and rasterization run.
    """

    def __init__(self, hand_model, objects: Mapping[str, object], atlas_size: int = 128, bg_dilate: int = 9,
                 fill_value: float = 0.0, depth_tol: float = 0.004, device="cpu"):
        if not objects:
            raise ValueError("GeometryPipeline needs at least one object")
        if bg_dilate < 1 or bg_dilate % 2 == 0:
            raise ValueError(f"bg_dilate must be a positive odd number, got {bg_dilate}")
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

    # -- posing ---------------------------------------------------------------------------------
    def object_indices(self, names: Sequence[str]) -> torch.Tensor:
        """``(B,)`` int64 atlas object index of each name (KeyError listing the known objects)."""
        out = []
        for n in names:
            if n not in self.obj_index:
                raise KeyError(f"object {n!r} is not in this pipeline; known objects: {self.object_names}")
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
        rot = side["obj_rot"].to(dev).float()
        trans = side["obj_trans"].to(dev).float()
        obj_verts = [self.objects[n].verts @ rot[b].T + trans[b] for b, n in enumerate(names)]
        return self.atlas.combine_vertices(out.vertices, obj_verts, self.object_indices(names))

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

    def generator_inputs(self, batch, maps: Optional[SurfaceMaps] = None, object_texture: Optional[torch.Tensor] = None):
        """:class:`hogan.models.inputs.GeneratorInputs` of a collated pair batch.

        Returns ``(inputs, maps)``; pass ``maps`` to reuse already built surface maps.
        """
        from hogan.models.inputs import GeneratorInputs, PoseMaps

        if maps is None:
            maps = self.surface_maps(batch, object_texture=object_texture)
        zeros_flow = torch.zeros_like(maps.flow_src_from_tgt)
        src = PoseMaps(coarse=maps.coarse_src.clamp(-1, 1), topo_hand=SurfaceMaps.topo_hand(maps.topo_src),
                       topo_obj=SurfaceMaps.topo_obj(maps.topo_src), mask_hand=maps.mask_hand_src,
                       mask_obj=maps.mask_obj_src, flow=zeros_flow, flow_valid=maps.mask_hand_src)
        tgt = PoseMaps(coarse=maps.coarse_tgt.clamp(-1, 1), topo_hand=SurfaceMaps.topo_hand(maps.topo_tgt),
                       topo_obj=SurfaceMaps.topo_obj(maps.topo_tgt), mask_hand=maps.mask_hand_tgt,
                       mask_obj=maps.mask_obj_tgt, flow=maps.flow_src_from_tgt, flow_valid=maps.flow_valid)
        fg = torch.maximum(maps.mask_fg_src, maps.mask_fg_tgt)
        k = self.bg_dilate
        bg_mask = 1.0 - F.max_pool2d(fg, k, stride=1, padding=k // 2)
        src_image = batch["src"]["image"].to(self.device).float()
        return GeneratorInputs(src_image=src_image, src=src, tgt=tgt, bg_mask=bg_mask), maps
