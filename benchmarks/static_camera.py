"""Issue 25 "Static cameras": the camera's integrated motion and a standing person's path, before/after.

Runs the real stage-5 pipeline (``optimize_from_config``, method glamr) on synthetic two-person scenes (person 0
standing, person 1 walking at 1 m/s) whose camera steps are measured with noise and a slow pan bias
(``cam_rel``), under three settings: ``steps`` (the vo term only: ``optim.camera_motion=moving``, vo_chain 0),
``chained`` (moving + vo_chain) and ``auto`` (the default: static detection). Prints per setting the largest
camera error of any frame against the truth (rotation degrees, camera-centre metres, motion from the first
frame) and the people's world paths (m). ``--mode pan`` films the same people with a panning camera and its
measured steps (the moving-camera check).

    python benchmarks/static_camera.py --infiller X.ckpt --traj-pred Y.ckpt [--frames 300] [--mode static|pan] [overrides ...]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))  # the scene builder shared with tests/test_optim_static.py

SETTINGS = {"steps": ["optim.camera_motion=moving", "optim.stages.warmup.weights.vo_chain=0",
                      "optim.stages.main.weights.vo_chain=0"],
            "chained": ["optim.camera_motion=moving"],
            "auto": []}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--infiller", required=True)
    ap.add_argument("--traj-pred", required=True)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--mode", default="static", choices=["static", "pan"])
    ap.add_argument("--noise-deg", type=float, default=0.02)
    ap.add_argument("--bias-deg", type=float, default=0.002)
    ap.add_argument("--noise-m", type=float, default=0.001)
    ap.add_argument("--optim", default="default")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("overrides", nargs="*", help="optimize config overrides for every setting, e.g. optim.stages.main.weights.pen=0")
    a = ap.parse_args()

    from conftest import compose
    from static_scenes import camera_drift, measured_steps, path_length, static_two_people

    from glamr.body import build_body_model
    from glamr.optim.pipeline import Networks, optimize_from_config
    from glamr.optimize import load_network

    base = [f"infiller_ckpt={a.infiller}", f"traj_pred_ckpt={a.traj_pred}", "progress=false", f"optim={a.optim}",
            f"dataset.camera.modes=[{a.mode}]", "dataset.camera.jitter_prob=0", "estimator@dataset.estimator=clean",
            *a.overrides]
    cfg = compose("optimize", base)
    body = build_body_model(cfg.body)
    sc = static_two_people(cfg.dataset, body, a.frames, a.seed)
    sc.cam_rel, sc.cam_rel_w = measured_steps(sc.gt_T_w2c, a.noise_deg, a.bias_deg, a.noise_m, a.seed)
    nets = Networks(body, load_network(cfg, "infiller_ckpt"), load_network(cfg, "traj_pred_ckpt"))
    true_paths = [path_length(p.gt_trans) for p in sc.persons]
    print(f"{a.mode} camera, {a.frames} frames, measured steps: noise {a.noise_deg} deg + bias {a.bias_deg} deg "
          f"per step, {a.noise_m} m; true paths {true_paths[0]:.2f} / {true_paths[1]:.2f} m; optim={a.optim}")
    # the people's closest approach in the truth: where their bodies overlap, L_pen (a prior that people do not
    # interpenetrate) pushes them apart, and the standing person's path shows it
    (p0, p1), common = sc.persons, np.intersect1d(sc.persons[0].frames, sc.persons[1].frames)
    ja = np.asarray(p0.gt_joints)[np.searchsorted(p0.frames, common)][..., :2]
    jb = np.asarray(p1.gt_joints)[np.searchsorted(p1.frames, common)][..., :2]
    gap = np.linalg.norm(ja[:, :, None] - jb[:, None], axis=-1).min(axis=(1, 2))
    print(f"closest approach of the two people (truth, ground distance between any two joints): {gap.min():.2f} m; "
          f"{int((gap < 0.25).sum())} of {len(gap)} frames under 0.25 m")
    print(f"{'setting':<9}{'mode':<16}{'measured':>18}{'cam deg':>9}{'cam m':>8}{'stand m':>9}{'walk m':>8}{'s':>6}")
    for name, extra in SETTINGS.items():
        c = compose("optimize", base + extra)
        t0 = time.perf_counter()
        res, info = optimize_from_config(sc, nets, c, "glamr")
        cm = info["camera_motion"]
        deg, m = camera_drift(res.T_w2c, sc.gt_T_w2c)
        print(f"{name:<9}{cm['mode'] + '/' + cm['by']:<16}{cm['deg']:>8.2f} deg {cm['m']:>5.3f} m{deg:>9.2f}{m:>8.3f}"
              f"{path_length(res.trans[0]):>9.2f}{path_length(res.trans[1]):>8.2f}{time.perf_counter() - t0:>6.0f}",
              flush=True)


if __name__ == "__main__":
    main()
