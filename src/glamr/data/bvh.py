"""BVH motion capture: parser, forward kinematics, joint-name maps and retargeting onto the SMPL tree.

Conventions
-----------
- BVH: a joint's local rotation is the product of its rotation channels in the order they are listed
  (``Zrotation Xrotation Yrotation`` -> ``R = Rz @ Rx @ Ry``, intrinsic), column vectors, degrees; a joint's
  position is ``parent_pos + parent_rot @ (offset + position channels)``. End sites are named
  ``"<joint>/end"``.
- The BVH rest pose (all channels zero) is assumed to face +z with +x to the body's left and y up, like
  SMPL's canonical frame (true of the CMU conversions); ``up_axis: z`` handles z-up files.
- World output: z up (``x_world = rot_x(+90 deg) @ x_yup``), metres, then resampled to 30 fps.

Retargeting: every mapped SMPL joint gets a world rotation that carries the SMPL rest-pose bones to its
mapped descendants onto the BVH bones at that frame (one bone: the BVH joint's own rotation, corrected by
the smallest rotation that aligns the bone, so the twist comes from the capture; several bones: the
Wahba / Procrustes fit). Unmapped SMPL joints keep the identity local rotation.
"""
from __future__ import annotations

import fnmatch
import logging
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import roma
import torch

from ..body import SMPL_JOINT_NAMES, SMPL_PARENTS
from ..utils.errors import UserError
from .record import MotionSequence

log = logging.getLogger(__name__)

__all__ = ["BVHMotion", "parse_bvh", "bvh_fk", "JOINT_MAP_PRESETS", "resolve_joint_map", "retarget",
           "load_bvh", "Y_UP_TO_Z_UP", "bone_pairs"]

#: y-up -> z-up world rotation (rot_x(+90 deg)): y -> z, z -> -y.
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

_AXES = {"X": 0, "Y": 1, "Z": 2}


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

    @property
    def num_frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    def index(self, name: str) -> int:
        return self.names.index(name)


def parse_bvh(path: str | Path) -> BVHMotion:
    """Parse a BVH file (any channel order, end sites, any number of roots' children).

    Raises ``ValueError`` naming the file and the problem on malformed input.
    """
    path = Path(path)
    text = path.read_text(errors="replace")
    m_motion = re.search(r"^\s*MOTION\s*$", text, flags=re.M)
    if m_motion is None:
        raise ValueError(f"{path}: no MOTION section")
    head, body = text[: m_motion.start()], text[m_motion.end():]
    tokens = head.split()
    if not tokens or tokens[0] != "HIERARCHY":
        raise ValueError(f"{path}: does not start with HIERARCHY")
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
        raise ValueError(f"{path}: bad HIERARCHY ({e})") from None
    if not names or stack:
        raise ValueError(f"{path}: unbalanced or empty HIERARCHY")
    m_frames = re.search(r"Frames:\s*(\d+)", body)
    m_time = re.search(r"Frame\s+Time:\s*([-+0-9.eE]+)", body)
    if not m_frames or not m_time:
        raise ValueError(f"{path}: MOTION lacks 'Frames:' or 'Frame Time:'")
    n_frames, frame_time = int(m_frames.group(1)), float(m_time.group(1))
    data_text = body[m_time.end():]
    values = np.array(data_text.split(), dtype=np.float64)
    n_ch = sum(len(c) for c in channels)
    if n_ch == 0:
        raise ValueError(f"{path}: no channels")
    usable = values.size // n_ch
    if usable < n_frames:
        log.warning("%s: header says %d frames, file holds %d; using those", path, n_frames, usable)
        n_frames = usable
    motion = values[: n_frames * n_ch].reshape(n_frames, n_ch)
    col, index = 0, []
    for c in channels:
        index.append(list(range(col, col + len(c))))
        col += len(c)
    for c in channels:
        for ch in c:
            if ch[1:] not in ("position", "rotation") or ch[0].upper() not in _AXES:
                raise ValueError(f"{path}: unknown channel {ch!r}")
    return BVHMotion(names=names, parents=parents, offsets=np.asarray(offsets, dtype=np.float64), channels=channels,
                     motion=motion, frame_time=frame_time, path=str(path), channel_index=index)


def _local_transforms(bvh: BVHMotion, frames: slice | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Local rotations ``(T, J, 3, 3)`` and translations ``(T, J, 3)`` of every joint, float64."""
    motion = torch.as_tensor(bvh.motion if frames is None else bvh.motion[frames], dtype=torch.float64)
    T, J = motion.shape[0], len(bvh.names)
    rots = torch.eye(3, dtype=torch.float64).expand(T, J, 3, 3).clone()
    trans = torch.as_tensor(bvh.offsets, dtype=torch.float64).expand(T, J, 3).clone()
    for j, (chs, cols) in enumerate(zip(bvh.channels, bvh.channel_index)):
        rot_axes = [ch[0].upper() for ch in chs if ch.endswith("rotation")]
        rot_cols = [c for ch, c in zip(chs, cols) if ch.endswith("rotation")]
        if rot_axes:
            rots[:, j] = roma.euler_to_rotmat("".join(rot_axes), motion[:, rot_cols], degrees=True)
        for ch, c in zip(chs, cols):
            if ch.endswith("position"):
                trans[:, j, _AXES[ch[0].upper()]] += motion[:, c]
    return rots, trans


def bvh_fk(bvh: BVHMotion, rest: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    """Global joint positions ``(T, J, 3)`` and rotations ``(T, J, 3, 3)`` in file units and axes (float64).

    ``rest=True``: the rest pose (all channels zero, root at its offset), ``T = 1``.
    """
    if rest:
        J = len(bvh.names)
        rots = torch.eye(3, dtype=torch.float64).expand(1, J, 3, 3)
        trans = torch.as_tensor(bvh.offsets, dtype=torch.float64)[None]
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


# --------------------------------------------------------------------------------------------------- joint maps
# A map entry: BVH joint name, a list of candidate names (the first present wins), a {name: weight} dict
# (a virtual point: weighted mean of joint positions) or null (unmapped).
_CMU_POSER: dict[str, Any] = {
    # the Poser hip joint sits below the thighs: SMPL's pelvis lies between the hip line and the abdomen
    "pelvis": {"lThigh": 0.275, "rThigh": 0.275, "abdomen": 0.45},
    "left_hip": "lThigh", "right_hip": "rThigh",
    "spine1": "abdomen", "spine2": "chest", "spine3": None,
    "left_knee": "lShin", "right_knee": "rShin",
    "left_ankle": "lFoot", "right_ankle": "rFoot",
    "left_foot": "lFoot/end", "right_foot": "rFoot/end",
    "neck": "neck", "head": "head",
    "left_collar": "lCollar", "right_collar": "rCollar",
    "left_shoulder": "lShldr", "right_shoulder": "rShldr",
    "left_elbow": "lForeArm", "right_elbow": "rForeArm",
    "left_wrist": "lHand", "right_wrist": "rHand",
    "left_hand": ["lMid1", "lHand/end"], "right_hand": ["rMid1", "rHand/end"],
}


def _side(name: str, side: str) -> list[str]:
    return [n.replace("@", side) for n in name.split("|")]


_CMU_HIPS: dict[str, Any] = {
    "pelvis": "Hips",
    "spine1": ["Spine", "LowerBack"], "spine2": ["Spine1", "Chest"], "spine3": ["Spine2", "Chest2", "UpperChest"],
    "neck": ["Neck", "Neck1"], "head": "Head",
}
for _smpl, _bvh in {"hip": "@UpLeg|@Thigh", "knee": "@Leg|@Shin", "ankle": "@Foot",
                    "foot": "@ToeBase|@Toe|@Toe_End|@Foot/end", "collar": "@Shoulder|@Collar",
                    "shoulder": "@Arm|@UpperArm", "elbow": "@ForeArm|@LowerArm", "wrist": "@Hand",
                    "hand": "@HandIndex1|@FingerBase|@HandMiddle1|@Hand/end"}.items():
    _CMU_HIPS[f"left_{_smpl}"] = _side(_bvh, "Left")
    _CMU_HIPS[f"right_{_smpl}"] = _side(_bvh, "Right")

#: Presets for the two common CMU conversions.
JOINT_MAP_PRESETS: dict[str, dict[str, Any]] = {"cmu_poser": _CMU_POSER, "cmu_hips": _CMU_HIPS}


def resolve_joint_map(joint_map: str | Mapping[str, Any] | None, bvh: BVHMotion) -> dict[int, dict[int, float]]:
    """SMPL joint index -> {BVH joint index: weight} for every mapped joint of ``bvh``.

    ``joint_map``: a preset name (``cmu_poser``, ``cmu_hips``), ``"auto"``/``None`` (the preset that matches
    most joint names) or a mapping SMPL joint name -> entry. Raises ``UserError`` when the pelvis cannot be
    mapped or an SMPL name is unknown.
    """
    if joint_map is None or joint_map == "auto":
        scores = {k: sum(_lookup(v, bvh) is not None for v in m.values() if v is not None)
                  for k, m in JOINT_MAP_PRESETS.items()}
        joint_map = max(scores, key=scores.get)
    if isinstance(joint_map, str):
        if joint_map not in JOINT_MAP_PRESETS:
            raise UserError(f"data.joint_map={joint_map!r} is not a preset: choose auto, "
                            f"{', '.join(JOINT_MAP_PRESETS)} or give a dict SMPL joint -> BVH joint")
        joint_map = JOINT_MAP_PRESETS[joint_map]
    out: dict[int, dict[int, float]] = {}
    for smpl_name, entry in dict(joint_map).items():
        if smpl_name not in SMPL_JOINT_NAMES:
            raise UserError(f"data.joint_map: {smpl_name!r} is not an SMPL joint (one of {', '.join(SMPL_JOINT_NAMES)})")
        if entry is None:
            continue
        hit = _lookup(entry, bvh)
        if hit is None:
            continue
        out[SMPL_JOINT_NAMES.index(smpl_name)] = hit
    if 0 not in out:
        raise UserError(f"{bvh.path}: data.joint_map maps the pelvis to no joint of this file "
                        f"(its root is {bvh.names[0]!r}); set data.joint_map to a dict SMPL joint -> BVH joint")
    return out


def _lookup(entry: Any, bvh: BVHMotion) -> dict[int, float] | None:
    names = {n: i for i, n in enumerate(bvh.names)}
    if isinstance(entry, str):
        return {names[entry]: 1.0} if entry in names else None
    if isinstance(entry, Mapping):
        if not all(k in names for k in entry):
            return None
        total = float(sum(float(w) for w in entry.values()))
        return {names[k]: float(w) / total for k, w in entry.items()}
    if isinstance(entry, Sequence):
        for cand in entry:
            hit = _lookup(cand, bvh)
            if hit is not None:
                return hit
        return None
    raise UserError(f"data.joint_map: bad entry {entry!r} (a name, a list of names or a dict name -> weight)")


def bone_pairs(mapped: Sequence[int] | set[int]) -> list[tuple[int, int]]:
    """(SMPL joint, nearest mapped descendant) for every mapped joint: the bones the retargeting controls."""
    mapped = set(mapped)
    pairs = []
    for c in range(1, len(SMPL_PARENTS)):
        if c not in mapped:
            continue
        p = SMPL_PARENTS[c]
        while p >= 0 and p not in mapped:
            p = SMPL_PARENTS[p]
        if p >= 0:
            pairs.append((p, c))
    return pairs


# -------------------------------------------------------------------------------------------------- retargeting
def _unit(v: torch.Tensor) -> torch.Tensor:
    return v / v.norm(dim=-1, keepdim=True).clamp(min=1e-12)


def _min_rotation(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Smallest rotation ``(..., 3, 3)`` taking unit ``a`` onto unit ``b`` (``(..., 3)``)."""
    axis = torch.cross(a, b, dim=-1)
    s = axis.norm(dim=-1, keepdim=True)
    c = (a * b).sum(-1, keepdim=True)
    angle = torch.atan2(s, c)
    # antiparallel: any axis perpendicular to a
    perp = torch.cross(a, torch.tensor([1.0, 0.0, 0.0], dtype=a.dtype).expand_as(a), dim=-1)
    perp = torch.where(perp.norm(dim=-1, keepdim=True) < 1e-6,
                       torch.cross(a, torch.tensor([0.0, 1.0, 0.0], dtype=a.dtype).expand_as(a), dim=-1), perp)
    axis = torch.where(s < 1e-9, _unit(perp) * (c < 0), axis / s.clamp(min=1e-12))
    return roma.rotvec_to_rotmat(axis * angle)


def _mapped_positions(pos: torch.Tensor, jmap: dict[int, dict[int, float]]) -> dict[int, torch.Tensor]:
    """Positions ``(T, 3)`` of every mapped SMPL joint from BVH positions ``(T, J, 3)``."""
    return {j: sum(w * pos[:, b] for b, w in entry.items()) for j, entry in jmap.items()}


def retarget(bvh: BVHMotion, rest_joints: np.ndarray | torch.Tensor, joint_map: Any = "auto",
             unit_scale: float = 0.01, up_axis: str = "y") -> dict[str, np.ndarray]:
    """Retarget a BVH clip onto the SMPL tree whose rest pose is ``rest_joints`` ``(24, 3)`` (model frame).

    Returns arrays at the file's frame rate, world z-up, metres: ``root_orient (T, 3)``, ``body_pose (T, 23, 3)``,
    ``trans (T, 3)`` (pelvis at the mapped BVH pelvis), plus ``bvh_positions (T, J, 3)`` (world, metres) and
    ``mapped`` (SMPL indices with a BVH joint) for checking.
    """
    rest = torch.as_tensor(np.asarray(rest_joints), dtype=torch.float64)
    jmap = resolve_joint_map(joint_map, bvh)
    pos, grot = bvh_fk(bvh)
    rest_pos, _ = bvh_fk(bvh, rest=True)
    # to the SMPL-canonical y-up frame (z-up files: rotate back), metres
    if up_axis == "z":
        to_y = torch.as_tensor(Y_UP_TO_Z_UP.T, dtype=torch.float64)
        pos, grot, rest_pos = pos @ to_y.T, to_y @ grot @ to_y.T, rest_pos @ to_y.T
    elif up_axis != "y":
        raise UserError(f"data.up_axis={up_axis!r}: choose y or z")
    pos, rest_pos = pos * unit_scale, rest_pos * unit_scale
    P = _mapped_positions(pos, jmap)
    P0 = _mapped_positions(rest_pos, jmap)
    T = pos.shape[0]
    mapped = sorted(jmap)
    children: dict[int, list[int]] = {j: [] for j in mapped}
    for p, c in bone_pairs(mapped):
        children[p].append(c)
    G: dict[int, torch.Tensor] = {}  # SMPL world rotations in the y-up frame, (T, 3, 3)
    eye = torch.eye(3, dtype=torch.float64).expand(T, 3, 3)
    for j in range(len(SMPL_PARENTS)):
        parent = SMPL_PARENTS[j]
        if j not in jmap:
            G[j] = G[parent] if parent >= 0 else eye
            continue
        kids = children[j]
        src = next(iter(jmap[j])) if len(jmap[j]) == 1 else None  # rotation source (a real BVH joint)
        if len(kids) >= 2:
            r = torch.stack([_unit(rest[c] - rest[j]) for c in kids])  # (K, 3)
            d = torch.stack([_unit(P[c] - P[j]) for c in kids], 1)  # (T, K, 3)
            M = (d[..., :, None] * r[None, :, None, :]).sum(1)  # sum_k d_k r_k^T, (T, 3, 3)
            G[j] = roma.special_procrustes(M)
            continue
        # twist from the BVH joint's own rotation (rest-aligned), else from the SMPL parent
        if src is not None and not bvh.names[src].endswith("/end"):
            base = grot[:, src]
            if kids:
                c = kids[0]
                C = _min_rotation(_unit(rest[c] - rest[j]), _unit(P0[c][0] - P0[j][0]))
                base = base @ C
        else:
            base = G[parent] if parent >= 0 else eye
        if kids:
            c = kids[0]
            now = (base @ _unit(rest[c] - rest[j])[:, None])[..., 0]
            base = _min_rotation(_unit(now), _unit(P[c] - P[j])) @ base
        G[j] = base
    Gs = torch.stack([G[j] for j in range(len(SMPL_PARENTS))], 1)  # (T, 24, 3, 3)
    par = torch.tensor([max(p, 0) for p in SMPL_PARENTS])
    local = Gs[:, par].transpose(-1, -2) @ Gs
    Q = torch.as_tensor(Y_UP_TO_Z_UP, dtype=torch.float64)
    local[:, 0] = Q @ Gs[:, 0]
    aa = roma.rotmat_to_rotvec(local)
    pelvis_w = P[0] @ Q.T
    return {"root_orient": aa[:, 0].numpy(), "body_pose": aa[:, 1:].numpy(),
            "trans": (pelvis_w - rest[0]).numpy(), "bvh_positions": (pos @ Q.T).numpy(),
            "mapped_positions": torch.stack([P[j] for j in mapped], 1).matmul(Q.T).numpy(),
            "mapped": np.asarray(mapped)}


# ------------------------------------------------------------------------------------------------------ loading
_UNITS = {"m": 1.0, "dm": 0.1, "cm": 0.01, "mm": 0.001, "inch": 0.0254}


def guess_unit_scale(bvh: BVHMotion, up_axis: str = "y") -> float:
    """Metres per file unit: the standard unit that makes the rest skeleton 1-2.3 m tall, else scale to 1.7 m."""
    rest, _ = bvh_fk(bvh, rest=True)
    up = 1 if up_axis == "y" else 2
    height = float(rest[0, :, up].max() - rest[0, :, up].min())
    if height <= 0:
        return 0.01
    for scale in (0.01, 1.0, 0.0254, 0.001, 0.1):
        if 1.0 <= height * scale <= 2.3:
            return scale
    log.warning("%s: rest skeleton is %.3g units tall, matching no standard unit; scaling it to 1.7 m",
                bvh.path, height)
    return 1.7 / height


def frame_rate(bvh: BVHMotion, name: str, fps_override: Any) -> float:
    """Frame rate of a file: the header's, unless ``fps_override`` (a number or {glob on the file stem: fps})."""
    if fps_override is None:
        return bvh.fps
    if isinstance(fps_override, (int, float)):
        return float(fps_override)
    if isinstance(fps_override, Mapping):
        for pattern, fps in fps_override.items():
            if fnmatch.fnmatch(name, str(pattern)):
                return float(fps)
        return bvh.fps
    raise UserError(f"data.fps_override={fps_override!r}: give a number or a dict file-glob -> fps")


def load_bvh(path: str | Path, body: torch.nn.Module, joint_map: Any = "auto", unit_scale: Any = "auto",
             up_axis: str = "y", fps_override: Any = None, name: str | None = None) -> MotionSequence:
    """One BVH file -> a :class:`MotionSequence` at the file's frame rate (world z-up, metres).

    The root translation is scaled by the ratio of the SMPL body's leg length to the capture's so the feet
    of the (differently sized) body model do not slide, and the lowest foot is put on the ground.
    """
    path = Path(path)
    bvh = parse_bvh(path)
    name = name or path.stem
    scale = guess_unit_scale(bvh, up_axis) if unit_scale in (None, "auto") else float(
        _UNITS.get(unit_scale, unit_scale) if isinstance(unit_scale, str) else unit_scale)
    with torch.no_grad():
        rest = body.rest_joints(torch.zeros(1, max(body.num_betas, 1))[..., : body.num_betas])[0] \
            if body.num_betas else body.rest_joints(None)
    rest = rest.double()
    out = retarget(bvh, rest, joint_map, unit_scale=scale, up_axis=up_axis)
    trans = out["trans"]
    jmap_idx = set(out["mapped"].tolist())
    # body-size compensation: scale horizontal root motion by the leg-length ratio
    hip, knee, ankle = 1, 4, 7
    if {hip, knee, ankle} <= jmap_idx:
        mp = {j: out["mapped_positions"][:, k] for k, j in enumerate(out["mapped"])}
        bvh_leg = np.median(np.linalg.norm(mp[hip] - mp[knee], axis=-1) + np.linalg.norm(mp[knee] - mp[ankle], axis=-1))
        smpl_leg = float((rest[hip] - rest[knee]).norm() + (rest[knee] - rest[ankle]).norm())
        ratio = smpl_leg / max(bvh_leg, 1e-6)
        trans = trans.copy()
        trans[:, :2] = trans[0, :2] + (trans[:, :2] - trans[0, :2]) * ratio
    fps = frame_rate(bvh, name, fps_override)
    betas = np.zeros(max(body.num_betas, 1), dtype=np.float32)
    seq = MotionSequence(name=name, source="bvh", fps=fps, root_orient=out["root_orient"].astype(np.float32),
                         body_pose=out["body_pose"].astype(np.float32), trans=trans.astype(np.float32),
                         betas=betas, gender="neutral",
                         meta={"file": str(path), "header_fps": bvh.fps, "unit_scale": scale})
    return ground_sequence(seq, body)


def ground_sequence(seq: MotionSequence, body: torch.nn.Module, percentile: float = 2.0,
                    sole: float | None = None) -> MotionSequence:
    """Shift ``trans`` vertically so the lowest foot joint sits ``sole`` metres above z = 0 (robust low percentile)."""
    from ..body import FOOT_JOINTS
    from .record import sequence_joints

    j = sequence_joints(body, seq)
    low = np.percentile(j[:, list(FOOT_JOINTS), 2].min(axis=1), percentile)
    if sole is None:
        rest = body.rest_joints(None) if body.num_betas == 0 else body.rest_joints(torch.zeros(body.num_betas))
        height = float(rest[..., 15, 1] - rest[..., 10, 1])  # head above toe joint, y-up model frame
        sole = 0.025 * height
    seq.trans = seq.trans.copy()
    seq.trans[:, 2] += np.float32(sole - low)
    return seq
