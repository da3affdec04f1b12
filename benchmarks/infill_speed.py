"""Inference speed on CPU: infill one minute of motion (1,800 frames at 30 fps, half of the frames occluded
in gaps, one sample) and predict its global trajectory.

    python benchmarks/infill_speed.py                      # paper-sized networks, random weights
    python benchmarks/infill_speed.py --size cpu           # the CPU experiments' sizes
    python benchmarks/infill_speed.py --infiller run/checkpoints/last.ckpt --traj-pred other/last.ckpt

Goal: infilling <= 2 s. Speed does not depend on the weights, so no checkpoint is needed.
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from glamr.models.infiller import InfillerModule, infill, window_split
from glamr.models.traj_pred import TrajPredModule, predict_trajectory

CPU_SIZES = {
    "infiller": dict(d_model=64, nhead=4, num_layers=2, ff_dim=128, dropout=0.1, mlp_hidden=[128, 64], latent_dim=32),
    "traj_pred": dict(lstm_hidden=64, lstm_layers=2, mlp_hidden=[128, 64], latent_dim=32),
}


def gap_mask(T: int, occluded_fraction: float, seed: int) -> np.ndarray:
    """Visibility with occluded gaps of 10-60 frames covering about ``occluded_fraction`` of the frames."""
    rng = np.random.default_rng(seed)
    vis = np.ones(T, bool)
    t = 10
    while t < T:
        gap = int(rng.integers(10, 61))
        vis[t:t + gap] = False
        t += gap + int(round(gap * (1 - occluded_fraction) / occluded_fraction * rng.uniform(0.5, 1.5)))
    return vis


def timed(fn, repeats: int) -> tuple[float, object]:
    out = fn()  # warm-up
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=1800)
    ap.add_argument("--occluded", type=float, default=0.5)
    ap.add_argument("--size", choices=("paper", "cpu"), default="paper")
    ap.add_argument("--infiller", help="infiller checkpoint (default: random weights)")
    ap.add_argument("--traj-pred", help="trajectory-predictor checkpoint (default: random weights)")
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's choice)")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    body = {"name": "skeleton"}
    if args.infiller:
        inf = InfillerModule.load_from_checkpoint(args.infiller, map_location="cpu")
    else:
        inf = InfillerModule(body=body, net=CPU_SIZES["infiller"] if args.size == "cpu" else None)
    if args.traj_pred:
        tp = TrajPredModule.load_from_checkpoint(args.traj_pred, map_location="cpu")
    else:
        tp = TrajPredModule(body=body, net=CPU_SIZES["traj_pred"] if args.size == "cpu" else None)
    inf.eval(), tp.eval()
    T = args.frames
    rng = np.random.default_rng(0)
    pose = torch.as_tensor(rng.normal(0, 0.2, (T, 23, 3)), dtype=torch.float32)
    vis = gap_mask(T, args.occluded, 0)
    h = int(inf.hparams.window)
    steps = window_split(T, h, inf.context, inf.lookahead)
    run = sum(not vis[f0:f1].all() for _, f0, f1 in steps)
    t_inf, filled = timed(lambda: infill(inf, pose, vis, 1, seed=0), args.repeats)
    t_tp, _ = timed(lambda: predict_trajectory(tp, filled[0], seed=0), args.repeats)
    n_inf = sum(p.numel() for p in inf.net.parameters()) / 1e6
    n_tp = sum(p.numel() for p in tp.net.parameters()) / 1e6
    print(f"{T} frames, {100 * (1 - vis.mean()):.0f}% occluded, torch threads {torch.get_num_threads()}")
    print(f"infill      : {t_inf:6.3f} s  ({n_inf:.2f} M params, window {h}, {run}/{len(steps)} windows "
          f"need the network)  goal <= 2 s: {'ok' if t_inf <= 2.0 else 'MISSED'}")
    print(f"traj predict: {t_tp:6.3f} s  ({n_tp:.2f} M params)")


if __name__ == "__main__":
    main()
