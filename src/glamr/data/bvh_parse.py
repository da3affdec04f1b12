"""BVH files: parser and forward kinematics.

Conventions
-----------
- A joint's local rotation is the product of its rotation channels in the order they are listed
  (``Zrotation Xrotation Yrotation`` -> ``R = Rz @ Rx @ Ry``, intrinsic), column vectors, degrees; a joint's
  position is ``parent_pos + parent_rot @ t`` with ``t`` its local translation. End sites are named
  ``"<joint>/end"``.
- Local translation ``t``: the OFFSET plus any position channels (the standard reading), except in
  *six-channel* files (every joint below the root has position channels, as MotionBuilder and Maya export
  them) whose channel values sit at the OFFSET rather than at zero: there the channels are the joint's local
  translation and *replace* the OFFSET (``BVHMotion.translation_mode == "replace"``).
- An end site with a zero OFFSET (a zero-length bone, common in MotionBuilder exports) is placed along its
  joint's rest bone direction, at 0.4 of that joint's own bone length, so hands, toes and heads keep a
  direction.
"""
from __future__ import annotations

import logging
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import roma
import torch

log = logging.getLogger(__name__)

__all__ = ["BVHMotion", "BadBVH", "parse_bvh", "bvh_fk", "END_SITE_FRACTION"]

_AXES = {"X": 0, "Y": 1, "Z": 2}
#: length of a synthesized end-site bone, as a fraction of its joint's own bone
END_SITE_FRACTION = 0.4


class BadBVH(ValueError):
    """A BVH file that cannot be used; the message names the file, the problem and what to do."""


@dataclass
class BVHMotion:
    """A parsed BVH file. Joints (end sites included, as ``"<parent>/end"``) in file order, parents first."""

    names: list[str]
    parents: list[int]
    offsets: np.ndarray  # (J, 3) in file units
    channels: list[list[str]]  # per joint, e.g. ["Xposition", ..., "Zrotation", ...]; [] for end sites
    motion: np.ndarray  # (T, C) channel values, degrees for rotations
    frame_time: float
    path: str = ""
    channel_index: list[list[int]] = field(default_factory=list)  # per joint, the motion columns
    translation_mode: str = "add"  # add: OFFSET + position channels; replace: the channels alone (below the root)
    synthesized_ends: list[str] = field(default_factory=list)  # zero-offset end sites given a direction

    @property
    def num_frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time if self.frame_time > 0 else float("nan")

    def index(self, name: str) -> int:
        return self.names.index(name)

    def children(self, j: int) -> list[int]:
        return [i for i, p in enumerate(self.parents) if p == j]

    def position_channels(self, j: int) -> list[int]:
        return [c for ch, c in zip(self.channels[j], self.channel_index[j]) if ch.endswith("position")]


def _parse_hierarchy(path: Path, tokens: list[str]):
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[list[str]] = []
    stack: list[int] = []
    i, pending = 1, None
    try:
        while i < len(tokens):
            tok = tokens[i]
            if tok in ("ROOT", "JOINT"):
                pending = tokens[i + 1]
                i += 2
            elif tok == "End":  # End Site
                pending = f"{names[stack[-1]]}/end"
                i += 2
            elif tok == "{":
                if pending is None:
                    raise ValueError("'{' without a joint")
                names.append(pending)
                parents.append(stack[-1] if stack else -1)
                offsets.append([0.0, 0.0, 0.0])
                channels.append([])
                stack.append(len(names) - 1)
                pending = None
                i += 1
            elif tok == "}":
                stack.pop()
                i += 1
            elif tok == "OFFSET":
                offsets[stack[-1]] = [float(t) for t in tokens[i + 1:i + 4]]
                i += 4
            elif tok == "CHANNELS":
                n = int(tokens[i + 1])
                channels[stack[-1]] = tokens[i + 2:i + 2 + n]
                i += 2 + n
            else:
                raise ValueError(f"unexpected token {tok!r}")
    except (IndexError, ValueError) as e:
        raise BadBVH(f"{path}: bad HIERARCHY ({e}): fix or remove the file") from None
    if not names or stack:
        raise BadBVH(f"{path}: unbalanced or empty HIERARCHY: fix or remove the file")
    for c in channels:
        for ch in c:
            if ch[1:] not in ("position", "rotation") or ch[0].upper() not in _AXES:
                raise BadBVH(f"{path}: unknown channel {ch!r}: fix or remove the file")
    return names, parents, np.asarray(offsets, dtype=np.float64), channels


def parse_bvh(path: str | Path) -> BVHMotion:
    """Parse a BVH file (any channel order, end sites, six-channel joints).

    Raises :class:`BadBVH` (a ``ValueError``) naming the file and the problem on malformed input. Frames
    with non-finite values are kept (as NaN); :func:`glamr.data.bvh.load_bvh` drops them with a count. The
    ``Frame Time`` is not checked here (``data.fps_override`` may replace it).
    """
    path = Path(path)
    text = path.read_text(errors="replace")
    m_motion = re.search(r"^\s*MOTION\s*$", text, flags=re.M)
    if m_motion is None:
        raise BadBVH(f"{path}: no MOTION section: fix or remove the file")
    head, body = text[: m_motion.start()], text[m_motion.end():]
    tokens = head.split()
    if not tokens or tokens[0] != "HIERARCHY":
        raise BadBVH(f"{path}: does not start with HIERARCHY: fix or remove the file")
    names, parents, offsets, channels = _parse_hierarchy(path, tokens)
    m_frames = re.search(r"Frames:\s*(-?\d+)", body)
    m_time = re.search(r"Frame\s+Time:\s*(\S+)", body)
    if not m_frames or not m_time:
        raise BadBVH(f"{path}: MOTION lacks 'Frames:' or 'Frame Time:': fix the header or remove the file")
    n_frames = int(m_frames.group(1))
    try:
        frame_time = float(m_time.group(1))
    except ValueError:
        frame_time = float("nan")
    if n_frames <= 0:
        raise BadBVH(f"{path}: 'Frames: {n_frames}': the file holds no motion: remove it from data.root")
    n_ch = sum(len(c) for c in channels)
    if n_ch == 0:
        raise BadBVH(f"{path}: no channels: fix or remove the file")
    rows = []
    for line in body[m_time.end():].splitlines():
        parts = line.split()
        if not parts:
            continue
        try:
            vals = np.array(parts, dtype=np.float64)
        except ValueError:
            vals = np.full(len(parts), np.nan)
        rows.append(vals)
    values = np.concatenate(rows) if rows else np.zeros(0)
    if rows and all(r.size == n_ch for r in rows):
        motion = np.stack(rows)
    else:  # values wrapped over lines: read the stream
        motion = values[: (values.size // n_ch) * n_ch].reshape(-1, n_ch)
    if motion.shape[0] < n_frames:
        log.warning("%s: header says %d frames, file holds %d; using those", path, n_frames, motion.shape[0])
    motion = motion[:n_frames]
    if motion.shape[0] == 0:
        raise BadBVH(f"{path}: no frame of motion data after the header: fix or remove the file")
    col, index = 0, []
    for c in channels:
        index.append(list(range(col, col + len(c))))
        col += len(c)
    bvh = BVHMotion(names=names, parents=parents, offsets=offsets, channels=channels, motion=motion,
                    frame_time=frame_time, path=str(path), channel_index=index)
    bvh.translation_mode = _translation_mode(bvh)
    _synthesize_end_sites(bvh)
    return bvh


def _translation_mode(bvh: BVHMotion) -> str:
    """``replace`` for six-channel files whose position channels hold the local translation, else ``add``."""
    below = [j for j, p in enumerate(bvh.parents) if p >= 0 and not bvh.names[j].endswith("/end")]
    if not below or not all(len(bvh.position_channels(j)) == 3 for j in below):
        return "add"
    finite = np.isfinite(bvh.motion).all(axis=1)
    m = bvh.motion[finite] if finite.any() else np.zeros((1, bvh.motion.shape[1]))
    near_offset = near_zero = 0.0
    for j in below:  # vote over the joints whose translation is fixed (bones), not the moving ones
        chan = m[:, bvh.position_channels(j)]
        if float(chan.std(axis=0).max()) > 1e-3 * (1.0 + float(np.abs(chan).max())):
            continue
        v = np.median(chan, axis=0)
        near_offset += float(np.linalg.norm(v - bvh.offsets[j]))
        near_zero += float(np.linalg.norm(v))
    return "replace" if near_offset <= near_zero else "add"


def _synthesize_end_sites(bvh: BVHMotion) -> None:
    for j, name in enumerate(bvh.names):
        p = bvh.parents[j]
        if not name.endswith("/end") or p < 0 or np.linalg.norm(bvh.offsets[j]) > 1e-9:
            continue
        bone = bvh.offsets[p]
        if bvh.translation_mode == "replace" and bvh.position_channels(p):
            pc = bvh.motion[:, bvh.position_channels(p)]
            pc = pc[np.isfinite(pc).all(axis=1)]
            if len(pc):
                bone = np.median(pc, axis=0)
        if bvh.parents[p] >= 0 and np.linalg.norm(bone) > 1e-9:
            bvh.offsets[j] = END_SITE_FRACTION * bone
            bvh.synthesized_ends.append(name)


def _local_transforms(bvh: BVHMotion) -> tuple[torch.Tensor, torch.Tensor]:
    """Local rotations ``(T, J, 3, 3)`` and translations ``(T, J, 3)`` of every joint, float64."""
    motion = torch.as_tensor(bvh.motion, dtype=torch.float64)
    T, J = motion.shape[0], len(bvh.names)
    rots = torch.eye(3, dtype=torch.float64).expand(T, J, 3, 3).clone()
    trans = torch.as_tensor(bvh.offsets, dtype=torch.float64).expand(T, J, 3).clone()
    for j, (chs, cols) in enumerate(zip(bvh.channels, bvh.channel_index)):
        rot_axes = [ch[0].upper() for ch in chs if ch.endswith("rotation")]
        rot_cols = [c for ch, c in zip(chs, cols) if ch.endswith("rotation")]
        if rot_axes:
            rots[:, j] = roma.euler_to_rotmat("".join(rot_axes), motion[:, rot_cols], degrees=True)
        replace = bvh.translation_mode == "replace" and bvh.parents[j] >= 0
        for ch, c in zip(chs, cols):
            if ch.endswith("position"):
                k = _AXES[ch[0].upper()]
                trans[:, j, k] = motion[:, c] if replace else trans[:, j, k] + motion[:, c]
    return rots, trans


def rest_translations(bvh: BVHMotion) -> torch.Tensor:
    """Local translations ``(J, 3)`` of the rest pose: the OFFSETs, or in ``replace`` files the median
    position channels (the translation every frame uses)."""
    t = torch.as_tensor(bvh.offsets, dtype=torch.float64).clone()
    if bvh.translation_mode == "replace":
        finite = np.isfinite(bvh.motion).all(axis=1)
        m = bvh.motion[finite] if finite.any() else bvh.motion
        for j in range(len(bvh.names)):
            pc = bvh.position_channels(j)
            if bvh.parents[j] >= 0 and len(pc) == 3:
                t[j] = torch.as_tensor(np.median(m[:, pc], axis=0))
    return t


def bvh_fk(bvh: BVHMotion, rest: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    """Global joint positions ``(T, J, 3)`` and rotations ``(T, J, 3, 3)`` in file units and axes (float64).

    ``rest=True``: the rest pose (all rotations zero, root at its OFFSET), ``T = 1``.
    """
    if rest:
        J = len(bvh.names)
        rots = torch.eye(3, dtype=torch.float64).expand(1, J, 3, 3)
        trans = rest_translations(bvh)[None]
    else:
        rots, trans = _local_transforms(bvh)
    g_rot: list[torch.Tensor] = []
    g_pos: list[torch.Tensor] = []
    for j, p in enumerate(bvh.parents):
        if p < 0:
            g_rot.append(rots[:, j])
            g_pos.append(trans[:, j])
        else:
            g_pos.append(g_pos[p] + (g_rot[p] @ trans[:, j, :, None])[..., 0])
            g_rot.append(g_rot[p] @ rots[:, j])
    return torch.stack(g_pos, 1), torch.stack(g_rot, 1)


def write_bvh(bvh: BVHMotion, path: str | Path) -> Path:
    """Write ``bvh`` as a BVH file (names, offsets, channels and motion as they are; end sites as End Site)."""
    path = Path(path)
    lines = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        pad = "  " * depth
        name = bvh.names[j]
        head = "End Site" if name.endswith("/end") else ("ROOT " if bvh.parents[j] < 0 else "JOINT ") + name
        lines.extend([pad + head, pad + "{", pad + "  OFFSET " + " ".join(f"{v:.6f}" for v in bvh.offsets[j])])
        if bvh.channels[j]:
            lines.append(pad + f"  CHANNELS {len(bvh.channels[j])} " + " ".join(bvh.channels[j]))
        for c in bvh.children(j):
            emit(c, depth + 1)
        lines.append(pad + "}")

    for r in (j for j, p in enumerate(bvh.parents) if p < 0):
        emit(r, 0)
    lines += ["MOTION", f"Frames: {bvh.num_frames}", f"Frame Time: {bvh.frame_time:.7f}"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in bvh.motion]
    path.write_text("\n".join(lines) + "\n")
    return path
