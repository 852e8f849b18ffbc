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

Algorithm (no Python loop over faces or pixels): faces are grouped by the size class of their
pixel bounding box; for each class the candidate pixels of all its faces form one dense
``(rows * cols, faces)`` block, evaluated by broadcasting. Each candidate produces an int64
key ``(nearness bits << 32) | (2**32 - 1 - face)`` (negative outside the face) and one
``scatter_reduce(amax)`` per block resolves the z-buffer with the tie rule built in.
Barycentrics and depth are then recomputed once per covered pixel.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence, Tuple

import torch

from hogan.utils.checks import check_tensor

__all__ = ["Fragments", "rasterize", "rasterize_naive", "interpolate", "interpolate_face_attrs"]

# Bounding-box size classes (pixels along one axis); boxes are padded up to the class size.
_SIZE_CLASSES = (1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48, 64, 96, 128, 192, 256, 384, 512, 768, 1024)
_FACE_MASK = 0xFFFFFFFF
# Fixed cost of one block in units of candidate evaluations (a few dozen tensor ops).
_BLOCK_COST = 1 << 15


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


def _face_setup(v: torch.Tensor, fverts: torch.Tensor, perspective_correct: bool, z_ref: float = 0.0):
    """Per-face linear functions of the pixel position for ``n`` faces.

    Args:
        v: ``(n, 3 vertices, 3 coords)`` screen-space vertices of live faces.
        fverts: ``(n, 3)`` their vertex indices (for the canonical edge order).

    Returns ``(n, 12)``: ``A(3), B(3), C(3)`` such that the orientation-normalised edge function
    of the edge opposite vertex ``k`` is ``E_k(p) = (A_k * px + B_k * py) + C_k`` (>= 0 inside),
    computed from the edge's two vertices in canonical order (lower vertex index first) and then
    multiplied by +-1, so two faces sharing an edge evaluate exact negatives of one float number;
    then ``nA, nB, nC``, the "nearness" plane, positive inside and larger for nearer points:
    ``1/z`` (perspective-correct) or ``z_ref - z`` (screen-space depth).
    """
    dev = v.device
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    ia, ib = fverts[:, list(_EDGE_A)], fverts[:, list(_EDGE_B)]
    swap = ia > ib
    ka = torch.where(swap, torch.tensor(_EDGE_B, device=dev), torch.tensor(_EDGE_A, device=dev))
    kb = torch.where(swap, torch.tensor(_EDGE_A, device=dev), torch.tensor(_EDGE_B, device=dev))
    ax, ay = torch.gather(x, 1, ka), torch.gather(y, 1, ka)
    bx, by = torch.gather(x, 1, kb), torch.gather(y, 1, kb)
    # cross(b - a, p - a) = A px + B py + C
    ea = -(by - ay)
    eb = bx - ax
    ec = (by - ay) * ax - (bx - ax) * ay
    area2 = (x[:, 1] - x[:, 0]) * (y[:, 2] - y[:, 0]) - (y[:, 1] - y[:, 0]) * (x[:, 2] - x[:, 0])
    orient = (1.0 - 2.0 * swap.to(v.dtype)) * (1.0 - 2.0 * (area2 < 0).to(v.dtype))[:, None]  # exact +-1
    ea, eb, ec = ea * orient, eb * orient, ec * orient
    d = 1.0 / z if perspective_correct else z_ref - z
    q = d / area2.abs().clamp_min(torch.finfo(v.dtype).tiny)[:, None]
    return torch.cat([ea, eb, ec, (ea * q).sum(1, keepdim=True), (eb * q).sum(1, keepdim=True),
                      (ec * q).sum(1, keepdim=True)], 1)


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
        image_size: ``(H, W)``.
        perspective_correct: if True (the default, for projected camera-space meshes) the
            barycentrics and ``zbuf`` are perspective-correct: ``1/z`` is interpolated linearly
            in screen space. If False, ``z`` itself is interpolated linearly (orthographic / UV
            rasterization).
        max_candidates: bound on the (face, pixel) candidates evaluated at once.

    Returns:
        :class:`Fragments` with ``pix_to_face (B, H, W)`` int64 (``-1`` empty), ``bary
        (B, H, W, 3)`` (zeros empty) and ``zbuf (B, H, W)`` (``-1`` empty).

    Depth order is resolved on float32 values (relative resolution about ``1e-7``); closer
    depths count as a tie, which goes to the smaller face index.

    Memory: besides the outputs (``B*H*W*(8 + 16 + 4)`` bytes for float32) and ``O(B*F)``
    per-face tables (about ``150 * B * F`` bytes), the peak is about ``64 * max_candidates``
    bytes (about 270 MB at the default ``2**22``): one block of int64 keys and indices plus float
    temporaries. A face whose bounding box alone exceeds ``max_candidates`` pixels is processed
    on its own.

    Not differentiable (use :func:`interpolate` for gradients with respect to attributes).
    """
    height, width = _check_inputs(verts, faces, image_size)
    device, dtype = verts.device, verts.dtype
    bsz, nf = verts.shape[0], faces.shape[0]
    if nf >= 2 ** 31:
        raise ValueError(f"at most 2**31 - 1 faces are supported, got {nf}")
    keys = torch.zeros(bsz * height * width, dtype=torch.int64, device=device)
    if nf == 0 or bsz == 0:
        return _finish(keys, None, None, nf, bsz, height, width, dtype, device)
    with torch.no_grad():
        faces = faces.long()
        v = verts.detach()[:, faces]  # (B, F, 3, 3)
        x, y, z = v[..., 0], v[..., 1], v[..., 2]
        valid = torch.isfinite(v).all(-1).all(-1) & (z > 0).all(-1)
        # Pixel-centre bounding box: columns j with xmin <= j + 0.5 <= xmax, clipped to the image.
        big = float(max(height, width) + 2)
        j0 = torch.ceil(torch.nan_to_num(x.amin(-1), nan=big).clamp(-2.0, big) - 0.5).long().clamp_min(0)
        j1 = torch.floor(torch.nan_to_num(x.amax(-1), nan=-2.0).clamp(-2.0, big) - 0.5).long().clamp_max(width - 1)
        i0 = torch.ceil(torch.nan_to_num(y.amin(-1), nan=big).clamp(-2.0, big) - 0.5).long().clamp_min(0)
        i1 = torch.floor(torch.nan_to_num(y.amax(-1), nan=-2.0).clamp(-2.0, big) - 0.5).long().clamp_max(height - 1)
        live = valid & (j1 >= j0) & (i1 >= i0)
        flat = live.reshape(-1).nonzero().squeeze(1)  # flat index b * F + f
        vl = v.reshape(-1, 3, 3)[flat]
        area2 = (vl[:, 1, 0] - vl[:, 0, 0]) * (vl[:, 2, 1] - vl[:, 0, 1]) - (vl[:, 1, 1] - vl[:, 0, 1]) * (vl[:, 2, 0] - vl[:, 0, 0])
        keep = area2 != 0  # degenerate faces cover nothing
        flat, vl = flat[keep], vl[keep]
        if flat.numel() == 0:
            return _finish(keys, None, None, nf, bsz, height, width, dtype, device)
        b_of = flat // nf
        f_of = flat - b_of * nf
        z_ref = float(vl[..., 2].max()) + 1.0
        tab = _face_setup(vl, faces[f_of], perspective_correct, z_ref)  # (n, 12)
        j0, i0 = j0.reshape(-1)[flat], i0.reshape(-1)[flat]
        bw = j1.reshape(-1)[flat] - j0 + 1
        bh = i1.reshape(-1)[flat] - i0 + 1
        classes = torch.tensor(_SIZE_CLASSES, device=device)
        ncls = len(_SIZE_CLASSES) + 1
        cid = torch.bucketize(bh, classes) * ncls + torch.bucketize(bw, classes)
        order = torch.argsort(cid, stable=True)
        cid = cid[order]
        uniq, counts = torch.unique_consecutive(cid, return_counts=True)
        o_j0, o_i0, o_bw, o_bh = j0[order], i0[order], bw[order], bh[order]
        o_b, o_f, o_tab = b_of[order], f_of[order], tab[order]
        # Size classes -> blocks. Neighbouring classes are merged into one block (padded to the
        # larger shape) while the padding costs less than a block's fixed cost.
        groups, start = [], 0
        for c, n in zip(uniq.tolist(), counts.tolist()):
            sl = slice(start, start + n)
            start += n
            khi, kwi = divmod(c, ncls)
            kh = _SIZE_CLASSES[khi] if khi < len(_SIZE_CLASSES) else int(o_bh[sl].max())
            kw = _SIZE_CLASSES[kwi] if kwi < len(_SIZE_CLASSES) else int(o_bw[sl].max())
            groups.append([min(kh, height), min(kw, width), n, [sl]])
        groups.sort(key=lambda g: g[0] * g[1])
        blocks = []
        for g in groups:
            if blocks:
                b = blocks[-1]
                kh, kw = max(b[0], g[0]), max(b[1], g[1])
                if (b[2] + g[2]) * kh * kw <= b[2] * b[0] * b[1] + g[2] * g[0] * g[1] + _BLOCK_COST:
                    blocks[-1] = [kh, kw, b[2] + g[2], b[3] + g[3]]
                    continue
            blocks.append(g)
        for kh, kw, n, slices in blocks:
            idx = torch.cat([torch.arange(sl.start, sl.stop, device=device) for sl in slices])
            # Shift blocks that would cross the right/bottom border back inside the image: the
            # extra candidates lie outside the face's box, hence outside the face.
            bj = o_j0[idx].clamp_max(width - kw)
            bi = o_i0[idx].clamp_max(height - kh)
            bb, bf, bt = o_b[idx], o_f[idx], o_tab[idx]
            per = max(1, max_candidates // (kh * kw))
            for s0 in range(0, n, per):
                e = min(n, s0 + per)
                _raster_block(bj[s0:e], bi[s0:e], bb[s0:e], bf[s0:e], bt[s0:e], kh, kw, height, width, keys)
        # Per-face lookup for the winners: flat (b, f) -> row of `tab` (and of the vertices).
        lookup = torch.full((bsz * nf,), -1, dtype=torch.long, device=device)
        lookup[flat] = torch.arange(flat.numel(), device=device)
        zcol = 1.0 / vl[..., 2] if perspective_correct else vl[..., 2]
        table = torch.cat([tab[:, :9], zcol], 1)
    return _finish(keys, table, lookup, nf, bsz, height, width, dtype, device, perspective_correct)


def _raster_block(bj, bi, bidx, fidx, tab, kh, kw, height, width, keys):
    """Evaluate the ``kh x kw`` candidate pixels of ``n`` faces, laid out ``(kh*kw, n)``.

    ``tab`` is ``(n, 12)``: A(3), B(3), C(3), nA, nB, nC. Updates ``keys`` with
    ``scatter_reduce(amax)`` of ``(nearness bits << 32) | (2**32 - 1 - face)``; candidates
    outside the face get a negative key (the nearness with the sign of the smallest edge value).
    """
    device, dtype = tab.device, tab.dtype
    k = kh * kw
    off = torch.arange(k, device=device)
    dy, dx = off // kw, off % kw
    px = (bj.to(dtype) + 0.5)[None, :] + dx.to(dtype)[:, None]  # (k, n), exact
    py = (bi.to(dtype) + 0.5)[None, :] + dy.to(dtype)[:, None]
    t = tab.t()  # (12, n)
    emin = None
    for e in range(3):
        val = t[e][None] * px
        val.add_(t[3 + e][None] * py)  # (A px + B py) first, then + C: fixed evaluation order
        val.add_(t[6 + e][None])
        emin = val if emin is None else torch.minimum(emin, val)
    # -0.0 + 0.0 == +0.0: a centre exactly on an edge (E == 0, of either zero sign) is inside.
    emin = emin + 0.0
    near = t[9][None] * px
    near.add_(t[10][None] * py).add_(t[11][None])
    near = torch.copysign(near, emin)
    hi = near.to(torch.float32).view(torch.int32)
    lo = (-(fidx + 1)).to(torch.int32)[None, :].expand(k, -1)  # bit pattern of 2**32 - 1 - f
    key = torch.stack([lo, hi], -1).view(torch.int64).squeeze(-1)  # little-endian (hi, lo) pair
    base = (bidx * height + bi) * width + bj  # (n,)
    index = base[None, :] + (dy * width + dx)[:, None]
    keys.scatter_reduce_(0, index.reshape(-1), key.reshape(-1), reduce="amax")


def _finish(keys, table, lookup, nf, bsz, height, width, dtype, device, perspective_correct=True) -> Fragments:
    """Decode the resolved keys and recompute barycentrics and depth at covered pixels.

    ``table`` is ``(n, 12)`` per live face: ``A(3), B(3), C(3)`` and ``1/z`` or ``z`` of its
    vertices; ``lookup`` maps ``b * F + f`` to its row.
    """
    shape = (bsz, height, width)
    pix = (keys > 0).nonzero().squeeze(1)
    if table is None or pix.numel() == 0:
        return Fragments(
            pix_to_face=torch.full(shape, -1, dtype=torch.int64, device=device),
            bary=torch.zeros(*shape, 3, dtype=dtype, device=device),
            zbuf=torch.full(shape, -1.0, dtype=dtype, device=device),
        )
    f = _FACE_MASK - (keys[pix] & _FACE_MASK)
    hw = height * width
    b = pix // hw
    rem = pix - b * hw
    i = rem // width
    j = rem - i * width
    rows = table.index_select(0, lookup[b * nf + f])
    px = (j.to(dtype) + 0.5)[:, None]
    py = (i.to(dtype) + 0.5)[:, None]
    e = ((rows[:, 0:3] * px + rows[:, 3:6] * py) + rows[:, 6:9]).clamp_min(0)
    esum = e.sum(-1, keepdim=True).clamp_min(torch.finfo(dtype).tiny)
    if perspective_correct:
        w = e * rows[:, 9:12]  # proportional to l_k / z_k
        wsum = w.sum(-1, keepdim=True)
        bvals = w / wsum
        zvals = (esum / wsum).squeeze(1)
    else:
        bvals = e / esum
        zvals = (bvals * rows[:, 9:12]).sum(-1)
    face = torch.full((keys.shape[0],), -1, dtype=torch.int64, device=device)
    face[pix] = f
    bary = torch.zeros(keys.shape[0], 3, dtype=dtype, device=device)
    bary[pix] = bvals
    zbuf = torch.full((keys.shape[0],), -1.0, dtype=dtype, device=device)
    zbuf[pix] = zvals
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
