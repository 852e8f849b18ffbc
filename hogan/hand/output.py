"""The result of every hand model (the MANO layer and the procedural hand)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Optional, Tuple

import torch

from hogan.utils.checks import check_tensor

__all__ = ["HandOutput", "prepare_hand_inputs"]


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


def prepare_hand_inputs(layer_name: str, template: torch.Tensor, pose_dim: int, num_betas: int,
                        global_orient: Optional[torch.Tensor], hand_pose: Optional[torch.Tensor],
                        betas: Optional[torch.Tensor], transl: Optional[torch.Tensor]
                        ) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Check a hand model's forward arguments and fill the missing ones with zeros.

    Args:
        layer_name: used in error messages (e.g. ``"MANO layer"``).
        template: a buffer of the layer (gives the dtype and device inputs must have).
        pose_dim: width of ``hand_pose``; num_betas: width of ``betas``.
        global_orient ``(B, 3)``, hand_pose ``(B, pose_dim)``, betas ``(B, num_betas)``,
        transl ``(B, 3)``: any may be None (zeros); with all None, ``B = 1``.

    Returns:
        The four tensors, all present, sharing ``B``.
    """
    given = {"global_orient": (global_orient, 3), "hand_pose": (hand_pose, pose_dim),
             "betas": (betas, num_betas), "transl": (transl, 3)}
    dims: Dict[str, int] = {}
    for name, (x, width) in given.items():
        if x is None:
            continue
        check_tensor(x, name, ("B", width), "float", dims)
        if x.dtype != template.dtype or x.device != template.device:
            raise TypeError(
                f"{name} is {x.dtype} on {x.device} but the {layer_name} is {template.dtype} on "
                f"{template.device}; cast the inputs with .to(layer.v_template) or the layer with .to()"
            )
    bsz = dims.get("B", 1)
    out = [x if x is not None else template.new_zeros(bsz, width) for x, width in given.values()]
    return out[0], out[1], out[2], out[3]
