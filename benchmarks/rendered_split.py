"""Render time per frame and the wall time of ``python optimize.py dataset=rendered`` (render + front end +
methods + evaluation), on this machine.

    PYTHONPATH=src python benchmarks/rendered_split.py [optimize.py overrides ...]

e.g. ``dataset.num_sequences=2 dataset.seconds=[4,4] dataset.image_size=[640,360] optim=fast``. Videos and
scene records are cached (render and front-end seconds come from the records, so a cached rerun still
reports them); rerun with a fresh ``paths.cache_dir`` to time everything again.
"""
from __future__ import annotations

import json
import sys
import time


def main(argv: list[str]) -> None:
    from glamr.config import compose, register_configs

    register_configs()
    from glamr.optimize import optimize
    from glamr.scenes.datasets import load_dataset

    cfg = compose("optimize", ["dataset=rendered", "progress=false", "paths.output_dir=${paths.log_dir}/rendered_split",
                               *argv])
    t0 = time.perf_counter()
    scenes = load_dataset(cfg.dataset, cfg.body, cfg.get("data"))
    t_data = time.perf_counter() - t0
    frames = sum(int(s.num_frames) for s in scenes)
    rend = [s.meta.get("render") or {} for s in scenes]
    fe = [s.meta.get("front_end", {}).get("seconds", {}) for s in scenes]
    t1 = time.perf_counter()
    summary = optimize(cfg)
    t_opt = time.perf_counter() - t1
    per_frame = [r["render_s_per_frame"] for r in rend if r]
    seg = [r["segment_s_per_frame"] for r in rend if r]
    out = {
        "sequences": len(scenes), "frames": frames, "image_size": list(cfg.dataset.image_size),
        "render_ms_per_frame": None if not per_frame else round(1e3 * sum(per_frame) / len(per_frame), 1),
        "segmentation_ms_per_frame": None if not seg else round(1e3 * sum(seg) / len(seg), 1),
        "render_s": round(sum(r.get("seconds", 0.0) for r in rend), 1),
        "dataset_stage_s_this_run": round(t_data, 1),  # small when the videos and records were cached
        "front_end_s": {k: round(sum(f.get(k, 0.0) for f in fe), 1) for k in ("track", "pose", "camera_motion")},
        "methods_and_evaluation_s": round(t_opt, 1), "wall_s_this_run": round(t_data + t_opt, 1),
        "results_dir": summary["results_dir"],
    }
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main(sys.argv[1:])
