"""World-view exports (``glamr.video.world_view.render_world_view``): seconds for the png alone and png + mp4.

Wall-clock and CPU seconds of this process (the CPU figure is the one to compare on a shared machine).

Synthetic results the size of the README clip (178 frames, 1 person, 960x540) and of a longer scene
(600 frames, 3 people); people walk on curves, the camera follows the first one.

    python benchmarks/world_view.py [--repeats 1] [--sizes 178x1,600x3]
"""
from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np


def synthetic(F: int, P: int, fps: float = 23.976, seed: int = 0) -> tuple[SimpleNamespace, object]:
    """A scene (the fields the world view reads) and a result: ``P`` walkers, a camera 6 m behind the first."""
    from glamr.eval.results import ResultRecord
    from glamr.scenes.synthetic import look_at

    rng = np.random.default_rng(seed)
    t = np.arange(F) / fps
    joints = np.zeros((P, F, 24, 3))
    offsets = rng.normal(0, 0.2, (24, 3))
    offsets[:, 2] += 0.9
    for i in range(P):
        a0, turn = rng.uniform(0, 2 * math.pi), rng.uniform(-0.15, 0.15)
        head = a0 + turn * t
        step = np.cumsum(np.stack([np.cos(head), np.sin(head)], -1) * 1.3 / fps, 0) + rng.uniform(-3, 3, 2)
        joints[i] = np.concatenate([step, np.zeros((F, 1))], -1)[:, None] + offsets
    if P > 1:
        joints[1:, : F // 5] = np.nan  # the others enter later
    target = joints[0, :, 0]
    back = np.gradient(target, axis=0)
    back = -back / np.linalg.norm(back, axis=-1, keepdims=True).clip(1e-9)
    T = look_at(target + 6 * back + np.array([0, 0, 0.6]), target)
    f = 0.5 * 960 / math.tan(math.radians(30))
    K = np.array([[f, 0, 480], [0, f, 270], [0, 0, 1.0]])
    scene = SimpleNamespace(name=f"synthetic_{P}p_{F}f", fps=fps, num_frames=F, image_size=np.array([960, 540]), K=K)
    res = ResultRecord(T_w2c=T.astype(np.float32), joints=joints.astype(np.float32),
                       root_orient=np.zeros((P, F, 3), np.float32), trans=joints[:, :, 0].astype(np.float32))
    return scene, res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--sizes", default="178x1,600x3", help="frames x people, comma-separated")
    args = ap.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    from glamr.video.world_view import render_world_view

    with tempfile.TemporaryDirectory() as d:
        out = Path(d)
        for size in args.sizes.split(","):
            F, P = (int(v) for v in size.split("x"))
            scene, res = synthetic(F, P)
            best = {k: [math.inf, math.inf] for k in ("png", "png+mp4")}  # wall, cpu
            for _ in range(args.repeats):
                for key, mp4 in (("png", None), ("png+mp4", out / "w.mp4")):
                    t0, c0 = time.perf_counter(), time.process_time()
                    render_world_view(scene, res, out / "w.png", mp4, progress=False)
                    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
                    best[key] = [min(best[key][0], wall), min(best[key][1], cpu)]
            vw, vc = (best["png+mp4"][k] - best["png"][k] for k in (0, 1))
            print(f"{F} frames, {P} people: png {best['png'][0]:.2f} s (cpu {best['png'][1]:.2f} s), png+mp4 "
                  f"{best['png+mp4'][0]:.2f} s (cpu {best['png+mp4'][1]:.2f} s); video {vw:.2f} s wall, "
                  f"{vc:.2f} s cpu = {1000 * vc / F:.1f} ms/frame", flush=True)


if __name__ == "__main__":
    main()
