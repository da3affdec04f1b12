"""The full method against its own start (``no_opt``), per scene, before and after the common-motion stage.

    python benchmarks/optim_vs_start.py --ckpt-dir checkpoints [hydra overrides of the optimize config ...]

One fit per scene: the default stages up to ``main`` ("before": the schedule without the common-motion stage),
then the ``common`` stage on top ("after": the default schedule); both read out with the observed root as
``optimize.py`` does. Prints per scene and pooled G-MPJPE, W-MPJPE100 and Rel. trans. (vis) of no_opt /
before / after, and the per-scene wins and losses of "after" against no_opt.
"""
from __future__ import annotations

import argparse
import copy

import numpy as np

from glamr.body import build_body_model
from glamr.config import compose
from glamr.config.optim import method_config, optim_config
from glamr.eval.report import _value, evaluate_sequence, metric_set
from glamr.optim.fitter import GlobalFitter
from glamr.optim.initialise import initialise
from glamr.optim.pipeline import Networks, _record
from glamr.optim.prepare import prepare_scene
from glamr.optim.readout import apply_observed_root
from glamr.optimize import load_network
from glamr.scenes.datasets import load_dataset

KEYS = ("G-MPJPE", "W-MPJPE100", "Rel. trans. (vis)")


def _score(sc, b, res, optimize):
    method = method_config({"optimize": optimize})
    rec = _record(sc, b, res, None, "x", method, {"excluded": [], "stopped": res.stopped, "seconds": {}}, 0,
                  len(sc.persons), int(sc.num_frames))
    ms = metric_set(["global", "wham", "relative"])
    evaluate_sequence(sc, rec, ms, None)
    return {k: (float(ms[k].total), int(ms[k].count)) for k in KEYS}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ckpt-dir", default="checkpoints")
    ap.add_argument("overrides", nargs="*")
    a = ap.parse_args()
    cfg = compose("optimize", [f"infiller_ckpt={a.ckpt_dir}/infiller.ckpt", f"traj_pred_ckpt={a.ckpt_dir}/traj_pred.ckpt",
                               *a.overrides])
    nets = Networks(build_body_model(cfg.body), load_network(cfg, "infiller_ckpt"), load_network(cfg, "traj_pred_ckpt"))
    method, optim = method_config(cfg.methods.glamr, "glamr"), optim_config(cfg.optim)
    first = [k for k in optim.stages if k != "common"]
    rows: dict[str, dict[str, dict]] = {}
    for sc in load_dataset(cfg.dataset, cfg.body, cfg.get("data")):
        keep = [i for i, p in enumerate(sc.persons) if int(np.asarray(p.vis).sum()) >= int(cfg.min_visible_frames)]
        b = prepare_scene(sc, keep, nets, method, optim, 0, int(cfg.seed))
        x = initialise(b, sc, method, optim)
        f = GlobalFitter(x, optim, progress=False)
        r = {"no_opt": _score(sc, b, f.result(), False)}
        res = f.run({k: optim.stages[k] for k in first})
        before = copy.deepcopy(res)
        if optim.observed_root_fade is not None:
            apply_observed_root(before, x, optim)
        r["before"] = _score(sc, b, before, True)
        if "common" in optim.stages:
            res = f.run({"common": optim.stages["common"]})
            if optim.observed_root_fade is not None:
                apply_observed_root(res, x, optim)
            r["after"] = _score(sc, b, res, True)
        rows[f"{sc.name} (P={len(keep)})"] = r
        print(sc.name, len(keep), " | ".join(
            f"{lab}: " + " ".join(f"{v[0] / v[1]:.{2 if k.startswith('Rel') else 0}f}" if v[1] else "-" for k, v in m.items())
            for lab, m in r.items()), flush=True)
    labels = list(next(iter(rows.values())))
    print("\npooled (" + ", ".join(KEYS) + ")")
    for lab in labels:
        tot = {k: (sum(r[lab][k][0] for r in rows.values()), sum(r[lab][k][1] for r in rows.values())) for k in KEYS}
        print(f"  {lab:7s}", " ".join(f"{t / c:.3f}" if c else "-" for t, c in tot.values()))
    if "after" in labels:
        for k in KEYS[:2]:
            d = [r["after"][k][0] / r["after"][k][1] - r["no_opt"][k][0] / r["no_opt"][k][1] for r in rows.values()]
            print(f"  after vs no_opt {k}: {sum(x <= 0 for x in d)} of {len(d)} scenes at or below")


if __name__ == "__main__":
    main()
