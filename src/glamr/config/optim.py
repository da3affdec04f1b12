"""Schemas of the ``optim`` group (global-optimization stages) and the ``method`` group (baselines).

These dataclasses are what :mod:`glamr.optim` takes (``optimize_scene(scene, networks, method, optim)``);
their defaults are the defaults of ``optim=default`` and ``method=glamr``. :func:`optim_config` and
:func:`method_config` build them once from a composed config and reject bad values with one line naming
the key.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional

from . import store


@dataclass
class LossWeights:
    """Weights of the loss terms; 0 switches a term off. The fields are the terms (``glamr.optim.fitter.TERMS``).

    l2d: 2D reprojection; traj: camera-frame root vs the estimator's; reg: trajectory vs the predictor's
    (w_psi inside); cam: camera smoothness; pen: body interpenetration; vo (not in the paper): the cameras'
    frame-to-frame motion vs a measured one, where the scene record carries it (``cam_rel``), else nothing;
    vo_chain: the cameras' relative pose over the windows ``OptimConfig.vo_windows`` vs the product of the
    measured steps over the same window (so that slow rotation cannot accumulate step by step).
    """

    l2d: float = 1.0
    traj: float = 5.0
    reg: float = 1.0
    cam: float = 200.0
    pen: float = 1e3
    vo: float = 1e5
    vo_chain: float = 1e5


@dataclass
class StageConfig:
    """One optimization stage (its name is its key in ``OptimConfig.stages``)."""

    # the variables moved: traj (every person's egocentric trajectory offsets), camera (per-frame cameras),
    # common (the scene's common motion: per frame one yaw and ground-plane shift of every person and the camera)
    vars: List[str] = field(default_factory=lambda: ["traj", "camera"])
    # the variables when no two people are visible in the same frame and no camera motion is measured
    # (null: ``vars``): there every data term is unchanged by moving a trajectory and the cameras together
    solo_vars: Optional[List[str]] = None
    lr: float = 1e-3  # Adam learning rate
    iters: int = 500  # Adam steps (0: the stage is skipped)
    weights: LossWeights = field(default_factory=LossWeights)


def _default_stages() -> Dict[str, StageConfig]:
    # a short first stage at a higher rate moving only the cameras where nobody is seen together, then the
    # paper's 500 iterations at lr 1e-3, then the scene's common motion alone: no data term sees it (moving
    # everybody and the camera together changes no reprojection, camera-frame root or penetration), so it is
    # set by L_reg alone, i.e. the common motion is the predictor's (L_cam would pull it towards a still camera;
    # L_vo, where the camera's motion is measured, does see it)
    common = StageConfig(vars=["common"], lr=1e-3, iters=300,
                         weights=LossWeights(l2d=0.0, traj=0.0, reg=1.0, cam=0.0, pen=0.0, vo=1e5))
    return {"warmup": StageConfig(solo_vars=["camera"], lr=1e-2, iters=200), "main": StageConfig(), "common": common}


@dataclass
class OptimConfig:
    name: str = "default"
    # w_psi of L_reg for (dx, dy, z, dphi, eta); eta's weight applies to each of its 6 numbers
    psi_weights: List[float] = field(default_factory=lambda: [3.0, 10.0, 10000.0, 5.0, 10000.0])
    # L_reg's step weights (dx, dy) on a frame times 1 + reg_still_gain * exp(-|predicted step| / reg_still_step),
    # the step in m per frame: a person the predictor reads as standing keeps still unless the data insist
    # (0: the paper's L_reg)
    reg_still_gain: float = 0.0
    reg_still_step: float = 0.01
    # L_reg's step weights (dx, dy, dphi) on frames where the person is not seen, times this: there the predictor
    # reads infilled motion and its steps are far less sure than where the camera sees the body, so a correction
    # that the people seen together need goes into their unseen stretches rather than into the paths the camera
    # sees (1: the paper's L_reg, every frame alike)
    reg_unseen_weight: float = 0.2
    # Adam step scale of the trajectory offsets (dx, dy, z, dphi, eta), relative to the stage lr: dx, dy, dphi
    # are summed over time, so their steps are scaled down
    psi_step_scale: List[float] = field(default_factory=lambda: [0.05, 0.05, 1.0, 0.02, 1.0])
    # the same for each track's first-frame (dx, dy, dphi): the person's position and heading in the world,
    # which nothing sums, so it moves like a position
    place_step_scale: float = 1.0
    robust_sigma: float = 100.0  # pixels, Geman-McClure scale of the reprojection term
    traj_rot_weight: float = 1.0  # rotation vs translation inside L_traj
    traj_depth_weight: float = 1.0  # the depth (optical-axis) part of L_traj's translation error
    # starting cameras where nobody is visible: interpolate (the first-order smoothness minimiser) | copy the
    # last one (the Eq. 1 rule, always used without optimization)
    camera_gaps: str = "interpolate"
    # the start of an optimizing method where no camera motion is measured and people are seen together:
    # drift (every predicted path turned and shifted by a slowly changing correction so that people seen
    # together stand where the camera sees them relative to each other, the camera's own yaw and position left
    # free; those paths are the prior and the start, the cameras their consensus) | consensus (one smooth camera
    # that every person's implied camera agrees with up to that person's slowly drifting placement error, and
    # the trajectories start where those cameras see the people) | eq1 (Eq. 1's per-frame average; the
    # trajectories start at the predictor's)
    camera_init: str = "drift"
    # frames; Gaussian smoothing of the estimated body pose over visible frames before infilling and
    # trajectory prediction (0: off)
    pose_smooth_sigma: float = 1.0
    root_smooth_sigma: float = 2.0  # frames; the same for the estimated camera-frame root orientation R~
    # after the optimization, visible frames take their world root orientation from the optimized camera and
    # R~; the correction fades over this many frames into the gaps (null: off, the fit's own orientation)
    observed_root_fade: Optional[float] = None
    observed_root_sigma: float = 0.0  # frames; Gaussian smoothing of that correction (0: off)
    # frames; where the fit starts on the observations (measured camera motion, or a static camera), local-linear
    # Gaussian smoothing of the observed root positions over each track's visible frames (a steady walk is kept
    # as it is, the per-frame depth error is not; 0: off)
    observed_smooth_sigma: float = 20.0
    # seconds; > 0: on frames where a person is not seen, the predicted steps (psi's dx, dy) are replaced by the
    # mean step over this many seconds of visible frames before and after the gap, blended linearly across it
    # (one side: held); the predictor reads infilled poses, which walk less than the person did. 0: off
    occluded_step_context: float = 0.0
    # an optimizing method's prior: the net turn of each stretch where a person is not seen, between two
    # sightings, is the heading change the starting cameras see at its ends plus the whole turns that bring it
    # nearest to this fraction of the predicted turn there (0: the short way round; 1: the predictor's winding)
    unseen_turn_trust: float = 0.3
    # frames; the spans of term vo_chain (each the cameras' pose change over that many frames vs the measured
    # steps chained); a span as long as the clip or longer is scored once over the whole clip
    vo_windows: List[int] = field(default_factory=lambda: [4, 16, 64, 256, 1024])
    # the camera over the clip: auto (static where the measured camera motion, cam_rel, stays below both
    # thresholds below; moving otherwise and where nothing is measured) | static (one camera pose for every
    # frame) | moving (a camera per frame)
    camera_motion: str = "auto"
    static_max_deg: float = 2.0  # auto: largest measured rotation from the first frame (degrees) still static
    static_max_m: float = 0.15  # auto: largest measured camera displacement from the first frame (m) still static
    # stages by name, run in this order; a variant config overrides only the keys it changes
    stages: Dict[str, StageConfig] = field(default_factory=_default_stages)


@dataclass
class MethodConfig:
    infill: str = "model"  # model (the motion infiller) | slerp (between visible frames)
    trajectory: str = "predictor"  # predictor | camera (the static-camera trajectory)
    camera: str = "eq1"  # eq1 (Eq. 1 from the people) | static (one level camera)
    optimize: bool = True  # run the staged global optimization


_CHOICES = {"infill": ("model", "slerp"), "trajectory": ("predictor", "camera"), "camera": ("eq1", "static")}
_VARS = ("traj", "camera", "common")
CAMERA_INIT = ("drift", "consensus", "eq1")
CAMERA_MOTION = ("auto", "static", "moving")


def _as_object(cfg: Any, cls: type) -> Any:
    if isinstance(cfg, cls):
        return dataclasses.replace(cfg)
    from omegaconf import DictConfig, OmegaConf

    node = cfg if isinstance(cfg, DictConfig) else OmegaConf.create(cfg)
    merged = OmegaConf.merge(OmegaConf.structured(cls), node)
    return OmegaConf.to_object(merged)


def method_config(cfg: Any, name: str = "method") -> MethodConfig:
    """The :class:`MethodConfig` of a ``method`` node; ``ValueError`` names a bad value (``methods.<name>.<key>``)."""
    m = _as_object(cfg, MethodConfig)
    for key, allowed in _CHOICES.items():
        if getattr(m, key) not in allowed:
            raise ValueError(f"methods.{name}.{key}={getattr(m, key)!r}: choose one of {list(allowed)}")
    return m


def optim_config(cfg: Any) -> OptimConfig:
    """The :class:`OptimConfig` of an ``optim`` node; ``ValueError`` names a bad key in one line."""
    o = _as_object(cfg, OptimConfig)
    if len(o.psi_weights) != 5 or len(o.psi_step_scale) != 5:
        raise ValueError("optim.psi_weights and optim.psi_step_scale: 5 numbers each, for (dx, dy, z, dphi, eta)")
    for key in ("pose_smooth_sigma", "root_smooth_sigma", "observed_root_sigma", "observed_smooth_sigma"):
        if getattr(o, key) < 0:
            raise ValueError(f"optim.{key}={getattr(o, key)}: a smoothing width in frames must be >= 0 (0: off)")
    if o.observed_root_fade is not None and o.observed_root_fade <= 0:
        raise ValueError(f"optim.observed_root_fade={o.observed_root_fade}: must be > 0 frames, or null (off)")
    if o.reg_unseen_weight < 0:
        raise ValueError(f"optim.reg_unseen_weight={o.reg_unseen_weight}: a weight must be >= 0 (1: the paper's L_reg)")
    if not 0 <= o.unseen_turn_trust <= 1:
        raise ValueError(f"optim.unseen_turn_trust={o.unseen_turn_trust}: a fraction in [0, 1] (1: the predictor's winding)")
    if o.occluded_step_context < 0:
        raise ValueError(f"optim.occluded_step_context={o.occluded_step_context}: seconds >= 0 (0: off)")
    if o.camera_gaps not in ("interpolate", "copy"):
        raise ValueError(f"optim.camera_gaps={o.camera_gaps!r}: choose one of ['interpolate', 'copy']")
    if o.camera_init not in CAMERA_INIT:
        raise ValueError(f"optim.camera_init={o.camera_init!r}: choose one of {list(CAMERA_INIT)}")
    if o.camera_motion not in CAMERA_MOTION:
        raise ValueError(f"optim.camera_motion={o.camera_motion!r}: choose one of {list(CAMERA_MOTION)}")
    if not o.vo_windows or any(int(k) < 1 for k in o.vo_windows):
        raise ValueError(f"optim.vo_windows={list(o.vo_windows)}: one or more spans, each >= 1 frame")
    for key in ("static_max_deg", "static_max_m"):
        if getattr(o, key) < 0:
            raise ValueError(f"optim.{key}={getattr(o, key)}: a threshold must be >= 0")
    for name, st in o.stages.items():
        if st.iters < 0:
            raise ValueError(f"optim.stages.{name}.iters={st.iters}: must be >= 0 (0 skips the stage)")
        for key, names in (("vars", st.vars), ("solo_vars", st.solo_vars or ())):
            bad = sorted(set(names) - set(_VARS))
            if bad:
                raise ValueError(f"optim.stages.{name}.{key}: unknown {bad}; valid: {list(_VARS)}")
    return o


def register() -> None:
    store("optim", "optim_schema", OptimConfig)
    store("method", "method_schema", MethodConfig)
