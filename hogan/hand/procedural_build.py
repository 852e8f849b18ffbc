"""The procedural hand's generator: settings, mesh construction, skinning, shape space, UV packing.

:func:`generate_procedural_hand` builds every array of the procedural hand from the numbers in
:class:`ProceduralHandSettings`; :func:`save_procedural_hand` writes them as the byte-stable
``.npz`` that ``python -m hogan.hand.make_procedural_hand`` commits as
``assets/hand/procedural_hand.npz``. Loading the hand at run time needs none of this:
:mod:`hogan.hand.procedural` reads the asset (and imports this module only to regenerate a
missing or stale one). The conventions of the result (axes, joint frames, skinning, shape
space, UV layout, array keys) are described in :mod:`hogan.hand.procedural`.

How the mesh is built (all in the rest pose, metres, deterministic numpy float64):

1. Each finger is a straight three-bone polyline from its MCP joint (``DigitSpec``); the thumb's
   three bones start at the centre of the thenar opening (``ThumbSpec``). A digit is a stack of
   closed superellipse cross-sections ("rings", ``2 * ring_half + 2`` vertices each, vertex 0 on
   the radial side), denser next to the joints and slightly bulged at the knuckles, ending in a
   cap of shrinking rings and one pole vertex at the fingertip. Ring frames are carried along
   the bones by the smallest rotation, so cross-sections do not twist at a bend.
2. The palm is a stack of rings from the wrist opening to just before the knuckles whose
   dorsal columns end on the finger bases, so the last palm ring zips onto the four MCP rings
   (with a small web triangle between neighbouring fingers). A patch of palm cells on the
   radial side is left out: its border loop is the thenar opening, and the thumb's first ring
   is that loop shrunk toward its centre and lifted off the palm.
3. UV charts are built in chart-local metres while the faces are made: the back and the front
   of the palm, one tube per digit segment (unrolled by arc length, each row keeping its own
   perimeter) and one equal-area disc per fingertip. :func:`_pack_charts` shelf-packs them into
   ``[0, 1]^2`` at the largest common scale (bisection), so every chart has one texel density.
4. Skinning weights are smoothstep blends along each bone across its joints (the palm blends
   into the four MCPs by lateral position and into the thumb's CMC by distance to the thenar
   opening); each joint of the regressor is the mean of one ring around it; the shape
   directions are analytic (scale about the wrist, stretch along the bones, cross-section
   growth); joint limits come from the degree tables ``_LIMITS_DEG`` / ``_MCP_ABDUCTION_DEG``.

:func:`settings_hash` hashes the settings, those tables, the format version and
:data:`GENERATOR_REVISION`; the loader uses the bundled asset only when its stored hash is
:data:`hogan.hand.procedural.DEFAULT_SETTINGS_HASH`, the hash of the default settings.
"""
from __future__ import annotations

import hashlib
import io
import json
import math
import os
import zipfile
from dataclasses import asdict, dataclass, field
from typing import Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from hogan.hand.procedural import (
    DEFAULT_ASSET_PATH, FINGER_AXIS, FORMAT_VERSION, JOINT_PARENTS, NUM_BETAS, NUM_JOINTS, PALM_NORMAL,
    _validate_data,
)
from hogan.utils.io import atomic_write_bytes

__all__ = [
    "GENERATOR_REVISION", "DigitSpec", "ThumbSpec", "ProceduralHandSettings", "settings_hash",
    "generate_procedural_hand", "save_procedural_hand",
]

#: Bumped whenever the generator's algorithm changes, so old assets are regenerated.
GENERATOR_REVISION = 1


# ============================================================================ settings
@dataclass(frozen=True)
class DigitSpec:
    """One of the four fingers (rest pose, metres).

    Attributes:
        name: ``"index"``, ``"middle"``, ``"ring"`` or ``"pinky"``.
        joints: its three MANO joint ids (MCP, PIP, DIP).
        base: MCP joint position ``(x, y, z)``.
        spread_deg: angle of the finger direction from +x toward +z (ulnar), degrees.
        lengths: MCP->PIP, PIP->DIP, DIP->tip (the tip is the end of the fingertip).
        widths: lateral width of the cross-section at the MCP and at the start of the tip cap.
        heights: dorsal-palmar thickness at the same two places.
    """

    name: str
    joints: Tuple[int, int, int]
    base: Tuple[float, float, float]
    spread_deg: float
    lengths: Tuple[float, float, float]
    widths: Tuple[float, float]
    heights: Tuple[float, float]


@dataclass(frozen=True)
class ThumbSpec:
    """The thumb (rest pose, metres). Its CMC joint is the centre of the thenar opening.

    Attributes:
        directions: unnormalised directions of the metacarpal, proximal and distal segments.
        lengths: CMC->MCP, MCP->IP, IP->tip.
        pronation_deg: rotation of the thumbnail about the metacarpal, from facing +y (like the
            fingers) toward -z (radial); a relaxed thumb is about 50-60 degrees pronated.
        key_s: stations along the thumb (fractions of the total length) where ``key_widths`` and
            ``key_heights`` are given; linear in between.
        key_widths, key_heights: cross-section size at ``key_s``.
    """

    directions: Tuple[Tuple[float, float, float], ...] = ((0.64, -0.30, -0.70), (0.84, -0.18, -0.51),
                                                           (0.88, -0.12, -0.46))
    lengths: Tuple[float, float, float] = (0.043, 0.030, 0.027)
    pronation_deg: float = 55.0
    key_s: Tuple[float, ...] = (0.22, 0.33, 0.43, 0.73, 1.0)
    key_widths: Tuple[float, ...] = (0.030, 0.025, 0.021, 0.0195, 0.0175)
    key_heights: Tuple[float, ...] = (0.026, 0.021, 0.0185, 0.0165, 0.0145)


def _default_fingers() -> Tuple[DigitSpec, ...]:
    return (
        DigitSpec("index", (1, 2, 3), (0.086, 0.0, -0.0285), -5.0, (0.040, 0.024, 0.021),
                  (0.0195, 0.0150), (0.0170, 0.0125)),
        DigitSpec("middle", (4, 5, 6), (0.089, 0.0, -0.0070), 0.0, (0.044, 0.027, 0.022),
                  (0.0195, 0.0152), (0.0170, 0.0127)),
        DigitSpec("ring", (10, 11, 12), (0.086, 0.0, 0.01375), 5.0, (0.041, 0.026, 0.022),
                  (0.0180, 0.0142), (0.0160, 0.0120)),
        DigitSpec("pinky", (7, 8, 9), (0.079, 0.0, 0.03275), 10.0, (0.032, 0.019, 0.019),
                  (0.0160, 0.0128), (0.0145, 0.0110)),
    )


@dataclass(frozen=True)
class ProceduralHandSettings:
    """Every number the generator uses (metres, radians where noted). Hashed into the asset.

    The defaults give 982 vertices and 1,918 faces: an adult hand of 18.2 cm from the wrist
    joint to the middle fingertip, the palm 8.9 cm long (wrist joint to middle MCP) and 8.3 cm
    wide, fingers 7.0-9.3 cm from MCP to tip, the thumb 10 cm from CMC to tip.
    """

    fingers: Tuple[DigitSpec, ...] = field(default_factory=_default_fingers)
    thumb: ThumbSpec = field(default_factory=ThumbSpec)
    ring_half: int = 4                  # digit rings have 2 * ring_half + 2 vertices
    finger_exponent: float = 2.3        # superellipse exponent of the digit cross-sections
    cap_rings: int = 3                  # latitude steps of each fingertip cap
    cap_length: float = 0.55            # cap length along the bone / tip thickness
    knuckle_bulge: float = 0.05         # relative widening of the cross-section at PIP / DIP
    palm_rings: int = 9                 # rings from the wrist opening to the knuckles
    palm_extra_columns: int = 1         # palm columns beyond the outer fingers on each side
    wrist_x: float = -0.010             # the wrist opening lies here (the wrist joint is at 0)
    wrist_half_width: float = 0.028
    wrist_half_height: float = 0.0150
    palm_edges: Tuple[float, float] = (-0.0395, 0.0430)   # radial / ulnar edge z at the knuckles
    palm_top: float = 0.0100            # dorsal half-thickness at the knuckles
    palm_bottom: float = 0.0108         # palmar half-thickness at the knuckles
    palm_pad: float = 0.0030            # extra palmar thickness mid-palm (thenar/hypothenar pads)
    palm_hollow: float = 0.0030         # the hollow of the palm (raises the palmar centre)
    palm_dome: float = 0.0015           # dorsal doming across the back of the hand
    palm_exponent: Tuple[float, float] = (2.6, 3.2)       # superellipse exponent wrist -> knuckles
    knuckle_gap: float = 0.0075         # palm's last ring lies this far before the MCP ring
    thumb_hole_rings: Tuple[int, int] = (2, 6)            # palm rings bounding the thenar opening
    thumb_hole_columns: Tuple[int, int] = (3, 1)          # palmar / dorsal columns it spans
    thumb_loft: float = 0.85            # first thumb ring: the opening shrunk by this factor
    thumb_lift: float = 0.004           # ... and lifted this far off the palm
    blend_mcp: float = 0.011            # half-widths of the skinning blend across each joint
    blend_pip: float = 0.0085
    blend_dip: float = 0.0065
    blend_cmc: float = 0.020
    thumb_blend_centre: float = 0.0     # CMC blend centre, metres outward from the opening
    blend_thumb_mcp: float = 0.0085
    blend_ip: float = 0.0070
    shape_scales: Tuple[float, ...] = (0.06, 0.07, 0.08, 0.06, 0.08, 0.05, 0.06, 0.08, 0.0, 0.0)
    uv_padding: float = 4.0 / 1024.0    # gap between UV charts (and the border), UV units


def settings_hash(settings: ProceduralHandSettings) -> str:
    """sha256 of the settings, the joint-limit tables, the format version and the generator
    revision: what an asset must match to be used in place of a fresh generation.

    Args:
        settings: the generator settings.

    Returns:
        64 lowercase hex characters. For ``ProceduralHandSettings()`` this is
        :data:`hogan.hand.procedural.DEFAULT_SETTINGS_HASH`.
    """
    blob = json.dumps({"settings": asdict(settings), "format": FORMAT_VERSION, "revision": GENERATOR_REVISION,
                       "limits": _LIMITS_DEG, "mcp_abduction": _MCP_ABDUCTION_DEG}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


# ============================================================================ small geometry helpers
def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _smooth01(t: np.ndarray) -> np.ndarray:
    """Cubic smoothstep on ``[0, 1]`` (clamped)."""
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _blend(s: np.ndarray, centre: float, half: float) -> np.ndarray:
    """0 before ``centre - half``, 1 after ``centre + half``, smoothstep in between."""
    return _smooth01((np.asarray(s, dtype=np.float64) - centre) / (2.0 * half) + 0.5)


def _superellipse(theta: np.ndarray, p: float) -> Tuple[np.ndarray, np.ndarray]:
    """Unit superellipse ``|a|^p + |b|^p = 1`` at parameter angle ``theta``."""
    c, s = np.cos(theta), np.sin(theta)
    return np.sign(c) * np.abs(c) ** (2.0 / p), np.sign(s) * np.abs(s) ** (2.0 / p)


def _ring_angles(n: int) -> np.ndarray:
    """Ring vertex k at angle ``pi - 2 pi k / n``: k = 0 on the radial side (-lateral), then across
    the dorsal side, the ulnar side at ``n / 2``, back across the palmar side. With
    ``lateral = d x up`` this runs positively about the bone direction ``d`` (outward normals).
    Opposite vertices ``k, k + n/2`` are mirror images through the centre, so a ring's mean is
    its centre."""
    return np.pi - 2.0 * np.pi * np.arange(n) / n


def _arc_params(points: np.ndarray, closed: bool) -> Tuple[np.ndarray, float]:
    """Arc-length fractions in ``[0, 1]`` of a polyline's vertices (closed: back to the start)."""
    pts = np.concatenate([points, points[:1]]) if closed else points
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    total = float(cum[-1])
    return cum / total, total


def _resample_closed(points: np.ndarray, fractions: np.ndarray) -> np.ndarray:
    """Points at arc-length ``fractions`` along the closed polyline ``points``."""
    par, _ = _arc_params(points, closed=True)
    pts = np.concatenate([points, points[:1]])
    return np.stack([np.interp(fractions, par, pts[:, k]) for k in range(3)], axis=1)


def _rotate(v: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotate vectors ``v (..., 3)`` about the unit ``axis`` by ``angle`` radians (Rodrigues)."""
    c, s = math.cos(angle), math.sin(angle)
    return v * c + np.cross(axis, v) * s + axis * (v @ axis)[..., None] * (1.0 - c)


def _transport(frame_u: np.ndarray, d_from: np.ndarray, d_to: np.ndarray) -> np.ndarray:
    """Carry the unit vector ``frame_u`` (perpendicular to ``d_from``) by the smallest rotation
    taking ``d_from`` to ``d_to``, so cross-sections do not twist at a bend."""
    axis = np.cross(d_from, d_to)
    sin = np.linalg.norm(axis)
    if sin < 1e-12:
        return frame_u.copy()
    angle = math.atan2(sin, float(d_from @ d_to))
    return _unit(_rotate(frame_u, axis / sin, angle))


# ============================================================================ mesh builder
class _Builder:
    """Grows a vertex list, faces, per-corner UV ids and UV charts (in chart-local metres)."""

    def __init__(self) -> None:
        self.points: List[np.ndarray] = []
        self.owner: List[np.ndarray] = []       # -1 palm, else digit index 0..4 (4 = thumb)
        self.axial: List[np.ndarray] = []       # coordinate along the digit from its first joint
        self.centre: List[np.ndarray] = []      # cross-section centre (the bone axis) of digit rings
        self.nv = 0
        self.faces: List[Tuple[int, int, int]] = []
        self.face_uv: List[Tuple[int, int, int]] = []
        self.face_chart: List[int] = []
        self.uv: List[Tuple[float, float]] = []
        self.uv_chart: List[int] = []
        self.chart_names: List[str] = []

    def add(self, pts: np.ndarray, owner: int, axial: np.ndarray, centre: np.ndarray) -> np.ndarray:
        pts = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
        n = len(pts)
        self.points.append(pts)
        self.owner.append(np.full(n, owner, dtype=np.int64))
        self.axial.append(np.broadcast_to(np.asarray(axial, dtype=np.float64), (n,)).copy())
        self.centre.append(np.broadcast_to(np.asarray(centre, dtype=np.float64), (n, 3)).copy())
        ids = np.arange(self.nv, self.nv + n)
        self.nv += n
        return ids

    def move(self, ids: np.ndarray, new_points: np.ndarray) -> None:
        flat = np.concatenate(self.points)
        flat[ids] = new_points
        self.points = [flat]

    def chart(self, name: str) -> int:
        self.chart_names.append(name)
        return len(self.chart_names) - 1

    def add_uv(self, chart: int, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        u, v = np.broadcast_arrays(np.atleast_1d(np.asarray(u, dtype=np.float64)),
                                   np.atleast_1d(np.asarray(v, dtype=np.float64)))
        start = len(self.uv)
        self.uv.extend(zip(u.tolist(), v.tolist()))
        self.uv_chart.extend([chart] * u.size)
        return np.arange(start, start + u.size)

    def tri(self, vids: Sequence[int], uvids: Sequence[int], chart: int) -> None:
        self.faces.append((int(vids[0]), int(vids[1]), int(vids[2])))
        self.face_uv.append((int(uvids[0]), int(uvids[1]), int(uvids[2])))
        self.face_chart.append(chart)

    def stitch(self, chart: int, a_v, a_uv, a_par, b_v, b_uv, b_par) -> None:
        """Triangulate the strip between open rows ``a`` (proximal) and ``b`` (distal).

        The rows run the same way (their first vertices face each other, as do their last);
        the zipper advances the row whose next vertex has the smaller parameter, so with both
        rows monotone in the chart's u the triangles tile the strip without overlap. Triangles
        are counter-clockwise in (u, v) with v from ``a`` to ``b``, which is outward-facing for
        rows running positively about the strip's axis.
        """
        i = j = 0
        na, nb = len(a_v) - 1, len(b_v) - 1
        while i < na or j < nb:
            adv_a = j == nb or (i < na and a_par[i + 1] <= b_par[j + 1])
            if adv_a:
                self.tri((a_v[i], a_v[i + 1], b_v[j]), (a_uv[i], a_uv[i + 1], b_uv[j]), chart)
                i += 1
            else:
                self.tri((a_v[i], b_v[j + 1], b_v[j]), (a_uv[i], b_uv[j + 1], b_uv[j]), chart)
                j += 1


def _tube_chart(b: _Builder, name: str, rings: List[np.ndarray], first_row: Optional[Tuple] = None) -> None:
    """A cylindrical chart over consecutive closed rings (vertex id arrays, all the same length,
    vertex 0 on the seam). ``first_row`` optionally replaces the first ring by a closed loop of a
    different size: ``(vertex ids, arc fractions)``, its vertex 0 facing the rings' vertex 0.

    u = (arc fraction - 1/2) x the row's perimeter, v = cumulative mean row spacing (metres).
    Rows are monotone in u, so the zippered triangles cannot overlap in the chart."""
    pts = np.concatenate(b.points)
    chart = b.chart(name)
    rows = []  # (vertex ids with the seam repeated, params in [0, 1], positions)
    if first_row is not None:
        ids, par = first_row
        rows.append((np.concatenate([ids, ids[:1]]), np.concatenate([par, [1.0]]), pts[ids]))
    for ring in rings:
        par, _ = _arc_params(pts[ring], closed=True)
        rows.append((np.concatenate([ring, ring[:1]]), par, pts[ring]))
    v = [0.0]
    for (_, par0, p0), (_, par1, p1) in zip(rows[:-1], rows[1:]):
        v.append(v[-1] + float(np.linalg.norm(p1 - _resample_closed(p0, par1[:-1]), axis=1).mean()))
    # Each row keeps its own perimeter (a trapezoid chart), so tapering tubes and the wide
    # thenar opening keep about the same texel density as the rest.
    uv_rows = [b.add_uv(chart, (par - 0.5) * _arc_params(p, True)[1], vv) for (_, par, p), vv in zip(rows, v)]
    for k in range(len(rows) - 1):
        (av, apar, _), (bv, bpar, _) = rows[k], rows[k + 1]
        b.stitch(chart, av, uv_rows[k], apar, bv, uv_rows[k + 1], bpar)


def _cap_chart(b: _Builder, name: str, rings: List[np.ndarray], pole: int) -> None:
    """A disc chart over the last tube ring, the cap rings and the pole vertex: polar
    coordinates with angle = the ring's arc fraction and an equal-area radius (the disc inside
    a ring has the surface area of the cap beyond it), so the texel density stays uniform."""
    pts = np.concatenate(b.points)
    chart = b.chart(name)
    n = len(rings[0])

    def tri_area(p0, p1, p2):
        return 0.5 * np.linalg.norm(np.cross(p1 - p0, p2 - p0), axis=-1).sum()

    chain = [pts[r] for r in rings]
    band = []
    for p0, p1 in zip(chain[:-1], chain[1:]):
        q0, q1 = np.roll(p0, -1, axis=0), np.roll(p1, -1, axis=0)
        band.append(tri_area(p0, q0, q1) + tri_area(p0, q1, p1))
    fan = tri_area(chain[-1], np.roll(chain[-1], -1, axis=0), pts[pole][None])
    beyond = np.cumsum([fan] + band[::-1])[::-1]  # cap area beyond each ring, outermost first
    radius = np.sqrt(beyond / np.pi)
    uv_rows = []
    for ring, r in zip(rings, radius):
        par, _ = _arc_params(pts[ring], closed=True)
        ang = 2.0 * np.pi * par
        uv_rows.append(b.add_uv(chart, r * np.cos(ang), r * np.sin(ang)))
    for k in range(len(rings) - 1):
        a = np.concatenate([rings[k], rings[k][:1]])
        c = np.concatenate([rings[k + 1], rings[k + 1][:1]])
        par = np.linspace(0.0, 1.0, n + 1)
        b.stitch(chart, a, uv_rows[k], par, c, uv_rows[k + 1], par)
    last = np.concatenate([rings[-1], rings[-1][:1]])
    centre_uv = b.add_uv(chart, 0.0, 0.0)[0]
    for k in range(n):
        b.tri((last[k], last[k + 1], pole), (uv_rows[-1][k], uv_rows[-1][k + 1], centre_uv), chart)


# ============================================================================ the generator
_LIMITS_DEG = {  # (flexion, abduction, twist) x (min, max), degrees, per joint kind
    "mcp": ((-20.0, 90.0), None, (-7.0, 7.0)),
    "pip": ((-3.0, 105.0), (-3.0, 3.0), (-3.5, 3.5)),
    "dip": ((-6.0, 80.0), (-3.0, 3.0), (-3.0, 3.0)),
    "cmc": ((-15.0, 40.0), (-8.0, 45.0), (-15.0, 30.0)),
    "thumb_mcp": ((-12.0, 58.0), (-7.0, 7.0), (-9.0, 9.0)),
    "ip": ((-15.0, 80.0), (-3.5, 3.5), (-4.5, 4.5)),
}
# MCP abduction (positive = toward the thumb) differs per finger.
_MCP_ABDUCTION_DEG = {"index": (-12.0, 20.0), "middle": (-15.0, 15.0), "ring": (-17.0, 10.0),
                      "pinky": (-26.0, 10.0)}


def _joint_limits_table(settings: ProceduralHandSettings) -> np.ndarray:
    """``(15, 3, 2)`` radians, rows for joints 1..15, columns flexion / abduction / twist."""
    out = np.zeros((NUM_JOINTS - 1, 3, 2))
    for f in settings.fingers:
        for kind, j in zip(("mcp", "pip", "dip"), f.joints):
            rows = list(_LIMITS_DEG[kind])
            if kind == "mcp":
                rows[1] = _MCP_ABDUCTION_DEG[f.name]
            out[j - 1] = np.radians(np.asarray(rows, dtype=np.float64))
    for kind, j in zip(("cmc", "thumb_mcp", "ip"), (13, 14, 15)):
        out[j - 1] = np.radians(np.asarray(_LIMITS_DEG[kind], dtype=np.float64))
    return out


def _finger_stations(lengths: Sequence[float], s_cap: float) -> Tuple[np.ndarray, Tuple[int, int, int]]:
    """Ring stations along a finger (denser next to the joints) and the indices of the rings at
    the PIP, the DIP and the start of the cap."""
    l1, l2, _ = lengths
    seg1 = np.array([0.0, 0.2, 0.5, 0.8, 1.0]) * l1
    seg2 = l1 + np.array([0.3, 0.7, 1.0]) * l2
    seg3 = l1 + l2 + np.array([0.5, 1.0]) * (s_cap - l1 - l2)
    s = np.concatenate([seg1, seg2, seg3])
    return s, (4, 7, 9)


def _thumb_stations(lengths: Sequence[float], s_first: float, s_cap: float
                    ) -> Tuple[np.ndarray, Tuple[int, int, int]]:
    lm, lp, _ = lengths
    meta = np.array([s_first, 0.55 * lm, 0.8 * lm, lm])
    prox = lm + np.array([0.35, 0.7, 1.0]) * lp
    dist = lm + lp + np.array([0.5, 1.0]) * (s_cap - lm - lp)
    return np.concatenate([meta, prox, dist]), (3, 6, 8)


def _section(centre: np.ndarray, lat: np.ndarray, up: np.ndarray, width: float, height: float,
             n: int, p: float) -> np.ndarray:
    """``(n, 3)`` superellipse cross-section in the plane spanned by ``lat`` and ``up``."""
    a, b = _superellipse(_ring_angles(n), p)
    return centre + 0.5 * width * a[:, None] * lat + 0.5 * height * b[:, None] * up


class _Digit:
    """Rest geometry of one digit: bone polyline, ring stations, cross-section frames."""

    def __init__(self, origin: np.ndarray, dirs: Sequence[np.ndarray], lengths: Sequence[float],
                 up0: np.ndarray) -> None:
        self.origin = np.asarray(origin, dtype=np.float64)
        self.dirs = [_unit(np.asarray(d, dtype=np.float64)) for d in dirs]
        self.lengths = [float(x) for x in lengths]
        self.joint_s = np.concatenate([[0.0], np.cumsum(self.lengths)])  # joints and the tip
        self.points = [self.origin]
        for d, length in zip(self.dirs, self.lengths):
            self.points.append(self.points[-1] + length * d)
        ups = [_unit(up0 - (up0 @ self.dirs[0]) * self.dirs[0])]
        for d0, d1 in zip(self.dirs[:-1], self.dirs[1:]):
            ups.append(_transport(ups[-1], d0, d1))
        self.ups = ups

    @property
    def length(self) -> float:
        return float(self.joint_s[-1])

    def segment(self, s: float) -> int:
        return int(np.clip(np.searchsorted(self.joint_s, s, side="right") - 1, 0, len(self.dirs) - 1))

    def centre(self, s: float) -> np.ndarray:
        k = self.segment(s)
        return self.points[k] + (s - self.joint_s[k]) * self.dirs[k]

    def frame(self, s: float) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(direction, lateral, up)`` at ``s``; at an interior joint the bisector of the two
        bones, so the ring there sits symmetrically in the bend."""
        k = self.segment(s)
        d, up = self.dirs[k], self.ups[k]
        for j in range(1, len(self.dirs)):
            if abs(s - self.joint_s[j]) < 1e-12:
                d = _unit(self.dirs[j - 1] + self.dirs[j])
                up = _transport(self.ups[j - 1], self.dirs[j - 1], d)
        return d, _unit(np.cross(d, up)), up


def _digit_rings(b: _Builder, digit: _Digit, owner: int, stations: np.ndarray, size, n: int, p: float,
                 cap_rings: int, cap_len: float) -> Tuple[List[np.ndarray], List[np.ndarray], int]:
    """Add a digit's tube rings, cap rings and tip pole. ``size(s) -> (width, height)``.

    Returns ``(tube rings, cap rings, pole id)``; the last tube ring starts the cap."""
    tube = []
    for s in stations:
        _, lat, up = digit.frame(float(s))
        c = digit.centre(float(s))
        w, h = size(float(s))
        tube.append(b.add(_section(c, lat, up, w, h, n, p), owner, s, c))
    s_cap = float(stations[-1])
    d, lat, up = digit.frame(s_cap)
    w, h = size(s_cap)
    caps = []
    for i in range(1, cap_rings):
        phi = 0.5 * np.pi * i / cap_rings
        s = s_cap + cap_len * math.sin(phi)
        c = digit.centre(s_cap) + cap_len * math.sin(phi) * d
        caps.append(b.add(_section(c, lat, up, w * math.cos(phi), h * math.cos(phi), n, p), owner, s,
                          digit.centre(s_cap)))
    tip = digit.centre(s_cap) + cap_len * d
    pole = int(b.add(tip[None], owner, s_cap + cap_len, digit.centre(s_cap))[0])
    return tube, caps, pole


def _palm_profile(st: ProceduralHandSettings, t: np.ndarray) -> Dict[str, np.ndarray]:
    """Cross-section parameters of the palm at ``t`` (0 at the wrist joint, 1 at the knuckles)."""
    t = np.asarray(t, dtype=np.float64)
    zr = -st.wrist_half_width + (st.palm_edges[0] + st.wrist_half_width) * _smooth01(t / 0.6)
    zu = st.wrist_half_width + (st.palm_edges[1] - st.wrist_half_width) * _smooth01(t / 0.45)
    hump = np.sin(np.pi * np.clip(t, 0.0, 1.0))
    return {
        "zr": zr, "zu": zu,
        "yc": -0.001 * _smooth01(t) - 0.0015 * hump,
        "top": st.wrist_half_height + (st.palm_top - st.wrist_half_height) * _smooth01(t / 0.7),
        "bottom": st.wrist_half_height + (st.palm_bottom - st.wrist_half_height) * t + st.palm_pad * hump ** 2,
        "p": st.palm_exponent[0] + (st.palm_exponent[1] - st.palm_exponent[0]) * t,
        "dome": st.palm_dome * np.sin(0.5 * np.pi * np.clip(t, 0.0, 1.0)),
        "hollow": st.palm_hollow * hump ** 2,
    }


def _palm_section(st: ProceduralHandSettings, t: float, x_cols: np.ndarray, x_sides: Tuple[float, float],
                  zeta: np.ndarray) -> np.ndarray:
    """One palm ring, ``(2Q + 2, 3)``: radial side, Q dorsal columns (radial -> ulnar), ulnar
    side, Q palmar columns (ulnar -> radial); the same order as the digit rings."""
    pr = _palm_profile(st, t)
    half, mid = 0.5 * (pr["zu"] - pr["zr"]), 0.5 * (pr["zu"] + pr["zr"])
    z = mid + zeta * half
    g = (1.0 - np.abs(zeta) ** pr["p"]) ** (1.0 / pr["p"])
    y_top = pr["yc"] + pr["top"] * g + pr["dome"] * (1.0 - zeta ** 2)
    y_bot = pr["yc"] - pr["bottom"] * g + pr["hollow"] * np.exp(-(zeta / 0.45) ** 2)
    top = np.stack([x_cols, y_top, z], axis=1)
    bot = np.stack([x_cols, y_bot, z], axis=1)[::-1]
    side_r = np.array([[x_sides[0], pr["yc"], pr["zr"]]])
    side_u = np.array([[x_sides[1], pr["yc"], pr["zu"]]])
    return np.concatenate([side_r, top, side_u, bot])


def generate_procedural_hand(settings: Optional[ProceduralHandSettings] = None) -> Dict[str, np.ndarray]:
    """Build the procedural hand (deterministic: the same settings give byte-identical arrays).

    Args:
        settings: generator settings; ``None`` uses the defaults.

    Returns:
        A dict of numpy arrays (``V`` vertices, ``F`` faces, ``T`` UV coordinates, ``C`` charts):

        * ``v_template (V, 3)`` float64 metres, rest pose (axes: :mod:`hogan.hand.procedural`);
        * ``faces (F, 3)`` int64, outward (counter-clockwise seen from outside);
        * ``weights (V, 16)`` float64 >= 0, rows sum to 1;
        * ``shapedirs (V, 3, 10)`` float64 metres per unit beta;
        * ``J_regressor (16, V)`` float64 >= 0, rows sum to 1;
        * ``parents (16,)`` int64 (-1 root); ``tip_ids (5,)`` int64 (thumb, index, middle, ring,
          pinky);
        * ``uvs (T, 2)`` float64 in [0, 1]; ``face_uvs (F, 3)`` int64; ``face_charts (F,)``
          int64; ``chart_names (C,)`` str;
        * ``joint_limits (15, 3, 2)``, ``joint_frames (15, 3, 3)``, ``flexion_axes (15, 3)``
          float64 (radians; unit vectors in the rest frame);
        * ``vertex_joint (V,)`` int64 the joint with the largest weight (a part label);
        * ``format_version ()`` int64, ``settings_hash ()`` str.
    """
    st = ProceduralHandSettings() if settings is None else settings
    _validate_settings(st)
    m = st.ring_half
    n = 2 * m + 2
    b = _Builder()
    up_y = np.array([0.0, 1.0, 0.0])

    # ---- finger geometry first: the palm's last ring is fitted to the finger bases.
    fingers = []
    for f in st.fingers:
        a = math.radians(f.spread_deg)
        d = np.array([math.cos(a), 0.0, math.sin(a)])
        digit = _Digit(np.asarray(f.base), [d, d, d], f.lengths, up_y)
        cap_len = st.cap_length * f.heights[1]
        s_cap = digit.length - cap_len
        stations, joint_rings = _finger_stations(f.lengths, s_cap)
        fingers.append((f, digit, stations, joint_rings, cap_len, s_cap))

    def finger_size(f: DigitSpec, s_cap: float):
        l1, l2 = f.lengths[0], f.lengths[1]

        def size(s: float) -> Tuple[float, float]:
            t = min(max(s / s_cap, 0.0), 1.0)
            bulge = 1.0 + st.knuckle_bulge * (math.exp(-((s - l1) / 0.006) ** 2)
                                              + math.exp(-((s - l1 - l2) / 0.005) ** 2))
            return ((f.widths[0] + (f.widths[1] - f.widths[0]) * t) * bulge,
                    (f.heights[0] + (f.heights[1] - f.heights[0]) * t) * bulge)
        return size

    base_rings = []
    for f, digit, stations, _, _, s_cap in fingers:
        _, lat, up = digit.frame(0.0)
        w, h = finger_size(f, s_cap)(0.0)
        base_rings.append(_section(digit.origin, lat, up, w, h, n, st.finger_exponent))

    # ---- palm: knuckle targets (x, z) of the dorsal columns, radial -> ulnar.
    e = st.palm_extra_columns
    top = [r[1:m + 1] for r in base_rings]
    cols: List[np.ndarray] = []
    first = top[0][0]
    for k in range(e, 0, -1):
        cols.append(np.array([base_rings[0][0, 0], 0.0, first[2] + (st.palm_edges[0] - first[2]) * k / (e + 1)]))
    for i in range(4):
        cols.extend(list(top[i]))
        if i < 3:
            cols.append(0.5 * (base_rings[i][m + 1] + base_rings[i + 1][0]))
    last = top[3][-1]
    for k in range(1, e + 1):
        cols.append(np.array([base_rings[3][m + 1, 0], 0.0, last[2] + (st.palm_edges[1] - last[2]) * k / (e + 1)]))
    cols_arr = np.asarray(cols)
    q = len(cols_arr)
    x_knuckle = cols_arr[:, 0] - st.knuckle_gap
    x_side_knuckle = (base_rings[0][0, 0] - st.knuckle_gap, base_rings[3][m + 1, 0] - st.knuckle_gap)
    prk = _palm_profile(st, np.array(1.0))
    zeta_k = (cols_arr[:, 2] - 0.5 * (prk["zu"] + prk["zr"])) / (0.5 * (prk["zu"] - prk["zr"]))
    zeta_w = -np.cos(np.pi * (np.arange(q) + 1.0) / (q + 1.0))
    n_palm = 2 * q + 2
    palm_rings = []
    ts = [0.0] + [(r - 1.0) / (st.palm_rings - 2.0) for r in range(1, st.palm_rings)]
    for r, t in enumerate(ts):
        mix = float(_smooth01(np.array(t)))
        zeta = zeta_w + (zeta_k - zeta_w) * mix
        if r == 0:
            x_cols, x_sides = np.full(q, st.wrist_x), (st.wrist_x, st.wrist_x)
        else:
            x_cols, x_sides = t * x_knuckle, (t * x_side_knuckle[0], t * x_side_knuckle[1])
        ring_pts = _palm_section(st, t, x_cols, x_sides, zeta)
        palm_rings.append(b.add(ring_pts, -1, 0.0, ring_pts.mean(0)))
    assert len(palm_rings[0]) == n_palm

    # ---- the thenar opening: a patch of palm cells around the radial side is left out.
    ra, rb = st.thumb_hole_rings
    kb, kt = st.thumb_hole_columns
    around = [n_palm - kb + k for k in range(kb)] + list(range(kt + 1))
    skip = {(r, k) for r in range(ra, rb) for k in around[:-1]}
    loop = ([palm_rings[ra][k] for k in around] + [palm_rings[r][around[-1]] for r in range(ra + 1, rb)]
            + [palm_rings[rb][k] for k in around[::-1]] + [palm_rings[r][around[0]] for r in range(rb - 1, ra, -1)])
    hole = np.asarray(loop, dtype=np.int64)

    # ---- palm charts (dorsal: radial side .. ulnar side across the back; palmar: the rest).
    pts = np.concatenate(b.points)
    dorsal_idx = np.arange(0, q + 2)
    palmar_idx = np.concatenate([np.arange(q + 1, n_palm), [0]])
    web_pairs = []
    for name, idx in (("palm_back", dorsal_idx), ("palm_front", palmar_idx)):
        chart = b.chart(name)
        rows_v = [ring[idx] for ring in palm_rings]
        v_acc = [0.0]
        for r0, r1 in zip(rows_v[:-1], rows_v[1:]):
            v_acc.append(v_acc[-1] + float(np.linalg.norm(pts[r1] - pts[r0], axis=1).mean()))
        rows_uv, rows_u = [], []
        for rv, vv in zip(rows_v, v_acc):
            par, total = _arc_params(pts[rv], closed=False)
            u = (par - 0.5) * total
            rows_u.append(u)
            rows_uv.append(b.add_uv(chart, u, vv))
        for r in range(st.palm_rings - 1):
            for c in range(len(idx) - 1):
                if (r, int(idx[c])) in skip:
                    continue
                a0, a1 = rows_v[r][c], rows_v[r][c + 1]
                b0, b1 = rows_v[r + 1][c], rows_v[r + 1][c + 1]
                ua0, ua1 = rows_uv[r][c], rows_uv[r][c + 1]
                ub0, ub1 = rows_uv[r + 1][c], rows_uv[r + 1][c + 1]
                b.tri((a0, a1, b1), (ua0, ua1, ub1), chart)
                b.tri((a0, b1, b0), (ua0, ub1, ub0), chart)
        web_pairs.append((chart, rows_v[-1], rows_uv[-1], rows_u[-1], v_acc[-1]))

    # ---- fingers: tubes, caps and the knuckle strips into the palm's last ring.
    finger_rings = []
    tips: Dict[str, int] = {}
    for fi, (f, digit, stations, joint_rings, cap_len, s_cap) in enumerate(fingers):
        tube, caps, pole = _digit_rings(b, digit, fi, stations, finger_size(f, s_cap), n,
                                        st.finger_exponent, st.cap_rings, cap_len)
        finger_rings.append((tube, caps, pole, joint_rings))
        tips[f.name] = pole
        i_pip, i_dip, i_cap = joint_rings
        _tube_chart(b, f"{f.name}_1", tube[: i_pip + 1])
        _tube_chart(b, f"{f.name}_2", tube[i_pip: i_dip + 1])
        _tube_chart(b, f"{f.name}_3", tube[i_dip: i_cap + 1])
        _cap_chart(b, f"{f.name}_tip", [tube[i_cap]] + caps, pole)
    pts = np.concatenate(b.points)
    bounds = [0, 1 + e + m, 2 + e + 2 * m, 3 + e + 3 * m, q + 1]
    passes = [
        [finger_rings[i][0][0][: m + 2] for i in range(4)],                                     # dorsal
        [np.concatenate([finger_rings[i][0][0][m + 1:], finger_rings[i][0][0][:1]]) for i in (3, 2, 1, 0)],
    ]
    for (chart, palm_v, palm_uv, palm_u, v_last), chains in zip(web_pairs, passes):
        walk_u = []
        # Pull the finger rows apart at each web so the web triangles keep some UV area.
        webs = [0.3 * float(np.linalg.norm(pts[chains[i][-1]] - pts[chains[i + 1][0]])) for i in range(3)]
        gaps = [0.0] + webs + [0.0]
        for i, chain in enumerate(chains):
            par, _ = _arc_params(pts[chain], closed=False)
            u0, u1 = palm_u[bounds[i]] + gaps[i], palm_u[bounds[i + 1]] - gaps[i + 1]
            walk_u.append(u0 + (u1 - u0) * par)
        step = float(np.mean([np.min(np.linalg.norm(pts[palm_v] - pts[c][:, None], axis=2), axis=1).mean()
                              for c in chains]))
        walk_uv = [b.add_uv(chart, u, v_last + step) for u in walk_u]
        for i, chain in enumerate(chains):
            seg = palm_v[bounds[i]: bounds[i + 1] + 1]
            seg_uv = palm_uv[bounds[i]: bounds[i + 1] + 1]
            pa, _ = _arc_params(pts[seg], closed=False)
            pb, _ = _arc_params(pts[chain], closed=False)
            b.stitch(chart, seg, seg_uv, pa, chain, walk_uv[i], pb)
            if i < 3:  # the web between this finger and the next
                nxt = chains[i + 1]
                b.tri((seg[-1], nxt[0], chain[-1]), (seg_uv[-1], walk_uv[i + 1][0], walk_uv[i][-1]), chart)

    # ---- thumb: starts at the thenar opening (its CMC joint is the opening's centre).
    th = st.thumb
    cmc = pts[hole].mean(0)
    d_meta = _unit(np.asarray(th.directions[0], dtype=np.float64))
    u0 = _unit(up_y - (up_y @ d_meta) * d_meta)
    # A positive rotation about d_meta takes u0 (dorsal) toward d x u0 (ulnar); pronation turns
    # the thumbnail the other way, radially, so rotate by -pronation.
    up_thumb = _unit(_rotate(u0, d_meta, -math.radians(th.pronation_deg)))
    thumb = _Digit(cmc, th.directions, th.lengths, up_thumb)
    total = thumb.length
    key_s = np.asarray(th.key_s) * total

    def thumb_size(s: float) -> Tuple[float, float]:
        return float(np.interp(s, key_s, th.key_widths)), float(np.interp(s, key_s, th.key_heights))

    cap_len_t = st.cap_length * th.key_heights[-1]
    s_cap_t = total - cap_len_t
    t_stations, t_joint_rings = _thumb_stations(th.lengths, float(key_s[0]), s_cap_t)
    tube_t, caps_t, pole_t = _digit_rings(b, thumb, 4, t_stations, thumb_size, n, st.finger_exponent,
                                          st.cap_rings, cap_len_t)
    tips["thumb"] = pole_t
    pts = np.concatenate(b.points)
    # The first thumb ring is the opening itself, shrunk toward its centre and lifted off the
    # palm along the opening's normal: it cannot dip into the palm the way a ring placed on the
    # bone axis does at the web between thumb and index.
    hole_pts = pts[hole]
    hole_c = hole_pts.mean(0)
    area = np.cross(hole_pts - hole_c, np.roll(hole_pts, -1, axis=0) - hole_c).sum(0)
    if area @ d_meta <= 0:
        raise RuntimeError("thenar opening runs the wrong way round the thumb axis; check thumb_hole_* settings")
    normal = _unit(area)
    _, lat0, _ = thumb.frame(float(t_stations[0]))
    start = int(np.argmax(_unit(hole_pts - hole_c) @ (-lat0)))
    hole = np.roll(hole, -start)
    hole_par, _ = _arc_params(pts[hole], closed=True)
    ring0 = tube_t[0]
    ring_par, _ = _arc_params(pts[ring0], closed=True)
    res = _resample_closed(pts[hole], ring_par[:-1])
    lofted = hole_c + st.thumb_loft * (res - hole_c) + st.thumb_lift * normal
    b.move(ring0, lofted)
    i_mcp, i_ip, i_cap = t_joint_rings
    _tube_chart(b, "thumb_1", tube_t[: i_mcp + 1], first_row=(hole, hole_par[:-1]))
    _tube_chart(b, "thumb_2", tube_t[i_mcp: i_ip + 1])
    _tube_chart(b, "thumb_3", tube_t[i_ip: i_cap + 1])
    _cap_chart(b, "thumb_tip", [tube_t[i_cap]] + caps_t, pole_t)

    return _finish(st, b, palm_rings, hole, fingers, finger_rings, thumb, t_stations, t_joint_rings,
                   tube_t, tips, cmc)


def _validate_settings(st: ProceduralHandSettings) -> None:
    if not isinstance(st, ProceduralHandSettings):
        raise TypeError(f"settings must be a ProceduralHandSettings, got {type(st).__name__}")
    names = tuple(f.name for f in st.fingers)
    if names != ("index", "middle", "ring", "pinky"):
        raise ValueError(f"fingers must be index, middle, ring, pinky (radial to ulnar), got {names}")
    if tuple(f.joints for f in st.fingers) != ((1, 2, 3), (4, 5, 6), (10, 11, 12), (7, 8, 9)):
        raise ValueError("finger joints must follow MANO: index 1-3, middle 4-6, ring 10-12, pinky 7-9")
    if st.ring_half < 2 or st.palm_rings < 5 or st.cap_rings < 2 or st.palm_extra_columns < 0:
        raise ValueError("need ring_half >= 2, palm_rings >= 5, cap_rings >= 2, palm_extra_columns >= 0")
    ra, rb = st.thumb_hole_rings
    if not 2 <= ra < rb <= st.palm_rings - 2:
        raise ValueError(f"thumb_hole_rings must satisfy 2 <= a < b <= palm_rings - 2, got {(ra, rb)}")
    if len(st.shape_scales) != NUM_BETAS:
        raise ValueError(f"shape_scales needs {NUM_BETAS} entries, got {len(st.shape_scales)}")


def _pack_charts(uv: np.ndarray, uv_chart: np.ndarray, num_charts: int, pad: float) -> np.ndarray:
    """Shelf-pack the charts (local metres) into ``[0, 1]^2`` at one common scale.

    Charts are sorted by height (ties by index) and laid left to right on shelves, ``pad``
    apart and from the border; the scale is the largest that fits (bisection), so the texel
    density is the same on every chart."""
    lo = np.stack([uv[uv_chart == c].min(0) for c in range(num_charts)])
    size = np.stack([uv[uv_chart == c].max(0) for c in range(num_charts)]) - lo
    order = sorted(range(num_charts), key=lambda c: (-size[c, 1], c))

    def layout(scale: float) -> Optional[np.ndarray]:
        pos = np.zeros((num_charts, 2))
        x, y, shelf = pad, pad, 0.0
        for c in order:
            w, h = size[c] * scale
            if x + w + pad > 1.0 and x > pad:
                x, y, shelf = pad, y + shelf + pad, 0.0
            if x + w + pad > 1.0 or y + h + pad > 1.0:
                return None
            pos[c] = (x, y)
            x += w + pad
            shelf = max(shelf, h)
        return pos

    hi_s, lo_s = 1.0 / float(size.max()), 0.0
    for _ in range(60):
        mid = 0.5 * (hi_s + lo_s)
        if layout(mid) is None:
            hi_s = mid
        else:
            lo_s = mid
    pos = layout(lo_s)
    assert pos is not None
    return (uv - lo[uv_chart]) * lo_s + pos[uv_chart]


def _finish(st, b: _Builder, palm_rings, hole, fingers, finger_rings, thumb: _Digit, t_stations,
            t_joint_rings, tube_t, tips, cmc) -> Dict[str, np.ndarray]:
    """Weights, joint regressor, shape space, limits, packed UVs; drops unused vertices."""
    pts = np.concatenate(b.points)
    owner = np.concatenate(b.owner)
    axial = np.concatenate(b.axial)
    centre = np.concatenate(b.centre)
    faces = np.asarray(b.faces, dtype=np.int64)
    nv = len(pts)
    used = np.zeros(nv, dtype=bool)
    used[faces.ravel()] = True
    remap = np.full(nv, -1, dtype=np.int64)
    remap[used] = np.arange(int(used.sum()))

    # ---- joint regressor: each joint is the mean of one ring of vertices around it.
    jreg = np.zeros((NUM_JOINTS, nv))
    jreg[0, palm_rings[1]] = 1.0 / len(palm_rings[1])
    for (f, _, _, joint_rings, _, _), (tube, _, _, _) in zip(fingers, finger_rings):
        for j, ring in zip(f.joints, (tube[0], tube[joint_rings[0]], tube[joint_rings[1]])):
            jreg[j, ring] = 1.0 / len(ring)
    for j, ring in zip((13, 14, 15), (hole, tube_t[t_joint_rings[0]], tube_t[t_joint_rings[1]])):
        jreg[j, ring] = 1.0 / len(ring)

    # ---- skinning weights.
    w = np.zeros((nv, NUM_JOINTS))
    palm = owner == -1
    base_z = np.array([f.base[2] for f, *_ in fingers])
    lam = np.stack([np.interp(pts[:, 2], base_z, np.eye(4)[k]) for k in range(4)], axis=1)
    for k, (f, digit, _, _, _, _) in enumerate(fingers):
        j1, j2, j3 = f.joints
        l1, l2, _ = f.lengths
        s_palm = (pts - digit.origin) @ digit.dirs[0]
        w[palm, j1] = lam[palm, k] * _blend(s_palm[palm], 0.0, st.blend_mcp)
        own = owner == k
        s = axial[own]
        total, w2, w3 = (_blend(s, 0.0, st.blend_mcp), _blend(s, l1, st.blend_pip),
                         _blend(s, l1 + l2, st.blend_dip))
        w[own, j1], w[own, j2], w[own, j3] = total - w2, w2 - w3, w3
        w[own, 0] = 1.0 - total
    hole_pts = pts[hole]
    dist_hole = np.min(np.linalg.norm(pts[palm][:, None] - hole_pts[None], axis=2), axis=1)
    w[palm, 13] = _blend(-dist_hole, st.thumb_blend_centre, st.blend_cmc)
    w[palm, 0] = 1.0 - w[palm, 1:].sum(1)
    lm, lp, _ = thumb.lengths
    own = owner == 4
    s = axial[own]
    total = _blend(s, st.thumb_blend_centre, st.blend_cmc)
    w14, w15 = _blend(s, lm, st.blend_thumb_mcp), _blend(s, lm + lp, st.blend_ip)
    w[own, 13], w[own, 14], w[own, 15], w[own, 0] = total - w14, w14 - w15, w15, 1.0 - total
    if w.min() < -1e-12:
        raise RuntimeError("skinning blend windows overlap; shrink the blend_* settings")
    w = np.clip(w, 0.0, None)
    w /= w.sum(1, keepdims=True)

    # ---- shape space (metres per unit beta).
    k = st.shape_scales
    sd = np.zeros((nv, 3, NUM_BETAS))
    sd[:, :, 0] = k[0] * pts
    ex, ey, ez = np.eye(3)
    for fi, (f, digit, _, _, _, _) in enumerate(fingers):
        own = owner == fi
        s = np.clip(axial[own], 0.0, None)
        sd[own, :, 1] = k[1] * s[:, None] * digit.dirs[0]
        sd[own, :, 2] = k[2] * _smooth01(s / 0.015)[:, None] * (pts[own] - centre[own])
        sd[own, :, 3] = k[3] * digit.origin[2] * ez
        sd[own, :, 5] = k[5] * digit.origin[0] * ex
    own = owner == 4
    s = axial[own]
    dm, dp, dd = thumb.dirs
    stretch_phal = (np.clip(s - lm, 0.0, lp)[:, None] * dp + np.clip(s - lm - lp, 0.0, None)[:, None] * dd)
    sd[own, :, 1] = k[1] * stretch_phal
    sd[own, :, 3] = k[3] * cmc[2] * ez
    sd[own, :, 5] = k[5] * cmc[0] * ex
    sd[own, :, 6] = k[6] * (np.clip(s, 0.0, lm)[:, None] * dm + stretch_phal)
    sd[own, :, 7] = k[7] * _smooth01((s - t_stations[0]) / 0.012)[:, None] * (pts[own] - centre[own])
    x_end = float(np.mean([f.base[0] for f, *_ in fingers]))
    sd[palm, 2, 3] = k[3] * pts[palm, 2]
    fade = 1.0 - _blend(pts[palm, 0], x_end - 0.02, 0.012)
    sd[palm, 1, 4] = k[4] * fade * (pts[palm, 1] - centre[palm, 1])
    sd[palm, 0, 5] = k[5] * pts[palm, 0]

    # ---- joint frames (rows: flexion, abduction, twist) and limits.
    frames = np.zeros((NUM_JOINTS - 1, 3, 3))
    palm_n = np.asarray(PALM_NORMAL)
    # The four fingers share the hand's frame (flexion about -z, abduction about +y, twist
    # about +x) rather than one aligned with each spread bone: flexing about axes that are
    # perpendicular to the spread bones would make the curled fingers converge into each other.
    for f in st.fingers:
        for j in f.joints:
            frames[j - 1] = np.stack([_unit(np.cross(np.asarray(FINGER_AXIS), palm_n)), ey, np.asarray(FINGER_AXIS)])
    for j, d, nail in zip((13, 14, 15), thumb.dirs, thumb.ups):
        frames[j - 1] = np.stack([_unit(np.cross(d, -nail)), nail, d])

    # ---- UVs (the palm rows also gave UVs to the vertices inside the thenar opening: dropped).
    face_uv = np.asarray(b.face_uv, dtype=np.int64)
    uv_used = np.zeros(len(b.uv), dtype=bool)
    uv_used[face_uv.ravel()] = True
    uv_remap = np.full(len(b.uv), -1, dtype=np.int64)
    uv_remap[uv_used] = np.arange(int(uv_used.sum()))
    uv = np.asarray(b.uv, dtype=np.float64)[uv_used]
    uv_chart = np.asarray(b.uv_chart, dtype=np.int64)[uv_used]
    uv = _pack_charts(uv, uv_chart, len(b.chart_names), st.uv_padding)

    tip_order = ("thumb", "index", "middle", "ring", "pinky")
    return {
        "format_version": np.array(FORMAT_VERSION, dtype=np.int64),
        "settings_hash": np.array(settings_hash(st)),
        "v_template": pts[used],
        "faces": remap[faces],
        "weights": w[used],
        "shapedirs": sd[used],
        "J_regressor": jreg[:, used],
        "parents": np.asarray(JOINT_PARENTS, dtype=np.int64),
        "tip_ids": remap[np.array([tips[t] for t in tip_order], dtype=np.int64)],
        "uvs": uv,
        "face_uvs": uv_remap[face_uv],
        "face_charts": np.asarray(b.face_chart, dtype=np.int64),
        "chart_names": np.asarray(b.chart_names),
        "joint_limits": _joint_limits_table(st),
        "joint_frames": frames,
        "flexion_axes": frames[:, 0].copy(),
        "vertex_joint": np.argmax(w[used], axis=1).astype(np.int64),
    }


# ============================================================================ the asset
def _npz_bytes(data: Mapping[str, np.ndarray]) -> bytes:
    """A ``.npz`` (readable by ``np.load``) with fixed member timestamps and order, so the same
    arrays always give the same bytes (``np.savez`` stamps the current time)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for key in sorted(data):
            member = io.BytesIO()
            arr = np.asarray(data[key])
            np.lib.format.write_array(member, arr if arr.flags.c_contiguous else arr.copy(order="C"),
                                      allow_pickle=False)
            info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, member.getvalue(), compresslevel=9)
    return buf.getvalue()


def save_procedural_hand(data: Mapping[str, np.ndarray], path: Union[str, os.PathLike] = DEFAULT_ASSET_PATH) -> int:
    """Write the arrays of :func:`generate_procedural_hand` to ``path`` atomically (byte-stable).

    Args:
        data: the dict of arrays (keys, shapes and dtypes as :func:`generate_procedural_hand`
            returns them); validated first like a loaded asset.
        path: the ``.npz`` to write (default :data:`hogan.hand.procedural.DEFAULT_ASSET_PATH`);
            written with mode 0644.

    Returns:
        The file size in bytes.

    Raises:
        ValueError: ``data`` fails the asset validation (missing keys, shapes, dtypes, ranges).
    """
    _validate_data(data, "procedural hand data")
    blob = _npz_bytes(data)
    atomic_write_bytes(os.fspath(path), blob)
    os.chmod(path, 0o644)  # the temporary file behind the atomic write is private (0600)
    return len(blob)
