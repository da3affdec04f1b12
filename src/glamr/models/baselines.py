"""Non-learned baselines the models are compared against, on the same frames / windows.

Infilling (body pose, axis-angle ``(B, T, 23, 3)`` with ``vis (B, T)`` True = visible):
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

from ..geometry import aa_to_quat, heading_vector, quat_to_aa

__all__ = ["nearest_visible", "slerp_infill", "hold_infill", "quat_slerp", "standing_still", "walk_straight"]


def nearest_visible(vis: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Index of the nearest visible frame at or before / at or after each frame ``(B, T)`` (-1 / T if none)."""
    T = vis.shape[-1]
    idx = torch.arange(T, device=vis.device).expand_as(vis)
    prev = torch.where(vis, idx, torch.full_like(idx, -1)).cummax(-1).values
    nxt = torch.where(vis, idx, torch.full_like(idx, T)).flip(-1).cummin(-1).values.flip(-1)
    return prev, nxt


def quat_slerp(q0: torch.Tensor, q1: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """Shortest-arc slerp of unit quaternions ``(..., 4)`` with weights ``w (...)`` in [0, 1]."""
    dot = (q0 * q1).sum(-1, keepdim=True)
    q1 = torch.where(dot < 0, -q1, q1)
    dot = dot.abs().clamp(max=1.0)
    theta = torch.acos(dot)
    sin = torch.sin(theta)
    w = w[..., None]
    small = sin < 1e-6
    a = torch.where(small, 1.0 - w, torch.sin((1.0 - w) * theta) / sin.clamp(min=1e-6))
    b = torch.where(small, w, torch.sin(w * theta) / sin.clamp(min=1e-6))
    q = a * q0 + b * q1
    return q / q.norm(dim=-1, keepdim=True).clamp(min=1e-12)


def _gather_time(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """``x (B, T, ...)`` gathered at ``idx (B, T)`` along time."""
    shape = idx.shape + (1,) * (x.dim() - 2)
    return x.gather(1, idx.reshape(shape).expand(*idx.shape, *x.shape[2:]))


def slerp_infill(body_pose: torch.Tensor, vis: torch.Tensor) -> torch.Tensor:
    """Slerp baseline; visible frames are returned unchanged."""
    T = vis.shape[-1]
    prev, nxt = nearest_visible(vis)
    has_prev, has_next = prev >= 0, nxt < T
    p = torch.where(has_prev, prev, nxt.clamp(max=T - 1))
    n = torch.where(has_next, nxt, p)
    p = p.clamp(min=0)
    t = torch.arange(T, device=vis.device).expand_as(vis)
    w = torch.where(n > p, (t - p).to(body_pose.dtype) / (n - p).clamp(min=1).to(body_pose.dtype),
                    torch.zeros_like(t, dtype=body_pose.dtype))
    q = aa_to_quat(body_pose)
    out = quat_to_aa(quat_slerp(_gather_time(q, p), _gather_time(q, n), w[..., None].expand(q.shape[:-1])))
    none = ~(has_prev | has_next)
    out = torch.where(none[..., None, None], torch.zeros_like(out), out)
    return torch.where(vis[..., None, None], body_pose, out)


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
