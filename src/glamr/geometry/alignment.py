"""Point-set alignment (Kabsch / Umeyama through roma), for evaluation and the video stages.

``similarity_transform(x, y)`` returns ``(R, t, s)`` minimising ``sum_i w_i ||s R x_i + t - y_i||^2``;
``x, y`` are ``(..., N, 3)``, ``R`` ``(..., 3, 3)``, ``t`` ``(..., 3)``, ``s`` ``(...)``. Degenerate sets (all
points equal) give ``s = 1`` and the identity-free rotation roma returns, never NaN.
"""
from __future__ import annotations

import roma
import torch

__all__ = ["similarity_transform", "apply_similarity", "align", "procrustes_align", "rigid_align"]


def similarity_transform(
    x: torch.Tensor, y: torch.Tensor, weights: torch.Tensor | None = None, scale: bool = True
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Best ``(R, t, s)`` mapping ``x`` onto ``y`` (``scale=False``: rigid, ``s = 1``)."""
    if x.shape != y.shape or x.shape[-1] != 3 or x.dim() < 2:
        raise ValueError(f"x and y must both be (..., N, 3), got {tuple(x.shape)} and {tuple(y.shape)}")
    x64, y64 = x.double(), y.double()
    w = None if weights is None else weights.double()
    if scale:
        R, t, s = roma.rigid_points_registration(x64, y64, weights=w, compute_scaling=True)
    else:
        R, t = roma.rigid_points_registration(x64, y64, weights=w)
        s = torch.ones(x.shape[:-2], dtype=torch.float64, device=x.device)
    bad = ~torch.isfinite(s) | ~torch.isfinite(R).flatten(-2).all(-1)
    if bad.any():
        eye = torch.eye(3, dtype=R.dtype, device=R.device).expand_as(R)
        R = torch.where(bad[..., None, None] | ~torch.isfinite(R), eye, R)
        s = torch.where(bad, torch.ones_like(s), s)
        wx = torch.ones_like(x64[..., 0]) if w is None else w
        wx = wx / wx.sum(-1, keepdim=True).clamp(min=1e-12)
        mx = (wx[..., None] * x64).sum(-2)
        my = (wx[..., None] * y64).sum(-2)
        t_fix = my - s[..., None] * (R @ mx[..., None]).squeeze(-1)
        t = torch.where(bad[..., None], t_fix, t)
    return R.to(x.dtype), t.to(x.dtype), s.to(x.dtype)


def apply_similarity(x: torch.Tensor, R: torch.Tensor, t: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    """``s R x + t`` for points ``(..., N, 3)``."""
    return s[..., None, None] * (x @ R.transpose(-1, -2)) + t[..., None, :]


def align(x: torch.Tensor, y: torch.Tensor, weights: torch.Tensor | None = None, scale: bool = True) -> torch.Tensor:
    """``x`` ``(..., N, 3)`` aligned onto ``y`` by the best similarity (or rigid) transform."""
    R, t, s = similarity_transform(x, y, weights, scale)
    return apply_similarity(x, R, t, s)


def procrustes_align(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """Per-frame similarity Procrustes of joints ``(..., J, 3)`` (every leading index aligned alone)."""
    return align(pred, gt, scale=True)


def rigid_align(pred: torch.Tensor, gt: torch.Tensor, weights: torch.Tensor | None = None) -> torch.Tensor:
    """Rigid (no scale) alignment of ``(..., N, 3)``."""
    return align(pred, gt, weights, scale=False)
