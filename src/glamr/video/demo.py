"""``python demo.py video=<file> [key=value ...]``: world-frame people and camera from your own video.

Stages (each saves its output in ``out_dir`` and is reused on a rerun while its inputs and settings are
unchanged; ``redo=<stage>`` reruns from a stage on):

1. ``track``    -> ``tracks.npz``  people boxes, visibility, MediaPipe landmarks (:mod:`.track`)
2. ``pose``     -> ``scene.npz``   the scene record: camera-frame pose and root, 2D keypoints (:mod:`.pose_fit`),
                                   and the camera's frame-to-frame motion measured on the static ground
                                   (:mod:`.camera_motion`; ``camera_motion.enabled=false``: none, as in GLAMR);
                                   ``scene=<file>`` brings your own instead (any estimator, same format)
3. ``optimize`` -> ``result.npz``  infiller + trajectory predictor + global optimization (:mod:`glamr.optim`)
4. ``export``   -> ``bvh/person<k>.bvh``, ``overlay.mp4``, ``world_view.png``, ``world_view.mp4``,
                   ``scene.viser`` (:mod:`.export`), and ``summary.json`` (timings, reprojection error,
                   paths and distances)

Configuration: ``conf/video.yaml`` with the schema :mod:`glamr.video.config`.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..config import to_plain as _plain
from ..utils.errors import MissingFileError, UserError
from ..utils.io import write_json_atomic

log = logging.getLogger(__name__)

__all__ = ["run_video", "run_video_config", "compose_video_config", "video_out_dir", "STAGES"]

STAGES = ("track", "pose", "optimize", "export")

_TRAIN = {
    "infiller_ckpt": ["model=infiller", "experiment=infiller_cpu"],
    "traj_pred_ckpt": ["model=traj_pred", "experiment=traj_pred_cpu"],
}


def compose_video_config(overrides: Sequence[str] = ()):
    """``conf/video.yaml`` composed with ``overrides`` (a bad key or value is a UserError naming it)."""
    from omegaconf import OmegaConf

    from ..config import compose

    try:
        cfg = compose("video", list(overrides))
    except Exception as e:  # noqa: BLE001 - Hydra's override/validation errors are the user's to fix
        msg = str(e).strip().splitlines()
        raise UserError(f"bad setting: {' '.join(m.strip() for m in msg if m.strip())}") from None
    OmegaConf.set_struct(cfg, True)
    return cfg


def video_out_dir(cfg: Any, video: Path) -> Path:
    """``out_dir``, or ``<paths.log_dir>/video/<file name without extension>``: the name is used literally
    (any characters; only a name that is not a folder name, such as ``..``, becomes ``video``)."""
    if cfg.get("out_dir"):
        return Path(str(cfg.out_dir)).expanduser()
    stem = video.stem
    if stem in ("", ".", "..") or "/" in stem or "\x00" in stem:
        stem = "video"
    return Path(str(cfg.paths.log_dir)) / "video" / stem


def _sig(*parts: Any) -> str:
    return hashlib.sha1(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _file_sig(path: Path) -> dict[str, Any]:
    st = path.stat()
    return {"path": str(path.resolve()), "size": st.st_size, "mtime": int(st.st_mtime)}


class _Stages:
    """Bookkeeping of ``<out_dir>/stages.json``: which stage outputs are current."""

    def __init__(self, out: Path, redo: str | None) -> None:
        if redo is not None and redo not in STAGES:
            raise UserError(f"redo={redo}: choose one of {list(STAGES)}")
        self.file = out / "stages.json"
        self.redo_from = STAGES.index(redo) if redo else len(STAGES)
        try:
            self.saved = json.loads(self.file.read_text()) if self.file.is_file() else {}
        except ValueError:
            self.saved = {}

    def current(self, stage: str, sig: str, *outputs: Path) -> bool:
        return (STAGES.index(stage) < self.redo_from and self.saved.get(stage) == sig
                and all(p.is_file() for p in outputs))

    def done(self, stage: str, sig: str) -> None:
        self.saved[stage] = sig
        write_json_atomic(self.file, self.saved)


def _train_network(cfg: Any, key: str) -> None:
    path = Path(str(cfg[key]))
    cmd = [sys.executable, "-m", "glamr.train", *_TRAIN[key], f"export_ckpt={path.resolve()}", "logger=csv"]
    print(f"==> {path} is missing: training it first (train_missing=false to stop instead)\n    "
          + " ".join(cmd), flush=True)
    env = {**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")}
    rc = subprocess.call(cmd, env=env)
    if rc != 0 or not path.is_file():
        raise UserError(f"training {key} failed (exit {rc}); rerun the command above to see why")


def _load_networks(cfg: Any) -> tuple[Any, Any]:
    from ..optimize import load_network

    for key in ("infiller_ckpt", "traj_pred_ckpt"):
        if not Path(str(cfg[key])).is_file():
            if not cfg.train_missing:
                raise MissingFileError(cfg[key], key, "a trained network (make demo trains both)")
            _train_network(cfg, key)
    return load_network(cfg, "infiller_ckpt"), load_network(cfg, "traj_pred_ckpt")


def _check_scene_matches(scene: Any, info: Any, path: Path) -> None:
    w, h = (int(v) for v in scene.image_size)
    if (w, h) != (info.width, info.height) or int(scene.num_frames) != info.num_frames:
        raise UserError(f"scene={path}: made for a {w}x{h} video of {scene.num_frames} frames, but the video is "
                        f"{info.width}x{info.height} with {info.num_frames} frames")


def _check_length(video: Path, info: Any, window: int) -> None:
    if info.num_frames < window:
        raise UserError(f"{video}: {info.num_frames} frames ({info.num_frames / info.fps:.1f} s) is shorter than "
                        f"one window of the motion infiller ({window} frames); use a longer clip")


def _with_camera_motion(scene: Any, video: Path, body: Any, cfg: Any) -> Any:
    """``scene`` with the camera's frame-to-frame motion measured on the static ground
    (:mod:`.camera_motion`), unless ``camera_motion.enabled=false`` (then without any) or the scene record
    already carries one (e.g. from your own SLAM)."""
    c = _plain(cfg.camera_motion)
    if not c.get("enabled", True):
        return dataclasses.replace(scene, cam_rel=None, cam_rel_w=None)
    if scene.cam_rel is not None:
        print(f"    camera motion from the scene record ({int((scene.cam_rel_w > 0).sum())} of "
              f"{len(scene.cam_rel_w)} frame steps)")
        return scene
    from .camera_motion import estimate_camera_motion
    from .frames import iter_frames

    t0 = time.perf_counter()
    try:
        cm = estimate_camera_motion(iter_frames(video), scene, body, c, progress=bool(cfg.progress))
    except ValueError as e:  # nobody visible: nothing to find the ground from
        log.warning("%s: no camera motion measured (%s)", video.name, e)
        return scene
    n, m = int((cm.weight > 0).sum()), len(cm.weight)
    print(f"    camera motion from the ground in {time.perf_counter() - t0:.1f} s: {n} of {m} frame steps "
          f"measured, camera path {cm.path_length:.1f} m" + ("" if n else " (none: GLAMR's cameras from the people)"))
    if not n:
        return scene
    return dataclasses.replace(scene, cam_rel=cm.rel, cam_rel_w=cm.weight)


def _capture_fps(cfg: Any, stream_fps: float) -> float:
    """The clip's time base: ``capture_fps`` when set (slow-motion footage), else the stream's frame rate."""
    if cfg.capture_fps is None:
        return float(stream_fps)
    fps = float(cfg.capture_fps)
    if not (math.isfinite(fps) and fps > 0):
        raise UserError(f"capture_fps={cfg.capture_fps}: must be a positive frame rate (the rate the clip was "
                        f"filmed at, e.g. 59.94), or null for the stream's {stream_fps:.3f} fps")
    return fps


def _check_settings(cfg: Any) -> None:
    """``fov_deg`` and ``focal`` as a camera can have them, ``export.draw`` one of the drawing modes (one line
    naming the key otherwise), before any work."""
    from .export import DRAW_MODES

    if str(cfg.export.draw) not in DRAW_MODES:
        raise UserError(f"export.draw={cfg.export.draw!r}: choose one of {list(DRAW_MODES)}")
    fov = float(cfg.fov_deg)
    if not (math.isfinite(fov) and 0.0 < fov < 180.0):
        raise UserError(f"fov_deg={cfg.fov_deg}: the camera's field of view along the longer image side, in degrees "
                        f"strictly between 0 and 180 (e.g. 60), or give focal=<pixels>")
    if cfg.focal is not None:
        focal = float(cfg.focal)
        if not (math.isfinite(focal) and focal > 0.0):
            raise UserError(f"focal={cfg.focal}: the focal length in pixels must be positive (e.g. 1000), or null "
                            f"to use fov_deg")


def run_video(video_path: str | os.PathLike, overrides: Sequence[str] = ()) -> dict[str, Any]:
    """Run every stage on one video; returns the summary (also written to ``<out_dir>/summary.json``).
    ``video_path`` is taken literally (any characters); ``overrides`` are conf/video.yaml settings."""
    return run_video_config(video_path, compose_video_config(list(overrides)))


def run_video_config(video_path: str | os.PathLike, cfg: Any, out_dir: str | os.PathLike | None = None
                     ) -> dict[str, Any]:
    """:func:`run_video` with an already composed video config (``python demo.py`` hands over its own);
    ``out_dir`` (a path, taken literally) instead of :func:`video_out_dir`."""
    from ..utils.console import filtered_stderr

    with filtered_stderr():  # MediaPipe's native W0000 / TFLite lines stay off the console
        return _run_video(Path(video_path).expanduser(), cfg, None if out_dir is None else Path(out_dir))


def _run_video(video: Path, cfg: Any, out_dir: Path | None) -> dict[str, Any]:
    import torch

    from .detect import require_video_extra

    t_start = time.perf_counter()
    _check_settings(cfg)
    require_video_extra()

    from ..body import build_body_model
    from ..eval.results import load_result, save_result
    from ..config.optim import method_config, optim_config
    from ..geometry import intrinsics_from_image_size
    from ..geometry.ground import align_scene_ground
    from ..optim.pipeline import Networks, optimize_from_config
    from ..scenes.record import load_scene, save_scene
    from . import export, scene3d, world_view
    from .frames import iter_frames, probe_video
    from .intrinsics import focal_for_video
    from .pose_fit import fit_scene
    from .track import TrackSet, load_tracks, save_tracks, track_video

    torch.manual_seed(int(cfg.seed))
    timings: dict[str, float] = {}
    info = probe_video(video)  # unreadable file -> one line
    from ..utils.io import ensure_writable_dir

    out = ensure_writable_dir(out_dir if out_dir is not None else video_out_dir(cfg, video), "out_dir")
    stages = _Stages(out, cfg.redo)
    print(f"{video}: {info.num_frames} frames, {info.width}x{info.height}, {info.fps:.3f} fps -> {out}", flush=True)
    fps = _capture_fps(cfg, info.fps)

    _check_length(video, info, int(cfg.window))
    infiller, traj_pred = _load_networks(cfg)
    _check_length(video, info, int(getattr(infiller.hparams, "window", None) or cfg.window))
    body = build_body_model(cfg.body)
    K = intrinsics_from_image_size(info.width, info.height, float(cfg.fov_deg),
                                   None if cfg.focal is None else float(cfg.focal)).numpy()
    prev_threads = torch.get_num_threads()
    torch.set_num_threads(1)  # many tiny kernels: extra threads only contend on a shared CPU
    try:
        # ---- stages 1-2
        tracks_path, scene_path = out / "tracks.npz", out / "scene.npz"
        focal_est = None  # the people's focal estimate (stage-1 landmarks; none for a scene record of your own)
        if cfg.scene:
            src = Path(str(cfg.scene)).expanduser()
            if not src.is_file():
                raise MissingFileError(src, "scene", "a scene record .npz of this video (glamr.scenes.record)")
            scene = load_scene(src)
            _check_scene_matches(scene, info, src)
            if cfg.capture_fps is not None:
                scene = dataclasses.replace(scene, fps=fps)
            sig_pose = _sig("scene", _file_sig(src), fps, _plain(cfg.camera_motion))
            print(f"==> 1-2/4 scene record from {src} ({len(scene.persons)} people)")
            scene = _with_camera_motion(scene, video, body, cfg)
        else:
            sig_track = _sig(_file_sig(video), _plain(cfg.track))
            t0 = time.perf_counter()
            if stages.current("track", sig_track, tracks_path):
                ts = load_tracks(tracks_path)
                print(f"==> 1/4 reuse {tracks_path} ({len(ts.tracks)} people)")
            else:
                tracks = track_video(iter_frames(video), info.num_frames, _plain(cfg.track), progress=cfg.progress)
                ts = TrackSet(video=str(video), fps=info.fps, image_size=info.image_size,
                              num_frames=info.num_frames, tracks=tracks)
                save_tracks(ts, tracks_path)
                stages.done("track", sig_track)
                timings["track"] = time.perf_counter() - t0
                print(f"==> 1/4 {len(tracks)} people tracked in {timings['track']:.1f} s -> {tracks_path}")
            if not ts.tracks:
                raise UserError(f"{video}: no person found in {info.num_frames} frames (HOG + MediaPipe); a person "
                                f"must be seen whole for at least {cfg.track.min_visible_frames} frames")
            focal_est, K = focal_for_video(ts.tracks, info.image_size, K, bool(cfg.focal_estimate), cfg.focal)
            sig_pose = _sig(sig_track, _plain(cfg.pose), _plain(cfg.body), K.tolist(), fps,
                            _plain(cfg.camera_motion))
            t0 = time.perf_counter()
            if stages.current("pose", sig_pose, scene_path):
                scene = load_scene(scene_path)
                print(f"==> 2/4 reuse {scene_path}")
            else:
                scene = fit_scene(dataclasses.replace(ts, fps=fps), body, K, name=video.stem or "video",
                                  cfg=_plain(cfg.pose), progress=cfg.progress)
                timings["pose"] = time.perf_counter() - t0
                print(f"==> 2/4 initial poses fitted in {timings['pose']:.1f} s")
                scene = _with_camera_motion(scene, video, body, cfg)
                save_scene(scene, scene_path)
                stages.done("pose", sig_pose)
                print(f"    -> {scene_path}")
        if cfg.scene:
            save_scene(scene, scene_path)

        # ---- stage 3
        result_path = out / "result.npz"
        optim_cfg = _plain(cfg.optim)
        sig_opt = _sig(sig_pose, optim_cfg, _plain(cfg.methods.glamr), _file_sig(Path(str(cfg.infiller_ckpt))),
                       _file_sig(Path(str(cfg.traj_pred_ckpt))), int(cfg.seed), int(cfg.min_visible_frames),
                       "ground z=0")
        t0 = time.perf_counter()
        if stages.current("optimize", sig_opt, result_path):
            result = load_result(result_path, scene)
            print(f"==> 3/4 reuse {result_path}")
        else:
            try:
                optim_config(cfg.optim), method_config(cfg.methods.glamr, "glamr")
            except ValueError as e:
                raise UserError(str(e)) from None
            result, oinfo = optimize_from_config(scene, Networks(body, infiller, traj_pred), cfg, "glamr")
            if len(oinfo["excluded"]) == len(scene.persons):
                raise UserError(f"{video}: nobody is visible in {cfg.min_visible_frames} frames or more")
            result.meta["config"] = {"optim": optim_cfg, "method": _plain(cfg.methods.glamr)}
            result.meta["losses"] = oinfo.get("losses", {})
            # the floor under the feet at z = 0 (people and cameras moved together: reprojection unchanged)
            result.meta["ground"] = align_scene_ground(result, scene, float(cfg.camera_motion.foot_height))
            for note in oinfo["stopped"].values():
                log.warning("%s: %s", video.name, note)
            save_result(result_path, result)
            stages.done("optimize", sig_opt)
            timings["optimize"] = time.perf_counter() - t0
            print(f"==> 3/4 optimized in {timings['optimize']:.1f} s -> {result_path}")
            cm = oinfo["camera_motion"]
            print(f"    {cm['mode']} camera ({cm['by']}"
                  + (f"; measured {cm['deg']:.2f} deg / {cm['m']:.3f} m over the clip" if cm["deg"] is not None else "")
                  + "; optim.camera_motion=auto|static|moving sets it)")
    finally:
        torch.set_num_threads(prev_threads)

    # ---- stage 4
    t0 = time.perf_counter()
    files: dict[str, Any] = {"tracks": str(tracks_path) if not cfg.scene else None, "scene": str(scene_path),
                             "result": str(result_path)}
    ex = cfg.export
    # the mesh (its template is built once) only where something is drawn
    draws = ex.overlay or ex.viser or cfg.viser.serve
    mesh_body = export.mesh_body_for(body, str(ex.draw) if draws else "skeleton", cfg.paths.cache_dir)
    if ex.bvh:
        files["bvh"] = []
        for i, p in enumerate(scene.persons):
            if np.isfinite(result.trans[i]).any():
                files["bvh"].append(str(export.write_bvh(out / "bvh" / f"person{i}.bvh", body, result, i,
                                                         np.asarray(p.frames), scene.fps)))
    if ex.overlay:
        files["overlay"] = str(export.render_overlay(iter_frames(video), scene, result, out / "overlay.mp4",
                                                     fps=info.fps, progress=cfg.progress, mesh_body=mesh_body,
                                                     draw=str(ex.draw)))
    world = None
    if ex.world_view:
        world = world_view.render_world_view(scene, result, out / "world_view.png",
                                         out / "world_view.mp4" if ex.world_view_video else None,
                                         progress=cfg.progress)
        files["world_view"] = str(out / "world_view.png")
        if ex.world_view_video:
            files["world_view_video"] = str(out / "world_view.mp4")
    if ex.viser:
        files["viser"] = str(scene3d.viser_scene(scene, result, out / "scene.viser", serve=False,
                                                port=int(cfg.viser.port), mesh_body=mesh_body, draw=str(ex.draw)))
    timings["export"] = time.perf_counter() - t0
    reproj = export.reprojection_errors(scene, result)
    timings["total"] = time.perf_counter() - t_start
    summary = {"video": str(video), "frames": info.num_frames, "fps": info.fps, "capture_fps": fps,
               "image_size": list(info.image_size), "people": len(scene.persons), "out_dir": str(out), "files": files,
               "reprojection_px": reproj, "world": world, "ground": result.meta.get("ground"),
               "focal_estimate": focal_est, "camera_motion": result.meta.get("camera_motion"),
               "seconds": {k: round(v, 2) for k, v in timings.items()},
               "config": {"fov_deg": float(cfg.fov_deg), "focal": cfg.focal, "optim": str(cfg.optim.name)},
               "K": np.asarray(scene.K).tolist()}
    write_json_atomic(out / "summary.json", summary)
    _print_summary(summary)
    if cfg.viser.serve:
        scene3d.viser_scene(scene, result, None, serve=True, port=int(cfg.viser.port), mesh_body=mesh_body,
                           draw=str(ex.draw))
    return summary


def _print_summary(s: dict[str, Any]) -> None:
    r = s["reprojection_px"]
    print(f"\n{s['people']} people, {s['frames']} frames; reprojection error of the result against the detected "
          f"keypoints: mean {r['mean_px']:.1f} px, median {r['median_px']:.1f} px" if r["mean_px"] is not None else
          f"\n{s['people']} people; no keypoints to compare")
    w = s.get("world") or {}
    if w:
        print(f"camera path {w['camera_path_m']:.1f} m; "
              + "; ".join(f"person {i}: path {p['path_m']:.1f} m ({p['forward_m']:+.1f} m along their facing), "
                          f"{p['camera_distance_m'][1]:.1f} m from the camera"
                          for i, p in enumerate(w["people"]) if p))
    print(f"done in {s['seconds']['total']:.0f} s. Outputs in {s['out_dir']}:")
    for k, v in s["files"].items():
        if v:
            print(f"  {k:<17}{', '.join(v) if isinstance(v, list) else v}")
    print("  summary.json     timings, reprojection error, paths")
