"""Inference API of the trajectory predictor (:func:`predict_trajectory`, at any frame rate) and its
whole-sequence evaluation (:func:`evaluate_sequences`, :func:`format_table`).

The predictor works at the canonical 30 fps (its per-frame steps mean 1/30 s): ``predict_trajectory(...,
fps=f)`` resamples a motion filmed at ``f`` fps to 30 fps (slerp), predicts, and resamples the global
trajectory back to the frame times.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import torch

from ..data.resample import CANONICAL_FPS, resample_times
from ..geometry import PSI_DIM, aa_to_matrix, ego_to_global, global_to_ego, matrix_to_aa, slerp_rotvec
from .baselines import standing_still, walk_straight
from .metrics import TURN_THRESHOLD_DEG, root_errors

__all__ = ["predict_trajectory", "evaluate_sequences", "format_table"]


@torch.no_grad()
def evaluate_sequences(model: Any, arrays: Any, max_frames: int | None = None) -> dict[str, dict[str, float]]:
    """Errors over whole sequences of a prepared split (``glamr.data.cache.MotionArrays``), frame-weighted.

    Rows: ``model`` (prior mean), ``still``, ``straight``; columns as :func:`glamr.models.metrics.root_errors`.
    """
    from .traj_pred import canonicalize

    sums: dict[str, dict[str, float]] = {r: {} for r in ("model", "still", "straight")}
    total = 0.0
    dev = next(model.net.parameters()).device
    for i in range(arrays.num_sequences):
        a, b = int(arrays.offsets[i]), int(arrays.offsets[i + 1])
        if max_frames:
            b = min(b, a + max_frames)
        if b - a < 2:
            continue
        as_t = lambda x: torch.as_tensor(np.asarray(x[a:b]), dtype=torch.float32, device=dev)[None]  # noqa: E731
        gt_t, gt_R = canonicalize(as_t(arrays.trans), aa_to_matrix(as_t(arrays.root_orient)))
        betas = torch.as_tensor(np.asarray(arrays.betas[i]), dtype=torch.float32, device=dev)
        pred = predict_trajectory(model, as_t(arrays.body_pose)[0], betas=betas, mean=True)
        rows = {"model": root_errors(pred["trans"], pred["R"], gt_t, gt_R),
                "still": root_errors(*standing_still(gt_t, gt_R), gt_t, gt_R),
                "straight": root_errors(*walk_straight(gt_t, gt_R), gt_t, gt_R)}
        n = float(b - a)
        total += n
        for r, errs in rows.items():
            for e, v in errs.items():
                sums[r][e] = sums[r].get(e, 0.0) + float(v.reshape(-1)[0]) * n
    return {r: {e: v / max(total, 1.0) for e, v in errs.items()} for r, errs in sums.items()}


def format_table(table: dict[str, dict[str, float]], window: int, num_samples: int, title: str | None = None,
                 turning: int | None = None) -> str:
    """The predictor's evaluation table; the speed-ratio and turn columns when ``table`` has them, ``turning``
    the number of turning windows they were computed on."""
    names = {"model": "CVAE (prior mean)", "recon": "CVAE reconstruction (posterior)",
             "best": f"CVAE best-of-{num_samples}", "still": "baseline: standing still",
             "straight": "baseline: straight at mean speed", "odometry": "baseline: the feet's odometry"}
    head = title or f"Root trajectory errors over {window}-frame windows (aligned at frame 0)"
    table = {r: e for r, e in table.items() if e}
    path = all("speed_ratio" in e for e in table.values())
    cols = f"{'':<34}{'mean pos (m)':>13}{'final pos (m)':>14}{'heading (deg)':>14}{'height (m)':>11}"
    if path:
        cols += f"{'speed ratio':>12}{'turn sign':>10}{'turn err (deg)':>15}"
        head += f"; turn columns over {turning if turning is not None else '?'} window(s) turning > {TURN_THRESHOLD_DEG:g} deg"
    lines = [head, cols]
    for r, e in table.items():
        line = (f"{names.get(r, r):<34}{e['pos']:13.3f}{e['final_pos']:14.3f}{e['heading_deg']:14.2f}"
                f"{e['height']:11.3f}")
        if path:
            line += f"{e['speed_ratio']:12.3f}{e['turn_sign_acc']:10.2f}{e['turn_err_deg']:15.1f}"
        lines.append(line)
    return "\n".join(lines)


@torch.no_grad()
def predict_trajectory(model: Any, body_pose: Any, betas: Any = None, num_samples: int = 1, *,
                       mean: bool = False, generator: torch.Generator | None = None,
                       seed: int | None = None, fps: float | None = None) -> dict[str, torch.Tensor]:
    """Predict global trajectories from body motion alone.

    Args:
        model: a :class:`TrajPredModule`.
        body_pose: axis-angle ``(T, 23, 3)`` or a batch ``(B, T, 23, 3)`` (e.g. several infilled samples).
        betas: shape vector ``(K,)`` or ``(B, K)`` of the body model (None: mean shape).
        num_samples: latent samples per input; ``mean=True`` decodes the prior mean (then 1 sample).
        fps: the frame rate of ``body_pose`` (None: the predictor's 30 fps); another rate is resampled to
            30 fps and the prediction back to the frame times (one ``(T, 23, 3)`` motion, ``mean=True``).
    Returns:
        dict with ``psi (S, [B,] T, 10)``, ``trans (S, [B,] T, 3)``, ``root_orient`` (axis-angle, same
        leading shape) and ``R`` (rotation matrices); each trajectory starts at the origin with heading 0.
    """
    if fps is not None and abs(float(fps) - CANONICAL_FPS) >= 0.01 * CANONICAL_FPS and len(body_pose) >= 2:
        return _predict_resampled(model, body_pose, betas, float(fps), mean=mean, generator=generator)
    from .baselines import foot_rotations
    from .traj_pred import DPHI, NUM_JOINTS, make_cond

    param = next(model.net.parameters())
    pose = torch.as_tensor(np.asarray(body_pose) if not isinstance(body_pose, torch.Tensor) else body_pose)
    pose = pose.to(device=param.device, dtype=param.dtype)
    single = pose.dim() == 3
    if single:
        pose = pose[None]
    if betas is not None:
        betas = torch.as_tensor(np.asarray(betas) if not isinstance(betas, torch.Tensor) else betas)
        betas = betas.to(device=param.device, dtype=param.dtype)
        betas = betas.reshape(-1, betas.shape[-1]).expand(pose.shape[0], -1)[:, None]
    B, T = pose.shape[:2]
    if generator is None and seed is not None:
        generator = torch.Generator(device="cpu").manual_seed(seed)
    was_training = model.net.training
    model.net.eval()
    try:
        joints = model.body(pose, betas=betas).joints  # (B, T, 24, 3), no root rotation / translation
        rest = model.body.rest_joints(None if betas is None else betas[:, 0]).to(joints.dtype)
        cond = make_cond(joints, rest.reshape(-1, NUM_JOINTS, 3),
                         foot_rots=foot_rotations(pose) if getattr(model.net, "odometry", False) else None)
        S = 1 if mean else int(num_samples)
        psi = model.net.sample(cond, S, generator=generator, mean=mean).reshape(S, B, T, PSI_DIM)
        psi = model.net.denormalize(psi)
        psi[..., 0, [0, 1, DPHI]] = 0.0
    finally:
        model.net.train(was_training)
    trans, R = ego_to_global(psi)
    out = {"psi": psi, "trans": trans, "R": R, "root_orient": matrix_to_aa(R)}
    if single:
        out = {k: v[:, 0] for k, v in out.items()}
    return out


def _predict_resampled(model: Any, body_pose: torch.Tensor, betas: Any, fps: float, *, mean: bool,
                       generator: torch.Generator | None) -> dict[str, torch.Tensor]:
    """:func:`predict_trajectory` of one motion ``(T, 23, 3)`` filmed at ``fps`` != 30 (one sample)."""
    from ..data.record import MotionSequence
    from ..data.resample import resample_sequence

    if not mean or torch.as_tensor(body_pose).dim() != 3:
        raise ValueError(f"predict_trajectory(fps={fps}): another frame rate than 30 fps takes one (T, 23, 3) "
                         "motion and mean=True")
    T = int(body_pose.shape[0])
    z = np.zeros((T, 3), np.float32)
    b = np.zeros(0, np.float32) if betas is None else torch.as_tensor(betas).numpy()
    seq = resample_sequence(MotionSequence(name="", source="", fps=fps, root_orient=z,
                                           body_pose=torch.as_tensor(body_pose).numpy(), trans=z, betas=b))
    pose30 = torch.as_tensor(seq.body_pose, dtype=torch.as_tensor(body_pose).dtype)
    psi30 = predict_trajectory(model, pose30, betas=betas, num_samples=1, mean=True, generator=generator)["psi"][0]
    trans30, R30 = ego_to_global(psi30.double())
    i0, alpha = resample_times(psi30.shape[0], CANONICAL_FPS, fps)
    keep = np.arange(T).clip(max=len(i0) - 1)  # the last frame(s) past the 30 fps samples: hold
    i0, alpha = i0[keep], torch.as_tensor(alpha[keep])
    i1 = np.minimum(i0 + 1, psi30.shape[0] - 1)
    trans = trans30[i0] * (1 - alpha)[:, None] + trans30[i1] * alpha[:, None]
    R = aa_to_matrix(slerp_rotvec(matrix_to_aa(R30[i0]), matrix_to_aa(R30[i1]), alpha))
    psi = global_to_ego(trans, R).to(psi30.dtype)[None]
    trans, R = ego_to_global(psi)
    return {"psi": psi, "trans": trans, "R": R, "root_orient": matrix_to_aa(R)}
