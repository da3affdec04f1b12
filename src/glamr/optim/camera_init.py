"""Camera initialisation (supplementary Eq. 1) and placing every person's predicted trajectory in one world.

A person's pose is the 4x4 ``P = [R_root | pelvis]`` (SMPL rotates the body about the pelvis). With the
predicted world pose ``P_global`` and the estimator's camera-frame pose ``P_cam`` of the same frame, a
camera-to-world transform satisfies ``P_global = C P_cam``; Eq. 1 averages ``P_global P_cam^-1`` over the
visible people of a frame and projects it onto a rigid transform (Omega). Frames with nobody visible take
the camera of the most recent frame that had someone (frames before the first such frame, the first one).

Every person's trajectory predictor works in its own world (its first frame at the origin). Before Eq. 1
the people are placed in the frame of a reference person (the most visible one) by the yaw rotation and
ground-plane translation that best agree with the reference's implied cameras on frames they share (or the
nearest frames where the reference is visible).
"""
from __future__ import annotations

import math

import roma
import torch

from ..geometry import compose, invert, make_transform, nearest_visible, omega, quat_slerp, rot_z

__all__ = ["chain_cameras", "pose_matrix", "implied_cameras", "fill_camera_gaps", "interpolate_camera_gaps",
           "init_cameras", "placement_to_reference", "consensus_cameras", "drift_corrected"]


def pose_matrix(R: torch.Tensor, pelvis: torch.Tensor) -> torch.Tensor:
    """``(..., 4, 4)`` person pose from root orientation ``(..., 3, 3)`` and pelvis position ``(..., 3)``."""
    return make_transform(R, pelvis)


def implied_cameras(P_global: torch.Tensor, P_cam: torch.Tensor) -> torch.Tensor:
    """Per person and frame the camera-to-world transform ``P_global P_cam^-1`` ``(..., 4, 4)``."""
    return compose(P_global, invert(P_cam))


def fill_camera_gaps(C: torch.Tensor, has: torch.Tensor) -> torch.Tensor:
    """Frames without a camera (``has`` false) copy the most recent frame that had one.

    ``C`` ``(F, 4, 4)``, ``has`` ``(F,)``. Leading frames before the first valid one copy the first valid.
    If no frame is valid, the identity is returned everywhere.
    """
    F = C.shape[0]
    if not bool(has.any()):
        return torch.eye(4, dtype=C.dtype, device=C.device).expand(F, 4, 4).clone()
    prev, _ = nearest_visible(has)
    first = int(torch.nonzero(has)[0])
    return C[torch.where(prev < 0, torch.full_like(prev, first), prev)]


def interpolate_camera_gaps(C: torch.Tensor, has: torch.Tensor) -> torch.Tensor:
    """Frames without a camera between two that have one get the interpolation of those two (slerp of the
    rotation, linear position of the camera centre); leading and trailing gaps copy the nearest camera.

    For a first-order smoothness term this is the exact minimiser over the gap frames, which no data term
    constrains. ``C`` ``(F, 4, 4)`` camera-to-world, ``has`` ``(F,)``.
    """
    F = C.shape[0]
    if not bool(has.any()):
        return fill_camera_gaps(C, has)
    idx = torch.arange(F, device=C.device)
    prev, nxt = nearest_visible(has)
    first, last = int(idx[has][0]), int(idx[has][-1])
    prev = torch.where(prev < 0, torch.full_like(prev, first), prev)
    nxt = torch.where(nxt >= F, torch.full_like(nxt, last), nxt)
    w = torch.where(nxt > prev, (idx - prev).to(C.dtype) / (nxt - prev).clamp(min=1).to(C.dtype),
                    torch.zeros(F, dtype=C.dtype, device=C.device))
    q0, q1 = roma.rotmat_to_unitquat(C[prev, :3, :3]), roma.rotmat_to_unitquat(C[nxt, :3, :3])
    R = roma.unitquat_to_rotmat(quat_slerp(q0, q1, w))
    t = C[prev, :3, 3] * (1 - w)[:, None] + C[nxt, :3, 3] * w[:, None]
    out = make_transform(R, t)
    return torch.where(has[:, None, None], C, out)


def init_cameras(C_implied: torch.Tensor, vis: torch.Tensor, gaps: str) -> torch.Tensor:
    """Eq. 1: ``C_t = Omega(mean over visible people of C_implied)``. ``C_implied`` ``(P, F, 4, 4)``.

    Frames with nobody visible: ``gaps="copy"`` takes the most recent camera (the seed's rule),
    ``"interpolate"`` interpolates between the cameras around the gap (see :func:`interpolate_camera_gaps`).
    """
    w = vis.to(C_implied.dtype)  # (P, F)
    n = w.sum(0)
    avg = (C_implied * w[..., None, None]).sum(0) / n.clamp(min=1.0)[:, None, None]
    C = omega(torch.where((n > 0)[:, None, None], avg, torch.eye(4, dtype=avg.dtype, device=avg.device)))
    if gaps == "interpolate":
        return interpolate_camera_gaps(C, n > 0)
    if gaps != "copy":
        raise ValueError(f"camera gaps: {gaps!r} is neither 'copy' nor 'interpolate'")
    return fill_camera_gaps(C, n > 0)


def placement_to_reference(
    C_person: torch.Tensor, vis_person: torch.Tensor, C_ref: torch.Tensor, vis_ref: torch.Tensor,
    tau: float = 3.0,
) -> torch.Tensor:
    """Yaw + ground-plane transform ``A`` ``(4, 4)`` that maps a person's world into the reference's world.

    ``C_person``/``C_ref`` ``(F, 4, 4)`` implied cameras, with visibility ``(F,)``. For each frame where the
    person is visible, the reference camera of the nearest frame where the reference is visible is used,
    weighted by ``exp(-gap / tau)`` (``gap`` frames to that nearest frame): frames both see count fully, and
    when the two are never visible together the frames closest in time decide (the camera moves little over
    a few frames, much over seconds). ``A`` is the z-rotation and xy translation closest to the weighted
    average of ``C_ref C_person^-1``.
    """
    F = C_person.shape[0]
    dtype, device = C_person.dtype, C_person.device
    if not bool(vis_person.any()) or not bool(vis_ref.any()):
        return torch.eye(4, dtype=dtype, device=device)
    idx = torch.arange(F, device=device)
    ref_idx = idx[vis_ref]
    dist = (idx[:, None] - ref_idx[None, :]).abs()
    nearest = ref_idx[dist.argmin(dim=1)]  # (F,)
    gap = dist.amin(dim=1)[vis_person].to(dtype)
    w = torch.exp(-(gap - gap.min()) / tau)
    w = (w / w.sum())[:, None]
    M = compose(C_ref[nearest], invert(C_person))[vis_person]  # (n, 4, 4)
    # closest yaw to the mean rotation: maximise trace(Rz^T Rbar) over the z rotation
    Rbar = (M[:, :3, :3] * w[..., None]).sum(0)
    yaw = torch.atan2(Rbar[1, 0] - Rbar[0, 1], Rbar[0, 0] + Rbar[1, 1])
    Rz = rot_z(yaw)
    # translation: A x = Rz x + t must carry the person-world camera centres onto the reference's
    cam_pos = C_person[vis_person][:, :3, 3]
    target = C_ref[nearest][vis_person][:, :3, 3]
    t = ((target - cam_pos @ Rz.T) * w).sum(0)
    t = torch.cat([t[:2], t.new_zeros(1)])
    return make_transform(Rz, t)


def chain_cameras(T_c2w: torch.Tensor, cam_rel: torch.Tensor, cam_rel_w: torch.Tensor, anchor: int = 0
                  ) -> torch.Tensor:
    """Cameras ``(F, 4, 4)`` (camera -> world, torch) that follow the measured motion ``cam_rel`` from frame
    ``anchor`` on and back from it; steps with weight 0 keep the motion between the given ``T_c2w``."""
    F = T_c2w.shape[0]
    out = T_c2w.clone()
    meas = cam_rel_w > 0
    for t in range(anchor, F - 1):  # forward: c2w_{t+1} = c2w_t @ inv(T_{t+1<-t})
        step = invert(cam_rel[t]) if meas[t] else invert(T_c2w[t]) @ T_c2w[t + 1]
        out[t + 1] = out[t] @ step
    for t in range(anchor - 1, -1, -1):  # backward: c2w_t = c2w_{t+1} @ T_{t+1<-t}
        step = cam_rel[t] if meas[t] else invert(T_c2w[t + 1]) @ T_c2w[t]
        out[t] = out[t + 1] @ step
    return out


#: Scales of the consensus cameras' least squares (:func:`consensus_cameras`), per frame at 30 fps: how far an
#: implied camera's yaw (rad) and centre (m) scatter about the camera's (the estimator's per-frame orientation
#: and depth error); the camera's frame-to-frame change of yaw and centre; and the frame-to-frame change of one
#: person's placement error (the predictor's heading and position drift).
CONSENSUS_SIGMA = {"yaw": 0.1, "pos": 0.3, "cam_yaw": 0.01, "cam_pos": 0.05, "drift_yaw": 0.01, "drift_pos": 0.01}


def _smooth_split(obs: list[tuple[torch.Tensor, torch.Tensor]], F: int, s_obs: float, s_cam: float,
                  s_drift: float) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """Least squares ``x (F, D)`` (float64): per person, observations ``y (n, D)`` on frames ``f (n,)`` of
    ``x_t + a_t`` with that person's own offset ``a`` (over the span of ``f``); ``x`` and every ``a`` penalised on
    their first differences (scales ``s_cam``, ``s_drift``), every ``a`` weakly towards zero (which fixes the
    constant split between the camera and the offsets). Returns ``x`` and each person's offsets ``(span, D)``
    (frames ``f[0]`` to ``f[-1]``)."""
    import numpy as np
    import scipy.sparse as sp
    from scipy.sparse.linalg import spsolve

    D = obs[0][1].shape[-1] if obs else 1
    rows: list[int] = []
    cols: list[int] = []
    vals: list[float] = []
    rhs: list[np.ndarray] = []
    zero = np.zeros(D)

    def add(entries, b):
        for c, v in entries:
            rows.append(len(rhs)), cols.append(c), vals.append(v)
        rhs.append(b)

    def smooth(base: int, lo: int, hi: int, scale: float):
        for t in range(lo, hi):
            add([(base + t, -1 / scale), (base + t + 1, 1 / scale)], zero)

    smooth(0, 0, F - 1, s_cam)
    n_var = F
    for f, y in obs:
        lo, hi = int(f[0]), int(f[-1])
        base = n_var - lo  # the offset of frame t is variable base + t
        n_var += hi - lo + 1
        for t, v in zip(f.tolist(), y.double().numpy()):
            add([(t, 1 / s_obs), (base + t, 1 / s_obs)], v / s_obs)
        smooth(base, lo, hi, s_drift)
        for t in range(lo, hi + 1):
            add([(base + t, 1e-3 / s_obs)], zero)
    A = sp.csr_matrix((vals, (rows, cols)), shape=(len(rhs), n_var))
    x = torch.as_tensor(np.asarray(spsolve((A.T @ A).tocsc(), A.T @ np.stack(rhs))).reshape(n_var, D))
    offsets, base = [], F
    for f, _ in obs:
        n = int(f[-1]) - int(f[0]) + 1
        offsets.append(x[base: base + n])
        base += n
    return x[:F], offsets


def _yaw_observations(C_implied: torch.Tensor, vis: torch.Tensor, C_eq1: torch.Tensor
                      ) -> tuple[torch.Tensor, list[int], list[tuple[torch.Tensor, torch.Tensor]]]:
    """The tilt ``(F, 3, 3)`` of Eq. 1's cameras (their rotation less the yaw about world z), the people seen at
    all, and for each of them the yaw of their implied cameras on their visible frames ``(f (n,), yaw (n, 1))``,
    unwrapped onto the branch of Eq. 1's yaw."""
    import numpy as np

    axis = lambda R: torch.atan2(R[..., 1, 2], R[..., 0, 2])  # noqa: E731  heading of the optical axis
    yaw_eq1 = axis(C_eq1[:, :3, :3].double())
    tilt = rot_z(-yaw_eq1) @ C_eq1[:, :3, :3].double()
    ref_yaw = torch.as_tensor(np.unwrap(yaw_eq1.numpy()))
    seen, obs = [], []
    for k in range(vis.shape[0]):
        f = torch.nonzero(vis[k]).squeeze(-1)
        if len(f) == 0:
            continue
        y = torch.as_tensor(np.unwrap(axis(C_implied[k, f, :3, :3].double()).numpy()))
        y = y + 2 * math.pi * torch.round((ref_yaw[f[0]] - y[0]) / (2 * math.pi))
        seen.append(k), obs.append((f, y[:, None]))
    return tilt, seen, obs


def _centre_observations(seen: list[int], obs: list[tuple[torch.Tensor, torch.Tensor]], R: torch.Tensor,
                         P_global: torch.Tensor, P_cam: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """Per person seen, the camera centres ``(n, 3)`` its world pose implies on its visible frames with the
    camera rotations ``R`` ``(F, 3, 3)``."""
    out = []
    for k, (f, _) in zip(seen, obs):
        out.append((f, P_global[k, f, :3, 3].double() - (R[f] @ P_cam[k, f, :3, 3].double()[..., None])[..., 0]))
    return out


def consensus_cameras(C_implied: torch.Tensor, vis: torch.Tensor, P_global: torch.Tensor, P_cam: torch.Tensor,
                      C_eq1: torch.Tensor) -> torch.Tensor:
    """Cameras ``(F, 4, 4)`` (c2w) that every person's implied camera agrees with up to a slowly drifting
    placement error of that person: Eq. 1's average jumps where the set of visible people changes, by the
    people's disagreement (each person's predicted path drifts in its own way); here the disagreement is taken
    by per-person offsets that change slowly, the camera moves smoothly through the change.

    Yaw first (about world z, the tilt kept from ``C_eq1``, Eq. 1's average), then the camera centres given those
    rotations, each as a sparse least squares (:func:`_smooth_split`, scales :data:`CONSENSUS_SIGMA`); frames
    where nobody is seen follow the smoothness alone (linear between the frames around them). A motion that
    every visible person's implied camera shares is split between the camera and the offsets by the scales.
    ``C_implied``, ``P_global``, ``P_cam`` ``(P, F, 4, 4)``, ``vis`` ``(P, F)``.
    """
    S = CONSENSUS_SIGMA
    F = vis.shape[1]
    if not bool(vis.any()):
        return C_eq1
    tilt, seen, obs = _yaw_observations(C_implied, vis, C_eq1)
    theta = _smooth_split(obs, F, S["yaw"], S["cam_yaw"], S["drift_yaw"])[0][:, 0]
    R = rot_z(theta) @ tilt
    pos = _smooth_split(_centre_observations(seen, obs, R, P_global, P_cam), F, S["pos"], S["cam_pos"],
                        S["drift_pos"])[0]
    return make_transform(R, pos).to(C_eq1.dtype)


#: Scales of :func:`drift_corrected`, per frame at 30 fps: the frame-to-frame change of one person's yaw
#: correction (rad) and of its ground shift (m); the camera's yaw and centre are free from frame to frame
#: (``free``), so that no camera error enters the people's relative placement.
DRIFT_SIGMA = {"yaw": 0.008, "pos": 0.001, "free": 10.0}


def drift_corrected(vis: torch.Tensor, P_global: torch.Tensor, P_cam: torch.Tensor, C_eq1: torch.Tensor
                    ) -> torch.Tensor:
    """Every person's predicted world pose ``(P, F, 4, 4)`` turned and shifted by a slowly changing correction,
    so that people seen in the same frame stand where the camera sees them relative to each other.

    The implied cameras' yaw and centre (as in :func:`consensus_cameras`) are split into a camera that is free
    from frame to frame and per-person offsets that change slowly (scales :data:`DRIFT_SIGMA`, the observations'
    scatter :data:`CONSENSUS_SIGMA`): with the camera free, only the people's disagreement on frames they share
    sets the offsets, and no error of an estimated camera moves anyone. A person's yaw offset turns its body and
    its steps from that frame on (the path turns with the heading, about the first visible frame); the ground
    offset then shifts it. Offsets are held before a person's first and after its last visible frame; a person
    never seen with anyone else keeps the weak pull to zero offset and so its predicted path (up to a constant).
    ``vis`` ``(P, F)``, ``P_global``, ``P_cam`` ``(P, F, 4, 4)``, ``C_eq1`` ``(F, 4, 4)`` Eq. 1's cameras (their tilt).
    """
    S, D = CONSENSUS_SIGMA, DRIFT_SIGMA
    F = vis.shape[1]
    if not bool(vis.any()):
        return P_global
    out = P_global.double().clone()
    tilt, seen, obs = _yaw_observations(implied_cameras(P_global, P_cam), vis, C_eq1)
    theta, yaw_off = _smooth_split(obs, F, S["yaw"], D["free"], D["yaw"])

    def held(f: torch.Tensor, off: torch.Tensor) -> torch.Tensor:  # (F, D): the offsets held past the span
        return off[torch.arange(F).clamp(int(f[0]), int(f[-1])) - int(f[0])]

    for k, (f, _), a in zip(seen, obs, yaw_off):
        turn = rot_z(-held(f, a)[:, 0])
        p = out[k, :, :3, 3]
        steps = turn @ torch.cat([p[:1] * 0, p[1:] - p[:-1]])[..., None]
        path = torch.cumsum(steps[..., 0], 0)
        out[k, :, :2, 3] = (path - path[f[0]] + p[f[0]])[:, :2]
        out[k, :, :3, :3] = turn @ out[k, :, :3, :3]
    R = rot_z(theta[:, 0]) @ tilt
    _, shift = _smooth_split(_centre_observations(seen, obs, R, out, P_cam), F, S["pos"], D["free"], D["pos"])
    for k, (f, _), d in zip(seen, obs, shift):
        out[k, :, :2, 3] -= held(f, d)[:, :2]
    return out.to(P_global.dtype)
