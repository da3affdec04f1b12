"""``make demo`` / ``python demo.py``: the whole method on the embedded default, or on a video.

Without ``video=...``: train the motion infiller and the trajectory predictor briefly on synthetic motion,
optimize a small synthetic dynamic-camera test split with the full method and every baseline, print the
metrics table and say where everything is. Each step is its own process (``train.py`` / ``optimize.py``) with
the exact command printed, so any step can be rerun or changed by hand. Trained networks already in
``checkpoints/`` are reused (``retrain=true`` trains again).

With ``video=<file>``: run the real-video pipeline (:mod:`glamr.video`).
"""
from __future__ import annotations

import shlex
import subprocess
import sys
import time
from pathlib import Path

from .utils.errors import UserError, report_user_errors

ROOT = Path(__file__).resolve().parents[2]


def _parse(argv: list[str]) -> tuple[dict[str, str], list[str]]:
    known = {"video", "retrain", "ckpt_dir", "scenes", "quick"}
    opts: dict[str, str] = {}
    rest: list[str] = []
    for a in argv:
        k, sep, v = a.partition("=")
        if sep and k in known:
            opts[k] = v
        else:
            rest.append(a)
    return opts, rest


def _run(cmd: list[str], what: str) -> None:
    print(f"\n==> {what}\n    {' '.join(shlex.quote(c) for c in cmd)}", flush=True)
    t0 = time.perf_counter()
    rc = subprocess.call(cmd, cwd=str(ROOT))
    if rc != 0:
        raise UserError(f"{what} failed (exit {rc}); rerun the command above to see why")
    print(f"    done in {time.perf_counter() - t0:.0f} s", flush=True)


def synthetic_chain(opts: dict[str, str], extra: list[str]) -> None:
    py = sys.executable
    ckpt_dir = Path(opts.get("ckpt_dir", "checkpoints"))
    retrain = opts.get("retrain", "false").lower() in ("1", "true", "yes")
    quick = opts.get("quick", "false").lower() in ("1", "true", "yes")
    scenes = opts.get("scenes", "2" if quick else "6")
    inf_ckpt, traj_ckpt = ckpt_dir / "infiller.ckpt", ckpt_dir / "traj_pred.ckpt"
    common = ["logger=csv"] + (["trainer.max_epochs=1", "data.frames_per_epoch=2000"] if quick else [])
    if retrain or not inf_ckpt.is_file():
        _run([py, "train.py", "model=infiller", "experiment=infiller_cpu", f"export_ckpt={inf_ckpt}", *common],
             "1/3 train the motion infiller on synthetic motion")
    else:
        print(f"\n==> 1/3 reuse {inf_ckpt} (retrain=true to train again)")
    if retrain or not traj_ckpt.is_file():
        _run([py, "train.py", "model=traj_pred", "experiment=traj_pred_cpu", f"export_ckpt={traj_ckpt}", *common],
             "2/3 train the trajectory predictor on synthetic motion")
    else:
        print(f"\n==> 2/3 reuse {traj_ckpt} (retrain=true to train again)")
    results = "outputs/demo/results"
    opt = [py, "optimize.py", f"infiller_ckpt={inf_ckpt}", f"traj_pred_ckpt={traj_ckpt}",
           f"dataset.num_sequences={scenes}", "dataset.seconds=[10.0,20.0]", f"results_dir={results}",
           "overwrite=true"] + (["optim=fast"] if quick else []) + extra
    _run(opt, f"3/3 optimize {scenes} synthetic moving-camera scenes (full method + baselines) and evaluate")
    print("\nOutputs:")
    print(f"  networks:      {inf_ckpt}, {traj_ckpt}")
    print(f"  results:       {results}/<method>/<scene>.npz (world people, cameras, loss curves)")
    print("  metrics table: outputs/demo/metrics.md (and metrics.json)")
    print("  training runs: outputs/train/runs/<time>/ (config.yaml, checkpoints/, csv/ logs)")


@report_user_errors
def main(argv: list[str] | None = None) -> None:
    opts, rest = _parse(list(sys.argv[1:] if argv is None else argv))
    if opts.get("video"):
        from .video.demo import run_video  # the real-video pipeline

        run_video(opts["video"], rest)
        return
    synthetic_chain(opts, rest)


if __name__ == "__main__":
    main()
