"""The global optimization: per-person egocentric trajectories and per-frame cameras, in named stages.

Body pose and shape stay fixed, so each person's root-relative joints are computed once; an iteration only
accumulates the egocentric trajectories (cumulative sums), applies the rigid root transform and the camera
to those joints, and evaluates the loss terms — vectorised over people and frames, no loop over frames.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, fields
from typing import Callable, Iterable, Mapping

import torch

from ..config.optim import LossWeights, MethodConfig, OptimConfig, StageConfig
from ..geometry import ego_to_global, global_to_ego, invert, make_transform, matrix_to_rot6d, rot6d_to_matrix, rot_z
from .losses import (
    camera_chain_loss,
    camera_frame_loss,
    camera_motion_loss,
    chain_windows,
    camera_smoothness,
    penetration_loss,
    reprojection_loss,
    trajectory_regularizer,
)

log = logging.getLogger(__name__)

__all__ = ["FitInputs", "FitState", "FitResult", "GlobalFitter", "TERMS", "LOSS_TERMS", "SPHERE_RADII",
           "stage_variables", "fit"]

#: the loss terms: the fields of :class:`glamr.config.optim.LossWeights`
LOSS_TERMS = tuple(f.name for f in fields(LossWeights))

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
    cam_rel ``(F-1, 4, 4)`` (``T_{c_{t+1} <- c_t}``) with its weights cam_rel_w ``(F-1,)`` (terms ``vo`` and
    ``vo_chain``); static_camera: one camera pose for every frame (``T_c2w_init[0]``) instead of one per frame.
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
    static_camera: bool = False

    @property
    def num_people(self) -> int:
        return int(self.psi_hat.shape[0])

    @property
    def num_frames(self) -> int:
        return int(self.psi_hat.shape[1])

    @property
    def has_camera_motion(self) -> bool:
        return self.cam_rel is not None and self.cam_rel_w is not None and bool((self.cam_rel_w > 0).any())

    def camera_windows(self, spans) -> list[tuple[int, torch.Tensor, torch.Tensor]]:
        """The measured motion chained over windows of ``spans`` frames (:func:`~glamr.optim.losses.chain_windows`),
        computed once per spans and kept."""
        key = tuple(int(k) for k in spans)
        cache = self.__dict__.setdefault("_camera_windows", {})
        if key not in cache:
            cache[key] = chain_windows(self.cam_rel, self.cam_rel_w, key)
        return cache[key]

    def unseen_factor(self, weight: float) -> torch.Tensor | None:
        """``(P, F)``: ``weight`` on frames where the person is not seen, 1 where it is (None for weight 1),
        L_reg's per-frame step factor (``optim.reg_unseen_weight``); computed once per weight and kept."""
        if weight == 1.0:
            return None
        cache = self.__dict__.setdefault("_unseen_factor", {})
        if weight not in cache:
            cache[weight] = torch.full(self.vis.shape, weight, dtype=self.psi_hat.dtype,
                                       device=self.vis.device).masked_fill(self.vis, 1.0)
        return cache[weight]

    @property
    def shared_view(self) -> bool:
        """Whether moving a person's trajectory and the cameras together changes the loss: two or more
        people are visible in the same frame somewhere, or the camera's motion is measured (term ``vo``)."""
        return bool((self.vis.sum(0) >= 2).any()) or self.has_camera_motion


def stage_variables(stage: StageConfig, shared: bool) -> tuple[str, ...]:
    """The variables a stage moves; ``shared``: :attr:`FitInputs.shared_view`. Without a shared view every data
    term is invariant to moving a person's trajectory and the camera together, so a stage that moves both at
    a high rate shifts the trajectories off the predictor's for nothing but camera smoothness
    (``solo_vars``)."""
    return tuple(stage.vars if shared or stage.solo_vars is None else stage.solo_vars)


@dataclass
class FitState:
    """What a loss term reads: the inputs, the optim config and the current world state."""

    inputs: FitInputs
    optim: OptimConfig
    psi: torch.Tensor  # (P, F, 10)
    trans: torch.Tensor  # (P, F, 3)
    R: torch.Tensor  # (P, F, 3, 3) root orientation
    joints: torch.Tensor  # (P, F, 24, 3) world joints
    T_w2c: torch.Tensor  # (F, 4, 4)
    cameras: Callable[[], torch.Tensor]  # the current cameras T_c2w (F, 4, 4), built anew for each term
    sphere_radii: torch.Tensor  # (24 + 23,) radii of the joint and bone-midpoint spheres
    bones: tuple[torch.Tensor, torch.Tensor]  # (child, parent) joint indices of the 23 bones

    def T_c2w(self) -> torch.Tensor:
        return self.cameras()


def _penetration(s: FitState) -> torch.Tensor | None:
    if s.inputs.num_people < 2:
        return None
    child, parent = s.bones
    mids = 0.5 * (s.joints[:, :, child] + s.joints[:, :, parent])
    return penetration_loss(torch.cat([s.joints, mids], dim=2), s.inputs.exists, s.sphere_radii)


#: every loss term, one line each, in the order they are summed; a term returns None where it does not apply.
#: The names are the fields of LossWeights (docs/ARCHITECTURE.md, "A loss term").
TERMS: dict[str, Callable[[FitState], torch.Tensor | None]] = {
    "l2d": lambda s: reprojection_loss(s.joints, s.T_w2c, s.inputs.K, s.inputs.kp2d, s.inputs.vis,
                                       sigma=s.optim.robust_sigma),
    "traj": lambda s: camera_frame_loss(s.joints[:, :, 0], s.R, s.T_w2c, s.inputs.est_c_pelvis, s.inputs.est_c_R,
                                        s.inputs.vis, rot_weight=s.optim.traj_rot_weight,
                                        depth_weight=s.optim.traj_depth_weight),
    "reg": lambda s: trajectory_regularizer(s.psi, s.inputs.psi_hat, s.inputs.exists, tuple(s.optim.psi_weights),
                                            float(s.optim.reg_still_gain), float(s.optim.reg_still_step),
                                            s.inputs.unseen_factor(float(s.optim.reg_unseen_weight))),
    "cam": lambda s: camera_smoothness(s.T_c2w()),
    "vo": lambda s: (camera_motion_loss(s.T_c2w(), s.inputs.cam_rel, s.inputs.cam_rel_w)
                     if s.inputs.has_camera_motion else None),
    "vo_chain": lambda s: (camera_chain_loss(s.T_c2w(), s.inputs.camera_windows(s.optim.vo_windows))
                           if s.inputs.has_camera_motion and not s.inputs.static_camera else None),
    "pen": _penetration,
}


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

    def __init__(self, inputs: FitInputs, optim: OptimConfig, progress: bool) -> None:
        self.x = inputs
        self.optim = optim
        self.progress = progress
        dtype = inputs.psi_hat.dtype
        # d_psi = theta * scale: Adam moves every theta by ~lr per step, and dx, dy, dphi are summed over
        # time, so their steps are scaled down to keep the accumulated trajectory change per step bounded.
        # A track's first (dx, dy, dphi) is not a step but where the person is and faces in the world (the
        # padding before it sums to the origin): it takes place_step_scale.
        sc = tuple(float(v) for v in optim.psi_step_scale)
        base = inputs.psi_hat.new_tensor([sc[0], sc[1], sc[2], sc[3]] + [sc[4]] * 6)
        self.psi_scale = base.expand_as(inputs.psi_hat).clone()
        # only a track's very first frame: after a hole in a track the next entry is again a step
        start = inputs.exists & (inputs.exists.cumsum(1) == 1)  # (P, F)
        for d in (0, 1, 3):
            self.psi_scale[..., d][start] = float(optim.place_step_scale)
        if inputs.psi_init is None:
            self.d_psi = torch.zeros_like(inputs.psi_hat, requires_grad=True)
        else:
            d = (inputs.psi_init - inputs.psi_hat) * inputs.exists.to(dtype)[..., None]
            d[..., 3] = torch.atan2(torch.sin(d[..., 3]), torch.cos(d[..., 3]))
            self.d_psi = (d / self.psi_scale).detach().clone().requires_grad_(True)
        # a static camera: one pose (the first frame's) for every frame
        cams = inputs.T_c2w_init[:1] if inputs.static_camera else inputs.T_c2w_init
        self.cam_r6 = matrix_to_rot6d(cams[:, :3, :3]).clone().requires_grad_(True)
        self.cam_pos = cams[:, :3, 3].clone().requires_grad_(True)
        radii = torch.tensor(SPHERE_RADII, dtype=dtype)
        from ..body.joints import SMPL_PARENTS

        self._bone_child = torch.tensor([j for j, p in enumerate(SMPL_PARENTS) if p >= 0])
        self._bone_parent = torch.tensor([p for p in SMPL_PARENTS if p >= 0])
        self.sphere_radii = torch.cat([radii, 0.5 * (radii[self._bone_child] + radii[self._bone_parent])])
        self._exists_f = inputs.exists.to(dtype)[..., None]
        # the scene's common motion (variables ``common``): per frame a yaw and a ground-plane translation applied
        # to every person and to the camera, as increments (yaw rate rad/frame, dx, dy m/frame) summed over
        # time; no data term sees it, only L_reg (and L_cam, L_vo). The yaw turns about ``_pivot``, the mean
        # starting pelvis of the people in the track at that frame.
        F = inputs.num_frames
        self.d_common = torch.zeros(F, 3, dtype=dtype, requires_grad=True)
        self._common_on = False
        # Adam step of the increments relative to the stage lr: a yaw rate of lr rad/frame turns a person 10 m
        # from the pivot by 10 lr m/frame, so the yaw steps are scaled down
        self._common_scale = inputs.psi_hat.new_tensor([0.1, 1.0, 1.0])
        with torch.no_grad():
            t0, _ = ego_to_global(inputs.psi_hat)
            ex = inputs.exists.to(dtype)
            n = ex.sum(0)
            piv = ((t0[..., :2] + inputs.j0[:, None, :2]) * ex[..., None]).sum(0) / n.clamp(min=1)[:, None]
            if bool((n > 0).any()):
                idx = torch.arange(F)
                has = torch.nonzero(n > 0).squeeze(-1)
                piv = piv[has[(idx[:, None] - has[None]).abs().argmin(1)]]
        self._pivot = piv

    # -- forward model ---------------------------------------------------------------------------------
    def psi(self) -> torch.Tensor:
        return self.x.psi_hat + self.d_psi * self.psi_scale * self._exists_f

    def common(self) -> torch.Tensor | None:
        """The common motion ``(F, 4, 4)`` (world -> world) at every frame; None while it is the identity."""
        if not self._common_on:
            return None
        acc = torch.cumsum(self.d_common * self._common_scale, dim=0)
        Rz = rot_z(acc[:, 0])
        piv = torch.cat([self._pivot, self._pivot.new_zeros(self._pivot.shape[0], 1)], dim=-1)
        t = piv - (Rz @ piv[..., None])[..., 0] + torch.cat([acc[:, 1:], acc.new_zeros(acc.shape[0], 1)], dim=-1)
        return make_transform(Rz, t)

    def T_c2w(self) -> torch.Tensor:
        T = make_transform(rot6d_to_matrix(self.cam_r6), self.cam_pos)
        T = T.expand(self.x.num_frames, 4, 4) if self.x.static_camera else T
        W = self.common()
        return T if W is None else W @ T

    def world(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(psi, SMPL trans, root rotation, world joints) of the current state."""
        psi = self.psi()
        trans, R = ego_to_global(psi)
        pelvis = trans + self.x.j0[:, None, :]
        W = self.common()
        if W is not None:
            # every person moved with the scene where its track exists; psi changes by what the move changes in
            # the egocentric steps (dx, dy, dphi; a turn about world z leaves the height and eta as they are)
            ex = self.x.exists[..., None]
            R1 = torch.where(ex[..., None], W[None, :, :3, :3] @ R, R)
            pelvis = torch.where(ex, torch.einsum("fij,pfj->pfi", W[:, :3, :3], pelvis) + W[None, :, :3, 3], pelvis)
            trans1 = pelvis - self.x.j0[:, None, :]
            d = global_to_ego(trans1, R1) - global_to_ego(trans, R)
            d = torch.cat([d[..., :3], torch.atan2(torch.sin(d[..., 3:4]), torch.cos(d[..., 3:4])), d[..., 4:]], -1)
            psi, trans, R = torch.where(ex, psi + d, psi), trans1, R1
        joints = torch.einsum("pfij,pfkj->pfki", R, self.x.body_joints) + pelvis[:, :, None, :]
        return psi, trans, R, joints

    def state(self) -> FitState:
        psi, trans, R, joints = self.world()
        return FitState(inputs=self.x, optim=self.optim, psi=psi, trans=trans, R=R, joints=joints,
                        T_w2c=invert(self.T_c2w()), cameras=self.T_c2w, sphere_radii=self.sphere_radii,
                        bones=(self._bone_child, self._bone_parent))

    def loss_terms(self, weights: LossWeights) -> dict[str, torch.Tensor]:
        """The unweighted terms with a non-zero weight that apply (``TERMS`` order)."""
        unknown = [f.name for f in fields(weights) if f.name not in TERMS]
        if unknown:
            raise ValueError(f"loss weight(s) {unknown} have no term in glamr.optim.fitter.TERMS")
        s = self.state()
        out: dict[str, torch.Tensor] = {}
        for name, term in TERMS.items():
            if getattr(weights, name, 0.0):
                v = term(s)
                if v is not None:
                    out[name] = v
        return out

    # -- optimization ----------------------------------------------------------------------------------
    def _params(self, names: Iterable[str]) -> list[torch.Tensor]:
        table = {"traj": [self.d_psi], "camera": [self.cam_r6, self.cam_pos], "common": [self.d_common]}
        if self.x.static_camera:  # one camera for the clip: a common motion would move it per frame
            names = [n for n in names if n != "common"]
        if "common" in names:
            self._common_on = True
        return [p for n in names for p in table[n]]

    def _snapshot(self) -> list[torch.Tensor]:
        return [p.detach().clone() for p in (self.d_psi, self.cam_r6, self.cam_pos, self.d_common)]

    def _restore(self, snap: list[torch.Tensor]) -> None:
        with torch.no_grad():
            for p, s in zip((self.d_psi, self.cam_r6, self.cam_pos, self.d_common), snap):
                p.copy_(s)

    def run_stage(self, name: str, stage: StageConfig) -> tuple[dict[str, list[float]], str | None]:
        params = self._params(stage_variables(stage, self.x.shared_view))
        terms_all = tuple(f.name for f in fields(stage.weights))
        curves: dict[str, list[float]] = {k: [] for k in (*terms_all, "total")}
        if not params or stage.iters <= 0:
            return curves, None
        opt = torch.optim.Adam(params, lr=stage.lr)
        bar = None
        if self.progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=stage.iters, desc=f"optimize[{name}]", leave=False, dynamic_ncols=True)
        stopped = None
        good = self._snapshot()
        try:
            for it in range(stage.iters):
                opt.zero_grad(set_to_none=True)
                terms = self.loss_terms(stage.weights)
                weighted = {k: getattr(stage.weights, k) * v for k, v in terms.items()}
                total = sum(weighted.values()) if weighted else None
                if total is None:
                    break
                if not torch.isfinite(total):
                    bad = [k for k, v in terms.items() if not torch.isfinite(v)]
                    stopped = f"non-finite loss term(s) {bad} at iteration {it}; kept the last finite state"
                    log.warning("stage %s: %s", name, stopped)
                    self._restore(good)
                    break
                good = self._snapshot()
                total.backward()
                opt.step()
                vals = {k: float(v.detach()) for k, v in weighted.items()}
                for k in terms_all:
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

    def run(self, stages: Mapping[str, StageConfig]) -> FitResult:
        """Every stage of ``stages`` in order (its key is its name)."""
        losses: dict[str, dict[str, list[float]]] = {}
        stopped: dict[str, str] = {}
        for name, st in stages.items():
            curves, why = self.run_stage(name, st)
            losses[name] = curves
            if why:
                stopped[name] = why
        return self.result(losses, stopped)

    @torch.no_grad()
    def result(self, losses: dict | None = None, stopped: dict | None = None) -> FitResult:
        psi, trans, R, joints = self.world()
        return FitResult(trans=trans, root_R=R, joints=joints, psi=psi, T_w2c=invert(self.T_c2w()),
                         losses=losses or {}, stopped=stopped or {})


def fit(inputs: FitInputs, method: MethodConfig, optim: OptimConfig, progress: bool) -> FitResult:
    """Stage 5, step 3: the stages of ``optim`` when ``method.optimize``, then the read-out.

    The read-out is the world state; when the method optimizes and ``optim.observed_root_fade`` is set,
    every person's root orientation on visible frames is the one the optimized camera saw
    (:func:`glamr.optim.readout.observed_root`), faded into the gaps.
    """
    fitter = GlobalFitter(inputs, optim, progress)
    res = fitter.run(optim.stages) if method.optimize else fitter.result()
    if method.optimize and optim.observed_root_fade is not None:
        from .readout import apply_observed_root

        apply_observed_root(res, inputs, optim)
    return res
