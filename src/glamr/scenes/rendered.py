"""Rendered moving-camera scenes with ground truth, through the real video front end (``dataset=rendered``).

1. **Scenes.** The synthetic generator (:mod:`glamr.scenes.synthetic`) places 1-3 people (any motion source)
   and draws the camera path; every person spans their whole motion (``track_span: scene``).
2. **Render** (:func:`render_sequence`, cached under ``<cache_dir>/rendered/<key>/`` keyed by the settings
   that change the pixels): each person is the anny mesh (:mod:`glamr.body.anny`) posed with their motion,
   one colour per body part drawn per person; a textured ground, a sky, boxes and pillars (some placed
   between the camera and the people); written to ``<name>.mp4``. Ground truth beside it in ``<name>.gt.npz``
   (see :func:`save_ground_truth`): per-frame ``T_w2c (F, 4, 4)`` and ``K (3, 3)``; per person ``p<k>_*``:
   ``frames (T,)``, ``joints (T, 24, 3)`` world, ``joints2d (T, 24, 2)`` pixels, ``depth (T, 24)`` camera z,
   ``body_pose (T, 23, 3)``, ``root_orient (T, 3)``, ``trans (T, 3)``, ``betas (K,)``, ``visibility (T,)``
   (visible pixels / unoccluded silhouette pixels, from a segmentation pass), ``pixels (T,)`` (visible pixels),
   ``bbox (T, 4)`` (box of the visible pixels, NaN where none), ``colors (5, 3)``.
3. **Front end** (``front_end: video``, :func:`video_scene`): detection + tracking + MediaPipe
   (:mod:`glamr.video.track`), the initial pose fit (:mod:`glamr.video.pose_fit`) and the camera motion on
   the ground (:mod:`glamr.video.camera_motion`) on the decoded mp4 give the scene record; each estimated
   track is associated to the ground-truth person its boxes overlap most (:func:`associate`) and carries that
   person's ground truth on its frames. ``front_end: simulated`` keeps the synthetic generator's simulated
   estimates instead (the controlled ablation on the same scenes). The front end's own numbers are in
   ``scene.meta["front_end"]`` (:mod:`glamr.scenes.front_end`).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from omegaconf import OmegaConf

from ..config import to_plain as _plain
from ..utils.errors import UserError
from ..utils.io import atomic_path, safe_name, write_json_atomic
from .record import PersonTrack, SceneRecord
from .front_end import video_scene
from .render_scene import Prop, WorldRenderer, part_labels

__all__ = ["generate_rendered", "render_sequence", "save_ground_truth", "load_ground_truth", "person_colors",
           "place_props", "RENDER_VERSION"]

log = logging.getLogger(__name__)

#: bump when the renderer changes what it draws (invalidates rendered videos)
RENDER_VERSION = 1

#: keys of the dataset config that change the pixels (the render cache key covers only these; sequence i
#: depends on (seed, i) alone, so a larger num_sequences reuses the videos already rendered)
_RENDER_KEYS = ("split", "seconds", "people", "seed", "fps", "image_size", "fov_deg",
                "min_distance", "spread", "min_box_inside", "min_visible_fraction", "min_height_px",
                "border_margin_px", "camera", "render")


def person_colors(rng: np.random.Generator) -> np.ndarray:
    """Part colours ``(5, 3)`` in [0, 1] in :data:`PART_NAMES` order: a skin tone, shirt, sleeves, trousers, shoes."""
    skin = np.array([[0.95, 0.78, 0.65], [0.85, 0.64, 0.48], [0.62, 0.44, 0.32], [0.40, 0.27, 0.19]])
    shirt = rng.uniform(0.1, 0.95, 3)
    s = skin[int(rng.integers(len(skin)))]
    sleeve = shirt if rng.random() < 0.5 else s  # long sleeves or bare forearms
    trousers = rng.uniform(0.05, 0.6, 3)
    shoes = np.full(3, rng.uniform(0.05, 0.3))
    return np.stack([s, shirt, sleeve, trousers, shoes]).astype(np.float32)


def place_props(people_xy: np.ndarray, cam_xy: np.ndarray, rc: Any, rng: np.random.Generator) -> list[Prop]:
    """Boxes and pillars around the people; ``rc.occluders`` thin pillars stand between the first camera position
    and a person at a random frame, 1-1.8 m in front of them and 0.2-0.5 m to the side, the rest on a ring ``rc.prop_ring`` metres around the people."""
    centre = np.nanmean(people_xy.reshape(-1, 2), axis=0)
    props = []
    for _ in range(int(rc.boxes)):
        a, r = rng.uniform(0, 2 * math.pi), rng.uniform(*rc.prop_ring)
        size = (rng.uniform(0.6, 2.0), rng.uniform(0.6, 2.0), rng.uniform(0.5, 1.8))
        props.append(Prop((centre[0] + r * math.cos(a), centre[1] + r * math.sin(a)), size, rng.uniform(0, math.pi),
                          rng.uniform(0.2, 0.9, 3)))
    for _ in range(int(rc.pillars)):
        a, r = rng.uniform(0, 2 * math.pi), rng.uniform(*rc.prop_ring)
        props.append(Prop((centre[0] + r * math.cos(a), centre[1] + r * math.sin(a)), (0.5, 0.5, 3.0), 0.0,
                          rng.uniform(0.5, 0.9, 3)))
    valid = ~np.isnan(people_xy).any(-1)
    for _ in range(int(rc.occluders)):
        k = int(rng.integers(people_xy.shape[0]))
        t = int(rng.choice(np.flatnonzero(valid[k]))) if valid[k].any() else 0
        d = people_xy[k, t] - cam_xy
        side = np.array([-d[1], d[0]]) / max(float(np.linalg.norm(d)), 1e-6)
        p = people_xy[k, t] - rng.uniform(1.0, 1.8) * d / max(float(np.linalg.norm(d)), 1e-6) \
            + rng.choice([-1.0, 1.0]) * rng.uniform(0.2, 0.5) * side  # hides part of the person
        props.append(Prop((p[0], p[1]), (0.35, 0.35, 2.6), rng.uniform(0, math.pi), rng.uniform(0.3, 0.8, 3)))
    return props


def _mesh_body(rc: Any, cache_dir: str):
    from ..body.anny import AnnyBodyModel, load_template

    return AnnyBodyModel(load_template(cache_dir, str(rc.mesh_source)))


def _project(jw: np.ndarray, T: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    jc = np.einsum("tij,tnj->tni", T[:, :3, :3], jw) + T[:, None, :3, 3]
    z = jc[..., 2]
    uv = jc[..., :2] / np.clip(z, 1e-3, None)[..., None] * K[[0, 1], [0, 1]] + K[:2, 2]
    return uv, z


def _mask_box(mask: np.ndarray) -> np.ndarray:
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return np.full(4, np.nan, np.float32)
    return np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], np.float32)


def render_sequence(scene: SceneRecord, video: Path, gt_path: Path, cfg: Any, mesh_body: Any,
                    rng: np.random.Generator) -> dict[str, Any]:
    """Render ``scene`` (ground truth people and camera) to ``video`` and its ground truth to ``gt_path``."""
    from ..video.frames import VideoWriter

    rc = cfg.render
    w, h = (int(v) for v in scene.image_size)
    F, K, T = int(scene.num_frames), np.asarray(scene.K, np.float64), np.asarray(scene.gt_T_w2c, np.float64)
    faces = mesh_body.faces.numpy()
    parts = part_labels(mesh_body.weights.numpy(), faces)
    colors = [person_colors(rng) for _ in scene.persons]
    P = len(scene.persons)
    pel = np.full((P, F, 2), np.nan)
    for k, p in enumerate(scene.persons):
        pel[k, p.frames] = p.gt_joints[:, 0, :2]
    cam_xy = -np.einsum("ji,j->i", T[0, :3, :3], T[0, :3, 3])[:2]
    props = place_props(pel, cam_xy, rc, rng)
    centre = np.nanmean(pel.reshape(-1, 2), axis=0)
    verts = []
    for p in scene.persons:
        f32 = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float32)  # noqa: E731
        with torch.no_grad():
            verts.append(mesh_body(f32(p.gt_body_pose), global_orient=f32(p.gt_root_orient),
                                   betas=f32(p.gt_betas), transl=f32(p.gt_trans)).vertices.numpy())
    gt: dict[str, np.ndarray] = {"K": K, "T_w2c": T, "fps": np.array(scene.fps), "image_size": np.array([w, h])}
    vis_px = [np.zeros(len(p.frames)) for p in scene.persons]
    sil_px = [np.zeros(len(p.frames)) for p in scene.persons]
    boxes = [np.full((len(p.frames), 4), np.nan, np.float32) for p in scene.persons]
    t_render = t_seg = 0.0
    with WorldRenderer(w, h, K, props, centre, float(rc.ground_size), float(rc.tile_m), int(rc.texture_px),
                       list(rc.sky), int(rng.integers(2**31))) as wr, VideoWriter(video, scene.fps, int(rc.crf)) as vw:
        for t in range(F):
            here = [(k, int(np.searchsorted(p.frames, t))) for k, p in enumerate(scene.persons)
                    if p.frames[0] <= t <= p.frames[-1]]
            wr.set_people([(verts[k][i], faces, parts, colors[k]) for k, i in here])
            t0 = time.perf_counter()
            vw.write(wr.render(T[t]))
            t1 = time.perf_counter()
            labels, sil = wr.segment(T[t])
            t_seg += time.perf_counter() - t1
            t_render += t1 - t0
            for j, (k, i) in enumerate(here):
                m = labels == j + 1
                vis_px[k][i], sil_px[k][i] = m.sum(), sil[j].sum()
                boxes[k][i] = _mask_box(m)
    for k, p in enumerate(scene.persons):
        uv, z = _project(p.gt_joints.astype(np.float64), T[p.frames], K)
        gt.update({f"p{k}_frames": p.frames, f"p{k}_joints": p.gt_joints, f"p{k}_joints2d": uv, f"p{k}_depth": z,
                   f"p{k}_body_pose": p.gt_body_pose, f"p{k}_root_orient": p.gt_root_orient,
                   f"p{k}_trans": p.gt_trans, f"p{k}_betas": p.gt_betas, f"p{k}_pixels": vis_px[k],
                   f"p{k}_visibility": vis_px[k] / np.maximum(sil_px[k], 1), f"p{k}_bbox": boxes[k],
                   f"p{k}_colors": colors[k]})
    gt["num_people"] = np.array(P)
    gt["props"] = np.array([[*pr.center, *pr.size, pr.yaw] for pr in props]).reshape(-1, 6)
    save_ground_truth(gt_path, gt)
    return {"render_s_per_frame": t_render / F, "segment_s_per_frame": t_seg / F}


def save_ground_truth(path: Path, gt: dict[str, np.ndarray]) -> Path:
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez_compressed(tmp, **gt)
    return Path(path)


def load_ground_truth(path: Path) -> dict[str, Any]:
    """The ``.gt.npz`` beside a rendered video: scene arrays and ``people``, a list of per-person dicts."""
    with np.load(path) as z:
        d = {k: z[k] for k in z.files}
    people = [{k[len(f"p{i}_"):]: v for k, v in d.items() if k.startswith(f"p{i}_")} for i in range(int(d["num_people"]))]
    return {**{k: v for k, v in d.items() if not k.startswith("p") or k == "props"}, "people": people}


# --------------------------------------------------------------------------------------------- the split
def _rendered_visibility(persons: list[PersonTrack], gt: dict, min_visibility: float) -> list[PersonTrack]:
    """The simulated tracks seen as the render sees them: visible where the estimator's visibility and the
    render's (at least ``min_visibility`` of the pixels) agree, from the first to the last such frame."""
    out = []
    for p, g in zip(persons, gt["people"]):
        vis = np.asarray(p.vis) & (g["visibility"] >= min_visibility)
        p = dataclasses.replace(p, vis=vis)
        if vis.any():
            seen = np.flatnonzero(vis)
            p = p.slice(int(seen[0]), int(seen[-1]) + 1)
        out.append(p)
    return out


def _timing_path(video: Path) -> Path:
    return video.with_name(video.name.replace(".mp4", ".timing.json"))


def _render_timing(video: Path) -> dict[str, Any]:
    """``frames``, ``seconds``, ``render_s_per_frame``, ``segment_s_per_frame`` of the video's render ({} when
    it was rendered before the timing was kept)."""
    try:
        return json.loads(_timing_path(video).read_text())
    except (OSError, ValueError):
        return {}


def render_key(cfg: Any, body_cfg: Any, data_cfg: Any) -> str:
    """The cache key of a split's videos: the scene settings, body, motion source, renderer and generator versions."""
    from .datasets import GENERATOR_VERSION  # the scenes' people and camera paths come from that generator

    d = {k: _plain(cfg[k]) if OmegaConf.is_config(cfg[k]) else cfg[k] for k in _RENDER_KEYS if k in cfg}
    blob = json.dumps({"dataset": d, "body": _plain(body_cfg), "data": _plain(data_cfg), "render": RENDER_VERSION,
                       "generator": GENERATOR_VERSION}, sort_keys=True, default=str)
    return hashlib.sha1(blob.encode()).hexdigest()[:12]


def generate_rendered(cfg: Any, body: Any, motion_fn: Callable, body_cfg: Any = None, data_cfg: Any = None,
                      progress: bool = True) -> list[SceneRecord]:
    """The split: synthetic scenes rendered to ``<cache_dir>/rendered/<key>/`` (once), then the front end."""
    from .synthetic import generate_synthetic

    if str(cfg.front_end) not in ("video", "simulated"):
        raise UserError(f"dataset.front_end={cfg.front_end!r}: choose video (the real front end on the rendered "
                        "frames) or simulated (the synthetic estimator on the same scenes)")
    gen_cfg = OmegaConf.merge(cfg, {"track_span": "scene", "window": {"enabled": False}})
    truth = generate_synthetic(gen_cfg, body, motion_fn)
    folder = Path(str(cfg.cache_dir)) / "rendered" / f"{safe_name(str(cfg.split))}-{render_key(cfg, body_cfg, data_cfg)}"
    mesh_body = None
    timing = []
    out = []
    for i, sc in enumerate(truth):
        video, gt_path = folder / f"{safe_name(sc.name)}.mp4", folder / f"{safe_name(sc.name)}.gt.npz"
        if not (video.is_file() and gt_path.is_file()):
            mesh_body = mesh_body or _mesh_body(cfg.render, str(cfg.cache_dir))
            t0 = time.perf_counter()
            tm = render_sequence(sc, video, gt_path, cfg, mesh_body, np.random.default_rng([int(cfg.seed), i, 7]))
            timing.append({"name": sc.name, "frames": sc.num_frames, "seconds": time.perf_counter() - t0, **tm})
            write_json_atomic(_timing_path(video), {k: v for k, v in timing[-1].items() if k != "name"})
            if progress:
                log.info("rendered %s: %d frames in %.1f s (%.0f ms render + %.0f ms segmentation per frame)",
                         video, sc.num_frames, timing[-1]["seconds"], 1e3 * tm["render_s_per_frame"],
                         1e3 * tm["segment_s_per_frame"])
        gt = load_ground_truth(gt_path)
        render_info = _render_timing(video)  # how long this video took to render (also when it was cached)
        if str(cfg.front_end) == "simulated":
            meta = {**sc.meta, "video": str(video), "estimator": "simulated", "render": render_info}
            out.append(dataclasses.replace(sc, source="rendered", meta=meta,
                                           persons=_rendered_visibility(sc.persons, gt, float(cfg.min_visibility))))
            continue
        rec = video_scene(video, gt, cfg, body, sc.name)
        out.append(dataclasses.replace(rec, meta={**rec.meta, "render": render_info, "camera_mode": sc.meta.get(
            "camera_mode"), "motions": sc.meta.get("motions")}))
    if timing:
        log.info("rendered %d videos: %s", len(timing), json.dumps(timing))
    empty = [s for s in out if not s.persons]  # the front end found nobody: no record to optimize
    out = [s for s in out if s.persons]
    for s in empty:
        log.warning("%s: the front end associated no track with a person; left out of the split", s.name)
    if empty and out:  # their misses still count in the split's front-end numbers
        out[0] = dataclasses.replace(out[0], meta={**out[0].meta, "front_end_empty": [
            {**s.meta["front_end"], "name": s.name, "render": s.meta.get("render", {})} for s in empty]})
    if not out:
        raise UserError(f"dataset=rendered: the video front end found nobody in any of the {len(empty)} rendered "
                        "videos; use larger people (dataset.camera.distance, dataset.image_size)")
    return out
