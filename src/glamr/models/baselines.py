"""Non-learned baselines the models are compared against, on the same frames / windows.

Infilling (body pose, axis-angle ``(B, T, 23, 3)`` with ``vis (B, T)`` True = visible; the masked-signal
helpers are :mod:`glamr.geometry.temporal`):
- :func:`slerp_infill`: per-joint slerp between the nearest visible frames before and after
  (copy the nearest visible frame at the sequence ends; identity pose when nothing is visible).
- :func:`hold_infill`: hold the last visible pose (the next visible one before the first visible frame).

Trajectory (root ``trans (B, T, 3)`` and orientation ``R (B, T, 3, 3)``, aligned at frame 0):
- :func:`standing_still`: stay at frame 0's position, height and orientation.
- :func:`walk_straight`: frame 0's height and orientation, moving along frame 0's heading at the GT
  window's mean planar speed.
"""
from __future__ import annotations

import torch

from ..geometry import heading_vector, nearest_visible, slerp_fill

__all__ = ["slerp_infill", "hold_infill", "standing_still", "walk_straight"]


def slerp_infill(body_pose: torch.Tensor, vis: torch.Tensor) -> torch.Tensor:
    """Slerp baseline (:func:`glamr.geometry.slerp_fill`); visible frames are returned unchanged."""
    return slerp_fill(body_pose, vis)


def _gather_time(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """``x (B, T, ...)`` gathered at ``idx (B, T)`` along time."""
    shape = idx.shape + (1,) * (x.dim() - 2)
    return x.gather(1, idx.reshape(shape).expand(*idx.shape, *x.shape[2:]))


def hold_infill(body_pose: torch.Tensor, vis: torch.Tensor) -> torch.Tensor:
    """Hold-the-last-visible-pose baseline; visible frames are returned unchanged."""
    T = vis.shape[-1]
    prev, nxt = nearest_visible(vis)
    src = torch.where(prev >= 0, prev, nxt.clamp(max=T - 1))
    out = _gather_time(body_pose, src)
    none = ~vis.any(-1, keepdim=True).expand_as(vis)
    out = torch.where(none[..., None, None], torch.zeros_like(out), out)
    return torch.where(vis[..., None, None], body_pose, out)


def standing_still(trans: torch.Tensor, R: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Stay at frame 0: ``(trans (B, T, 3), R (B, T, 3, 3))``."""
    return trans[:, :1].expand_as(trans).clone(), R[:, :1].expand_as(R).clone()


def walk_straight(trans: torch.Tensor, R: torch.Tensor, mask: torch.Tensor | None = None
                  ) -> tuple[torch.Tensor, torch.Tensor]:
    """Walk along frame 0's heading at the GT mean planar speed (per frame), height and R of frame 0."""
    step = (trans[:, 1:, :2] - trans[:, :-1, :2]).norm(dim=-1)  # (B, T-1)
    if mask is not None:
        m = (mask[:, 1:] & mask[:, :-1]).to(step.dtype)
        speed = (step * m).sum(-1) / m.sum(-1).clamp(min=1)
    else:
        speed = step.mean(-1)
    h = heading_vector(R[:, 0])  # (B, 3)
    t = torch.arange(trans.shape[1], device=trans.device, dtype=trans.dtype)
    out = trans[:, :1].expand_as(trans).clone()
    out[..., :2] = out[..., :2] + (speed[:, None] * t)[..., None] * h[:, None, :2]
    return out, R[:, :1].expand_as(R).clone()
