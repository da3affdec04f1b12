"""Stage 5, step 1: every kept person's inputs, packed once into one padded ``(P, F)`` batch.

Per person: the estimated body pose and camera-frame root orientation R~ smoothed over visible frames
(``optim.pose_smooth_sigma``, ``optim.root_smooth_sigma``), the body pose infilled (``method.infill``), the
trajectory predicted at the scene's frame rate (``method.trajectory == "predictor"``; the predictor's API
resamples to its 30 fps). Masks: ``exists`` (inside the track) and ``vis`` (seen), see docs/ARCHITECTURE.md.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from ..config.optim import MethodConfig, OptimConfig
from ..geometry import aa_to_matrix, slerp_fill, smooth_rotations
from ..scenes.record import PersonTrack, SceneRecord

__all__ = ["SceneBatch", "prepare_scene", "bridge_occluded_steps"]


@dataclass
class SceneBatch:
    """P kept people over the scene's F frames (float32 tensors; zeros where a person does not exist).

    ``index (P,)`` the person's index in the scene; ``exists``/``vis`` ``(P, F)`` bool; ``body_pose
    (P, F, 23, 3)`` infilled; ``body_joints (P, F, 24, 3)`` root-relative joints with identity root; ``j0
    (P, 3)`` rest pelvis (pelvis = trans + j0); ``kp2d (P, F, 24, 3)`` (NaN -> 0); ``c_pelvis (P, F, 3)``,
    ``c_R (P, F, 3, 3)`` the estimated camera-frame root (identity where it does not exist); ``psi_pred
    (P, F, 10)`` each person's predicted egocentric trajectory in its own world (None: no predictor);
    ``betas`` and ``samples_body_pose`` (``(S, T_k, 23, 3)`` or None) per person over its track.
    """

    index: list[int]
    exists: torch.Tensor
    vis: torch.Tensor
    body_pose: torch.Tensor
    body_joints: torch.Tensor
    j0: torch.Tensor
    kp2d: torch.Tensor
    c_pelvis: torch.Tensor
    c_R: torch.Tensor
    psi_pred: torch.Tensor | None
    betas: list[np.ndarray]
    samples_body_pose: list[np.ndarray | None]

    @property
    def num_people(self) -> int:
        return len(self.index)

    def frames(self, k: int) -> torch.Tensor:
        """Frame indices ``(T_k,)`` of person ``k``'s track."""
        return torch.nonzero(self.exists[k]).squeeze(-1)


def bridge_occluded_steps(psi: torch.Tensor, vis: torch.Tensor, context: int) -> torch.Tensor:
    """``psi (T, 10)`` with its steps dx, dy on the frames where ``vis (T,)`` is False replaced: across each gap
    the mean step over the ``context`` visible frames before it blends linearly into the mean over the
    ``context`` after it (a gap at either end of the track holds the one side; frame 0, the track's placement,
    is kept). A person seen nowhere keeps the predicted steps."""
    out = psi.clone()
    T = int(vis.shape[0])
    seen = torch.nonzero(vis).squeeze(-1)
    if len(seen) == 0:
        return out
    t = 0
    while t < T:
        if bool(vis[t]):
            t += 1
            continue
        a = t
        while t < T and not bool(vis[t]):
            t += 1
        before = seen[(seen < a) & (seen >= 1)][-context:]
        after = seen[seen >= t][:context]
        sides = [psi[f, :2].mean(0) if len(f) else None for f in (before, after)]
        lo = sides[0] if sides[0] is not None else sides[1]
        hi = sides[1] if sides[1] is not None else sides[0]
        if lo is None:
            continue
        w = (torch.arange(a, t, dtype=psi.dtype) - a + 1) / (t - a + 1)
        steps = (1 - w)[:, None] * lo + w[:, None] * hi
        keep = torch.arange(a, t) >= 1
        out[a:t, :2] = torch.where(keep[:, None], steps, psi[a:t, :2])
    return out


def _prepare_person(p: PersonTrack, networks: Any, method: MethodConfig, optim: OptimConfig, fps: float,
                    num_samples: int, seed: int) -> dict[str, Any]:
    """One person's inputs over its track (T frames)."""
    dt = torch.float32
    body = networks.body
    vis = torch.as_tensor(p.vis, dtype=torch.bool)
    pose = smooth_rotations(torch.as_tensor(np.nan_to_num(p.est_body_pose), dtype=dt), vis,
                            float(optim.pose_smooth_sigma))
    betas = torch.as_tensor(p.est_betas, dtype=dt)
    samples = None
    if not bool(vis.any()):
        full = torch.zeros_like(pose)
    elif method.infill == "model":
        from ..models.infiller import infill, keeps_network

        g = torch.Generator().manual_seed(seed)
        net = keeps_network(networks.infiller, pose, vis)  # the check against slerp, once per person
        full = infill(networks.infiller, pose, vis, 1, mean=True, generator=g, network=net)[0]
        if num_samples > 0:
            samples = infill(networks.infiller, pose, vis, num_samples, mean=False, generator=g,
                             network=net).numpy()
    else:
        full = slerp_fill(pose[None], vis[None])[0]
    with torch.no_grad():
        rest = body.rest_joints(betas[None])[0] if betas.numel() else body.rest_joints(None)
        j0 = rest[0].to(dt)
        body_joints = body(full, betas=betas if betas.numel() else None).joints - j0
    c_R = aa_to_matrix(smooth_rotations(torch.as_tensor(np.nan_to_num(p.est_root_orient), dtype=dt)[:, None], vis,
                                        float(optim.root_smooth_sigma))[:, 0])
    c_pelvis = torch.as_tensor(np.nan_to_num(p.est_trans), dtype=dt) + j0
    psi = None
    if method.trajectory == "predictor" and bool(vis.any()):
        from ..models.traj_pred import predict_trajectory

        g = torch.Generator().manual_seed(seed + 1)
        psi = predict_trajectory(networks.traj_pred, full, betas=betas, num_samples=1, mean=True, generator=g,
                                 fps=fps)["psi"][0].to(dt)
        if optim.occluded_step_context > 0:
            psi = bridge_occluded_steps(psi, vis, max(1, round(float(optim.occluded_step_context) * fps)))
    return dict(frames=torch.as_tensor(np.asarray(p.frames)), vis=vis, body_pose=full, betas=betas.numpy(),
                c_R=c_R, c_pelvis=c_pelvis, kp2d=torch.nan_to_num(torch.as_tensor(np.asarray(p.kp2d, np.float32))),
                j0=j0, body_joints=body_joints, psi=psi, samples=samples)


def prepare_scene(scene: SceneRecord, keep: list[int], networks: Any, method: MethodConfig, optim: OptimConfig,
                  num_samples: int, seed: int) -> SceneBatch:
    """The persons ``keep`` of ``scene`` prepared and packed into one :class:`SceneBatch` (person ``i`` seeded
    with ``seed + 100 i``; ``num_samples`` infill samples kept per person, 0: none)."""
    preps = [_prepare_person(scene.persons[i], networks, method, optim, float(scene.fps), num_samples,
                             seed + 100 * i) for i in keep]
    P, F = len(preps), int(scene.num_frames)
    z = lambda *s: torch.zeros(P, F, *s)  # noqa: E731
    exists, vis = torch.zeros(P, F, dtype=torch.bool), torch.zeros(P, F, dtype=torch.bool)
    bp, bj, kp, cpel = z(23, 3), z(24, 3), z(24, 3), z(3)
    cR = torch.eye(3).expand(P, F, 3, 3).clone()
    j0 = torch.zeros(P, 3)
    with_psi = method.trajectory == "predictor" and all(pp["psi"] is not None for pp in preps)
    psi = None
    if with_psi:
        psi = z(10)
        psi[..., 4], psi[..., 7] = 1.0, 1.0  # identity rotation in 6D where a person does not exist
    for k, pp in enumerate(preps):
        f = pp["frames"]
        exists[k, f] = True
        vis[k, f] = pp["vis"]
        bp[k, f] = pp["body_pose"]
        bj[k, f] = pp["body_joints"]
        kp[k, f] = pp["kp2d"]
        cpel[k, f] = pp["c_pelvis"]
        cR[k, f] = pp["c_R"]
        j0[k] = pp["j0"]
        if psi is not None:
            # a track starting at frame s: its first psi is relative to the world origin, and the zero
            # padding before it accumulates to exactly that origin
            psi[k, f] = pp["psi"]
    return SceneBatch(index=list(keep), exists=exists, vis=vis, body_pose=bp, body_joints=bj, j0=j0, kp2d=kp,
                      c_pelvis=cpel, c_R=cR, psi_pred=psi, betas=[pp["betas"] for pp in preps],
                      samples_body_pose=[pp["samples"] for pp in preps])
