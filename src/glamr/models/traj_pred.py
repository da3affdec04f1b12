"""Global trajectory predictor (SPEC section 4): a CVAE with bidirectional LSTMs on egocentric trajectories.

Input: local 3D joints ``(B, T, 24, 3)`` from the body model's joint function without root rotation and
translation (``joints_local`` of a batch). Output: the egocentric trajectory psi ``(B, T, 10)``
(``glamr.geometry.global_to_ego``), accumulated into a global trajectory with ``ego_to_global``.

Trajectories are canonicalised at their first frame (:func:`canonicalize`): expressed in frame 0's heading
coordinate, so psi_0 = (0, 0, z_0, 0, eta_0) and a predicted trajectory starts at the origin with heading 0.
That is also the alignment (xy and heading at the first frame) under which the metrics are computed.

Layers: :class:`TrajPredNet` (the CVAE), :class:`TrajPredModule` (LightningModule),
:func:`predict_trajectory` (inference API).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import roma
import torch
from torch import nn
from torchmetrics import SumMetric

from ..body import JOINT_INDEX, build_body_model
from ..config import to_plain as _plain
from ..geometry import (
    PSI_DIM,
    aa_to_matrix,
    ego_to_global,
    global_to_ego,
    heading_rotation,
    wrap_angle,
)
from ..utils.errors import UserError
from .baselines import contact_odometry, foot_rotations, odometry_trajectory, standing_still, walk_straight
from .components import MLP, BiLSTM, masked_mean
from .cvae import CVAE, DiagGaussian, GaussianHead
from .module import CVAEModule
from .metrics import TURN_THRESHOLD_DEG, WeightedMean, path_stats, root_errors

__all__ = ["TrajPredNet", "ODOMETRY_MODES", "TrajPredModule", "predict_trajectory", "evaluate_sequences",
           "canonicalize", "psi_to_global", "jitter_pose", "randomize_arms", "ARM_JOINTS", "TORSO_JOINTS"]

NUM_JOINTS = 24
# Representation constants of psi at 30 fps: offset and scale that bring every channel to ~unit range.
# (eta's offset is the 6D of a body standing upright facing the heading: body y -> world z, body z -> world y)
PSI_OFFSET = (0.0, 0.0, 0.9, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0)
PSI_SCALE = (0.03, 0.03, 0.1, 0.03, 0.05, 0.05, 0.05, 0.05, 0.05, 0.05)
DPHI = 3
#: the values of ``TrajPredNet(odometry=)``
ODOMETRY_MODES = ("none", "turn", "full")
#: with odometry "full", dx and dy are the odometry's times exp(g), |g| <= this (a gain of 1/7.4 .. 7.4)
ODO_LOG_GAIN = 2.0


def canonicalize(trans: torch.Tensor, R: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Express a trajectory ``trans (B, T, 3)``, ``R (B, T, 3, 3)`` in the heading coordinate of frame 0."""
    H0t = heading_rotation(R[:, 0]).transpose(-1, -2)  # (B, 3, 3) world -> heading
    origin = torch.cat([trans[:, :1, :2], torch.zeros_like(trans[:, :1, 2:])], dim=-1)
    t = ((trans - origin) @ H0t.transpose(-1, -2))
    return t, H0t[:, None] @ R


def psi_to_global(psi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Predicted psi ``(..., T, 10)`` -> (trans, R) starting at the origin with heading 0."""
    psi = psi.clone()
    psi[..., 0, [0, 1, DPHI]] = 0.0
    return ego_to_global(psi)


class TrajPredNet(CVAE):
    """CVAE: ``cond`` = dict ``joints (B, T, 24, 3)`` local joints, ``rest (B, 24, 3)`` rest-pose joints,
    ``pad (B, T)``; ``target`` = normalised psi ``(B, T, 10)``.

    Per-frame input features: the joints' offsets from the rest pose divided by ``joint_scale`` and, with
    ``input_velocity``, their velocities (central differences, in units of ``velocity_scale`` per frame).

    ``odometry`` (``ODOMETRY_MODES``; the feet's odometry, :func:`~glamr.models.baselines.contact_odometry`: the
    step and the heading change the standing foot implies; ``cond`` then also holds ``foot_rots (B, T, 2, 3, 3)``,
    :func:`~glamr.models.baselines.foot_rotations`): ``"none"`` the paper's network; ``"turn"`` the heading
    change is the odometry's, everything else the network's (which reads the body as with ``"none"``);
    ``"full"`` besides, the odometry is three more input features per frame and the decoder's dx, dy outputs
    are log-gains on the odometry's dx, dy (``odometry * exp(g)``, ``|g| <= ODO_LOG_GAIN``: an untrained
    network walks where the feet say, and a body whose feet stay put stays put). ``True`` / ``False`` (older
    checkpoints) mean ``"full"`` / ``"none"``. docs/RESULTS.md, issue 24, compares them.
    """

    def __init__(self, lstm_hidden: int = 256, lstm_layers: int = 2, mlp_hidden: Sequence[int] = (512, 256),
                 latent_dim: int = 128, kl_weight: float = 1e-3,
                 psi_offset: Sequence[float] = PSI_OFFSET, psi_scale: Sequence[float] = PSI_SCALE,
                 joint_scale: float = 0.2, input_velocity: bool = True, velocity_scale: float = 0.05,
                 odometry: str | bool = "none") -> None:
        super().__init__(latent_dim, kl_weight)
        self.joint_scale, self.velocity_scale = float(joint_scale), float(velocity_scale)
        self.input_velocity = bool(input_velocity)
        mode = ("full" if odometry else "none") if isinstance(odometry, bool) else str(odometry)
        if mode not in ODOMETRY_MODES:
            raise UserError(f"model.net.odometry={odometry!r}: give one of {' | '.join(ODOMETRY_MODES)}")
        self.odometry_mode = mode
        self.odometry = mode != "none"  # whether cond must carry the feet (foot_rots)
        self.odometry_features = mode == "full"
        self.register_buffer("psi_offset", torch.tensor(list(psi_offset), dtype=torch.float32), persistent=False)
        self.register_buffer("psi_scale", torch.tensor(list(psi_scale), dtype=torch.float32), persistent=False)
        feat = int(mlp_hidden[-1])
        # context: local joints -> token MLP -> BiLSTM
        in_dim = NUM_JOINTS * 3 * (2 if self.input_velocity else 1) + (3 if self.odometry_features else 0)
        self.ctx_mlp = MLP(in_dim, mlp_hidden)
        self.ctx_lstm = BiLSTM(feat, lstm_hidden, lstm_layers)
        ctx = self.ctx_lstm.out_dim
        # prior p(v | motion): BiLSTM -> token MLP -> mean pool -> Gaussian
        self.prior_lstm = BiLSTM(ctx, lstm_hidden, lstm_layers)
        self.prior_mlp = MLP(self.prior_lstm.out_dim, mlp_hidden)
        self.prior_head = GaussianHead(feat, latent_dim)
        # posterior q(v | psi, motion)
        self.post_in = MLP(PSI_DIM, mlp_hidden)
        self.post_lstm = BiLSTM(ctx + feat, lstm_hidden, lstm_layers)
        self.post_mlp = MLP(self.post_lstm.out_dim, mlp_hidden)
        self.post_head = GaussianHead(feat, latent_dim)
        # decoder: (context, v) per frame -> BiLSTM -> token MLP -> psi
        self.dec_lstm = BiLSTM(ctx + latent_dim, lstm_hidden, lstm_layers)
        self.dec_mlp = MLP(self.dec_lstm.out_dim, mlp_hidden, PSI_DIM)
        last = self.dec_mlp.net[-1]
        nn.init.zeros_(last.weight)  # start at psi = psi_offset
        nn.init.zeros_(last.bias)

    # normalisation of psi
    def normalize(self, psi: torch.Tensor) -> torch.Tensor:
        return (psi - self.psi_offset) / self.psi_scale

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.psi_scale + self.psi_offset

    def features(self, joints: torch.Tensor, rest: torch.Tensor | None) -> torch.Tensor:
        """Per-frame input features ``(B, T, F)`` of local joints ``(B, T, 24, 3)``."""
        d = joints if rest is None else joints - rest[:, None]
        feats = [d.flatten(-2) / self.joint_scale]
        if self.input_velocity:
            if joints.shape[1] > 1:
                p = torch.cat([joints[:, :1], joints, joints[:, -1:]], dim=1)
                v = (p[:, 2:] - p[:, :-2]) * 0.5
                v[:, 0], v[:, -1] = v[:, 0] * 2, v[:, -1] * 2  # one-sided at the ends
            else:
                v = torch.zeros_like(joints)
            feats.append(v.flatten(-2) / self.velocity_scale)
        return torch.cat(feats, dim=-1)

    def odometry_base(self, cond: dict[str, torch.Tensor]) -> torch.Tensor:
        """The feet's odometry as normalised psi channels dx, dy, dphi ``(B, T, 3)`` (cached in ``cond``)."""
        if "odo" not in cond:
            if cond.get("foot_rots") is None:
                raise ValueError(f"TrajPredNet(odometry={self.odometry_mode!r}) needs cond['foot_rots'] "
                                 "(B, T, 2, 3, 3): make_cond(..., foot_rots=foot_rotations(body_pose))")
            dxy, dphi = contact_odometry(cond["joints"], cond["foot_rots"], pad=cond.get("pad"))
            odo = torch.cat([dxy, dphi[..., None]], dim=-1)
            cond["odo"] = odo / self.psi_scale[[0, 1, DPHI]]
        return cond["odo"]

    def context(self, cond: dict[str, torch.Tensor]) -> torch.Tensor:
        if "ctx" not in cond:
            x = self.features(cond["joints"], cond.get("rest"))
            if self.odometry_features:
                x = torch.cat([x, self.odometry_base(cond)], dim=-1)
            cond["ctx"] = self.ctx_lstm(self.ctx_mlp(x), cond.get("pad"))
        return cond["ctx"]

    def prior(self, cond: dict[str, torch.Tensor]) -> DiagGaussian:
        h = self.prior_mlp(self.prior_lstm(self.context(cond), cond.get("pad")))
        return self.prior_head(masked_mean(h, cond.get("pad")))

    def posterior(self, cond: dict[str, torch.Tensor], target: torch.Tensor) -> DiagGaussian:
        x = torch.cat([self.context(cond), self.post_in(target)], dim=-1)
        h = self.post_mlp(self.post_lstm(x, cond.get("pad")))
        return self.post_head(masked_mean(h, cond.get("pad")))

    def decode(self, z: torch.Tensor, cond: dict[str, torch.Tensor]) -> torch.Tensor:
        ctx = self.context(cond)
        x = torch.cat([ctx, z[:, None, :].expand(-1, ctx.shape[1], -1)], dim=-1)
        out = self.dec_mlp(self.dec_lstm(x, cond.get("pad")))
        if self.odometry:
            odo = self.odometry_base(cond)
            steps = out[..., :2]
            if self.odometry_features:
                steps = odo[..., :2] * torch.exp(steps.clamp(-ODO_LOG_GAIN, ODO_LOG_GAIN))
            out = torch.cat([steps, out[..., 2:DPHI], odo[..., 2:], out[..., DPHI + 1:]], dim=-1)
        return out

    def reconstruction_loss(self, pred: torch.Tensor, target: torch.Tensor, cond: dict[str, torch.Tensor]
                            ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """MSE of normalised psi over real frames; the heading change is compared on the circle."""
        d = pred - target
        dphi = wrap_angle(d[..., DPHI] * self.psi_scale[DPHI]) / self.psi_scale[DPHI]
        d = torch.cat([d[..., :DPHI], dphi[..., None], d[..., DPHI + 1:]], dim=-1)
        se = d ** 2
        pad = cond.get("pad")
        w = torch.ones_like(se[..., 0]) if pad is None else pad.to(se.dtype)
        n = w.sum().clamp(min=1.0)
        per = (se * w[..., None]).sum((0, 1)) / n
        terms = {"psi_xy": per[:2].mean(), "psi_z": per[2], "psi_dphi": per[DPHI], "psi_eta": per[4:].mean()}
        return per.mean(), terms


def make_cond(joints_local: torch.Tensor, rest: torch.Tensor | None = None, pad: torch.Tensor | None = None,
              foot_rots: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """Condition from local joints ``(B, T, 24, 3)``, rest joints ``(B, 24, 3)``, ``pad (B, T)`` and the
    ankles' frames ``foot_rots (B, T, 2, 3, 3)`` (what a ``TrajPredNet`` with odometry reads)."""
    if pad is None:
        pad = torch.ones(joints_local.shape[:2], dtype=torch.bool, device=joints_local.device)
    cond = {"joints": joints_local, "pad": pad.bool()}
    if foot_rots is not None:
        cond["foot_rots"] = foot_rots
    if rest is not None:
        cond["rest"] = rest.expand(joints_local.shape[0], *rest.shape[-2:])
    return cond


ARM_JOINTS = ("left_collar", "right_collar", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
              "left_wrist", "right_wrist", "left_hand", "right_hand")
TORSO_JOINTS = ("spine1", "spine2", "spine3", "neck", "head")


def jitter_pose(body_pose: torch.Tensor, max_deg: float) -> torch.Tensor:
    """``body_pose`` ``(B, T, J, 3)`` under per-frame joint-rotation noise whose std is drawn per sequence in
    ``[0, max_deg]`` degrees (the training-time stand-in for estimator jitter)."""
    B = body_pose.shape[0]
    std = torch.rand(B, 1, 1, 1, device=body_pose.device, dtype=body_pose.dtype) * math.radians(max_deg)
    n = torch.randn_like(body_pose) * std
    return roma.rotmat_to_rotvec(roma.rotvec_to_rotmat(n) @ roma.rotvec_to_rotmat(body_pose))


def randomize_arms(body_pose: torch.Tensor, prob: float, max_deg: float, torso_deg: float = 0.0) -> torch.Tensor:
    """Upper body decoupled from the trajectory, for a fraction ``prob`` of the sequences of ``(B, T, 23, 3)``.

    In a chosen sequence each arm joint's swing about its sequence mean is scaled by one factor in [0, 1]
    (arms held still -- carrying a bag, hands in pockets -- or swinging less) and the joint turned by a fixed
    rotation of up to ``max_deg`` degrees about a random axis (another arm posture); the spine, neck and head
    joints are turned by a fixed rotation of up to ``torso_deg`` (a twisted or bent posture, or an estimator's
    constant bias there). Speed and turning are in the legs and pelvis; without this the predictor also reads
    them off the synthetic arm swing and upper-body posture, which real people (and estimates of them) often
    do not show.
    """
    sel = torch.rand(body_pose.shape[0], device=body_pose.device) < prob
    if not bool(sel.any()):
        return body_pose
    names = ARM_JOINTS + (TORSO_JOINTS if torso_deg > 0 else ())
    idx = torch.tensor([JOINT_INDEX[j] - 1 for j in names], device=body_pose.device)
    rv = body_pose[sel][:, :, idx]  # (b, T, A, 3)
    b, A = rv.shape[0], rv.shape[2]
    na = len(ARM_JOINTS)
    mean = rv.mean(1, keepdim=True)
    scale = torch.ones(b, 1, A, 1, device=rv.device, dtype=rv.dtype)
    scale[:, :, :na] = torch.rand(b, 1, 1, 1, device=rv.device, dtype=rv.dtype)
    axis = torch.nn.functional.normalize(torch.randn(b, 1, A, 3, device=rv.device, dtype=rv.dtype), dim=-1)
    limit = torch.full((A, 1), math.radians(max_deg), device=rv.device, dtype=rv.dtype)
    limit[na:] = math.radians(torso_deg)
    angle = torch.rand(b, 1, A, 1, device=rv.device, dtype=rv.dtype) * limit
    R = roma.rotvec_to_rotmat(axis * angle) @ roma.rotvec_to_rotmat(mean + scale * (rv - mean))
    part = body_pose[sel].clone()
    part[:, :, idx] = roma.rotmat_to_rotvec(R)
    out = body_pose.clone()
    out[sel] = part
    return out


class TrajPredModule(CVAEModule):
    """LightningModule of the trajectory predictor; ``load_from_checkpoint(path)`` needs no arguments."""

    def __init__(self, body: dict | None = None, net: dict | None = None, window: int = 100,
                 default_window: int = 100, optimizer: dict | None = None, kl_weight: float = 1e-3,
                 num_samples: int = 5, monitor: str = "val/pos_err",
                 sweep_metrics: list[str] | None = None, pose_noise_deg: float = 5.0,
                 arm_aug_prob: float = 0.5, arm_aug_deg: float = 30.0, torso_aug_deg: float = 0.0) -> None:
        super().__init__()
        body = _plain(body)
        net = _plain(net) or {}
        sweep_metrics = list(_plain(sweep_metrics) or [])
        optimizer = _plain(optimizer) or {"_target_": "torch.optim.Adam", "_partial_": True, "lr": 1e-4}
        self.save_hyperparameters()
        self.body = build_body_model(body)
        for p in self.body.parameters():
            p.requires_grad_(False)
        self.net = TrajPredNet(**net, kl_weight=kl_weight)
        self.rows = ("model", "recon", "best", "still", "straight", "odometry")
        self.errs = ("pos", "final_pos", "heading_deg", "height")
        # per window: speed ratio (predicted / true path length; the mean weights windows by their true
        # length, i.e. total predicted over total true length), and on turning windows (|true net turn| >
        # TURN_THRESHOLD_DEG) whether the predicted net turn has the true one's sign, and its error (deg)
        self.path_errs = ("speed_ratio", "turn_sign_acc", "turn_err_deg")
        names = [f"{r}_{e}" for r in self.rows for e in self.errs + self.path_errs] + ["turning_windows"]
        self.val_metrics = nn.ModuleDict({k: SumMetric() if k == "turning_windows" else WeightedMean() for k in names})
        self.test_metrics = nn.ModuleDict({k: SumMetric() if k == "turning_windows" else WeightedMean() for k in names})

    def augment_pose(self, pose: torch.Tensor) -> torch.Tensor:
        """The training augmentations of ``pose (B, T, 23, 3)`` (``arm_aug_*``, ``torso_aug_deg``,
        ``pose_noise_deg``); the input itself when all are off."""
        h = self.hparams
        if h.arm_aug_prob > 0:
            pose = randomize_arms(pose, float(h.arm_aug_prob), float(h.arm_aug_deg), float(h.torso_aug_deg))
        if h.pose_noise_deg > 0:
            pose = jitter_pose(pose, float(h.pose_noise_deg))
        return pose

    def batch_cond(self, batch: dict[str, torch.Tensor]) -> tuple[dict, torch.Tensor, torch.Tensor, torch.Tensor]:
        trans, R = canonicalize(batch["trans"], aa_to_matrix(batch["root_orient"]))
        psi = global_to_ego(trans, R)
        joints, pose = batch["joints_local"], batch["body_pose"]
        if self.training:
            h = self.hparams
            if h.arm_aug_prob > 0 or h.pose_noise_deg > 0:
                pose = self.augment_pose(pose)
                b = batch.get("betas")
                with torch.no_grad():  # root-free joints (B, T, 24, 3) of the augmented pose
                    joints = self.body(pose, betas=None if b is None else b[:, None]).joints
        cond = make_cond(joints, self.body.rest_joints(batch.get("betas")), batch.get("pad_mask"),
                         foot_rots=foot_rotations(pose) if self.net.odometry else None)
        return cond, self.net.normalize(psi), trans, R

    def _eval_step(self, batch: dict[str, torch.Tensor], batch_idx: int, stage: str, metrics: nn.ModuleDict) -> None:
        cond, target, gt_t, gt_R = self.batch_cond(batch)
        out = self.net(cond, target)
        B = target.shape[0]
        self.log(f"{stage}/loss", out.loss, batch_size=B, sync_dist=True)
        pad = cond["pad"]
        n = pad.sum(-1).to(gt_t.dtype)

        gt_path = path_stats(gt_t, gt_R, pad)
        turning = gt_path["turn_deg"].abs() > TURN_THRESHOLD_DEG

        def with_path(e: dict[str, torch.Tensor], t: torch.Tensor, R: torch.Tensor) -> dict[str, torch.Tensor]:
            p = path_stats(t, R, pad.expand(t.shape[:-1]))
            return dict(e, speed_ratio=p["length"] / gt_path["length"].clamp(min=1e-6),
                        turn_sign_acc=(torch.sign(p["turn_deg"]) == torch.sign(gt_path["turn_deg"])).to(t.dtype),
                        turn_err_deg=(p["turn_deg"] - gt_path["turn_deg"]).abs())

        def errors(psi_norm: torch.Tensor) -> dict[str, torch.Tensor]:
            t, R = psi_to_global(self.net.denormalize(psi_norm))
            e = root_errors(t, R, gt_t.expand_as(t), gt_R.expand_as(R), pad.expand(t.shape[:-1]))
            return with_path(e, t, R)

        def baseline(t: torch.Tensor, R: torch.Tensor) -> dict[str, torch.Tensor]:
            return with_path(root_errors(t, R, gt_t, gt_R, pad), t, R)

        N = max(1, int(self.hparams.num_samples))
        gen = torch.Generator(device="cpu").manual_seed(2000 + batch_idx)
        samples = self.net.sample(cond, N, generator=gen).reshape(N, *target.shape)
        best_e = errors(samples)
        best_i = best_e["pos"].argmin(0)
        rows = {
            "model": errors(self.net.sample(cond, mean=True)),
            "recon": errors(self.net.reconstruct(cond, target)),
            "best": {k: v.gather(0, best_i[None]).squeeze(0) for k, v in best_e.items()},
            "still": baseline(*standing_still(gt_t, gt_R)),
            "straight": baseline(*walk_straight(gt_t, gt_R, pad)),
            "odometry": baseline(*odometry_trajectory(
                cond["joints"], gt_t, gt_R, pad,
                foot_rots=cond["foot_rots"] if "foot_rots" in cond else foot_rotations(batch["body_pose"]))),
        }
        weight = {"speed_ratio": gt_path["length"], "turn_sign_acc": turning.to(n.dtype),
                  "turn_err_deg": turning.to(n.dtype)}
        for r, errs in rows.items():
            for e, v in errs.items():
                key = f"{r}_{e}"
                metrics[key].update(v, weight.get(e, n))
                if e in self.path_errs:
                    name = f"{stage}/{e}" if r == "model" else f"{stage}/{r}_{e}"
                else:
                    name = f"{stage}/{e}_err" if r == "model" else f"{stage}/{r}_{e}_err"
                self.log(name, metrics[key], on_step=False, on_epoch=True, batch_size=B)
        metrics["turning_windows"].update(turning.sum().to(n.dtype))
        self.log(f"{stage}/turning_windows", metrics["turning_windows"], on_step=False, on_epoch=True, batch_size=B)

    def on_test_epoch_end(self) -> None:
        table = {r: {e: float(self.test_metrics[f"{r}_{e}"].compute()) for e in self.errs + self.path_errs}
                 for r in self.rows}
        turning = int(self.test_metrics["turning_windows"].compute())
        seq_table = None
        # whole held-out sequences: those the test windows were cut from (a WindowDataset's prepared split;
        # under data=mix with test_source, that member's only)
        arrays = getattr(getattr(_first(getattr(self.trainer, "test_dataloaders", None)), "dataset", None), "a", None)
        if arrays is not None and hasattr(arrays, "offsets"):
            seq_table = evaluate_sequences(self, arrays)
            for r, errs in seq_table.items():
                for e, v in errs.items():
                    self.log(f"test/seq_{e}_err" if r == "model" else f"test/seq_{r}_{e}_err", v)
        if self.trainer is None or self.trainer.is_global_zero:
            print(format_table(table, int(self.hparams.window), int(self.hparams.num_samples), turning=turning))
            if seq_table:
                print(format_table(seq_table, 0, int(self.hparams.num_samples),
                                   title="Root trajectory errors over whole test sequences (aligned at frame 0)"))

    def predict(self, body_pose: Any, **kwargs: Any) -> dict[str, torch.Tensor]:
        """See :func:`predict_trajectory`."""
        return predict_trajectory(self, body_pose, **kwargs)


def _first(loaders: Any) -> Any:
    """The first of Lightning's ``trainer.test_dataloaders`` (one loader or a list of them)."""
    return loaders[0] if isinstance(loaders, (list, tuple)) and loaders else loaders


# the inference API and whole-sequence evaluation live in traj_infer.py
from .traj_infer import evaluate_sequences, format_table, predict_trajectory  # noqa: E402
