"""Skeleton FK throughput on CPU: joints per second for 64 x 300 frames, forward and forward+backward.

    python benchmarks/body_fk.py [--batch 64] [--frames 300] [--repeats 10]
"""
from __future__ import annotations

import argparse
import time

import torch

from glamr.body import SkeletonBodyModel


def bench(fn, repeats: int) -> float:
    fn()  # warm-up
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=10)
    args = ap.parse_args()
    model = SkeletonBodyModel()
    g = torch.Generator().manual_seed(0)
    B, T = args.batch, args.frames
    pose = torch.randn(B, T, 23, 6, generator=g)
    root = torch.randn(B, T, 6, generator=g)
    transl = torch.randn(B, T, 3, generator=g)
    betas = torch.zeros(B, 1, 4)
    n_joints = B * T * 24

    def fwd():
        with torch.no_grad():
            model(pose, root, betas=betas, transl=transl)

    p = pose.clone().requires_grad_(True)

    def fwd_bwd():
        model(p, root, betas=betas, transl=transl).joints.sum().backward()

    t_f = bench(fwd, args.repeats)
    t_fb = bench(fwd_bwd, args.repeats)
    print(f"skeleton FK, {B}x{T} frames, {torch.get_num_threads()} threads")
    print(f"forward:          {t_f * 1e3:8.1f} ms  {n_joints / t_f / 1e6:8.2f} M joints/s")
    print(f"forward+backward: {t_fb * 1e3:8.1f} ms  {n_joints / t_fb / 1e6:8.2f} M joints/s")


if __name__ == "__main__":
    main()
