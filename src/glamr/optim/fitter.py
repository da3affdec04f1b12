"""The global optimization: per-person egocentric trajectories and per-frame cameras, in named stages.

Body pose and shape stay fixed, so each person's root-relative joints are computed once; an iteration only
accumulates the egocentric trajectories (cumulative sums), applies the rigid root transform and the camera
to those joints, and evaluates the loss terms — vectorised over people and frames, no loop over frames.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping

import torch

from ..geometry import ego_to_global, invert, make_transform, matrix_to_rot6d, rot6d_to_matrix
from .losses import (
    PSI_WEIGHTS_PAPER,
    camera_frame_loss,
    camera_motion_loss,
    camera_smoothness,
    penetration_loss,
    reprojection_loss,
    trajectory_regularizer,
)

log = logging.getLogger(__name__)

__all__ = ["FitInputs", "Stage", "FitResult", "GlobalFitter", "LOSS_TERMS", "SPHERE_RADII"]

LOSS_TERMS = ("l2d", "traj", "reg", "cam", "pen", "vo")

#: step scale of the trajectory offsets (dx, dy, z, dphi, eta) relative to the stage's learning rate
PSI_STEP_SCALE = (0.05, 0.05, 1.0, 0.02, 1.0)

#: body-volume sphere radius (m) per SMPL joint; bone midpoints take the mean of their two ends
SPHERE_RADII = (0.12, 0.09, 0.09, 0.12, 0.06, 0.06, 0.13, 0.05, 0.05, 0.13, 0.05, 0.05,
                0.06, 0.07, 0.07, 0.10, 0.06, 0.06, 0.05, 0.05, 0.04, 0.04, 0.04, 0.04)


@dataclass
class FitInputs:
    """Everything the optimization reads, padded to P people x F frames.

    K ``(3, 3)``; exists/vis ``(P, F)`` bool (the person's track span / visible frames); psi_hat
    ``(P, F, 10)`` predicted egocentric trajectories already placed in one world; body_joints ``(P, F, 24, 3)``
    root-relative joints of the (infilled) body pose with identity root orientation; j0 ``(P, 3)`` rest
    pelvis (pelvis = trans + j0); kp2d ``(P, F, 24, 3)``; est_c_pelvis ``(P, F, 3)`` and est_c_R
    ``(P, F, 3, 3)`` stage-2 camera-frame root; T_c2w_init ``(F, 4, 4)``; optional measured camera motion
    cam_rel ``(F-1, 4, 4)`` (``T_{c_{t+1} <- c_t}``) with its weights cam_rel_w ``(F-1,)`` (term ``vo``).
    """

    K: torch.Tensor
    exists: torch.Tensor
    vis: torch.Tensor
    psi_hat: torch.Tensor
    body_joints: torch.Tensor
    j0: torch.Tensor
    kp2d: torch.Tensor
    est_c_pelvis: torch.Tensor
    est_c_R: torch.Tensor
    T_c2w_init: torch.Tensor
    cam_rel: torch.Tensor | None = None
    cam_rel_w: torch.Tensor | None = None
    #: where the trajectories start (None: psi_hat); L_reg still pulls them to psi_hat
    psi_init: torch.Tensor | None = None

    @property
    def num_people(self) -> int:
        return int(self.psi_hat.shape[0])

    @property
    def num_frames(self) -> int:
        return int(self.psi_hat.shape[1])

    @property
    def has_camera_motion(self) -> bool:
        return self.cam_rel is not None and self.cam_rel_w is not None and bool((self.cam_rel_w > 0).any())

    @property
    def shared_view(self) -> bool:
        """Whether moving a person's trajectory and the cameras together changes the loss: two or more
        people are visible in the same frame somewhere, or the camera's motion is measured (term ``vo``)."""
        return bool((self.vis.sum(0) >= 2).any()) or self.has_camera_motion


@dataclass
class Stage:
    name: str
    vars: tuple[str, ...] = ("traj", "camera")
    lr: float = 1e-3
    iters: int = 500
    weights: dict[str, float] = field(default_factory=lambda: dict(l2d=1.0, traj=1e5, reg=100.0, cam=1e4, pen=1e5))
    #: the variables when no two people are visible in the same frame -- one person, or people seen only at
    #: different times (None: ``vars``). Then every data term is invariant to moving a person's trajectory and
    #: the camera together, so a stage that moves both at a high rate shifts the trajectories off the
    #: predictor's for nothing but camera smoothness.
    solo_vars: tuple[str, ...] | None = None

    def variables(self, shared: bool) -> tuple[str, ...]:
        """The variables of this stage; ``shared``: two or more people are visible in some frame."""
        return self.vars if shared or self.solo_vars is None else self.solo_vars

    @classmethod
    def from_config(cls, c: Mapping[str, Any]) -> "Stage":
        w = dict(c.get("weights", {}))
        unknown = set(w) - set(LOSS_TERMS)
        if unknown:
            raise ValueError(f"optim stage {c.get('name')!r}: unknown loss weight(s) {sorted(unknown)}; "
                             f"valid: {list(LOSS_TERMS)}")
        solo = c.get("solo_vars")
        for key, names in (("vars", c.get("vars", ())), ("solo_vars", solo or ())):
            bad_vars = set(names) - {"traj", "camera"}
            if bad_vars:
                raise ValueError(f"optim stage {c.get('name')!r}: unknown {key} {sorted(bad_vars)}; "
                                 "valid: traj, camera")
        return cls(name=str(c.get("name", "stage")), vars=tuple(c.get("vars", ("traj", "camera"))),
                   lr=float(c.get("lr", 1e-3)), iters=int(c.get("iters", 500)),
                   weights={k: float(w.get(k, 0.0)) for k in LOSS_TERMS},
                   solo_vars=None if solo is None else tuple(solo))


@dataclass
class FitResult:
    trans: torch.Tensor  # (P, F, 3) SMPL translation in the world
    root_R: torch.Tensor  # (P, F, 3, 3)
    joints: torch.Tensor  # (P, F, 24, 3)
    psi: torch.Tensor  # (P, F, 10)
    T_w2c: torch.Tensor  # (F, 4, 4)
    losses: dict[str, dict[str, list[float]]]  # stage -> term -> curve
    stopped: dict[str, str]  # stage -> reason, for stages that ended early


class GlobalFitter:
    """Runs the configured stages with Adam and keeps the last finite state."""

    def __init__(
        self,
        inputs: FitInputs,
        psi_weights: Iterable[float] = PSI_WEIGHTS_PAPER,
        robust_sigma: float = 100.0,
        cam_smooth_order: int = 1,
        traj_rot_weight: float = 1.0,
        traj_depth_weight: float = 1.0,
        traj_relative: bool = False,
        psi_step_scale: Iterable[float] = PSI_STEP_SCALE,
        place_step_scale: float = 1.0,
        progress: bool = True,
    ) -> None:
        self.x = inputs
        self.psi_weights = tuple(float(w) for w in psi_weights)
        self.robust_sigma = float(robust_sigma)
        self.cam_smooth_order = int(cam_smooth_order)
        self.traj_rot_weight = float(traj_rot_weight)
        self.traj_depth_weight = float(traj_depth_weight)
        self.traj_relative = bool(traj_relative)
        self.progress = progress
        dtype = inputs.psi_hat.dtype
        # d_psi = theta * scale: Adam moves every theta by ~lr per step, and dx, dy, dphi are summed over
        # time, so their steps are scaled down to keep the accumulated trajectory change per step bounded.
        # A track's first (dx, dy, dphi) is not a step but where the person is and faces in the world (the
        # padding before it sums to the origin); scaled down like a velocity, a person could be moved as a
        # whole by only ~0.1 m in the default schedule, and the fit bent the trajectory instead.
        sc = tuple(float(v) for v in psi_step_scale)
        base = inputs.psi_hat.new_tensor([sc[0], sc[1], sc[2], sc[3]] + [sc[4]] * 6)
        self.psi_scale = base.expand_as(inputs.psi_hat).clone()
        # only a track's very first frame: after a hole in a track the next entry is again a step
        start = inputs.exists & (inputs.exists.cumsum(1) == 1)  # (P, F)
        for d in (0, 1, 3):
            self.psi_scale[..., d][start] = float(place_step_scale)
        if inputs.psi_init is None:
            self.d_psi = torch.zeros_like(inputs.psi_hat, requires_grad=True)
        else:
            d = (inputs.psi_init - inputs.psi_hat) * inputs.exists.to(dtype)[..., None]
            d[..., 3] = torch.atan2(torch.sin(d[..., 3]), torch.cos(d[..., 3]))
            self.d_psi = (d / self.psi_scale).detach().clone().requires_grad_(True)
        self.cam_r6 = matrix_to_rot6d(inputs.T_c2w_init[:, :3, :3]).clone().requires_grad_(True)
        self.cam_pos = inputs.T_c2w_init[:, :3, 3].clone().requires_grad_(True)
        radii = torch.tensor(SPHERE_RADII, dtype=dtype)
        from ..body.joints import SMPL_PARENTS

        self._bone_child = torch.tensor([j for j, p in enumerate(SMPL_PARENTS) if p >= 0])
        self._bone_parent = torch.tensor([p for p in SMPL_PARENTS if p >= 0])
        self.sphere_radii = torch.cat([radii, 0.5 * (radii[self._bone_child] + radii[self._bone_parent])])
        self._exists_f = inputs.exists.to(dtype)[..., None]

    # -- forward model ---------------------------------------------------------------------------------
    def psi(self) -> torch.Tensor:
        return self.x.psi_hat + self.d_psi * self.psi_scale * self._exists_f

    def T_c2w(self) -> torch.Tensor:
        return make_transform(rot6d_to_matrix(self.cam_r6), self.cam_pos)

    def world(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(psi, SMPL trans, root rotation, world joints) of the current state."""
        psi = self.psi()
        trans, R = ego_to_global(psi)
        pelvis = trans + self.x.j0[:, None, :]
        joints = torch.einsum("pfij,pfkj->pfki", R, self.x.body_joints) + pelvis[:, :, None, :]
        return psi, trans, R, joints

    def loss_terms(self, weights: Mapping[str, float]) -> dict[str, torch.Tensor]:
        psi, trans, R, joints = self.world()
        T_w2c = invert(self.T_c2w())
        x = self.x
        out: dict[str, torch.Tensor] = {}
        if weights.get("l2d", 0.0):
            out["l2d"] = reprojection_loss(joints, T_w2c, x.K, x.kp2d, x.vis, sigma=self.robust_sigma)
        if weights.get("traj", 0.0):
            out["traj"] = camera_frame_loss(joints[:, :, 0], R, T_w2c, x.est_c_pelvis, x.est_c_R, x.vis,
                                            rot_weight=self.traj_rot_weight, depth_weight=self.traj_depth_weight,
                                            relative=self.traj_relative)
        if weights.get("reg", 0.0):
            out["reg"] = trajectory_regularizer(psi, x.psi_hat, x.exists, self.psi_weights)
        if weights.get("cam", 0.0):
            out["cam"] = camera_smoothness(self.T_c2w(), order=self.cam_smooth_order)
        if weights.get("vo", 0.0) and x.has_camera_motion:
            out["vo"] = camera_motion_loss(self.T_c2w(), x.cam_rel, x.cam_rel_w)
        if weights.get("pen", 0.0) and x.num_people > 1:
            mids = 0.5 * (joints[:, :, self._bone_child] + joints[:, :, self._bone_parent])
            out["pen"] = penetration_loss(torch.cat([joints, mids], dim=2), x.exists, self.sphere_radii)
        return out

    # -- optimization ----------------------------------------------------------------------------------
    def _params(self, names: Iterable[str]) -> list[torch.Tensor]:
        table = {"traj": [self.d_psi], "camera": [self.cam_r6, self.cam_pos]}
        return [p for n in names for p in table[n]]

    def _snapshot(self) -> list[torch.Tensor]:
        return [p.detach().clone() for p in (self.d_psi, self.cam_r6, self.cam_pos)]

    def _restore(self, snap: list[torch.Tensor]) -> None:
        with torch.no_grad():
            for p, s in zip((self.d_psi, self.cam_r6, self.cam_pos), snap):
                p.copy_(s)

    def run_stage(self, stage: Stage) -> tuple[dict[str, list[float]], str | None]:
        params = self._params(stage.variables(self.x.shared_view))
        curves: dict[str, list[float]] = {k: [] for k in (*LOSS_TERMS, "total")}
        if not params or stage.iters <= 0:
            return curves, None
        opt = torch.optim.Adam(params, lr=stage.lr)
        bar = None
        if self.progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=stage.iters, desc=f"optimize[{stage.name}]", leave=False, dynamic_ncols=True)
        stopped = None
        good = self._snapshot()
        try:
            for it in range(stage.iters):
                opt.zero_grad(set_to_none=True)
                terms = self.loss_terms(stage.weights)
                weighted = {k: stage.weights[k] * v for k, v in terms.items()}
                total = sum(weighted.values()) if weighted else None
                if total is None:
                    break
                if not torch.isfinite(total):
                    bad = [k for k, v in terms.items() if not torch.isfinite(v)]
                    stopped = f"non-finite loss term(s) {bad} at iteration {it}; kept the last finite state"
                    log.warning("stage %s: %s", stage.name, stopped)
                    self._restore(good)
                    break
                good = self._snapshot()
                total.backward()
                opt.step()
                vals = {k: float(v.detach()) for k, v in weighted.items()}
                for k in LOSS_TERMS:
                    curves[k].append(vals.get(k, 0.0))
                curves["total"].append(float(total.detach()))
                if bar is not None:
                    bar.update(1)
                    if it % 20 == 0 or it == stage.iters - 1:
                        bar.set_postfix({k: f"{v:.3g}" for k, v in vals.items()}, refresh=False)
        finally:
            if bar is not None:
                bar.close()
        if not stopped:
            # the last step may have produced a non-finite state; check it once
            with torch.no_grad():
                terms = self.loss_terms(stage.weights)
            bad = [k for k, v in terms.items() if not torch.isfinite(v)]
            if bad:
                stopped = f"non-finite loss term(s) {bad} after the last step; kept the last finite state"
                self._restore(good)
        return curves, stopped

    def run(self, stages: Iterable[Stage]) -> FitResult:
        losses: dict[str, dict[str, list[float]]] = {}
        stopped: dict[str, str] = {}
        for st in stages:
            curves, why = self.run_stage(st)
            losses[st.name] = curves
            if why:
                stopped[st.name] = why
        return self.result(losses, stopped)

    @torch.no_grad()
    def result(self, losses: dict | None = None, stopped: dict | None = None) -> FitResult:
        psi, trans, R, joints = self.world()
        return FitResult(trans=trans, root_R=R, joints=joints, psi=psi, T_w2c=invert(self.T_c2w()),
                         losses=losses or {}, stopped=stopped or {})
