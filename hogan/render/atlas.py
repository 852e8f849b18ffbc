"""The unified UV surface space ``u`` itself: mesh parts with UV charts, and their atlas.

This module holds what does not depend on a pose: the layout of the atlas, which face every
texel belongs to (``F^u``, ``W^u`` of paper Eq. 1), the atlas position of every face corner
(``P^u`` of Eq. 4), each face's topology code (the barycentre ``Bary(P^u(f))`` of Eq. 6) and
the objects' known textures resampled into their charts (the ``\\hat I_u`` replacement after
Eq. 3). The per-batch maps between source, atlas and target are in :mod:`hogan.render.surface`.

Layout. The atlas is one image of size ``(S, 2 S + G)``: the hand's UV chart in columns
``[0, S)``, a gap of ``G`` empty columns, the object's UV chart in ``[S + G, 2 S + G)``. A UV
coordinate ``(u, v)`` (OBJ convention, origin bottom-left, ``v`` up) of the hand maps to atlas
pixel coordinates ``(u S, (1 - v) S)``, of the object to ``(S + G + u S, (1 - v) S)``
(continuous pixel coordinates, centre of texel ``(i, j)`` at ``(j + 0.5, i + 0.5)``, as
everywhere in :mod:`hogan.render`). Rasterizing the charts gives, per texel, the face ``F^u``
and the barycentric weights ``W^u`` of the surface point it stands for.

Combined mesh. The posed mesh that goes with an atlas has the vertices ``[hand (Vh) | object 0 |
object 1 | ...]`` and faces ``[hand (Fh) | object 0 | ...]`` (:attr:`SurfaceAtlas.faces`), so a
face index ``f`` is a hand face iff ``f < Fh``. Several objects can share one atlas; each sample
of a batch names its object with ``obj_idx`` and the vertices of the other objects are ignored
(see :meth:`SurfaceAtlas.combine_vertices`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import torch

from hogan.render.raster import Fragments, rasterize
from hogan.render.warp import pixel_grid, sample_at
from hogan.utils.checks import check_tensor

__all__ = ["AtlasPart", "ObjectTexels", "SurfaceAtlas", "hand_atlas_part", "object_atlas_part", "texture_to_chart",
           "face_topology_codes"]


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
        check_tensor(self.face_uvs, f"{self.name}.face_uvs", (self.faces.shape[0], 3), "int")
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


@dataclass(frozen=True)
class ObjectTexels:
    """The texel list of one object's atlas (hand chart then object chart), for the batch maps.

    ``N = Nh + No`` entries (``No`` the longest object list of the atlas, shorter lists padded);
    everything is static per atlas and object, so :meth:`SurfaceAtlas.object_texels` builds it
    once per device.

    Attributes:
        idx: ``(N,)`` int64 flat atlas index ``row * width + col``; padding entries point at the
            first gap texel ``(0, S)`` (which no chart covers).
        face: ``(N,)`` int64 combined-mesh face (``F^u``), ``-1`` on padding.
        bary: ``(N, 3)`` float32 barycentric weights (``W^u``), 0 on padding.
        corners: ``(3, N)`` int64 combined-mesh vertex of each corner (face 0's on padding).
        weights: ``(3, N, 1)`` float32, ``bary`` corner-major.
        valid: ``(N,)`` bool, not padding.
        padded: whether any entry is padding.
        num_hand: ``Nh``, the hand texels come first; num_obj: this object's texels.
        uv_mask: ``(1, S, Wa)`` float32 {0, 1}: the texels of the two charts.
    """

    idx: torch.Tensor
    face: torch.Tensor
    bary: torch.Tensor
    corners: torch.Tensor
    weights: torch.Tensor
    valid: torch.Tensor
    padded: bool
    num_hand: int
    num_obj: int
    uv_mask: torch.Tensor


def hand_atlas_part(hand_model) -> AtlasPart:
    """The hand's :class:`AtlasPart` (faces and UV chart) of a hand model.

    Uses the model's own ``uvs`` / ``face_uvs`` when it has them (the procedural hand), else the
    MANO UV map from :func:`hogan.hand.uv.mano_uv` (the user's ``MANO_UV_right.obj`` or the
    computed atlas). The part has no texture (the hand's appearance comes from the source
    image); its tensors are on the CPU (faces / face_uvs int64, uvs float32).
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
    """The :class:`AtlasPart` of an :class:`hogan.objects.mesh.ObjectMesh` (CPU tensors, with the
    mesh's ``(3, Ht, Wt)`` float32 texture in ``[0, 1]``; named after the mesh)."""
    return AtlasPart(faces=mesh.faces.cpu().long(), uvs=mesh.uvs.cpu().float(), face_uvs=mesh.face_uvs.cpu().long(),
                     num_verts=int(mesh.verts.shape[0]), texture=mesh.texture.cpu().float(), name=mesh.name)


def texture_to_chart(texture: torch.Tensor, size: int) -> torch.Tensor:
    """Resample UV textures into ``size x size`` atlas charts (the one chart resampling).

    Chart texel ``(i, j)`` (centre ``(x, y) = (j + 0.5, i + 0.5)``) stands for
    ``(u, v) = (x / S, 1 - y / S)``, which lies at texture pixel ``(u Wt, (1 - v) Ht) =
    (x Wt / S, y Ht / S)`` (the texture's row 0 is ``v = 1``). Sampling is bilinear through
    :func:`hogan.render.warp.sample_at` with border padding, so a constant texture gives a
    constant chart and a texture linear in ``(x, y)`` gives a chart linear in the texel centres
    wherever the lookup stays half a pixel inside the texture.

    Args:
        texture: ``(B, C, Ht, Wt)`` float, any value range (kept: ``[0, 1]`` in gives ``[0, 1]``
            out); row 0 is the top of the image (``v = 1``).
        size: chart side ``S`` in texels.

    Returns:
        ``(B, C, S, S)`` of ``texture``'s dtype and device.
    """
    check_tensor(texture, "texture", ("B", None, None, None), "float")
    bsz = texture.shape[0]
    grid = pixel_grid(size, size, device=texture.device)  # chart texel centres (x, y)
    scale = torch.tensor([texture.shape[3] / size, texture.shape[2] / size], device=texture.device)
    return sample_at(texture, (grid * scale)[None].expand(bsz, -1, -1, -1), padding_mode="border")


def face_topology_codes(corner_xy: torch.Tensor, size: int, x_offset: float, is_hand: bool) -> torch.Tensor:
    """Per-face topology codes of one chart: the face barycentre ``Bary(P^u(f))`` of Eq. 6.

    Args:
        corner_xy: ``(F, 3, 2)`` float atlas pixel coordinates ``(x, y)`` of each face's corners
            (``P^u``, as :attr:`SurfaceAtlas.face_corner_uv`).
        size: chart side ``S``.
        x_offset: first atlas column of the chart (``0`` for the hand, ``S + G`` for objects).
        is_hand: which part the chart is.

    Returns:
        ``(F, 4)`` float ``[x_c, y_c, is_hand, is_obj]``: the corner mean in chart coordinates
        divided by ``S`` (so ``x_c = u_c`` and ``y_c = 1 - v_c`` for the face's mean UV
        ``(u_c, v_c)``, both in ``[0, 1]``), then the part code (``[1, 0]`` hand, ``[0, 1]`` object).
    """
    check_tensor(corner_xy, "corner_xy", (None, 3, 2), "float")
    centre = (corner_xy.mean(1) - torch.tensor([float(x_offset), 0.0], device=corner_xy.device)) / float(size)
    one, zero = torch.ones_like(centre[:, :1]), torch.zeros_like(centre[:, :1])
    return torch.cat([centre, one, zero] if is_hand else [centre, zero, one], 1)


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
        size, gap, width: ``S``, ``G`` and the atlas width ``Wa = 2 S + G``.
        faces: ``(Fh + sum Fo, 3)`` int64 faces of the combined mesh.
        num_hand_faces, num_hand_verts, obj_vert_offsets, obj_face_offsets: layout of the
            combined mesh (the offsets have ``K + 1`` entries, the last one the total count).
        face_corner_uv: ``(Ftot, 3, 2)`` float32 atlas pixel coordinates of each face's corners
            (``P^u``).
        face_code: ``(Ftot, 4)`` float32 topology code ``[x_c, y_c, is_hand, is_obj]`` of each
            face (:func:`face_topology_codes`).
        chart_textures: ``(K, 3, S, S)`` float32, each object's texture resampled into its chart
            (:func:`texture_to_chart`), in ``[-1, 1]``.

    :meth:`texel_tables` lists the chart texels per sample; :meth:`object_texels` keeps the same
    lists per object (with their corner vertices and the chart mask) for the batch maps of
    :mod:`hogan.render.surface`.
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

        hand_corner = chart_xy(hand, 0.0)[hand.face_uvs.long().to(dev)]
        corner = [hand_corner]
        codes = [face_topology_codes(hand_corner, self.size, 0.0, is_hand=True)]
        x_obj = float(self.size + self.gap)
        charts = []
        for o in objects:
            cxy = chart_xy(o, x_obj)[o.face_uvs.long().to(dev)]
            corner.append(cxy)
            codes.append(face_topology_codes(cxy, self.size, x_obj, is_hand=False))
            charts.append(texture_to_chart(o.texture.to(dev, torch.float32)[None], self.size)[0] * 2.0 - 1.0)
        self.face_corner_uv = torch.cat(corner)
        self.face_code = torch.cat(codes)
        self.chart_textures = torch.stack(charts)
        self._build_texel_tables(len(objects))

    def _raster_chart(self, corner_xy: torch.Tensor, width: int) -> Fragments:
        nf = corner_xy.shape[0]
        verts = torch.cat([corner_xy.reshape(-1, 2), torch.ones(nf * 3, 1, device=corner_xy.device)], 1)[None]
        faces = torch.arange(nf * 3, device=corner_xy.device).view(nf, 3)
        return rasterize(verts, faces, (self.size, width), perspective_correct=False)

    def _build_texel_tables(self, num_objects: int) -> None:
        """``F^u`` / ``W^u`` as texel lists: the hand chart's (shared by every sample) and one
        padded list per object chart (face ``-1`` on padding)."""
        fh = self.num_hand_faces
        hand_frag = self._raster_chart(self.face_corner_uv[:fh], self.size)
        m = hand_frag.pix_to_face[0] >= 0
        flat = torch.nonzero(m.reshape(-1)).squeeze(1)
        self._hand_tex_idx = (flat // self.size) * self.width + flat % self.size
        self._hand_tex_face = hand_frag.pix_to_face[0][m]
        self._hand_tex_bary = hand_frag.bary[0][m]
        tabs = []
        x_obj = self.size + self.gap
        for k in range(num_objects):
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

    def object_texels(self, obj: int, device=None) -> "ObjectTexels":
        """Cached per-object texel tables for the per-batch maps (see :class:`ObjectTexels`).

        Args:
            obj: object index in ``[0, K)``.
            device: where the tables are wanted (default: the atlas' device); they are built on
                first use per device and kept.
        """
        dev = torch.device(device) if device is not None else self.device
        cache = self.__dict__.setdefault("_texel_cache", {})
        key = (str(dev), int(obj))
        if key not in cache:
            k = int(obj)
            if not 0 <= k < self.num_objects:
                raise ValueError(f"obj_idx = {k} is not in [0, {self.num_objects})")
            n_obj = int((self._obj_tex_face[k] >= 0).sum())
            face = torch.cat([self._hand_tex_face, self._obj_tex_face[k]]).to(dev)
            bary = torch.cat([self._hand_tex_bary, self._obj_tex_bary[k]]).to(dev)
            valid = face >= 0
            # Padding entries (face -1) point at the first gap texel: no chart covers it, and every
            # value they leave there is 0 once the maps are masked.
            idx = torch.cat([self._hand_tex_idx, self._obj_tex_idx[k]]).to(dev)
            idx = torch.where(valid, idx, torch.full_like(idx, self.size))
            corners = self.faces.to(dev)[face.clamp_min(0)]
            mask = torch.zeros(self.size * self.width, device=dev)
            mask[idx[valid]] = 1.0
            cache[key] = ObjectTexels(
                idx=idx, face=face, bary=bary, corners=corners.t().contiguous(),
                weights=bary.t().contiguous()[:, :, None], valid=valid, padded=bool((~valid).any()), num_hand=int(self._hand_tex_idx.numel()),
                num_obj=n_obj, uv_mask=mask.view(1, self.size, self.width))
        return cache[key]

    @property
    def num_faces(self) -> int:
        return self.faces.shape[0]

    def texel_tables(self, obj_idx: torch.Tensor):
        """Per-sample chart texels (``F^u``, ``W^u``): ``(idx (B, N), face (B, N), bary (B, N, 3))``.

        ``idx`` is the flat atlas index ``row * width + col`` (int64), ``face`` the combined-mesh
        face (int64), ``bary`` its float32 barycentric weights; padding entries have ``face = -1``.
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

    def atlas_image(self, hand_chart: torch.Tensor, obj_idx: int) -> torch.Tensor:
        """A full atlas texture in ``[0, 1]`` for rendering: ``[hand_chart | 0 gap | object chart]``.

        Args:
            hand_chart: ``(3, S, S)`` float in ``[0, 1]``, the hand's texture in its chart.
            obj_idx: which object's :attr:`chart_textures` fills the object chart (mapped from
                ``[-1, 1]`` to ``[0, 1]`` as ``(c + 1) / 2``).

        Returns:
            ``(3, S, 2S + G)`` float in ``[0, 1]`` (the gap columns 0), on ``hand_chart``'s device.
        """
        check_tensor(hand_chart, "hand_chart", (3, self.size, self.size), "float")
        if not 0 <= int(obj_idx) < self.num_objects:
            raise ValueError(f"obj_idx = {obj_idx} is not in [0, {self.num_objects})")
        chart = (self.chart_textures[int(obj_idx)].to(hand_chart.device) + 1) / 2
        gap = torch.zeros(3, self.size, self.gap, dtype=hand_chart.dtype, device=hand_chart.device)
        return torch.cat([hand_chart, gap, chart.to(hand_chart.dtype)], 2)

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
