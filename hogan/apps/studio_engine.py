"""HOGAN Studio's inference engine: one source, many targets, each as fast as the CPU allows.

:class:`StudioEngine` holds a loaded :class:`hogan.inference.HOGANInference` and one source
sample. Everything that depends on the source only is computed once, when the source (or the
object-texture edit) is set, and reused by every :meth:`StudioEngine.update`:

* the posed source mesh, its rasterization and the source -> atlas maps (Eq. 1-3:
  :func:`hogan.render.surface.source_to_atlas`), the TELEA completion of the hand texture
  (``hand_fill="telea"``), the source masks and topology;
* the object's atlas chart (its texture or the edited one) spliced into the atlas texture;
* the background stream's known mask, its TELEA fill and, when the known background depends on
  the source only (``bg_known="source"``, the shipped model), the background stream's output;
* the hand stream's source-branch encoder features (they see the source image and pose only).

An update then runs only the target side: apply the controls, pose, rasterize the target, the
atlas -> target maps (:func:`~hogan.render.surface.atlas_to_image`,
:func:`~hogan.render.surface.topology_maps`, :func:`~hogan.render.surface.flow_maps`), the
object stream, the hand stream's target branch with the feature samplers, the fusion and the
compositing of the displayed strip, under ``torch.inference_mode``. The result equals
``HOGANInference.generate`` of the same pair (the tests check it to float tolerance); a
generator other than the split-and-combine :class:`hogan.models.generator.Generator` runs whole
on :class:`~hogan.models.inputs.GeneratorInputs` instead.

The source side reuses :func:`hogan.render.surface.build_surface_maps`' own building blocks
(which that function calls in the same order) rather than the function itself, because it builds
both sides in one call: a ``build_source_maps(atlas, src_verts, K_src, src_image, obj_idx, ...)
-> SourceMaps`` / ``build_target_maps(atlas, source_maps, tgt_verts, K_tgt) -> SurfaceMaps``
split there would let this module drop its copy of that order.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Dict, List, Mapping, Optional

import numpy as np
import torch

from hogan.apps.studio_pose import Controls, apply_controls, hand_kinematics

__all__ = ["StudioEngine", "StudioResult", "STAGES", "TextureEdit"]

#: The stages of one update, in order, as reported in :attr:`StudioResult.timings` (milliseconds).
STAGES = ("posing", "surface_maps", "inputs_fills", "generator", "compositing")


@dataclass(frozen=True)
class TextureEdit:
    """An object-texture edit (see :func:`hogan.apps.edit_texture.edit_texture_image`).

    Attributes:
        text: the text to write, or None.
        logo: ``(h, w, 3|4)`` uint8 RGB(A) image to paste instead, or None.
        pos: centre ``(u, v)`` in ``[0, 1]`` texture coordinates (v up).
        scale: width as a fraction of the texture width, in ``(0, 1]``.
        color: text colour RGB in ``[0, 1]``, or None for the most contrasting of a few.
    """

    text: Optional[str] = None
    logo: Optional[np.ndarray] = field(default=None, compare=False)
    pos: tuple = (0.5, 0.5)
    scale: float = 0.4
    color: Optional[tuple] = None

    def key(self):
        """A hashable identity (the logo by its bytes)."""
        logo = None if self.logo is None else (self.logo.shape, hash(np.ascontiguousarray(self.logo).tobytes()))
        return (self.text, logo, tuple(self.pos), float(self.scale), self.color)


@dataclass
class StudioResult:
    """One update's output.

    Attributes:
        image: ``(3, H, W)`` generated target in ``[-1, 1]`` (CPU).
        coarse: ``(3, H, W)`` the coarse target the generator saw (foreground only, 0 elsewhere).
        mask_hand, mask_obj: ``(H, W)`` float {0, 1} visible target hand / object.
        keypoints: ``(21, 2)`` float32 target hand keypoints in pixels (SNAP order).
        strip: ``(h, w, 3)`` uint8 displayed panels (source | coarse | generated [| keypoints | masks]).
        target: the target sample (the source with the controls applied).
        timings: milliseconds per stage of :data:`STAGES` (and ``total``).
    """

    image: torch.Tensor
    coarse: torch.Tensor
    mask_hand: torch.Tensor
    mask_obj: torch.Tensor
    keypoints: torch.Tensor
    strip: Optional[np.ndarray]
    target: Dict[str, Any]
    timings: Dict[str, float]


class _Clock:
    """Wall-clock milliseconds of consecutive stages."""

    def __init__(self):
        self.t = time.perf_counter()
        self.ms: Dict[str, float] = {}

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.ms[name] = self.ms.get(name, 0.0) + (now - self.t) * 1000.0
        self.t = now


def _to_uint8(img: torch.Tensor) -> np.ndarray:
    """``(3, H, W)`` in [-1, 1] -> ``(H, W, 3)`` uint8."""
    return ((img.clamp(-1, 1) + 1) * 127.5).round().to(torch.uint8).permute(1, 2, 0).contiguous().numpy()


class StudioEngine:
    """Cached single-pair inference for the studio (module docstring).

    Args:
        model: a :class:`hogan.inference.HOGANInference` with a generator.
        display_scale: integer upscaling (nearest) of the displayed panels.
    """

    def __init__(self, model, display_scale: int = 2):
        if model.generator is None:
            raise ValueError("the studio needs a generator; load one with hogan.apps.load_inference(checkpoint)")
        if not isinstance(display_scale, int) or display_scale < 1:
            raise ValueError(f"display_scale must be a positive integer, got {display_scale!r}")
        self.model = model
        self.pipeline = model.pipeline
        self.generator = model.generator.eval()
        self.device = model.device
        self.display_scale = display_scale
        self.source: Optional[Dict[str, Any]] = None
        self.texture_edit: Optional[TextureEdit] = None
        self._src: Dict[str, Any] = {}
        self._last: Optional[Dict[str, torch.Tensor]] = None
        from hogan.models.generator import Generator

        self._split = isinstance(self.generator, Generator)

    # ------------------------------------------------------------------ source side
    @property
    def image_size(self) -> int:
        return int(self.model.config.data.image_size)

    @torch.inference_mode()
    def set_source(self, sample: Mapping[str, Any]) -> None:
        """Make ``sample`` (the :mod:`hogan.data.sample` contract, image at the model's size) the
        source and compute its cached side. Resets the texture edit.

        Raises:
            ValueError: an image of the wrong size, or an object the model does not know (the
                message lists the known ones).
        """
        from hogan.render import surface as S

        size = self.image_size
        img = torch.as_tensor(sample["image"], dtype=torch.float32)
        if tuple(img.shape) != (3, size, size):
            raise ValueError(f"the source image must be (3, {size}, {size}) for this model, got {tuple(img.shape)}")
        P, dev = self.pipeline, self.device
        obj_idx = P.object_indices([sample["obj_name"]])
        side = {k: torch.as_tensor(sample[k], dtype=torch.float32)[None] for k in
                ("hand_pose", "hand_betas", "hand_trans", "obj_rot", "obj_trans")}
        side["obj_name"] = [sample["obj_name"]]
        src_verts = P.pose(side)
        K = torch.as_tensor(sample["K"], dtype=torch.float32).reshape(1, 3, 3).to(dev)
        src_image = img[None].to(dev)
        frag_s = S.rasterize_posed(P.atlas, src_verts, K, (size, size))
        tex = S.source_to_atlas(P.atlas, src_verts, K, frag_s, src_image, obj_idx, fill_value=P.fill_value,
                                depth_tol=P.depth_tol)
        masks = S.part_masks(frag_s.pix_to_face, P.atlas.num_hand_faces)
        mask_hand_src, mask_obj_src = masks.hand[:, None].float(), masks.obj[:, None].float()
        completed = P.complete_hand_texture(tex) if P.hand_fill == "telea" else None
        topo_src = S.topology_maps(frag_s.pix_to_face, P.atlas.face_code.to(dev))
        known_src = 1.0 - P.dilate(torch.maximum(mask_hand_src, mask_obj_src))
        self.source = dict(sample)
        self.texture_edit = None
        self._last = None
        self._src = dict(side=side, obj_idx=obj_idx, obj_name=sample["obj_name"], src_verts=src_verts, K=K,
                         src_image=src_image, frag_s=frag_s, tex=tex, completed_base=completed,
                         mask_hand_src=mask_hand_src, mask_obj_src=mask_obj_src, topo_src=topo_src,
                         known_src=known_src, kin=hand_kinematics(P.hand_model, sample["hand_betas"]),
                         obj_verts=P.objects[sample["obj_name"]].verts)
        self._src["hand_features"] = self._source_hand_features() if self._split else None
        self._set_textures(None)

    def source_visibility(self) -> Dict[str, int]:
        """Visible source pixels of the hand and the object: ``{"hand": n, "object": n}``."""
        if self.source is None:
            raise ValueError("set a source first")
        return {"hand": int(self._src["mask_hand_src"].sum()), "object": int(self._src["mask_obj_src"].sum())}

    def _set_textures(self, object_texture: Optional[torch.Tensor]) -> None:
        """The atlas textures with the object chart from ``object_texture`` ``(1, 3, Ht, Wt)`` in
        [0, 1] (None: the object's own), and what depends on them."""
        from hogan.render.atlas import texture_to_chart

        P, st = self.pipeline, self._src
        s, x0 = P.atlas.size, P.atlas.size + P.atlas.gap
        tex = st["tex"]
        textures = []
        for base in (tex.texture_u, st["completed_base"]):
            if base is None:
                textures.append(None)
                continue
            if object_texture is None:
                textures.append(base)
                continue
            chart = texture_to_chart(object_texture.to(self.device).float(), s) * 2.0 - 1.0
            out = base.clone()
            out[:, :, :, x0:x0 + s] = chart * tex.uv_mask[:, :, :, x0:x0 + s]
            textures.append(out)
        st["texture_u"], completed = textures
        # The texture the target's coarse image is rendered from (GeometryPipeline.generator_inputs).
        st["render_texture"] = completed if P.hand_fill == "telea" else st["texture_u"]
        st["bg"] = self._source_background()

    def _source_background(self) -> Optional[Dict[str, torch.Tensor]]:
        """The background stream's known mask, fill and (source-only known mask) output."""
        from hogan.utils.inpaint import telea_fill

        P, st = self.pipeline, self._src
        if P.bg_known != "source":
            return None
        bg_mask = st["known_src"]
        bg_fill = telea_fill(st["src_image"], bg_mask, P.inpaint_radius) if P.hole_fill == "telea" else None
        out = {"bg_mask": bg_mask, "bg_fill": bg_fill}
        if self._split:
            out["I_b"], out["f_b"] = self.generator.background(st["src_image"], bg_mask, bg_fill)
        return out

    def _source_hand_features(self) -> List[torch.Tensor]:
        """The hand stream's source-branch encoder outputs (:meth:`HandStream.encode_source`)."""
        from hogan.render.surface import topo_hand

        st = self._src
        return self.generator.hand.encode_source(st["src_image"], st["mask_hand_src"], topo_hand(st["topo_src"]))

    @torch.inference_mode()
    def set_texture_edit(self, edit: Optional[TextureEdit]) -> None:
        """Apply ``edit`` to the source object's texture (None: the original texture)."""
        from hogan.apps.edit_texture import contrasting_colour, edit_texture_image

        if self.source is None:
            raise ValueError("set a source first")
        if edit is not None and edit.text is None and edit.logo is None:
            edit = None
        if (edit is None and self.texture_edit is None) or (
                edit is not None and self.texture_edit is not None and edit.key() == self.texture_edit.key()):
            return
        if edit is None:
            self._set_textures(None)
        else:
            texture = self.pipeline.objects[self._src["obj_name"]].texture.detach().float().cpu()
            color = edit.color if edit.color is not None else contrasting_colour(texture, tuple(edit.pos))
            edited = edit_texture_image(texture, text=edit.text, logo=edit.logo, pos=tuple(edit.pos),
                                        scale=float(edit.scale), color=color)
            self._set_textures(edited[None])
        self.texture_edit = edit

    # ------------------------------------------------------------------ target side
    def pose_target(self, target: Mapping[str, Any]):
        """``(hand verts (Vh, 3), hand joints (21, 3), object verts (Vo, 3))`` of a target sample,
        camera space (the pipeline's hand model; the object as :meth:`GeometryPipeline.pose` places it)."""
        P, dev = self.pipeline, self.device
        pose = target["hand_pose"].to(dev)[None]
        out = P.hand_model(global_orient=pose[:, :3], hand_pose=pose[:, 3:], betas=self._src["side"]["hand_betas"].to(dev),
                           transl=target["hand_trans"].to(dev)[None])
        obj = self._src["obj_verts"] @ target["obj_rot"].to(dev).T + target["obj_trans"].to(dev)
        return out.vertices[0], out.joints[0], obj

    @torch.inference_mode()
    def update(self, controls: Controls, panels: bool = True, keypoints: bool = False,
               masks: bool = False) -> StudioResult:
        """Generate the target of ``controls``; ``panels`` composes :attr:`StudioResult.strip`
        (with a keypoint and a mask panel when asked)."""
        from hogan.metrics.keypoints import joints_to_keypoints_px
        from hogan.models.generator import fuse
        from hogan.render import surface as S

        if self.source is None:
            raise ValueError("set a source first")
        P, st, G = self.pipeline, self._src, self.generator
        clock = _Clock()
        target = apply_controls(self.source, controls, st["kin"])
        hand_verts, joints, obj_verts = self.pose_target(target)
        K = st["K"]
        clock.lap("posing")
        tgt_verts = P.atlas.combine_vertices(hand_verts[None], [obj_verts], st["obj_idx"])
        frag_t = S.rasterize_posed(P.atlas, tgt_verts, K, (self.image_size, self.image_size))
        tgt = S.atlas_to_image(P.atlas, frag_t, st["render_texture"])
        topo_t = S.topology_maps(frag_t.pix_to_face, P.atlas.face_code)
        flow = S.flow_maps(P.atlas, st["src_verts"], K, st["frag_s"], frag_t, depth_tol=P.depth_tol)
        clock.lap("surface_maps")
        mask_hand, mask_obj = tgt.mask_hand, tgt.mask_obj
        fg = torch.maximum(mask_hand, mask_obj)
        coarse = tgt.image.clamp(-1, 1)
        paste = 1.0 - P.dilate(fg)
        bg = st["bg"]
        if bg is None:  # bg_known="union": the known background depends on the target
            from hogan.utils.inpaint import telea_fill

            bg_mask = st["known_src"] * paste
            bg_fill = telea_fill(st["src_image"], bg_mask, P.inpaint_radius) if P.hole_fill == "telea" else None
        else:
            bg_mask, bg_fill = bg["bg_mask"], bg["bg_fill"]
        topo_hand_t, topo_obj_t = S.topo_hand(topo_t), S.topo_obj(topo_t)
        clock.lap("inputs_fills")
        if self._split:
            cfg = G.config
            if bg is not None:
                I_b, f_b = bg["I_b"], bg["f_b"]
            else:
                I_b, f_b = G.background(st["src_image"], bg_mask, bg_fill)
            I_o, f_o = G.object(coarse, mask_obj, topo_obj_t if cfg.object_topology else None)
            I_h, f_h = self._hand_target(coarse, mask_hand, topo_hand_t, flow.flow_src_from_tgt, flow.flow_valid)
            M_h, M_f = G.fusion(f_h, f_o, f_b, mask_hand, fg)
            image = fuse(I_h, I_o, I_b, M_h, M_f)
            if cfg.paste_known:
                image = I_b * paste + image * (1 - paste)
        else:
            image = G(self._generator_inputs(coarse, topo_hand_t, topo_obj_t, mask_hand, mask_obj, flow, bg_mask,
                                             bg_fill, paste), with_source=False).image
        image = image.float().clamp(-1, 1)[0].cpu()
        clock.lap("generator")
        kp = joints_to_keypoints_px(joints[None], K)[0].float().cpu()
        self._last = {"to_uv": tgt.to_uv, "mask_obj": mask_obj}
        res = StudioResult(image=image, coarse=coarse[0].cpu(), mask_hand=mask_hand[0, 0].cpu(),
                           mask_obj=mask_obj[0, 0].cpu(), keypoints=kp, strip=None, target=target, timings={})
        if panels:
            res.strip = self.compose(res, keypoints=keypoints, masks=masks)
        clock.lap("compositing")
        res.timings = dict(clock.ms, total=sum(clock.ms.values()))
        return res

    def visible_texture_centre(self):
        """``(u, v)`` of the object texture most seen in the last update's target
        (:func:`hogan.apps.edit_texture.visible_texture_centre`); ``(0.5, 0.5)`` before any update."""
        from types import SimpleNamespace

        from hogan.apps.edit_texture import visible_texture_centre

        last = self._last
        if last is None:
            return 0.5, 0.5
        maps = SimpleNamespace(tgt_to_uv=last["to_uv"], mask_obj_tgt=last["mask_obj"])
        return visible_texture_centre(maps, self.pipeline.atlas)

    def _hand_target(self, coarse, mask_hand, topo_hand_t, flow, flow_valid):
        """The hand stream's target branch on the cached source features
        (:meth:`HandStream.target_branch`): ``(I_h, features)``."""
        return self.generator.hand.target_branch(self._src["hand_features"], coarse, mask_hand, topo_hand_t, flow,
                                                 flow_valid)

    def _generator_inputs(self, coarse, topo_hand_t, topo_obj_t, mask_hand, mask_obj, flow, bg_mask, bg_fill, paste):
        """:class:`~hogan.models.inputs.GeneratorInputs` of the current pair (generators without the split)."""
        from hogan.models.inputs import GeneratorInputs, PoseMaps
        from hogan.render import surface as S

        st = self._src
        coarse_src = S.atlas_to_image(self.pipeline.atlas, st["frag_s"], st["render_texture"]).image
        src = PoseMaps(coarse=coarse_src.clamp(-1, 1), topo_hand=S.topo_hand(st["topo_src"]),
                       topo_obj=S.topo_obj(st["topo_src"]), mask_hand=st["mask_hand_src"], mask_obj=st["mask_obj_src"],
                       flow=torch.zeros_like(flow.flow_src_from_tgt), flow_valid=st["mask_hand_src"])
        tgt = PoseMaps(coarse=coarse, topo_hand=topo_hand_t, topo_obj=topo_obj_t, mask_hand=mask_hand, mask_obj=mask_obj,
                       flow=flow.flow_src_from_tgt, flow_valid=flow.flow_valid)
        return GeneratorInputs(src_image=st["src_image"], src=src, tgt=tgt, bg_mask=bg_mask, bg_fill=bg_fill,
                               paste_mask=paste)

    # ------------------------------------------------------------------ display
    def compose(self, res: StudioResult, keypoints: bool = False, masks: bool = False) -> np.ndarray:
        """The displayed strip ``(h, w, 3)`` uint8: source | coarse | generated, then (optionally)
        the generated image with the target keypoints and a mask panel (red hand, green object),
        each panel upscaled ``display_scale`` times (nearest)."""
        import cv2

        k = self.display_scale
        panels = [_to_uint8(torch.as_tensor(self.source["image"], dtype=torch.float32)), _to_uint8(res.coarse),
                  _to_uint8(res.image)]
        if keypoints:
            panels.append(draw_keypoints(panels[2], res.keypoints.numpy(), k))
        if masks:
            m = np.zeros_like(panels[0])
            m[..., 0] = (res.mask_hand.numpy() > 0) * 230
            m[..., 1] = (res.mask_obj.numpy() > 0) * 200
            panels.append(m)
        big = []
        for i, p in enumerate(panels):
            if p.shape[0] != self.image_size * k:  # the keypoint panel is drawn at display size already
                p = cv2.resize(p, None, fx=k, fy=k, interpolation=cv2.INTER_NEAREST) if k > 1 else p
            big.append(p)
        sep = np.full((big[0].shape[0], 2, 3), 255, np.uint8)
        out = [big[0]]
        for p in big[1:]:
            out += [sep, p]
        return np.ascontiguousarray(np.concatenate(out, 1))


#: SNAP-order chains drawn by :func:`draw_keypoints` (wrist to each fingertip) and their colours.
_CHAINS = [(0, 1, 2, 3, 4), (0, 5, 6, 7, 8), (0, 9, 10, 11, 12), (0, 13, 14, 15, 16), (0, 17, 18, 19, 20)]
_COLOURS = [(230, 60, 60), (240, 170, 30), (60, 200, 60), (40, 160, 240), (190, 80, 230)]


def draw_keypoints(image: np.ndarray, keypoints: np.ndarray, scale: int = 1) -> np.ndarray:
    """``image (H, W, 3)`` uint8 upscaled ``scale`` times with the 21 SNAP keypoints ``(21, 2)``
    (continuous pixels of ``image``, centres at +0.5) drawn as five coloured chains."""
    import cv2

    out = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST) if scale > 1 else image.copy()
    pts = [(int(round(x * scale - 0.5)), int(round(y * scale - 0.5))) for x, y in keypoints]
    for chain, col in zip(_CHAINS, _COLOURS):
        for a, b in zip(chain[:-1], chain[1:]):
            cv2.line(out, pts[a], pts[b], col, 1, cv2.LINE_AA)
        for i in chain[1:]:
            cv2.circle(out, pts[i], 2, col, -1, cv2.LINE_AA)
    cv2.circle(out, pts[0], 3, (255, 255, 255), -1, cv2.LINE_AA)
    return out
