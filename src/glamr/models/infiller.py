"""Generative motion infiller (SPEC section 3): a CVAE with transformers throughout.

Layers: :class:`InfillerNet` is the CVAE (prior, posterior, decoder, loss; an ``nn.Module``);
:class:`InfillerModule` the LightningModule (steps, metrics, optimizer); :func:`infill` the inference API
(autoregressive sliding window over a sequence of any length).

Data conventions: body pose in 6D ``(B, T, 23, 6)`` (``glamr.geometry.matrix_to_rot6d``), root orientation
excluded; ``vis (B, T)`` True = visible, ``pad (B, T)`` True = real frame (real frames form a prefix);
``time (B, T)`` frame indices (the networks use them relative to the window's first frame).

Structure (``net.residual``): ``True`` decodes a correction added, in 6D, to the slerp of the visible frames
(:func:`glamr.models.baselines.slerp_infill`; the correction's last layer starts at zero, so an untrained
network is slerp); ``False`` decodes the pose itself (the paper's network).

Check against slerp (``check_frames``, ``check_margin``; :func:`slerp_check`): before filling a person's
sequence, :func:`infill` hides ``check_frames`` visible frames on each side of every gap, fills them with the
network (prior mean) and with slerp, and keeps the network only where its joint error there is at most
``check_margin`` times slerp's; otherwise every sample is the slerp. The test step reports both: the network
as trained (``sample`` / ``single``) and with the check pooled over each clip's test windows (``checked`` /
``checked_single``; ``check_fallback`` = fraction of clips that fell back).
"""
from __future__ import annotations

import logging
from typing import Any

import numpy as np
import torch
from torch import nn

from ..body import build_body_model
from ..config import to_plain as _plain
from ..config.model import InfillerConfig
from ..utils.errors import UserError
from ..geometry import aa_to_rot6d, rot6d_to_aa, rot6d_to_matrix
from .baselines import hold_infill, slerp_infill
from .components import MLP, QueryTransformer, TimeEncoding, TransformerStack
from .cvae import CVAE, DiagGaussian, GaussianHead
from .module import CVAEModule
from .metrics import WeightedMean, pa_mpjpe

__all__ = ["InfillerNet", "InfillerModule", "infill", "keeps_network", "window_split", "pseudo_gap_mask", "slerp_check"]

log = logging.getLogger(__name__)

NUM_POSE_JOINTS = 23
POSE_DIM = NUM_POSE_JOINTS * 6


def _relative_time(time: torch.Tensor) -> torch.Tensor:
    return (time - time[:, :1]).float()


#: what the posterior q(z | .) reads: ``pose``, the true pose of every frame (the paper's); ``gap``, the true
#: pose minus the slerp of the visible frames on the hidden frames, with the visibility flag (the condition)
POSTERIOR_INPUTS = ("pose", "gap")


class InfillerNet(CVAE):
    """CVAE over body-pose windows.

    ``cond``: dict ``pose (B, T, 138)`` 6D pose with invisible frames zeroed, ``vis (B, T)``, ``time (B, T)``,
    ``pad (B, T)``; ``target``: GT 6D pose ``(B, T, 138)``; the decoder returns the full pose ``(B, T, 138)``
    (``residual``: slerp of the visible frames + the decoded correction).
    """

    def __init__(self, d_model: int = 256, nhead: int = 8, num_layers: int = 2, ff_dim: int = 512,
                 dropout: float = 0.1, mlp_hidden: tuple[int, ...] = (512, 256), latent_dim: int = 128,
                 residual: bool = True, posterior_input: str = "pose", kl_weight: float = 1e-3,
                 free_bits: float = 0.0, joint_weight: float = 0.0, best_of: int = 0,
                 best_of_weight: float = 1.0) -> None:
        super().__init__(latent_dim, kl_weight, free_bits)
        self.residual = bool(residual)
        if posterior_input not in POSTERIOR_INPUTS:
            raise UserError(f"model.net.posterior_input={posterior_input!r}: give one of {', '.join(POSTERIOR_INPUTS)}")
        self.posterior_input = posterior_input
        self.joint_weight = float(joint_weight)
        # training only: the best of this many prior samples is also scored (0: off), with this weight
        self.best_of = int(best_of)
        self.best_of_weight = float(best_of_weight)
        # (pose6d (..., T, 138), betas) -> joints (..., T, 24, 3); the module sets it (the body model)
        self.joints_fn: Any = None
        stack = dict(d_model=d_model, nhead=nhead, num_layers=num_layers, ff_dim=ff_dim, dropout=dropout)
        self.time_enc = TimeEncoding(d_model)
        # prior p(z | visible motion): token MLP -> transformer -> two learnable query tokens -> (mu, logvar)
        self.prior_in = MLP(POSE_DIM + 1, mlp_hidden, d_model)
        self.prior_enc = TransformerStack(**stack)
        self.prior_query = QueryTransformer(2, **stack)
        self.prior_head = GaussianHead(d_model, latent_dim)
        # posterior q(z | GT motion): token MLP, two learnable tokens appended -> transformer -> (mu, logvar)
        self.post_in = MLP(POSE_DIM + (posterior_input == "gap"), mlp_hidden, d_model)
        self.post_tokens = nn.Parameter(torch.randn(2, d_model) * 0.02)
        self.post_enc = TransformerStack(**stack)
        self.post_head = GaussianHead(d_model, latent_dim)
        # decoder: (visible motion, z) per token -> transformer -> full pose
        self.dec_in = MLP(POSE_DIM + 1 + latent_dim, mlp_hidden, d_model)
        self.dec_enc = TransformerStack(**stack)
        self.dec_out = MLP(d_model, mlp_hidden, POSE_DIM)
        if self.residual:  # the correction starts at zero: the untrained network is the slerp baseline
            nn.init.zeros_(self.dec_out.net[-1].weight)
            nn.init.zeros_(self.dec_out.net[-1].bias)

    def _cond_tokens(self, cond: dict[str, torch.Tensor]) -> torch.Tensor:
        return torch.cat([cond["pose"], cond["vis"].to(cond["pose"].dtype)[..., None]], dim=-1)

    def prior(self, cond: dict[str, torch.Tensor]) -> DiagGaussian:
        x = self.prior_in(self._cond_tokens(cond)) + self.time_enc(_relative_time(cond["time"]))
        x = self.prior_enc(x, cond.get("pad"))
        q = self.prior_query(x, cond.get("pad"))
        return self.prior_head(q[:, 0], q[:, 1])

    def posterior(self, cond: dict[str, torch.Tensor], target: torch.Tensor) -> DiagGaussian:
        if self.posterior_input == "gap":  # what the visible frames' slerp misses, and where
            vis = cond["vis"].to(target.dtype)[..., None]
            target = torch.cat([(target - slerp_base(cond)) * (1.0 - vis), vis], dim=-1)
        x = self.post_in(target) + self.time_enc(_relative_time(cond["time"]))
        B, T = x.shape[:2]
        x = torch.cat([x, self.post_tokens.unsqueeze(0).expand(B, -1, -1)], dim=1)
        pad = cond.get("pad")
        if pad is not None:
            pad = torch.cat([pad, pad.new_ones(B, 2)], dim=1)
        x = self.post_enc(x, pad)
        return self.post_head(x[:, T], x[:, T + 1])

    def decode(self, z: torch.Tensor, cond: dict[str, torch.Tensor]) -> torch.Tensor:
        tok = self._cond_tokens(cond)
        zt = z[:, None, :].expand(-1, tok.shape[1], -1)
        x = self.dec_in(torch.cat([tok, zt], dim=-1)) + self.time_enc(_relative_time(cond["time"]))
        out = self.dec_out(self.dec_enc(x, cond.get("pad")))
        return slerp_base(cond) + out if self.residual else out

    def _frame_errors(self, pred: torch.Tensor, target: torch.Tensor, cond: dict[str, torch.Tensor]
                      ) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor]:
        """Per-frame 6D MSE ``(B, T)``, per-frame squared joint error ``(B, T)`` (None without ``joint_weight``
        or ``joints_fn``) and the real-frame weights ``(B, T)``."""
        se = ((pred - target) ** 2).mean(-1)
        pad = cond.get("pad")
        w = torch.ones_like(se) if pad is None else pad.to(se.dtype)
        if self.joint_weight <= 0 or self.joints_fn is None:
            return se, None, w
        betas = cond.get("betas")
        sj = ((self.joints_fn(pred, betas) - self.joints_fn(target, betas)) ** 2).sum(-1).mean(-1)
        return se, sj, w

    def reconstruction_loss(self, pred: torch.Tensor, target: torch.Tensor, cond: dict[str, torch.Tensor]
                            ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """MSE of the 6D pose over real frames, plus ``joint_weight`` x the mean squared joint-position error
        (m^2, body model's joints with the condition's ``betas``) when ``joints_fn`` is set."""
        se, sj, w = self._frame_errors(pred, target, cond)
        n = w.sum().clamp(min=1.0)
        loss = (se * w).sum() / n
        if sj is None:
            return loss, {}
        joint = (sj * w).sum() / n
        return loss + self.joint_weight * joint, {"joint": joint.detach()}

    def best_of_loss(self, cond: dict[str, torch.Tensor], target: torch.Tensor) -> torch.Tensor:
        """The best-of-many sample objective (Bhattacharyya et al., CVPR 2018): ``best_of`` prior samples are
        decoded and each window scores only its best one (the reconstruction loss of that window), so the prior
        is trained to spread its samples over the motions a gap allows rather than to put them all on the mean."""
        K, B = self.best_of, target.shape[0]
        z = self.prior(cond).rsample(K).flatten(0, 1)
        pred = self.decode(z, self.repeat_cond(cond, K))
        se, sj, w = self._frame_errors(pred, self.repeat_cond(target, K), self.repeat_cond(cond, K))
        err = se if sj is None else se + self.joint_weight * sj
        per_row = ((err * w).sum(-1) / w.sum(-1).clamp(min=1.0)).view(K, B)
        return per_row.amin(0).mean()

    def forward(self, cond: dict[str, torch.Tensor], target: torch.Tensor):
        out = super().forward(cond, target)
        if self.training and self.best_of > 0 and self.best_of_weight > 0:
            bom = self.best_of_loss(cond, target)
            out.loss = out.loss + self.best_of_weight * bom
            out.terms["best_of"] = bom.detach()
        return out


def slerp_base(cond: dict[str, torch.Tensor]) -> torch.Tensor:
    """6D slerp ``(B, T, 138)`` of a condition's visible frames (visible frames: their pose), computed once per
    condition and kept in ``cond["slerp"]`` (the posterior and the decoder both read it; ``repeat_cond`` repeats
    it with the rest)."""
    if "slerp" not in cond:
        pose, vis = cond["pose"], cond["vis"]
        B, T = pose.shape[:2]
        ident = aa_to_rot6d(pose.new_zeros(NUM_POSE_JOINTS, 3)).reshape(POSE_DIM)
        p6 = torch.where(vis[..., None], pose, ident)  # invisible frames hold zeros, not a rotation
        aa = rot6d_to_aa(p6.reshape(B, T, NUM_POSE_JOINTS, 6))
        base = aa_to_rot6d(slerp_infill(aa, vis)).reshape(B, T, POSE_DIM)
        cond["slerp"] = torch.where(vis[..., None], pose, base)
    return cond["slerp"]


def make_cond(pose6d: torch.Tensor, vis: torch.Tensor, time: torch.Tensor | None = None,
              pad: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """Infiller condition from a 6D pose ``(B, T, 23, 6)`` or ``(B, T, 138)`` and masks ``(B, T)``."""
    pose = pose6d.reshape(*pose6d.shape[:2], POSE_DIM)
    vis = vis.bool()
    if pad is None:
        pad = torch.ones_like(vis)
    vis = vis & pad
    if time is None:
        time = torch.arange(pose.shape[1], device=pose.device).expand(pose.shape[0], -1)
    return {"pose": pose * vis[..., None].to(pose.dtype), "vis": vis, "time": time, "pad": pad.bool()}


def split_context(window: int, context_frac: float, lookahead_frac: float) -> tuple[int, int]:
    """Context and look-ahead frame counts ``(hc, hl)`` of a window (rounded fractions)."""
    hc, hl = int(round(context_frac * window)), int(round(lookahead_frac * window))
    if hc + hl >= window:
        raise ValueError(f"window {window}: context {hc} + look-ahead {hl} leaves no frame to fill")
    return hc, hl


class InfillerModule(CVAEModule):
    """LightningModule of the motion infiller.

    Every constructor argument is a plain value or dict (saved as hyperparameters), so
    ``InfillerModule.load_from_checkpoint(path)`` rebuilds the model, body model included.
    """

    #: what a checkpoint written before these keys holds: the direct network with the paper's posterior
    LEGACY_HPARAMS = {"net.residual": False, "net.posterior_input": "pose"}

    def __init__(self, body: dict | None = None, net: dict | None = None, window: int = 50,
                 default_window: int = 50, context_frac: float = 0.2, lookahead_frac: float = 0.2,
                 optimizer: dict | None = None, kl_weight: float = 1e-3, kl_free_bits: float = 0.0,
                 kl_anneal_steps: int = 0, joint_loss_weight: float = 0.0, num_samples: int = 5,
                 best_of: int = InfillerConfig.best_of, best_of_weight: float = InfillerConfig.best_of_weight,
                 check_frames: int = InfillerConfig.check_frames, check_margin: float = InfillerConfig.check_margin,
                 monitor: str = "val/sample_pa_mpjpe", sweep_metrics: list[str] | None = None) -> None:
        super().__init__()
        body = _plain(body)
        # a net without ``residual`` / ``posterior_input`` (a checkpoint written before the keys): LEGACY_HPARAMS
        net = {**{k.split(".", 1)[1]: v for k, v in self.LEGACY_HPARAMS.items()}, **(_plain(net) or {})}
        sweep_metrics = list(_plain(sweep_metrics) or [])
        optimizer = _plain(optimizer) or {"_target_": "torch.optim.Adam", "_partial_": True, "lr": 1e-3}
        self.save_hyperparameters()
        self.body = build_body_model(body)
        for p in self.body.parameters():
            p.requires_grad_(False)
        if int(best_of) < 0 or float(best_of_weight) < 0:
            raise UserError(f"model.best_of={best_of}, model.best_of_weight={best_of_weight}: give best_of >= 0 "
                            "(0: off) and best_of_weight >= 0")
        self.net = InfillerNet(**net, kl_weight=kl_weight, free_bits=kl_free_bits, joint_weight=joint_loss_weight,
                               best_of=best_of, best_of_weight=best_of_weight)
        self.net.joints_fn = self.joints
        self.context, self.lookahead = split_context(window, context_frac, lookahead_frac)
        if int(check_frames) < 0 or float(check_margin) <= 0:
            raise UserError(f"model.check_frames={check_frames}, model.check_margin={check_margin}: give "
                            "check_frames >= 0 (0: no check) and check_margin > 0")
        self.metric_names = ("recon", "sample", "single", "slerp", "hold")
        self.val_metrics = nn.ModuleDict({k: WeightedMean() for k in self.metric_names})
        self.test_metrics = nn.ModuleDict({k: WeightedMean() for k in self.metric_names})
        self._check_rows: list[dict[str, torch.Tensor]] = []  # per test window, for the clip-pooled check

    def kl_scale(self, step: int) -> float:
        """KL weight factor at training step ``step``: linear from 0 to 1 over ``kl_anneal_steps`` (1 if 0)."""
        n = int(self.hparams.kl_anneal_steps)
        return 1.0 if n <= 0 else min(1.0, step / n)

    def on_train_batch_start(self, batch: Any, batch_idx: int) -> None:
        self.net.kl_scale = self.kl_scale(self.global_step)
        self.log("train/kl_scale", self.net.kl_scale, batch_size=1)

    def on_validation_epoch_start(self) -> None:  # evaluation losses use the full KL weight
        self.net.kl_scale = 1.0

    def on_test_epoch_start(self) -> None:
        self.net.kl_scale = 1.0
        self._check_rows = []

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        saved = (checkpoint.get("hyper_parameters") or {}).get("net") or {}
        if bool(saved.get("residual", False)) != self.net.residual:
            raise UserError(f"the checkpoint's infiller has net.residual={bool(saved.get('residual', False))}, "
                            f"this config model.net.residual={self.net.residual}: set "
                            f"model.net.residual={str(bool(saved.get('residual', False))).lower()}")

    # -- batches ---------------------------------------------------------------------------------
    @staticmethod
    def batch_cond(batch: dict[str, torch.Tensor]) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
        pose = batch["body_pose_6d"].flatten(-2)
        cond = make_cond(pose, batch["vis_mask"], batch.get("time"), batch.get("pad_mask"))
        if batch.get("betas") is not None:
            cond["betas"] = batch["betas"]
        return cond, pose

    def joints(self, pose6d: torch.Tensor, betas: torch.Tensor | None) -> torch.Tensor:
        """Body-model joints ``(..., T, 24, 3)`` of a 6D pose ``(..., T, 138)`` (no root rotation)."""
        R = rot6d_to_matrix(pose6d.reshape(*pose6d.shape[:-1], NUM_POSE_JOINTS, 6))
        if betas is not None:
            betas = betas.unsqueeze(-2)  # (B, 1, K) broadcasts over time (and leading sample dims)
        return self.body(R, betas=betas).joints

    # -- evaluation (the training step and optimizer live in CVAEModule) ---------------------------
    def _eval_step(self, batch: dict[str, torch.Tensor], batch_idx: int, stage: str, metrics: nn.ModuleDict) -> None:
        cond, target = self.batch_cond(batch)
        out = self.net(cond, target)
        B, T = target.shape[:2]
        self.log(f"{stage}/loss", out.loss, batch_size=B, sync_dist=True)
        self.log(f"{stage}/kl", out.terms["kl"], batch_size=B, sync_dist=True)
        occ = (~cond["vis"]) & cond["pad"]
        n_occ = occ.sum(-1).to(target.dtype)
        betas = batch.get("betas")
        gt_j = self.joints(target, betas)

        def seq_err(pred6d: torch.Tensor) -> torch.Tensor:  # (..., B, T, 138) -> per-sequence mean on occluded
            e = pa_mpjpe(self.joints(pred6d, betas), gt_j.expand(*pred6d.shape[:-3], *gt_j.shape))
            return (e * occ).sum(-1) / n_occ.clamp(min=1)

        gen = torch.Generator(device="cpu").manual_seed(1000 + batch_idx)
        N = max(1, int(self.hparams.num_samples))
        samples = self.net.sample(cond, N, generator=gen).reshape(N, B, T, POSE_DIM)
        aa = batch["body_pose"]
        vis_real = cond["vis"]
        errs = {
            "recon": seq_err(self.net.reconstruct(cond, target)),
            "sample": seq_err(samples).min(0).values,
            "single": seq_err(samples[:1])[0],
            "slerp": seq_err(aa_to_rot6d(slerp_infill(aa, vis_real)).flatten(-2)),
            "hold": seq_err(aa_to_rot6d(hold_infill(aa, vis_real)).flatten(-2)),
        }
        for k, e in errs.items():
            metrics[k].update(e, n_occ)  # pa_mpjpe is in mm
            self.log(f"{stage}/{k}_pa_mpjpe", metrics[k], on_step=False, on_epoch=True, batch_size=B)
        if stage == "test" and int(self.hparams.check_frames) > 0 and "seq" in batch:
            # the check's evidence per window (summed over its pseudo-gap frames), pooled per clip at the end
            ext = pseudo_gap_mask(cond["vis"], int(self.hparams.check_frames), cond["pad"])
            pseudo = (cond["vis"] & ~ext).to(target.dtype)
            pcond = make_cond(target, ext, cond.get("time"), cond["pad"])
            pnet = self.net.decode(self.net.prior(pcond).mu, pcond)
            pe = pa_mpjpe(self.joints(torch.stack([pnet, slerp_base(pcond)]), betas), gt_j.expand(2, *gt_j.shape))
            self._check_rows.append({
                "seq": batch["seq"].long(), "net": (pe[0] * pseudo).sum(-1), "slerp": (pe[1] * pseudo).sum(-1),
                "n_occ": n_occ, "sample": errs["sample"], "single": errs["single"], "base": errs["slerp"]})

    def on_test_epoch_end(self) -> None:
        rows = {k: float(self.test_metrics[k].compute()) for k in self.metric_names}
        if self._check_rows:
            rows.update(self._checked_metrics())
        if self.trainer is None or self.trainer.is_global_zero:
            print(format_table(rows, int(self.hparams.num_samples)))

    def _checked_metrics(self) -> dict[str, float]:
        """``checked`` / ``checked_single`` PA-MPJPE and ``check_fallback`` from the test windows' evidence:
        a clip (``seq``) keeps the network where the sum of its pseudo-gap errors over the clip's windows is at
        most ``check_margin`` x slerp's (what :func:`infill` decides on a whole sequence)."""
        cols = {k: torch.cat([r[k] for r in self._check_rows]) for k in self._check_rows[0]}
        self._check_rows = []
        if self._trainer is not None and self._trainer.world_size > 1:  # every rank's windows
            cols = {k: self.all_gather(v).flatten() for k, v in cols.items()}
        seq = cols["seq"]
        clips, inv = torch.unique(seq, return_inverse=True)
        net = torch.zeros(len(clips), dtype=cols["net"].dtype).index_add_(0, inv, cols["net"])
        slerp = torch.zeros_like(net).index_add_(0, inv, cols["slerp"])
        kept = net <= float(self.hparams.check_margin) * slerp  # per clip
        w = cols["n_occ"].double()
        out = {}
        for name, key in (("checked", "sample"), ("checked_single", "single")):
            e = torch.where(kept[inv], cols[key], cols["base"]).double()
            out[name] = float((e * w).sum() / w.sum().clamp(min=1e-12))
            self.log(f"test/{name}_pa_mpjpe", out[name], rank_zero_only=True)
        out["check_fallback"] = float((~kept).double().mean())
        self.log("test/check_fallback", out["check_fallback"], rank_zero_only=True)
        return out

    # -- inference ---------------------------------------------------------------------------------
    def infill(self, body_pose: Any, vis_mask: Any, num_samples: int = 1, **kwargs: Any) -> torch.Tensor:
        """See :func:`infill`."""
        return infill(self, body_pose, vis_mask, num_samples, **kwargs)


def format_table(rows: dict[str, float], num_samples: int) -> str:
    """The infiller's evaluation table (PA-MPJPE in mm on occluded frames)."""
    names = {"recon": "CVAE reconstruction (posterior z)", "sample": f"CVAE best-of-{num_samples} (prior z)",
             "single": "CVAE one sample (prior z)",
             "slerp": "baseline: slerp interpolation", "hold": "baseline: hold last visible",
             "checked": f"checked against slerp, best-of-{num_samples}", "checked_single": "checked, one sample"}
    lines = ["PA-MPJPE on occluded frames (mm)", "-" * 48]
    lines += [f"{names[k]:<38}{v:10.1f}" for k, v in rows.items() if k in names]
    if "check_fallback" in rows:
        lines.append(f"{'clips that fell back to slerp':<38}{100 * rows['check_fallback']:9.0f}%")
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------------------
# Sliding-window inference
# ------------------------------------------------------------------------------------------------------
def window_split(T: int, window: int, context: int, lookahead: int) -> list[tuple[int, int, int]]:
    """Autoregressive schedule ``[(win_start, fill_start, fill_end), ...]`` covering frames ``[0, T)``.

    Each step looks at ``[win_start, win_start + window)`` (clipped to ``T``): the ``context`` frames before
    ``fill_start`` are already filled, ``[fill_start, fill_end)`` is filled, the rest is look-ahead. The first
    step also fills its context region; the last one fills up to ``T``.
    """
    if window <= context + lookahead:
        raise ValueError(f"window {window} must exceed context {context} + look-ahead {lookahead}")
    steps = []
    f0 = 0
    while f0 < T:
        a = min(max(0, f0 - context), max(0, T - window))
        f1 = T if a + window >= T else a + window - lookahead
        steps.append((a, f0, f1))
        f0 = f1
    return steps


def pseudo_gap_mask(vis: torch.Tensor, frames: int, pad: torch.Tensor | None = None) -> torch.Tensor:
    """``vis (..., T)`` with ``frames`` more frames hidden on each side of every gap (invisible real frames).

    The frames hidden here are visible, so a fill of the returned mask can be scored on them (``vis & ~out``).
    """
    hid = ~vis if pad is None else (~vis & pad)
    out = vis.clone()
    for s in range(1, int(frames) + 1):
        out[..., :-s] &= ~hid[..., s:]  # frames before a gap
        out[..., s:] &= ~hid[..., :-s]  # frames after a gap
    return out


@torch.no_grad()
def slerp_check(model: "InfillerModule", x6: torch.Tensor, vis: torch.Tensor, frames: int, margin: float,
                **windows: int) -> bool:
    """Whether the network fills this sequence at least about as well as slerp (True: keep the network).

    ``x6 (T, 138)`` 6D pose (visible frames used), ``vis (T,)``. ``frames`` visible frames on each side of
    every gap are hidden and filled by the sliding-window network (prior mean; ``windows``: ``window``,
    ``context``, ``lookahead``) and by slerp; the network is kept where the summed per-frame PA-MPJPE of its
    joints there is at most ``margin`` x slerp's (also where no frame can be hidden).
    """
    ext = pseudo_gap_mask(vis, frames)
    scored = vis & ~ext
    if not bool(scored.any()) or not bool(ext.any()):
        return True
    x = torch.where(ext[:, None], x6, torch.zeros_like(x6))[None]
    net = _fill_windows(model.net, x, ext, mean=True, generator=None, **windows)[0]
    base = slerp_base(make_cond(x6[None], ext[None]))[0]
    j = model.joints(torch.stack([net, base, x6])[:, scored], None)
    e = pa_mpjpe(j[:2], j[2:].expand(2, *j.shape[1:])).sum(-1)
    return bool(e[0] <= float(margin) * e[1])


def _fill_windows(net: "InfillerNet", x6: torch.Tensor, vis: torch.Tensor, *, window: int, context: int,
                  lookahead: int, mean: bool, generator: torch.Generator | None) -> torch.Tensor:
    """The autoregressive sliding-window fill of ``x6 (S, T, 138)`` (zeros on invisible frames) in place."""
    T = x6.shape[1]
    S = x6.shape[0]
    known = vis.clone()
    was_training = net.training
    net.eval()
    try:
        for a, f0, f1 in window_split(T, window, context, lookahead):
            if bool(vis[f0:f1].all()):
                known[f0:f1] = True
                continue
            b = min(a + window, T)
            k = known[a:b].unsqueeze(0).expand(S, -1)
            cond = make_cond(x6[:, a:b], k)
            p = net.prior(cond)
            z = p.mu if mean else p.rsample(generator=generator)
            y = net.decode(z, cond)  # (S, b - a, 138)
            fill = (~vis[f0:f1])[None, :, None]
            x6[:, f0:f1] = torch.where(fill, y[:, f0 - a:f1 - a], x6[:, f0:f1])
            known[f0:f1] = True
    finally:
        net.train(was_training)
    return x6


def _sequence(model: Any, body_pose: Any, vis_mask: Any, window: int | None, context: int | None,
              lookahead: int | None) -> tuple["InfillerNet", torch.Tensor, torch.Tensor, torch.Tensor, dict[str, int]]:
    """``(net, pose (T, 23, 3), vis (T,), x6 (T, 138) zeros on invisible frames, windows)`` of one sequence on the
    model's device; ``windows``: ``window``, ``context``, ``lookahead`` (the model's where None)."""
    net: InfillerNet = model.net if isinstance(model, InfillerModule) else model
    if window is None:
        window = int(model.hparams.window)
    if context is None or lookahead is None:
        if isinstance(model, InfillerModule):
            hc, hl = split_context(window, model.hparams.context_frac, model.hparams.lookahead_frac)
        else:
            hc = hl = int(round(0.2 * window))
        context = hc if context is None else context
        lookahead = hl if lookahead is None else lookahead
    param = next(net.parameters())
    device, dtype = param.device, param.dtype
    pose = torch.as_tensor(np.asarray(body_pose) if not isinstance(body_pose, torch.Tensor) else body_pose)
    pose = pose.to(device=device, dtype=dtype).reshape(-1, NUM_POSE_JOINTS, 3)
    vis = torch.as_tensor(np.asarray(vis_mask) if not isinstance(vis_mask, torch.Tensor) else vis_mask)
    vis = vis.to(device=device).bool().reshape(-1)
    T = pose.shape[0]
    if vis.shape[0] != T:
        raise ValueError(f"infill: vis_mask has {vis.shape[0]} frames, body_pose {T}")
    x6 = aa_to_rot6d(pose).reshape(T, POSE_DIM)
    x6 = torch.where(vis[:, None], x6, torch.zeros_like(x6))
    return net, pose, vis, x6, dict(window=window, context=context, lookahead=lookahead)


@torch.no_grad()
def keeps_network(model: Any, body_pose: Any, vis_mask: Any, *, window: int | None = None,
                  context: int | None = None, lookahead: int | None = None, check_frames: int | None = None,
                  check_margin: float | None = None) -> bool:
    """Whether :func:`infill` fills this sequence with the network (True) or with slerp (False): the check
    against slerp (:func:`slerp_check`) with the model's ``check_frames`` / ``check_margin`` unless given; True
    for a bare net, ``check_frames=0`` or a sequence without a gap. Arguments as :func:`infill`."""
    module = isinstance(model, InfillerModule)
    frames = int(model.hparams.check_frames if module and check_frames is None else check_frames or 0)
    margin = float(model.hparams.check_margin if module and check_margin is None else check_margin or 1.0)
    if frames <= 0 or not module:
        return True
    _, pose, vis, x6, windows = _sequence(model, body_pose, vis_mask, window, context, lookahead)
    if bool(vis.all()) or pose.shape[0] == 0:
        return True
    return slerp_check(model, x6, vis, frames, margin, **windows)


@torch.no_grad()
def infill(model: Any, body_pose: Any, vis_mask: Any, num_samples: int = 1, *, window: int | None = None,
           context: int | None = None, lookahead: int | None = None, mean: bool = False,
           generator: torch.Generator | None = None, seed: int | None = None,
           check_frames: int | None = None, check_margin: float | None = None,
           network: bool | None = None) -> torch.Tensor:
    """Infill the invisible frames of a body-pose sequence of any length.

    Args:
        model: an :class:`InfillerModule` (or its ``InfillerNet``; then ``window``/``context``/``lookahead``
            are required).
        body_pose: axis-angle ``(T, 23, 3)`` (tensor or array; any values on invisible frames).
        vis_mask: ``(T,)`` bool, True = visible.
        num_samples: number of independent samples (each its own autoregressive chain).
        window, context, lookahead: ``h``, ``hc``, ``hl``; default: the model's config
            (``window`` and ``round(0.2 * window)``). ``context = lookahead = 0`` is allowed.
        mean: decode the prior mean instead of sampling (deterministic).
        generator / seed: RNG of the latent samples.
        check_frames, check_margin: the check against slerp (:func:`slerp_check`); default: the model's
            ``check_frames`` / ``check_margin`` (an :class:`InfillerModule`; a bare net is not checked).
            Where the network fails the check, every sample is the slerp of the visible frames.
        network: the check's outcome for this sequence when the caller has it (:func:`keeps_network`; True:
            the network, False: slerp), so that several calls on one sequence run it once; None: run it here.
    Returns:
        ``(num_samples, T, 23, 3)`` axis-angle, float32, on the model's device; visible frames are the input
        values unchanged.
    """
    net, pose, vis, x6, windows = _sequence(model, body_pose, vis_mask, window, context, lookahead)
    T = pose.shape[0]
    S = int(num_samples)
    out = pose.unsqueeze(0).repeat(S, 1, 1, 1)
    if bool(vis.all()) or T == 0:
        return out
    if generator is None and seed is not None:
        generator = torch.Generator(device="cpu").manual_seed(seed)
    if network is None:
        network = keeps_network(model, pose, vis, **windows, check_frames=check_frames, check_margin=check_margin)
    if not network:
        base = slerp_base(make_cond(x6[None], vis[None]))[0]
        filled = rot6d_to_aa(base.reshape(T, NUM_POSE_JOINTS, 6)).unsqueeze(0).expand(S, -1, -1, -1)
        return torch.where(vis[None, :, None, None], out, filled)
    x6 = _fill_windows(net, x6.unsqueeze(0).repeat(S, 1, 1), vis, mean=mean, generator=generator, **windows)
    filled = rot6d_to_aa(x6.reshape(S, T, NUM_POSE_JOINTS, 6))
    return torch.where(vis[None, :, None, None], out, filled)
