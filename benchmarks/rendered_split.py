"""Render time per frame, the front end's stage times and the wall time of ``python optimize.py dataset=rendered``
(render + front end + methods + evaluation) on this machine, for one or both front ends.

    PYTHONPATH=src python benchmarks/rendered_split.py [--front-ends video,simulated] [optimize.py overrides ...]

e.g. ``dataset.num_sequences=2 dataset.seconds=[4,4] dataset.image_size=[640,360] optim=fast``. With
``--front-ends video,simulated`` the same scenes (the videos rendered once) go through each front end in turn,
into ``<results_dir>/<front end>/`` (``metrics.md``, ``front_end.md``; the default ``results_dir`` is
``${paths.log_dir}/optimize/rendered/results``); without it, the config's ``dataset.front_end`` into
``results_dir``. Each results folder gets ``benchmark.json`` (what is printed). Videos and scene records are
cached; the render and front-end seconds come from the cache's timing files and records, so a cached rerun
still reports them; ``stages_s_sum`` adds them up (render + front end + methods and evaluation: a first run's
wall time less scene generation and file I/O). ``wall_s_this_run`` is the split's wall time when nothing was
cached: rerun with a fresh ``paths.cache_dir`` to time everything again.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path


def _stage_times(scenes: list) -> dict:
    """Render and front-end seconds of a split from its records (scenes the front end left out included)."""
    metas = [s.meta for s in scenes] + [e for s in scenes for e in s.meta.get("front_end_empty", [])]
    rend = [m.get("render") or {} for m in metas]
    fe = [(m.get("front_end") or m).get("seconds", {}) for m in metas]
    frames = sum(int(r.get("frames", 0)) for r in rend if r)
    w = lambda key: sum(r[key] * r["frames"] for r in rend if r)  # noqa: E731
    return {
        "sequences": len(metas), "frames_timed": frames,
        "render_ms_per_frame": round(1e3 * w("render_s_per_frame") / frames, 1) if frames else None,
        "segmentation_ms_per_frame": round(1e3 * w("segment_s_per_frame") / frames, 1) if frames else None,
        "render_s": round(sum(r.get("seconds", 0.0) for r in rend), 1),
        "front_end_s": {k: round(sum(f.get(k, 0.0) for f in fe), 1) for k in ("track", "pose", "camera_motion")},
    }


def run(argv: list[str], front_end: str | None, sub: str | None) -> dict:
    from omegaconf import OmegaConf

    from glamr.config import compose
    from glamr.optimize import optimize
    from glamr.scenes.datasets import load_dataset

    ov = ["dataset=rendered", "progress=false", "paths.output_dir=${paths.log_dir}/rendered_split", *argv]
    if front_end:
        ov.append(f"dataset.front_end={front_end}")
    cfg = compose("optimize", ov)
    if sub:  # one results folder per front end
        OmegaConf.update(cfg, "results_dir", str(Path(str(cfg.results_dir)) / sub))
    t0 = time.perf_counter()
    scenes = load_dataset(cfg.dataset, cfg.body, cfg.get("data"))
    t_data = time.perf_counter() - t0
    t1 = time.perf_counter()
    summary = optimize(cfg)
    t_opt = time.perf_counter() - t1
    st = _stage_times(scenes)
    out = {
        "front_end": str(cfg.dataset.front_end), "frames": sum(int(s.num_frames) for s in scenes),
        "image_size": list(cfg.dataset.image_size), **st,
        "dataset_stage_s_this_run": round(t_data, 1),  # small when the videos and records were cached
        "methods_and_evaluation_s": round(t_opt, 1), "wall_s_this_run": round(t_data + t_opt, 1),
        # render + front end + methods and evaluation from the records: a first run's wall time less scene
        # generation and file I/O (which ``wall_s_this_run`` includes when nothing was cached)
        "stages_s_sum": round(st["render_s"] + sum(st["front_end_s"].values()) + t_opt, 1),
        "results_dir": summary["results_dir"],
    }
    from glamr.utils.io import write_json_atomic

    write_json_atomic(Path(summary["results_dir"]) / "benchmark.json", out)
    return out


def main(argv: list[str]) -> None:
    from glamr.utils.errors import report_user_errors

    report_user_errors(_main)(argv)


def _main(argv: list[str]) -> None:
    from glamr.config import register_configs

    register_configs()
    fronts: list[str | None] = [None]
    if "--front-ends" in argv:
        i = argv.index("--front-ends")
        fronts = [f for f in (argv[i + 1] if i + 1 < len(argv) else "").split(",") if f]
        if not fronts:
            from glamr.utils.errors import UserError

            raise UserError("--front-ends: give a comma-separated list, e.g. --front-ends video,simulated")
        argv = argv[:i] + argv[i + 2:]
    t0 = time.perf_counter()
    outs = [run(argv, f, f if len(fronts) > 1 or f else None) for f in fronts]
    for o in outs:
        print(json.dumps(o, indent=1))
        fe = o["front_end_s"]
        print(f"[{o['front_end']}] {o['sequences']} sequences, {o['frames']} frames at {o['image_size'][0]}x"
              f"{o['image_size'][1]}: render {o['render_ms_per_frame']} ms + segmentation "
              f"{o['segmentation_ms_per_frame']} ms per frame ({o['render_s']} s); front end: tracking "
              f"{fe['track']} s, "
              f"pose fit {fe['pose']} s, camera motion {fe['camera_motion']} s; methods + evaluation "
              f"{o['methods_and_evaluation_s']} s; wall time of this run {o['wall_s_this_run']} s (stages of the "
              f"split from the records {o['stages_s_sum']} s) -> {o['results_dir']}")
    print(f"whole benchmark wall time {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main(sys.argv[1:])
