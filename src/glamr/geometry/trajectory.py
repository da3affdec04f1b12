"""Heading and the egocentric trajectory representation (SPEC section 2).

Conventions
-----------
- World frame: z up, ground at z = 0.
- Body (root) frame: SMPL's canonical frame, y up, z forward (the way the body faces), x to the
  body's left. A root orientation ``R`` ``(..., 3, 3)`` maps body-frame vectors to the world.
- Heading vector: rotate the root frame by the smallest rotation that brings its up axis (body y) onto
  world z (this removes tilt), and take the resulting forward axis; it lies in the ground plane.
- Heading angle ``phi``: the heading frame is ``rot_z(phi)``; its y axis is the heading vector, so
  ``heading = (-sin phi, cos phi, 0)``.
- Heading coordinate at frame t: origin at the root's (x, y) on the ground (z = 0), axes ``rot_z(phi_t)``.
- Egocentric trajectory ``psi_t = (dx, dy, z, dphi, eta6d)``, 10 numbers per frame:
  ``(dx, dy)``: planar displacement from frame t-1 expressed in the heading frame of t-1;
  ``z``: absolute root height; ``dphi``: heading change wrapped to (-pi, pi];
  ``eta``: root orientation in the heading frame of t, ``rot_z(phi_t)^T R_t``, in 6D.
  Frame 0 is expressed relative to the world origin with heading 0, so ``psi`` alone determines the
  global trajectory and the conversion round-trips exactly; set ``psi[..., 0, :2]`` and
  ``psi[..., 0, 3]`` to place a predicted trajectory in the world.
"""
from __future__ import annotations

import math

import torch

from .rotation import check_shape, matrix_to_rot6d, rot6d_to_matrix, rot_z
from .transform import make_transform

__all__ = [
    "BODY_UP",
    "BODY_FORWARD",
    "PSI_DIM",
    "wrap_angle",
    "heading_vector",
    "heading_angle",
    "heading_rotation",
    "world_to_heading_transform",
    "global_to_ego",
    "ego_to_global",
]

BODY_UP = (0.0, 1.0, 0.0)
BODY_FORWARD = (0.0, 0.0, 1.0)
PSI_DIM = 10


def wrap_angle(a: torch.Tensor) -> torch.Tensor:
    """Wrap angles to (-pi, pi]."""
    return a - 2.0 * math.pi * torch.ceil((a - math.pi) / (2.0 * math.pi))


def heading_vector(R: torch.Tensor) -> torch.Tensor:
    """Unit heading vector ``(..., 3)`` (z = 0) of root orientations ``(..., 3, 3)``."""
    check_shape(R, (3, 3), "root orientation")
    u = R[..., :, 1]  # body up in world
    f = R[..., :, 2]  # body forward in world
    ez = torch.zeros_like(u)
    ez[..., 2] = 1.0
    v = torch.cross(u, ez, dim=-1)  # axis * sin of the tilt-removing rotation
    c = u[..., 2:3]
    # Rodrigues for the minimal rotation Q taking u to ez: Q f = f + v x f + v x (v x f) / (1 + c).
    # Near c = -1 (upside-down) the rotation is ill-defined; the clamp keeps it finite.
    vxf = torch.cross(v, f, dim=-1)
    h = f + vxf + torch.cross(v, vxf, dim=-1) / (1.0 + c).clamp(min=1e-6)
    h = torch.cat([h[..., :2], torch.zeros_like(h[..., 2:])], dim=-1)
    return h / h.norm(dim=-1, keepdim=True).clamp(min=1e-9)


def heading_angle(R: torch.Tensor) -> torch.Tensor:
    """Heading angle ``phi`` ``(...)`` such that ``rot_z(phi) @ (0, 1, 0)`` is the heading vector."""
    h = heading_vector(R)
    return torch.atan2(-h[..., 0], h[..., 1])


def heading_rotation(R: torch.Tensor) -> torch.Tensor:
    """Rotation ``(..., 3, 3)`` of the heading frame (about world z only)."""
    return rot_z(heading_angle(R))


def world_to_heading_transform(trans: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    """4x4 ``T_w2h`` ``(..., 4, 4)`` into the heading coordinate of root position ``trans`` and ``R``."""
    check_shape(trans, (3,), "root translation")
    H = heading_rotation(R)
    origin = torch.cat([trans[..., :2], torch.zeros_like(trans[..., 2:])], dim=-1)
    Ht = H.transpose(-1, -2)
    return make_transform(Ht, -(Ht @ origin.unsqueeze(-1)).squeeze(-1))


def global_to_ego(trans: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    """Global trajectory -> egocentric ``psi`` ``(..., T, 10)``.

    Args:
        trans: root translation ``(..., T, 3)`` in the world frame.
        R: root orientation ``(..., T, 3, 3)`` (body to world).
    """
    check_shape(trans, (3,), "root translation")
    check_shape(R, (3, 3), "root orientation")
    if trans.shape[:-1] != R.shape[:-2] or trans.dim() < 2:
        raise ValueError(
            f"trans (..., T, 3) and R (..., T, 3, 3) must agree, got {tuple(trans.shape)} and {tuple(R.shape)}"
        )
    phi = heading_angle(R)  # (..., T)
    phi_prev = torch.cat([torch.zeros_like(phi[..., :1]), phi[..., :-1]], dim=-1)
    xy = trans[..., :2]
    xy_prev = torch.cat([torch.zeros_like(xy[..., :1, :]), xy[..., :-1, :]], dim=-2)
    d = xy - xy_prev
    c, s = torch.cos(phi_prev), torch.sin(phi_prev)
    # rot_z(phi_prev)^T @ d
    dx = c * d[..., 0] + s * d[..., 1]
    dy = -s * d[..., 0] + c * d[..., 1]
    dphi = wrap_angle(phi - phi_prev)
    eta = matrix_to_rot6d(rot_z(phi).transpose(-1, -2) @ R)
    return torch.cat([dx[..., None], dy[..., None], trans[..., 2:3], dphi[..., None], eta], dim=-1)


def ego_to_global(psi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Egocentric ``psi`` ``(..., T, 10)`` -> (root translation ``(..., T, 3)``, orientation ``(..., T, 3, 3)``).

    Vectorised over time (cumulative sums), differentiable.
    """
    check_shape(psi, (PSI_DIM,), "egocentric trajectory")
    if psi.dim() < 2:
        raise ValueError(f"egocentric trajectory: expected (..., T, 10), got {tuple(psi.shape)}")
    phi = torch.cumsum(psi[..., 3], dim=-1)
    phi_prev = torch.cat([torch.zeros_like(phi[..., :1]), phi[..., :-1]], dim=-1)
    c, s = torch.cos(phi_prev), torch.sin(phi_prev)
    dx, dy = psi[..., 0], psi[..., 1]
    wx = c * dx - s * dy
    wy = s * dx + c * dy
    xy = torch.cumsum(torch.stack([wx, wy], dim=-1), dim=-2)
    trans = torch.cat([xy, psi[..., 2:3]], dim=-1)
    R = rot_z(phi) @ rot6d_to_matrix(psi[..., 4:10])
    return trans, R
