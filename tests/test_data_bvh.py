"""BVH source: parser, forward kinematics, retargeting accuracy on real CMU clips, prepare CLI."""
from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch

from glamr.body import SMPL_JOINT_NAMES, SkeletonBodyModel
from glamr.data.bvh import bone_pairs, bvh_fk, load_bvh, parse_bvh, resolve_joint_map, retarget
from glamr.data.resample import resample_sequence

TINY = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation
  JOINT LeftUpLeg
  {
    OFFSET 10 -5 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    JOINT LeftLeg
    {
      OFFSET 0 -40 0
      CHANNELS 3 Zrotation Yrotation Xrotation
      End Site
      {
        OFFSET 0 -40 0
      }
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0333333
1 90 2 90 0 0 0 0 0 0 0 0
0 90 0 0 0 0 90 90 0 0 0 90
"""


def test_parse_and_fk_channel_orders(tmp_path):
    p = tmp_path / "tiny.bvh"
    p.write_text(TINY)
    bvh = parse_bvh(p)
    assert bvh.names == ["Hips", "LeftUpLeg", "LeftLeg", "LeftLeg/end"]
    assert bvh.parents == [-1, 0, 1, 2] and bvh.num_frames == 2 and abs(bvh.fps - 30) < 1e-3
    pos, _ = bvh_fk(bvh)
    # frame 0: root at (1, 90, 2) rotated 90 deg about y: offsets (x, y, z) -> (z, y, -x)
    np.testing.assert_allclose(pos[0, 1].numpy(), [1 + 0, 85, 2 - 10], atol=1e-9)
    np.testing.assert_allclose(pos[0, 3].numpy(), [1, 5, -8], atol=1e-9)
    # frame 1: hip X=90 then Y=90 (R = Rx Ry, order as listed): thigh (0, -40, 0) -> (0, 0, -40)
    np.testing.assert_allclose(pos[1, 2].numpy() - pos[1, 1].numpy(), [0, 0, -40], atol=1e-9)
    # knee channels listed Z Y X, only X = 90 after the hip: shin -> R_hip Rx(90) (0, -40, 0)
    Rx = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])
    Ry = np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]])
    np.testing.assert_allclose(pos[1, 3].numpy() - pos[1, 2].numpy(), Rx @ Ry @ Rx @ [0, -40, 0], atol=1e-9)
    with pytest.raises(ValueError, match="MOTION"):
        (tmp_path / "bad.bvh").write_text(TINY.split("MOTION")[0])
        parse_bvh(tmp_path / "bad.bvh")


@pytest.fixture(scope="module")
def cmu(tmp_path_factory, shared_data):
    src = shared_data / "bvh" / "cmu_dance"
    dst = tmp_path_factory.mktemp("cmu_dance")
    for name in ("salsa_01.bvh", "martial_04.bvh", "indian_06.bvh"):
        shutil.copy(src / name, dst / name)
    return dst


def _bone_errors(path) -> tuple[np.ndarray, list]:
    bvh = parse_bvh(path)
    body = SkeletonBodyModel()
    out = retarget(bvh, body.rest_joints(None).double(), "auto", unit_scale=0.01)
    with torch.no_grad():
        j = body(torch.as_tensor(out["body_pose"]), global_orient=torch.as_tensor(out["root_orient"]),
                 transl=torch.as_tensor(out["trans"])).joints.double().numpy()
    mp = {jj: out["mapped_positions"][:, k] for k, jj in enumerate(out["mapped"])}
    pairs = bone_pairs(out["mapped"])
    errs = []
    for p, c in pairs:
        a, b = j[:, c] - j[:, p], mp[c] - mp[p]
        cos = (a * b).sum(-1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
        errs.append(np.degrees(np.arccos(np.clip(cos, -1, 1))))
    return np.stack(errs, 1), pairs


@pytest.mark.parametrize("name", ["salsa_01.bvh", "martial_04.bvh"])
def test_retarget_bone_directions_match_bvh_fk(cmu, name):
    """Every mapped SMPL bone after retargeting points where the BVH's own FK bone points (mean < 5 deg)."""
    torch.set_num_threads(1)
    err, pairs = _bone_errors(cmu / name)
    assert len(pairs) >= 20  # legs, feet, spine, neck, collars, arms, hands
    assert err.mean() < 2.0, f"mean bone direction error {err.mean():.2f} deg"
    # limbs are exact; the residue is the rest-pose difference of the branching torso / pelvis joints
    limbs = [i for i, (p, c) in enumerate(pairs) if SMPL_JOINT_NAMES[p] not in ("pelvis", "spine2", "spine3")]
    assert err[:, limbs].max() < 0.5
    assert err.max() < 5.0


def test_bvh_record_world_frame_and_fps(cmu):
    body = SkeletonBodyModel()
    seq = load_bvh(cmu / "salsa_01.bvh", body, fps_override={"salsa_*": 60})
    assert seq.fps == 60 and seq.meta["header_fps"] == pytest.approx(120, rel=1e-3)
    assert seq.meta["unit_scale"] == 0.01
    r = resample_sequence(seq, 30)
    assert r.num_frames == pytest.approx(seq.num_frames / 2, abs=1)
    from glamr.data.record import sequence_joints

    j = sequence_joints(body, r)
    assert np.isfinite(j).all()
    # z up: head above pelvis above feet; feet on the ground
    assert (j[:, 15, 2] > j[:, 0, 2]).mean() > 0.95 and (j[:, 0, 2] > j[:, 7, 2]).mean() > 0.95
    low = j[:, [7, 8, 10, 11], 2].min(1)
    assert 0.0 < np.median(low) < 0.1
    assert 0.7 < np.median(j[:, 0, 2]) < 1.1
    assert load_bvh(cmu / "martial_04.bvh", body, fps_override={"salsa_*": 60}).fps == pytest.approx(120, rel=1e-3)


def test_joint_map_presets_and_user_map(cmu):
    bvh = parse_bvh(cmu / "martial_04.bvh")
    auto = resolve_joint_map("auto", bvh)
    assert auto == resolve_joint_map("cmu_poser", bvh) and len(auto) == 24  # spine3 between chest and neck
    user = {"pelvis": "hip", "left_hip": "lThigh", "left_knee": "lShin", "left_ankle": "lFoot", "right_hip": "rThigh",
            "right_knee": "rShin", "right_ankle": "rFoot", "spine1": "abdomen", "head": "head",
            "left_shoulder": "lShldr", "left_elbow": "lForeArm", "left_wrist": "lHand", "right_shoulder": "rShldr",
            "right_elbow": "rForeArm", "right_wrist": "rHand"}
    assert set(resolve_joint_map(user, bvh)) == {0, 1, 2, 3, 4, 5, 7, 8, 15, 16, 17, 18, 19, 20, 21}
    from glamr.data.bvh import JointMapError
    from glamr.utils.errors import UserError

    with pytest.raises(JointMapError, match="missing pelvis"):  # a map without the joints the body needs
        resolve_joint_map({k: v for k, v in user.items() if k != "pelvis"}, bvh)
    with pytest.raises(UserError, match="preset"):
        resolve_joint_map("nope", bvh)
    # the Hips/LeftUpLeg preset on a renamed copy of the same skeleton
    rename = {"hip": "Hips", "abdomen": "Spine", "chest": "Spine1", "neck": "Neck", "head": "Head"}
    for s, side in (("l", "Left"), ("r", "Right")):
        rename.update({f"{s}Thigh": f"{side}UpLeg", f"{s}Shin": f"{side}Leg", f"{s}Foot": f"{side}Foot",
                       f"{s}Collar": f"{side}Shoulder", f"{s}Shldr": f"{side}Arm", f"{s}ForeArm": f"{side}ForeArm",
                       f"{s}Hand": f"{side}Hand"})
    bvh.names = [rename.get(n.split("/")[0], n.split("/")[0]) + ("/end" if n.endswith("/end") else "")
                 for n in bvh.names]
    hips = resolve_joint_map("auto", bvh)
    assert hips == resolve_joint_map("cmu_hips", bvh) == resolve_joint_map("cmuconvert", bvh)
    assert {0, 1, 4, 7, 10, 16, 18, 20} <= set(hips)


def test_prepare_cli_bvh(cmu, cfg_factory, capsys):
    from glamr.data.prepare import run

    cfg = cfg_factory("prepare", ["data=bvh", f"data.root={cmu}", "data.fps_override={salsa_*: 60}"])
    folder = run(cfg)
    out = capsys.readouterr().out
    assert "prepared bvh" in out and "0 file(s) skipped" in out
    from glamr.data.cache import load_split

    splits = {s: load_split(f"{folder}/{s}.npz") for s in ("train", "val", "test")}
    assert sum(a.num_sequences for a in splits.values()) == 3
    assert all(a.fps == 30.0 for a in splits.values())
    assert "up to date" not in out
