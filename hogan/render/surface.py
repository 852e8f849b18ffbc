"""The unified UV surface space (paper Eq. 1-6): atlas, occlusion-aware texture, coarse target.

The *atlas* is one image of size ``(S, 2 S + G)``: the hand's UV chart in columns ``[0, S)``, a
gap of ``G`` empty columns, the object's UV chart in ``[S + G, 2 S + G)``. A UV coordinate
``(u, v)`` (OBJ convention, origin bottom-left, ``v`` up) of the hand maps to atlas pixel
coordinates ``(u S, (1 - v) S)``, of the object to ``(S + G + u S, (1 - v) S)`` (continuous pixel
coordinates, centre of texel ``(i, j)`` at ``(j + 0.5, i + 0.5)``, as everywhere in
:mod:`hogan.render`). Rasterizing the charts gives, per texel, the face ``F^u`` and the
barycentric weights ``W^u`` of the surface point it stands for.

The posed mesh that goes with an atlas has the vertices ``[hand (Vh) | object 0 | object 1 |
...]`` and faces ``[hand (Fh) | object 0 | ...]`` (:attr:`SurfaceAtlas.faces`). Several objects
can share one atlas; each sample of a batch names its object with ``obj_idx`` and the vertices of
the other objects are ignored (see :meth:`SurfaceAtlas.combine_vertices`). Hand and object are
rasterized together, so mutual occlusion comes from the z-buffer.

Per batch, :func:`build_surface_maps` computes from posed source/target meshes (camera space,
OpenCV frame), intrinsics and the source image:

* ``T_{u<-s}`` (``uv_to_src``): for each texel, the source-image pixel where its surface point
  projects (Eq. 1; the 3D point is interpolated in camera space and projected, so it is exact
  under perspective);
* ``O_{u<-s}`` (``uv_visible``, Eq. 2): 1 where that point is visible in the source. The test is
  the face-index test of the paper with a small tolerance: the texel's face is the face seen at
  the source pixel containing the projection, *or* the face seen there belongs to the same part
  (hand / object) and its depth at the pixel centre is within ``depth_tol`` of the texel's depth
  (faces smaller than a pixel never win a pixel centre, so the exact test alone would mark them
  occluded);
* ``I_u`` (``texture_u``, Eq. 3): the source appearance of visible texels, ``fill_value``
  elsewhere, with the object chart replaced by the object's known texture;
* ``T_{t<-u}`` (``tgt_to_uv``, Eq. 4) and the coarse target ``I_t`` (``coarse_tgt``, Eq. 5) (the
  same for the source pose, for the reconstruction branch);
* topology maps ``Y`` (Eq. 6): per-face constants from the face's true centroid in its chart
  ``(u_c, v_c)`` plus a part code, as ``topo = [u_c, v_c, is_hand, is_obj]`` (background all
  zero), separable into the hand and object condition maps;
* ``flow_src_from_tgt``: the direct source<-target flow in *pixels* (``(dx, dy)``): target pixel
  ``p`` shows a surface point that projects to ``p + flow`` in the source; zero where the target
  pixel is background; ``flow_valid`` marks target *hand* pixels whose point is visible in the
  source;
* masks ``mask_hand``, ``mask_obj``, ``mask_fg`` for both poses (visible hand / object pixels).

Every resampling goes through :func:`hogan.render.warp.sample_at` (``grid_sample``,
``align_corners=False``, bilinear, zero padding).
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Optional, Sequence

import torch

from hogan.render.camera import project
from hogan.render.raster import Fragments, rasterize
from hogan.render.warp import pixel_grid, sample_at
from hogan.utils.checks import check_tensor

__all__ = ["AtlasPart", "SurfaceAtlas", "SurfaceMaps", "build_surface_maps"]


@dataclass(frozen=True)
class AtlasPart:
    """One mesh part with its UV chart.

    Attributes:
        faces: ``(F, 3)`` int64 vertex indices into the part's own vertices.
        uvs: ``(T, 2)`` float in ``[0, 1]``, OBJ convention (origin bottom-left, v up).
        face_uvs: ``(F, 3)`` int64 indices into ``uvs`` (UVs are indexed separately from vertices).
        num_verts: number of vertices of the part.
        texture: optional ``(3, Ht, Wt)`` float in ``[0, 1]`` (row 0 = top, i.e. ``v = 1``);
            required for objects.
        name: label used in error messages.
    """

    faces: torch.Tensor
    uvs: torch.Tensor
    face_uvs: torch.Tensor
    num_verts: int
    texture: Optional[torch.Tensor] = None
    name: str = "part"

    def __post_init__(self):
        check_tensor(self.faces, f"{self.name}.faces", ("F", 3), "int")
        dims = check_tensor(self.face_uvs, f"{self.name}.face_uvs", (self.faces.shape[0], 3), "int")
        check_tensor(self.uvs, f"{self.name}.uvs", (None, 2), "float")
        if self.faces.numel() and (int(self.faces.min()) < 0 or int(self.faces.max()) >= self.num_verts):
            raise ValueError(f"{self.name}.faces must index [0, {self.num_verts}), got "
                             f"[{int(self.faces.min())}, {int(self.faces.max())}]")
        if self.face_uvs.numel() and (int(self.face_uvs.min()) < 0 or int(self.face_uvs.max()) >= self.uvs.shape[0]):
            raise ValueError(f"{self.name}.face_uvs must index [0, {self.uvs.shape[0]})")
        if self.uvs.numel() and (float(self.uvs.min()) < 0 or float(self.uvs.max()) > 1):
            raise ValueError(f"{self.name}.uvs must lie in [0, 1], got [{float(self.uvs.min())}, {float(self.uvs.max())}]")
        if self.texture is not None:
            check_tensor(self.texture, f"{self.name}.texture", (3, None, None), "float")
        del dims


class SurfaceAtlas:
    """The unified surface space of a hand and one or more objects (see the module docs).

    Args:
        hand: the hand part (its ``texture`` is ignored: the hand's appearance comes from the
            source image).
        objects: one :class:`AtlasPart` per object, each with a ``texture``.
        size: chart size ``S`` in texels (each chart is ``S x S``).
        gap: empty columns ``G`` between the charts (default ``max(2, S // 16)``).
        device: where the atlas tensors live.

    Attributes:
        faces: ``(Fh + sum Fo, 3)`` int64 faces of the combined mesh.
        num_hand_faces, num_hand_verts, obj_vert_offsets, obj_face_offsets: layout of the
            combined mesh.
        face_corner_uv: ``(Ftot, 3, 2)`` atlas pixel coordinates of each face's corners.
        face_code: ``(Ftot, 4)`` topology code ``[u_c, v_c, is_hand, is_obj]``.
        chart_textures: ``(K, 3, S, S)`` each object's texture resampled into its chart, in
            ``[-1, 1]``.
    """

    def __init__(self, hand: AtlasPart, objects: Sequence[AtlasPart], size: int = 128,
                 gap: Optional[int] = None, device=None):
        if not objects:
            raise ValueError("SurfaceAtlas needs at least one object part")
        for o in objects:
            if o.texture is None:
                raise ValueError(f"object part {o.name!r} has no texture; objects need their known texture")
        self.size = int(size)
        self.gap = max(2, self.size // 16) if gap is None else int(gap)
        self.width = 2 * self.size + self.gap
        dev = torch.device(device) if device is not None else hand.faces.device
        self.device = dev
        self.num_objects = len(objects)
        self.object_names = [o.name for o in objects]
        self.num_hand_verts = hand.num_verts
        self.num_hand_faces = hand.faces.shape[0]
        vo, fo = [], []
        nv, nf = hand.num_verts, hand.faces.shape[0]
        faces = [hand.faces.long().to(dev)]
        for o in objects:
            vo.append(nv)
            fo.append(nf)
            faces.append(o.faces.long().to(dev) + nv)
            nv += o.num_verts
            nf += o.faces.shape[0]
        self.obj_vert_offsets = vo + [nv]
        self.obj_face_offsets = fo + [nf]
        self.num_verts = nv
        self.faces = torch.cat(faces)
        s = float(self.size)

        def chart_xy(part, x_off):
            uv = part.uvs.to(dev, torch.float32)
            return torch.stack([uv[:, 0] * s + x_off, (1.0 - uv[:, 1]) * s], -1)

        corner = [chart_xy(hand, 0.0)[hand.face_uvs.long().to(dev)]]
        code_parts = []
        hc = corner[0].mean(1) / s
        code_parts.append(torch.cat([hc, torch.ones_like(hc[:, :1]), torch.zeros_like(hc[:, :1])], 1))
        x_obj = float(self.size + self.gap)
        # Per-object texel tables of the object chart.
        self._obj_tex_face, self._obj_tex_bary, self._obj_tex_idx = [], [], []
        charts = []
        for k, o in enumerate(objects):
            cxy = chart_xy(o, x_obj)[o.face_uvs.long().to(dev)]
            corner.append(cxy)
            oc = (cxy.mean(1) - torch.tensor([x_obj, 0.0], device=dev)) / s
            code_parts.append(torch.cat([oc, torch.zeros_like(oc[:, :1]), torch.ones_like(oc[:, :1])], 1))
            tex = o.texture.to(dev, torch.float32)[None]
            grid = pixel_grid(self.size, self.size, device=dev)  # chart texel centres
            # Chart texel (x, y) shows uv (x / S, 1 - y / S) -> texture pixel (u Wt, (1 - v) Ht).
            scale = torch.tensor([tex.shape[3] / s, tex.shape[2] / s], device=dev)
            charts.append(sample_at(tex, (grid * scale)[None], padding_mode="border")[0] * 2.0 - 1.0)
        self.face_corner_uv = torch.cat(corner)
        self.face_code = torch.cat(code_parts)
        self.chart_textures = torch.stack(charts)
        self._build_texel_tables(hand, objects)

    def _raster_chart(self, corner_xy: torch.Tensor, width: int) -> Fragments:
        nf = corner_xy.shape[0]
        verts = torch.cat([corner_xy.reshape(-1, 2), torch.ones(nf * 3, 1, device=corner_xy.device)], 1)[None]
        faces = torch.arange(nf * 3, device=corner_xy.device).view(nf, 3)
        return rasterize(verts, faces, (self.size, width), perspective_correct=False)

    def _build_texel_tables(self, hand: AtlasPart, objects: Sequence[AtlasPart]) -> None:
        fh = self.num_hand_faces
        hand_frag = self._raster_chart(self.face_corner_uv[:fh], self.size)
        m = hand_frag.pix_to_face[0] >= 0
        flat = torch.nonzero(m.reshape(-1)).squeeze(1)
        self._hand_tex_idx = (flat // self.size) * self.width + flat % self.size
        self._hand_tex_face = hand_frag.pix_to_face[0][m]
        self._hand_tex_bary = hand_frag.bary[0][m]
        tabs = []
        x_obj = self.size + self.gap
        for k in range(len(objects)):
            f0, f1 = self.obj_face_offsets[k], self.obj_face_offsets[k + 1]
            cxy = self.face_corner_uv[f0:f1] - torch.tensor([float(x_obj), 0.0], device=self.device)
            frag = self._raster_chart(cxy, self.size)
            mk = frag.pix_to_face[0] >= 0
            flat = torch.nonzero(mk.reshape(-1)).squeeze(1)
            idx = (flat // self.size) * self.width + flat % self.size + x_obj
            tabs.append((idx, frag.pix_to_face[0][mk] + f0, frag.bary[0][mk]))
        n_max = max(t[0].numel() for t in tabs)
        dev = self.device
        self._obj_tex_idx = torch.zeros(len(tabs), n_max, dtype=torch.long, device=dev)
        self._obj_tex_face = torch.full((len(tabs), n_max), -1, dtype=torch.long, device=dev)
        self._obj_tex_bary = torch.zeros(len(tabs), n_max, 3, device=dev)
        for k, (idx, face, bary) in enumerate(tabs):
            n = idx.numel()
            self._obj_tex_idx[k, :n] = idx
            self._obj_tex_face[k, :n] = face
            self._obj_tex_bary[k, :n] = bary

    @property
    def num_faces(self) -> int:
        return self.faces.shape[0]

    def texel_tables(self, obj_idx: torch.Tensor):
        """Per-sample chart texels: ``(idx (B, N), face (B, N), bary (B, N, 3))``.

        ``idx`` is the flat atlas index ``row * width + col``; padding entries have ``face = -1``.
        """
        bsz = obj_idx.shape[0]
        hi = self._hand_tex_idx[None].expand(bsz, -1)
        hf = self._hand_tex_face[None].expand(bsz, -1)
        hb = self._hand_tex_bary[None].expand(bsz, -1, -1)
        return (torch.cat([hi, self._obj_tex_idx[obj_idx]], 1),
                torch.cat([hf, self._obj_tex_face[obj_idx]], 1),
                torch.cat([hb, self._obj_tex_bary[obj_idx]], 1))

    def face_index_map(self, obj_idx: int = 0) -> torch.Tensor:
        """``F^u`` for one object: ``(S, 2S + G)`` int64 face index of each texel, ``-1`` empty."""
        out = torch.full((self.size * self.width,), -1, dtype=torch.long, device=self.device)
        idx, face, _ = self.texel_tables(torch.tensor([obj_idx], device=self.device))
        keep = face[0] >= 0
        out[idx[0][keep]] = face[0][keep]
        return out.view(self.size, self.width)

    def hand_chart_points(self, hand_verts: torch.Tensor):
        """Surface point of every hand-chart texel for one hand mesh.

        Args:
            hand_verts: ``(Vh, 3)`` vertices (any frame, e.g. the rest pose).

        Returns:
            ``(points (S, S, 3), mask (S, S) bool)``: the interpolated position of each texel of
            the hand chart (columns ``[0, S)`` of the atlas) and which texels the chart covers.
        """
        check_tensor(hand_verts, "hand_verts", (self.num_hand_verts, 3), "float")
        v = hand_verts.to(self.device, torch.float32)
        corners = v[self.faces[self._hand_tex_face]]  # (N, 3, 3)
        pts = (corners * self._hand_tex_bary[..., None]).sum(1)
        out = torch.zeros(self.size * self.size, 3, device=self.device)
        rows, cols = self._hand_tex_idx // self.width, self._hand_tex_idx % self.width
        flat = rows * self.size + cols
        out[flat] = pts
        mask = torch.zeros(self.size * self.size, dtype=torch.bool, device=self.device)
        mask[flat] = True
        return out.view(self.size, self.size, 3), mask.view(self.size, self.size)

    def combine_vertices(self, hand_verts: torch.Tensor, obj_verts: Sequence[torch.Tensor],
                         obj_idx: torch.Tensor) -> torch.Tensor:
        """Assemble the combined vertex tensor ``(B, Vtot, 3)`` of the atlas mesh.

        Args:
            hand_verts: ``(B, Vh, 3)`` camera-space hand vertices.
            obj_verts: for each sample ``b``, the ``(V_k, 3)`` camera-space vertices of its
                object ``k = obj_idx[b]``.
            obj_idx: ``(B,)`` int64 object index of each sample.

        The vertices of the objects a sample does not use are NaN, so their faces are skipped.
        """
        bsz = hand_verts.shape[0]
        check_tensor(hand_verts, "hand_verts", (bsz, self.num_hand_verts, 3), "float")
        check_tensor(obj_idx, "obj_idx", (bsz,), "int")
        if len(obj_verts) != bsz:
            raise ValueError(f"obj_verts must have one entry per sample ({bsz}), got {len(obj_verts)}")
        out = torch.full((bsz, self.num_verts, 3), float("nan"), dtype=hand_verts.dtype, device=hand_verts.device)
        out[:, :self.num_hand_verts] = hand_verts
        for b in range(bsz):
            k = int(obj_idx[b])
            if not 0 <= k < self.num_objects:
                raise ValueError(f"obj_idx[{b}] = {k} is not in [0, {self.num_objects})")
            v0, v1 = self.obj_vert_offsets[k], self.obj_vert_offsets[k + 1]
            check_tensor(obj_verts[b], f"obj_verts[{b}]", (v1 - v0, 3), "float")
            out[b, v0:v1] = obj_verts[b].to(out.dtype)
        return out


@dataclass(frozen=True)
class SurfaceMaps:
    """Output of :func:`build_surface_maps` (shapes for batch ``B``, image ``H x W``, atlas
    ``S x Wa`` with ``Wa = 2 S + G``). Images are float in ``[-1, 1]``, masks float in ``{0, 1}``.

    Attributes:
        uv_to_src: ``(B, S, Wa, 2)`` ``T_{u<-s}``, source-image pixel coordinates of each texel's
            surface point (0 for empty texels).
        uv_visible: ``(B, 1, S, Wa)`` ``O_{u<-s}`` as a visibility mask (1 = visible in the source).
        uv_mask: ``(B, 1, S, Wa)`` texels that belong to a chart.
        texture_u: ``(B, 3, S, Wa)`` ``I_u`` with the object chart replaced by the known texture;
            hand texels not visible in the source hold ``fill_value``; empty texels 0.
        tgt_to_uv, src_to_uv: ``(B, H, W, 2)`` ``T_{t<-u}`` / ``T_{s<-u}``, atlas pixel coordinates
            of each image pixel's surface point (0 on background).
        coarse_tgt, coarse_src: ``(B, 3, H, W)`` coarse renderings (Eq. 5), 0 on background.
        topo_tgt, topo_src: ``(B, 4, H, W)`` topology maps ``[u_c, v_c, is_hand, is_obj]``.
        flow_src_from_tgt: ``(B, 2, H, W)`` pixels, see the module docs.
        flow_valid: ``(B, 1, H, W)`` target hand pixels visible in the source.
        tgt_visible: ``(B, 1, H, W)`` target foreground (hand or object) pixels whose surface
            point is visible in the source (same test as ``flow_valid``, both parts).
        mask_hand_src, mask_obj_src, mask_hand_tgt, mask_obj_tgt: ``(B, 1, H, W)``.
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

    @property
    def mask_fg_src(self) -> torch.Tensor:
        return torch.maximum(self.mask_hand_src, self.mask_obj_src)

    @property
    def mask_fg_tgt(self) -> torch.Tensor:
        return torch.maximum(self.mask_hand_tgt, self.mask_obj_tgt)

    @staticmethod
    def topo_hand(topo: torch.Tensor) -> torch.Tensor:
        """Hand condition ``(B, 3, H, W)``: ``[u_c, v_c, 1]`` on hand pixels, 0 elsewhere."""
        h = topo[:, 2:3]
        return torch.cat([topo[:, 0:2] * h, h], 1)

    @staticmethod
    def topo_obj(topo: torch.Tensor) -> torch.Tensor:
        """Object condition ``(B, 3, H, W)``: ``[u_c, v_c, 1]`` on object pixels, 0 elsewhere."""
        o = topo[:, 3:4]
        return torch.cat([topo[:, 0:2] * o, o], 1)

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


def _gather_pixels(img_flat: torch.Tensor, xy: torch.Tensor, height: int, width: int):
    """Value of a per-pixel map ``(B, H*W[, C])`` at the pixel containing ``xy (B, N, 2)``.

    Returns ``(values (B, N[, C]), inside (B, N) bool)``; outside the image the value is that of
    pixel 0 and ``inside`` is False.
    """
    j = torch.floor(xy[..., 0]).long()
    i = torch.floor(xy[..., 1]).long()
    inside = (j >= 0) & (j < width) & (i >= 0) & (i < height)
    lin = torch.where(inside, i * width + j, torch.zeros_like(i))
    if img_flat.dim() == 2:
        return torch.gather(img_flat, 1, lin), inside
    return torch.gather(img_flat, 1, lin[..., None].expand(-1, -1, img_flat.shape[2])), inside


def _visible(face: torch.Tensor, z: torch.Tensor, xy: torch.Tensor, frag: Fragments, num_hand_faces: int,
             depth_tol: float) -> torch.Tensor:
    """Visibility of surface points (face ``(B, N)``, depth ``z``, projection ``xy``) in ``frag``."""
    bsz, height, width = frag.pix_to_face.shape
    seen, inside = _gather_pixels(frag.pix_to_face.reshape(bsz, -1), xy, height, width)
    zseen, _ = _gather_pixels(frag.zbuf.reshape(bsz, -1), xy, height, width)
    same = seen == face
    same_part = (seen >= 0) & ((seen < num_hand_faces) == (face < num_hand_faces))
    near = (z - zseen).abs() <= depth_tol
    return inside & (face >= 0) & (same | (same_part & near))


def _surface_points(verts: torch.Tensor, faces: torch.Tensor, face: torch.Tensor, bary: torch.Tensor):
    """Camera-space points ``sum_k bary_k V[faces[face, k]]``: ``(B, N, 3)`` (0 where face < 0)."""
    corners = faces[face.clamp_min(0)]  # (B, N, 3)
    out = None
    for k in range(3):  # explicit corner sum: a strided reduction over a size-3 axis is slow on CPU
        vk = torch.gather(verts, 1, corners[..., k:k + 1].expand(-1, -1, 3))
        term = vk * bary[..., k:k + 1]
        out = term if out is None else out.add_(term)
    return out * (face >= 0)[..., None].to(out.dtype)


def _pixel_tables(frag: Fragments):
    """Covered pixels of a rasterization: ``(face (B, HW), bary (B, HW, 3))`` (face -1 empty)."""
    bsz = frag.pix_to_face.shape[0]
    return frag.pix_to_face.reshape(bsz, -1), frag.bary.reshape(bsz, -1, 3)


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
        :class:`SurfaceMaps`.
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
    faces = atlas.faces.to(dev)
    fh = atlas.num_hand_faces
    size, aw = atlas.size, atlas.width
    with torch.no_grad():
        src_verts = src_verts.to(dev, torch.float32)
        tgt_verts = tgt_verts.to(dev, torch.float32)
        scr_s = project(src_verts, K_src.to(dev))
        scr_t = project(tgt_verts, K_tgt.to(dev))
        frag_s = rasterize(scr_s, faces, (height, width))
        frag_t = rasterize(scr_t, faces, (height, width))

        # --- source image -> atlas (Eq. 1-3) -------------------------------------------------
        t_idx, t_face, t_bary = atlas.texel_tables(obj_idx.to(dev))
        pts = _surface_points(src_verts, faces, t_face, t_bary)  # (B, N, 3) camera space
        xy_s = project(pts, K_src.to(dev))[..., :2]
        vis = _visible(t_face, pts[..., 2], xy_s, frag_s, fh, depth_tol)
        colour = sample_at(src_image, xy_s[:, :, None, :])[..., 0].transpose(1, 2)  # (B, N, 3)
        hand_tex = t_face < fh
        fill = torch.full_like(colour, fill_value)
        colour = torch.where((vis & hand_tex)[..., None], colour, fill)
        valid = t_face >= 0
        n_tex = size * aw
        flat_idx = torch.where(valid, t_idx, torch.full_like(t_idx, n_tex))  # padding -> dump slot
        texture_u = torch.zeros(bsz, n_tex + 1, 3, device=dev)
        texture_u.scatter_(1, flat_idx[..., None].expand(-1, -1, 3), colour)
        uv_to_src = torch.zeros(bsz, n_tex + 1, 2, device=dev)
        uv_to_src.scatter_(1, flat_idx[..., None].expand(-1, -1, 2), torch.where(valid[..., None], xy_s, torch.zeros_like(xy_s)))
        uv_vis = torch.zeros(bsz, n_tex + 1, device=dev)
        uv_vis.scatter_(1, flat_idx, vis.float())
        uv_mask = torch.zeros(bsz, n_tex + 1, device=dev)
        uv_mask.scatter_(1, flat_idx, valid.float())
        texture_u = texture_u[:, :n_tex].view(bsz, size, aw, 3).permute(0, 3, 1, 2).contiguous()
        # The object chart shows the known texture (paper: "replace the original object region").
        x0 = size + atlas.gap
        if object_texture is not None:
            check_tensor(object_texture, "object_texture", (bsz, 3, None, None), "float")
            grid = pixel_grid(size, size, device=dev)
            scale = torch.tensor([object_texture.shape[3] / size, object_texture.shape[2] / size], device=dev)
            chart = sample_at(object_texture.to(dev).float(), (grid * scale)[None].expand(bsz, -1, -1, -1),
                              padding_mode="border") * 2.0 - 1.0
        else:
            chart = atlas.chart_textures.to(dev)[obj_idx.to(dev)]
        texture_u[:, :, :, x0:x0 + size] = chart
        uv_mask = uv_mask[:, :n_tex].view(bsz, 1, size, aw)
        texture_u = texture_u * uv_mask

        # --- atlas -> images (Eq. 4-6) -------------------------------------------------------
        corner_uv = atlas.face_corner_uv.to(dev)
        code = atlas.face_code.to(dev)

        def from_atlas(frag: Fragments):
            face, bary = _pixel_tables(frag)
            fc = face.clamp_min(0)
            cuv = corner_uv[fc]  # (B, HW, 3, 2)
            uv = cuv[:, :, 0] * bary[..., 0:1] + cuv[:, :, 1] * bary[..., 1:2] + cuv[:, :, 2] * bary[..., 2:3]
            fg = (face >= 0)[..., None]
            uv = uv * fg.to(uv.dtype)  # atlas pixel coords, 0 on background
            img = sample_at(texture_u, uv.view(bsz, height, width, 2))
            img = img * fg.view(bsz, 1, height, width).to(img.dtype)
            topo = torch.where(fg, code[fc], torch.zeros(1, device=dev)).view(bsz, height, width, 4).permute(0, 3, 1, 2)
            hand = ((face >= 0) & (face < fh)).view(bsz, 1, height, width).float()
            obj = (face >= fh).view(bsz, 1, height, width).float()
            return uv.view(bsz, height, width, 2), img, topo.contiguous(), hand, obj

        tgt_to_uv, coarse_tgt, topo_tgt, hand_t, obj_t = from_atlas(frag_t)
        src_to_uv, coarse_src, topo_src, hand_s, obj_s = from_atlas(frag_s)

        # --- direct source <- target flow ----------------------------------------------------
        face_t, bary_t = _pixel_tables(frag_t)
        pts_t_in_src = _surface_points(src_verts, faces, face_t, bary_t)
        xy_src = project(pts_t_in_src, K_src.to(dev))[..., :2]
        base = pixel_grid(height, width, device=dev).view(1, -1, 2)
        fg_t = (face_t >= 0)[..., None]
        flow = torch.where(fg_t, xy_src - base, torch.zeros_like(xy_src))
        fg_vis = _visible(face_t, pts_t_in_src[..., 2], xy_src, frag_s, fh, depth_tol)
        flow_vis = fg_vis & (face_t < fh)
        flow = flow.view(bsz, height, width, 2).permute(0, 3, 1, 2).contiguous()
        flow_valid = flow_vis.view(bsz, 1, height, width).float()

    return SurfaceMaps(
        uv_to_src=uv_to_src[:, :n_tex].view(bsz, size, aw, 2),
        uv_visible=uv_vis[:, :n_tex].view(bsz, 1, size, aw),
        uv_mask=uv_mask,
        texture_u=texture_u,
        tgt_to_uv=tgt_to_uv,
        src_to_uv=src_to_uv,
        coarse_tgt=coarse_tgt,
        coarse_src=coarse_src,
        topo_tgt=topo_tgt,
        topo_src=topo_src,
        flow_src_from_tgt=flow,
        flow_valid=flow_valid,
        tgt_visible=fg_vis.view(bsz, 1, height, width).float(),
        mask_hand_src=hand_s,
        mask_obj_src=obj_s,
        mask_hand_tgt=hand_t,
        mask_obj_tgt=obj_t,
        frag_src=frag_s,
        frag_tgt=frag_t,
    )
