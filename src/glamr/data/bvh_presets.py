"""Joint-name maps from BVH skeletons onto SMPL's 24 joints: presets, auto choice, loud failures.

A map is ``{smpl_joint: entry}``; an entry is a BVH joint name, a list of candidate names (the first present
wins), a ``{name: weight}`` dict (a virtual point: the weighted mean of those joints' positions) or null.
Names match case-insensitively and without a namespace prefix (``mixamorig:LeftArm`` matches ``LeftArm``);
end sites are ``"<joint>/end"``.
"""
from __future__ import annotations

from typing import Any, Mapping, Sequence

from ..body import SMPL_JOINT_NAMES
from ..utils.errors import UserError
from .bvh_parse import BadBVH, BVHMotion

__all__ = ["JOINT_MAP_PRESETS", "REQUIRED_JOINTS", "JointMapError", "resolve_joint_map", "choose_preset",
           "map_coverage", "check_joint_map"]

#: SMPL joints a motion source must map (the rest may stay at their rest rotation)
REQUIRED_JOINTS = ("pelvis", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
                   "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
                   "head")
_SPINE = ("spine1", "spine2", "spine3")


class JointMapError(BadBVH):
    """The joint map does not fit the file (a ``ValueError``: a motion source skips the file)."""


def _sided(table: dict[str, str], left: str, right: str) -> dict[str, list[str]]:
    """``{smpl_part: "@Name|@Other"}`` -> left_/right_ entries with ``@`` replaced by each side's token."""
    out: dict[str, list[str]] = {}
    for part, names in table.items():
        for side, token in (("left", left), ("right", right)):
            out[f"{side}_{part}"] = [n.replace("@", token) for n in names.split("|")]
    return out


# CMU in the Poser/Daz naming (hip, abdomen, chest, lThigh, lShldr, ...)
_CMU_POSER: dict[str, Any] = {
    # the Poser hip joint sits below the thighs: SMPL's pelvis lies between the hip line and the abdomen
    "pelvis": {"lThigh": 0.275, "rThigh": 0.275, "abdomen": 0.45},
    "spine1": "abdomen", "spine2": "chest", "spine3": {"chest": 0.5, "neck": 0.5}, "neck": "neck", "head": "head",
    **_sided({"hip": "@Thigh", "knee": "@Shin", "ankle": "@Foot", "foot": "@Foot/end", "collar": "@Collar",
              "shoulder": "@Shldr", "elbow": "@ForeArm", "wrist": "@Hand", "hand": "@Mid1|@Hand/end"}, "l", "r"),
}
# CMU cmuconvert (MotionBuilder: Hips/LHipJoint/LeftUpLeg/..., LeftShoulder = clavicle) and its 3ds Max
# variant (LeftHip/LeftKnee/LeftAnkle, LeftCollar + LeftShoulder = upper arm)
_CMUCONVERT: dict[str, Any] = {
    "pelvis": "Hips", "spine1": "LowerBack", "spine2": ["Spine", {"LowerBack": 0.5, "Spine1": 0.5}], "spine3": "Spine1",
    "neck": ["Neck", "Neck1"], "head": "Head",
    **_sided({"hip": "@UpLeg|@Hip", "knee": "@Leg|@Knee", "ankle": "@Foot|@Ankle",
              "foot": "@ToeBase|@Toe|@Foot/end|@Ankle/end", "collar": "@Collar|@Clavicle|@Shoulder",
              "shoulder": "@Arm|@UpArm|@Shoulder", "elbow": "@ForeArm|@Elbow", "wrist": "@Hand|@Wrist",
              "hand": "@FingerBase|@HandIndex1|@Hand/end|@Wrist/end"}, "Left", "Right"),
}
# Maya / MotionBuilder rigs with _L/_R suffixes (e.g. the Bandai-Namco locomotion set)
_MAYA: dict[str, Any] = {
    "pelvis": ["Hips", "Pelvis"], "spine1": ["Spine", "Spine1"], "spine2": ["Chest", "Spine2"],
    "spine3": [{"Chest": 0.5, "Neck": 0.5}, "UpperChest", "Spine3"], "neck": "Neck", "head": "Head",
    **_sided({"hip": "UpperLeg@|Thigh@", "knee": "LowerLeg@|Knee@|Calf@", "ankle": "Foot@|Ankle@",
              "foot": "Toes@|Toe@|Foot@/end", "collar": "Shoulder@|Clavicle@", "shoulder": "UpperArm@",
              "elbow": "LowerArm@|ForeArm@|Elbow@", "wrist": "Hand@|Wrist@", "hand": "Hand@/end"}, "_L", "_R"),
}
# Mixamo (mixamorig:Hips, ...; the namespace is ignored) and LAFAN1 (Hips/LeftUpLeg/.../LeftToe, no fingers)
_MIXAMO: dict[str, Any] = {
    "pelvis": "Hips", "spine1": "Spine", "spine2": "Spine1", "spine3": "Spine2", "neck": "Neck", "head": "Head",
    **_sided({"hip": "@UpLeg", "knee": "@Leg", "ankle": "@Foot", "foot": "@ToeBase|@Toe_End",
              "collar": "@Shoulder", "shoulder": "@Arm", "elbow": "@ForeArm", "wrist": "@Hand",
              "hand": "@HandMiddle1|@HandIndex1"}, "Left", "Right"),
}
_LAFAN = dict(_MIXAMO, **_sided({"foot": "@Toe|@ToeBase|@Foot/end", "hand": "@Hand/end"}, "Left", "Right"))

#: Presets: CMU Poser/Daz, CMU cmuconvert / 3ds Max, Maya/MotionBuilder (``UpperLeg_L``), Mixamo, LAFAN1.
JOINT_MAP_PRESETS: dict[str, dict[str, Any]] = {"cmu_poser": _CMU_POSER, "cmuconvert": _CMUCONVERT,
                                                "maya": _MAYA, "mixamo": _MIXAMO, "lafan": _LAFAN}
_ALIASES = {"cmu_hips": "cmuconvert", "3dsmax": "cmuconvert", "motionbuilder": "maya", "daz": "cmu_poser"}


def _norm(name: str) -> str:
    end = name.endswith("/end")
    base = name[:-4] if end else name
    return base.rsplit(":", 1)[-1].lower() + ("/end" if end else "")


def _lookup(entry: Any, index: dict[str, int]) -> dict[int, float] | None:
    if isinstance(entry, str):
        i = index.get(_norm(entry))
        return None if i is None else {i: 1.0}
    if isinstance(entry, Mapping):
        hits = [index.get(_norm(str(k))) for k in entry]
        if any(h is None for h in hits):
            return None
        total = float(sum(float(w) for w in entry.values()))
        if abs(total) < 1e-9:
            raise UserError(f"data.joint_map: weights of {dict(entry)} sum to zero")
        return {h: float(w) / total for h, w in zip(hits, entry.values())}
    if isinstance(entry, Sequence):
        for cand in entry:
            hit = _lookup(cand, index)
            if hit is not None:
                return hit
        return None
    raise UserError(f"data.joint_map: bad entry {entry!r} (a name, a list of names or a dict name -> weight)")


def _apply(table: Mapping[str, Any], bvh: BVHMotion, strict: bool) -> dict[int, dict[int, float]]:
    index = {_norm(n): i for i, n in enumerate(bvh.names)}
    out: dict[int, dict[int, float]] = {}
    owner: dict[int, int] = {}
    for smpl_name, entry in table.items():
        if smpl_name not in SMPL_JOINT_NAMES:
            raise UserError(f"data.joint_map: {smpl_name!r} is not an SMPL joint "
                                f"(one of {', '.join(SMPL_JOINT_NAMES)})")
        if entry is None:
            continue
        hit = _lookup(entry, index)
        if hit is None:
            if strict:
                raise JointMapError(f"{bvh.path}: data.joint_map.{smpl_name}={entry!r} names no joint of this file "
                                    f"(its joints: {_joint_list(bvh)}): fix the spelling")
            continue
        j = SMPL_JOINT_NAMES.index(smpl_name)
        if len(hit) == 1:  # one BVH joint drives one SMPL joint: the deeper SMPL joint keeps it
            b = next(iter(hit))
            if b in owner:
                if strict:
                    raise JointMapError(f"{bvh.path}: data.joint_map maps {bvh.names[b]!r} to both "
                                        f"{SMPL_JOINT_NAMES[owner[b]]} and {smpl_name}: map each joint once")
                out.pop(owner[b])
            owner[b] = j
        out[j] = hit
    return out


def _joint_list(bvh: BVHMotion) -> str:
    return ", ".join(n for n in bvh.names if not n.endswith("/end"))


def map_coverage(jmap: Mapping[int, Any]) -> tuple[int, list[str]]:
    """(number of SMPL joints mapped, names of the unmapped ones)."""
    return len(jmap), [n for i, n in enumerate(SMPL_JOINT_NAMES) if i not in jmap]


def _missing_required(jmap: Mapping[int, Any]) -> list[str]:
    miss = [n for n in REQUIRED_JOINTS if SMPL_JOINT_NAMES.index(n) not in jmap]
    if not any(SMPL_JOINT_NAMES.index(n) in jmap for n in _SPINE):
        miss.append("spine1|spine2|spine3")
    return miss


def choose_preset(bvh: BVHMotion) -> tuple[str, dict[int, dict[int, float]]]:
    """The preset that maps most joints of ``bvh`` (ties: the first listed) and its resolved map."""
    best, best_map = "", {}
    for name, table in JOINT_MAP_PRESETS.items():
        m = _apply(table, bvh, strict=False)
        if len(m) > len(best_map):
            best, best_map = name, m
    return best, best_map


def check_joint_map(joint_map: Any) -> None:
    """:class:`UserError` for a ``data.joint_map`` that fits no file (unknown preset, unknown SMPL joint,
    bad entry), before any file is read."""
    if joint_map is None or joint_map == "auto":
        return
    empty = BVHMotion(names=[], parents=[], offsets=None, channels=[], motion=None, frame_time=1.0)  # type: ignore[arg-type]
    if isinstance(joint_map, str):
        if _ALIASES.get(joint_map, joint_map) not in JOINT_MAP_PRESETS:
            resolve_joint_map(joint_map, empty)
        return
    if not isinstance(joint_map, Mapping):
        resolve_joint_map(joint_map, empty)
    for smpl_name, entry in joint_map.items():
        if smpl_name not in SMPL_JOINT_NAMES:
            _apply({smpl_name: entry}, empty, strict=False)
        if entry is not None:
            _lookup(entry, {})


def resolve_joint_map(joint_map: str | Mapping[str, Any] | None, bvh: BVHMotion) -> dict[int, dict[int, float]]:
    """SMPL joint index -> {BVH joint index: weight} for every mapped joint of ``bvh``.

    ``joint_map``: ``"auto"``/``None`` (the preset that maps most joints), a preset name (see
    :data:`JOINT_MAP_PRESETS`) or a mapping SMPL joint name -> entry. Raises :class:`JointMapError` (one line:
    the unmapped SMPL joints, the file's joint names and how to pass a map) when a required joint
    (:data:`REQUIRED_JOINTS`, and one spine joint) stays unmapped, when a user map names an unknown SMPL joint
    or a BVH joint the file lacks.
    """
    how = "auto"
    if joint_map is None or joint_map == "auto":
        how, jmap = choose_preset(bvh)
        how = f"auto (best preset: {how or 'none'})"
    elif isinstance(joint_map, str):
        name = _ALIASES.get(joint_map, joint_map)
        if name not in JOINT_MAP_PRESETS:
            raise UserError(f"data.joint_map={joint_map!r} is not a preset: choose auto, "
                            f"{', '.join(JOINT_MAP_PRESETS)} or give a dict SMPL joint -> BVH joint")
        how, jmap = name, _apply(JOINT_MAP_PRESETS[name], bvh, strict=False)
    elif isinstance(joint_map, Mapping):
        how, jmap = "the given map", _apply(joint_map, bvh, strict=True)
    else:
        raise UserError(f"data.joint_map={joint_map!r}: give auto, a preset name or a dict SMPL joint -> BVH joint")
    missing = _missing_required(jmap)
    if missing:
        _, unmapped = map_coverage(jmap)
        raise JointMapError(
            f"{bvh.path}: data.joint_map={how} maps {len(jmap)}/24 SMPL joints, missing {', '.join(missing)} "
            f"(unmapped: {', '.join(unmapped)}); the file's joints: {_joint_list(bvh)}; pass "
            f"data.joint_map=<{'|'.join(JOINT_MAP_PRESETS)}> or a map, e.g. "
            f"data.joint_map='{{pelvis: Hips, left_hip: LeftUpLeg, ...}}' "
            f"(python -m glamr.data.inspect <file> proposes one)")
    return jmap
