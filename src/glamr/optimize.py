"""Global-optimization entry point: ``python optimize.py [dataset=...] [run=[glamr,...]] [optim=...]``.

For every sequence of the dataset (this job's shard) and every method in ``run``: infill, predict the
trajectories, initialise the camera, optimize, and write ``<results_dir>/<method>/<sequence>.npz``
atomically (finished sequences are skipped on a rerun unless ``overwrite=true``). When the dataset has
ground truth, the metrics of :mod:`glamr.eval` are computed and written into the results folder
(``<results_dir>/metrics.md`` and ``metrics.json``, where ``evaluate.py results=<results_dir>`` writes them).
Concurrent runs on one folder split the pairs through claim files (:mod:`glamr.utils.claim`).
"""
from __future__ import annotations

import json
import logging
import time
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

from .config import config_dir, register_configs
from .utils.errors import MissingFileError, UserError, report_user_errors
from .utils.io import (ensure_writable_dir, locked, output_key, safe_name, unfinished_writes, write_json_atomic,
                       write_text_atomic)

log = logging.getLogger(__name__)

register_configs()

_TRAIN_HINT = {
    "infiller_ckpt": "a trained motion infiller (python train.py model=infiller export_ckpt=checkpoints/infiller.ckpt)",
    "traj_pred_ckpt": "a trained trajectory predictor "
                      "(python train.py model=traj_pred export_ckpt=checkpoints/traj_pred.ckpt)",
}


def load_network(cfg: DictConfig, key: str) -> Any:
    """Load the infiller or trajectory predictor checkpoint named by ``cfg[key]`` (CPU, eval mode)."""
    path = Path(str(cfg.get(key) or ""))
    if not path.is_file():
        raise MissingFileError(path, key, _TRAIN_HINT[key])
    if key == "infiller_ckpt":
        from .models.infiller import InfillerModule as cls
    else:
        from .models.traj_pred import TrajPredModule as cls
    return cls.from_checkpoint(str(path), key).eval()  # weights_only=True: a refused file is one line


def selected_methods(cfg: DictConfig) -> dict[str, Any]:
    from .optim.pipeline import method_table

    try:
        table = method_table(cfg.methods)
    except ValueError as e:
        raise UserError(str(e)) from None
    unknown = [m for m in cfg.run if m not in table]
    if unknown:
        raise UserError(f"run={list(cfg.run)}: unknown method(s) {unknown}; defined: {sorted(table)}")
    unsafe = [m for m in cfg.run if safe_name(m) != m]
    if unsafe:  # a method's name is its results folder
        raise UserError(f"run={list(cfg.run)}: method name(s) {unsafe} are not plain folder names; use letters, "
                        f"digits and . _ + -")
    return {m: table[m] for m in cfg.run}


def optimize(cfg: DictConfig) -> dict[str, Any]:
    import torch
    from tqdm.auto import tqdm

    from .body import build_body_model
    from .config.optim import optim_config
    from .eval.results import save_result, with_safe_names
    from .optim.pipeline import Networks, optimize_from_config
    from .scenes.datasets import check_dataset, load_dataset
    from .utils.claim import Claims

    torch.manual_seed(int(cfg.seed))
    methods = selected_methods(cfg)
    check_dataset(cfg.dataset, cfg.body, cfg.get("data"))  # a missing data folder is named before any loading
    needs_infiller = any(m.infill == "model" for m in methods.values())
    needs_pred = any(m.trajectory == "predictor" for m in methods.values())
    infiller = load_network(cfg, "infiller_ckpt") if needs_infiller else None
    traj_pred = load_network(cfg, "traj_pred_ckpt") if needs_pred else None
    body = build_body_model(cfg.body)
    networks = Networks(body=body, infiller=infiller, traj_pred=traj_pred)
    try:
        optim_config(cfg.optim)  # bad values: one line naming the key, before any work
    except ValueError as e:
        raise UserError(str(e)) from None

    results_dir = ensure_writable_dir(Path(str(cfg.results_dir)), "results_dir")
    scenes = with_safe_names(load_dataset(cfg.dataset, cfg.body, cfg.get("data")), str(cfg.dataset.name))
    n, k = int(cfg.shard.count), int(cfg.shard.index)
    if n < 1 or not 0 <= k < n:
        raise UserError(f"shard.index={k}, shard.count={n}: need 0 <= index < count")
    mine = [s for i, s in enumerate(scenes) if i % n == k]
    with output_key("results_dir"):
        write_text_atomic(results_dir / f"config.shard{k}.yaml", OmegaConf.to_yaml(cfg, resolve=True))
    log.info("%d sequence(s) in this shard, methods %s -> %s", len(mine), list(methods), results_dir)

    done = skipped = claimed = 0
    infos: dict[str, dict[str, Any]] = {}
    t0 = time.perf_counter()
    claims = Claims(float(cfg.claim_stale_s))
    restore = _release_on_sigterm()
    jobs = [(sc, name, spec) for sc in mine for name, spec in methods.items()]
    bar = tqdm(jobs, desc="optimize", disable=not cfg.progress, dynamic_ncols=True)
    try:
        for sc, name, spec in bar:
            out = results_dir / name / f"{sc.name}.npz"
            claim = out.with_name(f".{sc.name}.claim")
            bar.set_postfix_str(f"{name}:{sc.name}", refresh=False)
            if out.is_file() and not cfg.overwrite:
                skipped += 1
                continue
            if not claims.acquire(claim):  # another run is computing it now
                claimed += 1
                log.info("%s %s: claimed by another run (%s), left to it", name, sc.name, claim)
                continue
            if out.is_file() and not cfg.overwrite:  # finished by another run just before the claim
                claims.release(claim)
                skipped += 1
                continue
            for partial in unfinished_writes(out):  # a killed holder's; the claim's holder owns them now
                partial.unlink(missing_ok=True)
            try:
                result, info = optimize_from_config(sc, networks, cfg, name)
                result.meta["config"] = {"optim": OmegaConf.to_container(cfg.optim, resolve=True),
                                         "method": OmegaConf.to_container(cfg.methods[name], resolve=True)}
                result.meta["losses"] = info.get("losses", {})
                with output_key("results_dir"):
                    save_result(out, result)
            finally:
                claims.release(claim)
            infos[f"{name}/{sc.name}"] = {"seconds": info["seconds"], "stopped": info["stopped"],
                                          "excluded": info["excluded"], "camera_motion": info["camera_motion"]}
            for note in info["stopped"].values():
                log.warning("%s %s: %s", name, sc.name, note)
            done += 1
    finally:
        claims.release_all()
        restore()
    summary: dict[str, Any] = {"results_dir": str(results_dir), "optimized": done, "skipped": skipped,
                               "claimed_by_other_runs": claimed, "seconds": round(time.perf_counter() - t0, 2),
                               "runs": infos}
    summary_path = results_dir / f"run.shard{k}.json"
    with output_key("results_dir"), locked(results_dir / f".run.shard{k}.lock"):
        # runs of one shard sharing the folder (e.g. started twice) each add their pairs to the summary
        try:
            previous = json.loads(summary_path.read_text()).get("runs", {}) if summary_path.is_file() else {}
        except ValueError:
            previous = {}
        summary["runs"] = {**previous, **infos}
        write_json_atomic(summary_path, summary)
    summary["runs"] = infos
    print(f"optimized {done} and skipped {skipped} (already done) sequence-method pairs"
          + (f", left {claimed} to another run computing them" if claimed else "")
          + f" in {summary['seconds']:.1f} s -> {results_dir}")
    if cfg.evaluate and n == 1 and scenes and scenes[0].has_gt:
        from .eval.report import evaluate_results, write_report

        report = evaluate_results(scenes, results_dir, groups=list(cfg.dataset.metrics), eval_cfg=cfg.eval,
                                  joints=str(cfg.dataset.eval_joints), body=body, methods=list(methods))
        report["dataset"] = str(cfg.dataset.name)
        with output_key("results_dir"):
            md, _ = write_report(report, results_dir, title=f"glamr on {cfg.dataset.name}")
        print(md.read_text().split("\n## ")[0])
        print(f"metrics: {md}")
        summary["report"] = report
    if cfg.evaluate and n == 1 and str(cfg.dataset.name) == "rendered":  # the video front end's own numbers
        from .scenes.front_end import write_front_end_report

        with output_key("results_dir"):
            summary["front_end"] = write_front_end_report(scenes, results_dir, list(methods))
    return summary


def _release_on_sigterm() -> Any:
    """SIGTERM (a scheduler's time limit, ``kill``) unwinds like Ctrl-C, so the run's claims are released
    for the next run on any host; returns the function that puts the previous handler back."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def stop(signum: int, frame: Any) -> None:
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, stop)
    return lambda: signal.signal(signal.SIGTERM, previous)


@report_user_errors
def run(cfg: DictConfig) -> Any:
    summary = optimize(cfg)
    rep = summary.get("report")
    if rep:
        first = next(iter(rep["methods"].values()))["summary"]
        return first.get("G-MPJPE")
    return None


@hydra.main(version_base="1.3", config_path=config_dir(), config_name="optimize")
def main(cfg: DictConfig) -> Any:
    return run(cfg)


if __name__ == "__main__":
    main()
