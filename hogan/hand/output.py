"""The result of every hand model (the MANO layer and the procedural hand)."""
from __future__ import annotations

from dataclasses import dataclass

import torch

from hogan.utils.checks import check_tensor

__all__ = ["HandOutput"]


@dataclass(frozen=True)
class HandOutput:
    """Posed hand meshes and keypoints for a batch.

    Attributes:
        vertices: ``(B, V, 3)`` float, metres, in the frame of the inputs (the camera / world frame
            in which ``global_orient`` and ``transl`` were given). ``V = 778`` for MANO.
        joints: ``(B, 21, 3)`` float, metres, same frame, in the MANO-native 21-point order: the 16
            MANO joints (:data:`hogan.hand.joints.MANO_JOINT_NAMES`, wrist first) followed by five
            fingertip vertices, 16 thumb, 17 index, 18 middle, 19 ring, 20 pinky. Use
            :func:`hogan.hand.joints.native_to_snap` for the DexYCB / SNAP order.
        full_pose: ``(B, 48)`` float, radians, the axis-angle pose that was skinned: root
            (global) rotation first, then the 15 finger joints in native order, each local to
            its parent; any PCA expansion and hand mean are already applied.
    """

    vertices: torch.Tensor
    joints: torch.Tensor
    full_pose: torch.Tensor

    def __post_init__(self) -> None:
        dims = check_tensor(self.vertices, "HandOutput.vertices", ("B", None, 3), "float")
        check_tensor(self.joints, "HandOutput.joints", ("B", 21, 3), "float", dims)
        check_tensor(self.full_pose, "HandOutput.full_pose", ("B", 48), "float", dims)

    @property
    def batch_size(self) -> int:
        """Number of hands ``B``."""
        return int(self.vertices.shape[0])
