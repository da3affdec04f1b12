"""Cross-source table: trained networks scored on the held-out test clips of each motion source.

    python benchmarks/cross_source.py --infiller procedural=ckpts/infiller.ckpt --traj-pred procedural=ckpts/traj_pred.ckpt
    python benchmarks/cross_source.py --traj-pred procedural=a.ckpt --traj-pred mix=b.ckpt \\
        --source procedural=synthetic --source bandai=/data/bvh/bandai_locomotion --all bandai

Rows: the checkpoints (``LABEL=PATH``, the label names what it was trained on); columns: the sources
(``NAME=synthetic`` or ``NAME=<folder of .bvh files>``; default: procedural, the shared Bandai locomotion and
CMU dance folders). Each column is that source's data module (``data=synthetic`` / ``data=bvh data.root=...``)
composed through the real config (``--override`` adds config overrides, e.g. ``data.num_sequences=64``) with the
checkpoint's window: the test windows, occlusion masks and metrics are the project's own, scored by the
LightningModule's test step. A member of ``data=mix`` keeps that source's own test clips and windows, so
each column is also what ``train.py ... train=false ckpt_path=... data=mix`` reports for that member. ``--all NAME`` scores
every clip of that source (train, val and test) instead of its test clips: only fair for networks that never
trained on it. Prints markdown tables; ``--json FILE`` also writes every number.
"""
from __future__ import annotations

import argparse
import contextlib
import datetime as _dt
import io
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

SHARED_BVH = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "bvh"
DEFAULT_SOURCES = ["procedural=synthetic", f"bandai={SHARED_BVH / 'bandai_locomotion'}",
                   f"cmu_dance={SHARED_BVH / 'cmu_dance'}"]


def _pairs(items: list[str], what: str) -> list[tuple[str, str]]:
    from glamr.utils.errors import UserError

    out = []
    for it in items:
        label, sep, value = it.partition("=")
        if not sep or not label or not value:
            raise UserError(f"{what} {it!r}: give LABEL=VALUE, e.g. {what} procedural=checkpoints/traj_pred.ckpt")
        out.append((label, value))
    return out


def _source_overrides(name: str, value: str) -> list[str]:
    from glamr.utils.errors import UserError

    if value == "synthetic":
        return ["data=synthetic"]
    if not Path(value).is_dir():
        raise UserError(f"--source {name}={value}: not a folder of .bvh files (or 'synthetic')")
    return ["data=bvh", f"data.root={Path(value).resolve()}"]


def _concat(parts: list[Any]) -> Any:
    """One :class:`~glamr.data.cache.MotionArrays` of several (same fps)."""
    from glamr.data.cache import MotionArrays

    frame_keys = ("root_orient", "body_pose", "trans", "joints", "joints_local")
    lengths = np.concatenate([np.diff(p.offsets) for p in parts])
    return MotionArrays(**{k: np.concatenate([getattr(p, k) for p in parts]) for k in frame_keys},
                        betas=np.concatenate([p.betas for p in parts]),
                        offsets=np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
                        names=np.concatenate([p.names for p in parts]), genders=np.concatenate([p.genders for p in parts]),
                        fps=parts[0].fps, weights=np.concatenate([p.weights for p in parts]))


_MODULES: dict[tuple, Any] = {}


def datamodule(window: int, name: str, value: str, overrides: list[str]) -> tuple[Any, int]:
    """The data module of one source at ``window`` frames (prepared once per run), and the config's seed."""
    import hydra

    from glamr.config import compose

    key = (window, name, value)
    if key not in _MODULES:
        cfg = compose("train", [*_source_overrides(name, value), f"data.window={window}", *overrides])
        dm = hydra.utils.instantiate(cfg.data, _recursive_=False)
        dm.setup()
        _MODULES[key] = dm, int(cfg.seed)
    return _MODULES[key]


def score(kind: str, path: str, sources: list[tuple[str, str]], every_clip: set[str], overrides: list[str]
          ) -> dict[str, dict[str, float]]:
    """``{source: {metric: value}}`` of one checkpoint (``test/...`` metrics of its test step)."""
    import lightning as L

    from glamr.models.infiller import InfillerModule
    from glamr.models.traj_pred import TrajPredModule
    from glamr.utils.checkpoint import safe_loading
    from glamr.utils.logs import tame_lightning_logging

    tame_lightning_logging()
    cls = InfillerModule if kind == "infiller" else TrajPredModule
    model = cls.from_checkpoint(path, key=f"--{kind.replace('_', '-')}")
    trainer = L.Trainer(accelerator="cpu", devices=1, logger=False, enable_checkpointing=False,
                        enable_progress_bar=False, enable_model_summary=False)
    out: dict[str, dict[str, float]] = {}
    for name, value in sources:
        dm, seed = datamodule(int(model.hparams.window), name, value, overrides)
        full = dm.splits["test"]
        if name in every_clip:  # every clip of the source: its train, val and test sequences
            dm.splits["test"] = _concat([dm.splits[s] for s in ("train", "val", "test")])
        try:
            windows = len(dm.dataset("test"))
            L.seed_everything(seed, workers=True, verbose=False)  # as train.py before its test
            with safe_loading(), contextlib.redirect_stdout(io.StringIO()):  # the test step's own tables
                rows = trainer.test(model=model, datamodule=dm, verbose=False)
        finally:
            dm.splits["test"] = full
        out[name] = {k: float(v) for k, v in (rows[0] if rows else {}).items()}
        out[name]["windows"] = float(windows)
    return out


def _f(v: float | None, fmt: str) -> str:
    return "–" if v is None or not np.isfinite(v) else format(v, fmt)


def infiller_table(results: dict[str, dict[str, dict[str, float]]], cols: list[str]) -> str:
    lines = ["PA-MPJPE (mm) on the occluded frames: **best-of-5 checked against slerp** (clips that fell back) / "
             "best-of-5 unchecked / one sample unchecked / slerp / hold (checked best-of-5 vs slerp)",
             "", "| trained on | " + " | ".join(f"{c} test" for c in cols) + " |", "|---|" + "---|" * len(cols)]
    for label, per in results.items():
        cells = []
        for c in cols:
            m = per[c]
            best, slerp = m.get("test/checked_pa_mpjpe"), m.get("test/slerp_pa_mpjpe")
            rel = 100.0 * (best / slerp - 1.0) if best is not None and slerp else None
            fb = m.get("test/check_fallback")
            cells.append(f"**{_f(best, '.1f')}** ({_f(None if fb is None else 100 * fb, '.0f')}%) / "
                         f"{_f(m.get('test/sample_pa_mpjpe'), '.1f')} / {_f(m.get('test/single_pa_mpjpe'), '.1f')} / "
                         f"{_f(slerp, '.1f')} / {_f(m.get('test/hold_pa_mpjpe'), '.1f')} ({_f(rel, '+.1f')}%)")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines.append("| windows | " + " | ".join(str(int(next(iter(results.values()))[c]["windows"])) for c in cols) + " |")
    return "\n".join(lines)


def _path_cell(m: dict[str, float], prefix: str) -> str:
    """Speed ratio · heading error · turn sign (turning windows) · turn error of one row (``prefix``)."""
    n = int(m.get("test/turning_windows", 0))
    sign = m.get(f"test/{prefix}turn_sign_acc") if n else None
    err = m.get(f"test/{prefix}turn_err_deg") if n else None
    return (f"×{_f(m.get(f'test/{prefix}speed_ratio'), '.2f')} · {_f(m.get(f'test/{prefix}heading_deg_err'), '.1f')}° · "
            f"{_f(None if sign is None else 100 * sign, '.0f')}% ({n}) · {_f(err, '.0f')}°")


def traj_tables(results: dict[str, dict[str, dict[str, float]]], cols: list[str]) -> str:
    head = "| trained on | " + " | ".join(f"{c} test" for c in cols) + " |"
    rule = "|---|" + "---|" * len(cols)
    a = ["Mean root position error (m) over the windows: **predictor (prior mean)** / standing still / straight at "
         "mean speed / the feet's odometry (predictor vs the better of standing still and straight)", "", head, rule]
    b = ["Speed ratio (predicted / true path length) · heading error (deg) · net-turn sign right on turning windows "
         "(|true net turn| > 30 deg; their count) · net-turn error there (deg); the same for the feet's odometry",
         "", head, rule]
    for label, per in results.items():
        ca, cb = [], []
        for c in cols:
            m = per[c]
            pos, still, straight = m.get("test/pos_err"), m.get("test/still_pos_err"), m.get("test/straight_pos_err")
            better = min(still, straight) if still is not None and straight is not None else None
            rel = 100.0 * (pos / better - 1.0) if pos is not None and better else None
            ca.append(f"**{_f(pos, '.3f')}** / {_f(still, '.3f')} / {_f(straight, '.3f')} / "
                      f"{_f(m.get('test/odometry_pos_err'), '.3f')} ({_f(rel, '+.0f')}%)")
            cb.append(f"{_path_cell(m, '')}; {_path_cell(m, 'odometry_')}")
        a.append(f"| {label} | " + " | ".join(ca) + " |")
        b.append(f"| {label} | " + " | ".join(cb) + " |")
    windows = "| windows | " + " | ".join(str(int(next(iter(results.values()))[c]["windows"])) for c in cols) + " |"
    return "\n".join(a + [windows, ""] + b)


def main(argv: list[str] | None = None) -> int:
    from glamr.utils.errors import UserError, report_user_errors
    from glamr.utils.io import write_json_atomic

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--infiller", action="append", default=[], metavar="LABEL=CKPT", help="an infiller to score (a row)")
    ap.add_argument("--traj-pred", action="append", default=[], metavar="LABEL=CKPT", help="a predictor to score (a row)")
    ap.add_argument("--source", action="append", default=[], metavar="NAME=synthetic|BVH_FOLDER",
                    help="a column (default: procedural, Bandai locomotion, CMU dance)")
    ap.add_argument("--all", action="append", default=[], metavar="NAME", help="score every clip of this source")
    ap.add_argument("--override", action="append", default=[], metavar="KEY=VALUE", help="a config override")
    ap.add_argument("--json", default=None, help="also write every number here")
    args = ap.parse_args(argv)

    @report_user_errors
    def run() -> int:
        sources = _pairs(args.source or DEFAULT_SOURCES, "--source")
        names = [n for n, _ in sources]
        unknown = [n for n in args.all if n not in names]
        if unknown:
            raise UserError(f"--all {unknown[0]}: not a --source name ({', '.join(names)})")
        nets = [("infiller", *p) for p in _pairs(args.infiller, "--infiller")] + \
            [("traj_pred", *p) for p in _pairs(args.traj_pred, "--traj-pred")]
        if not nets:
            raise UserError("give at least one --infiller LABEL=CKPT or --traj-pred LABEL=CKPT")
        for kind, label, path in nets:
            if not Path(path).is_file():
                raise UserError(f"--{kind.replace('_', '-')} {label}={path}: no such checkpoint file")
        results: dict[str, dict[str, dict[str, dict[str, float]]]] = {"infiller": {}, "traj_pred": {}}
        for kind, label, path in nets:
            results[kind][label] = score(kind, path, sources, set(args.all), args.override)
        cols = [f"{n} (all clips)" if n in args.all else n for n in names]
        relabel = lambda per: {c: per[n] for c, n in zip(cols, names)}  # noqa: E731
        print(f"<!-- {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC; "
              + "; ".join(f"{k} {lb}: {p}" for k, lb, p in nets) + " -->")
        if results["infiller"]:
            print("\n" + infiller_table({k: relabel(v) for k, v in results["infiller"].items()}, cols))
        if results["traj_pred"]:
            print("\n" + traj_tables({k: relabel(v) for k, v in results["traj_pred"].items()}, cols))
        if args.json:
            write_json_atomic(args.json, {"sources": dict(sources), "all_clips": args.all,
                                          "checkpoints": {f"{k}/{lb}": p for k, lb, p in nets}, "results": results})
        return 0

    return run()


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    sys.exit(main())
