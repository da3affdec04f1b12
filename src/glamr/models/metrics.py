"""What training / validation log: PA-MPJPE (the one of :mod:`glamr.eval.metrics`, mm), root-trajectory
errors, path length and net turn of a trajectory, and a weighted mean.

Positions are metres in; PA-MPJPE comes out in millimetres, root errors in metres / degrees.
"""
from __future__ import annotations

import math

import torch
from torchmetrics import Metric

from ..eval.metrics import pa_mpjpe
from ..geometry import heading_angle, wrap_angle

__all__ = ["pa_mpjpe", "root_errors", "path_stats", "TURN_THRESHOLD_DEG", "WeightedMean"]

#: a window whose true net turn exceeds this (degrees, either way) is a turning window
TURN_THRESHOLD_DEG = 30.0


def root_errors(pred_trans: torch.Tensor, pred_R: torch.Tensor, gt_trans: torch.Tensor, gt_R: torch.Tensor,
                mask: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """Root-trajectory errors per sequence ``(...)`` of trajectories already aligned at frame 0.

    ``*_trans (..., T, 3)``, ``*_R (..., T, 3, 3)``, ``mask (..., T)`` True = real frame.
    Returns mean / final root position error (m), heading error (deg), root height error (m).
    """
    if mask is None:
        mask = torch.ones(gt_trans.shape[:-1], dtype=torch.bool, device=gt_trans.device)
    w = mask.to(gt_trans.dtype)
    n = w.sum(-1).clamp(min=1)
    pos = (pred_trans - gt_trans).norm(dim=-1)
    last = (mask.long().sum(-1, keepdim=True) - 1).clamp(min=0)
    dphi = wrap_angle(heading_angle(pred_R) - heading_angle(gt_R)).abs() * (180.0 / math.pi)
    dz = (pred_trans[..., 2] - gt_trans[..., 2]).abs()
    return {
        "pos": (pos * w).sum(-1) / n,
        "final_pos": pos.gather(-1, last).squeeze(-1),
        "heading_deg": (dphi * w).sum(-1) / n,
        "height": (dz * w).sum(-1) / n,
    }


def path_stats(trans: torch.Tensor, R: torch.Tensor, mask: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """Path length and net turn per sequence ``(...)`` of a trajectory ``trans (..., T, 3)``, ``R (..., T, 3, 3)``.

    ``length``: planar distance travelled (m, the sum of the frame-to-frame xy steps between real frames);
    ``turn_deg``: the net heading change (degrees, + = to the left / counter-clockwise seen from above), the
    sum of the frame-to-frame heading changes each wrapped to (-180, 180], so a turn of more than half a
    circle counts in full. ``mask (..., T)`` True = real frame (steps touching a padded frame count 0).
    """
    step_ok = torch.ones(trans.shape[:-2] + (trans.shape[-2] - 1,), dtype=trans.dtype, device=trans.device)
    if mask is not None:
        step_ok = (mask[..., 1:] & mask[..., :-1]).to(trans.dtype)
    step = (trans[..., 1:, :2] - trans[..., :-1, :2]).norm(dim=-1)
    h = heading_angle(R)
    dh = wrap_angle(h[..., 1:] - h[..., :-1])
    return {"length": (step * step_ok).sum(-1), "turn_deg": (dh * step_ok).sum(-1) * (180.0 / math.pi)}


class WeightedMean(Metric):
    """Mean of values with weights (e.g. per-frame errors weighted by the occluded-frame mask)."""

    full_state_update = False

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.add_state("total", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("weight", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, value: torch.Tensor, weight: torch.Tensor | None = None) -> None:
        value = value.detach().double()
        weight = torch.ones_like(value) if weight is None else weight.detach().to(value.dtype)
        self.total += (value * weight).sum()
        self.weight += weight.sum()

    def compute(self) -> torch.Tensor:
        return (self.total / self.weight.clamp(min=1e-12)).float()
