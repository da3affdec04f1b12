"""Schemas of the ``optim`` group (global-optimization stages) and the ``method`` group (baselines)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import List, Optional

from . import store


@dataclass
class LossWeights:
    """(lambda_2D, lambda_traj, lambda_reg, lambda_cam, lambda_pen) and lambda_vo; 0 switches a term off.

    ``vo`` (not in the paper) ties the cameras' frame-to-frame motion to a measured one where the scene
    record carries it (``cam_rel``, e.g. from the video's static ground); without one it does nothing."""

    l2d: float = 1.0
    traj: float = 1e5
    reg: float = 100.0
    cam: float = 1e4
    pen: float = 1e5
    vo: float = 0.0


@dataclass
class StageConfig:
    name: str = "main"
    vars: List[str] = field(default_factory=lambda: ["traj", "camera"])
    # the variables of this stage when no two people are visible in the same frame (null: ``vars``)
    solo_vars: Optional[List[str]] = None
    lr: float = 1e-3
    iters: int = 500
    weights: LossWeights = field(default_factory=LossWeights)


@dataclass
class OptimConfig:
    name: str = "default"
    # w_psi for (dx, dy, z, dphi, eta)
    psi_weights: List[float] = field(default_factory=lambda: [3.0, 10.0, 10000.0, 5.0, 10000.0])
    # Adam step scale of the trajectory offsets per component, relative to the stage lr
    psi_step_scale: List[float] = field(default_factory=lambda: [0.05, 0.05, 1.0, 0.02, 1.0])
    # the same for each track's first-frame (dx, dy, dphi): the person's placement (position, heading) in the
    # world, which nothing sums, so it moves like a position
    place_step_scale: float = 1.0
    robust_sigma: float = 100.0  # pixels, Geman-McClure scale of the reprojection term
    cam_smooth_order: int = 1  # 1: penalise camera velocity, 2: acceleration
    traj_rot_weight: float = 1.0  # rotation vs translation inside L_traj
    traj_depth_weight: float = 1.0  # the depth (optical-axis) part of L_traj's translation error
    traj_relative: bool = False  # L_traj's translation error relative to the estimated depth
    camera_gaps: str = "interpolate"  # starting cameras where nobody is visible: interpolate | copy
    pose_smooth_sigma: float = 1.0  # frames; temporal smoothing of the estimated body pose (0: off)
    root_smooth_sigma: float = 2.0  # frames; the same for the estimated camera-frame root orientation
    observed_root_fade: Optional[float] = 15.0  # visible frames' world root from camera and R~ (None: off)
    observed_root_sigma: float = 0.0  # frames; smoothing of that correction
    observed_root_gaps: str = "fade"  # between two visible frames: fade | interpolate the two corrections
    stages: List[StageConfig] = field(default_factory=list)


@dataclass
class MethodConfig:
    infill: str = "model"  # model | slerp
    trajectory: str = "predictor"  # predictor | camera
    camera: str = "eq1"  # eq1 | static
    optimize: bool = True


def register() -> None:
    store("optim", "optim_schema", OptimConfig)
    store("method", "method_schema", MethodConfig)
