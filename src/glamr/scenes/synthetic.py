"""Synthetic dynamic-camera scenes with ground truth for everything (``dataset=synthetic``).

A scene takes 1-3 motions (any ``MotionSequence`` source: the synthetic motion generator, BVH, AMASS),
places the people on the ground at random headings without overlapping, films them with a moving camera
and simulates the stage-2 estimator on the frames where each person is visible.

Camera and steering: :mod:`glamr.scenes.camera_path` (static, pan, dolly or orbit, following one person at a
time or the group; people walking out of ``camera.person_range`` turn back into it).

Visibility (:func:`glamr.scenes.visibility.visible_in_image`): a person is visible when every joint is in front
of the camera, their box (projected joints, padded by 10%) is at least ``min_height_px`` tall and at least
``min_box_inside`` of it lies inside the image shrunk by ``border_margin_px`` on every side; with
``window.enabled`` each person is also occluded under a Dynamic-H36M-style view window oscillating around their
box (4.8 s period, random phase), which hides about half the frames. The camera is redrawn (up to 5 times)
until every person is visible on at least ``min_visible_fraction`` of their frames. The window only masks;
image and intrinsics stay the full camera's, so the record is exact. :func:`glamr.scenes.summary.split_summary`
gives a split's distances, heights and visible fractions.
"""
from __future__ import annotations

import math
from typing import Any, Callable, Sequence

import numpy as np
import torch

from ..data.record import MotionSequence
from ..geometry import intrinsics_from_image_size, project_np
from ..utils.errors import UserError
from .camera import world_to_camera
from .camera_path import add_jitter, camera_plan, look_at, simulate
from .estimator import simulate_estimates
from .record import PersonTrack, SceneRecord
from .visibility import bbox_from_points, oscillating_window, visible_in_image, window_occlusion

__all__ = ["generate_scene", "generate_synthetic", "look_at", "transform_motion", "MotionFn"]

#: ``motion_fn(num_people, num_frames, seed) -> list[MotionSequence]``
MotionFn = Callable[[int, int, int], Sequence[MotionSequence]]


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
                          betas=seq.betas, gender=seq.gender,
                          meta={**seq.meta, "placement": [float(yaw), float(offset[0]), float(offset[1])]})


def _turn_bodies(steered, placed, motions, body, j0s):
    """The steered procedural motions made again with the steering as part of their own plan
    (:func:`glamr.data.synthetic.regenerate_turning`), placed as before: the body turns as the path does.
    Other motion (e.g. BVH clips) keeps the rigid steering of :func:`glamr.scenes.camera_path.simulate`."""
    from ..data.synthetic import regenerate_turning

    out = []
    for m, mp, m0, j0 in zip(steered, placed, motions, j0s):
        psi = m.meta.get("steer_psi")
        regen = None if m is mp or psi is None else regenerate_turning(m0, np.gradient(psi) * m.fps, body)
        if regen is None:
            out.append(m)
            continue
        yaw, ox, oy = mp.meta["placement"]
        turned = transform_motion(regen, yaw, np.array([ox, oy]), j0)
        turned.meta["steered_deg"] = m.meta["steered_deg"]
        out.append(turned)
    return out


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

    j0s = [_pelvis_rest(body, m.betas) for m in placed]
    w, h = (int(v) for v in cfg.image_size)
    K = intrinsics_from_image_size(w, h, float(cfg.fov_deg), dtype=torch.float64).numpy()
    base_joints = [_joints(body, m) for m in placed]
    for _attempt in range(5):  # redraw the camera until it sees every person at least sometimes
        plan = camera_plan(cfg.camera, rng, fps, F, len(placed))
        steered, cam_pos, cam_look = simulate(placed, starts, j0s, F, plan, cfg.camera, fps,
                                              clearance=float(cfg.min_distance))
        steered = _turn_bodies(steered, placed, motions, body, j0s)
        T_w2c, jitter = add_jitter(cam_pos, cam_look, cfg.camera, rng, fps)
        joints = [jb if m is mp else _joints(body, m) for m, mp, jb in zip(steered, placed, base_joints)]
        views = _views(steered, starts, joints, T_w2c, K, cfg, rng, fps)
        vis_frac = [float(v["vis"].mean()) for v in views]
        if min(vis_frac) >= float(cfg.min_visible_fraction):
            break
    placed = steered
    if any("steered_deg" in m.meta for m in placed):
        min_d = _min_distance(placed, starts, F, j0s)
    cam_meta = {"camera_mode": plan["mode"], "camera_jitter": jitter, "camera_distance": plan["dist"],
                "camera_height": plan["height"], "steered_deg": [float(m.meta.get("steered_deg", 0.0)) for m in placed]}
    persons = _tracks(placed, joints, views, K, cfg, body, rng, fps)
    meta = {**cam_meta, "min_person_distance": None if not np.isfinite(min_d) else float(min_d),
            "visible_fraction": vis_frac, "motions": [m.name for m in motions], "starts": starts,
            "camera_attempts": _attempt + 1}
    return SceneRecord(name=name, fps=fps, image_size=np.array([w, h]), K=K, num_frames=F, persons=persons,
                       gt_T_w2c=T_w2c, source="synthetic", meta=meta).validate()


def _joints(body: torch.nn.Module, m: MotionSequence) -> np.ndarray:
    with torch.no_grad():
        f32 = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float32)  # noqa: E731
        j = body(f32(m.body_pose), global_orient=f32(m.root_orient), betas=f32(m.betas), transl=f32(m.trans)).joints
    return j.double().numpy()


def _views(placed, starts, joints, T_w2c, K, cfg, rng, fps) -> list[dict]:
    """Per person: frames, camera-frame joints, box and visibility under ``T_w2c``."""
    w, h = (int(v) for v in cfg.image_size)
    out = []
    for m, s, jw in zip(placed, starts, joints):
        frames = np.arange(s, s + m.num_frames)
        Tc = T_w2c[frames]
        jc = np.einsum("tij,tnj->tni", Tc[:, :3, :3], jw) + Tc[:, None, :3, 3]
        z = jc[..., 2]
        uv = project_np(jc, K)
        front = z > 0.1
        bbox = bbox_from_points(uv, 0.1, valid=front)
        vis = front.all(-1) & visible_in_image(bbox, (w, h), float(cfg.min_box_inside),
                                               float(cfg.get("border_margin_px", 0.0)),
                                               float(cfg.get("min_height_px", 0.0)))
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
