"""Hydra callback: one summary table of a multirun (swept values -> metrics), e.g. the window study.

Every job of ``python train.py -m ...`` writes ``metrics.json`` (metrics, overrides) and ``config.yaml``
into its folder ``<sweep dir>/<job number>``. At the end of the multirun this callback reads them and writes
``summary.md`` (a table) and ``summary.json`` into the sweep folder, and prints the table. Columns: the
overridden keys that vary across jobs, then the job's ``model.sweep_metrics`` (or ``metrics`` given here;
falling back to every ``test/`` metric). A job without ``metrics.json`` (it failed) is listed as failed.
"""
from __future__ import annotations

import json
import logging
import math
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from .io import write_json_atomic, write_text_atomic

log = logging.getLogger(__name__)

__all__ = ["SweepSummary", "summarize_sweep"]


def _overrides_dict(overrides: list[str]) -> dict[str, str]:
    out = {}
    for o in overrides:
        if "=" in o:
            k, v = o.split("=", 1)
            out[k.lstrip("+~")] = v
    return out


def _job_metric_names(job_dir: Path) -> list[str] | None:
    cfg_path = job_dir / "config.yaml"
    if not cfg_path.is_file():
        return None
    cfg = OmegaConf.load(cfg_path)
    names = OmegaConf.select(cfg, "model.sweep_metrics", default=None)
    return list(names) if names else None


def _metric(metrics: dict[str, Any], name: str) -> Any:
    """``name``, or its ``val/`` counterpart when a job ran without testing."""
    if name in metrics:
        return metrics[name]
    if name.startswith("test/"):
        return metrics.get("val/" + name[5:])
    return None


def summarize_sweep(sweep_dir: str | Path, metrics: list[str] | None = None) -> tuple[str, list[dict[str, Any]]]:
    """Read the jobs of ``sweep_dir`` and write ``summary.md`` / ``summary.json``; returns (table, rows)."""
    sweep_dir = Path(sweep_dir)
    jobs = sorted((p for p in sweep_dir.iterdir() if p.is_dir() and p.name.isdigit()), key=lambda p: int(p.name))
    rows: list[dict[str, Any]] = []
    names = list(metrics) if metrics else None
    for job in jobs:
        mpath = job / "metrics.json"
        multirun = job / ".hydra" / "overrides.yaml"
        overrides = list(OmegaConf.load(multirun)) if multirun.is_file() else []
        row: dict[str, Any] = {"job": int(job.name), "overrides": _overrides_dict(overrides), "status": "failed",
                               "metrics": {}}
        if mpath.is_file():
            data = json.loads(mpath.read_text())
            row["status"] = "ok"
            row["metrics"] = data.get("metrics", {})
            row["overrides"] = _overrides_dict(data.get("overrides", overrides)) or row["overrides"]
            if names is None:
                names = _job_metric_names(job)
        rows.append(row)
    if names is None:
        names = sorted({k for r in rows for k in r["metrics"] if k.startswith("test/")})
    keys = sorted({k for r in rows for k in r["overrides"]})
    varying = [k for k in keys if len({r["overrides"].get(k) for r in rows}) > 1] or keys

    def cell(v: Any) -> str:
        if v is None or (isinstance(v, float) and math.isnan(v)):
            return "-"
        return f"{v:.2f}" if isinstance(v, float) else str(v)

    header = ["job", *varying, *names, "status"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        vals = [r["job"], *(r["overrides"].get(k) for k in varying), *(_metric(r["metrics"], n) for n in names),
                r["status"]]
        lines.append("| " + " | ".join(cell(v) for v in vals) + " |")
    table = "\n".join(lines)
    write_text_atomic(sweep_dir / "summary.md", table + "\n")
    write_json_atomic(sweep_dir / "summary.json", {"columns": header, "rows": rows})
    return table, rows


class SweepSummary(Callback):
    """Write ``summary.md`` / ``summary.json`` in the sweep folder when a multirun ends."""

    def __init__(self, metrics: list[str] | None = None) -> None:
        self.metrics = list(metrics) if metrics else None

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_dir = Path(config.hydra.sweep.dir)
        if not sweep_dir.is_dir():
            return
        try:
            table, _ = summarize_sweep(sweep_dir, self.metrics)
        except Exception:  # noqa: BLE001 - a summary problem must not turn a finished sweep into a failure
            log.exception("sweep summary failed")
            return
        log.info("sweep summary (%s):\n%s", sweep_dir / "summary.md", table)
        print(f"\nSweep summary ({sweep_dir / 'summary.md'}):\n{table}")
