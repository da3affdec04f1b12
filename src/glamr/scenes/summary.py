"""What a split of scene records looks like: camera-person distance, pair distance, person height, visibility.

:func:`split_summary` measures the ground truth of visible frames only: the camera-pelvis distance (3D), the
distance between two people on frames where both are visible, the box height in pixels (projected joints
padded by 10%, the generator's box) and each person's visible fraction (of their frames in the scene; the
generator's ``meta["visible_fraction"]`` when present, before a track is cut to its sightings). The split's
index.json keeps it, the log prints it when a split is generated, and

    python -m glamr.scenes.summary <scene folder>

prints it for a split on disk (the folder of scene ``.npz`` files under ``.cache/glamr/scenes/``).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

from ..geometry import project_np
from ..utils.io import safe_name
from .record import SceneRecord, load_scene
from .visibility import bbox_from_points

__all__ = ["split_summary", "format_summary", "PERCENTILES"]

PERCENTILES = (5, 25, 50, 75, 95)
#: the shares reported beyond these camera-person distances (m) and below these heights (px)
FAR_M = (8.0, 10.0, 15.0)
SMALL_PX = (100.0,)


def _stats(x: np.ndarray) -> dict:
    x = np.asarray(x, np.float64)
    if x.size == 0:
        return {"n": 0}
    out = {"n": int(x.size), "mean": float(x.mean()), "max": float(x.max()), "min": float(x.min())}
    out.update({f"p{q}": float(v) for q, v in zip(PERCENTILES, np.percentile(x, PERCENTILES))})
    return out


def split_summary(scenes: Sequence[SceneRecord]) -> dict:
    """Distributions over the split's visible frames (see the module docstring); plain floats, JSON-ready."""
    cam_d, pair_d, height, vis_frac = [], [], [], []
    for sc in scenes:
        if sc.gt_T_w2c is None:  # no ground-truth camera: nothing to measure from
            continue
        R, t = sc.gt_T_w2c[:, :3, :3], sc.gt_T_w2c[:, :3, 3]
        centre = -np.einsum("fji,fj->fi", R, t)  # camera centre in the world
        fracs = sc.meta.get("visible_fraction")
        pel = np.full((len(sc.persons), sc.num_frames, 3), np.nan)
        for k, p in enumerate(sc.persons):
            if p.gt_joints is None:
                continue
            v = p.vis.astype(bool)
            f = p.frames[v]
            pel[k, f] = p.gt_joints[v, 0]
            cam_d.append(np.linalg.norm(p.gt_joints[v, 0] - centre[f], axis=-1))
            jc = np.einsum("tij,tnj->tni", R[f], p.gt_joints[v]) + t[f][:, None]
            box = bbox_from_points(project_np(jc, sc.K), 0.1, valid=jc[..., 2] > 0.1)
            height.append(box[:, 3] - box[:, 1])
            vis_frac.append(float(fracs[k]) if fracs is not None and k < len(fracs) else float(v.mean()))
        for a in range(len(sc.persons)):
            for b in range(a + 1, len(sc.persons)):
                d = np.linalg.norm(pel[a] - pel[b], axis=-1)
                pair_d.append(d[np.isfinite(d)])
    cat = lambda xs: np.concatenate(xs) if xs else np.zeros(0)  # noqa: E731
    cam_d, pair_d, height = cat(cam_d), cat(pair_d), cat(height)
    out = {"scenes": len(scenes), "people": len(vis_frac),
           "camera_person_m": _stats(cam_d), "pair_m": _stats(pair_d), "height_px": _stats(height),
           "visible_fraction": _stats(np.asarray(vis_frac))}
    if cam_d.size:
        out["camera_person_m"].update({f"beyond_{d:g}": float((cam_d > d).mean()) for d in FAR_M})
    if height.size:
        out["height_px"].update({f"below_{h:g}": float((height < h).mean()) for h in SMALL_PX})
    return out


def format_summary(summary: dict) -> str:
    """The summary as a few aligned lines (one per distribution: count, mean, percentiles, max, shares)."""
    head = "".join(f"{'p' + str(q):>8}" for q in PERCENTILES)
    lines = [f"{summary['scenes']} scenes, {summary['people']} people; visible frames only",
             f"{'':<26}{'n':>8}{'mean':>8}{head}{'max':>8}"]
    names = {"camera_person_m": "camera-person distance m", "pair_m": "pair distance m (both vis)",
             "height_px": "person height px", "visible_fraction": "visible fraction/person"}
    for key, label in names.items():
        s = summary[key]
        if not s.get("n"):
            lines.append(f"{label:<26}{0:>8}")
            continue
        row = "".join(f"{s[f'p{q}']:>8.2f}" for q in PERCENTILES)
        extra = "  ".join(f"{k.replace('_', ' ')} m: {v:.1%}" if k.startswith("beyond") else
                          f"{k.replace('_', ' ')} px: {v:.1%}" for k, v in s.items() if k[:5] in ("beyon", "below"))
        lines.append(f"{label:<26}{s['n']:>8}{s['mean']:>8.2f}{row}{s['max']:>8.2f}" + (f"  {extra}" if extra else ""))
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) != 1 or args[0] in ("-h", "--help"):
        print("usage: python -m glamr.scenes.summary <folder of scene .npz files>", file=sys.stderr)
        return 2
    folder = Path(args[0])
    files = sorted(folder.glob("*.npz")) if folder.is_dir() else []
    if not files:
        print(f"{folder}: no scene .npz files there; give a split folder (e.g. .cache/glamr/scenes/<name>)",
              file=sys.stderr)
        return 2
    index = folder / "index.json"
    if index.is_file():
        names = json.loads(index.read_text()).get("sequences")
        files = [folder / f"{safe_name(n)}.npz" for n in names] if names else files
    print(format_summary(split_summary([load_scene(f) for f in files])))
    return 0


if __name__ == "__main__":  # pragma: no cover - the command line
    raise SystemExit(main())
