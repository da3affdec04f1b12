"""The body-model interface shared by every backend, and forward kinematics on the SMPL tree.

A body model maps (global orientation, body pose, shape, translation) to 24 joints (and vertices where the
backend has a mesh), batched over any leading dimensions and differentiable. Rotations may be given as
axis-angle ``(..., 23, 3)`` / ``(..., 69)``, 6D ``(..., 23, 6)`` / ``(..., 138)`` or matrices
``(..., 23, 3, 3)``; the global orientation as ``(..., 3)``, ``(..., 6)`` or ``(..., 3, 3)``.

SMPL semantics are kept exactly: the pelvis ends at ``rest_joints[0] + transl`` and every other joint is
rotated about the pelvis, so a pose from AMASS means the same motion in every backend.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from ..geometry import aa_to_matrix, rot6d_to_matrix
from .joints import NUM_BODY_JOINTS, NUM_JOINTS, SMPL_PARENTS

__all__ = ["BodyOutput", "BodyModel", "as_rotmat", "forward_kinematics"]


@dataclass
class BodyOutput:
    joints: torch.Tensor  # (..., 24, 3) world (or model-frame) joint positions
    vertices: torch.Tensor | None = None  # (..., V, 3) where the backend has a mesh
    global_rots: torch.Tensor | None = None  # (..., 24, 3, 3) world rotation of every joint frame


def as_rotmat(x: torch.Tensor, n: int | None, name: str) -> torch.Tensor:
    """Rotations in any supported representation -> matrices.

    ``n`` is the number of joints expected (23 for the body pose) or ``None`` for a single rotation.
    """
    if n is None:
        if x.dim() >= 2 and x.shape[-2:] == (3, 3):
            return x
        if x.shape[-1] == 3:
            return aa_to_matrix(x)
        if x.shape[-1] == 6:
            return rot6d_to_matrix(x)
        raise ValueError(f"{name}: expected (..., 3), (..., 6) or (..., 3, 3), got {tuple(x.shape)}")
    if x.dim() >= 3 and x.shape[-3:] == (n, 3, 3):
        return x
    if x.dim() >= 2 and x.shape[-2:] == (n, 3):
        return aa_to_matrix(x)
    if x.dim() >= 2 and x.shape[-2:] == (n, 6):
        return rot6d_to_matrix(x)
    if x.shape[-1] == 3 * n:
        return aa_to_matrix(x.reshape(*x.shape[:-1], n, 3))
    if x.shape[-1] == 6 * n:
        return rot6d_to_matrix(x.reshape(*x.shape[:-1], n, 6))
    raise ValueError(
        f"{name}: expected ({'...'}, {n}, 3|6), (..., {n}, 3, 3), (..., {3 * n}) or (..., {6 * n}), "
        f"got {tuple(x.shape)}"
    )


def forward_kinematics(
    local_rots: torch.Tensor,
    rest_joints: torch.Tensor,
    parents: tuple[int, ...] = SMPL_PARENTS,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Joint positions and world rotations from local rotations on a kinematic tree.

    Args:
        local_rots: ``(..., J, 3, 3)``, joint 0 being the root orientation.
        rest_joints: ``(..., J, 3)`` rest-pose joint positions (broadcast against ``local_rots``).
        parents: parent index per joint (root -1, parents before children).
    Returns:
        positions ``(..., J, 3)`` (root at ``rest_joints[..., 0, :]``) and world rotations ``(..., J, 3, 3)``.
    """
    J = len(parents)
    if local_rots.shape[-3:] != (J, 3, 3) or rest_joints.shape[-2:] != (J, 3):
        raise ValueError(
            f"forward_kinematics: local_rots (..., {J}, 3, 3) and rest_joints (..., {J}, 3) expected, "
            f"got {tuple(local_rots.shape)} and {tuple(rest_joints.shape)}"
        )
    batch = torch.broadcast_shapes(local_rots.shape[:-3], rest_joints.shape[:-2])
    local_rots = local_rots.expand(*batch, J, 3, 3)
    rest_joints = rest_joints.expand(*batch, J, 3)
    offsets = rest_joints - rest_joints[..., [max(p, 0) for p in parents], :]
    rots: list[torch.Tensor] = []
    pos: list[torch.Tensor] = []
    for j, p in enumerate(parents):
        if p < 0:
            rots.append(local_rots[..., j, :, :])
            pos.append(rest_joints[..., j, :])
        else:
            rots.append(rots[p] @ local_rots[..., j, :, :])
            pos.append(pos[p] + (rots[p] @ offsets[..., j, :, None]).squeeze(-1))
    return torch.stack(pos, dim=-2), torch.stack(rots, dim=-3)


class BodyModel(nn.Module):
    """Base class of the body-model backends (``skeleton``, ``smpl``)."""

    num_joints: int = NUM_JOINTS
    num_betas: int = 0
    has_vertices: bool = False

    def rest_joints(self, betas: torch.Tensor | None) -> torch.Tensor:  # pragma: no cover - interface
        """Rest-pose joints ``(..., 24, 3)`` for shape ``betas`` ``(..., num_betas)``."""
        raise NotImplementedError

    def _pose_joints(self, body_pose: torch.Tensor, global_orient: torch.Tensor | None,
                     betas: torch.Tensor | None, transl: torch.Tensor | None):
        """Forward kinematics on the model's rest joints: ``(joints (..., 24, 3), global rotations
        (..., 24, 3, 3), rest joints, local rotations, betas, batch shape)``; ``transl`` added to the joints."""
        local, _, betas, transl, batch = self._prepare(body_pose, global_orient, betas, transl)
        rest = self.rest_joints(betas).to(local.dtype)
        joints, rots = forward_kinematics(local, rest)
        if transl is not None:
            joints = joints + transl[..., None, :]
        return joints, rots, rest, local, betas, batch

    def _prepare(
        self,
        body_pose: torch.Tensor,
        global_orient: torch.Tensor | None,
        betas: torch.Tensor | None,
        transl: torch.Tensor | None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None, torch.Tensor | None, tuple[int, ...]]:
        pose_R = as_rotmat(body_pose, NUM_BODY_JOINTS, "body_pose")
        batch = pose_R.shape[:-3]
        if global_orient is None:
            root_R = torch.eye(3, dtype=pose_R.dtype, device=pose_R.device).expand(*batch, 3, 3)
        elif tuple(global_orient.shape[:-1]) == tuple(batch) and global_orient.shape[-1] in (3, 6):
            # same leading dims as the body pose: (..., 3) axis-angle or (..., 6) 6D, never a matrix
            root_R = as_rotmat(global_orient[..., None, :], 1, "global_orient")[..., 0, :, :]
        else:
            root_R = as_rotmat(global_orient, None, "global_orient")
        batch = torch.broadcast_shapes(batch, root_R.shape[:-2])
        if betas is not None:
            betas = self._fit_betas(betas)
            batch = torch.broadcast_shapes(batch, betas.shape[:-1])
        if transl is not None:
            if transl.shape[-1] != 3:
                raise ValueError(f"transl: expected (..., 3), got {tuple(transl.shape)}")
            batch = torch.broadcast_shapes(batch, transl.shape[:-1])
        local = torch.cat([root_R.expand(*batch, 3, 3)[..., None, :, :], pose_R.expand(*batch, 23, 3, 3)], dim=-3)
        return local, root_R, betas, transl, tuple(batch)

    def _fit_betas(self, betas: torch.Tensor) -> torch.Tensor:
        """Truncate or zero-pad a shape vector to this backend's ``num_betas``."""
        n = betas.shape[-1]
        if n == self.num_betas:
            return betas
        if n > self.num_betas:
            return betas[..., : self.num_betas]
        return torch.cat([betas, betas.new_zeros(*betas.shape[:-1], self.num_betas - n)], dim=-1)

    def forward(
        self,
        body_pose: torch.Tensor,
        global_orient: torch.Tensor | None = None,
        betas: torch.Tensor | None = None,
        transl: torch.Tensor | None = None,
    ) -> BodyOutput:  # pragma: no cover - interface
        raise NotImplementedError

    def joints(self, *args, **kwargs) -> torch.Tensor:
        """Shortcut for ``forward(...).joints``."""
        return self.forward(*args, **kwargs).joints
