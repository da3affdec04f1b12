"""Global-optimization speed on one-minute synthetic scenes (1,800 frames at 30 fps), 1 and 3 people.

Runs the full method (infill, predict, Eq. 1 camera, the default 200 + 500 iteration schedule) on CPU and
prints seconds per scene (networks and optimization apart) and optimization iterations per second.
Goals on a 2-core machine: <= 20 s for 1 person, <= 45 s for 3 people.

    python benchmarks/optimize_speed.py [--infiller-ckpt checkpoints/infiller.ckpt --traj-pred-ckpt ...]
        [--people 1 3] [--seconds 60] [--threads N]

Without checkpoints, small untrained networks stand in: the optimization cost does not depend on them.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]


def compose(overrides: list[str]):
    from glamr.config import compose as glamr_compose

    return glamr_compose("optimize", overrides)


def networks(args):
    from glamr.models.infiller import InfillerModule
    from glamr.models.traj_pred import TrajPredModule

    if args.infiller_ckpt and args.traj_pred_ckpt:
        kw = dict(map_location="cpu", weights_only=False)
        return (InfillerModule.load_from_checkpoint(args.infiller_ckpt, **kw).eval(),
                TrajPredModule.load_from_checkpoint(args.traj_pred_ckpt, **kw).eval(), "trained")
    torch.manual_seed(0)
    body = {"name": "skeleton", "height": 1.7}
    inf = InfillerModule(body=body, net=dict(d_model=64, nhead=4, num_layers=2, ff_dim=128, mlp_hidden=[128, 64],
                                             latent_dim=32)).eval()
    traj = TrajPredModule(body=body, net=dict(lstm_hidden=64, lstm_layers=2, mlp_hidden=[128, 64],
                                              latent_dim=32)).eval()
    return inf, traj, "untrained stand-ins (CPU-experiment sizes)"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--infiller-ckpt")
    ap.add_argument("--traj-pred-ckpt")
    ap.add_argument("--people", type=int, nargs="+", default=[1, 3])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: leave the default)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)

    from glamr.body import build_body_model
    from glamr.config.optim import optim_config
    from glamr.optim.pipeline import Networks, optimize_from_config
    from glamr.scenes.datasets import load_dataset

    inf, traj, kind = networks(args)
    print(f"networks: {kind}; torch threads: {torch.get_num_threads()}")
    with tempfile.TemporaryDirectory() as tmp:
        for P in args.people:
            cfg = compose([f"paths.cache_dir={tmp}", "dataset.num_sequences=1",
                           f"dataset.seconds=[{args.seconds},{args.seconds}]", f"dataset.people=[{P},{P}]"])
            scene = load_dataset(cfg.dataset, cfg.body, None)[0]
            body = build_body_model(cfg.body)
            iters = sum(s.iters for s in optim_config(cfg.optim).stages.values())
            t0 = time.perf_counter()
            res, info = optimize_from_config(scene, Networks(body, inf, traj), cfg, "glamr", progress=False)
            total = time.perf_counter() - t0
            nets = info["seconds"]["networks"]
            fit = total - nets
            print(f"{P} person(s), {scene.num_frames} frames: {total:6.1f} s per scene "
                  f"(networks {nets:.1f} s, optimization {fit:.1f} s, {iters / fit:.1f} it/s over {iters} iterations)")
            sys.stdout.flush()


if __name__ == "__main__":
    main()
