"""Decimation of UV-mapped triangle meshes: quadric-error-metric edge collapse that keeps UV seams.

:func:`decimate_mesh` (used by :meth:`hogan.objects.mesh.ObjectMesh.decimate`) reduces a mesh
with per-corner UVs to a face budget. It is written here on numpy / scipy, so there is no extra
dependency, and it is deterministic (same input, same bits).

The algorithm, in four steps:

1. **Charts and seams** (:func:`_uv_charts_and_seams`). An edge is a *seam* when it has one face
   (an open boundary), more than two (non-manifold), or two faces whose UVs differ at one of its
   endpoints. Charts are the connected components of faces joined across non-seam edges.
2. **Quadrics** (Garland and Heckbert, "Surface simplification using quadric error metrics",
   1997). Each vertex gets the sum of the squared-distance quadrics ``p p^T`` of the planes
   ``p = (n, -n . x)`` of its faces, weighted by face area. Each seam edge adds, at both
   endpoints, the quadric of the plane through the edge perpendicular to one adjacent face,
   weighted by ``_SEAM_WEIGHT`` times the squared edge length, so collapses resist moving seam
   vertices off their seam curve.
3. **Greedy collapses** (:class:`_Collapser`, :func:`_qem_collapse`). Every edge is a candidate
   in a heap ordered by the quadric error of its target position; popped entries whose
   endpoints changed since they were planned are skipped (vertex stamps), and after a collapse
   the edges around the kept vertex are re-planned. Target positions keep the seam network on
   original seam vertices: two interior vertices merge at the quadric's optimum (or the best of
   the endpoints and the midpoint when that optimum is ill-conditioned or farther than the edge
   length); an interior vertex merges into a seam vertex; a collapse along a seam keeps the
   cheaper of its two endpoints; seam corners (a seam degree other than 2) never move, and an
   edge joining two seam vertices that is not itself a seam edge is never collapsed. A collapse
   is refused when it would pinch the surface (link condition), merge two seam edges into one,
   leave fewer than 4 faces, turn a face normal by more than about 78 degrees (``_FLIP_COS``) or
   create a sliver (``_MIN_QUALITY``). Vertices on non-manifold edges or with several face fans
   are locked. Faces keep their identity through collapses, so every surviving face descends
   from one original face and stays inside that face's chart.
4. **UV re-projection** (:func:`_reproject_uvs`). Each corner of a surviving face takes the UV
   of its closest point on the original faces *of the face's chart* (barycentric interpolation
   of the original corner UVs; :func:`closest_points_on_faces`). Where a chart meets itself (the
   label of a can, the pole row of a sphere) several places are (nearly) equally close with
   different UVs; the corner then takes the candidate whose UV is nearest to that of the face's
   centroid, so faces never stretch across the texture.

Cost: about 3 s on one CPU core for 20k -> 2k faces.
"""
from __future__ import annotations

import heapq
from typing import Dict, List, Sequence, Set, Tuple

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

__all__ = ["decimate_mesh", "check_max_faces", "closest_points_on_faces"]

# Collapses may not turn a face normal by more than about 78 degrees (cos = 0.2).
_FLIP_COS = 0.2
# Collapses may not create faces thinner than this (2 * area / sum of squared edges; 0.29 is equilateral).
_MIN_QUALITY = 0.02
# Weight of the seam/boundary constraint planes relative to the surface planes.
_SEAM_WEIGHT = 10.0


def check_max_faces(max_faces) -> int:
    """``max_faces`` as an int after checking it is an int (not a bool) >= 4; raises ValueError."""
    if not isinstance(max_faces, (int, np.integer)) or isinstance(max_faces, bool) or max_faces < 4:
        raise ValueError(f"max_faces must be an int >= 4, got {max_faces!r}")
    return int(max_faces)


def decimate_mesh(verts: np.ndarray, faces: np.ndarray, uvs: np.ndarray, face_uvs: np.ndarray,
                  max_faces: int, name: str = "mesh"
                  ) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Simplify a UV-mapped triangle mesh to at most ``max_faces`` faces (see the module docstring).

    Args:
        verts: ``(V, 3)`` float vertex positions (any unit; metres for the objects), finite.
        faces: ``(F, 3)`` int indices in ``[0, V)``, consistently wound. Vertices should be merged
            by position: seams are found from the UVs, not from split vertices.
        uvs: ``(T, 2)`` float UV coordinates (``[0, 1]`` for a texture; the output is clipped to
            ``[0, 1]``).
        face_uvs: ``(F, 3)`` int indices in ``[0, T)``, the UV of each face corner.
        max_faces: the face budget, an int >= 4.
        name: what to call the mesh in error messages.

    Returns:
        ``(verts (V', 3) float64, faces (F', 3) int64, uvs (T', 2) float64 in [0, 1],
        face_uvs (F', 3) int64)`` with ``F' <= max_faces``; equal UVs are shared. Computed in
        float64 whatever the input dtype. When ``F <= max_faces`` the inputs are returned
        unchanged (converted to these dtypes).

    Raises:
        ValueError: a bad ``max_faces``, shape, index range or non-finite vertex.
        RuntimeError: the budget cannot be reached without breaking the seam structure or the
            manifold (e.g. far more seam corners than the budget allows).
    """
    max_faces = check_max_faces(max_faces)
    verts = np.asarray(verts, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    uvs = np.asarray(uvs, dtype=np.float64)
    face_uvs = np.asarray(face_uvs, dtype=np.int64)
    for arr, label, rows, width in ((verts, "verts", "V", 3), (faces, "faces", "F", 3), (uvs, "uvs", "T", 2),
                                    (face_uvs, "face_uvs", "F", 3)):
        if arr.ndim != 2 or arr.shape[1] != width or len(arr) == 0:
            raise ValueError(f"{label} must be a non-empty ({rows}, {width}) array, got shape {arr.shape}")
    if face_uvs.shape != faces.shape:
        raise ValueError(f"face_uvs must have the shape of faces {faces.shape}, got {face_uvs.shape}")
    if not np.isfinite(verts).all():
        raise ValueError("verts contains non-finite values")
    for idx, label, n in ((faces, "faces", len(verts)), (face_uvs, "face_uvs", len(uvs))):
        if idx.min() < 0 or idx.max() >= n:
            raise ValueError(f"{label} must lie in [0, {n}), got values in [{idx.min()}, {idx.max()}]")
    if len(faces) <= max_faces:
        return verts, faces, uvs, face_uvs
    corner_uv = uvs[face_uvs]
    charts, seam_pairs = _uv_charts_and_seams(faces, corner_uv, len(verts))
    new_v, new_f, origin = _qem_collapse(verts, faces, seam_pairs, max_faces)
    if len(new_f) > max_faces:
        raise RuntimeError(
            f"decimate({max_faces}) of '{name}' stopped at {len(new_f)} faces: no further collapse "
            "keeps the mesh manifold and its UV seams intact; ask for a larger budget"
        )
    new_uvs, new_face_uvs = _reproject_uvs(new_v, new_f, charts[origin], verts, faces, corner_uv, charts)
    return new_v, new_f, new_uvs, new_face_uvs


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
