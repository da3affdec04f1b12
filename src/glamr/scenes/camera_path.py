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
the range)). Turning rotates the rest of the person's path and their root orientation about the vertical
through the pelvis, the body pose is kept: paths bend, nothing jumps. A person standing still is not moved, so
someone the camera leaves behind leaves the view. ``person_range: null``: everyone walks their motion unchanged.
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

__all__ = ["look_at", "camera_plan", "simulate", "add_jitter", "CONE_DEG", "MIN_STEER_SPEED"]

#: steering turns a person until they head within this angle of (or away from) the camera
CONE_DEG = 30.0
#: people slower than this (m/s, smoothed over 0.25 s) are not steered
MIN_STEER_SPEED = 0.3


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


def _target(pel: np.ndarray, present: np.ndarray, who: int) -> np.ndarray | None:
    """The followed point of one frame: person ``who`` if present, else the centroid of those present."""
    if who >= 0 and present[who]:
        return pel[who]
    return pel[present].mean(0) if present.any() else None


def simulate(motions: Sequence[MotionSequence], starts: Sequence[int], j0s: Sequence[np.ndarray], F: int,
             plan: dict, cam: Any, fps: float) -> tuple[list[MotionSequence], np.ndarray, np.ndarray]:
    """People and camera frame by frame: the (steered) motions, camera positions ``(F, 3)`` and look-at points."""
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
    pel = base.copy()
    psi = np.zeros((P, F))
    first = int(np.argmax(present.any(0))) if present.any() else 0
    held = _target(base[:, first], present[:, first], int(plan["who"][first]))
    held = np.zeros(3) if held is None else held
    a = 1.0 - math.exp(-1.0 / plan["lag"]) if plan["lag"] > 0 else 1.0
    offset = plan["dist"] * np.array([math.cos(plan["theta"]), math.sin(plan["theta"]), 0.0])
    follow = np.empty((F, 3))
    pos = np.empty((F, 3))
    ang = 0.0
    for t in range(F):
        for i in np.flatnonzero(present[:, t]):
            if t == starts[i]:
                continue  # the start as placed
            ang = psi[i, t - 1]
            if steer:
                c, s_ = math.cos(ang), math.sin(ang)
                h = np.array([c * head[i, t, 0] - s_ * head[i, t, 1], s_ * head[i, t, 0] + c * head[i, t, 1]])
                speed = float(np.hypot(*h)) * fps
                away = pel[i, t - 1, :2] - pos[t - 1, :2]
                d = float(np.hypot(*away))
                # a turn takes a radius of speed / rate: start that much early (up to a quarter of the range)
                early = min(speed / fps / rate, 0.25 * (hi - lo))
                far = min(1.0, max(0.0, (d - (hi - band - early)) / band))
                near = min(1.0, max(0.0, (lo + band - d) / band))
                goal = (near - far) * away / max(d, 1e-6)
                others = present[:, t - 1].copy()
                others[i] = False
                if group is not None and others.any():  # cohesion: back toward the others
                    back = pel[others, t - 1, :2].mean(0) - pel[i, t - 1, :2]
                    g = float(np.hypot(*back))
                    coh = min(1.0, max(0.0, (g - group) / band))
                    goal = goal + coh * back / max(g, 1e-6)
                else:
                    coh = 0.0
                pull = max(far, near, coh)
                if speed > MIN_STEER_SPEED and pull > 0 and float(np.hypot(*goal)) > 1e-6:
                    err = math.atan2(h[0] * goal[1] - h[1] * goal[0], h @ goal)
                    if abs(err) > cone:
                        ang += math.copysign(rate * pull, err)
            psi[i, t] = ang
            c, s_ = math.cos(ang), math.sin(ang)
            dx, dy = inc[i, t]
            pel[i, t, :2] = pel[i, t - 1, :2] + (c * dx - s_ * dy, s_ * dx + c * dy)
        tgt = _target(pel[:, t], present[:, t], int(plan["who"][t])) if t >= first else None
        held = held if tgt is None else tgt  # nobody present: hold the last point
        follow[t] = held if t == 0 else follow[t - 1] + a * (held - follow[t - 1])
        if plan["mode"] in ("static", "pan"):
            pos[t] = follow[0] + offset
        elif plan["mode"] == "dolly":
            pos[t] = follow[t] + offset
        else:
            w = plan["theta"] + plan["w"] * t / fps
            pos[t] = follow[t] + plan["dist"] * np.array([math.cos(w), math.sin(w), 0.0])
        pos[t, 2] = plan["height"]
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
                                  meta={**m.meta, "steered_deg": float(np.degrees(np.abs(psi[i, sl]).max()))}))
    return out, pos, look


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
