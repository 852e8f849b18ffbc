"""The pose maths of HOGAN Studio: from a source sample and slider settings to a target sample.

Everything here is a small pure function of tensors / floats (no model, no file, no UI), so that
each rule can be tested on its own. :class:`Controls` holds one setting of every slider;
:func:`apply_controls` turns ``(source sample, controls, hand kinematics)`` into the target sample
(the :mod:`hogan.data.sample` contract: ``hand_pose (48)`` global orientation first, ``hand_betas``,
``hand_trans``, ``obj_rot (3, 3)``, ``obj_trans``, ``K``; OpenCV camera frame, metres).

The controls, in the order they are applied:

1. **Fingers** (``curl``, ``spread``: one value in ``[-1, 1]`` per finger, thumb, index, middle,
   ring, pinky). Each finger joint's axis-angle vector is read in its (flexion, abduction, twist)
   frame (:attr:`HandKinematics.frames`, the procedural hand's ``joint_frames``). Curl ``c > 0``
   moves the flexion of the finger's three joints the fraction ``c`` of the way to the upper
   flexion limit (``c = 1``: fully closed), ``c < 0`` the fraction ``|c|`` toward the lower limit
   (``c = -1``: fully open / hyper-extended). Spread ``s`` moves the abduction of the finger's
   first joint the same way toward the limit that takes it away from the middle finger (index and
   middle: toward the thumb; ring and pinky: away from it; the thumb: away from the palm), ``s < 0``
   toward the other limit. Only the change is added to the pose, so ``0`` leaves it bit-identical.
2. **Wrist** (``wrist``: degrees about the hand's own x, y, z axes, composed as
   ``R_x R_y R_z``): the hand turns about its wrist joint, ``R_g' = R_g R_w``; the wrist stays in
   place and the object, held, turns with the hand (the grasp is kept).
3. **Object relative to the hand** (``obj_rot``: degrees about the hand's x, y, z axes, turning
   the object about its own centre; ``obj_offset``: metres along the hand's axes). With the
   object's pose in the hand frame ``(R_rel, p_rel) = (R_g^T R_o, R_g^T (t_o - w))`` (``w`` the
   wrist position), the new pose is ``R_rel' = R_obj R_rel``, ``p_rel' = p_rel + obj_offset``
   and back in the camera ``R_o' = R_g' R_rel'``, ``t_o' = w + R_g' p_rel'``. So an offset is
   applied after the rotation and does not turn with it, and with a zero wrist rotation an offset
   ``d`` moves the object by ``R_g d`` in the camera.
4. **Camera orbit** (``orbit = (azimuth, elevation)`` degrees, each within ``+-30``, the
   novel-view range of the paper's data creation): the camera circles the hand-object centre
   ``c = (w + t_o) / 2`` (the midpoint of the wrist and the object's centre, after steps 1-3).
   Moving the camera so is the same image as turning the scene the other way about ``c``: every
   point ``X`` becomes ``R (X - c) + c`` with ``R = R_x(elevation) R_y(azimuth)`` in camera axes
   (azimuth about the image's vertical axis, elevation about its horizontal one). ``K`` and the
   source image stay; ``c`` keeps its projection.

The hand's root joint rotates about the rest-pose wrist joint ``J_0(betas)``
(:attr:`HandKinematics.root`), as in MANO: a rigid motion ``X -> R X + b`` of the posed hand is
``global_orient' = R global_orient`` and ``hand_trans' = R (J_0 + t) + b - J_0``.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np
import torch

from hogan.hand.joints import MANO_JOINT_NAMES

__all__ = ["FINGERS", "FINGER_JOINTS", "SPREAD_AWAY", "MAX_ORBIT_DEG", "Controls", "HandKinematics",
           "hand_kinematics", "euler_matrix", "rotvec_to_matrix", "matrix_to_rotvec", "finger_pose_with",
           "apply_controls", "hand_object_centre", "interpolate_controls", "controls_from_dict"]

#: Fingers in slider order.
FINGERS: Tuple[str, ...] = ("thumb", "index", "middle", "ring", "pinky")
#: MANO joint ids (1..15) of each finger, base to tip, from :data:`hogan.hand.joints.MANO_JOINT_NAMES`.
FINGER_JOINTS: Dict[str, Tuple[int, int, int]] = {
    f: tuple(i for i, n in enumerate(MANO_JOINT_NAMES) if n.startswith(f)) for f in FINGERS}
#: +1 where spreading a finger (moving it away from the middle finger; the thumb: away from the
#: palm) is a positive abduction angle of its first joint, -1 where it is negative.
SPREAD_AWAY: Dict[str, int] = {"thumb": 1, "index": 1, "middle": 1, "ring": -1, "pinky": -1}
#: The largest orbit angle (degrees) on each axis.
MAX_ORBIT_DEG = 30.0


def _floats(value, n: int, name: str, lo: float, hi: float) -> Tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"Controls.{name} must be {n} numbers, got {value!r}") from None
    if len(vals) != n:
        raise ValueError(f"Controls.{name} must have {n} values, got {len(vals)}")
    for v in vals:
        if not math.isfinite(v) or not lo <= v <= hi:
            raise ValueError(f"Controls.{name} values must be finite and within [{lo:g}, {hi:g}], got {vals}")
    return vals


@dataclass(frozen=True)
class Controls:
    """One setting of the studio's pose sliders (see the module docstring for what each does).

    Attributes:
        curl: 5 values in ``[-1, 1]`` (thumb, index, middle, ring, pinky); 0 = the source's curl.
        spread: 5 values in ``[-1, 1]``; 0 = the source's spread.
        wrist: ``(x, y, z)`` degrees in ``[-180, 180]``, the hand's own axes.
        obj_rot: ``(x, y, z)`` degrees in ``[-180, 180]``, the hand's axes, about the object's centre.
        obj_offset: ``(x, y, z)`` metres in ``[-0.5, 0.5]``, the hand's axes.
        orbit: ``(azimuth, elevation)`` degrees, each within ``+-MAX_ORBIT_DEG``.

    Raises ``ValueError`` (naming the field) for a wrong count, a non-finite value or a value out of range.
    """

    curl: Tuple[float, ...] = (0.0,) * 5
    spread: Tuple[float, ...] = (0.0,) * 5
    wrist: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    obj_rot: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    obj_offset: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    orbit: Tuple[float, float] = (0.0, 0.0)

    def __post_init__(self):
        for name, n, lo, hi in (("curl", 5, -1, 1), ("spread", 5, -1, 1), ("wrist", 3, -180, 180),
                                ("obj_rot", 3, -180, 180), ("obj_offset", 3, -0.5, 0.5),
                                ("orbit", 2, -MAX_ORBIT_DEG, MAX_ORBIT_DEG)):
            object.__setattr__(self, name, _floats(getattr(self, name), n, name, lo, hi))

    def is_neutral(self) -> bool:
        """True when every control is 0 (the target is the source pose)."""
        return all(v == 0 for f in dataclasses.fields(self) for v in getattr(self, f.name))

    def to_dict(self) -> Dict[str, List[float]]:
        return {f.name: list(getattr(self, f.name)) for f in dataclasses.fields(self)}


def controls_from_dict(values: Mapping[str, Any]) -> Controls:
    """:class:`Controls` from a dict of its fields (missing ones 0); unknown keys are an error."""
    names = {f.name for f in dataclasses.fields(Controls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ValueError(f"unknown control(s) {unknown}; known: {sorted(names)}")
    return Controls(**{k: tuple(v) for k, v in values.items()})


def interpolate_controls(keys: Sequence[Controls], steps: int) -> List[Controls]:
    """``steps`` controls per segment between consecutive keyframes (linear in every value),
    ending on the last key: ``(len(keys) - 1) * steps + 1`` settings (``keys`` itself when it has one)."""
    if not keys:
        raise ValueError("interpolate_controls needs at least one keyframe")
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ValueError(f"steps must be a positive integer, got {steps!r}")
    out: List[Controls] = []
    names = [f.name for f in dataclasses.fields(Controls)]
    for a, b in zip(keys[:-1], keys[1:]):
        for k in range(steps):
            t = k / steps
            out.append(Controls(**{n: tuple((1 - t) * x + t * y for x, y in zip(getattr(a, n), getattr(b, n)))
                                   for n in names}))
    out.append(keys[-1])
    return out


# ----------------------------------------------------------------------------------------------
# rotations (float64 numpy)

def rotvec_to_matrix(v) -> np.ndarray:
    """Axis-angle ``(3,)`` (radians) -> rotation matrix ``(3, 3)`` float64 (Rodrigues)."""
    v = np.asarray(v, dtype=np.float64).reshape(3)
    theta = float(np.linalg.norm(v))
    if theta < 1e-12:
        return np.eye(3)
    k = v / theta
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(theta) * kx + (1.0 - math.cos(theta)) * (kx @ kx)


def matrix_to_rotvec(R) -> np.ndarray:
    """Rotation matrix ``(3, 3)`` -> axis-angle ``(3,)`` float64, angle in ``[0, pi]`` (stable near 0 and pi)."""
    R = np.asarray(R, dtype=np.float64).reshape(3, 3)
    cos = float(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))
    theta = math.acos(cos)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if theta < 1e-6:
        return 0.5 * w  # first order: R ~ I + [w]x
    if math.pi - theta > 1e-4:
        return theta / (2.0 * math.sin(theta)) * w
    # Near pi: the axis from the symmetric part, R = 2 k k^T - I.
    kk = (R + np.eye(3)) / 2.0
    i = int(np.argmax(np.diag(kk)))
    k = kk[:, i] / math.sqrt(max(kk[i, i], 1e-12))
    if np.dot(k, w) < 0:
        k = -k
    return theta * k / np.linalg.norm(k)


def euler_matrix(degrees: Sequence[float]) -> np.ndarray:
    """``R_x(a) R_y(b) R_z(c)`` for ``degrees = (a, b, c)``: float64 ``(3, 3)``."""
    a, b, c = (math.radians(float(d)) for d in degrees)
    ca, sa, cb, sb, cc, sc = math.cos(a), math.sin(a), math.cos(b), math.sin(b), math.cos(c), math.sin(c)
    rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    rz = np.array([[cc, -sc, 0], [sc, cc, 0], [0, 0, 1]])
    return rx @ ry @ rz


def orbit_matrix(orbit: Sequence[float]) -> np.ndarray:
    """The scene rotation of a camera orbit ``(azimuth, elevation)`` degrees: ``R_x(el) R_y(az)``."""
    az, el = (float(v) for v in orbit)
    return euler_matrix((el, 0.0, 0.0)) @ euler_matrix((0.0, az, 0.0))


# ----------------------------------------------------------------------------------------------
# hand kinematics

@dataclass(frozen=True)
class HandKinematics:
    """What the pose maths needs of a hand model for one identity.

    Attributes:
        root: ``(3,)`` float64, the rest-pose wrist joint ``J_0(betas)`` (the root rotates about it).
        frames: ``(15, 3, 3)`` float64 rows (flexion, abduction, twist) of each finger joint's frame
            in its parent's frame, or None when the hand model has none (then curl / spread are refused).
        limits: ``(15, 3, 2)`` float64 ``(min, max)`` radians of those components, or None.
    """

    root: np.ndarray
    frames: Optional[np.ndarray] = None
    limits: Optional[np.ndarray] = None


def hand_kinematics(hand_model, betas) -> HandKinematics:
    """:class:`HandKinematics` of ``hand_model`` for ``betas (10,)``: the rest wrist joint from one
    forward pass at zero pose, and the joint frames / limits when the model has them (the
    procedural hand's ``joint_frames`` / ``joint_limits``; the MANO layer has none)."""
    ref = next(iter(hand_model.buffers()))
    b = torch.as_tensor(betas, dtype=ref.dtype, device=ref.device).reshape(1, -1)
    with torch.no_grad():
        out = hand_model(global_orient=torch.zeros(1, 3, dtype=ref.dtype, device=ref.device),
                         hand_pose=torch.zeros(1, 45, dtype=ref.dtype, device=ref.device), betas=b,
                         transl=torch.zeros(1, 3, dtype=ref.dtype, device=ref.device))
    root = out.joints[0, 0].double().cpu().numpy()
    frames = getattr(hand_model, "joint_frames", None)
    limits = getattr(hand_model, "joint_limits", None)
    if frames is None or limits is None:
        return HandKinematics(root=root)
    return HandKinematics(root=root, frames=frames.double().cpu().numpy(), limits=limits.double().cpu().numpy())


def finger_pose_with(finger_pose, curl: Sequence[float], spread: Sequence[float],
                     kin: HandKinematics) -> torch.Tensor:
    """The finger pose ``(45,)`` with ``curl`` / ``spread`` applied (module docstring, step 1).

    Returns a new float32 tensor equal to ``finger_pose`` where a finger's curl and spread are 0.

    Raises:
        ValueError: a non-zero curl or spread with a hand model that has no joint frames.
    """
    base = torch.as_tensor(finger_pose, dtype=torch.float32).reshape(45)
    if all(c == 0 for c in curl) and all(s == 0 for s in spread):
        return base.clone()
    if kin.frames is None or kin.limits is None:
        raise ValueError("curl and spread need a hand model with joint frames and limits (the procedural hand); "
                         "this checkpoint's hand model has none")
    aa = base.double().numpy().reshape(15, 3)
    ang = np.einsum("jkc,jc->jk", kin.frames, aa)  # (15, 3): flexion, abduction, twist
    new = ang.copy()

    def toward(value, amount, lo, hi):
        """``value`` moved the fraction ``|amount|`` of the way to ``hi`` (amount > 0) or ``lo``."""
        return value + abs(amount) * ((hi if amount > 0 else lo) - value)

    for f, c, s in zip(FINGERS, curl, spread):
        if c != 0:
            for j in FINGER_JOINTS[f]:
                lo, hi = kin.limits[j - 1, 0]
                new[j - 1, 0] = toward(ang[j - 1, 0], float(c), lo, hi)
        if s != 0:
            j = FINGER_JOINTS[f][0]
            lo, hi = kin.limits[j - 1, 1]
            amount = float(s) * SPREAD_AWAY[f]
            new[j - 1, 1] = toward(ang[j - 1, 1], amount, lo, hi)
    delta = np.einsum("jkc,jk->jc", kin.frames, new - ang).reshape(45)  # frames are orthonormal
    return (base.double() + torch.from_numpy(delta)).float()


def hand_object_centre(hand_trans, obj_trans, kin: HandKinematics) -> np.ndarray:
    """The orbit pivot ``c = (w + t_o) / 2`` (``w = J_0 + hand_trans``, the wrist), float64 ``(3,)``."""
    w = kin.root + np.asarray(hand_trans, dtype=np.float64).reshape(3)
    return 0.5 * (w + np.asarray(obj_trans, dtype=np.float64).reshape(3))


def apply_controls(sample: Mapping[str, Any], controls: Controls, kin: HandKinematics) -> Dict[str, Any]:
    """The target sample of ``sample`` under ``controls`` (module docstring, steps 1-4).

    Args:
        sample: a sample dict (at least ``hand_pose (48)``, ``hand_trans (3)``, ``obj_rot (3, 3)``,
            ``obj_trans (3)``; everything else is copied over by reference).
        controls: the slider settings.
        kin: :func:`hand_kinematics` of the sample's hand model and betas.

    Returns:
        A new dict; ``hand_pose``, ``hand_trans``, ``obj_rot`` and ``obj_trans`` are new float32
        tensors (the inputs' values exactly where a step is neutral); ``K`` and the image are the
        source's. Keys derived from the source pose (``mask_hand``, ``mask_obj``, ``hand_joints``)
        are dropped unless the controls are neutral.
    """
    if not isinstance(controls, Controls):
        raise TypeError(f"apply_controls expects Controls, got {type(controls).__name__}")
    out = dict(sample)
    pose = torch.as_tensor(sample["hand_pose"], dtype=torch.float32).reshape(48)
    hand_pose = torch.cat([pose[:3], finger_pose_with(pose[3:], controls.curl, controls.spread, kin)])
    hand_trans = torch.as_tensor(sample["hand_trans"], dtype=torch.float32).reshape(3).clone()
    obj_rot = torch.as_tensor(sample["obj_rot"], dtype=torch.float32).reshape(3, 3).clone()
    obj_trans = torch.as_tensor(sample["obj_trans"], dtype=torch.float32).reshape(3).clone()
    rigid = any(controls.wrist) or any(controls.obj_rot) or any(controls.obj_offset)
    if rigid:
        R_g = rotvec_to_matrix(hand_pose[:3].double().numpy())
        w = kin.root + hand_trans.double().numpy()
        R_o, t_o = obj_rot.double().numpy(), obj_trans.double().numpy()
        R_rel, p_rel = R_g.T @ R_o, R_g.T @ (t_o - w)
        R_g2 = R_g @ euler_matrix(controls.wrist) if any(controls.wrist) else R_g
        R_rel = euler_matrix(controls.obj_rot) @ R_rel
        p_rel = p_rel + np.asarray(controls.obj_offset)
        obj_rot = torch.from_numpy(R_g2 @ R_rel).float()
        obj_trans = torch.from_numpy(w + R_g2 @ p_rel).float()
        if any(controls.wrist):
            hand_pose[:3] = torch.from_numpy(matrix_to_rotvec(R_g2)).float()
    if any(controls.orbit):
        R = orbit_matrix(controls.orbit)
        c = hand_object_centre(hand_trans, obj_trans, kin)
        R_g = rotvec_to_matrix(hand_pose[:3].double().numpy())
        w = kin.root + hand_trans.double().numpy()
        hand_pose[:3] = torch.from_numpy(matrix_to_rotvec(R @ R_g)).float()
        hand_trans = torch.from_numpy(R @ (w - c) + c - kin.root).float()
        obj_rot = torch.from_numpy(R @ obj_rot.double().numpy()).float()
        obj_trans = torch.from_numpy(R @ (obj_trans.double().numpy() - c) + c).float()
    out.update(hand_pose=hand_pose, hand_trans=hand_trans, obj_rot=obj_rot, obj_trans=obj_trans)
    if not controls.is_neutral():
        for key in ("mask_hand", "mask_obj", "hand_joints"):
            out.pop(key, None)
    return out
