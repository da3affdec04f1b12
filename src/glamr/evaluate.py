"""Evaluation entry point: ``python evaluate.py dataset=<name> results=<folder>``.

Loads (generating or converting on first use) the dataset's scene records, evaluates every method folder
of ``results`` (``<results>/<method>/<sequence>.npz``, see :mod:`glamr.eval.results`) with the dataset's
metric groups, and writes ``metrics.md`` and ``metrics.json`` into the results folder (where ``optimize.py``
writes them too; ``output=<folder>`` elsewhere). An output that cannot be written is one line naming it.
Returns the first method's headline metric (G-MPJPE, else PA-MPJPE, else the first one) for sweepers.
"""
from __future__ import annotations

import logging
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from .config import config_dir, register_configs
from .utils.errors import MissingFileError, UserError, report_user_errors
from .utils.io import ensure_writable_dir, output_key

log = logging.getLogger(__name__)

register_configs()


def evaluate(cfg: DictConfig) -> dict:
    from .body import build_body_model
    from .eval.report import evaluate_results, write_report
    from .eval.results import list_methods, with_safe_names
    from .scenes.datasets import load_dataset

    if OmegaConf.is_missing(cfg, "results") or not str(cfg.results or "").strip():
        raise UserError("results is not set: python evaluate.py results=<folder of <method>/<sequence>.npz "
                        "result files> (optimize.py writes them to its results_dir)")
    results = Path(str(cfg.results))
    if not results.is_dir() or not list_methods(results):
        raise MissingFileError(results, "results",
                               "a folder of <method>/<sequence>.npz result files (see glamr.eval.results)")
    key = "output" if cfg.get("output") else "results"
    out = ensure_writable_dir(Path(str(cfg.output)) if cfg.get("output") else results, key)
    scenes = with_safe_names(load_dataset(cfg.dataset, cfg.body, cfg.get("data")), str(cfg.dataset.name))
    body = build_body_model(cfg.body)
    report = evaluate_results(scenes, results, groups=list(cfg.dataset.metrics), eval_cfg=cfg.get("eval"),
                              joints=str(cfg.dataset.eval_joints), body=body,
                              methods=list(cfg.eval.methods) if cfg.eval.get("methods") else None)
    report["dataset"] = str(cfg.dataset.name)
    with output_key(key):
        md, js = write_report(report, out, title=f"Evaluation on {cfg.dataset.name}")
    log.info("wrote %s and %s", md, js)
    print(md.read_text())
    if str(cfg.dataset.name) == "rendered":  # the video front end's own numbers and each method's world scale
        from .scenes.front_end import write_front_end_report

        with output_key(key):
            report["front_end"] = write_front_end_report(scenes, results, list(report["methods"]), out)
    return report


@report_user_errors
def run(cfg: DictConfig) -> float | None:
    report = evaluate(cfg)
    methods = list(report["methods"])
    if not methods:
        return None
    summary = report["methods"][methods[0]]["summary"]
    for key in ("G-MPJPE", "PA-MPJPE", *summary):
        if summary.get(key) is not None:
            return float(summary[key])
    return None


@hydra.main(version_base="1.3", config_path=config_dir(), config_name="evaluate")
def main(cfg: DictConfig) -> float | None:
    return run(cfg)


if __name__ == "__main__":
    main()
