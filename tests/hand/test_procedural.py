"""The procedural hand: mesh topology, skinning, shape space, UV charts, limits, asset, sampler."""
from __future__ import annotations

import math
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest
import torch
import trimesh

from hogan.hand import procedural as P
from hogan.hand.output import HandOutput
from hogan.hand import procedural_build as B
from hogan.hand.procedural import ProceduralHand
from hogan.hand.procedural_build import generate_procedural_hand, save_procedural_hand
from hogan.render import rasterize

MANO_PARENTS = (-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14)
# (joints base -> last, tip keypoint index) per digit, native order
CHAINS = {"index": ((1, 2, 3), 17), "middle": ((4, 5, 6), 18), "pinky": ((7, 8, 9), 20),
          "ring": ((10, 11, 12), 19), "thumb": ((13, 14, 15), 16)}
TOL = {torch.float32: 2e-6, torch.float64: 1e-12}


@pytest.fixture(scope="module")
def data():
    return generate_procedural_hand()


@pytest.fixture(scope="module")
def hand(data):
    return ProceduralHand(data, dtype=torch.float64)


@pytest.fixture(scope="module")
def rest(hand):
    with torch.no_grad():
        return hand()


def _pose(joint: int, angle: float, axes: torch.Tensor) -> torch.Tensor:
    pose = torch.zeros(1, 45, dtype=axes.dtype)
    pose[0, 3 * (joint - 1): 3 * joint] = angle * axes[joint - 1]
    return pose


def _angle(a: torch.Tensor, b: torch.Tensor) -> float:
    return math.acos(float(torch.clamp((a @ b) / (a.norm() * b.norm()), -1.0, 1.0)))


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    t = np.clip(((p - a) @ (b - a)) / ((b - a) @ (b - a)), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * (b - a)), axis=1)


def _distance_to_chain(p: np.ndarray, points: list) -> np.ndarray:
    return np.min([_point_segment_distance(p, a, b) for a, b in zip(points[:-1], points[1:])], axis=0)


# ------------------------------------------------------------------------------------------ forward
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_zero_parameters_return_the_template(data, dtype):
    hand = ProceduralHand(data, dtype=dtype)
    z3, z45, z10 = (torch.zeros(2, n, dtype=dtype) for n in (3, 45, 10))
    out = hand(global_orient=z3, hand_pose=z45, betas=z10, transl=z3)
    assert isinstance(out, HandOutput)
    template = torch.as_tensor(data["v_template"], dtype=dtype)
    torch.testing.assert_close(out.vertices, template.expand(2, -1, -1), atol=TOL[dtype], rtol=0)
    expected_joints = torch.as_tensor(data["J_regressor"] @ data["v_template"], dtype=dtype)
    torch.testing.assert_close(out.joints[:, :16], expected_joints.expand(2, -1, -1), atol=TOL[dtype], rtol=0)
    torch.testing.assert_close(out.joints[:, 16:], template[torch.as_tensor(data["tip_ids"])].expand(2, -1, -1),
                               atol=TOL[dtype], rtol=0)
    assert out.full_pose.shape == (2, 48) and not out.full_pose.any()
    bare = hand()  # all None: B = 1, zeros
    torch.testing.assert_close(bare.vertices[0], template, atol=TOL[dtype], rtol=0)


def test_wrist_joint_is_the_origin_and_the_rest_pose_is_flat(rest):
    torch.testing.assert_close(rest.joints[0, 0], torch.zeros(3, dtype=torch.float64), atol=1e-12, rtol=0)
    j = rest.joints[0]
    for name, (chain, tip) in CHAINS.items():
        pts = j[list(chain) + [tip]]
        steps = pts[1:] - pts[:-1]
        assert (steps[:, 0] > 0).all(), f"{name} does not point along +x in the rest pose"
        if name != "thumb":  # straight fingers in the plane y = 0
            assert torch.allclose(pts[:, 1], torch.zeros(4, dtype=pts.dtype), atol=1e-9)


def test_skinning_weights_and_regressor_are_partitions_of_unity(data):
    for key in ("weights", "J_regressor"):
        arr = data[key]
        assert arr.min() >= 0.0
        np.testing.assert_allclose(arr.sum(1), 1.0, atol=1e-12)
    # Every joint drives some skin on its own (no dead bone).
    assert (data["weights"].max(0) > 0.5).all()
    assert data["J_regressor"].shape == (16, len(data["v_template"]))


def test_mesh_is_closed_except_one_wrist_loop(data, rest):
    verts, faces = data["v_template"], data["faces"]
    assert faces.dtype == np.int64 and 1000 <= len(faces) <= 2500
    mesh = trimesh.Trimesh(verts, faces, process=False)
    edges, counts = np.unique(mesh.edges_sorted, axis=0, return_counts=True)
    assert counts.max() == 2, "non-manifold edges"
    boundary = edges[counts == 1]
    # One simple loop: every boundary vertex has two boundary edges and they connect into one cycle.
    bverts, deg = np.unique(boundary, return_counts=True)
    assert (deg == 2).all()
    adj = {int(v): [] for v in bverts}
    for a, b in boundary:
        adj[int(a)].append(int(b))
        adj[int(b)].append(int(a))
    start = int(bverts[0])
    prev, cur, seen = None, start, 1
    while True:
        nxt = adj[cur][0] if adj[cur][0] != prev else adj[cur][1]
        if nxt == start:
            break
        prev, cur, seen = cur, nxt, seen + 1
    assert seen == len(bverts)
    assert mesh.euler_number == 1  # a sphere with one hole
    assert mesh.is_winding_consistent
    assert len(np.unique(faces)) == len(verts), "unreferenced vertices"
    # The opening is the wrist: close to the wrist joint, far from the fingers.
    wrist = rest.joints[0, 0].numpy()
    assert np.linalg.norm(verts[bverts].mean(0) - wrist) < 0.015
    assert np.linalg.norm(verts[bverts] - wrist, axis=1).max() < 0.04
    # Capped at the wrist the mesh is watertight, outward-facing and hand-sized.
    edges_dir = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    on_boundary = set(map(tuple, boundary))
    cap = [[b, a, len(verts)] for a, b in edges_dir if (min(a, b), max(a, b)) in on_boundary]
    closed = trimesh.Trimesh(np.vstack([verts, verts[bverts].mean(0)]), np.vstack([faces, cap]), process=False)
    assert closed.is_watertight
    assert 150e-6 < closed.volume < 500e-6  # cubic metres: 150-500 ml


def _edges_through_triangles(verts: np.ndarray, faces: np.ndarray, eps: float = 1e-9) -> int:
    """Count (edge, triangle) pairs where a mesh edge crosses a triangle it does not touch."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    edges = np.unique(np.sort(e, axis=1), axis=0)
    tri = verts[faces]
    t_lo, t_hi = tri.min(1), tri.max(1)
    hits = 0
    for start in range(0, len(edges), 1024):
        ed = edges[start: start + 1024]
        a, b = verts[ed[:, 0]], verts[ed[:, 1]]
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        box = np.ones((len(ed), len(faces)), dtype=bool)
        for k in range(3):
            box &= (lo[:, None, k] <= t_hi[None, :, k]) & (hi[:, None, k] >= t_lo[None, :, k])
        i, j = np.nonzero(box)
        keep = ~((faces[j] == ed[i, :1]).any(1) | (faces[j] == ed[i, 1:]).any(1))
        i, j = i[keep], j[keep]
        a, b, v0, v1, v2 = a[i], b[i], tri[j, 0], tri[j, 1], tri[j, 2]
        d, e1, e2 = b - a, v1 - v0, v2 - v0  # Moller-Trumbore on the segment a -> b
        p = np.cross(d, e2)
        det = (e1 * p).sum(1)
        ok = np.abs(det) > 1e-18
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        tv = a - v0
        u = (tv * p).sum(1) * inv
        q = np.cross(tv, e1)
        v = (d * q).sum(1) * inv
        t = (e2 * q).sum(1) * inv
        hits += int((ok & (u > eps) & (v > eps) & (u + v < 1 - eps) & (t > eps) & (t < 1 - eps)).sum())
    return hits


def test_rest_mesh_does_not_intersect_itself(data):
    assert _edges_through_triangles(data["v_template"], data["faces"]) == 0


def test_rest_proportions_are_adult_and_in_metres(rest, data):
    j = rest.joints[0].numpy()
    verts = data["v_template"]
    palm_length = np.linalg.norm(j[4] - j[0])  # wrist to middle MCP
    assert 0.08 <= palm_length <= 0.095
    knuckles = verts[_point_segment_distance(verts, j[1], j[7]) < 0.015]  # across the knuckles
    assert 0.075 <= np.ptp(knuckles[:, 2]) <= 0.09  # palm width
    for name in ("index", "middle", "ring", "pinky"):
        chain, tip = CHAINS[name]
        length = np.linalg.norm(j[tip] - j[chain[0]])
        assert 0.06 <= length <= 0.095, f"{name} is {length:.3f} m"


def test_global_orient_rotates_about_the_fixed_wrist(hand):
    g = torch.Generator().manual_seed(0)
    betas = torch.randn(3, 10, generator=g, dtype=torch.float64)
    orient = torch.randn(3, 3, generator=g, dtype=torch.float64)
    pose = 0.3 * torch.randn(3, 45, generator=g, dtype=torch.float64)
    base = hand(hand_pose=pose, betas=betas)
    turned = hand(global_orient=orient, hand_pose=pose, betas=betas)
    torch.testing.assert_close(turned.joints[:, 0], base.joints[:, 0], atol=1e-12, rtol=0)
    # Rigid about the wrist: distances to the wrist and between vertices are unchanged.
    for out in (base, turned):
        assert torch.isfinite(out.vertices).all()
    d0 = (base.vertices - base.joints[:, :1]).norm(dim=-1)
    d1 = (turned.vertices - turned.joints[:, :1]).norm(dim=-1)
    # (lbs adds 1e-8 to the axis-angle before normalising, so rotations are orthonormal to ~1e-8.)
    torch.testing.assert_close(d1, d0, atol=1e-8, rtol=0)
    torch.testing.assert_close(torch.cdist(turned.joints, turned.joints), torch.cdist(base.joints, base.joints),
                               atol=1e-8, rtol=0)


def test_transl_is_added_after_skinning(hand):
    g = torch.Generator().manual_seed(1)
    args = dict(global_orient=torch.randn(2, 3, generator=g, dtype=torch.float64),
                hand_pose=0.2 * torch.randn(2, 45, generator=g, dtype=torch.float64),
                betas=torch.randn(2, 10, generator=g, dtype=torch.float64))
    t = torch.tensor([[0.1, -0.2, 0.5], [0.0, 0.03, 0.7]], dtype=torch.float64)
    a, b = hand(**args), hand(transl=t, **args)
    assert torch.equal(b.vertices, a.vertices + t[:, None])
    assert torch.equal(b.joints, a.joints + t[:, None])


@pytest.mark.parametrize("joint", list(range(1, 16)))
def test_bending_one_joint_moves_only_its_distal_part(hand, rest, joint):
    angle = 0.7
    bent = hand(hand_pose=_pose(joint, angle, hand.flexion_axes))
    name = next(n for n, (chain, _) in CHAINS.items() if joint in chain)
    chain, tip = CHAINS[name]
    j0, j1 = rest.joints[0], bent.joints[0]
    # The joint itself and everything up the chain stay; the tip turns about the joint by `angle`.
    torch.testing.assert_close(j1[joint], j0[joint], atol=1e-12, rtol=0)
    axis = hand.flexion_axes[joint - 1]
    r0, r1 = j0[tip] - j0[joint], j1[tip] - j1[joint]
    # A rotation about `axis`: the component along it and the length stay, the rest turns by
    # `angle` (lbs adds 1e-8 to the axis-angle before normalising, hence 1e-7).
    assert abs(float(r1 @ axis - r0 @ axis)) < 1e-9 and abs(float(r1.norm() - r0.norm())) < 1e-9
    assert abs(_angle(r1 - (r1 @ axis) * axis, r0 - (r0 @ axis) * axis) - angle) < 1e-7
    move = j1[tip] - j0[tip]
    if name == "thumb":  # across the palm: palmward and toward the little finger
        assert move[1] < 0 and move[2] > 0
    else:  # toward the palm, which faces -y
        assert move[1] < 0
    # Independent geometric expectation for what must not move: the other digits beyond their
    # bases and the palm / hand more than a blend width behind the bent joint.
    v0, v1 = rest.vertices[0].numpy(), bent.vertices[0].numpy()
    jn = j0.numpy()
    moved = np.linalg.norm(v1 - v0, axis=1) > 1e-10
    k = chain.index(joint)
    bone = (jn[chain[k + 1]] if k + 1 < len(chain) else jn[tip]) - jn[joint]
    # The thumb's CMC also drags the thenar skin around the opening (up to 2 cm away).
    margin = 0.05 if joint == 13 else 0.025
    behind = (v0 - jn[joint]) @ (bone / np.linalg.norm(bone)) < -margin
    others = np.zeros(len(v0), dtype=bool)
    for other, (ochain, otip) in CHAINS.items():
        if other != name:
            others |= _distance_to_chain(v0, [jn[ochain[1]], jn[ochain[2]], jn[otip]]) < 0.012
    assert not moved[behind | others].any()
    # What moves is near the bent digit, and the far end of it moves rigidly.
    near = _distance_to_chain(v0, [jn[joint]] + [jn[c] for c in chain if c > joint] + [jn[tip]]) < margin + 0.005
    assert moved.sum() > 10 and not moved[~near].any()
    for other, (ochain, otip) in CHAINS.items():
        if other != name:
            torch.testing.assert_close(j1[otip], j0[otip], atol=1e-12, rtol=0)


def test_finger_bend_is_smooth_across_the_knuckle(hand, rest):
    # Bending the middle PIP by 90 degrees must not tear or fold: edge lengths stay within 2x.
    bent = hand(hand_pose=_pose(5, math.pi / 2, hand.flexion_axes)).vertices[0]
    faces = hand.faces
    edges = torch.cat([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    l0 = (rest.vertices[0][edges[:, 0]] - rest.vertices[0][edges[:, 1]]).norm(dim=1)
    l1 = (bent[edges[:, 0]] - bent[edges[:, 1]]).norm(dim=1)
    ratio = l1 / l0
    assert ratio.max() < 2.0 and ratio.min() > 0.3


# ------------------------------------------------------------------------------------------ shape
def test_beta0_scales_the_hand_about_the_wrist(hand, rest):
    for b in (1.5, -2.0):
        betas = torch.zeros(1, 10, dtype=torch.float64)
        betas[0, 0] = b
        out = hand(betas=betas)
        scale = 1.0 + 0.06 * b  # the documented 6 % per unit
        torch.testing.assert_close(torch.cdist(out.joints[0], out.joints[0]),
                                   scale * torch.cdist(rest.joints[0], rest.joints[0]), atol=1e-12, rtol=1e-12)
        torch.testing.assert_close(out.vertices, scale * rest.vertices, atol=1e-12, rtol=0)
        torch.testing.assert_close(out.joints[0, 0], rest.joints[0, 0], atol=1e-12, rtol=0)


def _bone_lengths(joints: torch.Tensor, name: str) -> torch.Tensor:
    chain, tip = CHAINS[name]
    pts = joints[list(chain) + [tip]]
    return (pts[1:] - pts[:-1]).norm(dim=1)


def test_named_shape_modes(hand, rest):
    def shaped(k: int, value: float = 2.0):
        betas = torch.zeros(1, 10, dtype=torch.float64)
        betas[0, k] = value
        return hand(betas=betas)

    j0 = rest.joints[0]
    # beta1: the fingers get longer, the palm joints stay.
    j = shaped(1).joints[0]
    for name in ("index", "middle", "ring", "pinky"):
        ratio = _bone_lengths(j, name) / _bone_lengths(j0, name)
        torch.testing.assert_close(ratio, torch.full_like(ratio, 1.14), atol=1e-9, rtol=0)
    torch.testing.assert_close(j[[0, 1, 4, 7, 10, 13, 14]], j0[[0, 1, 4, 7, 10, 13, 14]], atol=1e-12, rtol=0)
    # beta2: thicker fingers, the same skeleton.
    out = shaped(2)
    torch.testing.assert_close(out.joints[0, :16], j0[:16], atol=1e-12, rtol=0)
    mid = (rest.vertices[0] - j0[5]).norm(dim=1) < 0.012  # skin around the middle PIP
    grow = (out.vertices[0][mid] - j0[5]).norm(dim=1) / (rest.vertices[0][mid] - j0[5]).norm(dim=1)
    assert grow.mean() > 1.1
    # beta3: a wider palm spreads the knuckles apart.
    j = shaped(3).joints[0]
    assert abs(float((j[7, 2] - j[1, 2]) / (j0[7, 2] - j0[1, 2])) - 1.12) < 1e-9
    # betas 8 and 9 have no effect.
    for k in (8, 9):
        torch.testing.assert_close(shaped(k).vertices, rest.vertices, atol=0, rtol=0)


# ------------------------------------------------------------------------------------------ UV
def test_uv_charts_are_in_the_unit_square_and_do_not_overlap(data):
    uv, fuv, charts = data["uvs"], data["face_uvs"], data["face_charts"]
    assert uv.min() >= 0.0 and uv.max() <= 1.0
    assert fuv.shape == data["faces"].shape and fuv.dtype == np.int64
    assert np.array_equal(np.unique(fuv), np.arange(len(uv))), "unreferenced UVs"
    tri = uv[fuv]
    signed = 0.5 * ((tri[:, 1, 0] - tri[:, 0, 0]) * (tri[:, 2, 1] - tri[:, 0, 1])
                    - (tri[:, 1, 1] - tri[:, 0, 1]) * (tri[:, 2, 0] - tri[:, 0, 0]))
    assert (signed > 0).all(), "UV triangles must be non-degenerate and counter-clockwise"
    size = 512
    pix = np.concatenate([uv * size, np.ones((len(uv), 1))], axis=1)
    frags = rasterize(torch.as_tensor(pix)[None], torch.as_tensor(fuv), (size, size), perspective_correct=False)
    covered = int(frags.mask.sum())
    expected = float(signed.sum()) * size * size
    # Overlapping triangles would cover fewer texels than their summed area.
    assert abs(covered - expected) < 0.01 * expected
    # Each chart on its own covers its own area too, and charts own disjoint texels.
    owner = np.where(frags.mask[0].numpy(), charts[frags.pix_to_face[0].clamp_min(0).numpy()], -1)
    for c in range(len(data["chart_names"])):
        area = float(signed[charts == c].sum()) * size * size
        assert abs(int((owner == c).sum()) - area) < 0.03 * area + 30


def test_uv_texel_density_is_roughly_uniform(data):
    v, f, uv, fuv = data["v_template"], data["faces"], data["uvs"], data["face_uvs"]
    area3 = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    t = uv[fuv]
    e1, e2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    area2 = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    density = [area2[data["face_charts"] == c].sum() / area3[data["face_charts"] == c].sum()
               for c in range(len(data["chart_names"]))]
    assert max(density) / min(density) < 1.35
    per_face = area2 / area3
    lo, hi = np.percentile(per_face, [5, 95])
    assert hi / lo < 1.6


# ------------------------------------------------------------------------------------------ kinematics
def test_joint_order_and_tree_are_manos(hand, rest):
    assert tuple(hand.parents.tolist()) == MANO_PARENTS
    j = rest.joints[0]
    # MCPs radial -> ulnar are index, middle, ring, pinky (native ids 1, 4, 10, 7).
    assert j[1, 2] < j[4, 2] < j[10, 2] < j[7, 2]
    # The thumb is on the radial side and below the palm plane.
    assert (j[13:16, 2] < j[1, 2]).all() and (j[13:16, 1] < 0).all()
    # Tips 16..20 (thumb, index, middle, ring, pinky) are nearest their own last joint.
    last = j[[15, 3, 6, 12, 9]]
    nearest = torch.cdist(j[16:21], last).argmin(1)
    assert nearest.tolist() == [0, 1, 2, 3, 4]
    # Each tip vertex is the far end of its digit.
    for name, (chain, tip) in CHAINS.items():
        v = rest.vertices[0].numpy()
        distal = _point_segment_distance(v, j[chain[-1]].numpy(), j[tip].numpy()) < 0.012
        digit = rest.vertices[0][torch.as_tensor(distal)]
        axis = (j[tip] - j[chain[-1]]) / (j[tip] - j[chain[-1]]).norm()
        assert float(((digit - j[chain[-1]]) @ axis).max()) <= float((j[tip] - j[chain[-1]]) @ axis) + 1e-12


def test_joint_frames_and_flexion_axes(hand):
    frames = hand.joint_frames
    eye = torch.eye(3, dtype=frames.dtype).expand(15, -1, -1)
    torch.testing.assert_close(frames @ frames.transpose(1, 2), eye, atol=1e-12, rtol=0)
    torch.testing.assert_close(torch.linalg.det(frames), torch.ones(15, dtype=frames.dtype), atol=1e-12, rtol=0)
    torch.testing.assert_close(hand.flexion_axes, frames[:, 0], atol=0, rtol=0)
    hand_frame = torch.tensor([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]], dtype=frames.dtype)
    for j in range(12):  # the four fingers
        torch.testing.assert_close(frames[j], hand_frame, atol=1e-12, rtol=0)
    lim = hand.joint_limits
    assert lim.shape == (15, 3, 2) and (lim[..., 0] < lim[..., 1]).all()
    assert (lim[:, :, 0] <= 0).all() and (lim[:, :, 1] >= 0).all()  # the rest pose is allowed
    flex_max = torch.rad2deg(lim[:12, 0, 1])
    assert ((flex_max >= 75) & (flex_max <= 110)).all()
    assert (torch.rad2deg(lim[:12, 2].abs()) <= 10).all()  # little twist
    torch.testing.assert_close(hand.max_flexion, lim[:, 0, 1], atol=0, rtol=0)


def test_clamp_pose_and_angle_round_trip(hand):
    g = torch.Generator().manual_seed(2)
    pose = 2.0 * torch.randn(64, 45, generator=g, dtype=torch.float64)
    ang = hand.pose_to_angles(pose)
    torch.testing.assert_close(hand.angles_to_pose(ang), pose, atol=1e-12, rtol=0)
    clamped = hand.pose_to_angles(hand.clamp_pose(pose))
    lim = hand.joint_limits
    assert (clamped >= lim[..., 0] - 1e-12).all() and (clamped <= lim[..., 1] + 1e-12).all()
    inside = hand.angles_to_pose(0.5 * (lim[..., 0] + lim[..., 1]).expand(3, -1, -1))
    torch.testing.assert_close(hand.clamp_pose(inside), inside, atol=1e-12, rtol=0)


def test_sample_pose_is_natural(hand, rest, data):
    g = torch.Generator().manual_seed(123)
    poses = hand.sample_pose(g, 400)
    assert poses.shape == (400, 45) and poses.dtype == torch.float64
    again = hand.sample_pose(torch.Generator().manual_seed(123), 400)
    assert torch.equal(poses, again)
    torch.testing.assert_close(hand.clamp_pose(poses), poses, atol=1e-12, rtol=0)
    out = hand(hand_pose=poses)
    assert torch.isfinite(out.vertices).all() and torch.isfinite(out.joints).all()
    # More grasp, more flexion.
    open_, closed = (hand.pose_to_angles(hand.sample_pose(g, 200, grasp=x))[:, :12, 0].mean() for x in (0.0, 1.0))
    assert closed > open_ + 0.8
    # No gross self-intersection: a fingertip over the palm stays on the palm side of the palm's
    # palmar surface (rest mesh, nearest vertex in x-z), and neighbouring fingertips stay apart.
    closed_out = hand(hand_pose=hand.sample_pose(g, 200, grasp=1.0))
    j0 = rest.joints[0].numpy()
    v = data["v_template"]
    palm = v[(v[:, 0] > 0.0) & (v[:, 0] < j0[[1, 4, 7, 10], 0].min() - 0.01) & (v[:, 1] < 0)]
    for joints in (out.joints, closed_out.joints):
        tips = joints[:, 16:].numpy().reshape(-1, 3)
        over = ((tips[:, 0] > palm[:, 0].min()) & (tips[:, 0] < palm[:, 0].max())
                & (tips[:, 2] > palm[:, 2].min()) & (tips[:, 2] < palm[:, 2].max()))
        near = np.argmin(((tips[over][:, None, [0, 2]] - palm[None, :, [0, 2]]) ** 2).sum(-1), axis=1)
        assert (tips[over][:, 1] < palm[near, 1] + 0.005).all()
        for a, b in ((17, 18), (18, 19), (19, 20)):  # index-middle, middle-ring, ring-pinky
            assert (joints[:, a] - joints[:, b]).norm(dim=1).min() > 0.008
    # Surface crossings are rare and small (LBS at full flexion, thumb pressing on the index).
    few = hand(hand_pose=hand.sample_pose(g, 10, grasp=torch.linspace(0, 1, 10, dtype=torch.float64)))
    crossings = [_edges_through_triangles(v.numpy(), data["faces"]) for v in few.vertices]
    assert max(crossings) < 60 and sum(c == 0 for c in crossings) >= 6, crossings


def test_sample_pose_arguments(hand):
    g = torch.Generator().manual_seed(0)
    per_sample = hand.sample_pose(g, 3, grasp=torch.tensor([0.0, 0.5, 1.0]))
    assert per_sample.shape == (3, 45)
    with pytest.raises(ValueError, match="grasp"):
        hand.sample_pose(g, 2, grasp=1.5)
    with pytest.raises(ValueError, match="grasp"):
        hand.sample_pose(g, 2, grasp=torch.zeros(3))
    with pytest.raises(ValueError, match="batch_size"):
        hand.sample_pose(g, 0)


def test_inputs_are_checked(hand, data):
    with pytest.raises(ValueError, match="hand_pose"):
        hand(hand_pose=torch.zeros(1, 44, dtype=torch.float64))
    with pytest.raises(TypeError, match="betas"):
        hand(betas=torch.zeros(1, 10, dtype=torch.float32))
    with pytest.raises(ValueError, match="transl"):
        hand(hand_pose=torch.zeros(2, 45, dtype=torch.float64), transl=torch.zeros(3, 3, dtype=torch.float64))
    with pytest.raises(TypeError, match="global_orient"):
        hand(global_orient=np.zeros((1, 3)))
    with pytest.raises(TypeError, match="dtype"):
        ProceduralHand(data, dtype=torch.int64)


def test_gradients_match_finite_differences(hand):
    g = torch.Generator().manual_seed(4)
    pose = (0.3 * torch.randn(1, 45, generator=g, dtype=torch.float64)).requires_grad_(True)
    betas = torch.randn(1, 10, generator=g, dtype=torch.float64).requires_grad_(True)
    tips = hand.tip_ids

    def f(p, b):
        return hand(hand_pose=p, betas=b).vertices[:, tips]

    assert torch.autograd.gradcheck(f, (pose, betas))


# ------------------------------------------------------------------------------------------ asset
def test_generation_is_deterministic_and_the_asset_is_current(data, tmp_path):
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    size = save_procedural_hand(generate_procedural_hand(), a)
    save_procedural_hand(data, b)
    assert a.read_bytes() == b.read_bytes()
    assert size < 1_000_000
    assert P.DEFAULT_ASSET_PATH.is_file(), "run `python -m hogan.hand.make_procedural_hand`"
    assert P.DEFAULT_ASSET_PATH.read_bytes() == a.read_bytes(), \
        "the asset is stale: run `python -m hogan.hand.make_procedural_hand`"
    loaded = P.read_procedural_hand(a)
    assert set(loaded) == set(data)
    for key in data:
        assert loaded[key].dtype == data[key].dtype and np.array_equal(loaded[key], data[key]), key
    assert str(loaded["settings_hash"]) == B.settings_hash(B.ProceduralHandSettings())


def test_missing_or_mismatched_asset_regenerates_with_one_warning(data, tmp_path, monkeypatch):
    calls = []

    def fake_generate():  # generation itself is tested above; here only the fallback logic
        calls.append(1)
        return data

    monkeypatch.setattr(B, "generate_procedural_hand", fake_generate)
    monkeypatch.setattr(P, "DEFAULT_ASSET_PATH", tmp_path / "hand.npz")
    monkeypatch.setattr(P, "_WARNED", {})
    with pytest.warns(UserWarning, match="missing"):
        assert P.load_procedural_hand_data() is data
    stale = dict(data, settings_hash=np.array("0" * 64))
    save_procedural_hand(stale, tmp_path / "hand.npz")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # said once per process, not again
        assert P.load_procedural_hand_data() is data
    monkeypatch.setattr(P, "_WARNED", {})
    with pytest.warns(UserWarning, match="hash mismatch"):
        P.load_procedural_hand_data()
    assert len(calls) == 3
    save_procedural_hand(data, tmp_path / "hand.npz")  # a current asset is used as is
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = P.load_procedural_hand_data()
    assert len(calls) == 3 and np.array_equal(got["faces"], data["faces"])


def test_explicit_asset_path_is_strict(data, tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a readable"):
        P.read_procedural_hand(bad)
    broken = dict(data)
    broken["weights"] = data["weights"] * 2.0
    with pytest.raises(ValueError, match="weights"):
        save_procedural_hand(broken, tmp_path / "w.npz")
    old = dict(data, format_version=np.array(0, dtype=np.int64))
    (tmp_path / "old.npz").write_bytes(B._npz_bytes(old))
    with pytest.raises(ValueError, match="format version"):
        P.load_procedural_hand_data(tmp_path / "old.npz")


def test_settings_change_the_hash_and_the_mesh():
    base = B.ProceduralHandSettings()
    other = B.ProceduralHandSettings(ring_half=5)
    assert B.settings_hash(base) != B.settings_hash(other)
    assert B.settings_hash(base) == B.settings_hash(B.ProceduralHandSettings())
    with pytest.raises(ValueError, match="thumb_hole_rings"):
        generate_procedural_hand(B.ProceduralHandSettings(thumb_hole_rings=(1, 3)))


def test_pinned_default_hash_is_the_generators():
    # The loader checks the bundled asset against this pinned value without importing the generator.
    assert P.DEFAULT_SETTINGS_HASH == B.settings_hash(B.ProceduralHandSettings())
    assert len(P.DEFAULT_SETTINGS_HASH) == 64 and int(P.DEFAULT_SETTINGS_HASH, 16) >= 0


def test_loading_the_bundled_hand_does_not_import_the_generator():
    code = ("import sys; from hogan.hand.procedural import ProceduralHand; ProceduralHand(); "
            "print('hogan.hand.procedural_build' in sys.modules)")
    env = dict(os.environ, OMP_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-W", "error", "-c", code], capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def test_module_attributes(hand, data):
    assert hand.side == "right" and hand.use_pca is False and hand.flat_hand_mean is True
    assert hand.num_verts == len(data["v_template"]) and hand.num_joints == 16 and hand.hand_pose_dim == 45
    assert hand.faces.dtype == torch.int64 and hand.faces.shape == (len(data["faces"]), 3)
    assert hand.uvs.shape == (len(data["uvs"]), 2) and hand.face_uvs.shape == hand.faces.shape
    assert hand.posedirs.shape == (135, 3 * hand.num_verts) and not hand.posedirs.any()
    assert len(hand.chart_names) == int(data["face_charts"].max()) + 1
    moved = ProceduralHand(data).to(torch.float64)  # a fresh one: .to() works in place
    assert moved.v_template.dtype == torch.float64 and moved.faces.dtype == torch.int64
