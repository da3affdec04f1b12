"""Rotation conversions (thin wrappers around roma).

Conventions
-----------
- Rotation matrices act on column vectors: ``x_parent = R @ x_child``.
- Axis-angle is a rotation vector ``(..., 3)`` (axis times angle in radians).
- Quaternions are unit quaternions in roma's order ``(x, y, z, w)``.
- 6D is the first two columns of the rotation matrix, flattened row-major from ``R[..., :, :2]``
  (so ``(..., 6) == (r00, r01, r10, r11, r20, r21)``); it maps back through Gram-Schmidt.
"""
from __future__ import annotations

import roma
import torch

__all__ = [
    "rotation_between",
    "aa_to_matrix",
    "matrix_to_aa",
    "aa_to_quat",
    "quat_to_aa",
    "quat_to_matrix",
    "matrix_to_quat",
    "matrix_to_rot6d",
    "rot6d_to_matrix",
    "aa_to_rot6d",
    "rot6d_to_aa",
    "rot_z",
    "check_shape",
]


def check_shape(x: torch.Tensor, tail: tuple[int, ...], name: str = "input") -> None:
    """Raise ``ValueError`` unless ``x`` ends with the dimensions ``tail``."""
    if not isinstance(x, torch.Tensor):
        raise ValueError(f"{name}: expected a torch.Tensor, got {type(x).__name__}")
    n = len(tail)
    if x.dim() < n or tuple(x.shape[x.dim() - n:]) != tuple(tail):
        want = "(..., " + ", ".join(str(t) for t in tail) + ")"
        raise ValueError(f"{name}: expected shape {want}, got {tuple(x.shape)}")


def aa_to_matrix(aa: torch.Tensor) -> torch.Tensor:
    """Axis-angle ``(..., 3)`` -> rotation matrix ``(..., 3, 3)``."""
    check_shape(aa, (3,), "axis-angle")
    return roma.rotvec_to_rotmat(aa)


def matrix_to_aa(R: torch.Tensor) -> torch.Tensor:
    """Rotation matrix ``(..., 3, 3)`` -> axis-angle ``(..., 3)`` (angle in [0, pi])."""
    check_shape(R, (3, 3), "rotation matrix")
    return roma.rotmat_to_rotvec(R)


def aa_to_quat(aa: torch.Tensor) -> torch.Tensor:
    """Axis-angle ``(..., 3)`` -> unit quaternion ``(..., 4)`` (xyzw)."""
    check_shape(aa, (3,), "axis-angle")
    return roma.rotvec_to_unitquat(aa)


def quat_to_aa(q: torch.Tensor) -> torch.Tensor:
    """Unit quaternion ``(..., 4)`` (xyzw) -> axis-angle ``(..., 3)``."""
    check_shape(q, (4,), "quaternion")
    return roma.unitquat_to_rotvec(q)


def quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """Unit quaternion ``(..., 4)`` (xyzw) -> rotation matrix ``(..., 3, 3)``."""
    check_shape(q, (4,), "quaternion")
    return roma.unitquat_to_rotmat(q)


def matrix_to_quat(R: torch.Tensor) -> torch.Tensor:
    """Rotation matrix ``(..., 3, 3)`` -> unit quaternion ``(..., 4)`` (xyzw)."""
    check_shape(R, (3, 3), "rotation matrix")
    return roma.rotmat_to_unitquat(R)


def matrix_to_rot6d(R: torch.Tensor) -> torch.Tensor:
    """Rotation matrix ``(..., 3, 3)`` -> 6D ``(..., 6)``: the first two columns."""
    check_shape(R, (3, 3), "rotation matrix")
    return R[..., :, :2].reshape(*R.shape[:-2], 6)


def rot6d_to_matrix(x: torch.Tensor) -> torch.Tensor:
    """6D ``(..., 6)`` -> rotation matrix ``(..., 3, 3)`` via Gram-Schmidt (any non-degenerate input)."""
    check_shape(x, (6,), "6D rotation")
    return roma.special_gramschmidt(x.reshape(*x.shape[:-1], 3, 2))


def aa_to_rot6d(aa: torch.Tensor) -> torch.Tensor:
    """Axis-angle ``(..., 3)`` -> 6D ``(..., 6)``."""
    return matrix_to_rot6d(aa_to_matrix(aa))


def rot6d_to_aa(x: torch.Tensor) -> torch.Tensor:
    """6D ``(..., 6)`` -> axis-angle ``(..., 3)``."""
    return matrix_to_aa(rot6d_to_matrix(x))


def rot_z(angle: torch.Tensor) -> torch.Tensor:
    """Rotation about the world z axis by ``angle`` ``(...)`` radians -> ``(..., 3, 3)``."""
    c, s = torch.cos(angle), torch.sin(angle)
    o, z = torch.ones_like(angle), torch.zeros_like(angle)
    return torch.stack([c, -s, z, s, c, z, z, z, o], dim=-1).reshape(*angle.shape, 3, 3)


def rotation_between(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """The smallest rotation ``(..., 3, 3)`` taking unit vectors ``a`` onto ``b`` ``(..., 3)``.

    Rodrigues about the axis ``a x b``: ``I + [v]_x + [v]_x^2 / (1 + a.b)`` with ``v = a x b``; identity for
    ``a = b``; near ``a = -b`` the rotation is ill-defined and the clamp keeps it finite.
    """
    v = torch.cross(a, b, dim=-1)
    c = (a * b).sum(-1)
    vx = torch.zeros(*v.shape[:-1], 3, 3, dtype=v.dtype, device=v.device)
    vx[..., 0, 1], vx[..., 0, 2] = -v[..., 2], v[..., 1]
    vx[..., 1, 0], vx[..., 1, 2] = v[..., 2], -v[..., 0]
    vx[..., 2, 0], vx[..., 2, 1] = -v[..., 1], v[..., 0]
    eye = torch.eye(3, dtype=v.dtype, device=v.device).expand_as(vx)
    return eye + vx + vx @ vx / (1.0 + c)[..., None, None].clamp(min=1e-6)
