"""Rendering synthetic frames: the shared models, the atlas texture, images, masks and sample dicts.

Frames are rendered with :func:`hogan.render.shading.render_textured` (atlas texture, Lambert
shading, background) through the same :class:`hogan.render.atlas.SurfaceAtlas` layout that HOGAN's
surface space uses: the hand skin fills the hand chart, the object chart holds the object's
texture resampled by :func:`hogan.render.atlas.texture_to_chart` (``SurfaceAtlas.chart_textures``).
Hand / object masks are :func:`hogan.render.surface.part_masks` of the renderer's rasterization.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Dict, List, Tuple

import numpy as np
import torch

from hogan.data.synthetic.appearance import sample_identity
from hogan.data.synthetic.config import SyntheticConfig
from hogan.data.synthetic.grasp import SurfaceSDF, interpolate_grasps, sequence_poses
from hogan.render.atlas import SurfaceAtlas, hand_atlas_part, object_atlas_part
from hogan.render.raster import Fragments
from hogan.render.surface import part_masks

__all__ = ["SyntheticContext", "atlas_image", "render_frames", "segmentation_image", "frame_samples",
           "make_trajectory"]


class SyntheticContext:
    """Models shared by every sequence of a config: hand, objects, their SDFs and one rendering atlas.

    Attributes:
        hand: the hand model ``cfg.hand_model`` (eval mode).
        object_names: the procedural objects (``cfg.objects`` or all of them), atlas order.
        objects: ``{name: ObjectMesh}`` with at most ``cfg.obj_max_faces`` faces.
        sdfs: ``{name: SurfaceSDF}`` (seeded by the object's position in ``object_names``).
        atlas: the :class:`SurfaceAtlas` of hand and objects with charts of ``cfg.texture_size``.
    """

    def __init__(self, cfg: SyntheticConfig):
        from hogan.hand import load_hand_model
        from hogan.objects.procedural import list_procedural_objects, load_procedural_object

        self.hand = load_hand_model(cfg.hand_model).eval()
        names = list(cfg.objects) or list_procedural_objects()
        unknown = sorted(set(names) - set(list_procedural_objects()))
        if unknown:
            raise ValueError(f"unknown procedural objects {unknown}; available: {list_procedural_objects()}")
        self.object_names = names
        self.objects = {n: load_procedural_object(n, max_faces=cfg.obj_max_faces) for n in names}
        self.sdfs = {n: SurfaceSDF(m.verts, m.faces, seed=i) for i, (n, m) in enumerate(self.objects.items())}
        self.atlas = SurfaceAtlas(hand_atlas_part(self.hand), [object_atlas_part(self.objects[n]) for n in names],
                                  size=cfg.texture_size)


def atlas_image(ctx: SyntheticContext, skin: np.ndarray, obj_name: str) -> torch.Tensor:
    """The rendering texture of a sequence: ``(3, S, 2S + G)`` float32 in ``[0, 1]``, the skin
    ``(S, S, 3)`` float32 in the hand chart, ``obj_name``'s chart texture in the object chart
    (:meth:`SurfaceAtlas.atlas_image`)."""
    return ctx.atlas.atlas_image(torch.from_numpy(skin).permute(2, 0, 1), ctx.object_names.index(obj_name))


def render_frames(ctx: SyntheticContext, cfg: SyntheticConfig, obj_name: str, betas: torch.Tensor,
                  atlas_img: torch.Tensor, background: np.ndarray, K: np.ndarray, frames: List[Dict[str, np.ndarray]]):
    """Render frames of one identity.

    Args:
        betas: ``(10,)`` hand shape; ``atlas_img``: :func:`atlas_image`; ``background``:
            ``(S, S, 3)`` float32 in ``[0, 1]``; ``K``: ``(3, 3)`` intrinsics.
        frames: poses as from :func:`~hogan.data.synthetic.grasp.sequence_poses` (``hand_pose``,
            ``hand_trans``, ``obj_rot``, ``obj_trans``, OpenCV camera frame).

    Returns:
        ``(images (n, 3, S, S) float32 in [0, 1], fragments (n, S, S) of the combined mesh, hand
        model output)`` with ``S = cfg.image_size``.
    """
    from hogan.render.shading import render_textured

    n = len(frames)
    hp = torch.as_tensor(np.stack([f["hand_pose"] for f in frames]), dtype=torch.float32)
    ht = torch.as_tensor(np.stack([f["hand_trans"] for f in frames]), dtype=torch.float32)
    with torch.no_grad():
        out = ctx.hand(global_orient=hp[:, :3], hand_pose=hp[:, 3:], betas=betas.reshape(1, -1).expand(n, -1), transl=ht)
    mesh = ctx.objects[obj_name]
    k = ctx.object_names.index(obj_name)
    obj_verts = [mesh.verts @ torch.as_tensor(f["obj_rot"], dtype=torch.float32).T
                 + torch.as_tensor(f["obj_trans"], dtype=torch.float32) for f in frames]
    verts = ctx.atlas.combine_vertices(out.vertices, obj_verts, torch.full((n,), k, dtype=torch.long))
    Kt = torch.as_tensor(K, dtype=torch.float32)[None].expand(n, -1, -1)
    bg = torch.from_numpy(background).permute(2, 0, 1)[None].expand(n, -1, -1, -1)
    with torch.no_grad():
        img, frag = render_textured(ctx.atlas, verts, Kt, atlas_img[None].expand(n, -1, -1, -1).contiguous(),
                                    (cfg.image_size, cfg.image_size), background=bg)
    return img, frag, out


def segmentation_image(pix_to_face: torch.Tensor, num_hand_faces: int) -> np.ndarray:
    """The stored segmentation of one frame: ``(H, W, 3)`` float32 in ``{0, 1}``, red = visible
    hand, green = visible object, blue 0 (from ``pix_to_face (H, W)``, see :func:`part_masks`)."""
    m = part_masks(pix_to_face, num_hand_faces)
    return torch.stack([m.hand, m.obj, torch.zeros_like(m.hand)], -1).numpy().astype(np.float32)


def frame_samples(ctx: SyntheticContext, obj_name: str, betas: torch.Tensor, K: np.ndarray, frames,
                  img: torch.Tensor, frag: Fragments, out, seq: str) -> List[Dict[str, Any]]:
    """Sample dicts (the :mod:`hogan.data.sample` contract) of rendered frames, without file I/O.

    ``img``, ``frag``, ``out`` are :func:`render_frames` of ``frames``; images become ``[-1, 1]``,
    ``mask_hand`` / ``mask_obj`` ``(1, H, W)`` float32 {0, 1} from :func:`part_masks`.
    """
    fh = ctx.atlas.num_hand_faces
    samples = []
    for i, f in enumerate(frames):
        m = part_masks(frag.pix_to_face[i], fh)
        samples.append({
            "image": img[i] * 2 - 1, "K": torch.as_tensor(K, dtype=torch.float32),
            "hand_pose": torch.as_tensor(f["hand_pose"], dtype=torch.float32), "hand_betas": betas.clone(),
            "hand_trans": torch.as_tensor(f["hand_trans"], dtype=torch.float32),
            "obj_rot": torch.as_tensor(f["obj_rot"], dtype=torch.float32),
            "obj_trans": torch.as_tensor(f["obj_trans"], dtype=torch.float32),
            "obj_name": obj_name, "seq": seq, "frame": f"{i:04d}", "hand_side": "right",
            "mask_hand": m.hand.float()[None], "mask_obj": m.obj.float()[None],
            "hand_joints": out.joints[i].float(), "source": "synthetic",
        })
    return samples


def make_trajectory(cfg: SyntheticConfig, seed: int = 0, num_frames: int = 24,
                    keyframes: int = 3) -> Tuple[Dict[str, Any], List[Dict[str, Any]]]:
    """A source frame and a smooth target trajectory of one synthetic identity (no files written).

    Key poses are contact-solved grasps of one sequence (as in the dataset); between them the
    finger pose and the object's placement in the hand are interpolated linearly, rotations by
    slerp (:func:`~hogan.data.synthetic.grasp.interpolate_grasps`). Returns ``(source_sample,
    target_samples)`` in the sample contract (``num_frames`` targets), the targets with their
    rendered ground-truth images.
    """
    if keyframes < 2 or num_frames < 2:
        raise ValueError("make_trajectory needs keyframes >= 2 and num_frames >= 2")
    ctx = SyntheticContext(cfg)
    rng = np.random.default_rng([seed, 4242])
    betas, obj_name, skin, background = sample_identity(ctx, cfg, rng)
    kcfg = dataclasses.replace(cfg, frames_per_sequence=keyframes + 1)
    keys, K = sequence_poses(ctx, kcfg, rng, obj_name, betas)
    src_frame, keys = keys[0], keys[1:]
    frames = [src_frame] + interpolate_grasps(keys, num_frames)
    img, frag, out = render_frames(ctx, cfg, obj_name, betas, atlas_image(ctx, skin, obj_name), background, K, frames)
    samples = frame_samples(ctx, obj_name, betas, K, frames, img, frag, out, seq=f"demo{seed}")
    return samples[0], samples[1:]
