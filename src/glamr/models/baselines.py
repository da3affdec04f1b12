"""Non-learned baselines the models are compared against, on the same frames / windows.

Infilling (body pose, axis-angle ``(B, T, 23, 3)`` with ``vis (B, T)`` True = visible; the masked-signal
helpers are :mod:`glamr.geometry.temporal`):
- :func:`slerp_infill`: per-joint slerp between the nearest visible frames before and after
  (copy the nearest visible frame at the sequence ends; identity pose when nothing is visible).
- :func:`hold_infill`: hold the last visible pose (the next visible one before the first visible frame).

Trajectory (root ``trans (B, T, 3)`` and orientation ``R (B, T, 3, 3)``, aligned at frame 0):
- :func:`standing_still`: stay at frame 0's position, height and orientation.
- :func:`walk_straight`: frame 0's height and orientation, moving along frame 0's heading at the GT
  window's mean planar speed.
"""
from __future__ import annotations

import torch

from ..geometry import ego_to_global, global_to_ego, heading_vector, nearest_visible, slerp_fill, wrap_angle

__all__ = ["slerp_infill", "hold_infill", "standing_still", "walk_straight", "contact_odometry",
           "odometry_trajectory", "foot_rotations"]


def slerp_infill(body_pose: torch.Tensor, vis: torch.Tensor) -> torch.Tensor:
    """Slerp baseline (:func:`glamr.geometry.slerp_fill`); visible frames are returned unchanged."""
    return slerp_fill(body_pose, vis)


def _gather_time(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """``x (B, T, ...)`` gathered at ``idx (B, T)`` along time."""
    shape = idx.shape + (1,) * (x.dim() - 2)
    return x.gather(1, idx.reshape(shape).expand(*idx.shape, *x.shape[2:]))


def hold_infill(body_pose: torch.Tensor, vis: torch.Tensor) -> torch.Tensor:
    """Hold-the-last-visible-pose baseline; visible frames are returned unchanged."""
    T = vis.shape[-1]
    prev, nxt = nearest_visible(vis)
    src = torch.where(prev >= 0, prev, nxt.clamp(max=T - 1))
    out = _gather_time(body_pose, src)
    none = ~vis.any(-1, keepdim=True).expand_as(vis)
    out = torch.where(none[..., None, None], torch.zeros_like(out), out)
    return torch.where(vis[..., None, None], body_pose, out)


def standing_still(trans: torch.Tensor, R: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Stay at frame 0: ``(trans (B, T, 3), R (B, T, 3, 3))``."""
    return trans[:, :1].expand_as(trans).clone(), R[:, :1].expand_as(R).clone()


def walk_straight(trans: torch.Tensor, R: torch.Tensor, mask: torch.Tensor | None = None
                  ) -> tuple[torch.Tensor, torch.Tensor]:
    """Walk along frame 0's heading at the GT mean planar speed (per frame), height and R of frame 0."""
    step = (trans[:, 1:, :2] - trans[:, :-1, :2]).norm(dim=-1)  # (B, T-1)
    if mask is not None:
        m = (mask[:, 1:] & mask[:, :-1]).to(step.dtype)
        speed = (step * m).sum(-1) / m.sum(-1).clamp(min=1)
    else:
        speed = step.mean(-1)
    h = heading_vector(R[:, 0])  # (B, 3)
    t = torch.arange(trans.shape[1], device=trans.device, dtype=trans.dtype)
    out = trans[:, :1].expand_as(trans).clone()
    out[..., :2] = out[..., :2] + (speed[:, None] * t)[..., None] * h[:, None, :2]
    return out, R[:, :1].expand_as(R).clone()


#: the foot joints whose ground contact carries the body: left / right ankle, left / right toes (SMPL order)
CONTACT_JOINTS = ((7, 10), (8, 11))
#: the body_pose rows (joint - 1) from the pelvis down to each ankle: hip, knee, ankle (left, right)
_LEG_CHAINS = ((0, 3, 6), (1, 4, 7))


def foot_rotations(body_pose: torch.Tensor) -> torch.Tensor:
    """The ankles' frames in the body (pelvis) frame ``(..., 2, 3, 3)`` (left, right) of axis-angle
    ``body_pose (..., 23, 3)``: the product of the hip, knee and ankle rotations (SMPL's kinematic tree, the
    same for every body model of :mod:`glamr.body`)."""
    import roma

    out = []
    for chain in _LEG_CHAINS:
        R = roma.rotvec_to_rotmat(body_pose[..., chain[0], :])
        for j in chain[1:]:
            R = R @ roma.rotvec_to_rotmat(body_pose[..., j, :])
        out.append(R)
    return torch.stack(out, dim=-3)


def _hold_ends(x: torch.Tensor, k: int) -> torch.Tensor:
    """``x (B, T, ...)`` with its first and last frame repeated ``k`` times before and after."""
    return torch.cat([x[:, :1].expand(-1, k, *x.shape[2:]), x, x[:, -1:].expand(-1, k, *x.shape[2:])], dim=1)


def _box_smooth(x: torch.Tensor, frames: int) -> torch.Tensor:
    """Moving average of ``x (B, T, ...)`` over ``frames`` (odd) frames along time, ends held."""
    if frames <= 1 or x.shape[1] < 2:
        return x
    k = frames // 2
    p = _hold_ends(x, k)
    c = torch.cumsum(torch.cat([torch.zeros_like(p[:, :1]), p], dim=1), dim=1)
    return (c[:, 2 * k + 1:] - c[:, :-2 * k - 1]) / (2 * k + 1)


def _median_smooth(x: torch.Tensor, frames: int) -> torch.Tensor:
    """Running median of ``x (B, T, ...)`` over ``frames`` (odd) frames along time, ends held."""
    if frames <= 1 or x.shape[1] < 2:
        return x
    k = frames // 2
    return _hold_ends(x, k).unfold(1, 2 * k + 1, 1).median(dim=-1).values


def contact_odometry(joints_local: torch.Tensor, foot_rots: torch.Tensor | None = None,
                     pad: torch.Tensor | None = None, smooth: int = 9, median_step: int = 5,
                     median_turn: int = 9) -> tuple[torch.Tensor, torch.Tensor]:
    """The root's motion read off the feet alone: the lowest foot point is taken to stand still on the ground.

    ``joints_local (B, T, 24, 3)``: root-free joints (body frame: y up, z forward, the pelvis taken upright);
    ``pad (B, T)`` True = real frame (later frames hold the last real one). A foot point at ``r`` from the
    pelvis (horizontal, in the heading coordinate of :func:`glamr.geometry.global_to_ego`'s dx, dy) that stands
    still moves the pelvis by ``-(dr/dt + omega x r)`` while the pelvis turns at the rate ``omega =
    -d(yaw of that foot)/dt`` (its ankle frame keeps its world yaw). The standing point is the lowest of the
    four foot points (ankles, toes) and its side's ankle gives the yaw. The frames where the lowest point is a
    swinging foot (one landing at the standing foot's height, or a flight phase) read a step backwards: a
    running median over ``median_step`` frames (the step) and ``median_turn`` frames (the turn rate) drops
    them, then both rates are averaged over ``smooth`` frames. Returns ``dxy (B, T, 2)`` (per frame, the step
    from frame t-1 to t in frame t-1's heading coordinate, psi's dx, dy; 0 at frame 0) and ``dphi (B, T)`` (rad
    per frame, + = left; 0 at frame 0).

    ``foot_rots (B, T, 2, 3, 3)`` (:func:`foot_rotations`, left then right ankle frame in the body frame) give
    the feet's yaw; without them the yaw is the ankle-to-toe direction, which is noise wherever the toe joint
    sits nearly under the ankle (retargeted motion capture: docs/RESULTS.md, issue 24): pass them whenever the
    body pose is known.
    """
    J = joints_local
    if pad is not None:  # hold the last real frame over the padding
        T = J.shape[1]
        idx = torch.arange(T, device=J.device).expand(J.shape[0], T)
        last = torch.where(pad.bool(), idx, torch.zeros_like(idx)).cummax(dim=1).values
        J = J.gather(1, last[..., None, None].expand_as(J))
    # heading coordinate of an upright body: body x -> -x, body z (forward) -> y, body y (up) -> z
    P = torch.stack([-J[..., 0], J[..., 2], J[..., 1]], dim=-1)
    pts = [i for side in CONTACT_JOINTS for i in side]
    r = P[:, :, pts]  # (B, T, 4, 3)
    h = r[..., 2]  # (B, T, 4) heights
    point = h.argmin(-1)  # the standing point: the lowest
    sides = torch.div(point, 2, rounding_mode="floor")
    w = torch.nn.functional.one_hot(point, 4).to(h.dtype)  # (B, T, 4)
    if foot_rots is not None:  # the feet's lateral axes: horizontal however far the foot pitches
        lat = foot_rots[..., :, 0]  # (B, T, 2, 3) body frame
        if pad is not None:
            lat = lat.gather(1, last[..., None, None].expand_as(lat))
        yaw = torch.atan2(lat[..., 2], -lat[..., 0])
    else:
        toe_vec = torch.stack([P[:, :, t] - P[:, :, a] for a, t in CONTACT_JOINTS], dim=2)  # (B, T, 2, 3)
        yaw = torch.atan2(toe_vec[..., 1], toe_vec[..., 0])  # (B, T, 2)

    def rate(x: torch.Tensor) -> torch.Tensor:  # central differences per frame, one-sided at the ends
        if x.shape[1] < 2:
            return torch.zeros_like(x)
        p = torch.cat([2 * x[:, :1] - x[:, 1:2], x, 2 * x[:, -1:] - x[:, -2:-1]], dim=1)
        return (p[:, 2:] - p[:, :-2]) * 0.5

    side_w = torch.nn.functional.one_hot(sides, 2).to(h.dtype)  # (B, T, 2)
    if yaw.shape[1] > 1:  # unwrapped along time, so that differences never cross the cut at +-pi
        steps = wrap_angle(yaw[:, 1:] - yaw[:, :-1])
        yaw = torch.cat([yaw[:, :1], yaw[:, :1] + torch.cumsum(steps, dim=1)], dim=1)
    dyaw = rate(yaw)
    omega = _box_smooth(_median_smooth(-(side_w * dyaw).sum(-1), median_turn), smooth)  # (B, T)
    dr = rate(r[..., :2])  # (B, T, 4, 2)
    rxy = r[..., :2]
    cross = torch.stack([-omega[..., None] * rxy[..., 1], omega[..., None] * rxy[..., 0]], dim=-1)
    v = -((dr + cross) * w[..., None]).sum(2)  # (B, T, 2) pelvis velocity in its heading coordinate
    v = _box_smooth(_median_smooth(v, median_step), smooth)
    # the step t-1 -> t: the mean of the rates at t-1 and t
    dxy = torch.cat([torch.zeros_like(v[:, :1]), 0.5 * (v[:, 1:] + v[:, :-1])], dim=1)
    dphi = torch.cat([torch.zeros_like(omega[:, :1]), 0.5 * (omega[:, 1:] + omega[:, :-1])], dim=1)
    return dxy, dphi


def odometry_trajectory(joints_local: torch.Tensor, trans: torch.Tensor, R: torch.Tensor,
                        pad: torch.Tensor | None = None, **kwargs) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`contact_odometry` integrated from the GT frame 0 of ``trans (B, T, 3)``, ``R (B, T, 3, 3)``:
    frame 0's psi (its height and tilt held), then the odometry's dx, dy, dphi."""
    dxy, dphi = contact_odometry(joints_local, pad=pad, **kwargs)
    psi = global_to_ego(trans[:, :1], R[:, :1]).expand(-1, trans.shape[1], -1).clone()
    psi[:, 1:, :2], psi[:, 1:, 3] = dxy[:, 1:], dphi[:, 1:]
    return ego_to_global(psi)
