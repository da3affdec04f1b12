"""How far the trajectory predictor walks a scene's people on the front end's poses vs on their true poses.

    PYTHONPATH=src python benchmarks/predictor_reading.py [--traj-pred LABEL=CKPT ...] [--min-frames 60] \\
        [optimize.py overrides ...]

e.g. ``dataset=rendered dataset.front_end=video`` (the rendered benchmark through the real video front end; its
videos and records come from the cache that ``benchmarks/rendered_split.py`` fills). Per person of the split's
scenes, on its longest run of at least ``--min-frames`` visible frames: the true ground path length, the
median angle between the person's true ground velocity and the camera's optical axis (0: walking along it),
the front end's hip swing relative to the truth (std over the run of the hips' flexion, the x component of
their axis-angle), and for each predictor its prior-mean path length on the estimated poses (smoothed as
stage 5 smooths them, ``optim.pose_smooth_sigma``) and on the true poses, both divided by the true length.
The totals are length-weighted (total predicted over total true). Default predictor:
``checkpoints/traj_pred.ckpt`` (``make demo``'s).
"""
from __future__ import annotations

import argparse
import sys

import numpy as np


def _longest_run(vis: np.ndarray) -> tuple[int, int]:
    """``(start, stop)`` of the longest run of true entries of ``vis`` ((0, 0) if none)."""
    from glamr.data.resample import true_runs

    starts, stops = true_runs(vis)
    if not len(starts):
        return 0, 0
    i = int(np.argmax(stops - starts))
    return int(starts[i]), int(stops[i])


def _path_length(xy: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(xy, axis=0), axis=-1).sum())


def _walk_angle(trans: np.ndarray, frames: np.ndarray, T_w2c: np.ndarray) -> float:
    """Median angle (deg, 0-90) between the ground velocity and the optical axis projected on the ground."""
    v = np.diff(trans[:, :2], axis=0)
    axis = np.linalg.inv(T_w2c[frames[:-1]])[:, :3, 2][:, :2]  # camera z in the world, ground part
    ok = (np.linalg.norm(v, axis=-1) > 1e-3) & (np.linalg.norm(axis, axis=-1) > 1e-6)
    if not ok.any():
        return float("nan")
    c = np.abs((v[ok] * axis[ok]).sum(-1)) / (np.linalg.norm(v[ok], axis=-1) * np.linalg.norm(axis[ok], axis=-1))
    return float(np.degrees(np.arccos(np.clip(np.median(c), 0.0, 1.0))))


def main(argv: list[str]) -> dict:
    import torch

    from glamr.config import compose
    from glamr.config.optim import optim_config
    from glamr.geometry import smooth_rotations
    from glamr.models.traj_infer import predict_trajectory
    from glamr.models.traj_pred import TrajPredModule
    from glamr.scenes.datasets import load_dataset
    from glamr.scenes.estimator import damp_depth_swing
    from glamr.utils.errors import UserError

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--traj-pred", action="append", default=[], metavar="LABEL=CKPT")
    ap.add_argument("--min-frames", type=int, default=60)
    ap.add_argument("--undamp", type=float, default=0.0,
                    help="give the estimated legs back the swing lost in depth (glamr.scenes.estimator.damp_depth_swing "
                         "with undo=True, through the estimated camera-frame root orientation) before predicting")
    args, overrides = ap.parse_known_args(argv)
    preds = []
    for item in args.traj_pred or ["make_demo=checkpoints/traj_pred.ckpt"]:
        label, sep, path = item.partition("=")
        if not sep:
            raise UserError(f"--traj-pred {item!r}: give LABEL=CKPT, e.g. --traj-pred demo=checkpoints/traj_pred.ckpt")
        try:
            preds.append((label, TrajPredModule.load_from_checkpoint(path, map_location="cpu").eval()))
        except FileNotFoundError:
            raise UserError(f"--traj-pred {item}: no such checkpoint (train one with `make demo`)") from None
    cfg = compose("optimize", ["progress=false", *overrides])
    sigma = float(optim_config(cfg.optim).pose_smooth_sigma)
    scenes = load_dataset(cfg.dataset, cfg.body, cfg.get("data"))
    rows = []
    for sc in scenes:
        for k, p in enumerate(sc.persons):
            if p.gt_body_pose is None or p.gt_trans is None:
                continue
            a, b = _longest_run(np.asarray(p.vis, bool))
            if b - a < args.min_frames:
                continue
            frames = np.asarray(p.frames)[a:b]
            true_len = _path_length(np.asarray(p.gt_trans)[a:b, :2])
            if true_len < 0.5:  # standing: a ratio of lengths means nothing
                continue
            vis = torch.ones(b - a, dtype=torch.bool)
            est_pose = np.nan_to_num(p.est_body_pose[a:b])
            if args.undamp > 0:
                est_pose = damp_depth_swing(est_pose, np.nan_to_num(p.est_root_orient[a:b]), args.undamp,
                                            round(float(sc.fps)), undo=True)
            est = smooth_rotations(torch.as_tensor(est_pose, dtype=torch.float32), vis, sigma)
            gt = torch.as_tensor(p.gt_body_pose[a:b], dtype=torch.float32)
            hip = lambda x: float(np.asarray(x)[:, [0, 1], 0].std(0).mean())  # noqa: E731
            row = {"scene": sc.name, "person": k, "frames": b - a, "true_m": true_len,
                   "angle_deg": _walk_angle(np.asarray(p.gt_trans)[a:b], frames, np.asarray(sc.gt_T_w2c))
                   if sc.gt_T_w2c is not None else float("nan"),
                   "hip_swing": hip(est) / max(hip(gt), 1e-6)}
            for label, m in preds:
                for name, pose in (("est", est), ("gt", gt)):
                    with torch.no_grad():
                        tr = predict_trajectory(m, pose, mean=True, fps=float(sc.fps))["trans"][0].numpy()
                    row[f"{label}:{name}_m"] = _path_length(tr[:, :2])
            rows.append(row)
    if not rows:
        raise UserError(f"no person with a visible run of >= {args.min_frames} frames and a true path in this split")
    labels = [lab for lab, _ in preds]
    head = "| scene | person | frames | true path (m) | angle to optical axis | hip swing est/true |" + "".join(
        f" {lab} est/true | {lab} gt/true |" for lab in labels)
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    for r in rows:
        print(f"| {r['scene']} | {r['person']} | {r['frames']} | {r['true_m']:.2f} | {r['angle_deg']:.0f}° | "
              f"{r['hip_swing']:.2f} |" + "".join(f" {r[f'{lab}:est_m'] / r['true_m']:.2f} | "
                                                 f"{r[f'{lab}:gt_m'] / r['true_m']:.2f} |" for lab in labels))
    total = sum(r["true_m"] for r in rows)
    summary = {"people": len(rows), "hip_swing_mean": float(np.mean([r["hip_swing"] for r in rows]))}
    print(f"\n{len(rows)} people, {total:.1f} m walked; mean hip swing est/true {summary['hip_swing_mean']:.2f}")
    for lab in labels:
        est = sum(r[f"{lab}:est_m"] for r in rows) / total
        gtr = sum(r[f"{lab}:gt_m"] for r in rows) / total
        along = [r for r in rows if r["angle_deg"] < 45]
        al = sum(r[f"{lab}:est_m"] for r in along) / sum(r["true_m"] for r in along) if along else float("nan")
        summary[lab] = {"est_over_true": est, "gt_over_true": gtr, "est_over_true_along_axis": al}
        print(f"{lab}: path on the front end's poses {est:.2f} of the true length, on the true poses {gtr:.2f}; "
              f"people walking within 45° of the optical axis ({len(along)}): {al:.2f}")
    return summary


if __name__ == "__main__":
    from glamr.utils.errors import report_user_errors

    report_user_errors(main)(sys.argv[1:])
