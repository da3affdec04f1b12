"""Evaluate result folders against scene records and write ``metrics.md`` / ``metrics.json``.

Metric groups (the dataset config's ``metrics`` list picks them):
- ``camera``: MPJPE and PA-MPJPE over all / visible / occluded frames on camera-frame joints (the method's
  ``T_w2c`` applied to its world joints vs the GT camera applied to GT joints), and the acceleration error
  under both protocols: ``Accel (GLAMR)`` on world-frame joints, ``Accel (WHAM)`` on camera-frame joints;
- ``global``: G-MPJPE (and G-PVE when the result has vertices and the body model has a mesh);
- ``wham``: W-MPJPE100, WA-MPJPE100, RTE, jitter, foot sliding (world joints);
- ``relative``: relative translation / rotation error between every pair of people, the translation also on
  the frames where both are visible (``(vis)``) and where one or both are unseen (``(occ)``);
- ``camera_traj``: camera ATE and rotation error;
- ``best_of_n``: best-of-N occluded-frame PA-MPJPE (results with ``samples_joints``).
Each metric pools as its protocol says (:mod:`glamr.eval.metrics`; ``metrics.md`` prints the protocols). A
track is its existing frames concatenated. What is not scored is counted: sequences without a result, people
the method left out, people without GT, sequences without GT cameras, and per metric the non-finite entries
(``skipped``), shown beside the value.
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
from . import meters as M
from .results import ResultFormatError, list_methods, load_result

__all__ = ["metric_set", "evaluate_sequence", "evaluate_results", "write_report", "METRIC_GROUPS", "BLOCKS"]

log = logging.getLogger(__name__)

METRIC_GROUPS = ("camera", "global", "wham", "relative", "camera_traj", "best_of_n")

#: Report blocks in order: (title, metric names); ``metrics.md`` prints each block's protocols above its table.
BLOCKS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("Camera-frame pose", ("MPJPE", "MPJPE (vis)", "MPJPE (occ)", "PA-MPJPE", "PA-MPJPE (vis)", "PA-MPJPE (occ)")),
    ("Acceleration (GLAMR's and WHAM's protocols)", ("Accel (GLAMR)", "Accel (WHAM)")),
    ("GLAMR global protocol", ("G-MPJPE", "G-PVE")),
    ("WHAM global protocol", ("W-MPJPE100", "WA-MPJPE100", "RTE", "Jitter", "Foot sliding")),
    ("Multi-person", ("Rel. trans.", "Rel. trans. (vis)", "Rel. trans. (occ)", "Rel. rot.")),
    ("Camera trajectory", ("Cam ATE", "Cam rot.")),
    ("Best-of-N (GLAMR sample metric)", ("Best-of-N PA-MPJPE (occ)",)),
)

# units where a protocol covers two quantities (the others come from the protocol)
_UNITS = {"Rel. trans.": "m", "Rel. trans. (vis)": "m", "Rel. trans. (occ)": "m", "Rel. rot.": "deg",
          "Cam ATE": "m", "Cam rot.": "deg"}
_SUBSETS = {"(vis)": "the frames where the person is visible to the estimator",
            "(occ)": "the frames where the person is occluded or out of view"}


def _unit(name: str, m: M.MeanMetric) -> str:
    return _UNITS.get(name, m.protocol.unit)


def metric_set(groups, eval_cfg: Any = None, fps: float = 30.0, joints: tuple[int, ...] | None = None,
               ) -> dict[str, M.MeanMetric]:
    """Fresh accumulators of the chosen groups, keyed by report name."""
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
        for sub, tag in (("all", ""), ("visible", " (vis)"), ("occluded", " (occ)")):
            out[f"PA-MPJPE{tag}"] = M.PAMPJPE(subset=sub, joints=joints)
        out["Accel (GLAMR)"] = M.AccelGLAMR(joints=joints)
        out["Accel (WHAM)"] = M.AccelWHAM(fps=fps, joints=joints)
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
        out["Rel. trans. (vis)"] = M.RelativeTranslationError()  # frames where both people are visible
        out["Rel. trans. (occ)"] = M.RelativeTranslationError()  # frames where one or both are unseen
        out["Rel. rot."] = M.RelativeRotationError()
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


def evaluate_sequence(scene: Any, result: Any, mset: dict[str, M.MeanMetric], body: Any = None
                      ) -> dict[str, list[str]]:
    """Update every metric of ``mset`` with one sequence (a ``SceneRecord`` with GT and a ``ResultRecord``).

    Each person's track is its existing frames concatenated. Returns what could not be scored:
    ``{"left_out": [...], "no_gt": [...], "no_gt_camera": [...]}`` (``"<sequence>/person <i>"`` or the
    sequence name).
    """
    has = mset.__contains__
    T_pred = _t(result.T_w2c)
    T_gt = None if scene.gt_T_w2c is None else _t(scene.gt_T_w2c)
    fps = float(scene.fps)
    unscored: dict[str, list[str]] = {"left_out": [], "no_gt": [], "no_gt_camera": []}
    needs_cam = any(has(k) for k in ("MPJPE", "Accel (WHAM)", "Cam ATE"))
    if T_gt is None and needs_cam:
        unscored["no_gt_camera"].append(scene.name)
    people = []
    for i, p in enumerate(scene.persons):
        tag = f"{scene.name}/person {i}"
        if p.gt_joints is None:
            unscored["no_gt"].append(tag)
            continue
        if not np.isfinite(result.joints[i, p.frames]).any():
            unscored["left_out"].append(tag)  # the method left this person out
            continue
        f = p.frames
        pj, gj = _t(result.joints[i, f]), _t(p.gt_joints)
        pR, gR = aa_to_matrix(_t(result.root_orient[i, f])), aa_to_matrix(_t(p.gt_root_orient))
        vis = torch.as_tensor(p.vis)
        people.append((f, pj, gj, pR, gR, vis))
        if has("Accel (GLAMR)"):
            mset["Accel (GLAMR)"].update(pj, gj)
        if T_gt is not None and has("MPJPE"):
            pc, gc = _cam(T_pred[f], pj), _cam(T_gt[f], gj)
            for name in ("MPJPE", "MPJPE (vis)", "MPJPE (occ)", "PA-MPJPE", "PA-MPJPE (vis)", "PA-MPJPE (occ)"):
                mset[name].update(pc, gc, vis)
            mset["Accel (WHAM)"].update(pc, gc)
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
            mset["W-MPJPE100"].update(pj, gj)
            mset["WA-MPJPE100"].update(pj, gj)
            mset["Foot sliding"].update(pj, gj)
            mset["Jitter"].update(pj)
            mset["RTE"].update(pj[:, 0], gj[:, 0])
        if has("Best-of-N PA-MPJPE (occ)") and result.samples_joints is not None:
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
    return unscored


def _value(m: M.MeanMetric) -> float | None:
    v = float(m.total / m.count) if int(m.count) > 0 else math.nan  # merged states: no compute() warning
    return None if not math.isfinite(v) else v


def _protocols(mset: dict[str, M.MeanMetric]) -> dict[str, dict[str, str]]:
    return {k: dict(m.protocol.__dict__) for k, m in mset.items()}


def evaluate_results(
    scenes: list, results_dir: str | Path, groups=METRIC_GROUPS, eval_cfg: Any = None, joints: str = "all",
    body: Any = None, methods: list[str] | None = None,
) -> dict[str, Any]:
    """Every method of ``results_dir`` on every scene.

    ``{"methods": {m: {"summary", "skipped", "sequences", "sequences_skipped", "missing", "left_out", "no_gt",
    "no_gt_camera"}}, "metrics", "units", "protocols", ...}``.
    """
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
        seq_skipped: dict[str, dict[str, int]] = {}
        missing: list[str] = []
        unscored: dict[str, list[str]] = {"left_out": [], "no_gt": [], "no_gt_camera": []}
        for sc in scenes:
            path = results_dir / method / f"{sc.name}.npz"
            if not path.is_file():
                missing.append(sc.name)
                continue
            res = load_result(path, sc)
            one = metric_set(groups, eval_cfg, float(sc.fps), idx)
            for k, v in evaluate_sequence(sc, res, one, body).items():
                unscored[k] += v
            seqs[sc.name] = {k: _value(m) for k, m in one.items()}
            seq_skipped[sc.name] = {k: int(m.skipped) for k, m in one.items() if int(m.skipped)}
            for k, m in one.items():
                agg[k].merge_state(m)
        if not seqs:
            raise ResultFormatError(f"{results_dir / method}: no result file matches a sequence of the dataset "
                                    f"(expected e.g. {scenes[0].name if scenes else '<sequence>'}.npz)")
        if missing:
            log.warning("%s: %d of %d sequences have no result", method, len(missing), len(scenes))
        if unscored["left_out"]:
            log.warning("%s: %d people left out by the method", method, len(unscored["left_out"]))
        report["methods"][method] = {
            "summary": {k: _value(m) for k, m in agg.items()},
            "skipped": {k: int(m.skipped) for k, m in agg.items()},
            "sequences": seqs, "sequences_skipped": seq_skipped, "missing": missing, **unscored}
    mset = metric_set(groups, eval_cfg, fps, idx)
    names = [k for k in mset if any(r["summary"].get(k) is not None or r["skipped"].get(k)
                                    for r in report["methods"].values())]
    report["metrics"] = names
    report["units"] = {k: _unit(k, mset[k]) for k in names}
    report["protocols"] = {k: v for k, v in _protocols(mset).items() if k in names}
    return report


def _fmt(v: float | None, skipped: int = 0) -> str:
    s = "–" if v is None else f"{v:.3f}" if abs(v) < 1 else f"{v:.1f}" if abs(v) < 1e4 else f"{v:.3g}"
    return f"{s} ({skipped} skipped)" if skipped else s


def _names(items: list[str], most: int = 8) -> str:
    return ", ".join(items[:most]) + (f", … ({len(items) - most} more)" if len(items) > most else "")


def _unscored_lines(report: dict[str, Any]) -> list[str]:
    what = (("missing", "sequences without a result file"), ("left_out", "people left out by the method"),
            ("no_gt", "people without GT"), ("no_gt_camera", "sequences without GT cameras (no camera-frame "
                                                             "or camera metrics)"))
    lines = ["Not scored (counted, never dropped silently); a value's `(n skipped)` counts its non-finite "
             "entries (frames, differences, contacts) left out of the mean:", ""]
    for m, r in report["methods"].items():
        parts = [f"{len(r.get(k, []))} {label}" + (f" ({_names(r[k])})" if r.get(k) else "") for k, label in what]
        n_skip = sum(r.get("skipped", {}).values())
        lines.append(f"- {m}: " + "; ".join(parts) + f"; {n_skip} non-finite entries skipped")
    return lines + [""]


def _protocol_lines(name: str, p: dict[str, str]) -> list[str]:
    return [f"- **{name}** ({p['unit']}) — {p['source']}: {p['definition']}. Joints: {p['joints']}. "
            f"Centre: {p['centre']}. Alignment: {p['alignment']}. Pooling: {p['pooling']}."]


def write_report(report: dict[str, Any], out_dir: str | Path, title: str = "Evaluation") -> tuple[Path, Path]:
    """``metrics.md`` (one table per protocol block, methods side by side, each block headed by its
    protocols; per-sequence detail below) and ``metrics.json``."""
    out_dir = Path(out_dir)
    methods = list(report["methods"])
    names = report["metrics"]
    protocols = report.get("protocols", {})
    lines = [f"# {title}", "", f"Results: `{report['results']}` — joints: {report['joints']}", ""]
    lines += [f"> **Note:** {n}" for n in report.get("notes", [])] + ([""] if report.get("notes") else [])
    lines += _unscored_lines(report)
    blocks = [(t, [k for k in ks if k in names]) for t, ks in BLOCKS]
    blocks.append(("Other", [k for k in names if not any(k in ks for _, ks in BLOCKS)]))
    for block, keys in blocks:
        if not keys:
            continue
        lines += [f"## {block}", ""]
        described = set()
        for k in keys:
            base = k.replace(" (vis)", "").replace(" (occ)", "")
            if k in protocols and protocols[k]["definition"] not in described:
                described.add(protocols[k]["definition"])
                lines += _protocol_lines(base, protocols[k])
        for tag, text in _SUBSETS.items():
            if any(k.endswith(tag) for k in keys):
                lines.append(f"- `{tag}`: {text}.")
        lines += ["", "| Metric | " + " | ".join(methods) + " |", "|---|" + "---:|" * len(methods)]
        for k in keys:
            row = [_fmt(report["methods"][m]["summary"].get(k), report["methods"][m].get("skipped", {}).get(k, 0))
                   for m in methods]
            lines.append(f"| {k} ({report['units'].get(k, '')}) | " + " | ".join(row) + " |")
        lines.append("")
    for m in methods:
        r = report["methods"][m]
        lines += [f"## Per sequence: {m}", ""]
        lines += ["| Sequence | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
        for seq, vals in r["sequences"].items():
            sk = r.get("sequences_skipped", {}).get(seq, {})
            lines.append(f"| {seq} | " + " | ".join(_fmt(vals.get(k), sk.get(k, 0)) for k in names) + " |")
        lines.append("")
    md = write_text_atomic(out_dir / "metrics.md", "\n".join(lines))
    js = write_json_atomic(out_dir / "metrics.json", report)
    return md, js
