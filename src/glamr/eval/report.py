"""Evaluate result folders against scene records and write ``metrics.md`` / ``metrics.json``.

Metric groups (the dataset config's ``metrics`` list picks them):
- ``camera``: MPJPE and PA-MPJPE over all / visible / occluded frames and acceleration error, on camera-frame
  joints (the method's ``T_w2c`` applied to its world joints vs the GT camera applied to GT joints);
- ``global``: G-MPJPE (and G-PVE when the result has vertices and the body model has a mesh);
- ``wham``: W-MPJPE100, WA-MPJPE100, RTE, jitter, foot sliding (world joints);
- ``relative``: relative translation / rotation error between every pair of people, the translation also on
  the frames where both are visible (``(vis)``) and where one or both are unseen (``(occ)``);
- ``camera_traj``: camera ATE and rotation error;
- ``best_of_n``: best-of-N occluded-frame PA-MPJPE (results with ``samples_joints``).
Values are means over frames (over sequences for RTE, over people for best-of-N) pooled across sequences.
"""
from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..body import joint_subset
from ..geometry import aa_to_matrix
from ..utils.io import write_json_atomic, write_text_atomic
from . import metrics as M
from .results import ResultFormatError, list_methods, load_result

__all__ = ["metric_set", "evaluate_sequence", "evaluate_results", "write_report", "METRIC_GROUPS"]

log = logging.getLogger(__name__)

METRIC_GROUPS = ("camera", "global", "wham", "relative", "camera_traj", "best_of_n")

# name -> (group, unit)
_UNITS = {
    "MPJPE": "mm", "MPJPE (vis)": "mm", "MPJPE (occ)": "mm", "PA-MPJPE": "mm", "PA-MPJPE (vis)": "mm",
    "PA-MPJPE (occ)": "mm", "Accel": "mm/f²", "G-MPJPE": "mm", "G-PVE": "mm", "W-MPJPE100": "mm",
    "WA-MPJPE100": "mm", "RTE": "%", "Jitter": "m/s³", "Foot sliding": "mm", "Rel. trans.": "m", "Rel. trans. (vis)": "m",
    "Rel. trans. (occ)": "m",
    "Rel. rot.": "deg", "Cam ATE": "m", "Cam rot.": "deg", "Best-of-N PA-MPJPE (occ)": "mm",
}


def metric_set(groups, eval_cfg: Any = None, fps: float = 30.0, joints: tuple[int, ...] | None = None,
               ) -> dict[str, M.MeanMetric]:
    """Fresh ``Metric`` objects of the chosen groups, keyed by report name."""
    g = (lambda k, d: eval_cfg.get(k, d)) if eval_cfg is not None else (lambda k, d: d)
    out: dict[str, M.MeanMetric] = {}
    groups = list(groups)
    unknown = set(groups) - set(METRIC_GROUPS)
    if unknown:
        from ..utils.errors import UserError

        raise UserError(f"dataset.metrics: unknown metric groups {sorted(unknown)}; choose from {list(METRIC_GROUPS)}")
    if "camera" in groups:
        for sub, tag in (("all", ""), ("visible", " (vis)"), ("occluded", " (occ)")):
            out[f"MPJPE{tag}"] = M.MPJPE(subset=sub, joints=joints)
            out[f"PA-MPJPE{tag}"] = M.PAMPJPE(subset=sub, joints=joints)
        out["Accel"] = M.AccelError(joints=joints)
    if "global" in groups:
        out["G-MPJPE"] = M.GMPJPE(window=int(g("g_window", 250)), joints=joints)
        out["G-PVE"] = M.GPVE(window=int(g("g_window", 250)))
    if "wham" in groups:
        out["W-MPJPE100"] = M.WMPJPE(chunk=int(g("w_chunk", 100)), joints=joints)
        out["WA-MPJPE100"] = M.WAMPJPE(chunk=int(g("w_chunk", 100)), joints=joints)
        out["RTE"] = M.RTE()
        out["Jitter"] = M.Jitter(fps=fps)
        out["Foot sliding"] = M.FootSliding(contact_thresh=float(g("contact_thresh", 0.01)))
    if "relative" in groups:
        out["Rel. trans."] = M.RelativeTranslationError()
        out["Rel. rot."] = M.RelativeRotationError()
        out["Rel. trans. (vis)"] = M.RelativeTranslationError()  # frames where both people are visible
        out["Rel. trans. (occ)"] = M.RelativeTranslationError()  # frames where one or both are unseen
    if "camera_traj" in groups:
        out["Cam ATE"] = M.CameraATE()
        out["Cam rot."] = M.CameraRotationError()
    if "best_of_n" in groups:
        out["Best-of-N PA-MPJPE (occ)"] = M.BestOfN(joints=joints)
    return out


def _t(x) -> torch.Tensor:
    return torch.as_tensor(np.asarray(x), dtype=torch.float64)


def _cam(T: torch.Tensor, j: torch.Tensor) -> torch.Tensor:
    """Per-frame ``T`` ``(T, 4, 4)`` applied to points ``(T, N, 3)``."""
    return j @ T[:, :3, :3].transpose(-1, -2) + T[:, None, :3, 3]


def _mesh(body: Any, body_pose, root_orient, betas, trans, chunk: int = 64) -> torch.Tensor:
    """World vertices ``(T, V, 3)`` (float64) of a body posed per frame, ``chunk`` frames at a time."""
    bp, ro, tr = (_t(np.nan_to_num(np.asarray(a, np.float64))).float() for a in (body_pose, root_orient, trans))
    b = None if betas is None or np.size(betas) == 0 else _t(np.asarray(betas)).float()
    out = []
    with torch.no_grad():
        for a in range(0, bp.shape[0], chunk):
            s = slice(a, a + chunk)
            bb = None if b is None else (b[s] if b.dim() == 2 and b.shape[0] == bp.shape[0] else b)
            out.append(body(bp[s], global_orient=ro[s], betas=bb, transl=tr[s]).vertices.double())
    return torch.cat(out, 0)


def _runs(frames: np.ndarray) -> list[slice]:
    """Slices of consecutive frame indices."""
    cut = np.where(np.diff(frames) != 1)[0] + 1
    bounds = [0, *cut.tolist(), len(frames)]
    return [slice(a, b) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]


def evaluate_sequence(scene: Any, result: Any, mset: dict[str, M.MeanMetric], body: Any = None) -> None:
    """Update every metric of ``mset`` with one sequence (a ``SceneRecord`` with GT and a ``ResultRecord``)."""
    has = mset.__contains__
    T_pred = _t(result.T_w2c)
    T_gt = None if scene.gt_T_w2c is None else _t(scene.gt_T_w2c)
    people = []
    for i, p in enumerate(scene.persons):
        if p.gt_joints is None or not np.isfinite(result.joints[i, p.frames]).any():
            continue  # no GT, or the method left this person out
        f = p.frames
        pj, gj = _t(result.joints[i, f]), _t(p.gt_joints)
        pR, gR = aa_to_matrix(_t(result.root_orient[i, f])), aa_to_matrix(_t(p.gt_root_orient))
        vis = torch.as_tensor(p.vis)
        people.append((f, pj, gj, pR, gR, vis))
        if T_gt is not None and has("MPJPE"):
            pc, gc = _cam(T_pred[f], pj), _cam(T_gt[f], gj)
            for name in ("MPJPE", "MPJPE (vis)", "MPJPE (occ)", "PA-MPJPE", "PA-MPJPE (vis)", "PA-MPJPE (occ)"):
                mset[name].update(pc, gc, vis)
            for r in _runs(f):
                if r.stop - r.start >= 3:
                    mset["Accel"].update(pc[r], gc[r], vis[r])
        if has("G-MPJPE"):
            mset["G-MPJPE"].update(pj, gj, pR, gR)
            own_mesh = result.vertices is not None or result.body_pose is not None  # stored, or posed here
            if own_mesh and body is not None and getattr(body, "has_vertices", False) and p.gt_body_pose is not None:
                gv = _mesh(body, p.gt_body_pose, p.gt_root_orient, p.gt_betas, p.gt_trans)
                if result.vertices is not None:
                    pv = _t(result.vertices[i, f])
                else:  # glamr's own results: the mesh of the result's pose parameters
                    betas = None if result.betas is None else result.betas[i]
                    pv = _mesh(body, result.body_pose[i, f], result.root_orient[i, f], betas, result.trans[i, f])
                mset["G-PVE"].update(pv, gv, pj[:, 0], gj[:, 0], pR, gR)
        if has("W-MPJPE100"):
            for r in _runs(f):
                n = r.stop - r.start
                if n >= 2:
                    mset["W-MPJPE100"].update(pj[r], gj[r])
                    mset["WA-MPJPE100"].update(pj[r], gj[r])
                    mset["Foot sliding"].update(pj[r], gj[r])
                if n >= 4:
                    mset["Jitter"].update(pj[r])
            mset["RTE"].update(pj[:, 0], gj[:, 0])
        if has("Best-of-N PA-MPJPE (occ)") and result.samples_joints is not None and (~p.vis).any():
            mset["Best-of-N PA-MPJPE (occ)"].update(_t(result.samples_joints[i][:, f]), gj, vis)
    if has("Rel. trans."):
        for a in range(len(people)):
            for b in range(a + 1, len(people)):
                fa, fb = people[a][0], people[b][0]
                common, ia, ib = np.intersect1d(fa, fb, return_indices=True)
                if len(common) == 0:
                    continue
                pa = (people[a][1][ia, 0], people[a][3][ia])
                pb = (people[b][1][ib, 0], people[b][3][ib])
                ga = (people[a][2][ia, 0], people[a][4][ia])
                gb = (people[b][2][ib, 0], people[b][4][ib])
                mset["Rel. trans."].update(pa, pb, ga, gb)
                mset["Rel. rot."].update(pa, pb, ga, gb)
                both = people[a][5][ia] & people[b][5][ib]
                for key, sub in (("Rel. trans. (vis)", both), ("Rel. trans. (occ)", ~both)):
                    if sub.any():
                        sel = lambda x, m=sub: (x[0][m], x[1][m])  # noqa: E731
                        mset[key].update(sel(pa), sel(pb), sel(ga), sel(gb))
    if has("Cam ATE") and T_gt is not None:
        mset["Cam ATE"].update(T_pred, T_gt)
        mset["Cam rot."].update(T_pred, T_gt)


def _value(m: M.MeanMetric) -> float | None:
    v = float(m.total / m.count) if int(m.count) > 0 else math.nan  # merged states: no compute() warning
    return None if not math.isfinite(v) else v


def evaluate_results(
    scenes: list, results_dir: str | Path, groups=METRIC_GROUPS, eval_cfg: Any = None, joints: str = "all",
    body: Any = None, methods: list[str] | None = None,
) -> dict[str, Any]:
    """Every method of ``results_dir`` on every scene: ``{"methods": {m: {"summary", "sequences", "missing"}}}``."""
    results_dir = Path(results_dir)
    methods = list(methods) if methods else list_methods(results_dir)
    idx = None if joints == "all" else joint_subset(joints)
    fps = float(scenes[0].fps) if scenes else 30.0
    report: dict[str, Any] = {"results": str(results_dir), "joints": joints, "groups": list(groups),
                              "units": {}, "methods": {},  # notes: what the scene records say about their inputs
                              "notes": list(dict.fromkeys(n for sc in scenes for n in sc.meta.get("notes", [])))}
    for method in methods:
        agg = metric_set(groups, eval_cfg, fps, idx)
        seqs: dict[str, dict[str, float | None]] = {}
        missing = []
        for sc in scenes:
            path = results_dir / method / f"{sc.name}.npz"
            if not path.is_file():
                missing.append(sc.name)
                continue
            res = load_result(path, sc)
            one = metric_set(groups, eval_cfg, float(sc.fps), idx)
            evaluate_sequence(sc, res, one, body)
            seqs[sc.name] = {k: _value(m) for k, m in one.items()}
            for k, m in one.items():
                agg[k].merge_state(m)
        if not seqs:
            raise ResultFormatError(f"{results_dir / method}: no result file matches a sequence of the dataset "
                                    f"(expected e.g. {scenes[0].name if scenes else '<sequence>'}.npz)")
        if missing:
            log.warning("%s: %d of %d sequences have no result", method, len(missing), len(scenes))
        summary = {k: _value(m) for k, m in agg.items()}
        report["methods"][method] = {"summary": summary, "sequences": seqs, "missing": missing}
    names = [k for k in metric_set(groups, eval_cfg, fps, idx)
             if any(report["methods"][m]["summary"].get(k) is not None for m in report["methods"])]
    report["metrics"] = names
    report["units"] = {k: _UNITS.get(k, "") for k in names}
    return report


def _fmt(v: float | None) -> str:
    if v is None:
        return "–"
    return f"{v:.3f}" if abs(v) < 1 else f"{v:.1f}" if abs(v) < 1e4 else f"{v:.3g}"


def write_report(report: dict[str, Any], out_dir: str | Path, title: str = "Evaluation") -> tuple[Path, Path]:
    """``metrics.md`` (one table, methods side by side, per-sequence detail below) and ``metrics.json``."""
    out_dir = Path(out_dir)
    methods = list(report["methods"])
    names = report["metrics"]
    lines = [f"# {title}", "", f"Results: `{report['results']}` — joints: {report['joints']}", ""]
    lines += [f"> **Note:** {n}" for n in report.get("notes", [])] + ([""] if report.get("notes") else [])
    lines += ["| Metric | " + " | ".join(methods) + " |", "|---|" + "---:|" * len(methods)]
    for k in names:
        unit = report["units"].get(k, "")
        row = [_fmt(report["methods"][m]["summary"].get(k)) for m in methods]
        lines.append(f"| {k} ({unit}) | " + " | ".join(row) + " |")
    for m in methods:
        r = report["methods"][m]
        lines += ["", f"## {m}", ""]
        if r["missing"]:
            lines += [f"Missing sequences ({len(r['missing'])}): " + ", ".join(r["missing"]), ""]
        lines += ["| Sequence | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
        for seq, vals in r["sequences"].items():
            lines.append(f"| {seq} | " + " | ".join(_fmt(vals.get(k)) for k in names) + " |")
    md = write_text_atomic(out_dir / "metrics.md", "\n".join(lines) + "\n")
    js = write_json_atomic(out_dir / "metrics.json", report)
    return md, js
