"""Data throughput: frames per second sampled by one worker from a cached AMASS-format split.

Writes synthetic motion as real AMASS-format ``.npz`` files (SMPL-H 156-dim poses, 120 fps), prepares them
with ``glamr.data.prepare``'s cache, then times ``MotionDataModule`` training batches in the main process
(one worker, ``num_workers=0``, one intra-op thread). Goal: >= 50,000 frames/s per worker.

    python benchmarks/data_throughput.py [--sequences 40] [--frames 900] [--window 50] [--batch 256]
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch


def write_amass_like(root: Path, n: int, frames: int) -> None:
    from glamr.data.synthetic import generate_motion

    for i, seq in enumerate(generate_motion(n, frames, seed=0)):
        T = seq.num_frames
        poses = np.zeros((T, 156), np.float64)
        poses[:, :3] = seq.root_orient
        poses[:, 3:66] = seq.body_pose[:, :21].reshape(T, 63)
        # 30 -> 120 fps by repetition is enough for a throughput test
        rep = lambda x: np.repeat(x, 4, axis=0)  # noqa: E731
        out = root / ("CMU" if i % 5 else "HumanEva") / f"s{i // 10:02d}" / f"{i:04d}_poses.npz"
        out.parent.mkdir(parents=True, exist_ok=True)
        np.savez(out, poses=rep(poses), trans=rep(seq.trans.astype(np.float64)), betas=np.zeros(16),
                 mocap_framerate=np.array(120.0), gender=np.array("neutral"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sequences", type=int, default=40)
    ap.add_argument("--frames", type=int, default=900)
    ap.add_argument("--window", type=int, default=50)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--epoch-frames", type=int, default=1_000_000)
    args = ap.parse_args()
    torch.set_num_threads(1)
    from glamr.data.datamodule import MotionDataModule

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "amass"
        write_amass_like(root, args.sequences, args.frames)
        dm = MotionDataModule(source="amass", root=str(root), window=args.window, batch_size=args.batch,
                              frames_per_epoch=args.epoch_frames, cache_dir=str(Path(tmp) / "cache"), seed=0)
        t0 = time.perf_counter()
        dm.prepare_data()
        dm.setup("fit")
        prep = time.perf_counter() - t0
        train = dm.splits["train"]
        loader = dm.train_dataloader()
        it = iter(loader)
        next(it)  # warm-up
        frames, t0 = 0, time.perf_counter()
        for batch in it:
            frames += batch["body_pose"].shape[0] * batch["body_pose"].shape[1]
            if time.perf_counter() - t0 > 5.0:
                break
        dt = time.perf_counter() - t0
    print(f"cached AMASS-format train split: {train.num_sequences} sequences, {train.num_frames} frames "
          f"(prepared in {prep:.1f} s)")
    print(f"window {args.window}, batch {args.batch}: {frames / dt:,.0f} frames/s per worker "
          f"({frames / dt / args.window:,.0f} windows/s; goal >= 50,000 frames/s)")


if __name__ == "__main__":
    main()
