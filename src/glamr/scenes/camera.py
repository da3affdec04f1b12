"""World <-> camera conversion of a person's root (SMPL ``global_orient`` and ``transl``).

Semantics (fixed; the optimizer and every loader rely on them)
-------------------------------------------------------------
SMPL rotates the whole body about the pelvis: a rest-pose point ``x`` ends at
``R (x - j0) + j0 + trans``, where ``j0 = rest_joints(betas)[0]`` is the rest pelvis. The root pose is
therefore the rigid transform ``P = [R | j0 + trans - R j0]`` (body rest frame -> world), and the pelvis sits
at ``trans + j0``.

A camera-frame estimate ``(R~, T~)`` is the SMPL root in camera coordinates: the body posed with
``global_orient = R~`` and ``transl = T~`` equals ``T_w2c`` applied to the body posed in the world with
``(R_w, trans_w)``. Because SMPL rotates about the pelvis this gives

    R~ = R_w2c R_w,        T~ = R_w2c (trans_w + j0) + t_w2c - j0

(not simply ``R_w2c trans_w + t_w2c``), and the inverse

    R_w = R_w2c^T R~,      trans_w = R_w2c^T (T~ + j0 - t_w2c) - j0.

Rotations may be axis-angle ``(..., 3)`` or matrices ``(..., 3, 3)``; the output uses the input's form.
Everything is batched (broadcast over leading dims) and differentiable.
"""
from __future__ import annotations

import torch

from ..geometry import aa_to_matrix, check_shape, make_transform, matrix_to_aa

__all__ = ["world_to_camera", "camera_to_world", "root_transform", "root_from_transform"]


def _as_matrix(rot: torch.Tensor, name: str) -> tuple[torch.Tensor, bool]:
    if rot.dim() >= 2 and rot.shape[-2:] == (3, 3):
        return rot, False
    check_shape(rot, (3,), name)
    return aa_to_matrix(rot), True


def _transform_root(R: torch.Tensor, trans: torch.Tensor, T: torch.Tensor, pelvis_rest: torch.Tensor):
    check_shape(trans, (3,), "trans")
    check_shape(T, (4, 4), "T_w2c")
    check_shape(pelvis_rest, (3,), "pelvis_rest")
    Rt, tt = T[..., :3, :3], T[..., :3, 3]
    R_new = Rt @ R
    pelvis = trans + pelvis_rest
    trans_new = (Rt @ pelvis.unsqueeze(-1)).squeeze(-1) + tt - pelvis_rest
    return R_new, trans_new


def world_to_camera(
    root_orient: torch.Tensor, trans: torch.Tensor, T_w2c: torch.Tensor, pelvis_rest: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """World root ``(R_w, trans_w)`` -> camera-frame ``(R~, T~)``.

    Args:
        root_orient: ``(..., 3)`` axis-angle or ``(..., 3, 3)``, body -> world.
        trans: ``(..., 3)`` world SMPL translation.
        T_w2c: ``(..., 4, 4)`` world -> camera.
        pelvis_rest: ``(..., 3)`` rest pelvis ``rest_joints(betas)[..., 0, :]`` of the body model used.
    Returns:
        ``root_orient_cam`` (same form as ``root_orient``) and ``trans_cam`` ``(..., 3)``.
    """
    R, was_aa = _as_matrix(root_orient, "root_orient")
    R_c, t_c = _transform_root(R, trans, T_w2c, pelvis_rest)
    return (matrix_to_aa(R_c) if was_aa else R_c), t_c


def camera_to_world(
    root_orient_cam: torch.Tensor, trans_cam: torch.Tensor, T_w2c: torch.Tensor, pelvis_rest: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Camera-frame ``(R~, T~)`` -> world root ``(R_w, trans_w)`` (inverse of :func:`world_to_camera`)."""
    from ..geometry import invert

    R, was_aa = _as_matrix(root_orient_cam, "root_orient_cam")
    R_w, t_w = _transform_root(R, trans_cam, invert(T_w2c), pelvis_rest)
    return (matrix_to_aa(R_w) if was_aa else R_w), t_w


def root_transform(root_orient: torch.Tensor, trans: torch.Tensor, pelvis_rest: torch.Tensor) -> torch.Tensor:
    """Rigid root pose ``P`` ``(..., 4, 4)`` = ``[R | j0 + trans - R j0]`` (body rest frame -> world/camera).

    ``P_world = T_c2w @ P_cam`` holds exactly for a camera-frame estimate, which is what the camera
    initialisation of SPEC section 5 (supplementary Eq. 1) averages.
    """
    R, _ = _as_matrix(root_orient, "root_orient")
    check_shape(trans, (3,), "trans")
    t = pelvis_rest + trans - (R @ pelvis_rest.unsqueeze(-1)).squeeze(-1)
    return make_transform(R, t)


def root_from_transform(P: torch.Tensor, pelvis_rest: torch.Tensor, aa: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
    """Inverse of :func:`root_transform`: ``(root_orient, trans)`` (axis-angle unless ``aa=False``)."""
    check_shape(P, (4, 4), "root transform")
    R, t = P[..., :3, :3], P[..., :3, 3]
    trans = t - pelvis_rest + (R @ pelvis_rest.unsqueeze(-1)).squeeze(-1)
    return (matrix_to_aa(R) if aa else R), trans
