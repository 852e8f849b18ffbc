"""Linear blend skinning shared by the MANO layer and the procedural hand.

The conventions follow the original MANO / SMPL formulation (and therefore the standard
implementations such as smplx and manopth):

1. ``v_shaped = v_template + shapedirs . betas``; joints are regressed from the shaped mesh.
2. The pose is one axis-angle vector per joint, the root first; each joint's rotation is local to
   its parent. Rodrigues turns each into a matrix.
3. Pose correctives ``posedirs . vec(R_j - I)`` for joints ``1..J-1`` (row-major, ``9 * (J-1)``).
4. Kinematic chain: root transform ``[R_0 | J_0]``, child ``parent @ [R_j | J_j - J_parent]``;
   the rest-pose joint location is removed from each global transform, and transforms are
   blended per vertex with the skinning weights. The root therefore rotates about the root
   joint ``J_0(beta)``, not about the origin.
5. The translation is added to vertices and joints *after* skinning (by the caller).
"""
from __future__ import annotations

from typing import Tuple

import torch

from hogan.utils.checks import check_tensor

__all__ = ["batch_rodrigues", "rigid_transforms", "lbs"]


def batch_rodrigues(rot_vecs: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """Axis-angle vectors ``(N, 3)`` (radians, angle = norm) -> rotation matrices ``(N, 3, 3)``.

    ``R = I + sin(a) K + (1 - cos(a)) K^2`` with ``K`` the cross-product matrix of the unit axis.
    ``eps`` is added to every component before taking the norm (as the standard MANO layers do)
    so that the zero vector maps to the identity without NaNs and gradients stay finite.
    """
    check_tensor(rot_vecs, "rot_vecs", (None, 3), "float")
    angle = torch.norm(rot_vecs + eps, dim=1, keepdim=True)  # (N, 1)
    axis = rot_vecs / angle
    cos = torch.cos(angle)[:, :, None]
    sin = torch.sin(angle)[:, :, None]
    rx, ry, rz = axis[:, 0], axis[:, 1], axis[:, 2]
    zeros = torch.zeros_like(rx)
    k = torch.stack([zeros, -rz, ry, rz, zeros, -rx, -ry, rx, zeros], dim=1).view(-1, 3, 3)
    eye = torch.eye(3, dtype=rot_vecs.dtype, device=rot_vecs.device)[None]
    return eye + sin * k + (1 - cos) * torch.bmm(k, k)


def rigid_transforms(rot_mats: torch.Tensor, joints: torch.Tensor, parents: torch.Tensor
                     ) -> Tuple[torch.Tensor, torch.Tensor]:
    """Forward kinematics along a kinematic tree.

    Args:
        rot_mats: ``(B, J, 3, 3)`` local rotations (joint 0 is the root).
        joints: ``(B, J, 3)`` rest-pose joint locations.
        parents: ``(J,)`` int64, ``parents[0] = -1`` and ``parents[j] < j`` for ``j > 0``.

    Returns:
        ``(posed_joints (B, J, 3), rel_transforms (B, J, 4, 4))`` where ``rel_transforms`` maps
        rest-pose points to posed points (rest joint location removed), ready for skinning.
    """
    bsz, nj = joints.shape[:2]
    par = [int(p) for p in parents.tolist()]  # one host copy, not one device sync per joint
    rel = joints.clone()
    rel[:, 1:] = joints[:, 1:] - joints[:, par[1:]]
    top = torch.cat([rot_mats, rel[..., None]], dim=-1)  # (B, J, 3, 4)
    bottom = rot_mats.new_tensor([0.0, 0.0, 0.0, 1.0]).expand(bsz, nj, 1, 4)
    local = torch.cat([top, bottom], dim=-2)  # (B, J, 4, 4)
    chain = [local[:, 0]]
    for j in range(1, nj):
        chain.append(torch.matmul(chain[par[j]], local[:, j]))
    glob = torch.stack(chain, dim=1)
    posed_joints = glob[:, :, :3, 3]
    # Remove the rest-pose joint location: T_rel = T_glob - [0 | R_glob @ J_rest].
    offset = torch.matmul(glob[:, :, :3, :3], joints[..., None])  # (B, J, 3, 1)
    rel_tf = glob.clone()
    rel_tf[:, :, :3, 3:] = glob[:, :, :3, 3:] - offset
    return posed_joints, rel_tf


def lbs(
    betas: torch.Tensor,
    pose: torch.Tensor,
    v_template: torch.Tensor,
    shapedirs: torch.Tensor,
    posedirs: torch.Tensor,
    j_regressor: torch.Tensor,
    parents: torch.Tensor,
    weights: torch.Tensor,
) -> Tuple[torch.Tensor, torch.Tensor]:
    """Shape, pose and skin a template mesh (no translation).

    Args:
        betas: ``(B, NB)`` shape coefficients.
        pose: ``(B, J * 3)`` axis-angle per joint, root first.
        v_template: ``(V, 3)`` rest-pose template.
        shapedirs: ``(V, 3, NB)`` shape blend shapes.
        posedirs: ``(9 * (J - 1), V * 3)`` pose blend shapes (row-major ``R - I`` features of
            joints ``1..J-1`` times flattened vertex offsets), or ``(V, 3, 9 * (J - 1))`` as
            stored in the MANO pickle.
        j_regressor: ``(J, V)`` dense joint regressor.
        parents: ``(J,)`` int64 kinematic tree (``parents[0] = -1``).
        weights: ``(V, J)`` skinning weights, rows summing to one.

    Returns:
        ``(verts (B, V, 3), joints (B, J, 3))`` in the template's units.
    """
    bsz = betas.shape[0]
    nv = v_template.shape[0]
    nj = j_regressor.shape[0]
    check_tensor(pose, "pose", (bsz, nj * 3), "float")
    check_tensor(shapedirs, "shapedirs", (nv, 3, betas.shape[1]), "float")
    if posedirs.dim() == 3:
        posedirs = posedirs.reshape(nv * 3, -1).t()
    check_tensor(posedirs, "posedirs", (9 * (nj - 1), nv * 3), "float")
    check_tensor(weights, "weights", (nv, nj), "float")
    v_shaped = v_template[None] + torch.einsum("bl,vcl->bvc", betas, shapedirs)
    joints = torch.einsum("jv,bvc->bjc", j_regressor, v_shaped)
    rot = batch_rodrigues(pose.reshape(-1, 3)).view(bsz, nj, 3, 3)
    eye = torch.eye(3, dtype=pose.dtype, device=pose.device)
    pose_feature = (rot[:, 1:] - eye).reshape(bsz, -1)
    v_posed = v_shaped + torch.matmul(pose_feature, posedirs).view(bsz, nv, 3)
    posed_joints, rel_tf = rigid_transforms(rot, joints, parents)
    tf = torch.matmul(weights, rel_tf.reshape(bsz, nj, 16)).view(bsz, nv, 4, 4)
    verts = torch.matmul(tf[:, :, :3, :3], v_posed[..., None])[..., 0] + tf[:, :, :3, 3]
    return verts, posed_joints
