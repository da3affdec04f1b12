"""Rename a CMU Poser-style BVH (hip, abdomen, lThigh, lShldr, ...) to the cmuconvert / 3ds Max naming
(Hips, LowerBack, LeftHip, LeftKnee, LeftAnkle, LeftCollar, LeftShoulder = upper arm, LeftElbow, LeftWrist,
LeftFingerBase):
same skeleton and motion, other names. Used by the retargeting table and the tests."""
from __future__ import annotations

from pathlib import Path

from glamr.data.bvh_parse import parse_bvh, write_bvh

POSER_TO_3DSMAX = {"hip": "Hips", "abdomen": "LowerBack", "chest": "Spine1", "neck": "Neck", "head": "Head"}
for _s, _side in (("l", "Left"), ("r", "Right")):
    POSER_TO_3DSMAX.update({f"{_s}Thigh": f"{_side}Hip", f"{_s}Shin": f"{_side}Knee", f"{_s}Foot": f"{_side}Ankle",
                            f"{_s}Collar": f"{_side}Collar", f"{_s}Shldr": f"{_side}Shoulder",
                            f"{_s}ForeArm": f"{_side}Elbow", f"{_s}Hand": f"{_side}Wrist",
                            f"{_s}Mid1": f"{_side}FingerBase"})


def rename_to_cmuconvert(src: str | Path, dst: str | Path, frames: int | None = None) -> Path:
    bvh = parse_bvh(src)
    if frames is not None:
        bvh.motion = bvh.motion[:frames]
    bvh.names = [POSER_TO_3DSMAX.get(n, n) for n in bvh.names]
    return write_bvh(bvh, dst)
