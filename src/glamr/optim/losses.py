"""Loss terms of the global optimization (SPEC section 5), each a small function of named tensors.

Shapes: P people, F frames, J = 24 joints. Masks are bool; every term is a mean over its valid entries
(0 when there are none), so weights keep their meaning whatever the number of people and frames.
"""
from __future__ import annotations

import torch

from ..geometry import invert, matrix_to_rot6d, project

__all__ = [
    "masked_mean",
    "geman_mcclure",
    "reprojection_loss",
    "camera_frame_loss",
    "trajectory_regularizer",
    "camera_smoothness",
    "camera_motion_loss",
    "chain_prefix",
    "chain_windows",
    "camera_chain_loss",
    "penetration_loss",
    "PSI_WEIGHTS_PAPER",
]

#: w_psi of the paper for (dx, dy, z, dphi, eta) — eta's weight applies to each of its 6 numbers.
PSI_WEIGHTS_PAPER = (3.0, 10.0, 10000.0, 5.0, 10000.0)


def masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of ``x`` over entries where ``mask`` (broadcast to ``x``) is true; 0 if none."""
    m = mask.to(x.dtype).expand_as(x)
    return (x * m).sum() / m.sum().clamp(min=1.0)


def geman_mcclure(sq: torch.Tensor, sigma: float) -> torch.Tensor:
    """Robust penalty of squared residuals: ``sigma^2 * e^2 / (sigma^2 + e^2)`` (quadratic near 0, bounded)."""
    s2 = sigma * sigma
    return s2 * sq / (s2 + sq)


def reprojection_loss(
    w_joints: torch.Tensor,
    T_w2c: torch.Tensor,
    K: torch.Tensor,
    kp2d: torch.Tensor,
    vis: torch.Tensor,
    sigma: float,
) -> torch.Tensor:
    """L2D: confidence-weighted robust reprojection error (pixels^2) on visible frames.

    Args:
        w_joints: world joints ``(P, F, J, 3)``; T_w2c: ``(F, 4, 4)``; K: ``(3, 3)``;
        kp2d: ``(P, F, J, 3)`` pixels + confidence; vis: ``(P, F)``.
    """
    R, t = T_w2c[:, :3, :3], T_w2c[:, :3, 3]
    c_joints = torch.einsum("fij,pfkj->pfki", R, w_joints) + t[None, :, None, :]
    uv = project(c_joints, K)
    conf = torch.nan_to_num(kp2d[..., 2], nan=0.0).clamp(min=0.0)
    target = torch.nan_to_num(kp2d[..., :2], nan=0.0)
    sq = (uv - target).square().sum(-1)
    in_front = c_joints[..., 2] > 1e-2
    w = conf * (vis[..., None] & in_front).to(conf.dtype)
    return (geman_mcclure(sq, sigma) * w).sum() / w.sum().clamp(min=1e-6)


def camera_frame_loss(
    w_pelvis: torch.Tensor,
    w_R: torch.Tensor,
    T_w2c: torch.Tensor,
    est_c_pelvis: torch.Tensor,
    est_c_R: torch.Tensor,
    vis: torch.Tensor,
    rot_weight: float,
    depth_weight: float,
) -> torch.Tensor:
    """Ltraj: the global root mapped into the camera must match the estimator's camera-frame root.

    ``w_pelvis`` ``(P, F, 3)``, ``w_R`` ``(P, F, 3, 3)``, estimates ``(P, F, 3)`` / ``(P, F, 3, 3)``.
    Squared translation error (m^2) — its component along the camera's optical axis (depth, where monocular
    estimates are least reliable and the 2D keypoints already constrain scale) weighted by ``depth_weight``
    — plus ``rot_weight`` times the squared 6D difference of orientations.
    """
    R, t = T_w2c[:, :3, :3], T_w2c[:, :3, 3]
    c_pelvis = torch.einsum("fij,pfj->pfi", R, w_pelvis) + t[None]
    c_R = R[None] @ w_R
    est = torch.nan_to_num(est_c_pelvis)
    d = c_pelvis - est
    e_t = d[..., :2].square().sum(-1) + depth_weight * d[..., 2].square()
    e_r = (matrix_to_rot6d(c_R) - matrix_to_rot6d(torch.nan_to_num(est_c_R))).square().sum(-1)
    return masked_mean(e_t + rot_weight * e_r, vis)


def trajectory_regularizer(
    psi: torch.Tensor, psi_hat: torch.Tensor, exists: torch.Tensor, weights: tuple[float, ...] = PSI_WEIGHTS_PAPER,
    still_gain: float = 0.0, still_step: float = 0.01, step_factor: torch.Tensor | None = None,
) -> torch.Tensor:
    """Lreg: ``sum_k w_k (psi - psi_hat)_k^2`` per frame, mean over existing frames. ``psi`` ``(P, F, 10)``.

    ``step_factor (P, F)``: a per-frame factor of the step weights (dx, dy, dphi), e.g. lower where the person
    is not seen (None: 1 everywhere).

    ``still_gain > 0``: a frame's step weights (dx, dy) are multiplied by ``1 + still_gain * exp(-|step_hat| /
    still_step)`` (``|step_hat|`` the predicted step's length, m per frame): the predictor's steps are surest
    where it sees the body stand, so a person it reads as standing keeps still unless the data insist, and the
    disagreement of people seen together moves the walkers and the camera instead. 0: the paper's Lreg.
    """
    w = psi.new_tensor([weights[0], weights[1], weights[2], weights[3]] + [weights[4]] * 6)
    d = psi - psi_hat
    d = torch.cat([d[..., :3], torch.atan2(torch.sin(d[..., 3:4]), torch.cos(d[..., 3:4])), d[..., 4:]], dim=-1)
    e = d.square() * w
    if still_gain > 0:
        gain = 1.0 + still_gain * torch.exp(-psi_hat[..., :2].norm(dim=-1) / still_step)
        e = torch.cat([e[..., :2] * gain[..., None], e[..., 2:]], dim=-1)
    if step_factor is not None:
        step = torch.zeros(e.shape[-1], dtype=torch.bool, device=e.device)
        step[[0, 1, 3]] = True
        e = torch.where(step, e * step_factor[..., None].to(e.dtype), e)
    return masked_mean(e.sum(-1), exists)


def camera_smoothness(T_c2w: torch.Tensor) -> torch.Tensor:
    """Lcam: squared frame-to-frame differences (velocity) of camera position and 6D rotation."""
    x = torch.cat([T_c2w[:, :3, 3], matrix_to_rot6d(T_c2w[:, :3, :3])], dim=-1)
    if x.shape[0] < 2:
        return x.new_zeros(())
    x = x[1:] - x[:-1]
    return x.square().sum(-1).mean()


def camera_motion_loss(T_c2w: torch.Tensor, cam_rel: torch.Tensor, weight: torch.Tensor,
                       rot_weight: float = 1.0) -> torch.Tensor:
    """Lvo: the cameras' frame-to-frame motion against a measured one (visual odometry, :mod:`glamr.video`).

    ``T_c2w`` ``(F, 4, 4)``; ``cam_rel`` ``(F-1, 4, 4)`` measured ``T_{c_{t+1} <- c_t}``; ``weight (F-1,)``
    (0 = not measured). Per step: squared translation error (m) + ``rot_weight`` x squared Frobenius error of
    the rotation; weighted mean over the steps.
    """
    if T_c2w.shape[0] < 2:
        return T_c2w.new_zeros(())
    step = invert(T_c2w[1:]) @ T_c2w[:-1]  # maps camera t coordinates to camera t+1
    e_t = (step[:, :3, 3] - cam_rel[:, :3, 3]).square().sum(-1)
    e_r = (step[:, :3, :3] - cam_rel[:, :3, :3]).square().sum((-1, -2))
    w = weight.to(T_c2w.dtype)
    return ((e_t + rot_weight * e_r) * w).sum() / w.sum().clamp(min=1e-9)


def chain_prefix(cam_rel: torch.Tensor) -> torch.Tensor:
    """``M (F, 4, 4)`` float64: ``M_t = T_{c_t <- c_0}``, the steps ``cam_rel (F-1, 4, 4)`` chained from frame 0
    (an inclusive scan by doubling: log2 F batched products, no loop over frames)."""
    M = torch.cat([torch.eye(4, dtype=torch.float64)[None], cam_rel.to(torch.float64)])
    d = 1
    while d < M.shape[0]:
        M = torch.cat([M[:d], M[d:] @ M[:-d]])
        d *= 2
    return M


def chain_windows(cam_rel: torch.Tensor, weight: torch.Tensor, spans) -> list[tuple[int, torch.Tensor, torch.Tensor]]:
    """The measured camera motion over windows: ``[(k, rel (F-k, 4, 4), w (F-k,))]`` per span ``k``.

    ``rel[s]`` is ``T_{c_{s+k} <- c_s}``, the product of the measured steps ``cam_rel (F-1, 4, 4)`` from frame
    ``s`` to ``s+k`` (prefix products by doubling, in float64, then ``M_{s+k} M_s^-1``); ``w[s]`` the
    smallest step weight inside the window (0: a step in it is unmeasured, the window is not scored). Spans
    of ``F`` frames or more are clipped to ``F-1`` (the whole clip); duplicates are dropped.
    """
    n = int(cam_rel.shape[0])
    if n < 1:
        return []
    M = chain_prefix(cam_rel)
    out = []
    for k in sorted({min(int(k), n) for k in spans}):
        rel = (M[k:] @ invert(M[:-k])).to(cam_rel.dtype)
        out.append((k, rel, weight.to(cam_rel.dtype).unfold(0, k, 1).amin(-1)))
    return out


def camera_chain_loss(T_c2w: torch.Tensor, windows: list[tuple[int, torch.Tensor, torch.Tensor]],
                      rot_weight: float = 1.0) -> torch.Tensor:
    """Lvo_chain: the cameras' relative pose over windows of k frames against the measured steps chained over
    the same window (:func:`chain_windows`), so that a slow drift, small in every step, cannot accumulate.

    Per window: squared translation error (m) + ``rot_weight`` x squared Frobenius error of the rotation,
    weighted mean over the window's positions, divided by k (the variance of a chain of k independent step
    errors grows like k); summed over the spans.
    """
    total = T_c2w.new_zeros(())
    for k, rel, w in windows:
        if k >= T_c2w.shape[0]:
            continue
        cam = invert(T_c2w[k:]) @ T_c2w[:-k]  # maps camera s coordinates to camera s+k
        e_t = (cam[:, :3, 3] - rel[:, :3, 3]).square().sum(-1)
        e_r = (cam[:, :3, :3] - rel[:, :3, :3]).square().sum((-1, -2))
        total = total + ((e_t + rot_weight * e_r) * w).sum() / w.sum().clamp(min=1e-9) / k
    return total


def penetration_loss(
    w_joints: torch.Tensor, exists: torch.Tensor, radii: torch.Tensor, chunk: int = 512
) -> torch.Tensor:
    """Lpen: squared overlap of body volumes (spheres on joints and bone midpoints) between every pair.

    ``w_joints`` ``(P, F, N, 3)`` sphere centres, ``radii`` ``(N,)`` metres, ``exists`` ``(P, F)``.
    Returns 0 for fewer than two people. Mean over frames where both people of a pair exist.
    """
    P = w_joints.shape[0]
    if P < 2:
        return w_joints.new_zeros(())
    ii, jj = torch.triu_indices(P, P, offset=1, device=w_joints.device)
    both = exists[ii] & exists[jj]  # (Q, F)
    with torch.no_grad():
        # broad phase: bounding sphere of each body around its first centre (the pelvis)
        centre = w_joints[..., 0, :]
        reach = ((w_joints - centre[..., None, :]).norm(dim=-1) + radii).amax(-1)  # (P, F)
        near = (centre[ii] - centre[jj]).norm(dim=-1) < reach[ii] + reach[jj]
        q, f = torch.nonzero(both & near, as_tuple=True)
    if q.numel() == 0:
        return w_joints.new_zeros(())
    rr = radii[:, None] + radii[None, :]
    total = w_joints.new_zeros(())
    for s in range(0, q.numel(), chunk):  # narrow phase in chunks of candidate (pair, frame)s
        qs, fs = q[s:s + chunk], f[s:s + chunk]
        d = torch.cdist(w_joints[ii[qs], fs], w_joints[jj[qs], fs])
        total = total + torch.relu(rr - d).square().sum()
    return total / both.sum().clamp(min=1)
