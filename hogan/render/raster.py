"""Pure-torch triangle rasterizer: per-pixel nearest face, barycentrics and depth.

Conventions (used by every module of :mod:`hogan.render`):

* Screen coordinates are continuous pixel units of the output image: x to the right, y down,
  the image spans ``[0, W] x [0, H]`` and the centre of the pixel in row ``i``, column ``j`` is
  at ``(j + 0.5, i + 0.5)``. Coverage is decided at pixel centres.
* ``z`` is positive camera depth (smaller is nearer). Faces with a vertex at ``z <= 0`` (or a
  non-finite coordinate) are skipped, as are degenerate faces (zero screen-space area).
* A pixel centre is inside a face when all three edge functions are ``>= 0`` (edges are
  inclusive). The edge function of an edge shared by two faces is computed from the same two
  vertices in a canonical order (lower vertex index first) and only its sign differs between
  the faces, so along shared edges the two faces' tests are exact complements: a closed mesh
  has no cracks. Depth ties (a pixel centre exactly on a shared edge, coplanar overlaps) go to
  the smaller face index, which makes the result deterministic and independent of the device.
* The candidates of a face are the pixel centres of its bounding box clipped to the image;
  every decision is the float expression ``fl(fl(fl(A px) + fl(B py)) + C) >= 0`` (in the dtype
  of ``verts``) of :func:`_face_setup`'s edge functions, so the result does not depend on how
  the work is split.

Algorithm (no Python loop over faces or pixels, see the "Row spans" section below): per face
and pixel row the covered centres form one interval of columns (each edge test is monotone
along a row); the intervals come from the edges' crossings, which are exact except within a
bounded rounding error of a pixel centre, where the row is evaluated column by column instead.
Only covered candidates are then emitted, each with an int64 key
``(nearness bits << 32) | (2**32 - 1 - face row)`` (the row of the face in the batch's list of
live faces, which is ordered by face index), and one ``scatter_reduce(amax)`` resolves the
z-buffer with the tie rule built in. Barycentrics and depth are recomputed once per covered
pixel.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence, Tuple

import torch

from hogan.utils.checks import check_tensor

__all__ = ["Fragments", "rasterize", "rasterize_naive", "interpolate", "interpolate_face_attrs"]

_FACE_MASK = 0xFFFFFFFF
# Rows of a face's box handled together as one dense piece of the span stage.
_PIECE_ROWS = 4
# Largest image side: pixel coordinates ``j + 0.5`` and candidate offsets stay exact in float32.
_MAX_SIDE = 1 << 22
# Work per step (cache-sized: the temporaries of one step stay in the CPU caches).
_CAND_STEP = 1 << 17
_PIECE_STEP = 1 << 15


@dataclass(frozen=True)
class Fragments:
    """Result of :func:`rasterize`.

    Attributes:
        pix_to_face: ``(B, H, W)`` int64, index in ``[0, F)`` of the nearest face covering the
            pixel centre, ``-1`` where no face covers it. The index refers to the ``faces``
            tensor passed to :func:`rasterize` (shared by the batch; it is *not* offset by
            ``b * F``).
        bary: ``(B, H, W, 3)`` float (dtype of ``verts``), weights of that face's three
            vertices, non-negative and summing to one; zeros where empty. With
            ``perspective_correct=True`` they interpolate camera-space attributes linearly,
            otherwise screen-space attributes. Not differentiable with respect to ``verts``.
        zbuf: ``(B, H, W)`` float, camera depth ``z`` of the nearest surface at the pixel centre
            (perspective-correct when asked, else the screen-space interpolation of ``z``);
            ``-1`` where empty.
    """

    pix_to_face: torch.Tensor
    bary: torch.Tensor
    zbuf: torch.Tensor

    @property
    def mask(self) -> torch.Tensor:
        """``(B, H, W)`` bool, True where some face covers the pixel."""
        return self.pix_to_face >= 0


def _check_inputs(verts: torch.Tensor, faces: torch.Tensor, image_size: Sequence[int]) -> Tuple[int, int]:
    check_tensor(verts, "verts", (None, None, 3), "float")
    check_tensor(faces, "faces", (None, 3), "int")
    if len(image_size) != 2:
        raise ValueError(f"image_size must be (H, W), got {image_size!r}")
    h, w = int(image_size[0]), int(image_size[1])
    if h <= 0 or w <= 0:
        raise ValueError(f"image_size must be positive, got {image_size!r}")
    if faces.device != verts.device:
        raise ValueError(f"faces is on {faces.device} but verts is on {verts.device}; move both to one device")
    if faces.numel() and (int(faces.min()) < 0 or int(faces.max()) >= verts.shape[1]):
        raise ValueError(
            f"faces index vertices in [{int(faces.min())}, {int(faces.max())}] but verts has "
            f"{verts.shape[1]} vertices; indices must lie in [0, V)"
        )
    return h, w


_EDGE_A = (1, 2, 0)  # edge k joins vertices (k+1)%3 and (k+2)%3
_EDGE_B = (2, 0, 1)


def _face_setup(x: torch.Tensor, y: torch.Tensor, z: torch.Tensor, fv: torch.Tensor, perspective_correct: bool,
                z_ref: float = 0.0):
    """Per-face linear functions of the pixel position for ``n`` faces (edge-major layout).

    Args:
        x, y, z: ``(3, n)`` screen-space coordinates of the faces' vertices (row ``k`` = vertex
            ``k``), float32 or float64.
        fv: ``(3, n)`` int64 their vertex indices (for the canonical edge order).
        z_ref: reference depth of the screen-space nearness (``perspective_correct=False``).

    Returns ``(A, B, C, near)``, each ``(3, n)`` of ``x``'s dtype: row ``k`` of ``A, B, C`` is the
    orientation-normalised edge function of the edge opposite vertex ``k``,
    ``E_k(p) = (A_k * px + B_k * py) + C_k`` (``>= 0`` inside), computed from the edge's two
    vertices in canonical order (lower vertex index first) and then multiplied by +-1, so two
    faces sharing an edge evaluate exact negatives of one float number; ``near`` holds
    ``nA, nB, nC`` of the "nearness" plane, positive inside and larger for nearer points: ``1/z``
    (perspective-correct) or ``z_ref - z`` (screen-space depth), ``nA = (A_0 q_0 + A_1 q_1) +
    A_2 q_2`` with ``q_k = d_k / |2 area|``.
    """
    ea_i, eb_i = list(_EDGE_A), list(_EDGE_B)
    swap = fv[ea_i] > fv[eb_i]
    xa, xb, ya, yb = x[ea_i], x[eb_i], y[ea_i], y[eb_i]
    ax, bx = torch.where(swap, xb, xa), torch.where(swap, xa, xb)
    ay, by = torch.where(swap, yb, ya), torch.where(swap, ya, yb)
    # cross(b - a, p - a) = A px + B py + C
    dy = by - ay
    dx = bx - ax
    ea = -dy
    ec = dy * ax - dx * ay
    area2 = (x[1] - x[0]) * (y[2] - y[0]) - (y[1] - y[0]) * (x[2] - x[0])
    orient = (1.0 - 2.0 * swap.to(x.dtype)) * (1.0 - 2.0 * (area2 < 0).to(x.dtype))[None]  # exact +-1
    ea, eb, ec = ea * orient, dx * orient, ec * orient
    d = 1.0 / z if perspective_correct else z_ref - z
    q = d / area2.abs().clamp_min(torch.finfo(x.dtype).tiny)[None]
    near = torch.stack([(e[0] * q[0] + e[1] * q[1]) + e[2] * q[2] for e in (ea, eb, ec)])
    return ea, eb, ec, near


def rasterize(
    verts: torch.Tensor,
    faces: torch.Tensor,
    image_size: Sequence[int],
    perspective_correct: bool = True,
    max_candidates: int = 1 << 22,
) -> Fragments:
    """Rasterize a batch of triangle meshes that share one face list.

    Args:
        verts: ``(B, V, 3)`` float32 or float64. ``x, y`` in pixel units of the output image
            (x right, y down; the centre of pixel ``(i, j)`` is at ``(j + 0.5, i + 0.5)``), ``z``
            positive camera depth (see :func:`hogan.render.project`). Values outside the image
            are fine: faces are clipped to it. Non-finite vertices disable their faces (use NaN
            to switch parts of a shared mesh off per sample).
        faces: ``(F, 3)`` int64 (any integer dtype), vertex indices in ``[0, V)``, shared by the
            batch; ``F < 2**31``. Winding does not matter (no back-face culling).
        image_size: ``(H, W)``, each at most ``2**22``.
        perspective_correct: if True (the default, for projected camera-space meshes) the
            barycentrics and ``zbuf`` are perspective-correct: ``1/z`` is interpolated linearly
            in screen space. If False, ``z`` itself is interpolated linearly (orthographic / UV
            rasterization).
        max_candidates: bound on the covered (face, pixel) candidates handled at once (and, over
            8, on the face-row pieces of the span stage); any value gives the same result.

    Returns:
        :class:`Fragments` with ``pix_to_face (B, H, W)`` int64 (``-1`` empty), ``bary
        (B, H, W, 3)`` (zeros empty) and ``zbuf (B, H, W)`` (``-1`` empty).

    Depth order is resolved on float32 values (relative resolution about ``1e-7``); closer
    depths count as a tie, which goes to the smaller face index.

    Memory: besides the outputs (``B*H*W*(8 + 16 + 4)`` bytes for float32) and ``O(B*F)``
    per-face tables (a few hundred bytes per live face), the peak is about
    ``64 * max_candidates`` bytes (about 270 MB at the default ``2**22``; on the CPU the work
    goes in cache-sized steps of at most ``2**17`` candidates).

    Not differentiable (use :func:`interpolate` for gradients with respect to attributes).
    """
    height, width = _check_inputs(verts, faces, image_size)
    if max(height, width) > _MAX_SIDE:
        raise ValueError(f"image sides must be at most {_MAX_SIDE}, got {image_size!r}")
    device, dtype = verts.device, verts.dtype
    bsz, nf = verts.shape[0], faces.shape[0]
    if nf >= 2 ** 31:
        raise ValueError(f"at most 2**31 - 1 faces are supported, got {nf}")
    keys = torch.zeros(bsz * height * width, dtype=torch.int64, device=device)
    if nf == 0 or bsz == 0:
        return _finish(keys, None, None, bsz, height, width, dtype, device)
    with torch.no_grad():
        faces = faces.long()
        live = _live_faces(verts.detach(), faces, height, width)
        if live is None:
            return _finish(keys, None, None, bsz, height, width, dtype, device)
        b_of, f_of, xyz, box, z_ref = live
        ea, eb, ec, near = _face_setup(xyz[0], xyz[1], xyz[2], faces.index_select(0, f_of).t(),
                                       perspective_correct, z_ref)
        edges = torch.cat([ea, eb, ec], 0)  # (9, n): A(3), B(3), C(3)
        _raster_spans(edges, near, box, b_of, height, width, keys, max_candidates)
        zcol = 1.0 / xyz[2] if perspective_correct else xyz[2]
        table = torch.cat([edges, zcol], 0)  # (12, n)
    return _finish(keys, table, f_of, bsz, height, width, dtype, device, perspective_correct)


def _live_faces(verts: torch.Tensor, faces: torch.Tensor, height: int, width: int):
    """The faces that can cover a pixel centre, in order of ``b * F + f``.

    Returns ``None`` when there are none, else ``(b (n,) int64 batch index, f (n,) int64 face
    index, xyz (3 coords, 3 vertices, n) screen-space vertices, box (4, n) int64
    [j0, j1, i0, i1], z_ref)``: the pixel-centre bounding box (columns ``j`` with
    ``xmin <= j + 0.5 <= xmax``, rows alike), clipped to the image; ``z_ref`` is one more than
    the largest vertex depth of the faces with a non-empty box. Skipped: non-finite vertices, a
    vertex at ``z <= 0``; faces with zero screen-space area or a box outside the image are kept
    with an empty box (``i1 < i0``), so they cover nothing.
    """
    nv, nf = verts.shape[1], faces.shape[0]
    vok = torch.isfinite(verts).all(-1) & (verts[..., 2] > 0)  # (B, V)
    flat = vok[:, faces].all(-1).reshape(-1).nonzero().squeeze(1)
    if flat.numel() == 0:
        return None
    b_of = torch.div(flat, nf, rounding_mode="floor")
    f_of = flat - b_of * nf
    n = flat.numel()
    gv = (faces.index_select(0, f_of) + (b_of * nv)[:, None]).t().reshape(-1)  # vertex-major
    xyz = verts.reshape(-1, 3).index_select(0, gv).t().reshape(3, 3, n)  # [coord, vertex, face]
    x, y = xyz[0], xyz[1]
    big = float(max(height, width) + 2)
    lo = torch.stack([x.amin(0), y.amin(0)]).clamp_(-2.0, big).sub_(0.5).ceil_().long().clamp_min_(0)  # j0, i0
    hi = torch.stack([x.amax(0), y.amax(0)]).clamp_(-2.0, big).sub_(0.5).floor_().long()
    hi = torch.minimum(hi, torch.tensor([[width - 1], [height - 1]], device=verts.device))  # j1, i1
    area2 = (x[1] - x[0]) * (y[2] - y[0]) - (y[1] - y[0]) * (x[2] - x[0])
    keep = (hi >= lo).all(0) & (area2 != 0)  # degenerate faces cover nothing
    if not bool(keep.any()):
        return None
    # Faces that cannot cover anything stay in the list with an empty box (no rows).
    hi[1].masked_fill_(~keep, -1)
    lo[1].masked_fill_(~keep, 0)
    no_z = torch.full((), float("-inf"), dtype=xyz.dtype, device=xyz.device)
    z_ref = float(torch.where(keep[None], xyz[2], no_z).max()) + 1.0
    return b_of, f_of, xyz, torch.stack([lo[0], hi[0], lo[1], hi[1]]), z_ref


# ----------------------------------------------------------------------------------------------
# Row spans.
#
# Along one pixel row (fixed py) an edge value E(px) = fl(fl(fl(A * px) + fl(B * py)) + C) is a
# composition of monotone roundings of monotone functions of px, hence monotone in px
# (non-decreasing for A > 0, non-increasing for A < 0). The pixels of a row that pass all three
# edge tests therefore form one interval [L, R] of columns: the "left" edges (A > 0) fix L, the
# "right" edges (A < 0) fix R. Each bound is the column where the exact line crosses, unless
# the crossing lies within the rounding error of a pixel centre; that error is bounded per face
# (``_span_setup``). Rows with a crossing too close to a centre, and faces with an edge with
# A == 0 or a large error bound, take an exact fallback that evaluates every column of the row
# with the same float expression (``_exact_spans``). Only the covered candidates are then
# emitted, each with its nearness key (``_emit``).

def _span_setup(a: torch.Tensor, b: torch.Tensor, c: torch.Tensor, i1: torch.Tensor, j1: torch.Tensor):
    """Per-face tables of the row-span estimates.

    Args:
        a, b, c: ``(3, n)`` edge functions ``A, B, C`` of :func:`_face_setup` (float32 or float64).
        i1, j1: ``(n,)`` int64 last row / column of the clipped pixel-centre bounding box.

    Returns ``(10, n)``: ``slope (4), offset (4)`` for the slots (first left, first right, second
    left, second right edge: a face has one or two edges of each kind, a single one fills both of
    its slots) and ``tol (2)`` for the left and right bound. For a row with centre ``py`` the
    slot value ``y = slope * py + offset`` (evaluated in the dtype, mul then add) estimates
    ``x* - 0.5`` for the crossing ``x*`` of a left edge and ``-(x* - 0.5)`` for a right edge.
    With ``m_left = max(y_0, y_2)`` the first column passing the left edges is
    ``L = ceil(m_left)``; with ``m_right = max(y_1, y_3)`` the last one passing the right edges
    is ``R = -ceil(m_right)``; each is exact when ``|ceil(m) - m - 0.5| < tol``. ``tol`` is
    ``-1`` (never exact) on faces that take the exact fallback on every row: an edge with
    ``A == 0``, or a rounding bound that is not comfortably small.

    Error bound (``u`` the unit roundoff, ``b = fl(B py)``): the float edge test differs from the
    sign of the real ``A px + b + C`` only within ``u (2.01 |A| px + 1.01 |B| py)`` of zero, so
    the crossing it implies moves by at most ``u (2.01 px + 1.01 |alpha| py)`` pixels
    (``alpha = -B / A``); computing ``y`` in floats adds at most ``u (4 |alpha| py + 3 |gamma| + 1)``
    (``gamma = -C / A``) and ``ceil(m) - m`` a few ``u``. ``max`` does not increase an error, so
    each side's tolerance is ``0.5`` minus twice the largest such sum over its slots (bounded
    with ``px, py`` at the far box corner).
    """
    dtype = a.dtype
    u = torch.finfo(dtype).eps / 2
    alpha = -b / a
    gamma = -c / a
    pxmax = (j1.to(dtype) + 0.5)[None]
    pymax = (i1.to(dtype) + 0.5)[None]
    delta = (2.0 * u) * (2.01 * pxmax + 5.01 * alpha.abs() * pymax + 3.0 * gamma.abs() + 16.0)
    # A fast face has one or two left edges (A > 0) and one or two right edges (A < 0): the
    # signs of the three A (differences of the same y's) cannot agree. ``single`` is the edge
    # alone on its side, the other two fill the other side's slots.
    left = a > 0
    two_left = left.sum(0) == 2
    sole = left ^ two_left[None]  # the single edge
    k = sole[1].long() + 2 * sole[2].long()
    k1, k2 = (k + 1) % 3, (k + 2) % 3
    idx = torch.where(two_left[None], torch.stack([k1, k, k2, k]), torch.stack([k, k1, k, k2]))
    slow = (a == 0).any(0) | ~torch.isfinite(delta).all(0) | (delta >= 0.25).any(0) | (sole.sum(0) != 1)
    sign = torch.tensor([1.0, -1.0, 1.0, -1.0], dtype=dtype, device=a.device)[:, None]
    slope = torch.gather(alpha, 0, idx) * sign
    offset = torch.gather(gamma - 0.5, 0, idx) * sign
    dsl = torch.gather(delta, 0, idx)
    tol = 0.5 - torch.maximum(dsl[0:2], dsl[2:4])
    out = torch.cat([slope, offset, tol], 0).masked_fill_(slow[None], 0.0)
    out[8:10].masked_fill_(slow[None], -1.0)
    return out


def _segment_ids(starts: torch.Tensor, total: int) -> torch.Tensor:
    """``(total,)`` int64: ``k`` repeated ``counts[k]`` times, given ``starts = cumsum(counts) -
    counts`` (``counts >= 0``, ``total = counts.sum()``), like ``repeat_interleave`` of
    ``arange(m)`` but cheaper: count the segments starting at or before each position (an empty
    segment starts where the next one does, so the last one counted is the position's own)."""
    ids = torch.zeros(total + 1, dtype=torch.long, device=starts.device)
    ids.index_add_(0, starts, torch.ones_like(starts))
    return ids[:total].cumsum_(0).sub_(1)


def _chunk_bounds(counts: torch.Tensor, cap: int):
    """Split ``counts (n,)`` (non-negative int64) into consecutive ranges of total about ``cap``.

    Returns a list of ``(start, end)`` python ints covering ``[0, n)``; each range holds at most
    ``cap`` plus one element's count (every range holds at least one element).
    """
    n = counts.numel()
    if n == 0:
        return []
    cum = counts.cumsum(0)
    total = int(cum[-1])
    if total <= cap:
        return [(0, n)]
    excl = cum - counts
    marks = torch.arange(0, total, cap, device=counts.device, dtype=counts.dtype)
    starts = sorted(set(torch.searchsorted(excl, marks, right=True).sub_(1).clamp_min_(0).tolist()) | {0})
    return list(zip(starts, starts[1:] + [n]))


def _steps(device: torch.device, max_candidates: int):
    """``(candidates, pieces)`` per step: cache-sized on the CPU, ``max_candidates`` elsewhere."""
    cand = max(1, min(max_candidates, 1 << 22))
    if device.type == "cpu":
        cand = min(cand, _CAND_STEP)
        return cand, max(1, min(max_candidates // 8, _PIECE_STEP))
    return cand, max(1, max_candidates // 8)


def _raster_spans(edges, near, box, b_of, height, width, keys, max_candidates):
    """Resolve the z-buffer keys of ``n`` live faces (see the section comment above).

    Args:
        edges: ``(9, n)`` edge functions ``A(3), B(3), C(3)`` (:func:`_face_setup`), columns in
            order of ``b * F + f``.
        near: ``(3, n)`` nearness planes ``nA, nB, nC``.
        box: ``(4, n)`` int64 clipped pixel-centre bounding boxes ``[j0, j1, i0, i1]`` (no rows
            where ``i1 < i0``).
        b_of: ``(n,)`` int64 batch index of each face.
        keys: ``(B * H * W,)`` int64, updated in place with ``scatter_reduce(amax)`` of
            ``(nearness bits << 32) | (2**32 - 1 - column)`` over the covered pixel centres.
        max_candidates: memory bound (see :func:`rasterize`).

    Each face's box rows are cut into pieces of ``_PIECE_ROWS`` rows, evaluated as one dense
    ``(_PIECE_ROWS, pieces)`` block.
    """
    device, dtype = edges.device, edges.dtype
    n = edges.shape[1]
    j0, j1, i0, i1 = box
    bh = i1 - i0 + 1
    kp = _PIECE_ROWS
    npieces = torch.div(bh + (kp - 1), kp, rounding_mode="floor").clamp_min_(0)
    # Everything a piece needs: (10 + 3 + 4, n) floats, (3, n) int64.
    ftab = torch.cat([_span_setup(edges[0:3], edges[3:6], edges[6:9], i1, j1), near, box.to(dtype)], 0)
    itab = torch.stack([(b_of * height + i0) * width, -(torch.arange(n, device=device) + 1), bh])
    ar = torch.arange(kp, device=device)[:, None]
    cand_step, piece_step = _steps(device, max_candidates)
    for s, e in _chunk_bounds(npieces, piece_step):
        cnt = npieces[s:e]
        total = int(cnt.sum())
        starts = cnt.cumsum(0) - cnt
        pf = _segment_ids(starts, total)  # face of each piece (local)
        first = (torch.arange(total, device=device) - starts.index_select(0, pf)).mul_(kp)
        ft = ftab[:, s:e].index_select(1, pf)  # (17, P)
        it = itab[:, s:e].index_select(1, pf)  # (3, P)
        r = first[None] + ar  # (kp, P) row offset inside the box
        valid = r < it[2][None]
        py = (r.to(dtype) + 0.5).add_(ft[15][None])  # i0 + r + 0.5, exact
        y = ft[0:4, None, :] * py[None]
        y.add_(ft[4:8, None, :])
        m = torch.maximum(y[0:2], y[2:4])  # (2, kp, P): left and right bound estimates
        ce = torch.ceil(m)
        ok = (ce - m).sub_(0.5).abs_().lt_(ft[8:10, None, :])
        good = ok[0].logical_and_(ok[1])
        lft = torch.maximum(ce[0], ft[13][None])
        rgt = torch.minimum(ce[1].neg_(), ft[14][None])
        lens = (rgt - lft).add_(1.0).clamp_min_(0.0).long().mul_(valid)
        lft = lft.long()
        bad = valid.logical_and_(good.logical_not_()).nonzero()
        if bad.shape[0]:
            r_b, p_b = bad[:, 0], bad[:, 1]
            face = pf[p_b] + s
            el, er = _exact_spans(edges.index_select(1, face), j0[face], j1[face], py[r_b, p_b])
            lft[r_b, p_b] = el
            lens[r_b, p_b] = (er - el + 1).clamp_min_(0)
        nbpy = ft[11][None] * py  # fl(nB * py)
        rowpix = r.mul_(width).add_(it[0][None])
        _emit(lft.view(-1), lens.view(-1), ft[10].expand(kp, -1).reshape(-1), nbpy.view(-1),
              ft[12].expand(kp, -1).reshape(-1), rowpix.view(-1),
              it[1].to(torch.int32).expand(kp, -1).reshape(-1), keys, cand_step)


def _exact_spans(edges, j0, j1, py):
    """Exact column spans of ``m`` (face, row) pairs by evaluating every column of the box.

    Args:
        edges: ``(9, m)`` edge functions ``A(3), B(3), C(3)`` of each pair's face; j0, j1:
            ``(m,)`` int64 box columns; py: ``(m,)`` row centres (dtype of ``edges``).

    Returns ``(L, R)`` int64 ``(m,)``: the first and last column whose centre passes all three
    edge tests (evaluated as ``fl(fl(fl(A px) + fl(B py)) + C) >= 0``, like every other path),
    ``L > R`` when none does.
    """
    m = edges.shape[1]
    dtype, device = edges.dtype, edges.device
    bw = j1 - j0 + 1
    n = int(bw.sum())
    starts = bw.cumsum(0) - bw
    who = _segment_ids(starts, n)
    col = torch.arange(n, device=device) - (starts - j0).index_select(0, who)
    px = col.to(dtype) + 0.5
    t = edges.index_select(1, who)
    pyw = py.index_select(0, who)
    inside = torch.ones(n, dtype=torch.bool, device=device)
    for k in range(3):
        val = t[k] * px
        val.add_(t[3 + k] * pyw)
        val.add_(t[6 + k])
        inside &= val >= 0
    big = torch.iinfo(torch.int64).max
    lft = torch.full((m,), big, dtype=torch.long, device=device)
    rgt = torch.full((m,), -big, dtype=torch.long, device=device)
    lft.scatter_reduce_(0, who, torch.where(inside, col, torch.full_like(col, big)), reduce="amin")
    rgt.scatter_reduce_(0, who, torch.where(inside, col, torch.full_like(col, -big)), reduce="amax")
    empty = lft == big
    return torch.where(empty, j0 + 1, lft), torch.where(empty, j0, rgt)


def _emit(lft, lens, na, nbpy, nc, rowpix, lo, keys, cap):
    """Scatter the keys of every covered candidate of ``R`` row spans.

    Args:
        lft, lens: ``(R,)`` int64 first column and length (``>= 0``) of each span.
        na, nbpy, nc: ``(R,)`` the nearness plane ``nA``, ``fl(nB * py)`` and ``nC`` of the row.
        rowpix: ``(R,)`` int64 flat pixel index of column 0 of the row.
        lo: ``(R,)`` int32 low key bits of the row's face.
        keys: ``(B * H * W,)`` int64, updated in place.
        cap: candidates per step.

    The nearness of a candidate at column ``j`` is ``fl(fl(fl(nA px) + fl(nB py)) + nC)`` with
    ``px = j + 0.5`` (the evaluation order of every path) and its key
    ``(bits(float32(|near|)) << 32) | bits(lo)``.
    """
    dtype, device = na.dtype, na.device
    for s, e in _chunk_bounds(lens, cap):
        cnt = lens[s:e]
        cum = cnt.cumsum(0)
        total = int(cum[-1])
        if total == 0:
            continue
        starts = cum - cnt
        rid = _segment_ids(starts, total)  # span of each candidate (local)
        shift = lft[s:e] - starts  # column = shift + candidate number
        px = torch.arange(total, device=device, dtype=dtype)
        px.add_((shift.to(dtype) + 0.5).index_select(0, rid))  # exact: |values| < 2**23
        nr = na[s:e].index_select(0, rid).mul_(px)
        nr.add_(nbpy[s:e].index_select(0, rid)).add_(nc[s:e].index_select(0, rid)).abs_()
        if nr.dtype != torch.float32:
            nr = nr.to(torch.float32)
        key = torch.stack([lo[s:e].index_select(0, rid), nr.view(torch.int32)], -1).view(torch.int64).squeeze(-1)
        pix = torch.arange(total, device=device)
        pix.add_(rowpix[s:e].add(shift).index_select(0, rid))
        keys.scatter_reduce_(0, pix, key, reduce="amax")


def _finish(keys, table, f_of, bsz, height, width, dtype, device, perspective_correct=True) -> Fragments:
    """Decode the resolved keys and recompute barycentrics and depth at covered pixels.

    ``table`` is ``(12, n)`` per live face (column ``k`` = row ``k`` of the live-face list):
    ``A(3), B(3), C(3)`` and ``1/z`` or ``z`` of its vertices; the low 32 bits of a key are
    ``2**32 - 1 - k`` for the winner ``k``, ``f_of (n,)`` its face index.

    Per pixel, with ``e_k = max(0, (A_k px + B_k py) + C_k)`` and ``s = (e_0 + e_1) + e_2``:
    perspective-correct ``w_k = e_k / z_k``, ``bary = w / ((w_0 + w_1) + w_2)``, ``zbuf = s /
    ((w_0 + w_1) + w_2)``; else ``bary = e / s`` and ``zbuf = (b_0 z_0 + b_1 z_1) + b_2 z_2``.
    """
    shape = (bsz, height, width)
    npix = keys.shape[0]
    pix = (keys > 0).nonzero().squeeze(1)
    if table is None or pix.numel() == 0:
        return Fragments(
            pix_to_face=torch.full(shape, -1, dtype=torch.int64, device=device),
            bary=torch.zeros(*shape, 3, dtype=dtype, device=device),
            zbuf=torch.full(shape, -1.0, dtype=dtype, device=device),
        )
    row = _FACE_MASK - (keys.index_select(0, pix) & _FACE_MASK)
    r = torch.div(pix, width, rounding_mode="floor")
    px = (pix - r * width).to(dtype).add_(0.5)
    py = (r - torch.div(r, height, rounding_mode="floor") * height).to(dtype).add_(0.5)
    t = table.index_select(1, row)  # (12, N)
    e = t[0:3] * px
    e.add_(t[3:6] * py).add_(t[6:9]).clamp_min_(0)
    esum = (e[0] + e[1]).add_(e[2]).clamp_min_(torch.finfo(dtype).tiny)
    if perspective_correct:
        w = e.mul_(t[9:12])  # proportional to l_k / z_k
        wsum = (w[0] + w[1]).add_(w[2])
        bvals = w.div_(wsum)
        zvals = esum.div_(wsum)
    else:
        bvals = e.div_(esum)
        zb = bvals * t[9:12]
        zvals = (zb[0] + zb[1]).add_(zb[2])
    face = torch.full((npix,), -1, dtype=torch.int64, device=device)
    face.index_copy_(0, pix, f_of.index_select(0, row))
    bary = torch.zeros(npix, 3, dtype=dtype, device=device)
    bary.index_copy_(0, pix, bvals.t())
    zbuf = torch.full((npix,), -1.0, dtype=dtype, device=device)
    zbuf.index_copy_(0, pix, zvals)
    return Fragments(pix_to_face=face.reshape(shape), bary=bary.reshape(*shape, 3), zbuf=zbuf.reshape(shape))


def rasterize_naive(
    verts: torch.Tensor,
    faces: torch.Tensor,
    image_size: Sequence[int],
    perspective_correct: bool = True,
    eps: float = 1e-7,
) -> Tuple[Fragments, torch.Tensor]:
    """Slow, obviously-correct reference for :func:`rasterize` (Python loops, float64).

    For every pixel centre and every face it computes textbook barycentrics
    ``l_k = area(p, v_{k+1}, v_{k+2}) / area(v_0, v_1, v_2)``, keeps faces with all ``l_k >= 0``
    and picks the smallest depth (ties: the smaller face index). Same conventions and outputs
    as :func:`rasterize`.

    Returns:
        ``(fragments, ambiguous)`` where ``ambiguous (B, H, W)`` bool marks pixels whose answer
        depends on rounding: the centre lies within ``eps`` (relative) of an edge of a covering
        face, or two covering faces' depths differ by less than ``eps`` (relative). Compare the
        fast path on the other pixels exactly.
    """
    height, width = _check_inputs(verts, faces, image_size)
    v64 = verts.detach().double().cpu()
    fl = faces.long().cpu().tolist()
    bsz = v64.shape[0]
    p2f = torch.full((bsz, height, width), -1, dtype=torch.int64)
    bary = torch.zeros(bsz, height, width, 3, dtype=torch.float64)
    zbuf = torch.full((bsz, height, width), -1.0, dtype=torch.float64)
    amb = torch.zeros(bsz, height, width, dtype=torch.bool)
    for b in range(bsz):
        vb = v64[b].tolist()
        tris = []
        for fi, (a, bb, c) in enumerate(fl):
            p0, p1, p2 = vb[a], vb[bb], vb[c]
            if min(p0[2], p1[2], p2[2]) <= 0:
                continue
            area = (p1[0] - p0[0]) * (p2[1] - p0[1]) - (p1[1] - p0[1]) * (p2[0] - p0[0])
            if area == 0:
                continue
            tris.append((fi, p0, p1, p2, area))
        for i in range(height):
            py = i + 0.5
            for j in range(width):
                px = j + 0.5
                hits = []
                for fi, p0, p1, p2, area in tris:
                    pts = (p0, p1, p2)
                    lam = []
                    for k in range(3):
                        qa, qb = pts[(k + 1) % 3], pts[(k + 2) % 3]
                        sub = (qb[0] - qa[0]) * (py - qa[1]) - (qb[1] - qa[1]) * (px - qa[0])
                        lam.append(sub / area)
                    if min(lam) < -eps:
                        continue
                    near_edge = min(lam) <= eps
                    if min(lam) < 0:
                        continue
                    if perspective_correct:
                        w = [lam[k] / pts[k][2] for k in range(3)]
                        zi = sum(w)
                        depth = 1.0 / zi
                        bc = [wk / zi for wk in w]
                    else:
                        depth = sum(lam[k] * pts[k][2] for k in range(3))
                        bc = lam
                    hits.append((depth, fi, bc, near_edge))
                # Faces within eps of covering also make the pixel ambiguous.
                for fi, p0, p1, p2, area in tris:
                    pts = (p0, p1, p2)
                    lam = [((pts[(k + 2) % 3][0] - pts[(k + 1) % 3][0]) * (py - pts[(k + 1) % 3][1])
                            - (pts[(k + 2) % 3][1] - pts[(k + 1) % 3][1]) * (px - pts[(k + 1) % 3][0])) / area
                           for k in range(3)]
                    if -eps <= min(lam) < 0:
                        amb[b, i, j] = True
                if not hits:
                    continue
                hits.sort(key=lambda h: (h[0], h[1]))
                depth, fi, bc, near_edge = hits[0]
                p2f[b, i, j] = fi
                bary[b, i, j] = torch.tensor(bc, dtype=torch.float64)
                zbuf[b, i, j] = depth
                if near_edge:
                    amb[b, i, j] = True
                if len(hits) > 1 and abs(hits[1][0] - depth) <= eps * max(1.0, abs(depth)):
                    amb[b, i, j] = True
    frag = Fragments(p2f.to(verts.device), bary.to(verts.device, verts.dtype), zbuf.to(verts.device, verts.dtype))
    return frag, amb.to(verts.device)


def interpolate(fragments: Fragments, faces: torch.Tensor, vertex_attrs: torch.Tensor) -> torch.Tensor:
    """Interpolate per-vertex attributes at every pixel with the fragments' barycentrics.

    Args:
        fragments: from :func:`rasterize` with ``pix_to_face (B, H, W)``.
        faces: ``(F, 3)`` int64, the faces that were rasterized.
        vertex_attrs: ``(B, V, D)`` float (or ``(V, D)``, shared by the batch).

    Returns:
        ``(B, H, W, D)`` in the dtype of ``vertex_attrs``; zeros where ``pix_to_face == -1``.
        Differentiable with respect to ``vertex_attrs``.
    """
    check_tensor(faces, "faces", (None, 3), "int")
    if vertex_attrs.dim() == 2:
        vertex_attrs = vertex_attrs[None].expand(fragments.pix_to_face.shape[0], -1, -1)
    check_tensor(vertex_attrs, "vertex_attrs", (fragments.pix_to_face.shape[0], None, None), "float")
    face_attrs = vertex_attrs[:, faces.long()]  # (B, F, 3, D)
    return interpolate_face_attrs(fragments, face_attrs)


def interpolate_face_attrs(fragments: Fragments, face_attrs: torch.Tensor) -> torch.Tensor:
    """Interpolate per-face-corner attributes (e.g. UVs indexed separately from vertices).

    Args:
        fragments: from :func:`rasterize`.
        face_attrs: ``(B, F, 3, D)`` or ``(F, 3, D)`` float: the attribute at each face's three
            corners, in the order of the face's vertices.

    Returns:
        ``(B, H, W, D)``, zeros where empty; differentiable with respect to ``face_attrs``.
    """
    p2f = fragments.pix_to_face
    bsz = p2f.shape[0]
    if face_attrs.dim() == 3:
        face_attrs = face_attrs[None].expand(bsz, -1, -1, -1)
    check_tensor(face_attrs, "face_attrs", (bsz, None, 3, None), "float")
    nf, dim = face_attrs.shape[1], face_attrs.shape[3]
    if p2f.numel() and int(p2f.max()) >= nf:
        raise ValueError(f"fragments reference face {int(p2f.max())} but face_attrs has only {nf} faces")
    idx = p2f.clamp_min(0).reshape(bsz, -1)  # (B, HW)
    gathered = torch.gather(face_attrs, 1, idx[:, :, None, None].expand(-1, -1, 3, dim))  # (B, HW, 3, D)
    bary = fragments.bary.reshape(bsz, -1, 3, 1).to(face_attrs.dtype)
    out = (gathered * bary).sum(2)
    out = out * (p2f.reshape(bsz, -1, 1) >= 0).to(out.dtype)
    return out.reshape(*p2f.shape, dim)
