"""Look at BVH files before training on them: ``python -m glamr.data.inspect <file.bvh | folder> [options]``.

For one file: the hierarchy with each joint's channels, the channel layout (and whether position channels
replace the OFFSETs), frame count and rate, unit and up-axis guesses, whether the rest pose is a T-pose,
the proposed joint map with its coverage (as a ``data.joint_map`` value), and the imported clip: walking
speed of the root (m/s, after body-size compensation) and the retargeting checks (bone-direction error,
hinge twist error, see :func:`glamr.data.bvh_retarget.check_retarget`). For a folder: one line per file and
the totals. Options: ``--joint-map`` (auto, a preset or a YAML dict), ``--unit-scale``, ``--up-axis``,
``--fps``, ``--no-hierarchy``. Exit status 2 with one line for a missing path.
"""
from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..body import SMPL_JOINT_NAMES, SkeletonBodyModel
from ..utils.errors import UserError, report_user_errors
from .bvh import (UNITS, BadBVH, bvh_fk, check_retarget, choose_preset, load_bvh, parse_bvh, skeleton_span,
                  unit_scale_of)
from .bvh_presets import map_coverage, resolve_joint_map

__all__ = ["inspect_file", "walking_speed", "main"]


def walking_speed(trans: np.ndarray, fps: float, window_s: float = 0.5) -> float:
    """Median horizontal root speed (m/s) over ``window_s`` windows of a z-up translation ``(T, 3)``."""
    ok = np.isfinite(trans).all(axis=1)
    trans = trans[ok]
    k = max(int(round(window_s * fps)), 1)
    if trans.shape[0] <= k:
        return float("nan")
    d = np.linalg.norm(trans[k:, :2] - trans[:-k, :2], axis=-1)
    return float(np.median(d) * fps / k)


def _hierarchy(bvh: Any) -> list[str]:
    depth = {}
    out = []
    for j, (n, p) in enumerate(zip(bvh.names, bvh.parents)):
        depth[j] = 0 if p < 0 else depth[p] + 1
        ch = " ".join(bvh.channels[j]) if bvh.channels[j] else "-"
        out.append(f"  {'  ' * depth[j]}{n}  [{ch}]")
    return out


def _up_axis(bvh: Any) -> tuple[str, float]:
    """Up-axis guess (y or z: the longer body extent, a standing body is taller than wide) and the fraction
    of frames that agree."""
    pos, _ = bvh_fk(bvh)
    pos = pos[torch.isfinite(pos).all(dim=-1).all(dim=-1)].numpy()
    pos = pos[:, np.ptp(pos, axis=0).max(axis=-1) > 1e-9]  # without joints that never move (a dummy root)
    ext = pos.max(axis=1) - pos.min(axis=1)  # (T, 3) body extent per axis
    z_up = ext[:, 2] > ext[:, 1]
    frac = float(z_up.mean())
    return ("z", frac) if frac > 0.5 else ("y", 1.0 - frac)


def _map_text(jmap: dict, bvh: Any) -> str:
    def entry(e: dict) -> str:
        if len(e) == 1:
            return bvh.names[next(iter(e))]
        return "{" + ", ".join(f"{bvh.names[b]}: {w:.3g}" for b, w in e.items()) + "}"

    return "{" + ", ".join(f"{SMPL_JOINT_NAMES[j]}: {entry(e)}" for j, e in sorted(jmap.items())) + "}"


def inspect_file(path: Path, body: Any, joint_map: Any = "auto", unit_scale: Any = "auto", up_axis: str = "y",
                 fps: float | None = None) -> dict[str, Any]:
    """Everything :mod:`glamr.data.inspect` prints about one file, as a dict (``error`` set on failure)."""
    info: dict[str, Any] = {"file": str(path)}
    try:
        bvh = parse_bvh(path)
    except (BadBVH, OSError, UnicodeError) as e:
        info["error"] = str(e)
        return info
    info.update(bvh=bvh, joints=sum(not n.endswith("/end") for n in bvh.names), frames=bvh.num_frames,
                header_fps=bvh.fps, translation_mode=bvh.translation_mode,
                layout=sorted({" ".join(c) for c in bvh.channels if c}), span=skeleton_span(bvh))
    try:
        info["unit_scale"] = unit_scale_of(unit_scale, bvh)
    except (BadBVH, UserError) as e:
        info["error"] = str(e)
        return info
    info["unit"] = next((k for k, v in UNITS.items() if abs(v - info["unit_scale"]) < 1e-12), "non-standard")
    info["up_axis_guess"], info["up_fraction"] = _up_axis(bvh)
    info["preset"], best = choose_preset(bvh)
    info["proposed_map"], info["coverage"] = _map_text(best, bvh), map_coverage(best)
    try:
        jmap = resolve_joint_map(joint_map, bvh)
        info["map"], info["map_coverage"] = _map_text(jmap, bvh), map_coverage(jmap)
        seq, out = load_bvh(path, body, joint_map=joint_map, unit_scale=unit_scale, up_axis=up_axis, fps_override=fps,
                            with_retarget=True)
        rest = body.rest_joints(torch.zeros(body.num_betas)).reshape(24, 3).double()
        with torch.no_grad():
            j = body(torch.as_tensor(out["body_pose"]).float(), global_orient=torch.as_tensor(out["root_orient"]).float(),
                     transl=torch.as_tensor(out["trans"]).float()).joints.double().numpy()
        info["check"] = check_retarget(out, j.reshape(j.shape[0], 24, 3), rest)
        info["tpose"] = out["tpose"]
        raw = out["mapped_positions"][:, 0]
        info["speed"], info["raw_speed"] = walking_speed(seq.trans, seq.fps), walking_speed(raw, seq.fps)
        info["leg_ratio"], info["fps"] = seq.meta["leg_ratio"], seq.fps
    except (BadBVH, UserError) as e:
        info["error"] = str(e)
    return info


def _report(info: dict[str, Any], hierarchy: bool) -> list[str]:
    if "bvh" not in info:
        return [f"{info['file']}: {info['error']}"]
    lines = [f"file: {info['file']}"]
    if hierarchy:
        lines += ["hierarchy:"] + _hierarchy(info["bvh"])
    mode = ("position channels on every joint, read as the local translation (they replace the OFFSETs)"
            if info["translation_mode"] == "replace" else "position channels add to the OFFSETs")
    lines += [f"channels: {' | '.join(info['layout'])}; {mode}",
              f"frames: {info['frames']} at {info['header_fps']:.4g} fps (header) = {info['frames'] / info['header_fps']:.1f} s"
              if np.isfinite(info["header_fps"]) else f"frames: {info['frames']}, Frame Time invalid: set data.fps_override",
              f"unit: {info['unit']} ({info['unit_scale']:.4g} m per unit; skeleton spans {info['span']:.4g} units = "
              f"{info['span'] * info['unit_scale']:.2f} m; override with data.unit_scale)",
              f"up axis: {info['up_axis_guess']} (guess: the body is tallest along it in {100 * info['up_fraction']:.0f}% "
              f"of frames; set data.up_axis)",
              f"proposed joint map: preset {info['preset'] or 'none'}, {info['coverage'][0]}/24 SMPL joints "
              f"(unmapped: {', '.join(info['coverage'][1]) or 'none'})",
              f"  as data.joint_map: '{info['proposed_map']}'"]
    if "error" in info:
        return lines + [f"not importable: {info['error']}"]
    c = info["check"]
    lines += [f"rest pose: {'T-pose' if info['tpose'] else 'not a T-pose (rest correspondence from the clip)'}",
              f"imported: walking speed {info['speed']:.2f} m/s (raw {info['raw_speed']:.2f} m/s, body-size ratio "
              f"{info['leg_ratio']:.3f}) at {info['fps']:.4g} fps; bone error {c['bone_deg']:.2f} deg (max "
              f"{c['bone_max_deg']:.1f}), hinge twist {c['hinge_twist_deg']:.2f} deg, frame twist {c['frame_twist_deg']:.2f} deg"]
    return lines


def _summary(info: dict[str, Any]) -> str:
    name = Path(info["file"]).name
    if "check" not in info:
        return f"{name}: {info.get('error', '?')}"
    c = info["check"]
    return (f"{name}: {info['preset']} {info['map_coverage'][0]}/24, {info['translation_mode']}, "
            f"{info['unit']}, {info['speed']:.2f} m/s, bone {c['bone_deg']:.2f} deg, hinge twist "
            f"{c['hinge_twist_deg']:.2f} deg")


def _parse_map(text: str) -> Any:
    if text in (None, "", "auto") or not text.lstrip().startswith("{"):
        return text or "auto"
    import yaml

    return yaml.safe_load(text)


@report_user_errors
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m glamr.data.inspect", description=__doc__.split("\n")[0])
    ap.add_argument("path", help="a .bvh file or a folder of them")
    ap.add_argument("--joint-map", default="auto", help="auto, a preset name or a YAML dict smpl_joint: bvh_joint")
    ap.add_argument("--unit-scale", default="auto", help="auto, m|cm|mm|inch or metres per file unit")
    ap.add_argument("--up-axis", default="y", choices=("y", "z"))
    ap.add_argument("--fps", type=float, default=None, help="frame rate override (data.fps_override)")
    ap.add_argument("--no-hierarchy", action="store_true")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    torch.set_num_threads(1)
    path = Path(args.path).expanduser()
    if not path.exists():
        raise UserError(f"{path} not found: give a .bvh file or a folder of .bvh files")
    files = sorted(path.rglob("*.bvh")) if path.is_dir() else [path]
    if not files:
        raise UserError(f"{path}: no .bvh file found")
    body = SkeletonBodyModel()
    kw = dict(joint_map=_parse_map(args.joint_map), unit_scale=args.unit_scale, up_axis=args.up_axis, fps=args.fps)
    if len(files) == 1:
        print("\n".join(_report(inspect_file(files[0], body, **kw), not args.no_hierarchy)))
        return 0
    infos = [inspect_file(f, body, **kw) for f in files]
    for info in infos:
        print(_summary(info))
    ok = [i for i in infos if "check" in i]
    if ok:
        print(f"{len(ok)}/{len(infos)} file(s) importable; walking speed median {np.median([i['speed'] for i in ok]):.2f} "
              f"m/s; bone error mean {np.mean([i['check']['bone_deg'] for i in ok]):.2f} deg; hinge twist mean "
              f"{np.nanmean([i['check']['hinge_twist_deg'] for i in ok]):.2f} deg")
    else:
        print(f"0/{len(infos)} file(s) importable")
    return 0


if __name__ == "__main__":
    sys.exit(main())
