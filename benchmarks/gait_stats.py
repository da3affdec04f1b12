"""Gait statistics of real locomotion clips against the procedural generator's walks and runs.

    python benchmarks/gait_stats.py [--bvh /work/shared/data/bvh/bandai_locomotion] [--sequences 24]

Per group (real walks, walk-turns, runs from the BVH file names; procedural forward walks and runs from the
generator's activity labels, whole segments less 0.5 s at each end), medians of: speed (m/s); stride
frequency (Hz, one cycle of one leg, from the left-minus-right ankle's forward offset in the pelvis frame);
leg sweep per speed (that offset's 5-95% range over the speed, s); pelvis yaw swing (deg, half the range of
the heading minus its 1 s running mean); the shoulder line's yaw ahead of the pelvis per turn rate (rad per
rad/s, turning groups only); toe-out (deg, ankle-to-toe direction in the pelvis frame, outward +).
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

SHARED_BVH = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "bvh" / "bandai_locomotion"


def clip_stats(trans: np.ndarray, heading: np.ndarray, local: np.ndarray, fps: float = 30.0) -> dict[str, float]:
    """Statistics of one clip: root ``trans (T, 3)`` z-up, unwrapped ``heading (T,)`` rad, pelvis-frame joints
    ``local (T, 24, 3)`` (x left, y up, z forward)."""
    from scipy.ndimage import uniform_filter1d

    speed = float(np.linalg.norm(np.diff(trans[:, :2], axis=0), axis=-1).mean() * fps)
    d = local[:, 7, 2] - local[:, 8, 2]
    x = (d - d.mean()) * np.hanning(len(d))
    F, f = np.abs(np.fft.rfft(x, 4096)), np.fft.rfftfreq(4096, 1 / fps)
    F[f < 0.4] = 0
    rate = (heading[-1] - heading[0]) / ((len(heading) - 1) / fps)
    sh = local[:, 16] - local[:, 17]
    swing = heading - uniform_filter1d(heading, int(fps) | 1, mode="nearest")
    toe = [side * np.degrees(np.median(np.arctan2(*(local[:, t] - local[:, a])[:, [0, 2]].T)))
           for a, t, side in ((7, 10, 1.0), (8, 11, -1.0))]
    return {"speed": speed, "stride_hz": float(f[F.argmax()]),
            "sweep_per_speed": float((np.percentile(d, 95) - np.percentile(d, 5)) / max(speed, 1e-6)),
            "pelvis_swing_deg": float(np.degrees(np.ptp(swing[10:-10])) / 2) if len(swing) > 30 else float("nan"),
            "turn_dps": float(np.degrees(rate)),
            "lead_per_rate": float(np.arctan2(-sh[:, 2], sh[:, 0]).mean() * np.sign(rate) / abs(rate))
            if abs(rate) > 0.2 else float("nan"),
            "toe_out_deg": float(np.mean(toe))}


def _heading(root_orient: np.ndarray) -> np.ndarray:
    import torch

    from glamr.geometry import aa_to_matrix, heading_angle

    return np.unwrap(heading_angle(aa_to_matrix(torch.as_tensor(root_orient))).numpy().astype(np.float64))


def real_groups(root: str) -> dict[str, list[dict[str, float]]]:
    import hydra

    from glamr.config import compose

    cfg = compose("train", ["data=bvh", f"data.root={Path(root).resolve()}"])
    dm = hydra.utils.instantiate(cfg.data, _recursive_=False)
    dm.setup()
    out: dict[str, list] = {"real walk": [], "real walk-turn": [], "real run": []}
    for split in ("train", "val", "test"):
        a = dm.splits[split]
        for i in range(a.num_sequences):
            s, e = int(a.offsets[i]), int(a.offsets[i + 1])
            name = str(a.names[i])
            group = "real walk-turn" if "walk-turn" in name else "real run" if "_run_" in name else \
                "real walk" if "_walk_" in name else None
            if group and e - s >= 45:
                out[group].append(clip_stats(a.trans[s:e], _heading(a.root_orient[s:e]), a.joints_local[s:e]))
    return out


def procedural_groups(n: int) -> dict[str, list[dict[str, float]]]:
    import torch

    from glamr.body import SkeletonBodyModel
    from glamr.data.synthetic import generate_motion

    body = SkeletonBodyModel()
    out: dict[str, list] = {"procedural walk": [], "procedural walk-turn": [], "procedural run": []}
    for s in generate_motion(n, 300, seed=7, body=body):
        local = body(torch.as_tensor(s.body_pose, dtype=torch.float32)).joints.numpy()
        h = _heading(s.root_orient)
        for kind, a, b in s.meta["activities"]:
            a, b = a + 15, b - 15
            if kind not in ("walk", "run") or b - a < 45:
                continue
            st = clip_stats(s.trans[a:b], h[a:b], local[a:b])
            if st["speed"] < 0.5 or st["sweep_per_speed"] > 5:  # backward walks, starts and stops
                continue
            group = "procedural run" if kind == "run" else \
                "procedural walk-turn" if abs(st["turn_dps"]) > 10 else "procedural walk"
            out[group].append(st)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bvh", default=str(SHARED_BVH), help="folder of real locomotion BVH (Bandai-style names)")
    ap.add_argument("--sequences", type=int, default=24, help="procedural sequences of 10 s")
    args = ap.parse_args()
    groups = {**real_groups(args.bvh), **procedural_groups(args.sequences)}
    keys = ["speed", "stride_hz", "sweep_per_speed", "pelvis_swing_deg", "lead_per_rate", "toe_out_deg"]
    print("| group | n | " + " | ".join(keys) + " |")
    print("|---|---:|" + "---:|" * len(keys))
    for g, rows in groups.items():
        cells = [f"{np.nanmedian([r[k] for r in rows]):.2f}" if rows else "–" for k in keys]
        print(f"| {g} | {len(rows)} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    main()
