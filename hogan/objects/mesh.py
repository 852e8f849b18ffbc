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
  :mod:`hogan.render.warp` (the centre of texel ``(i, j)`` is at ``(j + 0.5, i + 0.5)``).

Decimation (:meth:`ObjectMesh.decimate`) is a quadric-error-metric edge collapse (Garland and
Heckbert) written here, so no extra dependency. UV seams and open boundaries are kept as curves
through original seam vertices: a collapse along a seam keeps one of its two endpoints, an
interior vertex may merge into a seam vertex, seam corners never move and no collapse crosses a
seam. Collapses are also refused when they pinch the surface (link condition), flip a face or
create a sliver. Every surviving face therefore stays inside one UV chart of the original mesh,
and its corner UVs are re-derived from the closest point on the original faces *of that chart*
(barycentric interpolation of the original corner UVs). Where a chart meets itself (the label
of a can, the pole row of a sphere) a corner takes the candidate whose UV is nearest to that of
its face's centroid, so faces never stretch across the texture. Cost: about 3 s on one CPU core
for 20k -> 2k faces.
"""
from __future__ import annotations

import heapq
from dataclasses import dataclass
from typing import Dict, List, Sequence, Set, Tuple

import numpy as np
import torch
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, cKDTree
from scipy.spatial import QhullError

from hogan.utils.checks import check_tensor

__all__ = ["ObjectMesh", "merge_vertices", "closest_points_on_faces"]

# Collapses may not turn a face normal by more than about 78 degrees (cos = 0.2).
_FLIP_COS = 0.2
# Collapses may not create faces thinner than this (2 * area / sum of squared edges; 0.29 is equilateral).
_MIN_QUALITY = 0.02
# Weight of the seam/boundary constraint planes relative to the surface planes.
_SEAM_WEIGHT = 10.0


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
        """Simplify to at most ``max_faces`` faces with quadric edge collapses (see module docs).

        Seams and open boundaries are kept as curves and seam corners stay fixed; each new face
        lies in one UV chart of this mesh, and corner UVs come from the closest point on that
        chart. Returns ``self`` when the mesh already has ``<= max_faces`` faces. The texture is
        shared (not copied). Deterministic.

        Raises:
            ValueError: ``max_faces < 4``.
            RuntimeError: the budget cannot be reached without breaking the seam structure or the
                manifold (e.g. far more seam corners than the budget allows).
        """
        if not isinstance(max_faces, (int, np.integer)) or isinstance(max_faces, bool) or max_faces < 4:
            raise ValueError(f"max_faces must be an int >= 4, got {max_faces!r}")
        if self.num_faces <= max_faces:
            return self
        verts = self.verts.detach().double().cpu().numpy()
        faces = self.faces.cpu().numpy()
        corner_uv = self.face_uv_coords().detach().double().cpu().numpy()
        charts, seam_pairs = _uv_charts_and_seams(faces, corner_uv, len(verts))
        new_v, new_f, origin = _qem_collapse(verts, faces, seam_pairs, int(max_faces))
        if len(new_f) > max_faces:
            raise RuntimeError(
                f"decimate({max_faces}) of '{self.name}' stopped at {len(new_f)} faces: no further collapse "
                "keeps the mesh manifold and its UV seams intact; ask for a larger budget"
            )
        new_charts = charts[origin]
        uvs, face_uvs = _reproject_uvs(new_v, new_f, new_charts, verts, faces, corner_uv, charts)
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


# ---------------------------------------------------------------------- closest points
def closest_points_on_faces(points: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray
                            ) -> Tuple[np.ndarray, np.ndarray]:
    """Closest point of each triangle ``(a_k, b_k, c_k)`` to ``points_k`` (all ``(K, 3)`` float).

    Returns ``(closest (K, 3), bary (K, 3))`` with ``closest = bary[:, :1] * a + bary[:, 1:2] * b
    + bary[:, 2:] * c``, ``bary >= 0`` summing to one. Degenerate triangles are handled (the
    closest point on their edges).
    """
    p = np.asarray(points, dtype=np.float64)
    a, b, c = (np.asarray(x, dtype=np.float64) for x in (a, b, c))
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = (ab * ap).sum(-1), (ac * ap).sum(-1)
    bp = p - b
    d3, d4 = (ab * bp).sum(-1), (ac * bp).sum(-1)
    cp = p - c
    d5, d6 = (ab * cp).sum(-1), (ac * cp).sum(-1)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    tiny = 1e-300
    # Start from the interior solution and overwrite by Voronoi region, most specific last.
    denom = va + vb + vc
    safe = np.where(np.abs(denom) > tiny, denom, 1.0)
    v_in, w_in = vb / safe, vc / safe
    bary = np.stack([1.0 - v_in - w_in, v_in, w_in], -1)

    def put(mask, w0, w1, w2):
        bary[mask] = np.stack([w0, w1, w2], -1)[mask]

    # Edge regions (BC, AC, AB), then vertex regions; Ericson, Real-Time Collision Detection 5.1.5.
    e_bc = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
    t_bc = (d4 - d3) / np.where(np.abs((d4 - d3) + (d5 - d6)) > tiny, (d4 - d3) + (d5 - d6), 1.0)
    put(e_bc, np.zeros_like(t_bc), 1.0 - t_bc, t_bc)
    e_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    t_ac = d2 / np.where(np.abs(d2 - d6) > tiny, d2 - d6, 1.0)
    put(e_ac, 1.0 - t_ac, np.zeros_like(t_ac), t_ac)
    e_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    t_ab = d1 / np.where(np.abs(d1 - d3) > tiny, d1 - d3, 1.0)
    put(e_ab, 1.0 - t_ab, t_ab, np.zeros_like(t_ab))
    one, zero = np.ones_like(d1), np.zeros_like(d1)
    put((d6 >= 0) & (d5 <= d6), zero, zero, one)
    put((d3 >= 0) & (d4 <= d3), zero, one, zero)
    put((d1 <= 0) & (d2 <= 0), one, zero, zero)
    # Degenerate triangles can leave the interior formula meaningless: clean up numerically.
    bary = np.clip(bary, 0.0, 1.0)
    bary /= np.maximum(bary.sum(-1, keepdims=True), tiny)
    closest = bary[:, :1] * a + bary[:, 1:2] * b + bary[:, 2:] * c
    return closest, bary


def _near_faces(queries: np.ndarray, tri: np.ndarray, slack: float
                ) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Faces of ``tri (M, 3, 3)`` within ``slack`` of the closest one, for each query ``(Q, 3)``.

    A k-nearest-centroid pass gives an upper bound ``d`` on each query's distance; every face
    whose bounding sphere comes within ``d + slack`` is then tested exactly, so no face within
    ``best + slack`` is missed.

    Returns ``(qi, fi, dist, bary)``: flat candidate lists (query index, face index into ``tri``,
    distance, barycentrics of the closest point), sorted by query, every query present.
    """
    cen = tri.mean(1)
    rad = np.sqrt(((tri - cen[:, None]) ** 2).sum(-1)).max(1)
    tree = cKDTree(cen)
    k = min(8, len(tri))
    _, knn = tree.query(queries, k=k)
    knn = knn.reshape(len(queries), k)
    qi = np.repeat(np.arange(len(queries)), k)
    fi = knn.reshape(-1)
    pt, _ = closest_points_on_faces(queries[qi], tri[fi, 0], tri[fi, 1], tri[fi, 2])
    bound = np.sqrt(((pt - queries[qi]) ** 2).sum(-1)).reshape(-1, k).min(1) + slack
    cand = tree.query_ball_point(queries, r=bound + rad.max() + 1e-12)
    qi = np.repeat(np.arange(len(queries)), [len(c) for c in cand])
    fi = np.concatenate([np.asarray(c, dtype=np.int64) for c in cand])
    near = np.sqrt(((cen[fi] - queries[qi]) ** 2).sum(-1)) - rad[fi] <= bound[qi] + 1e-12
    qi, fi = qi[near], fi[near]
    pt, bary = closest_points_on_faces(queries[qi], tri[fi, 0], tri[fi, 1], tri[fi, 2])
    dist = np.sqrt(((pt - queries[qi]) ** 2).sum(-1))
    best = np.full(len(queries), np.inf)
    np.minimum.at(best, qi, dist)
    keep = dist <= best[qi] + slack
    order = np.lexsort((fi[keep], qi[keep]))
    return qi[keep][order], fi[keep][order], dist[keep][order], bary[keep][order]


def _first_per_query(qi: np.ndarray, score: np.ndarray, n: int) -> np.ndarray:
    """Index (into the candidate lists) of the lowest ``score`` per query; ties by list order."""
    order = np.lexsort((np.arange(len(qi)), score, qi))
    qs = qi[order]
    firsts = order[np.r_[True, qs[1:] != qs[:-1]]]
    out = np.empty(n, dtype=np.int64)
    out[qi[firsts]] = firsts
    return out


# ---------------------------------------------------------------------- seams and charts
def _uv_charts_and_seams(faces: np.ndarray, corner_uv: np.ndarray, nv: int
                         ) -> Tuple[np.ndarray, np.ndarray]:
    """UV charts per face and seam edges.

    An edge is a seam when it has one face (boundary), more than two (non-manifold), or two
    faces whose UVs differ at one of its endpoints. Charts are the connected components of faces
    joined across non-seam edges.

    Returns ``(chart (F,) int64, seam_pairs (S, 2) int64 sorted vertex pairs)``.
    """
    nf = len(faces)
    a = faces.reshape(-1)
    b = np.roll(faces, -1, axis=1).reshape(-1)
    uva = corner_uv.reshape(-1, 2)
    uvb = np.roll(corner_uv, -1, axis=1).reshape(-1, 2)
    swap = a > b
    lo, hi = np.where(swap, b, a), np.where(swap, a, b)
    uv_lo = np.where(swap[:, None], uvb, uva)
    uv_hi = np.where(swap[:, None], uva, uvb)
    key = lo * nv + hi
    order = np.argsort(key, kind="stable")
    ks = key[order]
    starts = np.r_[0, np.nonzero(ks[1:] != ks[:-1])[0] + 1]
    counts = np.diff(np.r_[starts, len(ks)])
    seam = counts != 2
    two = np.nonzero(counts == 2)[0]
    e0, e1 = order[starts[two]], order[starts[two] + 1]
    diff = (np.abs(uv_lo[e0] - uv_lo[e1]).max(1) > 1e-9) | (np.abs(uv_hi[e0] - uv_hi[e1]).max(1) > 1e-9)
    seam[two] = diff
    seam_pairs = np.stack([lo[order[starts[seam]]], hi[order[starts[seam]]]], 1)
    joined = two[~diff]
    f0, f1 = order[starts[joined]] // 3, order[starts[joined] + 1] // 3
    graph = coo_matrix((np.ones(len(f0)), (f0, f1)), shape=(nf, nf))
    _, chart = connected_components(graph, directed=False)
    return chart.astype(np.int64), seam_pairs.astype(np.int64)


# ---------------------------------------------------------------------- QEM edge collapse
def _face_planes(v: np.ndarray, f: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    p0, p1, p2 = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    n = np.cross(p1 - p0, p2 - p0)
    area2 = np.linalg.norm(n, axis=1)
    unit = n / np.maximum(area2, 1e-300)[:, None]
    return unit, 0.5 * area2


def _plane_quadrics(normals: np.ndarray, points: np.ndarray, weights: np.ndarray) -> np.ndarray:
    pl = np.concatenate([normals, -(normals * points).sum(1, keepdims=True)], 1)  # (K, 4)
    return weights[:, None, None] * pl[:, :, None] * pl[:, None, :]


class _Collapser:
    """Mutable state of the edge-collapse loop (vertex quadrics, adjacency, seam graph)."""

    def __init__(self, verts: np.ndarray, faces: np.ndarray, seam_pairs: np.ndarray):
        self.v = verts.copy()
        self.f = faces.copy()
        nv, nf = len(verts), len(faces)
        self.alive = np.ones(nf, dtype=bool)
        self.n_alive = nf
        self.stamp = np.zeros(nv, dtype=np.int64)
        self.vf: List[Set[int]] = [set() for _ in range(nv)]
        for fi, tri in enumerate(faces.tolist()):
            for x in tri:
                self.vf[x].add(fi)
        normals, area = _face_planes(verts, faces)
        q = np.zeros((nv, 4, 4))
        kf = _plane_quadrics(normals, verts[faces[:, 0]], area)
        for k in range(3):
            np.add.at(q, faces[:, k], kf)
        self.seam: Dict[int, Set[int]] = {}
        for x, y in seam_pairs.tolist():
            self.seam.setdefault(x, set()).add(y)
            self.seam.setdefault(y, set()).add(x)
        # Constraint planes through each seam edge, perpendicular to an adjacent face.
        if len(seam_pairs):
            edge_face = self._edge_faces_for(seam_pairs)
            ea, eb = verts[seam_pairs[:, 0]], verts[seam_pairs[:, 1]]
            e = eb - ea
            m = np.cross(e, normals[edge_face])
            ml = np.linalg.norm(m, axis=1)
            ok = ml > 1e-300
            m = m[ok] / ml[ok, None]
            kq = _plane_quadrics(m, ea[ok], _SEAM_WEIGHT * (e[ok] ** 2).sum(1))
            np.add.at(q, seam_pairs[ok, 0], kq)
            np.add.at(q, seam_pairs[ok, 1], kq)
        self.q = q
        # Vertices on non-manifold edges or with several face fans (bow ties) are never touched:
        # the link condition below assumes one fan per vertex.
        self.locked = np.zeros(nv, dtype=bool)
        for x in range(nv):
            link: Dict[int, int] = {}

            def find(a: int) -> int:
                while link[a] != a:
                    link[a] = link[link[a]]
                    a = link[a]
                return a

            degree: Dict[int, int] = {}
            for fi in self.vf[x]:
                a, b = (y for y in faces[fi].tolist() if y != x)
                for y in (a, b):
                    link.setdefault(y, y)
                    degree[y] = degree.get(y, 0) + 1
                link[find(a)] = find(b)
            if len({find(y) for y in link}) > 1 or any(d > 2 for d in degree.values()):
                self.locked[x] = True

    def _edge_faces_for(self, pairs: np.ndarray) -> np.ndarray:
        """One face containing each edge ``(x, y)`` (the lowest index, for determinism)."""
        return np.array([min(self.vf[x] & self.vf[y]) for x, y in pairs.tolist()], dtype=np.int64)

    def neighbours(self, x: int) -> Set[int]:
        s: Set[int] = set()
        for fi in self.vf[x]:
            s.update(self.f[fi].tolist())
        s.discard(x)
        return s

    def seam_deg(self, x: int) -> int:
        return len(self.seam.get(x, ()))

    def plan(self, us: Sequence[int], ws: Sequence[int]):
        """Cost, kept vertex, removed vertex and target position for candidate edges ``(u, w)``.

        Position rules keep the seam network on the original seam vertices: an interior vertex
        may move onto a seam vertex, a collapse along a seam keeps one of its two endpoints
        (so seam vertices never drift off the seam), corners never move; an edge joining two
        seam vertices that is not itself a seam edge is never collapsed.
        """
        out = []
        cand_u, cand_w, mode = [], [], []  # mode 0: optimal point, 1: keep u's place, 2: best endpoint
        for u, w in zip(us, ws):
            if self.locked[u] or self.locked[w]:
                continue
            du, dw = self.seam_deg(u), self.seam_deg(w)
            is_seam = w in self.seam.get(u, ())
            if du and dw and not is_seam:
                continue
            cu = 0 if du == 0 else (1 if du == 2 else 2)
            cw = 0 if dw == 0 else (1 if dw == 2 else 2)
            if cu == 2 and cw == 2:
                continue
            if cu == cw:
                cand_u.append(u); cand_w.append(w); mode.append(0 if cu == 0 else 2)
            elif cu > cw:
                cand_u.append(u); cand_w.append(w); mode.append(1)
            else:
                cand_u.append(w); cand_w.append(u); mode.append(1)
        if not cand_u:
            return out
        ku, kw, mode = np.asarray(cand_u), np.asarray(cand_w), np.asarray(mode)
        q = self.q[ku] + self.q[kw]
        pu, pw = self.v[ku], self.v[kw]
        mid = 0.5 * (pu + pw)
        pos = pu.copy()
        free = mode == 0
        if free.any():
            a = q[free, :3, :3]
            rhs = -q[free, :3, 3]
            det = np.linalg.det(a)
            scale = np.abs(a).max(axis=(1, 2)) ** 3 + 1e-300
            good = np.abs(det) > 1e-10 * scale
            sol = np.zeros_like(rhs)
            if good.any():
                sol[good] = np.linalg.solve(a[good], rhs[good][..., None])[..., 0]
            elen = np.linalg.norm(pu[free] - pw[free], axis=1)
            good &= np.linalg.norm(sol - mid[free], axis=1) <= elen
            # Fallback for flat or far-off optima: best of the two endpoints and the midpoint.
            cands = np.stack([pu[free], pw[free], mid[free]], 1)  # (k, 3, 3)
            h = np.concatenate([cands, np.ones(cands.shape[:2] + (1,))], -1)
            cost = np.einsum("kci,kij,kcj->kc", h, q[free], h)
            best = cands[np.arange(len(cands)), cost.argmin(1)]
            pos[free] = np.where(good[:, None], sol, best)
        ends = mode == 2
        if ends.any():
            hu = np.concatenate([pu[ends], np.ones((int(ends.sum()), 1))], 1)
            hw = np.concatenate([pw[ends], np.ones((int(ends.sum()), 1))], 1)
            take_w = np.einsum("ki,kij,kj->k", hw, q[ends], hw) < np.einsum("ki,kij,kj->k", hu, q[ends], hu)
            idx = np.nonzero(ends)[0][take_w]
            ku[idx], kw[idx] = kw[idx].copy(), ku[idx].copy()
            pos[idx] = pw[idx]
        h = np.concatenate([pos, np.ones((len(pos), 1))], 1)
        cost = np.einsum("ki,kij,kj->k", h, q, h)
        for i in range(len(ku)):
            out.append((max(float(cost[i]), 0.0), int(ku[i]), int(kw[i]), pos[i]))
        return out

    def _ring_ok(self, ring: List[int], keep: int, gone: int, p: np.ndarray) -> bool:
        """No face around the collapse flips (normal turns > ~78 degrees) or becomes a new sliver."""
        tri = self.f[ring]  # (k, 3)
        old = self.v[tri]  # (k, 3, 3)
        new = old.copy()
        new[(tri == keep) | (tri == gone)] = p

        def normal_and_quality(pts):
            e1, e2 = pts[:, 1] - pts[:, 0], pts[:, 2] - pts[:, 0]
            n = np.stack([e1[:, 1] * e2[:, 2] - e1[:, 2] * e2[:, 1], e1[:, 2] * e2[:, 0] - e1[:, 0] * e2[:, 2],
                          e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]], 1)
            length = np.sqrt((n * n).sum(1))
            edges = ((pts - pts[:, [1, 2, 0]]) ** 2).sum((1, 2))
            return n, length, length / np.maximum(edges, 1e-300)

        n0, l0, q0 = normal_and_quality(old)
        n1, l1, q1 = normal_and_quality(new)
        if (l1 == 0.0).any() or ((l0 > 0) & ((n0 * n1).sum(1) < _FLIP_COS * l0 * l1)).any():
            return False
        # No new slivers: they carry no area but break UV re-projection and shading.
        return not ((q1 < _MIN_QUALITY) & (q1 < q0)).any()

    def try_collapse(self, keep: int, gone: int, p: np.ndarray) -> bool:
        """Collapse edge (keep, gone) into ``keep`` placed at ``p`` if every check passes."""
        shared = self.vf[keep] & self.vf[gone]
        if not shared:
            return False
        opp = set()
        for fi in shared:
            opp.update(self.f[fi].tolist())
        opp -= {keep, gone}
        common = self.neighbours(keep) & self.neighbours(gone)
        if common != opp:
            return False  # link condition: the collapse would pinch the surface
        is_seam = gone in self.seam.get(keep, ())
        new_seam = (self.seam.get(keep, set()) | self.seam.get(gone, set())) - {keep, gone}
        if len(new_seam) != self.seam_deg(keep) + self.seam_deg(gone) - 2 * int(is_seam):
            return False  # two seam edges would merge into one
        if self.n_alive - len(shared) < 4:
            return False
        ring = sorted((self.vf[keep] | self.vf[gone]) - shared)
        if ring and not self._ring_ok(ring, keep, gone, p):
            return False
        for fi in shared:
            self.alive[fi] = False
        self.n_alive -= len(shared)
        for fi in self.vf[gone] - shared:
            tri = self.f[fi]
            tri[tri == gone] = keep
        self.vf[keep] = (self.vf[keep] | self.vf[gone]) - shared
        for x in opp:
            self.vf[x] -= shared
        self.vf[gone] = set()
        if gone in self.seam:
            for y in self.seam.pop(gone):
                self.seam[y].discard(gone)
                if y != keep:
                    self.seam[y].add(keep)
                    self.seam.setdefault(keep, set()).add(y)
            if keep in self.seam:
                self.seam[keep].discard(gone)
                if not self.seam[keep]:
                    del self.seam[keep]
        self.v[keep] = p
        self.q[keep] = self.q[keep] + self.q[gone]
        self.stamp[keep] += 1
        self.stamp[gone] += 1
        return True


def _qem_collapse(verts: np.ndarray, faces: np.ndarray, seam_pairs: np.ndarray, max_faces: int
                  ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Edge-collapse ``faces`` down to ``<= max_faces`` (or as far as allowed).

    Returns ``(verts (V', 3), faces (F', 3), origin (F',))`` where ``origin`` is the index of the
    input face each output face descends from (faces keep their identity through collapses).
    """
    st = _Collapser(verts, faces, seam_pairs)
    edges = np.unique(np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), 1), axis=0)
    heap: list = []
    counter = 0
    for cost, keep, gone, p in st.plan(edges[:, 0].tolist(), edges[:, 1].tolist()):
        heap.append((cost, counter, keep, gone, 0, 0, p))
        counter += 1
    heapq.heapify(heap)
    while st.n_alive > max_faces and heap:
        cost, _, keep, gone, sk, sg, p = heapq.heappop(heap)
        if st.stamp[keep] != sk or st.stamp[gone] != sg:
            continue
        if not st.try_collapse(keep, gone, p):
            continue
        nb = sorted(st.neighbours(keep))
        for c2, k2, g2, p2 in st.plan([keep] * len(nb), nb):
            heapq.heappush(heap, (c2, counter, k2, g2, int(st.stamp[k2]), int(st.stamp[g2]), p2))
            counter += 1
    origin = np.nonzero(st.alive)[0]
    f = st.f[origin]
    used = np.unique(f)
    remap = np.full(len(st.v), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return st.v[used], remap[f], origin


def _reproject_uvs(new_v: np.ndarray, new_f: np.ndarray, new_charts: np.ndarray, verts: np.ndarray,
                   faces: np.ndarray, corner_uv: np.ndarray, charts: np.ndarray
                   ) -> Tuple[np.ndarray, np.ndarray]:
    """Corner UVs of the decimated faces from the closest points on the original faces of their chart.

    A corner can be (nearly) equidistant from several places of one chart with different UVs: a
    chart that wraps around and meets itself at a seam (the label of a can), or a pole whose fan
    spans a whole UV row. Among the original faces within a small slack of the closest distance
    the corner takes the one whose UV is nearest to the UV of the face's own centroid, so each
    face stays on one side of such a seam.

    Returns ``(uvs (T, 2), face_uvs (F, 3))`` with UVs shared where they are equal.
    """
    slack = 1e-4 * float(np.linalg.norm(verts.max(0) - verts.min(0)))
    tri_all = verts[faces]
    corner_out = np.empty((len(new_f), 3, 2))
    for chart in np.unique(new_charts).tolist():
        sel = np.nonzero(new_charts == chart)[0]
        members = np.nonzero(charts == chart)[0]
        tri = tri_all[members]
        cuv = corner_uv[members]
        pts = new_v[new_f[sel]]  # (S, 3, 3)
        qi, fi, _, bary = _near_faces(pts.mean(1), tri, 0.0)
        pick = _first_per_query(qi, np.zeros(len(qi)), len(sel))
        ref = (bary[pick, :, None] * cuv[fi[pick]]).sum(1)  # (S, 2) UV of each face's centroid
        qi, fi, _, bary = _near_faces(pts.reshape(-1, 3), tri, slack)
        uv = (bary[:, :, None] * cuv[fi]).sum(1)
        score = ((uv - ref[qi // 3]) ** 2).sum(1)
        pick = _first_per_query(qi, score, len(sel) * 3)
        corner_out[sel] = uv[pick].reshape(-1, 3, 2)
    corner_out = np.clip(corner_out, 0.0, 1.0)
    uvs, inverse = np.unique(corner_out.reshape(-1, 2), axis=0, return_inverse=True)
    return uvs, inverse.reshape(-1, 3)
