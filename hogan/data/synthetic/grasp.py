"""Grasps and poses of the synthetic dataset: contact-solved hand-object grasps, camera views, trajectories.

A frame's grasp is built in the hand's rest frame: :meth:`GraspSolver.place_object` pushes the
object against the palm until it touches (largest palm penetration at most ``contact_tol``),
:meth:`GraspSolver.close_fingers` curls each finger about its flexion axes until it touches the
object (bisection on a curl parameter, same tolerance) or reaches a per-frame curl limit.
Contacts use :class:`SurfaceSDF`, an approximate signed distance. :func:`sequence_poses` then
places the group in front of the camera (a canonical view per sequence, jittered per frame) and
gives the OpenCV camera-frame annotations; :func:`interpolate_grasps` blends key grasps into a
smooth trajectory (for :func:`hogan.data.synthetic.make_trajectory`).

Rotations are ``(3, 3)`` float64 numpy matrices, axis-angle vectors ``(3,)`` float64 (radians),
positions in metres.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Dict, List, Sequence

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from hogan.data.synthetic.config import SyntheticConfig

if TYPE_CHECKING:  # pragma: no cover
    from hogan.data.synthetic.render import SyntheticContext

__all__ = ["FINGERS", "SurfaceSDF", "GraspSolver", "sequence_poses", "interpolate_grasps", "compose_pose", "slerp",
           "rodrigues", "axis_angle", "random_rotation", "principal_rotation"]

#: Joint indices (MANO order, 1..15) of each finger, root to tip.
FINGERS = {"index": (1, 2, 3), "middle": (4, 5, 6), "pinky": (7, 8, 9), "ring": (10, 11, 12), "thumb": (13, 14, 15)}


# ----------------------------------------------------------------------------------------------
# small geometry helpers

def rodrigues(vec: np.ndarray) -> np.ndarray:
    """Rotation matrix ``(3, 3)`` float64 of an axis-angle vector ``(3,)`` (radians)."""
    return cv2.Rodrigues(np.asarray(vec, np.float64).reshape(3, 1))[0]


def axis_angle(rot: np.ndarray) -> np.ndarray:
    """Axis-angle vector ``(3,)`` float64 of a rotation matrix ``(3, 3)`` (robust near pi)."""
    from hogan.data.ho3d import matrix_to_rotvec  # robust near pi, unlike cv2.Rodrigues

    return matrix_to_rotvec(np.asarray(rot, np.float64))


def random_rotation(rng: np.random.Generator, max_deg: float) -> np.ndarray:
    """A random rotation ``(3, 3)``: uniform axis, angle ``max_deg * sqrt(U(0, 1))`` degrees."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis) + 1e-12
    return rodrigues(axis * np.deg2rad(max_deg) * rng.uniform(0, 1) ** 0.5)


class SurfaceSDF:
    """Approximate signed distance to a closed mesh from a dense, area-uniform surface sample.

    ``sdf(q) = (q - s) . n_s`` for the nearest sample ``s`` with outward normal ``n_s`` when
    ``q`` is within ``band`` of the surface, else ``|q - s|`` with that sign. Positive outside.
    Exact to about the sample spacing near smooth surfaces; enough for contact tests.
    """

    def __init__(self, verts: torch.Tensor, faces: torch.Tensor, num_samples: int = 6000, seed: int = 0):
        v = verts.double()
        f = faces.long()
        a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        cross = torch.linalg.cross(b - a, c - a)
        area = cross.norm(dim=1)
        normal = cross / area.clamp_min(1e-18)[:, None]
        # Outward orientation: flip all normals (and face cross products) if the signed volume is negative.
        if float((a * cross).sum()) < 0:
            normal, cross = -normal, -cross
        g = torch.Generator().manual_seed(seed)
        idx = torch.multinomial(area / area.sum(), num_samples, replacement=True, generator=g)
        r1 = torch.rand(num_samples, generator=g, dtype=torch.float64).sqrt()
        r2 = torch.rand(num_samples, generator=g, dtype=torch.float64)
        pts = (1 - r1)[:, None] * a[idx] + (r1 * (1 - r2))[:, None] * b[idx] + (r1 * r2)[:, None] * c[idx]
        self.points = torch.cat([pts, v]).float()  # vertices too, so corners are sampled
        vn = torch.zeros_like(v)
        for k in range(3):
            vn.index_add_(0, f[:, k], cross)
        vn = F.normalize(vn, dim=1)
        self.normals = torch.cat([normal[idx], vn]).float()
        self.lo = v.min(0).values.float()
        self.hi = v.max(0).values.float()
        self._tree = None  # built on first use (scipy cKDTree)

    def __call__(self, q: torch.Tensor, margin: float = 0.01) -> torch.Tensor:
        """Signed distance ``(N,)`` of points ``(N, 3)`` (model frame), clamped to at most ``margin``."""
        from scipy.spatial import cKDTree

        if self._tree is None:
            self._tree = cKDTree(self.points.double().numpy())
        out = torch.full((q.shape[0],), margin, dtype=torch.float32)
        near = ((q >= self.lo - margin) & (q <= self.hi + margin)).all(1)
        if near.any():
            qn = q[near].float()
            dist, j = self._tree.query(qn.double().numpy(), k=1)
            dist = torch.as_tensor(dist, dtype=torch.float32)
            j = torch.as_tensor(j, dtype=torch.long)
            sign = torch.sign(((qn - self.points[j]) * self.normals[j]).sum(1))
            sign = torch.where(sign == 0, torch.ones_like(sign), sign)
            out[near] = torch.minimum(dist * sign, torch.full_like(dist, margin))
        return out


# ----------------------------------------------------------------------------------------------
# grasp synthesis

class GraspSolver:
    """Places an object against the palm and closes the fingers onto it (hand rest frame).

    Works with any hand model exposing the MANO forward, ``faces``, skinning ``weights``
    (``(V, 16)``), ``flexion_axes (15, 3)`` and joint limits; the procedural hand does.
    """

    def __init__(self, hand, betas: torch.Tensor, tol: float):
        self.hand = hand
        self.tol = float(tol)
        self.betas = betas.reshape(1, -1).float()
        zero = torch.zeros(1, 3)
        with torch.no_grad():
            rest = hand(global_orient=zero, hand_pose=torch.zeros(1, 45), betas=self.betas, transl=zero)
        self.rest_verts = rest.vertices[0]
        self.rest_joints = rest.joints[0]
        owner = hand.weights.argmax(1)  # (V,) joint that moves each vertex most
        self.finger_of_vertex = torch.full_like(owner, -1)
        for k, (name, js) in enumerate(FINGERS.items()):
            for j in js:
                self.finger_of_vertex[owner == j] = k
        self.palm_vertex = owner == 0
        self.axes = hand.flexion_axes.float()  # (15, 3) rest frame, positive angle curls
        self.max_curl = hand.max_flexion.float()  # (15,) radians
        self.abduction_axes = hand.joint_frames[:, 1].float()  # (15, 3): second axis of each joint frame
        j = self.rest_joints
        self.palm_centre = (j[0] + j[1] + j[4] + j[7] + j[10]) / 5
        # The palm normal: the direction in which curling moves the middle fingertip.
        curl = torch.zeros(1, 45)
        for jj in FINGERS["middle"]:
            curl[0, (jj - 1) * 3:(jj - 1) * 3 + 3] = self.axes[jj - 1] * 0.8
        with torch.no_grad():
            bent = hand(global_orient=zero, hand_pose=curl, betas=self.betas, transl=zero).joints[0, 18]
        finger_dir = F.normalize(j[18] - j[4], dim=0)
        move = bent - j[18]
        normal = move - (move @ finger_dir) * finger_dir
        self.palm_normal = F.normalize(normal, dim=0)
        self.finger_dir = F.normalize(j[4] - j[0], dim=0)
        self.lateral = F.normalize(torch.linalg.cross(self.palm_normal, self.finger_dir), dim=0)

    def curl_pose(self, t: torch.Tensor, spread: torch.Tensor) -> torch.Tensor:
        """Finger pose ``(B, 45)`` from per-finger curl ``t (B, 5)`` in [0, 1] and spread ``(B, 15)`` radians.

        ``spread`` is a small rotation about each joint's abduction axis.
        """
        bsz = t.shape[0]
        pose = torch.zeros(bsz, 15, 3)
        for k, js in enumerate(FINGERS.values()):
            for j in js:
                pose[:, j - 1] = (t[:, k] * self.max_curl[j - 1])[:, None] * self.axes[j - 1]
        pose = pose + spread[..., None] * self.abduction_axes
        return pose.reshape(bsz, 45)

    def place_object(self, sdf: "SurfaceSDF", rots: Sequence[np.ndarray], radius: float) -> List[np.ndarray]:
        """Object centres (rest frame), one per rotation: on the palm side along the palm normal,
        pushed in until the palm touches (bisection on the distance, all rotations at once)."""
        palm = self.rest_verts[self.palm_vertex]
        n = self.palm_normal
        c0 = self.palm_centre + 0.25 * (self.rest_joints[4] - self.rest_joints[0])
        r = torch.as_tensor(np.stack(rots), dtype=torch.float32)  # (B, 3, 3)
        bsz = r.shape[0]

        def pen(d):  # (B,) penetration of the palm for centre offsets d (B,)
            q = (palm[None] - (c0 + d[:, None] * n)[:, None]) @ r  # x_model = R^T (x - c)
            return -sdf(q.reshape(-1, 3)).view(bsz, -1).min(1).values

        lo = torch.zeros(bsz)
        hi = torch.full((bsz,), radius + 0.05)
        hi = torch.where(pen(hi) > self.tol, torch.full_like(hi, 3 * radius + 0.1), hi)
        for _ in range(14):
            mid = 0.5 * (lo + hi)
            bad = pen(mid) > self.tol
            lo = torch.where(bad, mid, lo)
            hi = torch.where(bad, hi, mid)
        return [(c0 + hi[i] * n).double().numpy() for i in range(bsz)]

    def close_fingers(self, sdf: "SurfaceSDF", rots: Sequence[np.ndarray], centres: Sequence[np.ndarray],
                      t_max: torch.Tensor, spread: torch.Tensor, steps: int = 8) -> torch.Tensor:
        """Largest curl ``t <= t_max (B, 5)`` per finger with penetration <= tol, for object poses
        ``(rots[b], centres[b])``; returns the finger poses ``(B, 45)``."""
        bsz = t_max.shape[0]
        r = torch.as_tensor(np.stack(rots), dtype=torch.float32)
        c = torch.as_tensor(np.stack(centres), dtype=torch.float32)
        zero = torch.zeros(bsz, 3)
        fov = self.finger_of_vertex
        sel = fov >= 0

        def penetration(t):
            with torch.no_grad():
                v = self.hand(global_orient=zero, hand_pose=self.curl_pose(t, spread),
                              betas=self.betas.expand(bsz, -1), transl=zero).vertices[:, sel]
            d = sdf(torch.matmul(v - c[:, None], r).reshape(-1, 3)).view(bsz, -1)
            out = torch.zeros(bsz, 5)
            f = fov[sel]
            for k in range(5):
                out[:, k] = (-d[:, f == k]).max(1).values
            return out

        ok = penetration(t_max) <= self.tol
        lo = torch.zeros(bsz, 5)
        hi = t_max.clone()
        for _ in range(steps):
            mid = 0.5 * (lo + hi)
            bad = penetration(mid) > self.tol
            hi = torch.where(bad, mid, hi)
            lo = torch.where(bad, lo, mid)
        t = torch.where(ok, t_max, lo)
        return self.curl_pose(t, spread)


# ----------------------------------------------------------------------------------------------
# sequence poses and trajectories

def principal_rotation(verts: torch.Tensor) -> np.ndarray:
    """Rotation whose columns are the object's principal axes, longest first (right-handed)."""
    v = verts.double().numpy()
    v = v - v.mean(0)
    _, _, vt = np.linalg.svd(v, full_matrices=False)
    axes = vt.copy()
    if np.linalg.det(axes) < 0:
        axes[2] *= -1
    return axes.T


def sequence_poses(ctx: "SyntheticContext", cfg: SyntheticConfig, rng: np.random.Generator, obj_name: str,
                   betas: torch.Tensor):
    """Hand and object poses (OpenCV camera frame) of all frames of one sequence, and K.

    Consumes ``rng`` in a fixed order (the dataset's content depends on it). Returns
    ``(frames, K)``: ``cfg.frames_per_sequence`` dicts with ``hand_pose (48,)``, ``hand_trans
    (3,)``, ``obj_rot (3, 3)``, ``obj_trans (3,)`` (camera frame) and the rest-frame grasp
    ``view``, ``rest_obj_rot``, ``rest_obj_centre``, ``j0`` (for :func:`interpolate_grasps`), all
    float64 numpy; ``K`` the ``(3, 3)`` float64 intrinsics (square image of ``cfg.image_size``).
    """
    n = cfg.frames_per_sequence
    mesh = ctx.objects[obj_name]
    sdf = ctx.sdfs[obj_name]
    solver = GraspSolver(ctx.hand, betas, cfg.contact_tol)
    # Grasp frame: the object's longest axis across the palm, a random spin about it.
    pa = principal_rotation(mesh.verts)  # model principal axes (columns)
    lat, nrm = solver.lateral.double().numpy(), solver.palm_normal.double().numpy()
    fwd = np.cross(nrm, lat)
    hand_axes = np.stack([lat, fwd, nrm], 1)  # columns: lateral, along the fingers, palm normal
    base = hand_axes @ rodrigues(np.array([1.0, 0, 0]) * rng.uniform(0, 2 * math.pi)) @ pa.T
    radius = float((mesh.verts - mesh.verts.mean(0)).norm(dim=1).max())
    rots = [rodrigues(lat * np.deg2rad(rng.uniform(-20, 20))) @ random_rotation(rng, 8.0) @ base for _ in range(n)]
    centres = solver.place_object(sdf, rots, radius)
    t_max = torch.as_tensor(rng.uniform(0.55, 1.0, size=(n, 5)), dtype=torch.float32)
    spread = torch.as_tensor(rng.normal(0.0, 0.04, size=(n, 15)), dtype=torch.float32)
    finger_pose = solver.close_fingers(sdf, rots, centres, t_max, spread)
    # Rigid pose of the group: a canonical view per sequence, jittered per frame.
    s = cfg.image_size
    fx = cfg.focal * s
    K = np.array([[fx, 0.0, (s - 1) / 2.0], [0.0, fx, (s - 1) / 2.0], [0.0, 0.0, 1.0]])
    view0 = random_rotation(rng, 180.0)
    j0 = solver.rest_joints[0].double().numpy()
    with torch.no_grad():
        rest = ctx.hand(global_orient=torch.zeros(n, 3), hand_pose=finger_pose, betas=betas.reshape(1, -1).expand(n, -1),
                        transl=torch.zeros(n, 3))
    frames = []
    for i in range(n):
        view = random_rotation(rng, cfg.view_jitter_deg) @ view0
        obj_pts = mesh.verts.double().numpy() @ rots[i].T + centres[i]
        pts = np.concatenate([rest.vertices[i].double().numpy(), obj_pts])
        g = 0.5 * (pts.min(0) + pts.max(0))
        rb = float(np.linalg.norm(pts - g, axis=1).max())
        z = fx * rb / (cfg.fill * s / 2.0)
        jitter = rng.uniform(-0.05, 0.05, size=2) * s
        target = np.array([jitter[0] * z / fx, jitter[1] * z / fx, z])
        transl = target - view @ (g - j0) - j0
        hand_pose = np.concatenate([axis_angle(view), finger_pose[i].double().numpy()])
        frames.append({
            "hand_pose": hand_pose, "hand_trans": transl,
            "obj_rot": view @ rots[i], "obj_trans": view @ (centres[i] - j0) + j0 + transl,
            # the same pose in the hand's rest frame, for interpolation (see interpolate_grasps)
            "view": view, "rest_obj_rot": rots[i], "rest_obj_centre": centres[i], "j0": j0,
        })
    return frames, K


def compose_pose(view: np.ndarray, finger_pose: np.ndarray, rest_rot: np.ndarray, rest_centre: np.ndarray,
                 transl: np.ndarray, j0: np.ndarray) -> Dict[str, np.ndarray]:
    """Camera-frame hand and object pose from a rest-frame grasp and a rigid view (as :func:`sequence_poses`).

    Args:
        view: ``(3, 3)`` rotation of the group about the wrist joint ``j0`` (rest frame).
        finger_pose: ``(45,)`` finger axis-angles.
        rest_rot, rest_centre: the object's rotation ``(3, 3)`` and centre ``(3,)`` in the hand's rest frame.
        transl: ``(3,)`` hand translation (MANO ``transl``), metres.
        j0: ``(3,)`` rest-frame wrist joint.

    Returns:
        ``{"hand_pose": (48,), "hand_trans": (3,), "obj_rot": (3, 3), "obj_trans": (3,)}`` float64.
    """
    return {"hand_pose": np.concatenate([axis_angle(view), finger_pose]), "hand_trans": transl,
            "obj_rot": view @ rest_rot, "obj_trans": view @ (rest_centre - j0) + j0 + transl}


def slerp(ra: np.ndarray, rb: np.ndarray, t: float) -> np.ndarray:
    """Rotation ``(3, 3)`` a fraction ``t`` in ``[0, 1]`` along the geodesic from ``ra`` to ``rb``."""
    return ra @ rodrigues(axis_angle(ra.T @ rb) * t)


def interpolate_grasps(keys: Sequence[Dict[str, np.ndarray]], num_frames: int) -> List[Dict[str, np.ndarray]]:
    """A smooth trajectory of ``num_frames`` poses through key frames of :func:`sequence_poses`.

    The keys are spread evenly over the trajectory (the first frame is ``keys[0]``, the last
    ``keys[-1]``); between two keys the parameter eases in and out (``t' = (1 - cos(pi t)) / 2``),
    the finger pose, the object's rest-frame centre and the translation are blended linearly, the
    view and the object's rest-frame rotation by :func:`slerp`. Returns frames with the keys
    ``hand_pose`` (48), ``hand_trans``, ``obj_rot`` (3, 3), ``obj_trans`` (see :func:`compose_pose`).
    Needs ``len(keys) >= 2`` and ``num_frames >= 2``.
    """
    traj = []
    for i in range(num_frames):
        u = i / (num_frames - 1) * (len(keys) - 1)
        a = min(int(u), len(keys) - 2)
        t = u - a
        ka, kb = keys[a], keys[a + 1]
        t = 0.5 - 0.5 * math.cos(math.pi * t)  # ease in and out at the key poses
        traj.append(compose_pose(slerp(ka["view"], kb["view"], t),
                                 (1 - t) * ka["hand_pose"][3:] + t * kb["hand_pose"][3:],
                                 slerp(ka["rest_obj_rot"], kb["rest_obj_rot"], t),
                                 (1 - t) * ka["rest_obj_centre"] + t * kb["rest_obj_centre"],
                                 (1 - t) * ka["hand_trans"] + t * kb["hand_trans"], ka["j0"]))
    return traj
