"""Textured triangle meshes of rigid objects: :class:`ObjectMesh`, vertex merging and decimation.

Conventions (shared by every module of :mod:`hogan.objects`):

* ``verts (V, 3)`` float32, metres, in the object's model frame (the frame in which the
  datasets' object poses ``R, t`` are applied).
* ``faces (F, 3)`` int64 vertex indices, wound counter-clockwise seen from outside (outward
  normals by the right-hand rule). Vertices are merged by position, so a closed surface gives a
  watertight face list: texture seams do *not* split vertices.
* UVs are indexed separately from vertices: ``uvs (T, 2)`` float32 in ``[0, 1]`` and
  ``face_uvs (F, 3)`` int64 indices into ``uvs``, one per face corner, in the order of the face's
  vertices. Two faces that share an edge in 3D may use different UVs there (a seam).
* UV origin is the bottom-left of the texture with ``v`` up (the OBJ convention). The texture
  ``(3, Ht, Wt)`` float32 in ``[0, 1]`` is stored top row first, so ``(u, v)`` lies at texture
  pixel coordinate ``x = u * Wt``, ``y = (1 - v) * Ht`` in the pixel-centre convention of
  :mod:`hogan.render.warp` (the centre of texel ``(i, j)`` is at ``(j + 0.5, i + 0.5)``; see
  ``docs/conventions.md``).

Decimation (:meth:`ObjectMesh.decimate`) is the seam-preserving quadric-error-metric edge collapse
of :mod:`hogan.objects.decimate`: every surviving face stays inside one UV chart of the original
mesh and its corner UVs are re-derived from the closest point on that chart.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Tuple

import numpy as np
import torch
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, cKDTree
from scipy.spatial import QhullError

from hogan.objects.decimate import check_max_faces, decimate_mesh
from hogan.utils.checks import check_tensor

__all__ = ["ObjectMesh", "merge_vertices"]


@dataclass(frozen=True, eq=False)
class ObjectMesh:
    """A textured rigid-object mesh (see the module docstring for all conventions).

    Attributes:
        name: object name, e.g. ``"soup_can"`` or ``"005_tomato_soup_can"``.
        verts: ``(V, 3)`` float32, metres, model frame.
        faces: ``(F, 3)`` int64 in ``[0, V)``, outward (counter-clockwise) winding, no face
            repeats a vertex.
        uvs: ``(T, 2)`` float32 in ``[0, 1]``, origin bottom-left, ``v`` up.
        face_uvs: ``(F, 3)`` int64 in ``[0, T)``: the UV of each face corner.
        texture: ``(3, Ht, Wt)`` float32 RGB in ``[0, 1]``, row 0 is the top of the image.

    All tensors must be on one device. Construction validates shapes, dtypes, index ranges,
    finiteness and value ranges and raises ``TypeError`` / ``ValueError`` naming the field.
    """

    name: str
    verts: torch.Tensor
    faces: torch.Tensor
    uvs: torch.Tensor
    face_uvs: torch.Tensor
    texture: torch.Tensor

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"ObjectMesh.name must be a non-empty str, got {self.name!r}")
        dims: dict = {}
        check_tensor(self.verts, "ObjectMesh.verts", ("V", 3), torch.float32, dims)
        check_tensor(self.faces, "ObjectMesh.faces", ("F", 3), torch.int64, dims)
        check_tensor(self.uvs, "ObjectMesh.uvs", ("T", 2), torch.float32, dims)
        check_tensor(self.face_uvs, "ObjectMesh.face_uvs", ("F", 3), torch.int64, dims)
        check_tensor(self.texture, "ObjectMesh.texture", (3, None, None), torch.float32, dims)
        devices = {t.device for t in (self.verts, self.faces, self.uvs, self.face_uvs, self.texture)}
        if len(devices) != 1:
            raise ValueError(f"ObjectMesh tensors must share one device, got {sorted(map(str, devices))}")
        nv, nf, nt = dims["V"], dims["F"], dims["T"]
        if nv < 3 or nf < 1 or nt < 1:
            raise ValueError(f"ObjectMesh needs >= 3 verts, >= 1 face and >= 1 uv, got V={nv}, F={nf}, T={nt}")
        if self.texture.shape[1] < 1 or self.texture.shape[2] < 1:
            raise ValueError(f"ObjectMesh.texture must be (3, Ht, Wt) with Ht, Wt >= 1, got {tuple(self.texture.shape)}")
        if not torch.isfinite(self.verts).all():
            raise ValueError("ObjectMesh.verts contains non-finite values")
        _check_index_range(self.faces, nv, "ObjectMesh.faces", "V (number of verts)")
        _check_index_range(self.face_uvs, nt, "ObjectMesh.face_uvs", "T (number of uvs)")
        f = self.faces
        repeated = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])
        if bool(repeated.any()):
            bad = int(repeated.nonzero()[0, 0])
            raise ValueError(f"ObjectMesh.faces[{bad}] = {f[bad].tolist()} repeats a vertex (degenerate face)")
        _check_unit_range(self.uvs, "ObjectMesh.uvs")
        _check_unit_range(self.texture, "ObjectMesh.texture")

    # ------------------------------------------------------------------ basic accessors
    @property
    def num_faces(self) -> int:
        """Number of faces ``F``."""
        return int(self.faces.shape[0])

    @property
    def num_verts(self) -> int:
        """Number of (position-merged) vertices ``V``."""
        return int(self.verts.shape[0])

    @property
    def device(self) -> torch.device:
        """Device of all tensors."""
        return self.verts.device

    @property
    def texture_size(self) -> Tuple[int, int]:
        """``(Ht, Wt)`` of the texture."""
        return int(self.texture.shape[1]), int(self.texture.shape[2])

    @property
    def diameter(self) -> float:
        """Largest distance between two vertices, metres (exact: searched over the convex hull)."""
        v = self.verts.detach().double().cpu().numpy()
        try:
            v = v[ConvexHull(v).vertices]
        except QhullError:  # flat or tiny point sets: fall back to all points
            pass
        d2 = ((v[:, None, :] - v[None, :, :]) ** 2).sum(-1)
        return float(np.sqrt(d2.max()))

    def to(self, device) -> "ObjectMesh":
        """A copy with every tensor on ``device``."""
        return ObjectMesh(self.name, self.verts.to(device), self.faces.to(device), self.uvs.to(device),
                          self.face_uvs.to(device), self.texture.to(device))

    def face_uv_coords(self) -> torch.Tensor:
        """``(F, 3, 2)`` float32: the UV of each face corner (``uvs[face_uvs]``), ready for
        :func:`hogan.render.interpolate_face_attrs`."""
        return self.uvs[self.face_uvs]

    def face_vertex_coords(self) -> torch.Tensor:
        """``(F, 3, 3)`` float32: the model-frame position of each face corner (``verts[faces]``)."""
        return self.verts[self.faces]

    @staticmethod
    def uv_to_texture_pixel(uv: torch.Tensor, height: int, width: int) -> torch.Tensor:
        """Map UVs ``(..., 2)`` (origin bottom-left, ``v`` up) to texture pixel coordinates
        ``(..., 2)`` = ``(u * W, (1 - v) * H)`` in the pixel-centre convention of
        :mod:`hogan.render.warp` (x right, y down)."""
        if not isinstance(uv, torch.Tensor) or uv.shape[-1:] != (2,) or not uv.is_floating_point():
            raise ValueError(f"uv must be a float tensor of shape (..., 2), got {getattr(uv, 'shape', type(uv))}")
        return torch.stack([uv[..., 0] * width, (1.0 - uv[..., 1]) * height], -1)

    def sample_texture(self, uv: torch.Tensor, mode: str = "bilinear") -> torch.Tensor:
        """Sample the texture at UVs.

        Args:
            uv: ``(..., 2)`` float UVs (origin bottom-left, ``v`` up), on the mesh's device.
            mode: ``"bilinear"`` or ``"nearest"`` (``grid_sample`` modes, ``align_corners=False``,
                border padding).

        Returns:
            ``(..., 3)`` float32 RGB in ``[0, 1]``.
        """
        from hogan.render.warp import sample_at  # local import: render does not depend on objects

        ht, wt = self.texture_size
        xy = self.uv_to_texture_pixel(uv.to(torch.float32), ht, wt)
        lead = xy.shape[:-1]
        flat = xy.reshape(1, 1, -1, 2)
        out = sample_at(self.texture[None], flat, mode=mode, padding_mode="border")  # (1, 3, 1, N)
        return out[0, :, 0].t().reshape(*lead, 3)

    # ------------------------------------------------------------------ decimation
    def decimate(self, max_faces: int) -> "ObjectMesh":
        """Simplify to at most ``max_faces`` faces (:func:`hogan.objects.decimate.decimate_mesh`).

        Seams and open boundaries are kept as curves and seam corners stay fixed; each new face
        lies in one UV chart of this mesh, and corner UVs come from the closest point on that
        chart. Returns ``self`` when the mesh already has ``<= max_faces`` faces. The texture is
        shared (not copied). Deterministic.

        Raises:
            ValueError: ``max_faces < 4``.
            RuntimeError: the budget cannot be reached without breaking the seam structure or the
                manifold (e.g. far more seam corners than the budget allows).
        """
        max_faces = check_max_faces(max_faces)
        if self.num_faces <= max_faces:
            return self
        new_v, new_f, uvs, face_uvs = decimate_mesh(
            self.verts.detach().double().cpu().numpy(), self.faces.cpu().numpy(),
            self.uvs.detach().double().cpu().numpy(), self.face_uvs.cpu().numpy(), max_faces, name=self.name)
        dev = self.device
        return ObjectMesh(
            self.name,
            torch.from_numpy(new_v.astype(np.float32)).to(dev),
            torch.from_numpy(new_f.astype(np.int64)).to(dev),
            torch.from_numpy(uvs.astype(np.float32)).to(dev),
            torch.from_numpy(face_uvs.astype(np.int64)).to(dev),
            self.texture,
        )


def _check_index_range(idx: torch.Tensor, n: int, name: str, what: str) -> None:
    if idx.numel() and (int(idx.min()) < 0 or int(idx.max()) >= n):
        raise ValueError(f"{name} must lie in [0, {what}={n}), got values in [{int(idx.min())}, {int(idx.max())}]")


def _check_unit_range(x: torch.Tensor, name: str) -> None:
    if not torch.isfinite(x).all():
        raise ValueError(f"{name} contains non-finite values")
    lo, hi = float(x.min()), float(x.max())
    if lo < 0.0 or hi > 1.0:
        raise ValueError(f"{name} must lie in [0, 1], got values in [{lo:.6g}, {hi:.6g}]")


# ---------------------------------------------------------------------- vertex merging
def merge_vertices(positions: np.ndarray, faces: np.ndarray, tol: float = 1e-7
                   ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Merge vertices closer than ``tol`` and drop the faces that collapse.

    Args:
        positions: ``(N, 3)`` float array (metres).
        faces: ``(F, 3)`` int array of indices into ``positions``.
        tol: merge distance (metres); clusters are the connected components of the
            "closer than tol" graph, each represented by its lowest-index member.

    Returns:
        ``(verts (V, 3) float64, new_faces (F', 3) int64, kept (F,) bool)``: merged vertices in
        order of first occurrence (vertices no kept face uses are dropped), the faces that keep
        three distinct vertices (re-indexed) and the mask of kept input faces (use it to filter
        per-face data such as ``face_uvs``).
    """
    positions = np.asarray(positions, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if positions.ndim != 2 or positions.shape[1] != 3:
        raise ValueError(f"positions must be (N, 3), got {positions.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(f"faces must be (F, 3), got {faces.shape}")
    n = len(positions)
    pairs = cKDTree(positions).query_pairs(r=tol, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n)) if len(pairs) else \
        coo_matrix((n, n))
    _, label = connected_components(graph, directed=False)
    # Relabel clusters in order of their first member so the result does not depend on scipy.
    first = np.full(label.max() + 1, n, dtype=np.int64)
    np.minimum.at(first, label, np.arange(n))
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    remap = rank[label]
    verts = positions[first[order]]
    nf = remap[faces]
    kept = (nf[:, 0] != nf[:, 1]) & (nf[:, 1] != nf[:, 2]) & (nf[:, 0] != nf[:, 2])
    nf = nf[kept]
    used = np.zeros(len(verts), dtype=bool)
    used[nf.reshape(-1)] = True
    if not used.all():
        compact = np.cumsum(used) - 1
        verts, nf = verts[used], compact[nf]
    return verts, nf, kept
