"""BVH motion capture -> :class:`MotionSequence` on the SMPL tree (world z-up, metres, the file's frame rate).

Parsing and forward kinematics: :mod:`glamr.data.bvh_parse` (six-channel joints, zero-length end sites);
joint-name maps: :mod:`glamr.data.bvh_presets`; twist-free retargeting and its checks:
:mod:`glamr.data.bvh_retarget`. World output: z up (``x_world = rot_x(+90 deg) @ x_yup``); the BVH is
read as y-up facing +z (``up_axis: z`` for z-up files). The root translation is scaled by the ratio of the
body model's leg length to the capture's (so the feet of a differently sized body do not slide) and the
lowest foot is put on the ground. Frames with non-finite values are dropped with a count.
"""
from __future__ import annotations

import fnmatch
import logging
import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch

from ..utils.errors import UserError
from .bvh_parse import BadBVH, BVHMotion, bvh_fk, parse_bvh, rest_translations
from .bvh_presets import JOINT_MAP_PRESETS, JointMapError, choose_preset, map_coverage, resolve_joint_map
from .bvh_retarget import Y_UP_TO_Z_UP, bone_pairs, check_retarget, retarget
from .record import MotionSequence

log = logging.getLogger(__name__)

__all__ = ["BVHMotion", "BadBVH", "JointMapError", "parse_bvh", "bvh_fk", "JOINT_MAP_PRESETS", "resolve_joint_map",
           "choose_preset", "map_coverage", "retarget", "check_retarget", "load_bvh", "Y_UP_TO_Z_UP", "bone_pairs",
           "guess_unit_scale", "unit_scale_of", "frame_rate", "check_fps_override", "ground_sequence",
           "skeleton_span", "UNITS"]

UNITS = {"m": 1.0, "dm": 0.1, "cm": 0.01, "mm": 0.001, "inch": 0.0254}
_HIP, _KNEE, _ANKLE = 1, 4, 7


def skeleton_span(bvh: BVHMotion) -> float:
    """Longest path between two joints along the bones (file units): about the body height (head to toe or
    fingertip to fingertip) whatever the rest pose. Translations that move over the clip (a root below a
    static dummy root) are not bones and count zero."""
    lengths = rest_translations(bvh).norm(dim=-1).numpy()
    for j in range(len(bvh.names)):
        pc = bvh.position_channels(j)
        if pc and bvh.parents[j] >= 0:
            v = bvh.motion[:, pc]
            v = v[np.isfinite(v).all(axis=1)]
            if len(v) > 1 and float(v.std(axis=0).max()) > 1e-3 * (1.0 + float(np.abs(v).max())):
                lengths[j] = 0.0
    adj: dict[int, list[int]] = {j: [] for j in range(len(bvh.names))}
    for j, p in enumerate(bvh.parents):
        if p >= 0:
            adj[j].append(p)
            adj[p].append(j)

    def far(start: int) -> tuple[int, float]:
        dist, stack = {start: 0.0}, [start]
        while stack:
            u = stack.pop()
            for v in adj[u]:
                if v not in dist:
                    dist[v] = dist[u] + float(lengths[v] if bvh.parents[v] == u else lengths[u])
                    stack.append(v)
        k = max(dist, key=dist.get)
        return k, dist[k]

    a, _ = far(0)
    return far(a)[1]


def guess_unit_scale(bvh: BVHMotion) -> float:
    """Metres per file unit: the standard unit that makes the skeleton span (:func:`skeleton_span`, about 1.2-1.4
    body heights) 1.3-3.2 m, else the scale that makes it 2.2 m (a 1.7 m body)."""
    span = skeleton_span(bvh)
    if span <= 0:
        raise BadBVH(f"{bvh.path}: all bones have zero length: fix or remove the file")
    for scale in (0.01, 1.0, 0.0254, 0.001, 0.1):
        if 1.3 <= span * scale <= 3.2:
            return scale
    log.warning("%s: skeleton spans %.3g file units, matching no standard unit; scaling it to 2.2 m "
                "(set data.unit_scale=<metres per file unit> or m|cm|mm|inch to override)", bvh.path, span)
    return 2.2 / span


def unit_scale_of(unit_scale: Any, bvh: BVHMotion) -> float:
    """``data.unit_scale`` (auto, a unit name or metres per file unit) -> metres per file unit."""
    if unit_scale in (None, "auto"):
        return guess_unit_scale(bvh)
    if isinstance(unit_scale, str) and unit_scale in UNITS:
        return UNITS[unit_scale]
    try:
        scale = float(unit_scale)
    except (TypeError, ValueError):
        scale = float("nan")
    if not (math.isfinite(scale) and scale > 0):
        raise UserError(f"data.unit_scale={unit_scale!r}: give auto, {', '.join(UNITS)} or metres per file unit (> 0)")
    return scale


def check_fps_override(fps_override: Any) -> None:
    """Raise a one-line :class:`UserError` unless ``data.fps_override`` is null, a number > 0 or {glob: fps > 0}."""
    values = list(fps_override.values()) if isinstance(fps_override, Mapping) else [fps_override]
    if fps_override is None:
        return
    for v in values:
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0
        if not ok:
            raise UserError(f"data.fps_override={fps_override!r}: give null (the header's rate), a frame rate > 0 "
                            "or a dict file-glob -> frame rate > 0, e.g. '{salsa_*: 60}'")


def frame_rate(bvh: BVHMotion, name: str, fps_override: Any) -> float:
    """Frame rate of a file: the header's, unless ``fps_override`` (a number or {glob on the file name: fps})."""
    check_fps_override(fps_override)
    if isinstance(fps_override, (int, float)):
        return float(fps_override)
    if isinstance(fps_override, Mapping):
        for pattern, fps in fps_override.items():
            if fnmatch.fnmatch(name, str(pattern)) or fnmatch.fnmatch(Path(name).name, str(pattern)):
                return float(fps)
    if not (math.isfinite(bvh.frame_time) and bvh.frame_time > 0):
        raise BadBVH(f"{bvh.path}: 'Frame Time: {bvh.frame_time:g}' must be > 0: fix the header or set "
                     f"data.fps_override (e.g. '{{{Path(name).name}: 30}}')")
    return bvh.fps


def _rest_joints(body: torch.nn.Module) -> torch.Tensor:
    with torch.no_grad():
        rest = body.rest_joints(torch.zeros(body.num_betas)) if body.num_betas else body.rest_joints(None)
    return rest.reshape(-1, 24, 3)[0].double()


def load_bvh(path: str | Path, body: torch.nn.Module, joint_map: Any = "auto", unit_scale: Any = "auto",
             up_axis: str = "y", fps_override: Any = None, name: str | None = None,
             with_retarget: bool = False) -> MotionSequence | tuple[MotionSequence, dict]:
    """One BVH file -> a :class:`MotionSequence` at the file's frame rate (world z-up, metres).

    Raises :class:`BadBVH` (a ``ValueError``; :class:`JointMapError` for a map that does not fit) for a file
    that cannot be used, :class:`UserError` for a bad setting. Non-finite frames come back as NaN rows
    (``meta["dropped_frames"]`` counts them); :func:`glamr.data.resample.split_finite` cuts there.
    ``with_retarget``: also return :func:`retarget`'s output (finite frames only).
    """
    path = Path(path)
    bvh = parse_bvh(path)
    name = name or path.stem
    fps = frame_rate(bvh, name, fps_override)
    ok = np.isfinite(bvh.motion).all(axis=1)
    if not ok.any():
        raise BadBVH(f"{path}: every frame holds non-finite values: fix or remove the file")
    dropped = int((~ok).sum())
    if dropped:
        bvh.motion = bvh.motion[ok]
    scale = unit_scale_of(unit_scale, bvh)
    rest = _rest_joints(body)
    out = retarget(bvh, rest, joint_map, unit_scale=scale, up_axis=up_axis)
    trans = out["trans"].copy()
    mapped = set(out["mapped"].tolist())
    ratio = 1.0
    if {_HIP, _KNEE, _ANKLE} <= mapped:  # body-size compensation of the horizontal root motion
        mp = {j: out["mapped_positions"][:, k] for k, j in enumerate(out["mapped"])}
        bvh_leg = np.median(np.linalg.norm(mp[_HIP] - mp[_KNEE], axis=-1)
                            + np.linalg.norm(mp[_KNEE] - mp[_ANKLE], axis=-1))
        smpl_leg = float((rest[_HIP] - rest[_KNEE]).norm() + (rest[_KNEE] - rest[_ANKLE]).norm())
        ratio = smpl_leg / max(float(bvh_leg), 1e-6)
        trans[:, :2] = trans[0, :2] + (trans[:, :2] - trans[0, :2]) * ratio
    T = ok.shape[0]

    def full(a: np.ndarray) -> np.ndarray:
        if not dropped:
            return a.astype(np.float32)
        x = np.full((T,) + a.shape[1:], np.nan, np.float32)
        x[ok] = a
        return x

    seq = MotionSequence(name=name, source="bvh", fps=fps, root_orient=full(out["root_orient"]),
                         body_pose=full(out["body_pose"]), trans=full(trans),
                         betas=np.zeros(max(body.num_betas, 1), dtype=np.float32), gender="neutral",
                         meta={"file": str(path), "header_fps": bvh.fps, "unit_scale": scale,
                               "translation_mode": bvh.translation_mode, "tpose_rest": out["tpose"],
                               "mapped": len(mapped), "leg_ratio": ratio, "dropped_frames": dropped})
    seq = ground_sequence(seq, body)
    return (seq, out) if with_retarget else seq


def ground_sequence(seq: MotionSequence, body: torch.nn.Module, percentile: float = 2.0,
                    sole: float | None = None) -> MotionSequence:
    """Shift ``trans`` vertically so the lowest foot joint sits ``sole`` metres above z = 0 (robust low
    percentile of the finite frames)."""
    from ..body import FOOT_JOINTS
    from .record import sequence_joints

    j = sequence_joints(body, seq)
    low = np.nanpercentile(j[:, list(FOOT_JOINTS), 2].min(axis=1), percentile)
    if sole is None:
        rest = _rest_joints(body)
        sole = 0.025 * float(rest[15, 1] - rest[10, 1])  # head above toe joint, y-up model frame
    seq.trans = seq.trans.copy()
    seq.trans[:, 2] += np.float32(sole - low)
    return seq
