"""The result of every hand model (the MANO layer and the procedural hand)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Optional, Tuple

import torch
from torch import nn

from hogan.hand.lbs import lbs
from hogan.utils.checks import check_tensor

__all__ = ["HandOutput", "HandModel", "prepare_hand_inputs"]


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


class HandModel(nn.Module):
    """What the MANO layer and the procedural hand share: buffers, properties and the skinning.

    Subclasses register the buffers ``v_template (V, 3)``, ``shapedirs (V, 3, 10)``, ``posedirs
    (135, 3V)``, ``J_regressor (16, V)``, ``weights (V, 16)``, ``parents (16,)`` and ``tip_ids
    (5,)``, and define :attr:`hand_pose_dim` and :meth:`finger_pose` (``hand_pose`` -> the
    ``(B, 45)`` finger axis-angle that is skinned).
    """

    #: name used in input errors
    layer_name = "hand model"
    num_betas = 10

    @property
    def num_verts(self) -> int:
        """Number of mesh vertices ``V`` (778 for MANO)."""
        return int(self.v_template.shape[0])

    @property
    def dtype(self) -> torch.dtype:
        """Floating dtype of the model buffers (inputs must match)."""
        return self.v_template.dtype

    @property
    def device(self) -> torch.device:
        """Device of the model buffers (inputs must match)."""
        return self.v_template.device

    def _skin(self, global_orient: Optional[torch.Tensor], hand_pose: Optional[torch.Tensor],
              betas: Optional[torch.Tensor], transl: Optional[torch.Tensor]) -> HandOutput:
        """The forward pass of every hand model (arguments as in the subclasses' ``forward``):
        check / zero-fill the inputs, skin ``cat(global_orient, finger_pose(hand_pose))`` with
        :func:`hogan.hand.lbs.lbs`, append the fingertip vertices to the joints, then translate."""
        global_orient, hand_pose, betas, transl = prepare_hand_inputs(
            self.layer_name, self.v_template, self.hand_pose_dim, self.num_betas, global_orient, hand_pose, betas,
            transl)
        full_pose = torch.cat([global_orient, self.finger_pose(hand_pose)], dim=1)
        verts, joints = lbs(betas, full_pose, self.v_template, self.shapedirs, self.posedirs,
                            self.J_regressor, self.parents, self.weights)
        joints = torch.cat([joints, verts[:, self.tip_ids]], dim=1)
        offset = transl[:, None, :]
        return HandOutput(vertices=verts + offset, joints=joints + offset, full_pose=full_pose)
