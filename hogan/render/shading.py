"""A small textured, shaded renderer for the synthetic data (rasterizer + atlas texture + Lambert).

It renders the combined hand + object mesh of a :class:`hogan.render.surface.SurfaceAtlas` with a
per-sample *atlas image* (the hand skin texture in the hand chart, the object texture in the
object chart), so the synthetic images and HOGAN's surface space share one UV layout.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import torch
import torch.nn.functional as F

from hogan.render.camera import project
from hogan.render.raster import Fragments, interpolate, rasterize
from hogan.render.warp import sample_at
from hogan.utils.checks import check_tensor

__all__ = ["vertex_normals", "Light", "render_textured"]


def vertex_normals(verts: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Area-weighted unit vertex normals ``(B, V, 3)`` of meshes ``(B, V, 3)`` with faces ``(F, 3)``.

    Each vertex gets the normalised sum of ``cross(b - a, c - a)`` (twice the area times the unit
    normal) over the faces using it. Normals follow the winding (counter-clockwise seen from
    outside gives outward normals). Vertices no face uses get zero normals; NaN coordinates (the
    unused parts of an atlas mesh) are read as 0, so they never turn a normal into NaN. The
    result has the dtype and device of ``verts``.
    """
    check_tensor(verts, "verts", (None, None, 3), "float")
    v = torch.nan_to_num(verts, nan=0.0)
    f = faces.long()
    a, b, c = v[:, f[:, 0]], v[:, f[:, 1]], v[:, f[:, 2]]
    fn = torch.linalg.cross(b - a, c - a)  # (B, F, 3), length = 2 * area
    n = torch.zeros_like(v)
    for k in range(3):
        n.index_add_(1, f[:, k], fn)
    return F.normalize(n, dim=-1, eps=1e-12)


@dataclass(frozen=True)
class Light:
    """Directional light in the camera frame (OpenCV): ``direction`` points *from* the light.

    Shading is ``ambient + diffuse * |n . l|`` (two-sided, so winding mistakes cannot blacken a
    surface), multiplied into the texture colour.
    """

    direction: tuple = (0.3, 0.5, 1.0)
    ambient: float = 0.45
    diffuse: float = 0.6


def render_textured(
    atlas,
    verts: torch.Tensor,
    K: torch.Tensor,
    atlas_image: torch.Tensor,
    image_size,
    background: Optional[torch.Tensor] = None,
    light: Light = Light(),
):
    """Render textured, shaded hand + object images.

    Args:
        atlas: a :class:`hogan.render.surface.SurfaceAtlas`; used are ``faces (Ftot, 3)``,
            ``face_corner_uv (Ftot, 3, 2)`` (atlas pixel coordinates, sampled bilinearly with
            border padding), ``size`` ``S`` and ``width`` ``2S + G``.
        verts: ``(B, Vtot, 3)`` camera-space vertices of the combined mesh (OpenCV, metres).
        K: ``(B, 3, 3)`` intrinsics.
        atlas_image: ``(B, 3, S, 2S + G)`` float in ``[0, 1]``: texture of every chart.
        image_size: ``(H, W)``.
        background: optional ``(B, 3, H, W)`` float in ``[0, 1]`` (black if None).
        light: the :class:`Light`.

    Returns:
        ``(image (B, 3, H, W) float in [0, 1], fragments)``.
    """
    bsz = verts.shape[0]
    check_tensor(atlas_image, "atlas_image", (bsz, 3, atlas.size, atlas.width), "float")
    h, w = int(image_size[0]), int(image_size[1])
    faces = atlas.faces.to(verts.device)
    frag: Fragments = rasterize(project(verts, K), faces, (h, w))
    face = frag.pix_to_face.reshape(bsz, -1)
    fc = face.clamp_min(0)
    corner = atlas.face_corner_uv.to(verts.device)[fc]  # (B, HW, 3, 2)
    uv = (corner * frag.bary.reshape(bsz, -1, 3, 1)).sum(2).view(bsz, h, w, 2)
    colour = sample_at(atlas_image, uv, padding_mode="border")
    normals = interpolate(frag, faces, vertex_normals(verts, faces))  # (B, H, W, 3)
    ldir = F.normalize(torch.tensor(light.direction, dtype=verts.dtype, device=verts.device), dim=0)
    shade = light.ambient + light.diffuse * (F.normalize(normals, dim=-1, eps=1e-12) @ ldir).abs()
    img = (colour * shade[:, None]).clamp(0, 1)
    mask = frag.mask[:, None].to(img.dtype)
    bg = torch.zeros_like(img) if background is None else background.to(img.dtype)
    return img * mask + bg * (1 - mask), frag
