"""Rigid 4x4 transforms and the projection Omega onto the nearest rigid transform.

A transform ``T_a2b`` ``(..., 4, 4)`` maps homogeneous column points of frame ``a`` into frame ``b``:
``x_b = R @ x_a + t`` with ``R = T[..., :3, :3]`` and ``t = T[..., :3, 3]``.
"""
from __future__ import annotations

import roma
import torch

from .rotation import check_shape

__all__ = [
    "make_transform",
    "split_transform",
    "compose",
    "invert",
    "apply",
    "omega",
]


def make_transform(R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Build ``(..., 4, 4)`` from rotation ``(..., 3, 3)`` and translation ``(..., 3)`` (broadcast)."""
    check_shape(R, (3, 3), "rotation")
    check_shape(t, (3,), "translation")
    shape = torch.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    R = R.expand(*shape, 3, 3)
    t = t.expand(*shape, 3)
    top = torch.cat([R, t.unsqueeze(-1)], dim=-1)
    bottom = torch.zeros(*shape, 1, 4, dtype=R.dtype, device=R.device)
    bottom[..., 0, 3] = 1.0
    return torch.cat([top, bottom], dim=-2)


def split_transform(T: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(..., 4, 4)`` -> rotation ``(..., 3, 3)`` and translation ``(..., 3)``."""
    check_shape(T, (4, 4), "transform")
    return T[..., :3, :3], T[..., :3, 3]


def compose(T_b2c: torch.Tensor, T_a2b: torch.Tensor) -> torch.Tensor:
    """``T_a2c = T_b2c @ T_a2b`` for rigid transforms (broadcast over leading dims)."""
    R1, t1 = split_transform(T_b2c)
    R2, t2 = split_transform(T_a2b)
    return make_transform(R1 @ R2, (R1 @ t2.unsqueeze(-1)).squeeze(-1) + t1)


def invert(T: torch.Tensor) -> torch.Tensor:
    """Inverse of a rigid transform ``(..., 4, 4)`` (uses R^T, no general matrix inverse)."""
    R, t = split_transform(T)
    Rt = R.transpose(-1, -2)
    return make_transform(Rt, -(Rt @ t.unsqueeze(-1)).squeeze(-1))


def apply(T: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """Apply ``T`` ``(..., 4, 4)`` to points ``x`` ``(..., N, 3)`` -> ``(..., N, 3)``."""
    check_shape(x, (3,), "points")
    R, t = split_transform(T)
    return x @ R.transpose(-1, -2) + t.unsqueeze(-2)


def omega(M: torch.Tensor) -> torch.Tensor:
    """Project a ``(..., 4, 4)`` or ``(..., 3, 3)`` matrix onto the nearest rigid transform / rotation.

    The rotation block is replaced by its nearest rotation in the Frobenius sense (SVD with the
    determinant sign fixed); the translation column is kept and the bottom row set to ``[0, 0, 0, 1]``.
    """
    if M.dim() >= 2 and M.shape[-2:] == (3, 3):
        return roma.special_procrustes(M)
    check_shape(M, (4, 4), "matrix")
    return make_transform(roma.special_procrustes(M[..., :3, :3]), M[..., :3, 3])
