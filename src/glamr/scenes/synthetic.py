"""Synthetic dynamic-camera scenes with ground truth for everything (``dataset=synthetic``).

A scene takes 1-3 motions (any ``MotionSequence`` source: the synthetic motion generator, BVH, AMASS),
places the people on the ground at random headings without overlapping, films them with a moving camera
and simulates the stage-2 estimator on the frames where each person is visible.

Camera (OpenCV, intrinsics from image size and field of view, principal point at the centre), one mode per
scene drawn from ``camera.modes``:
- ``static``: fixed, looking at the people's start;
- ``pan``: fixed position, pans and tilts to follow a point;
- ``dolly``: translates with the followed point at a fixed offset, looking at it;
- ``orbit``: circles the followed point at constant angular speed.
The followed point is one person at a time (``follow: switch``, switching every few seconds) or the
people's centroid (``group``), smoothed with a causal lag, so people leave the frame and come back. Hand-held
jitter (Ornstein-Uhlenbeck rotation and position noise) is added with probability ``jitter_prob``.

Visibility: a person is visible when every joint is in front of the camera and at least
``min_box_inside`` of the box (projected joints, padded) is in the image; with ``window.enabled`` each person
is also occluded under a Dynamic-H36M-style view window oscillating around their box (4.8 s period, random
phase), which hides about half the frames. The camera is redrawn (up to 5 times) until every person is
visible on at least ``min_visible_fraction`` of their frames. The window only masks; image and intrinsics stay the full
camera's, so the record is exact.
"""
from __future__ import annotations

import math
import warnings
from typing import Any, Callable, Sequence

import numpy as np
import torch

from ..data.record import MotionSequence
from ..geometry import aa_to_matrix, intrinsics_from_image_size, project_np
from ..utils.errors import UserError
from .camera import world_to_camera
from .estimator import ou_noise, simulate_estimates
from .record import PersonTrack, SceneRecord
from .visibility import bbox_from_points, box_inside_fraction, oscillating_window, window_occlusion

__all__ = ["generate_scene", "generate_synthetic", "look_at", "transform_motion", "MotionFn"]

#: ``motion_fn(num_people, num_frames, seed) -> list[MotionSequence]``
MotionFn = Callable[[int, int, int], Sequence[MotionSequence]]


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


def transform_motion(seq: MotionSequence, yaw: float, offset: np.ndarray, pelvis_rest: np.ndarray) -> MotionSequence:
    """Rotate a motion about world z by ``yaw`` around its first pelvis and move that pelvis by ``offset`` (xy)."""
    c, s = math.cos(yaw), math.sin(yaw)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    pelvis = seq.trans + pelvis_rest
    p0 = pelvis[0] * np.array([1.0, 1.0, 0.0])
    new_pelvis = (pelvis - p0) @ Rz.T + p0 + np.array([offset[0], offset[1], 0.0])
    from scipy.spatial.transform import Rotation

    ro = (Rotation.from_matrix(Rz) * Rotation.from_rotvec(np.asarray(seq.root_orient, np.float64))).as_rotvec()
    return MotionSequence(name=seq.name, source=seq.source, fps=seq.fps, root_orient=ro.astype(np.float32),
                          body_pose=seq.body_pose, trans=(new_pelvis - pelvis_rest).astype(np.float32),
                          betas=seq.betas, gender=seq.gender, meta=dict(seq.meta))


def _pelvis_rest(body: torch.nn.Module, betas: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return body.rest_joints(torch.as_tensor(betas, dtype=torch.float32))[0].double().numpy()


def _place(motions, starts, F, body, rng, min_distance, spread, tries=40):
    """Random headings and start positions; keeps the placement with the largest minimum distance."""
    best, best_d = None, -np.inf
    j0s = [_pelvis_rest(body, m.betas) for m in motions]
    for _ in range(tries):
        placed = []
        for m, j0 in zip(motions, j0s):
            r = spread * math.sqrt(rng.random())
            a = rng.uniform(0, 2 * math.pi)
            target = np.array([r * math.cos(a), r * math.sin(a)])
            start_xy = (m.trans[0] + j0)[:2]
            placed.append(transform_motion(m, rng.uniform(-math.pi, math.pi), target - start_xy, j0))
        d = _min_distance(placed, starts, F, j0s)
        if d > best_d:
            best, best_d = placed, d
        if d >= min_distance:
            break
    return best, best_d


def _min_distance(placed, starts, F, j0s):
    if len(placed) < 2:
        return np.inf
    pel = np.full((len(placed), F, 2), np.nan)
    for i, (m, s, j0) in enumerate(zip(placed, starts, j0s)):
        pel[i, s:s + m.num_frames] = (m.trans + j0)[:, :2]
    d = np.inf
    for i in range(len(placed)):
        for j in range(i + 1, len(placed)):
            dist = np.linalg.norm(pel[i] - pel[j], axis=-1)
            if np.isfinite(dist).any():
                d = min(d, float(np.nanmin(dist)))
    return d


def _ema(x: np.ndarray, lag_frames: float) -> np.ndarray:
    if lag_frames <= 0:
        return x.copy()
    a = 1.0 - math.exp(-1.0 / lag_frames)
    out = np.empty_like(x)
    out[0] = x[0]
    for t in range(1, len(x)):
        out[t] = out[t - 1] + a * (x[t] - out[t - 1])
    return out


def _follow_point(pelvis: np.ndarray, cam: Any, rng: np.random.Generator, fps: float) -> np.ndarray:
    """The point ``(F, 3)`` the camera follows; ``pelvis`` ``(P, F, 3)`` with NaN where a person is absent."""
    P, F, _ = pelvis.shape
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        centroid = np.nanmean(pelvis, axis=0)  # (F, 3), NaN where nobody exists
    if cam.follow == "group" or P == 1:
        target = centroid
    else:
        target = np.empty((F, 3))
        t, who = 0, int(rng.integers(P))
        while t < F:
            n = max(1, int(rng.uniform(*cam.switch_seconds) * fps))
            seg = pelvis[who, t:t + n]
            target[t:t + n] = np.where(np.isnan(seg), centroid[t:t + n], seg)
            t += n
            who = (who + int(rng.integers(1, P))) % P
    # frames with nobody: hold the last known point
    ok = ~np.isnan(target).any(-1)
    idx = np.where(ok, np.arange(F), 0)
    np.maximum.accumulate(idx, out=idx)
    first = int(np.argmax(ok))
    target = target[idx]
    target[:first] = target[first]
    return _ema(target, rng.uniform(*cam.lag_seconds) * fps)


def _camera(pelvis: np.ndarray, cam: Any, rng: np.random.Generator, fps: float) -> tuple[np.ndarray, dict]:
    F = pelvis.shape[1]
    mode = str(rng.choice(list(cam.modes)))
    follow = _follow_point(pelvis, cam, rng, fps)
    dist = rng.uniform(*cam.distance)
    height = rng.uniform(*cam.height)
    theta = rng.uniform(0, 2 * math.pi)
    offset = np.array([dist * math.cos(theta), dist * math.sin(theta), 0.0])
    if mode == "static":
        pos = np.tile(follow[0] + offset, (F, 1))
        look = np.tile(follow[0], (F, 1))
    elif mode == "pan":
        pos = np.tile(follow[0] + offset, (F, 1))
        look = follow
    elif mode == "dolly":
        pos = follow + offset
        look = follow
    elif mode == "orbit":
        w = math.radians(rng.uniform(*cam.orbit_deg_per_s)) * rng.choice([-1.0, 1.0])
        ang = theta + w * np.arange(F) / fps
        pos = follow + dist * np.stack([np.cos(ang), np.sin(ang), np.zeros(F)], axis=-1)
        look = follow
    else:
        raise UserError(f"dataset.camera.modes: unknown camera mode {mode!r} (static, pan, dolly, orbit)")
    pos = pos.copy()
    pos[:, 2] = height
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
    return T_w2c, {"camera_mode": mode, "camera_jitter": jitter, "camera_distance": dist, "camera_height": height}


def generate_scene(
    motions: Sequence[MotionSequence], name: str, cfg: Any, body: torch.nn.Module, rng: np.random.Generator,
    num_frames: int | None = None,
) -> SceneRecord:
    """One scene from ``motions`` (one per person, 30 fps world z-up) and the synthetic dataset ``cfg``.

    ``num_frames`` (default: the longest motion) is the scene length F; a shorter motion starts at a random
    frame and its track covers only its own frames.
    """
    fps = float(cfg.fps)
    F = int(num_frames or max(m.num_frames for m in motions))
    motions = [m.slice(0, F) if m.num_frames > F else m for m in motions]
    starts = [int(rng.integers(0, F - m.num_frames + 1)) for m in motions]
    placed, min_d = _place(motions, starts, F, body, rng, float(cfg.min_distance), float(cfg.spread))

    joints, pelvis = [], np.full((len(placed), F, 3), np.nan)
    for i, (m, s) in enumerate(zip(placed, starts)):
        with torch.no_grad():
            f32 = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float32)  # noqa: E731
            j = body(f32(m.body_pose), global_orient=f32(m.root_orient), betas=f32(m.betas), transl=f32(m.trans)).joints
        joints.append(j.double().numpy())
        pelvis[i, s:s + m.num_frames] = joints[-1][:, 0]
    w, h = (int(v) for v in cfg.image_size)
    K = intrinsics_from_image_size(w, h, float(cfg.fov_deg), dtype=torch.float64).numpy()
    for _attempt in range(5):  # redraw the camera until it sees every person at least sometimes
        T_w2c, cam_meta = _camera(pelvis, cfg.camera, rng, fps)
        views = _views(placed, starts, joints, T_w2c, K, cfg, rng, fps)
        vis_frac = [float(v["vis"].mean()) for v in views]
        if min(vis_frac) >= float(cfg.min_visible_fraction):
            break
    persons = _tracks(placed, joints, views, K, cfg, body, rng, fps)
    meta = {**cam_meta, "min_person_distance": None if not np.isfinite(min_d) else float(min_d),
            "visible_fraction": vis_frac, "motions": [m.name for m in motions], "starts": starts,
            "camera_attempts": _attempt + 1}
    return SceneRecord(name=name, fps=fps, image_size=np.array([w, h]), K=K, num_frames=F, persons=persons,
                       gt_T_w2c=T_w2c, source="synthetic", meta=meta).validate()


def _views(placed, starts, joints, T_w2c, K, cfg, rng, fps) -> list[dict]:
    """Per person: frames, camera-frame joints, box and visibility under ``T_w2c``."""
    w, h = (int(v) for v in cfg.image_size)
    image_box = np.array([0.0, 0.0, w, h])
    out = []
    for m, s, jw in zip(placed, starts, joints):
        frames = np.arange(s, s + m.num_frames)
        Tc = T_w2c[frames]
        jc = np.einsum("tij,tnj->tni", Tc[:, :3, :3], jw) + Tc[:, None, :3, 3]
        z = jc[..., 2]
        uv = project_np(jc, K)
        front = z > 0.1
        bbox = bbox_from_points(uv, 0.1, valid=front)
        vis = front.all(-1) & (box_inside_fraction(bbox, image_box) >= float(cfg.min_box_inside))
        if cfg.window.enabled:
            centres = 0.5 * (bbox[:, :2] + bbox[:, 2:])
            win = oscillating_window(centres, fps, cfg.window.width, cfg.window.height, cfg.window.period,
                                     cfg.window.magnitude, phase=rng.uniform(0, 2 * math.pi))
            vis &= ~window_occlusion(bbox, uv, win, cfg.window.min_box_fraction, cfg.window.min_joints, valid=front)
        out.append({"frames": frames, "Tc": Tc, "jc": jc, "bbox": bbox, "vis": vis})
    return out


def _tracks(placed, joints, views, K, cfg, body, rng, fps) -> list[PersonTrack]:
    w, h = (int(v) for v in cfg.image_size)
    span = str(cfg.get("track_span", "visible"))
    if span not in ("visible", "scene"):
        raise UserError(f"dataset.track_span={span!r}: choose visible or scene")
    persons = []
    for i, (m, jw, v) in enumerate(zip(placed, joints, views)):
        j0 = _pelvis_rest(body, m.betas)
        ro_c, tr_c = world_to_camera(torch.as_tensor(m.root_orient, dtype=torch.float64),
                                     torch.as_tensor(m.trans, dtype=torch.float64), torch.as_tensor(v["Tc"]),
                                     torch.as_tensor(j0))
        est = simulate_estimates(ro_c.numpy(), tr_c.numpy(), m.body_pose, np.asarray(m.betas, np.float64), v["jc"],
                                 v["vis"], K, (w, h), fps, cfg.estimator, rng, body)
        bbox_noisy = v["bbox"] + rng.normal(size=v["bbox"].shape) * float(cfg.estimator.bbox_noise_px)
        persons.append(PersonTrack(
            frames=v["frames"], bbox=bbox_noisy, vis=v["vis"], **est,
            gt_body_pose=m.body_pose, gt_root_orient=m.root_orient, gt_trans=m.trans, gt_betas=m.betas,
            gt_joints=jw, gender=m.gender, id=f"{i}:{m.name}",
        ))
        if span == "visible" and v["vis"].any():  # what a tracker knows: first to last sighting
            seen = np.flatnonzero(v["vis"])
            persons[-1] = persons[-1].slice(int(seen[0]), int(seen[-1]) + 1)
    return persons


def generate_synthetic(cfg: Any, body: torch.nn.Module, motion_fn: MotionFn) -> list[SceneRecord]:
    """The fixed split: ``cfg.num_sequences`` scenes, each seeded by ``(cfg.seed, index)``.

    ``motion_fn(num_people, num_frames, seed)`` supplies the motions (at ``cfg.fps``).
    """
    scenes = []
    for i in range(int(cfg.num_sequences)):
        rng = np.random.default_rng([int(cfg.seed), i])
        F = int(round(rng.uniform(*cfg.seconds) * float(cfg.fps)))
        P = int(rng.integers(int(cfg.people[0]), int(cfg.people[1]) + 1))
        motions = list(motion_fn(P, F, int(rng.integers(2**31))))
        if len(motions) < P:
            raise UserError(f"the motion source gave {len(motions)} sequences, the scene needs {P}")
        scenes.append(generate_scene(motions[:P], f"{cfg.split}_{i:03d}", cfg, body, rng, num_frames=F))
    return scenes
