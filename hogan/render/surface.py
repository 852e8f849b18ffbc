"""The unified UV surface space (paper Eq. 1-6): source -> atlas -> target, by equation.

Where each equation lives (``s`` source, ``u`` atlas, ``t`` target, as in the paper):

* Eq. 1-3 (source image -> atlas: ``T_{u<-s}``, ``O_{u<-s}``, ``I_u`` and its object-texture
  replacement ``\\hat I_u``): :func:`source_to_atlas`;
* Eq. 4-5 (atlas -> image: ``T_{t<-u}`` and the coarse image ``I_t``, plus the visible hand /
  object masks): :func:`atlas_to_image`;
* Eq. 6 (topology maps ``Y_t``): :func:`topology_maps` (per pixel: the code of the pixel's
  face), from the per-face barycentre codes :func:`hogan.render.atlas.face_topology_codes`
  (``SurfaceAtlas.face_code``); :func:`topo_hand` / :func:`topo_obj` split ``Y`` into the hand
  and object condition maps;
* flow (the direct source <- target flow of the hand stream and its validity):
  :func:`flow_maps`;
* hand / object / foreground masks of a rasterization: :func:`part_masks`;
* the chart resampling of a texture into the atlas: :func:`hogan.render.atlas.texture_to_chart`;
* all of it for a batch of source/target pairs: :func:`build_surface_maps` ->
  :class:`SurfaceMaps`.

The atlas layout, the combined hand + object mesh and the per-texel tables ``F^u`` / ``W^u``
are described in :mod:`hogan.render.atlas` (``AtlasPart`` and ``SurfaceAtlas`` are re-exported
here). Meshes are posed in camera space (OpenCV frame, metres) and projected with OpenCV
intrinsics; image and atlas positions are continuous pixel coordinates ``(x, y)`` with the
centre of pixel ``(i, j)`` at ``(j + 0.5, i + 0.5)``. Hand and object are rasterized together,
so mutual occlusion comes from the z-buffer. Every resampling goes through
:func:`hogan.render.warp.sample_at` (``grid_sample``, ``align_corners=False``, bilinear, zero
padding unless stated). Nothing here needs gradients; every function runs under ``no_grad``.

Visibility (``O_{u<-s}``, Eq. 2, and the flow validity) is the face-index test of the paper with
a small tolerance: a surface point on face ``f`` projecting into source pixel ``p`` is visible
when ``f`` is the face seen at ``p``, *or* the face seen there belongs to the same part (hand /
object) and its depth at the pixel centre is within ``depth_tol`` of the point's depth (faces
smaller than a pixel never win a pixel centre, so the exact test alone would mark them occluded).

Implementation (the values are those of the formulas above, operation for operation; only the
amount of work differs): the texel lists of each object (``F^u``, ``W^u``, the corner vertices,
the chart mask) are built once per atlas and device (:meth:`SurfaceAtlas.object_texels`); the
per-pixel maps are evaluated on the covered pixels only and scattered into zero maps; off the
CPU the source and target poses are rasterized in one call; projections always run on the same
full tensors as the formulas (a batched matmul is only known to give the same bits for a row
within one shape of call, so the shapes are kept).
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from typing import NamedTuple, Optional, Tuple

import torch

from hogan.render.atlas import AtlasPart, SurfaceAtlas, texture_to_chart
from hogan.render.camera import project
from hogan.render.raster import Fragments, rasterize
from hogan.render.warp import pixel_grid, sample_at
from hogan.utils.checks import check_tensor

__all__ = ["AtlasPart", "SurfaceAtlas", "SurfaceMaps", "build_surface_maps", "rasterize_posed", "part_masks",
           "PartMasks", "source_to_atlas", "AtlasTexture", "atlas_to_image", "AtlasImage", "topology_maps",
           "topo_hand", "topo_obj", "flow_maps", "FlowMaps"]


# ----------------------------------------------------------------------------------------------
# rasterization and part masks

def rasterize_posed(atlas: SurfaceAtlas, verts: torch.Tensor, K: torch.Tensor,
                    image_size: Tuple[int, int]) -> Fragments:
    """Rasterize posed combined meshes of ``atlas`` (faces ``F^s`` / ``F^t`` of the paper).

    Args:
        atlas: the :class:`SurfaceAtlas` the vertices belong to.
        verts: ``(B, Vtot, 3)`` float, camera space (OpenCV, metres); NaN vertices (unused
            objects) drop their faces.
        K: ``(B, 3, 3)`` OpenCV intrinsics.
        image_size: ``(H, W)``.

    Returns:
        :class:`hogan.render.raster.Fragments` with ``pix_to_face`` indexing ``atlas.faces``
        (perspective-correct barycentrics, ``zbuf`` the camera depth).
    """
    return rasterize(project(verts, K), atlas.faces.to(verts.device), image_size)


class PartMasks(NamedTuple):
    """Which part a rasterized pixel shows; each a bool tensor of ``pix_to_face``'s shape."""

    hand: torch.Tensor  #: face in ``[0, Fh)``
    obj: torch.Tensor   #: face ``>= Fh`` (any object)
    fg: torch.Tensor    #: any face (``hand | obj``)


def part_masks(pix_to_face: torch.Tensor, num_hand_faces: int) -> PartMasks:
    """Hand / object / foreground masks of a rasterization of the combined mesh.

    Args:
        pix_to_face: int64 face index per pixel (any shape, e.g. ``(B, H, W)``), ``-1`` where no
            face is seen, faces ordered ``[hand (Fh) | objects]`` as in :class:`SurfaceAtlas`.
        num_hand_faces: ``Fh``.

    Returns:
        :class:`PartMasks` of bool tensors shaped like ``pix_to_face``.
    """
    fg = pix_to_face >= 0
    return PartMasks(hand=fg & (pix_to_face < num_hand_faces), obj=pix_to_face >= num_hand_faces, fg=fg)


# ----------------------------------------------------------------------------------------------
# shared lookups

def _pixel_index(xy: torch.Tensor, height: int, width: int):
    """Flat index ``i * W + j`` of the pixel containing each position ``xy (..., 2)``.

    Returns ``(index (...) int64, inside (...) bool)``; outside the image (or for NaN) the index
    is 0.
    """
    fx, fy = torch.floor(xy[..., 0]), torch.floor(xy[..., 1])
    cx, cy = fx.clamp(0, width - 1), fy.clamp(0, height - 1)
    inside = (cx == fx).logical_and_(cy == fy)  # False for NaN
    if height * width <= (1 << 24):  # i * W + j exact in float32
        return cy.mul_(width).add_(cx).masked_fill_(~inside, 0.0).long(), inside
    lin = cy.long().mul_(width).add_(cx.long())
    return lin.masked_fill_(~inside, 0), inside


def _visible(face: torch.Tensor, z: torch.Tensor, xy: torch.Tensor, frag: Fragments, num_hand_faces: int,
             depth_tol: float, batch: Optional[torch.Tensor] = None) -> torch.Tensor:
    """Visibility (module docs) of surface points in ``frag``.

    Args:
        face: ``(B, N)`` int64 face of each point (``-1``: no point, never visible), or ``(N,)``
            with ``batch``.
        z: depth of each point, xy: ``(..., 2)`` its projection (shaped like ``face``).
        frag: the rasterization ``(B, H, W)`` to test against.
        batch: optional ``(N,)`` int64 sample of each point when ``face`` is flat.

    Returns a bool tensor shaped like ``face``.
    """
    bsz, height, width = frag.pix_to_face.shape
    lin, inside = _pixel_index(xy, height, width)
    if batch is None:
        seen = torch.gather(frag.pix_to_face.reshape(bsz, -1), 1, lin)
        zseen = torch.gather(frag.zbuf.reshape(bsz, -1), 1, lin)
    else:
        lin = lin + batch * (height * width)
        seen = frag.pix_to_face.reshape(-1).index_select(0, lin)
        zseen = frag.zbuf.reshape(-1).index_select(0, lin)
    same = seen == face
    same_part = (seen >= 0) & ((seen < num_hand_faces) == (face < num_hand_faces))
    near = (z - zseen).abs() <= depth_tol
    return inside & (face >= 0) & (same | (same_part & near))


def _corner_sum(verts: torch.Tensor, corners: torch.Tensor, weights: torch.Tensor, out: Optional[torch.Tensor] = None):
    """Barycentric points ``((v_0 w_0) + (v_1 w_1)) + (v_2 w_2)``, ``v_k = verts[corners[k]]``.

    Args:
        verts: ``(V, 3)`` float; corners: ``(3, N)`` int64 rows into ``verts``; weights:
            ``(3, N, 1)`` float; out: optional ``(N, 3)`` destination.

    Returns ``(N, 3)`` (the same products and sums, in the same order, as every other path).
    """
    out = torch.mul(verts.index_select(0, corners[0]), weights[0], out=out)
    out.add_(verts.index_select(0, corners[1]).mul_(weights[1]))
    return out.add_(verts.index_select(0, corners[2]).mul_(weights[2]))


class _Covered(NamedTuple):
    """The covered pixels of a rasterization ``(B, H, W)``, in flat order."""

    pix: torch.Tensor   #: ``(n,)`` int64 flat pixel ``b * H * W + q``
    b: torch.Tensor     #: ``(n,)`` int64 sample
    q: torch.Tensor     #: ``(n,)`` int64 pixel ``i * W + j`` inside the sample
    face: torch.Tensor  #: ``(n,)`` int64 face seen there
    bary: torch.Tensor  #: ``(n, 3)`` its barycentric weights


def _covered(frag: Fragments, device=None) -> _Covered:
    """:class:`_Covered` of ``frag`` (on ``device``, default ``frag``'s)."""
    return _covered_pixels(frag.pix_to_face, frag.bary, device)


def _covered_pixels(pix_to_face: torch.Tensor, bary: Optional[torch.Tensor], device=None) -> _Covered:
    """:class:`_Covered` of a ``(B, H, W)`` face map (``bary`` ``(B, H, W, 3)`` or None: then
    the ``bary`` field is None)."""
    bsz, height, width = pix_to_face.shape
    face = pix_to_face.reshape(-1)
    pix = (face >= 0).nonzero().squeeze(1)
    face = face.index_select(0, pix)
    if bary is not None:
        bary = bary.reshape(-1, 3).index_select(0, pix)
    if device is not None:
        pix, face = pix.to(device), face.to(device)
        bary = bary.to(device) if bary is not None else None
    b = torch.div(pix, height * width, rounding_mode="floor")
    return _Covered(pix, b, pix - b * (height * width), face, bary)


def _scatter_planes(values: torch.Tensor, cov: _Covered, bsz: int, hw: int) -> torch.Tensor:
    """Per-pixel values of the covered pixels into a channel-first map.

    Args:
        values: ``(n, C)`` one row per covered pixel; cov: the pixels; hw: ``H * W``.

    Returns ``(B, C, H * W)`` of ``values``' dtype, 0 on the other pixels.
    """
    ch = values.shape[1]
    out = values.new_zeros(bsz * ch * hw)
    base = cov.q + cov.b * (ch * hw)
    for c in range(ch):
        out.index_copy_(0, base + c * hw, values[:, c])
    return out.view(bsz, ch, hw)


def _texel_tables(atlas: SurfaceAtlas, obj_idx: torch.Tensor, device):
    """The cached :class:`~hogan.render.atlas.ObjectTexels` of each sample and ``(B, N)`` views of
    their ``idx``, ``face`` (expanded without a copy when the batch shows one object)."""
    tabs = [atlas.object_texels(k, device) for k in obj_idx.tolist()]
    if all(t is tabs[0] for t in tabs):
        bsz = len(tabs)
        return tabs, tabs[0].idx.expand(bsz, -1), tabs[0].face.expand(bsz, -1)
    return tabs, torch.stack([t.idx for t in tabs]), torch.stack([t.face for t in tabs])


# ----------------------------------------------------------------------------------------------
# Eq. 1-3: source image -> atlas

class AtlasTexture(NamedTuple):
    """Output of :func:`source_to_atlas` (batch ``B``, atlas ``S x Wa``, ``Wa = 2 S + G``)."""

    uv_to_src: torch.Tensor   #: ``(B, S, Wa, 2)`` float32 ``T_{u<-s}`` source pixel coords, 0 on empty texels
    uv_visible: torch.Tensor  #: ``(B, 1, S, Wa)`` float32 {0, 1} ``O_{u<-s}`` (1 = visible in the source)
    uv_mask: torch.Tensor     #: ``(B, 1, S, Wa)`` float32 {0, 1}: texels that belong to a chart
    texture_u: torch.Tensor   #: ``(B, 3, S, Wa)`` float32 in [-1, 1]: ``\\hat I_u``


@torch.no_grad()
def source_to_atlas(atlas: SurfaceAtlas, src_verts: torch.Tensor, K_src: torch.Tensor, frag_src: Fragments,
                    src_image: torch.Tensor, obj_idx: torch.Tensor, object_texture: Optional[torch.Tensor] = None,
                    fill_value: float = 0.0, depth_tol: float = 0.004) -> AtlasTexture:
    """Map the source appearance into the atlas, occlusion-aware (paper Eq. 1-3).

    * Eq. 1, ``T_{u<-s}``: for each chart texel (face ``F^u``, weights ``W^u``), the source
      pixel where its surface point projects: the point is interpolated in camera space from
      the posed source mesh and projected with ``K_src`` (exact under perspective).
    * Eq. 2, ``O_{u<-s}``: that point is visible in ``frag_src`` (test in the module docs).
    * Eq. 3, ``I_u``: the source image sampled bilinearly at ``T_{u<-s}`` on visible hand texels,
      ``fill_value`` on hand texels not visible; the object chart then shows the object's known
      texture (``\\hat I_u``: the atlas' ``chart_textures[obj_idx]``, or ``object_texture``
      resampled by :func:`~hogan.render.atlas.texture_to_chart`). Texels outside the charts are 0.

    Args:
        atlas: the :class:`SurfaceAtlas`.
        src_verts: ``(B, Vtot, 3)`` float posed combined source meshes (OpenCV camera, metres).
        K_src: ``(B, 3, 3)`` source intrinsics.
        frag_src: :func:`rasterize_posed` of ``src_verts`` at the source image size.
        src_image: ``(B, 3, H, W)`` float in ``[-1, 1]``.
        obj_idx: ``(B,)`` int64 object of each sample (index into the atlas' objects).
        object_texture: optional ``(B, 3, Ht, Wt)`` float in ``[0, 1]`` replacing each sample's
            object texture (texture editing).
        fill_value: value in ``[-1, 1]`` of hand texels not visible in the source.
        depth_tol: visibility depth tolerance (metres).

    Returns:
        :class:`AtlasTexture` on ``src_image``'s device.
    """
    dims = check_tensor(src_image, "src_image", ("B", 3, "H", "W"), "float")
    bsz = dims["B"]
    check_tensor(src_verts, "src_verts", (bsz, atlas.num_verts, 3), "float")
    check_tensor(K_src, "K_src", (bsz, 3, 3), "float")
    check_tensor(obj_idx, "obj_idx", (bsz,), "int")
    if not -1.0 <= fill_value <= 1.0:
        raise ValueError(f"fill_value must be in [-1, 1], got {fill_value}")
    dev = src_image.device
    fh = atlas.num_hand_faces
    size, aw = atlas.size, atlas.width
    n_tex = size * aw
    src_verts = src_verts.to(dev, torch.float32)
    tabs, t_idx, t_face = _texel_tables(atlas, obj_idx, dev)
    # Eq. 1: texel -> surface point -> source pixel (the texel tables are cached per object).
    pts = torch.empty(bsz, t_idx.shape[1], 3, device=dev)
    for b, t in enumerate(tabs):
        _corner_sum(src_verts[b], t.corners, t.weights, out=pts[b])
        if t.padded:
            pts[b].masked_fill_(~t.valid[:, None], 0.0)
    xy_s = project(pts, K_src.to(dev))[..., :2]
    # Eq. 2: occlusion.
    vis = _visible(t_face, pts[..., 2], xy_s, frag_src, fh, depth_tol)
    # Eq. 3: warp the source appearance onto the hand texels (the first ``nh`` of every list; the
    # object chart shows the known texture below).
    nh = tabs[0].num_hand
    colour = sample_at(src_image, xy_s[:, :nh, None, :])[..., 0]  # (B, 3, nh)
    colour = torch.where(vis[:, None, :nh], colour, torch.full((), fill_value, device=dev))
    texture_u = torch.zeros(bsz, 3, n_tex, device=dev)
    texture_u.index_copy_(2, tabs[0].idx[:nh], colour)
    texture_u = texture_u.view(bsz, 3, size, aw)
    valid = t_face >= 0
    uv_to_src = torch.zeros(bsz, n_tex, 2, device=dev)
    src_xy = torch.where(valid[..., None], xy_s, torch.zeros((), device=dev)) if any(t.padded for t in tabs) else xy_s
    uv_to_src.scatter_(1, t_idx[..., None].expand(-1, -1, 2), src_xy)
    uv_vis = torch.zeros(bsz, n_tex, device=dev)
    uv_vis.scatter_(1, t_idx, vis.float())
    uv_mask = torch.stack([t.uv_mask for t in tabs])  # (B, 1, S, Wa)
    # \hat I_u: the object chart shows the known texture (paper: "replace the original object region").
    x0 = size + atlas.gap
    if object_texture is not None:
        check_tensor(object_texture, "object_texture", (bsz, 3, None, None), "float")
        chart = texture_to_chart(object_texture.to(dev).float(), size) * 2.0 - 1.0
    else:
        chart = atlas.chart_textures.to(dev)[obj_idx.to(dev)]
    # texture_u * uv_mask: only the object chart holds values outside the charts' texels.
    torch.mul(chart, uv_mask[:, :, :, x0:x0 + size], out=texture_u[:, :, :, x0:x0 + size])
    return AtlasTexture(uv_to_src=uv_to_src.view(bsz, size, aw, 2), uv_visible=uv_vis.view(bsz, 1, size, aw),
                        uv_mask=uv_mask, texture_u=texture_u)


# ----------------------------------------------------------------------------------------------
# Eq. 4-5: atlas -> image

class AtlasImage(NamedTuple):
    """Output of :func:`atlas_to_image` (batch ``B``, image ``H x W``)."""

    to_uv: torch.Tensor     #: ``(B, H, W, 2)`` float32 ``T_{t<-u}``: atlas pixel coords, 0 on background
    image: torch.Tensor     #: ``(B, C, H, W)`` coarse image ``I_t`` (range of the texture), 0 on background
    mask_hand: torch.Tensor  #: ``(B, 1, H, W)`` float32 {0, 1}: visible hand pixels
    mask_obj: torch.Tensor   #: ``(B, 1, H, W)`` float32 {0, 1}: visible object pixels


@torch.no_grad()
def atlas_to_image(atlas: SurfaceAtlas, frag: Fragments, texture_u: torch.Tensor) -> AtlasImage:
    """Render an atlas texture into a posed image (paper Eq. 4-5) with the part masks.

    * Eq. 4, ``T_{t<-u}(p) = W^t(p) . P^u(F^t(p))``: the atlas position of the surface point
      seen at pixel ``p``, the barycentric blend of its face's corner positions in the atlas
      (:attr:`SurfaceAtlas.face_corner_uv`); 0 on background pixels.
    * Eq. 5, ``I_t = Warp(T_{t<-u}, \\hat I_u)``: ``texture_u`` sampled bilinearly at
      ``T_{t<-u}`` (zero padding), 0 on background pixels.

    Args:
        atlas: the :class:`SurfaceAtlas`.
        frag: :func:`rasterize_posed` of the posed meshes (``(B, H, W)`` maps).
        texture_u: ``(B, C, S, Wa)`` float atlas texture, e.g. :attr:`AtlasTexture.texture_u`
            (``[-1, 1]``).

    Returns:
        :class:`AtlasImage` on ``texture_u``'s device; the masks are :func:`part_masks` of ``frag``.
    """
    bsz, height, width = frag.pix_to_face.shape
    check_tensor(texture_u, "texture_u", (bsz, None, atlas.size, atlas.width), "float")
    return _atlas_to_image(atlas, frag, texture_u, _covered(frag, texture_u.device))


def _atlas_to_image(atlas: SurfaceAtlas, frag: Fragments, texture_u: torch.Tensor, cov: _Covered) -> AtlasImage:
    """:func:`atlas_to_image` with the covered pixels of ``frag`` given (on ``texture_u``'s device)."""
    bsz, height, width = frag.pix_to_face.shape
    dev = texture_u.device
    cuv = atlas.face_corner_uv.to(dev).index_select(0, cov.face)  # (n, 3, 2)
    b = cov.bary
    uvc = cuv[:, 0] * b[:, 0:1] + cuv[:, 1] * b[:, 1:2] + cuv[:, 2] * b[:, 2:3]
    uv = torch.zeros(bsz * height * width, 2, dtype=uvc.dtype, device=dev).index_copy_(0, cov.pix, uvc)
    # Sample the covered pixels only, one sample at a time (0 elsewhere; grid_sample's value at a
    # position does not depend on the other positions of the grid).
    img = texture_u.new_zeros(bsz, texture_u.shape[1], height * width)
    ends = torch.bincount(cov.b, minlength=bsz).cumsum(0).tolist()
    start = 0
    for b, end in enumerate(ends):
        if end > start:
            vals = sample_at(texture_u[b:b + 1], uvc[None, start:end, None, :])[0, :, :, 0]  # (C, n_b)
            img[b].index_copy_(1, cov.q[start:end], vals)
        start = end
    img = img.view(bsz, -1, height, width)
    masks = part_masks(frag.pix_to_face, atlas.num_hand_faces)
    return AtlasImage(to_uv=uv.view(bsz, height, width, 2), image=img, mask_hand=masks.hand[:, None].float(),
                      mask_obj=masks.obj[:, None].float())


# ----------------------------------------------------------------------------------------------
# Eq. 6: topology maps

@torch.no_grad()
def topology_maps(pix_to_face: torch.Tensor, face_code: torch.Tensor) -> torch.Tensor:
    """Topology maps ``Y(p) = Bary(P^u(F(p)))`` (paper Eq. 6): each pixel's face code.

    Args:
        pix_to_face: ``(B, H, W)`` int64 face per pixel, ``-1`` on background.
        face_code: ``(F, C)`` float per-face code, normally :attr:`SurfaceAtlas.face_code`
            ``[x_c, y_c, is_hand, is_obj]`` (:func:`hogan.render.atlas.face_topology_codes`).

    Returns:
        ``(B, C, H, W)`` of ``face_code``'s dtype: ``face_code[pix_to_face]`` per pixel (constant
        over each face), 0 on background.
    """
    check_tensor(pix_to_face, "pix_to_face", ("B", "H", "W"), "int")
    check_tensor(face_code, "face_code", (None, None), "float")
    bsz, height, width = pix_to_face.shape
    return _topology(_covered_pixels(pix_to_face, None, face_code.device), face_code, bsz, height, width)


def _topology(cov: _Covered, face_code: torch.Tensor, bsz: int, height: int, width: int) -> torch.Tensor:
    """:func:`topology_maps` of the covered pixels ``cov`` (on ``face_code``'s device)."""
    return _scatter_planes(face_code.index_select(0, cov.face), cov, bsz, height * width).view(bsz, -1, height, width)


def topo_hand(topo: torch.Tensor) -> torch.Tensor:
    """Hand condition ``(B, 3, H, W)`` of a topology map ``(B, 4, H, W)``: ``[x_c, y_c, 1]`` on
    hand pixels, 0 elsewhere."""
    h = topo[:, 2:3]
    return torch.cat([topo[:, 0:2] * h, h], 1)


def topo_obj(topo: torch.Tensor) -> torch.Tensor:
    """Object condition ``(B, 3, H, W)`` of a topology map ``(B, 4, H, W)``: ``[x_c, y_c, 1]`` on
    object pixels, 0 elsewhere."""
    o = topo[:, 3:4]
    return torch.cat([topo[:, 0:2] * o, o], 1)


# ----------------------------------------------------------------------------------------------
# the direct source <- target flow

class FlowMaps(NamedTuple):
    """Output of :func:`flow_maps` (batch ``B``, target image ``H x W``)."""

    flow_src_from_tgt: torch.Tensor  #: ``(B, 2, H, W)`` float32 pixel flow ``(dx, dy)``, 0 on background
    flow_valid: torch.Tensor         #: ``(B, 1, H, W)`` float32 {0, 1}: target hand pixels visible in the source
    tgt_visible: torch.Tensor        #: ``(B, 1, H, W)`` float32 {0, 1}: target fg pixels visible in the source


@torch.no_grad()
def flow_maps(atlas: SurfaceAtlas, src_verts: torch.Tensor, K_src: torch.Tensor, frag_src: Fragments,
              frag_tgt: Fragments, depth_tol: float = 0.004) -> FlowMaps:
    """The direct source <- target flow of the hand stream, in pixels.

    Target pixel ``p`` shows the surface point on face ``F^t(p)`` with weights ``W^t(p)``; placed
    on the posed source mesh and projected with ``K_src`` it lands at ``p + flow(p)`` in the source
    (pixel-centre convention, ``flow = (dx, dy)``). The flow is 0 on target background;
    ``tgt_visible`` marks target foreground pixels whose point is visible in ``frag_src`` (test in
    the module docs), ``flow_valid`` those of them on the hand.

    Args:
        atlas: the :class:`SurfaceAtlas`.
        src_verts: ``(B, Vtot, 3)`` float posed combined source meshes (OpenCV camera, metres).
        K_src: ``(B, 3, 3)`` source intrinsics.
        frag_src, frag_tgt: :func:`rasterize_posed` of the source and target meshes.
        depth_tol: visibility depth tolerance (metres).

    Returns:
        :class:`FlowMaps` on ``frag_tgt``'s device.
    """
    bsz, height, width = frag_tgt.pix_to_face.shape
    check_tensor(src_verts, "src_verts", (bsz, atlas.num_verts, 3), "float")
    check_tensor(K_src, "K_src", (bsz, 3, 3), "float")
    return _flow_maps(atlas, src_verts, K_src, frag_src, frag_tgt, _covered(frag_tgt), depth_tol)


def _flow_maps(atlas: SurfaceAtlas, src_verts: torch.Tensor, K_src: torch.Tensor, frag_src: Fragments,
               frag_tgt: Fragments, cov: _Covered, depth_tol: float) -> FlowMaps:
    """:func:`flow_maps` with the covered target pixels ``cov`` given (on ``frag_tgt``'s device)."""
    bsz, height, width = frag_tgt.pix_to_face.shape
    dev = frag_tgt.pix_to_face.device
    fh = atlas.num_hand_faces
    hw = height * width
    src_verts = src_verts.to(dev, torch.float32)
    corners = atlas.faces.to(dev).index_select(0, cov.face).t() + cov.b[None] * src_verts.shape[1]  # (3, n)
    pts_c = _corner_sum(src_verts.reshape(-1, 3), corners, cov.bary.t()[:, :, None])  # (n, 3)
    # The projection runs on the full (B, H*W, 3) map (0 on background), as a batch matmul of one shape.
    pts = pts_c.new_zeros(bsz * hw, 3).index_copy_(0, cov.pix, pts_c).view(bsz, hw, 3)
    xy_c = project(pts, K_src.to(dev)).view(-1, 3).index_select(0, cov.pix)[:, :2]
    base = pixel_grid(height, width, device=dev).view(-1, 2).index_select(0, cov.q)
    flow = _scatter_planes(xy_c - base, cov, bsz, hw)
    vis = _visible(cov.face, pts_c[:, 2], xy_c, frag_src, fh, depth_tol, batch=cov.b)
    fg_vis = torch.zeros(bsz * hw, device=dev).index_copy_(0, cov.pix, vis.float())
    flow_vis = torch.zeros(bsz * hw, device=dev).index_copy_(0, cov.pix, (vis & (cov.face < fh)).float())
    return FlowMaps(flow_src_from_tgt=flow.view(bsz, 2, height, width), flow_valid=flow_vis.view(bsz, 1, height, width),
                    tgt_visible=fg_vis.view(bsz, 1, height, width))


# ----------------------------------------------------------------------------------------------
# all maps of a batch

@dataclass(frozen=True)
class SurfaceMaps:
    """Output of :func:`build_surface_maps` (shapes for batch ``B``, image ``H x W``, atlas
    ``S x Wa`` with ``Wa = 2 S + G``). Images are float in ``[-1, 1]``, masks float in ``{0, 1}``.

    Attributes:
        uv_to_src: ``(B, S, Wa, 2)`` ``T_{u<-s}`` (Eq. 1), source-image pixel coordinates of each
            texel's surface point (0 for empty texels).
        uv_visible: ``(B, 1, S, Wa)`` ``O_{u<-s}`` (Eq. 2) as a visibility mask (1 = visible in the source).
        uv_mask: ``(B, 1, S, Wa)`` texels that belong to a chart.
        texture_u: ``(B, 3, S, Wa)`` ``\\hat I_u`` (Eq. 3 with the object chart replaced by the
            known texture); hand texels not visible in the source hold ``fill_value``; empty texels 0.
        tgt_to_uv, src_to_uv: ``(B, H, W, 2)`` ``T_{t<-u}`` / ``T_{s<-u}`` (Eq. 4), atlas pixel
            coordinates of each image pixel's surface point (0 on background).
        coarse_tgt, coarse_src: ``(B, 3, H, W)`` coarse renderings (Eq. 5), 0 on background.
        topo_tgt, topo_src: ``(B, 4, H, W)`` topology maps (Eq. 6) ``[x_c, y_c, is_hand, is_obj]``.
        flow_src_from_tgt: ``(B, 2, H, W)`` pixels, see :func:`flow_maps`.
        flow_valid: ``(B, 1, H, W)`` target hand pixels visible in the source.
        tgt_visible: ``(B, 1, H, W)`` target foreground (hand or object) pixels whose surface
            point is visible in the source (same test as ``flow_valid``, both parts).
        mask_hand_src, mask_obj_src, mask_hand_tgt, mask_obj_tgt: ``(B, 1, H, W)`` visible hand /
            object pixels (:func:`part_masks`).
        frag_src, frag_tgt: the two rasterizations.
    """

    uv_to_src: torch.Tensor
    uv_visible: torch.Tensor
    uv_mask: torch.Tensor
    texture_u: torch.Tensor
    tgt_to_uv: torch.Tensor
    src_to_uv: torch.Tensor
    coarse_tgt: torch.Tensor
    coarse_src: torch.Tensor
    topo_tgt: torch.Tensor
    topo_src: torch.Tensor
    flow_src_from_tgt: torch.Tensor
    flow_valid: torch.Tensor
    tgt_visible: torch.Tensor
    mask_hand_src: torch.Tensor
    mask_obj_src: torch.Tensor
    mask_hand_tgt: torch.Tensor
    mask_obj_tgt: torch.Tensor
    frag_src: Fragments
    frag_tgt: Fragments

    #: :func:`topo_hand` (kept as a static method for existing callers).
    topo_hand = staticmethod(topo_hand)
    #: :func:`topo_obj` (kept as a static method for existing callers).
    topo_obj = staticmethod(topo_obj)

    @property
    def mask_fg_src(self) -> torch.Tensor:
        return torch.maximum(self.mask_hand_src, self.mask_obj_src)

    @property
    def mask_fg_tgt(self) -> torch.Tensor:
        return torch.maximum(self.mask_hand_tgt, self.mask_obj_tgt)

    def to(self, device) -> "SurfaceMaps":
        vals = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, Fragments):
                v = Fragments(v.pix_to_face.to(device), v.bary.to(device), v.zbuf.to(device))
            else:
                v = v.to(device)
            vals[f.name] = v
        return SurfaceMaps(**vals)


def build_surface_maps(
    atlas: SurfaceAtlas,
    src_verts: torch.Tensor,
    tgt_verts: torch.Tensor,
    K_src: torch.Tensor,
    K_tgt: torch.Tensor,
    src_image: torch.Tensor,
    obj_idx: torch.Tensor,
    object_texture: Optional[torch.Tensor] = None,
    fill_value: float = 0.0,
    depth_tol: float = 0.004,
) -> SurfaceMaps:
    """Build the unified-surface-space maps for a batch of source/target pairs (no gradients).

    Rasterizes both poses (:func:`rasterize_posed`), then :func:`source_to_atlas` (Eq. 1-3),
    :func:`atlas_to_image` for the target and the source pose (Eq. 4-5; the source one feeds the
    reconstruction branch), :func:`topology_maps` for both (Eq. 6) and :func:`flow_maps`.

    Args:
        atlas: the :class:`SurfaceAtlas` whose combined mesh the vertices belong to.
        src_verts, tgt_verts: ``(B, Vtot, 3)`` float, posed combined meshes in the source and
            target cameras (OpenCV frame, metres; see :meth:`SurfaceAtlas.combine_vertices`).
        K_src, K_tgt: ``(B, 3, 3)`` OpenCV intrinsics of the source and target images.
        src_image: ``(B, 3, H, W)`` float in ``[-1, 1]``; sets the output size ``H x W``.
        obj_idx: ``(B,)`` int64 object of each sample (index into the atlas' objects).
        object_texture: optional ``(B, 3, Ht, Wt)`` float in ``[0, 1]`` replacing each sample's
            object texture (texture editing); resampled into the object chart.
        fill_value: value in ``[-1, 1]`` of hand texels not visible in the source.
        depth_tol: depth tolerance (metres) of the visibility test (see module docs).

    Returns:
        :class:`SurfaceMaps` on ``src_image``'s device.
    """
    dims = check_tensor(src_image, "src_image", ("B", 3, "H", "W"), "float")
    bsz, height, width = dims["B"], dims["H"], dims["W"]
    check_tensor(src_verts, "src_verts", (bsz, atlas.num_verts, 3), "float")
    check_tensor(tgt_verts, "tgt_verts", (bsz, atlas.num_verts, 3), "float")
    check_tensor(K_src, "K_src", (bsz, 3, 3), "float")
    check_tensor(K_tgt, "K_tgt", (bsz, 3, 3), "float")
    check_tensor(obj_idx, "obj_idx", (bsz,), "int")
    if not -1.0 <= fill_value <= 1.0:
        raise ValueError(f"fill_value must be in [-1, 1], got {fill_value}")
    dev = src_image.device
    with torch.no_grad():
        src_verts = src_verts.to(dev, torch.float32)
        tgt_verts = tgt_verts.to(dev, torch.float32)
        K_src, K_tgt = K_src.to(dev), K_tgt.to(dev)
        if src_verts.device.type == "cpu":  # two cache-sized calls are faster on the CPU
            frag_s = rasterize_posed(atlas, src_verts, K_src, (height, width))
            frag_t = rasterize_posed(atlas, tgt_verts, K_tgt, (height, width))
        else:  # one call for both poses (the same values: the faces of each sample are independent)
            both = rasterize_posed(atlas, torch.cat([src_verts, tgt_verts]), torch.cat([K_src, K_tgt]), (height, width))
            frag_s = Fragments(both.pix_to_face[:bsz], both.bary[:bsz], both.zbuf[:bsz])
            frag_t = Fragments(both.pix_to_face[bsz:], both.bary[bsz:], both.zbuf[bsz:])
        tex = source_to_atlas(atlas, src_verts, K_src, frag_s, src_image, obj_idx, object_texture=object_texture,
                              fill_value=fill_value, depth_tol=depth_tol)
        cov_s, cov_t = _covered(frag_s), _covered(frag_t)
        tgt = _atlas_to_image(atlas, frag_t, tex.texture_u, cov_t)
        src = _atlas_to_image(atlas, frag_s, tex.texture_u, cov_s)
        code = atlas.face_code.to(dev)
        flow = _flow_maps(atlas, src_verts, K_src, frag_s, frag_t, cov_t, depth_tol)
        topo_t = _topology(cov_t, code, bsz, height, width)
        topo_s = _topology(cov_s, code, bsz, height, width)
    return SurfaceMaps(
        uv_to_src=tex.uv_to_src,
        uv_visible=tex.uv_visible,
        uv_mask=tex.uv_mask,
        texture_u=tex.texture_u,
        tgt_to_uv=tgt.to_uv,
        src_to_uv=src.to_uv,
        coarse_tgt=tgt.image,
        coarse_src=src.image,
        topo_tgt=topo_t,
        topo_src=topo_s,
        flow_src_from_tgt=flow.flow_src_from_tgt,
        flow_valid=flow.flow_valid,
        tgt_visible=flow.tgt_visible,
        mask_hand_src=src.mask_hand,
        mask_obj_src=src.mask_obj,
        mask_hand_tgt=tgt.mask_hand,
        mask_obj_tgt=tgt.mask_obj,
        frag_src=frag_s,
        frag_tgt=frag_t,
    )
