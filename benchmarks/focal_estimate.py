"""Focal-length estimate (``glamr.video.intrinsics``) on projected skeletons of known focal: error vs noise.

Walking-like skeleton poses (the SMPL tree of the skeleton body model), upright, facing anywhere, seen by a
camera pitched by up to 15 deg, at a distance drawn from ``--dist`` metres and anywhere in a 960x540 image;
2D noise (pixels) on the keypoints and 3D noise (metres) on the shape, as MediaPipe's landmarks carry. The
error of the recovered focal is the error of the world's depth scale (depths go with the focal).

    python benchmarks/focal_estimate.py [--samples 180] [--trials 5] [--dist 3,10]
"""
from __future__ import annotations

import argparse
import math

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--samples", type=int, default=180, help="person-frames per clip (the README clip: 178)")
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--dist", default="3,10", help="person distance range (m)")
    args = ap.parse_args()
    from glamr.video.intrinsics import estimate_focal, synthetic_views

    dist = tuple(float(v) for v in args.dist.split(","))
    print(f"{args.samples} person-frames per clip, {args.trials} clips per row, distance {dist[0]:g}-{dist[1]:g} m")
    print("true fov | 2D noise px | 3D noise m | recovered fov (mean +- sd) | focal error |median| / max")
    for fov_true in (45.0, 60.0, 90.0):
        f_true = 480.0 / math.tan(math.radians(fov_true) / 2)
        for npx, n3 in ((0.0, 0.0), (1.0, 0.0), (2.0, 0.0), (2.0, 0.02), (2.0, 0.05)):
            errs, fovs = [], []
            for trial in range(args.trials):
                rng = np.random.default_rng(1000 * trial + int(fov_true))
                s, uv, w, a = synthetic_views(f_true, args.samples, rng, npx, n3, dist)
                est = estimate_focal(s, uv, w, (960, 540), anchor_uv=a)
                errs.append(est.focal / f_true - 1)
                fovs.append(est.fov_deg)
            e = np.abs(errs)
            print(f"{fov_true:7.0f}  | {npx:11.1f} | {n3:10.2f} | {np.mean(fovs):6.1f} +- {np.std(fovs):4.1f} deg"
                  f"        | {100 * np.median(e):5.1f}% / {100 * e.max():5.1f}%", flush=True)


if __name__ == "__main__":
    main()
