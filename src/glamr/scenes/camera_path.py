"""The synthetic scenes' camera path, and the people steered to stay in its range (``dataset=synthetic``).

One camera mode per scene, drawn from ``camera.modes`` (OpenCV cameras, world z up):
- ``static``: fixed, looking at the followed point's start;
- ``pan``: fixed position, pans and tilts to follow the point;
- ``dolly``: translates with the followed point at a fixed offset, looking at it;
- ``orbit``: circles the followed point at constant angular speed.
The followed point is one person at a time (``follow: switch``, switching every few seconds) or the people's
centroid (``group``), smoothed with a causal lag (exponential moving average), so people leave the frame and
come back. Hand-held jitter (Ornstein-Uhlenbeck rotation and position noise) is added with probability
``jitter_prob``.

Steering (``camera.person_range: [lo, hi]`` metres, ground distance from the camera to the pelvis): the scene
is simulated frame by frame, camera and people together. A walking person (smoothed speed above 0.3 m/s)
beyond ``hi - band - r`` (``r``: their turning radius, at most a quarter of the range; the turn ramps up over
``band``) turns, at up to ``camera.steer_deg_per_s``, until they head within 30 degrees of the camera; one
nearer than ``lo + band`` turns until heading within 30 degrees of straight away from it; one farther than
``camera.group_radius`` from the others' centroid turns back toward them (``band`` = min(1 m, a quarter of
the range)); and, before all of these, a walker who would pass nearer than the dataset's ``min_distance``
(pelvis to pelvis) to someone within ``AVOID_SECONDS`` turns away from them, to the side they already pass on,
so people walk round each other rather than through. Turning rotates the rest of the person's path and their
root orientation about the vertical through the pelvis, the body pose is kept: paths bend, nothing jumps
(:mod:`glamr.scenes.synthetic` then makes procedural motion again with the turn in its own plan, so the body
turns as well; ``meta["steer_psi"]`` is the per-frame angle). A
person standing still is not moved, so someone the camera leaves behind leaves the view. ``person_range:
null``: everyone walks their motion unchanged.
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np
import torch
from scipy.ndimage import gaussian_filter1d

from ..data.record import MotionSequence
from ..geometry import aa_to_matrix
from ..utils.errors import UserError
from .estimator import ou_noise

__all__ = ["look_at", "camera_plan", "simulate", "add_jitter", "CONE_DEG", "MIN_STEER_SPEED", "AVOID_SECONDS"]

#: steering turns a person until they head within this angle of (or away from) the camera
CONE_DEG = 30.0
#: people slower than this (m/s, smoothed over 0.25 s) are not steered
MIN_STEER_SPEED = 0.3
#: a walker looks this far ahead (s) for someone they would pass too near
AVOID_SECONDS = 3.0


def look_at(position: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``T_w2c`` ``(..., 4, 4)`` of OpenCV cameras at ``position`` looking at ``target`` (world z up, no roll)."""
    f = target - position
    f = f / np.linalg.norm(f, axis=-1, keepdims=True).clip(1e-9)
    up = np.zeros_like(f)
    up[..., 2] = 1.0
    x = np.cross(f, up)
    x = x / np.linalg.norm(x, axis=-1, keepdims=True).clip(1e-9)
    y = np.cross(f, x)
    R_c2w = np.stack([x, y, f], axis=-1)
    T = np.zeros(position.shape[:-1] + (4, 4))
    R_w2c = np.swapaxes(R_c2w, -1, -2)
    T[..., :3, :3] = R_w2c
    T[..., :3, 3] = -np.einsum("...ij,...j->...i", R_w2c, position)
    T[..., 3, 3] = 1.0
    return T


def _range(cam: Any) -> tuple[float, float] | None:
    r = cam.get("person_range") if hasattr(cam, "get") else getattr(cam, "person_range", None)
    if r is None:
        return None
    if len(r) != 2 or not 0.0 <= float(r[0]) < float(r[1]):
        raise UserError(f"dataset.camera.person_range={list(r)}: set [min, max] metres with 0 <= min < max "
                        "(or null: people walk freely)")
    return float(r[0]), float(r[1])


def camera_plan(cam: Any, rng: np.random.Generator, fps: float, F: int, P: int) -> dict:
    """Every random choice of one camera path: mode, whom it follows when, lag, distance, height, angle, speed."""
    mode = str(rng.choice(list(cam.modes)))
    if mode not in ("static", "pan", "dolly", "orbit"):
        raise UserError(f"dataset.camera.modes: unknown camera mode {mode!r} (static, pan, dolly, orbit)")
    who = np.full(F, -1)  # -1: the centroid of whoever is present
    if cam.follow != "group" and P > 1:
        t, k = 0, int(rng.integers(P))
        while t < F:
            n = max(1, int(rng.uniform(*cam.switch_seconds) * fps))
            who[t:t + n] = k
            t += n
            k = (k + int(rng.integers(1, P))) % P
    plan = {"mode": mode, "who": who, "lag": rng.uniform(*cam.lag_seconds) * fps, "dist": rng.uniform(*cam.distance),
            "height": rng.uniform(*cam.height), "theta": rng.uniform(0, 2 * math.pi), "w": 0.0}
    if mode == "orbit":
        plan["w"] = math.radians(rng.uniform(*cam.orbit_deg_per_s)) * rng.choice([-1.0, 1.0])
    return plan


def simulate(motions: Sequence[MotionSequence], starts: Sequence[int], j0s: Sequence[np.ndarray], F: int,
             plan: dict, cam: Any, fps: float, clearance: float = 0.0
             ) -> tuple[list[MotionSequence], np.ndarray, np.ndarray]:
    """People and camera frame by frame: the (steered) motions, camera positions ``(F, 3)`` and look-at points.

    ``clearance`` (m, pelvis to pelvis): a walker who would pass nearer than this to someone within
    ``AVOID_SECONDS`` turns away from them (0: no avoidance)."""
    P = len(motions)
    base = np.full((P, F, 3), np.nan)  # placed pelvis paths
    for i, (m, s, j0) in enumerate(zip(motions, starts, j0s)):
        base[i, s:s + m.num_frames] = np.asarray(m.trans, np.float64) + j0
    present = ~np.isnan(base[..., 0])
    rng_ = _range(cam)
    rate = math.radians(float(cam.get("steer_deg_per_s", 0.0) if hasattr(cam, "get") else cam.steer_deg_per_s)) / fps
    steer = rng_ is not None and rate > 0
    inc = np.zeros((P, F, 2))
    head = np.zeros((P, F, 2))  # smoothed ground velocity (m/frame) of the unsteered motion
    for i, (m, s) in enumerate(zip(motions, starts)):
        xy = base[i, s:s + m.num_frames, :2]
        inc[i, s + 1:s + m.num_frames] = np.diff(xy, axis=0)
        if m.num_frames > 1:
            head[i, s:s + m.num_frames] = gaussian_filter1d(np.gradient(xy, axis=0), 0.25 * fps, axis=0, mode="nearest")
    group = cam.get("group_radius") if hasattr(cam, "get") else getattr(cam, "group_radius", None)
    group = None if group is None else float(group)
    if steer:
        lo, hi = rng_
        band = min(1.0, 0.25 * (hi - lo))
        cone = math.radians(CONE_DEG)
    # plain floats in the frame loop (small vectors: numpy's per-call cost would dominate)
    px, py, pz = base[..., 0].tolist(), base[..., 1].tolist(), base[..., 2].tolist()
    ix, iy, hx, hy = inc[..., 0].tolist(), inc[..., 1].tolist(), head[..., 0].tolist(), head[..., 1].tolist()
    pres = present.T.tolist()
    who_t = plan["who"].tolist()
    psi = np.zeros((P, F))
    ang_now = [0.0] * P
    first = int(np.argmax(present.any(0))) if present.any() else 0

    def target(t: int) -> tuple[float, float, float] | None:
        k = who_t[t]
        if k >= 0 and pres[t][k]:
            return px[k][t], py[k][t], pz[k][t]
        idx = [j for j in range(P) if pres[t][j]]
        if not idx:
            return None
        n = len(idx)
        return (sum(px[j][t] for j in idx) / n, sum(py[j][t] for j in idx) / n, sum(pz[j][t] for j in idx) / n)

    held = target(first) or (0.0, 0.0, 0.0)
    a = 1.0 - math.exp(-1.0 / plan["lag"]) if plan["lag"] > 0 else 1.0
    ox, oy = plan["dist"] * math.cos(plan["theta"]), plan["dist"] * math.sin(plan["theta"])
    follow = np.empty((F, 3))
    pos = np.empty((F, 3))
    fx = fy = fz = 0.0
    cx = cy = 0.0
    for t in range(F):
        for i in range(P):
            if not pres[t][i] or t == starts[i]:
                continue  # absent, or the start as placed
            ang = ang_now[i]
            if steer:
                c, s_ = math.cos(ang), math.sin(ang)
                h0, h1 = c * hx[i][t] - s_ * hy[i][t], s_ * hx[i][t] + c * hy[i][t]
                speed = math.hypot(h0, h1) * fps
                ax, ay = px[i][t - 1] - cx, py[i][t - 1] - cy
                d = max(math.hypot(ax, ay), 1e-6)
                # a turn takes a radius of speed / rate: start that much early (up to a quarter of the range)
                early = min(speed / fps / rate, 0.25 * (hi - lo))
                far = min(1.0, max(0.0, (d - (hi - band - early)) / band))
                near = min(1.0, max(0.0, (lo + band - d) / band))
                gx, gy = (near - far) * ax / d, (near - far) * ay / d
                others = [j for j in range(P) if j != i and pres[t - 1][j]]
                coh = 0.0
                if group is not None and others:  # cohesion: back toward the others
                    bx = sum(px[j][t - 1] for j in others) / len(others) - px[i][t - 1]
                    by = sum(py[j][t - 1] for j in others) / len(others) - py[i][t - 1]
                    g = max(math.hypot(bx, by), 1e-6)
                    coh = min(1.0, max(0.0, (g - group) / band))
                    gx, gy = gx + coh * bx / g, gy + coh * by / g
                pull = max(far, near, coh)
                walking = speed > MIN_STEER_SPEED
                dodge = _dodge(i, t, h0, h1, others, px, py, pres, clearance, AVOID_SECONDS * fps) if walking else 0.0
                if dodge:
                    ang += rate * dodge  # avoiding someone comes before range and cohesion
                elif walking and pull > 0 and math.hypot(gx, gy) > 1e-6:
                    err = math.atan2(h0 * gy - h1 * gx, h0 * gx + h1 * gy)
                    if abs(err) > cone:
                        ang += math.copysign(rate * pull, err)
                ang_now[i] = ang
                psi[i, t] = ang
            c, s_ = math.cos(ang), math.sin(ang)
            dx, dy = ix[i][t], iy[i][t]
            px[i][t] = px[i][t - 1] + c * dx - s_ * dy
            py[i][t] = py[i][t - 1] + s_ * dx + c * dy
        tgt = target(t) if t >= first else None
        held = held if tgt is None else tgt  # nobody present: hold the last point
        if t == 0:
            fx, fy, fz = held
        else:
            fx, fy, fz = fx + a * (held[0] - fx), fy + a * (held[1] - fy), fz + a * (held[2] - fz)
        follow[t] = fx, fy, fz
        if plan["mode"] in ("static", "pan"):
            cx, cy = follow[0, 0] + ox, follow[0, 1] + oy
        elif plan["mode"] == "dolly":
            cx, cy = fx + ox, fy + oy
        else:
            w = plan["theta"] + plan["w"] * t / fps
            cx, cy = fx + plan["dist"] * math.cos(w), fy + plan["dist"] * math.sin(w)
        pos[t] = cx, cy, plan["height"]
    pel = np.stack([np.asarray(px), np.asarray(py), np.asarray(pz)], -1)
    look = np.tile(follow[0], (F, 1)) if plan["mode"] == "static" else follow
    if not steer:
        return list(motions), pos, look
    out = []
    for i, (m, s, j0) in enumerate(zip(motions, starts, j0s)):
        sl = slice(s, s + m.num_frames)
        if not psi[i, sl].any():
            out.append(m)
            continue
        Rz = aa_to_matrix(torch.as_tensor(np.stack([np.zeros(m.num_frames), np.zeros(m.num_frames), psi[i, sl]], -1)))
        R = Rz @ aa_to_matrix(torch.as_tensor(np.asarray(m.root_orient, np.float64)))
        from ..geometry import matrix_to_aa

        out.append(MotionSequence(name=m.name, source=m.source, fps=m.fps,
                                  root_orient=matrix_to_aa(R).numpy().astype(np.float32), body_pose=m.body_pose,
                                  trans=(pel[i, sl] - j0).astype(np.float32), betas=m.betas, gender=m.gender,
                                  meta={**m.meta, "steered_deg": float(np.degrees(np.abs(psi[i, sl]).max())),
                                        "steer_psi": psi[i, sl].copy()}))
    return out, pos, look


def _dodge(i: int, t: int, h0: float, h1: float, others: list[int], px: list, py: list, pres: list,
           clearance: float, horizon: float) -> float:
    """Turn (signed fraction of the steering rate) that takes walker ``i``, heading ``(h0, h1)`` m/frame at
    frame ``t``, away from the most imminent of ``others`` they would pass nearer than ``clearance`` within
    ``horizon`` frames (each other person keeps their last step); 0 when nobody is in the way."""
    if clearance <= 0 or not others:
        return 0.0
    soonest, turn = horizon, 0.0
    for j in others:
        rx, ry = px[j][t - 1] - px[i][t - 1], py[j][t - 1] - py[i][t - 1]
        moving = t >= 2 and pres[t - 2][j]
        vx = h0 - (px[j][t - 1] - px[j][t - 2] if moving else 0.0)  # i's velocity relative to j
        vy = h1 - (py[j][t - 1] - py[j][t - 2] if moving else 0.0)
        vv = vx * vx + vy * vy
        if vv < 1e-12:
            continue
        tca = (rx * vx + ry * vy) / vv  # frames to the closest approach
        if not 0.0 < tca < soonest or math.hypot(rx - vx * tca, ry - vy * tca) >= clearance:
            continue
        soonest = tca
        # j on the left of the relative motion: turn right (clockwise), and the other way round
        turn = -1.0 if vx * ry - vy * rx > 0 else 1.0
    return turn


def add_jitter(pos: np.ndarray, look: np.ndarray, cam: Any, rng: np.random.Generator, fps: float
               ) -> tuple[np.ndarray, bool]:
    """``T_w2c`` ``(F, 4, 4)`` looking from ``pos`` at ``look``, with hand-held jitter drawn with ``jitter_prob``."""
    F = len(pos)
    T_w2c = look_at(pos, look)
    jitter = bool(rng.random() < cam.jitter_prob) and (cam.jitter_deg > 0 or cam.jitter_m > 0)
    if jitter:
        tau = 0.5 * fps
        ang = np.stack([ou_noise(F, math.radians(cam.jitter_deg), tau, rng) for _ in range(3)], -1)
        dpos = np.stack([ou_noise(F, cam.jitter_m, tau, rng) for _ in range(3)], -1)
        R_j = aa_to_matrix(torch.as_tensor(ang)).numpy()
        R_w2c = np.einsum("fij,fjk->fik", R_j, T_w2c[:, :3, :3])
        c = pos + dpos
        T_w2c[:, :3, :3] = R_w2c
        T_w2c[:, :3, 3] = -np.einsum("fij,fj->fi", R_w2c, c)
    return T_w2c, jitter
