"""The rendered benchmark's video front end and its report (:mod:`glamr.scenes.rendered` renders the scenes).

:func:`video_scene` runs detection + tracking + MediaPipe (:mod:`glamr.video.track`), the initial pose fit
(:mod:`glamr.video.pose_fit`) and the camera motion on the ground (:mod:`glamr.video.camera_motion`) on a
rendered mp4 and gives the scene record; each estimated track is associated to the ground-truth person its
boxes overlap most (:func:`associate`) and carries that person's ground truth on its frames; the front end's
own numbers (:func:`front_end_numbers`) go into ``scene.meta["front_end"]``. :func:`front_end_report` and
:func:`front_end_markdown` gather them with every method's path-length ratios and foot heights into
``front_end.json`` / ``front_end.md`` of a results folder.
"""
from __future__ import annotations

import dataclasses
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..body.joints import JOINT_INDEX
from ..config import to_plain as _plain
from ..geometry.alignment import similarity_transform
from .record import SceneRecord

__all__ = ["associate", "video_scene", "front_end_numbers", "focal_numbers", "front_end_report", "front_end_markdown",
           "write_front_end_report"]

log = logging.getLogger(__name__)


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    x0, y0 = np.maximum(a[..., 0], b[..., 0]), np.maximum(a[..., 1], b[..., 1])
    x1, y1 = np.minimum(a[..., 2], b[..., 2]), np.minimum(a[..., 3], b[..., 3])
    inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
    area = lambda q: np.clip(q[..., 2] - q[..., 0], 0, None) * np.clip(q[..., 3] - q[..., 1], 0, None)  # noqa: E731
    with np.errstate(invalid="ignore", divide="ignore"):
        out = inter / (area(a) + area(b) - inter)
    return np.nan_to_num(out, nan=0.0)


def _gt_box_at(person: dict, F: int) -> np.ndarray:
    box = np.full((F, 4), np.nan)
    box[person["frames"]] = person["bbox"]
    return box


def associate(tracks: list, gt: dict, F: int, min_iou: float) -> dict[str, Any]:
    """Each estimated track (``frames``, ``bbox``) -> the ground-truth person whose visible-pixel box it
    overlaps most often (IoU >= ``min_iou`` on a frame labels that frame), or -1.

    Returns ``person (N,)``, ``labels`` (per track, per frame the best person or -1), ``switches`` (changes of
    the label along a track, unlabelled frames skipped) and ``fragments`` (tracks per found person).
    """
    gt_boxes = np.stack([_gt_box_at(p, F) for p in gt["people"]]) if gt["people"] else np.zeros((0, F, 4))
    person, labels, switches = [], [], 0
    for tr in tracks:
        fr = np.asarray(tr.frames)
        iou = _iou(np.asarray(tr.bbox, np.float64)[None], gt_boxes[:, fr])  # (P, T)
        best = np.where(iou.max(0) >= min_iou, iou.argmax(0), -1) if len(gt_boxes) else np.full(len(fr), -1)
        labels.append(best)
        seq = best[best >= 0]
        switches += int((np.diff(seq) != 0).sum()) if len(seq) > 1 else 0
        person.append(int(np.bincount(seq).argmax()) if len(seq) else -1)
    frags = [sum(1 for q in person if q == k) for k in range(len(gt["people"]))]
    return {"person": np.array(person, np.int64), "labels": labels, "switches": switches, "fragments": frags}


def front_end_numbers(scene: SceneRecord, gt: dict, assoc: dict, body: Any, min_visibility: float,
                      detect_iou: float) -> dict[str, Any]:
    """Detection recall, identity switches, frames tracked, 2D keypoint error (px) and the initial fit's
    camera-frame depth error, over the ground-truth people's visible frames (visibility >= ``min_visibility``
    and every joint in front of the camera)."""
    F = int(scene.num_frames)
    P = len(gt["people"])
    visible = np.zeros((P, F), bool)
    for k, p in enumerate(gt["people"]):
        visible[k, p["frames"]] = (p["visibility"] >= min_visibility) & (p["depth"] > 0.1).all(-1) & (p["pixels"] > 0)
    gt_boxes = np.stack([_gt_box_at(p, F) for p in gt["people"]]) if P else np.zeros((0, F, 4))
    detected = np.zeros((P, F), bool)
    tracked = np.zeros((P, F), bool)
    kp_err, depth_err, depth_rel = [], [], []
    for n, tr in enumerate(scene.persons):
        fr = np.asarray(tr.frames)
        vis = np.asarray(tr.vis)
        iou = _iou(np.asarray(tr.bbox, np.float64)[None], gt_boxes[:, fr]) if P else np.zeros((0, len(fr)))
        for k in range(P):
            detected[k, fr[vis & (iou[k] >= detect_iou)]] = True
    for tr, k in zip(scene.persons, assoc["kept_person"]):
        fr = np.asarray(tr.frames)
        vis = np.asarray(tr.vis)
        p = gt["people"][k]
        idx = np.searchsorted(p["frames"], fr)
        ok = vis & visible[k, fr]
        tracked[k, fr[ok]] = True
        if not ok.any():
            continue
        uv = p["joints2d"][idx[ok]]
        kp = np.asarray(tr.kp2d)[ok]
        c = kp[..., 2] > 0
        kp_err.append(np.linalg.norm(kp[..., :2] - uv, axis=-1)[c])
        f32 = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float32)  # noqa: E731
        with torch.no_grad():
            jc = body(f32(tr.est_body_pose[ok]), global_orient=f32(tr.est_root_orient[ok]),
                      betas=f32(tr.est_betas), transl=f32(tr.est_trans[ok])).joints[:, 0].double().numpy()
        z_gt = p["depth"][idx[ok], 0]
        depth_err.append(np.abs(jc[:, 2] - z_gt))
        depth_rel.append(jc[:, 2] / z_gt)
    cat = lambda xs: np.concatenate(xs) if xs else np.zeros(0)  # noqa: E731
    kp_all, de, dr = cat(kp_err), cat(depth_err), cat(depth_rel)
    nv = int(visible.sum())
    med = lambda x: None if len(x) == 0 else float(np.median(x))  # noqa: E731
    return {
        "gt_people": P, "people_found": int(sum(1 for f in assoc["fragments"] if f > 0)),
        "tracks": int(len(assoc["person"])), "false_tracks": int((assoc["person"] < 0).sum()),
        "identity_switches": int(assoc["switches"]), "visible_frames": nv,
        "detection_recall": None if nv == 0 else float((detected & visible).sum() / nv),
        "frames_tracked": None if nv == 0 else float((tracked & visible).sum() / nv),
        "kp2d_error_px_median": med(kp_all), "kp2d_error_px_mean": None if len(kp_all) == 0 else float(kp_all.mean()),
        "depth_error_m_median": med(de), "depth_ratio_median": med(dr),
    }


def _fov_deg(focal: float, image_size) -> float:
    return float(np.degrees(2 * np.arctan(0.5 * max(float(v) for v in image_size) / float(focal))))


def focal_numbers(tracks: list, image_size, K: np.ndarray) -> dict[str, Any]:
    """The people's focal-length estimate (:func:`glamr.video.intrinsics.estimate_focal_from_tracks`) against
    the render's known ``K``: fields of view along the longer image side, and ``focal_ratio`` = estimated /
    true focal, the factor by which the estimate scales every camera-frame depth (a body of known size at
    ``z = f * size / pixels``) and so the recovered world's metric scale. ``None`` values: no estimate."""
    from ..video.intrinsics import estimate_focal_from_tracks

    f_true = float(K[0, 0])
    out: dict[str, Any] = {"true_focal_px": f_true, "true_fov_deg": _fov_deg(f_true, image_size), "focal_px": None,
                           "fov_deg": None, "focal_ratio": None, "samples": 0, "at_bound": None}
    try:
        est = estimate_focal_from_tracks(tracks, image_size)
    except ValueError as e:  # nobody seen with enough landmarks
        log.info("focal length not estimated: %s", e)
        return out
    out.update({"focal_px": float(est.focal), "fov_deg": float(est.fov_deg), "focal_ratio": float(est.focal) / f_true,
                "samples": int(est.samples), "at_bound": bool(est.at_bound)})
    return out


def video_scene(video: Path, gt: dict, cfg: Any, body: Any, name: str) -> SceneRecord:
    """The video front end on ``video`` -> a scene record whose tracks carry their associated person's ground
    truth (unassociated tracks are left out and counted in ``meta["front_end"]``)."""
    from ..utils.console import filtered_stderr
    from ..video.camera_motion import estimate_camera_motion
    from ..video.frames import iter_frames, probe_video
    from ..video.pose_fit import fit_scene
    from ..video.track import TrackSet, track_video

    info = probe_video(video)
    F = int(gt["T_w2c"].shape[0])
    K = np.asarray(gt["K"], np.float64)
    t0 = time.perf_counter()
    with filtered_stderr():
        tracks = track_video(iter_frames(video), info.num_frames, _plain(cfg.track), progress=False)
    t_track = time.perf_counter() - t0
    ts = TrackSet(video=str(video), fps=float(cfg.fps), image_size=info.image_size, num_frames=F, tracks=tracks)
    assoc = associate(tracks, gt, F, float(cfg.associate_iou))
    focal = focal_numbers(tracks, info.image_size, K)
    if bool(cfg.focal_estimate) and focal["focal_px"] is not None:  # the front end works with the estimate
        K = K.copy()
        K[0, 0] = K[1, 1] = focal["focal_px"]
    focal["used"] = bool(cfg.focal_estimate) and focal["focal_px"] is not None
    t0 = time.perf_counter()
    scene = fit_scene(ts, body, K, name=name, cfg=_plain(cfg.pose), progress=False) if tracks else SceneRecord(
        name=name, fps=float(cfg.fps), image_size=np.asarray(info.image_size), K=K.astype(np.float32),
        num_frames=F, persons=[], source="rendered")
    t_pose = time.perf_counter() - t0
    kept, kept_person = [], []
    for tr, k in zip(scene.persons, assoc["person"]):
        if k < 0:
            continue
        p = gt["people"][int(k)]
        inside = np.isin(tr.frames, p["frames"])
        if inside.sum() < 2:
            continue
        lo, hi = np.flatnonzero(inside)[[0, -1]]
        tr = tr.slice(int(lo), int(hi) + 1) if (lo, hi) != (0, len(tr.frames) - 1) else tr
        idx = np.searchsorted(p["frames"], tr.frames)
        kept.append(dataclasses.replace(tr, gt_body_pose=p["body_pose"][idx], gt_root_orient=p["root_orient"][idx],
                                        gt_trans=p["trans"][idx], gt_betas=p["betas"], gt_joints=p["joints"][idx],
                                        id=f"{tr.id}->person{int(k)}"))
        kept_person.append(int(k))
    assoc["kept_person"] = kept_person
    scene = dataclasses.replace(scene, persons=kept, gt_T_w2c=np.asarray(gt["T_w2c"], np.float32), source="rendered")
    t0 = time.perf_counter()
    cm_info: dict[str, Any] = {"measured_steps": 0}
    if kept and bool(cfg.camera_motion.enabled):
        try:
            cm = estimate_camera_motion(iter_frames(video), scene, body, _plain(cfg.camera_motion), progress=False)
            n = int((cm.weight > 0).sum())
            cm_info = {"measured_steps": n, "path_m": float(cm.path_length)}
            if n:
                scene = dataclasses.replace(scene, cam_rel=cm.rel, cam_rel_w=cm.weight)
        except ValueError as e:  # nobody visible: nothing to find the ground from
            log.warning("%s: no camera motion measured (%s)", video.name, e)
    t_cm = time.perf_counter() - t0
    fe = front_end_numbers(scene, gt, assoc, body, float(cfg.min_visibility), float(cfg.associate_iou))
    T = np.asarray(gt["T_w2c"], np.float64)
    cam_c = -np.einsum("fji,fj->fi", T[:, :3, :3], T[:, :3, 3])
    fe.update({"camera_motion": {**cm_info, "gt_path_m": float(np.linalg.norm(np.diff(cam_c, axis=0), axis=-1).sum())},
               "focal": focal,
               "seconds": {"track": round(t_track, 2), "pose": round(t_pose, 2), "camera_motion": round(t_cm, 2)}})
    meta = {**scene.meta, "video": str(video), "front_end": fe, "estimator": "video front end (mediapipe)"}
    return dataclasses.replace(scene, meta=meta).validate()


def _path(x: np.ndarray) -> float:
    x = x[np.isfinite(x).all(-1)]
    return float(np.linalg.norm(np.diff(x, axis=0), axis=-1).sum()) if len(x) > 1 else float("nan")


def _world_scale(est: np.ndarray, gt: np.ndarray) -> float:
    """The recovered world's scale against the truth from one person's root path: the scale ``s`` of the
    similarity ``s R x + t`` that best maps the true root positions ``(T, 3)`` onto the estimated ones (frames
    where both are finite; 1: metric scale right). Fitted in this direction, zero-mean noise on the estimate
    (frame-to-frame jitter, per-frame depth errors) does not bias it, unlike a path-length ratio."""
    ok = np.isfinite(est).all(-1) & np.isfinite(gt).all(-1)
    if ok.sum() < 3:
        return float("nan")
    _, _, s = similarity_transform(torch.as_tensor(gt[ok], dtype=torch.float64),
                                   torch.as_tensor(est[ok], dtype=torch.float64))
    return float(s)


#: the toe joints (left_foot, right_foot) whose lower one stands on the ground
_TOES = tuple(JOINT_INDEX[n] for n in ("left_foot", "right_foot"))


def front_end_report(scenes: list[SceneRecord], results_dir: Path, methods: list[str]) -> dict[str, Any]:
    """The split's front-end numbers (sums and frame-weighted means of ``meta["front_end"]``) and, per method,
    the metric-scale ratios of the recovered world: person root path length / ground truth and camera path
    length / ground truth (medians over people and sequences)."""
    from ..eval.results import load_result

    fes = [s.meta.get("front_end") for s in scenes if s.meta.get("front_end")]
    fes += [f for s in scenes for f in s.meta.get("front_end_empty", [])]
    out: dict[str, Any] = {"sequences": len(scenes) + sum(len(s.meta.get("front_end_empty", [])) for s in scenes)}
    if fes:
        nv = np.array([f["visible_frames"] for f in fes], np.float64)
        for key in ("gt_people", "people_found", "tracks", "false_tracks", "identity_switches", "visible_frames"):
            out[key] = int(sum(f[key] for f in fes))

        def wmean(key: str) -> float | None:
            v = np.array([np.nan if f[key] is None else f[key] for f in fes], np.float64)
            ok = np.isfinite(v) & (nv > 0)
            return float((v[ok] * nv[ok]).sum() / nv[ok].sum()) if ok.any() else None

        for key in ("detection_recall", "frames_tracked", "kp2d_error_px_median", "depth_error_m_median",
                    "depth_ratio_median"):
            out[key] = wmean(key)
        cm = [f["camera_motion"] for f in fes]
        out["camera_motion_path_ratio"] = float(np.median([c["path_m"] / max(c["gt_path_m"], 1e-6)
                                                           for c in cm if c.get("path_m") is not None] or [np.nan]))
        foc = [f["focal"] for f in fes if f.get("focal")]
        est = [f for f in foc if f["focal_px"] is not None]
        med = lambda k, xs: float(np.median([x[k] for x in xs])) if xs else None  # noqa: E731
        out["focal"] = {"sequences_estimated": len(est), "sequences": len(foc), "fov_deg_median": med("fov_deg", est),
                        "true_fov_deg_median": med("true_fov_deg", foc), "focal_ratio_median": med("focal_ratio", est),
                        "focal_ratio_range": [min(x["focal_ratio"] for x in est), max(x["focal_ratio"] for x in est)]
                        if est else None, "used": any(x.get("used") for x in foc)}
    scale: dict[str, Any] = {}
    for m in methods:
        person_r, person_s, cam_r, foot, foot_gt = [], [], [], [], []
        for sc in scenes:
            f = Path(results_dir) / m / f"{sc.name}.npz"
            if not f.is_file():
                continue
            r = load_result(f, sc)
            for i, p in enumerate(sc.persons):
                gt_len = _path(np.asarray(p.gt_joints)[:, 0])
                est_len = _path(np.asarray(r.joints[i])[np.asarray(p.frames), 0])
                if gt_len > 0.5 and np.isfinite(est_len):
                    person_r.append(est_len / gt_len)
                    person_s.append(_world_scale(np.asarray(r.joints[i])[np.asarray(p.frames), 0],
                                                 np.asarray(p.gt_joints)[:, 0]))
                seen = np.asarray(p.frames)[np.asarray(p.vis, bool)]
                z = np.asarray(r.joints[i])[seen][:, list(_TOES), 2].min(-1)
                foot += z[np.isfinite(z)].tolist()
                foot_gt += np.asarray(p.gt_joints)[np.asarray(p.vis, bool)][:, list(_TOES), 2].min(-1).tolist()
            if sc.gt_T_w2c is not None:
                c = lambda T: -np.einsum("fji,fj->fi", T[:, :3, :3], T[:, :3, 3])  # noqa: E731
                g = _path(c(np.asarray(sc.gt_T_w2c, np.float64)))
                if g > 0.5:
                    cam_r.append(_path(c(np.asarray(r.T_w2c, np.float64))) / g)
        person_s = [x for x in person_s if np.isfinite(x)]
        scale[m] = {"person_path_ratio": float(np.median(person_r)) if person_r else None,
                    "world_scale": float(np.median(person_s)) if person_s else None,
                    "camera_path_ratio": float(np.median(cam_r)) if cam_r else None,
                    # the lower toe joint's height in the result's world (z up, ground z = 0) and in the truth
                    "foot_height_m": float(np.median(foot)) if foot else None,
                    "gt_foot_height_m": float(np.median(foot_gt)) if foot_gt else None}
    out["scale"] = scale
    return out


def front_end_markdown(rep: dict[str, Any]) -> str:
    fmt = lambda v, d=2: "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.{d}f}"  # noqa: E731
    lines = ["## Front end (rendered ground truth)", ""]
    if "gt_people" in rep:
        rows = [("people found", f"{rep['people_found']} of {rep['gt_people']} ({rep['tracks']} tracks, "
                                 f"{rep['false_tracks']} unassociated)"),
                ("identity switches", str(rep["identity_switches"])),
                ("detection recall", f"{fmt(rep['detection_recall'])} (of {rep['visible_frames']} visible "
                                     "person-frames)"),
                ("frames tracked", fmt(rep["frames_tracked"])),
                ("2D keypoint error (median px)", fmt(rep["kp2d_error_px_median"], 1)),
                ("initial-fit pelvis depth error (median m)", fmt(rep["depth_error_m_median"])),
                ("initial-fit depth ratio est / gt", fmt(rep["depth_ratio_median"])),
                ("measured camera-motion path / gt", fmt(rep["camera_motion_path_ratio"]))]
        foc = rep.get("focal")
        if foc:
            rng = foc["focal_ratio_range"]
            rows += [("focal estimate: fov (deg) est / true", f"{fmt(foc['fov_deg_median'], 1)} / "
                      f"{fmt(foc['true_fov_deg_median'], 1)} (median of {foc['sequences_estimated']} of "
                      f"{foc['sequences']} sequences; " + ("used as K" if foc["used"] else "the render's K used")
                      + ")"),
                     ("focal estimate: scale error est / true focal (depths and world scale)",
                      f"{fmt(foc['focal_ratio_median'])}" + (f" ({fmt(rng[0])} - {fmt(rng[1])})" if rng else ""))]
        lines += ["| front end | value |", "|---|---|", *[f"| {k} | {v} |" for k, v in rows], ""]
    lines += ["| method | world scale est / gt | person path / gt | camera path / gt | foot height (m) "
              "| gt foot height (m) |", "|---|---|---|---|---|---|"]
    lines += [f"| {m} | {fmt(v.get('world_scale'))} | {fmt(v['person_path_ratio'])} | {fmt(v['camera_path_ratio'])} "
              f"| {fmt(v['foot_height_m'])} | {fmt(v['gt_foot_height_m'])} |" for m, v in rep["scale"].items()]
    lines += ["", "World scale: the median over people of the scale of the similarity that best maps the person's "
              "true root path onto the estimated one (1: metric scale right; per-frame noise does not bias it). Path ratios: root and "
              "camera-centre path lengths (sums of per-frame steps; frame-to-frame jitter lengthens them). Foot "
              "height: the median height of the lower toe joint on visible frames above the ground (z = 0) in "
              "the method's world and in the truth."]
    return "\n".join(lines) + "\n"


def write_front_end_report(scenes: list[SceneRecord], results_dir: Path, methods: list[str],
                           out_dir: Path | None = None) -> dict[str, Any]:
    """:func:`front_end_report` of the methods' results in ``results_dir``, written atomically as
    ``front_end.json`` and ``front_end.md`` into ``out_dir`` (default: ``results_dir``) and printed."""
    from ..utils.io import write_json_atomic, write_text_atomic

    out = Path(out_dir) if out_dir is not None else Path(results_dir)
    fe = front_end_report(scenes, Path(results_dir), list(methods))
    write_json_atomic(out / "front_end.json", fe)
    md = front_end_markdown(fe)
    write_text_atomic(out / "front_end.md", md)
    print(md)
    return fe
