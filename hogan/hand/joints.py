"""MANO joint names, kinematic tree, fingertip vertices and the native <-> SNAP keypoint orders.

Two 21-point orders are in use (the keypoint layouts of ``docs/data_formats.md``):

* **native** (MANO, HO-3D ``handJoints3D``, :class:`hogan.hand.output.HandOutput`): the 16 MANO
  joints, whose finger order is index, middle, *pinky, ring*, thumb, then the five fingertips
  16 thumb, 17 index, 18 middle, 19 ring, 20 pinky;
* **SNAP** ("simple"; manopth / manotorch output, DexYCB ``joint_3d`` / ``joint_2d``): the wrist,
  then thumb, index, middle, ring, pinky, each as four points from the base to the tip.

MANO has no fingertip joints: every library appends five mesh vertices, and the vertex ids differ
between libraries (:data:`TIP_VERTEX_IDS`). Our MANO layer uses the manopth convention by default
(the DexYCB toolkit, HOGAN-DexYCB, ArtiBoost and CPF use it), which differs between the right and
the left hand in the middle fingertip (444 vs 445).
"""
from __future__ import annotations

from typing import Dict, Tuple, TypeVar

import numpy as np
import torch

__all__ = [
    "MANO_JOINT_NAMES", "MANO_PARENTS", "NATIVE21_NAMES", "NATIVE21_PARENTS", "TIP_NAMES",
    "SNAP21_NAMES", "SNAP21_PARENTS", "NATIVE_TO_SNAP", "SNAP_TO_NATIVE", "TIP_VERTEX_IDS",
    "tip_vertex_ids", "native_to_snap", "snap_to_native",
]

#: The 16 MANO joints in the order of the model's ``J_regressor`` rows and pose vector.
MANO_JOINT_NAMES: Tuple[str, ...] = (
    "wrist",
    "index1", "index2", "index3",
    "middle1", "middle2", "middle3",
    "pinky1", "pinky2", "pinky3",
    "ring1", "ring2", "ring3",
    "thumb1", "thumb2", "thumb3",
)

#: Parent of each MANO joint (``-1`` for the root); equals row 0 of ``kintree_table`` with the
#: root sentinel replaced by ``-1``.
MANO_PARENTS: Tuple[int, ...] = (-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14)

#: Fingertip names in the order they are appended to the 16 joints (native indices 16..20).
TIP_NAMES: Tuple[str, ...] = ("thumb_tip", "index_tip", "middle_tip", "ring_tip", "pinky_tip")

#: The 21 native keypoints.
NATIVE21_NAMES: Tuple[str, ...] = MANO_JOINT_NAMES + TIP_NAMES

#: Parent of each native keypoint; a tip hangs off the last joint of its finger.
NATIVE21_PARENTS: Tuple[int, ...] = MANO_PARENTS + (15, 3, 6, 12, 9)

#: ``snap = native[NATIVE_TO_SNAP]``: for each SNAP slot, the native index it takes.
NATIVE_TO_SNAP: Tuple[int, ...] = (0, 13, 14, 15, 16, 1, 2, 3, 17, 4, 5, 6, 18, 10, 11, 12, 19, 7, 8, 9, 20)

#: ``native = snap[SNAP_TO_NATIVE]`` (the inverse permutation of :data:`NATIVE_TO_SNAP`).
SNAP_TO_NATIVE: Tuple[int, ...] = tuple(int(i) for i in np.argsort(NATIVE_TO_SNAP))

#: The 21 SNAP keypoints, named as in DexYCB.
SNAP21_NAMES: Tuple[str, ...] = ("wrist",) + tuple(
    f"{finger}_{part}"
    for finger in ("thumb", "index", "middle", "ring", "little")
    for part in ("mcp", "pip", "dip", "tip")
)

#: Parent of each SNAP keypoint: each finger is a chain of four from the wrist.
SNAP21_PARENTS: Tuple[int, ...] = (-1,) + tuple(
    0 if k == 0 else 1 + 4 * f + k - 1 for f in range(5) for k in range(4)
)

#: Fingertip vertex ids, ordered thumb, index, middle, ring, pinky, per convention.
TIP_VERTEX_IDS: Dict[str, Tuple[int, int, int, int, int]] = {
    "manopth_right": (745, 317, 444, 556, 673),  # also manotorch; DexYCB, HOGAN-DexYCB
    "manopth_left": (745, 317, 445, 556, 673),
    "ho3d": (744, 333, 444, 555, 672),  # HO-3D's patched MANO lbs.py (handJoints3D)
    "smplx": (744, 320, 443, 554, 671),  # smplx / otaheri-MANO TIP_IDS
}

_CONVENTIONS = ("manopth", "ho3d", "smplx")

ArrayT = TypeVar("ArrayT", np.ndarray, torch.Tensor)


def tip_vertex_ids(convention: str = "manopth", side: str = "right") -> Tuple[int, int, int, int, int]:
    """Fingertip vertex ids (thumb, index, middle, ring, pinky) into MANO's 778 vertices.

    Args:
        convention: ``"manopth"`` (default; also manotorch and DexYCB; side-dependent),
            ``"ho3d"`` or ``"smplx"`` (the same ids for both sides).
        side: ``"right"`` or ``"left"``.

    Returns:
        Five int vertex ids in ``[0, 778)``.
    """
    if side not in ("right", "left"):
        raise ValueError(f"side must be 'right' or 'left', got {side!r}")
    if convention == "manopth":
        return TIP_VERTEX_IDS[f"manopth_{side}"]
    if convention in ("ho3d", "smplx"):
        return TIP_VERTEX_IDS[convention]
    raise ValueError(f"unknown fingertip convention {convention!r}; choose one of {_CONVENTIONS}")


def _permute(points: ArrayT, index: Tuple[int, ...], axis: int, name: str) -> ArrayT:
    if not isinstance(points, (np.ndarray, torch.Tensor)):
        raise TypeError(f"{name} must be a numpy array or a torch tensor, got {type(points).__name__}")
    ndim = points.ndim if isinstance(points, np.ndarray) else points.dim()
    if not -ndim <= axis < ndim:
        raise ValueError(f"axis {axis} is out of range for {name} with shape {tuple(points.shape)}")
    if points.shape[axis] != 21:
        raise ValueError(
            f"{name} must have 21 keypoints along axis {axis}, got shape {tuple(points.shape)}; "
            "pass axis= if the keypoints lie along another axis"
        )
    if isinstance(points, np.ndarray):
        return np.take(points, np.asarray(index), axis=axis)
    return torch.index_select(points, axis, torch.as_tensor(index, dtype=torch.long, device=points.device))


def native_to_snap(j21: ArrayT, axis: int = -2) -> ArrayT:
    """Reorder 21 keypoints from the MANO-native order to the SNAP / DexYCB order.

    Args:
        j21: numpy array or torch tensor with 21 keypoints along ``axis``, e.g. ``(B, 21, 3)``
            or ``(21, 2)``; any dtype and unit (the values are only reordered).
        axis: the keypoint axis (default ``-2``, the usual ``(..., 21, C)`` layout).

    Returns:
        A new array / tensor of the same type, shape, dtype and device with
        ``out[..., k, :] = j21[..., NATIVE_TO_SNAP[k], :]``. Differentiable for tensors.
    """
    return _permute(j21, NATIVE_TO_SNAP, axis, "j21")


def snap_to_native(j21: ArrayT, axis: int = -2) -> ArrayT:
    """Reorder 21 keypoints from the SNAP / DexYCB order to the MANO-native order.

    The inverse of :func:`native_to_snap`: ``snap_to_native(native_to_snap(x)) == x``. Same
    argument and return conventions.
    """
    return _permute(j21, SNAP_TO_NATIVE, axis, "j21")
