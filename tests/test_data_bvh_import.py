"""BVH from any exporter: six-channel joints, non-T-pose rests, twist-free retargeting, joint-map presets and
loud failures, bad files and settings, inspect, and data=mix (issue 23, BVH parts of issue 26)."""
from __future__ import annotations

import shutil
import subprocess
import sys

import numpy as np
import pytest
import roma
import torch

from glamr.body import SkeletonBodyModel
from glamr.data.bvh import (BVHMotion, JointMapError, check_retarget, load_bvh, parse_bvh, resolve_joint_map,
                            retarget)
from glamr.data.bvh_parse import write_bvh
from glamr.data.bvh_presets import choose_preset
from glamr.utils.errors import UserError

torch.set_num_threads(1)
BANDAI_WALKS = ("dataset-2_walk_normal_006.bvh", "dataset-2_walk-turn-left_active_002.bvh", "dataset-2_run_normal_008.bvh")

# generic joint -> name in each naming (None: the exporter has no such joint)
_GENERIC = ["pelvis", "l_hip", "l_knee", "l_ankle", "l_foot", "r_hip", "r_knee", "r_ankle", "r_foot", "spine1",
            "spine2", "spine3", "neck", "head", "l_collar", "l_shoulder", "l_elbow", "l_wrist", "l_hand",
            "r_collar", "r_shoulder", "r_elbow", "r_wrist", "r_hand"]
_SMPL = {"pelvis": "pelvis", "spine1": "spine1", "spine2": "spine2", "spine3": "spine3", "neck": "neck", "head": "head"}
_SMPL.update({f"{s}_{k}": f"{side}_{k}" for s, side in (("l", "left"), ("r", "right"))
              for k in ("hip", "knee", "ankle", "foot", "collar", "shoulder", "elbow", "wrist", "hand")})


def _sided(base: dict, fmt_l, fmt_r) -> dict:
    out = {}
    for k, v in base.items():
        out[f"l_{k}"] = None if v is None else fmt_l(v)
        out[f"r_{k}"] = None if v is None else fmt_r(v)
    return out


NAMINGS = {
    "cmu_poser": {"pelvis": "hip", "spine1": "abdomen", "spine2": "chest", "spine3": None, "neck": "neck", "head": "head",
                  **_sided({"hip": "Thigh", "knee": "Shin", "ankle": "Foot", "foot": None, "collar": "Collar",
                            "shoulder": "Shldr", "elbow": "ForeArm", "wrist": "Hand", "hand": None},
                           lambda v: "l" + v, lambda v: "r" + v)},
    "cmuconvert": {"pelvis": "Hips", "spine1": "LowerBack", "spine2": "Spine", "spine3": "Spine1", "neck": "Neck",
                   "head": "Head", **_sided({"hip": "UpLeg", "knee": "Leg", "ankle": "Foot", "foot": "ToeBase",
                                             "collar": "Shoulder", "shoulder": "Arm", "elbow": "ForeArm",
                                             "wrist": "Hand", "hand": "FingerBase"},
                                            lambda v: "Left" + v, lambda v: "Right" + v)},
    "3dsmax": {"pelvis": "Hips", "spine1": "LowerBack", "spine2": "Spine", "spine3": "Spine1", "neck": "Neck",
               "head": "Head", **_sided({"hip": "Hip", "knee": "Knee", "ankle": "Ankle", "foot": "Toe",
                                         "collar": "Collar", "shoulder": "Shoulder", "elbow": "Elbow",
                                         "wrist": "Wrist", "hand": None}, lambda v: "Left" + v, lambda v: "Right" + v)},
    "maya": {"pelvis": "Hips", "spine1": "Spine", "spine2": "Chest", "spine3": None, "neck": "Neck", "head": "Head",
             **_sided({"hip": "UpperLeg", "knee": "LowerLeg", "ankle": "Foot", "foot": "Toes", "collar": "Shoulder",
                       "shoulder": "UpperArm", "elbow": "LowerArm", "wrist": "Hand", "hand": None},
                      lambda v: v + "_L", lambda v: v + "_R")},
    "mixamo": {"pelvis": "mixamorig:Hips", "spine1": "mixamorig:Spine", "spine2": "mixamorig:Spine1",
               "spine3": "mixamorig:Spine2", "neck": "mixamorig:Neck", "head": "mixamorig:Head",
               **_sided({"hip": "UpLeg", "knee": "Leg", "ankle": "Foot", "foot": "ToeBase", "collar": "Shoulder",
                         "shoulder": "Arm", "elbow": "ForeArm", "wrist": "Hand", "hand": "HandMiddle1"},
                        lambda v: "mixamorig:Left" + v, lambda v: "mixamorig:Right" + v)},
    "lafan": {"pelvis": "Hips", "spine1": "Spine", "spine2": "Spine1", "spine3": "Spine2", "neck": "Neck", "head": "Head",
              **_sided({"hip": "UpLeg", "knee": "Leg", "ankle": "Foot", "foot": "Toe", "collar": "Shoulder",
                        "shoulder": "Arm", "elbow": "ForeArm", "wrist": "Hand", "hand": None},
                       lambda v: "Left" + v, lambda v: "Right" + v)},
}
EXPECTED_PRESET = {"cmu_poser": "cmu_poser", "cmuconvert": "cmuconvert", "3dsmax": "cmuconvert", "maya": "maya",
                   "mixamo": "mixamo", "lafan": "lafan"}


def make_bvh(naming: dict, frames: int = 40, speed_cm_s: float = 120.0, seed: int = 0, units: float = 100.0) -> str:
    """A walking-like clip on the skeleton body's rest pose (y up, facing +z) in a naming; text of the file."""
    from glamr.body import SMPL_JOINT_NAMES, SMPL_PARENTS

    rest = SkeletonBodyModel().rest_joints(None).double().numpy() * units
    present = [g for g in _GENERIC if naming.get(g) is not None]
    idx = {g: SMPL_JOINT_NAMES.index(_SMPL[g]) for g in _GENERIC}
    by_smpl = {idx[g]: g for g in present}

    def parent_of(g):
        p = SMPL_PARENTS[idx[g]]
        while p >= 0 and p not in by_smpl:
            p = SMPL_PARENTS[p]
        return by_smpl.get(p)

    kids = {g: [c for c in present if parent_of(c) == g] for g in present}
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / 30.0
    phase = 2 * np.pi * 1.0 * t
    angles = {g: np.zeros((frames, 3)) for g in present}  # Z X Y degrees
    for s, sign in (("l", 1.0), ("r", -1.0)):
        angles[f"{s}_hip"][:, 1] = -25 * np.sin(phase) * sign
        angles[f"{s}_knee"][:, 1] = 30 + 30 * np.sin(phase + sign)
        angles[f"{s}_elbow"][:, 2] = sign * (30 + 25 * np.sin(phase))
        angles[f"{s}_shoulder"][:, 0] = -sign * 70  # arms down
    for g in present:
        angles[g] += rng.normal(0, 2.0, size=(frames, 3))
    lines = ["HIERARCHY"]

    def emit(g, depth):
        pad = "  " * depth
        p = parent_of(g)
        off = rest[idx[g]] - (rest[idx[p]] if p else 0)
        lines.append(pad + ("ROOT " if p is None else "JOINT ") + naming[g])
        lines.append(pad + "{")
        lines.append(pad + "  OFFSET " + " ".join(f"{v:.5f}" for v in (off if p else np.zeros(3))))
        lines.append(pad + ("  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation" if p is None
                            else "  CHANNELS 3 Zrotation Xrotation Yrotation"))
        for c in kids[g]:
            emit(c, depth + 1)
        if not kids[g]:
            lines.extend([pad + "  End Site", pad + "  {", pad + f"    OFFSET 0 {-0.02 * units:.5f} {0.04 * units:.5f}" if "ankle" in g or "foot" in g
                          else pad + "    OFFSET " + " ".join(f"{v:.5f}" for v in 0.3 * off), pad + "  }"])
        lines.append(pad + "}")

    emit("pelvis", 0)
    lines += ["MOTION", f"Frames: {frames}", "Frame Time: 0.0333333"]
    root = np.stack([np.zeros(frames), np.full(frames, rest[0, 1]) + 2 * np.sin(2 * phase), speed_cm_s * t], 1)
    order = []

    def walk(g):
        order.append(g)
        for c in kids[g]:
            walk(c)

    walk("pelvis")
    for f in range(frames):
        row = list(root[f] * units / 100.0) + [v for g in order for v in angles[g][f]]
        lines.append(" ".join(f"{v:.5f}" for v in row))
    return "\n".join(lines) + "\n"


def _check(path, joint_map="auto", **kw) -> tuple[dict, dict]:
    body = SkeletonBodyModel()
    rest = body.rest_joints(None).double()
    bvh = parse_bvh(path)
    from glamr.data.bvh import unit_scale_of

    out = retarget(bvh, rest, joint_map, unit_scale=unit_scale_of("auto", bvh), **kw)
    with torch.no_grad():
        j = body(torch.as_tensor(out["body_pose"]).float(), global_orient=torch.as_tensor(out["root_orient"]).float(),
                 transl=torch.as_tensor(out["trans"]).float()).joints.double().numpy()
    return out, check_retarget(out, j, rest)


# ----------------------------------------------------------------------------------------------- joint maps
@pytest.mark.parametrize("naming", list(NAMINGS))
def test_presets_cover_every_naming(tmp_path, naming):
    p = tmp_path / f"{naming}.bvh"
    p.write_text(make_bvh(NAMINGS[naming]))
    bvh = parse_bvh(p)
    preset, jmap = choose_preset(bvh)
    assert preset == EXPECTED_PRESET[naming]
    assert len(resolve_joint_map("auto", bvh)) >= 23
    out, c = _check(p)
    assert c["bone_deg"] < 2.0 and c["hinge_twist_deg"] < 5.0, c
    # the 3ds Max naming's LeftShoulder is the upper arm, its collar LeftCollar (not the upper arm)
    if naming == "3dsmax":
        assert bvh.names[next(iter(jmap[16]))] == "LeftShoulder" and bvh.names[next(iter(jmap[13]))] == "LeftCollar"


def test_unknown_naming_fails_loudly_with_one_line(tmp_path):
    names = {g: f"bone{i}" for i, g in enumerate(_GENERIC)}
    p = tmp_path / "odd.bvh"
    p.write_text(make_bvh(names))
    with pytest.raises(JointMapError) as e:
        resolve_joint_map("auto", parse_bvh(p))
    msg = str(e.value)
    assert "\n" not in msg and "left_knee" in msg and "bone3" in msg and "data.joint_map" in msg
    assert "glamr.data.inspect" in msg
    # a user map that covers it works; a misspelt joint name is an error, not a silent drop
    user = {"pelvis": "bone0", "left_hip": "bone1", "left_knee": "bone2", "left_ankle": "bone3",
            "right_hip": "bone5", "right_knee": "bone6", "right_ankle": "bone7", "spine1": "bone9", "head": "bone13",
            "left_shoulder": "bone15", "left_elbow": "bone16", "left_wrist": "bone17",
            "right_shoulder": "bone20", "right_elbow": "bone21", "right_wrist": "bone22"}
    assert len(resolve_joint_map(user, parse_bvh(p))) == 15
    with pytest.raises(JointMapError, match=r"left_elbow='bone61' names no joint"):
        resolve_joint_map(dict(user, left_elbow="bone61"), parse_bvh(p))
    with pytest.raises(UserError, match="not an SMPL joint"):
        resolve_joint_map(dict(user, left_elbw="bone16"), parse_bvh(p))


def test_unit_warning_names_the_key(tmp_path, caplog):
    p = tmp_path / "odd_units.bvh"
    p.write_text(make_bvh(NAMINGS["cmuconvert"], units=3.0))  # 3 file units per metre: no standard unit
    with caplog.at_level("WARNING"):
        seq = load_bvh(p, SkeletonBodyModel())
    assert "data.unit_scale" in caplog.text
    from glamr.data.bvh import skeleton_span

    assert skeleton_span(parse_bvh(p)) * seq.meta["unit_scale"] == pytest.approx(2.2)
    assert load_bvh(p, SkeletonBodyModel(), unit_scale=1 / 3.0).meta["unit_scale"] == pytest.approx(1 / 3.0)


# --------------------------------------------------------------------------------- six channels, re-rigged rests
SIX = """HIERARCHY
ROOT Root
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Hips
  {
    OFFSET 0 90 0
    CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
    JOINT UpperLeg_L
    {
      OFFSET 38 0 0
      CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 0 0
      }
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0333333
0 0 0 0 0 0 5 91 100 0 0 0 40 0 0 -90 0 0
0 0 0 0 0 0 5 91 110 0 0 0 40 0 0 -90 0 0
"""


def test_six_channel_positions_replace_offsets(tmp_path):
    p = tmp_path / "six.bvh"
    p.write_text(SIX)
    bvh = parse_bvh(p)
    assert bvh.translation_mode == "replace"
    from glamr.data.bvh import bvh_fk

    pos, _ = bvh_fk(bvh)
    np.testing.assert_allclose(pos[0, 1].numpy(), [5, 91, 100], atol=1e-9)  # not 90 + 91
    np.testing.assert_allclose(pos[1, 2].numpy(), [45, 91, 110], atol=1e-9)  # 40 along x, not 78
    # the zero-length end site gets a direction: 0.4 of its joint's bone, along the bone
    np.testing.assert_allclose(pos[0, 3].numpy() - pos[0, 2].numpy(), [0, -16, 0], atol=1e-6)
    # channels at zero with a non-zero OFFSET: the standard additive reading
    add = SIX.replace("5 91 100 0 0 0 40 0 0", "0 0 0 0 0 0 0 0 0").replace("5 91 110 0 0 0 40 0 0", "0 0 0 0 0 0 0 0 0")
    (tmp_path / "add.bvh").write_text(add)
    assert parse_bvh(tmp_path / "add.bvh").translation_mode == "add"


def _rerig(bvh: BVHMotion, seed: int = 3) -> BVHMotion:
    """The same motion with every joint's frame turned so its bone lies along the parent's x axis, a random
    twist about it, and six channels per joint (MotionBuilder style): positions are unchanged."""
    from glamr.data.bvh_parse import _local_transforms

    rots, trans = _local_transforms(bvh)
    J, T = len(bvh.names), bvh.num_frames
    rng = np.random.default_rng(seed)
    F = []
    for j in range(J):
        kids = [c for c in bvh.children(j) if np.linalg.norm(bvh.offsets[c]) > 1e-9]
        twist = roma.rotvec_to_rotmat(torch.tensor([rng.uniform(-np.pi, np.pi), 0.0, 0.0], dtype=torch.float64))
        if kids and j > 0:
            u = torch.as_tensor(bvh.offsets[kids[0]] / np.linalg.norm(bvh.offsets[kids[0]]))
            x = torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)
            axis = torch.cross(x, u, dim=0)
            ang = torch.atan2(axis.norm(), (x * u).sum())
            F.append(roma.rotvec_to_rotmat(axis / axis.norm().clamp(min=1e-12) * ang) @ twist)
        else:
            F.append(torch.eye(3, dtype=torch.float64) if j == 0 else twist)
    F = torch.stack(F)
    par = [max(p, 0) for p in bvh.parents]
    new_rot = F[par].transpose(-1, -2)[None] @ rots @ F[None]
    new_rot[:, 0] = rots[:, 0] @ F[0]
    new_trans = (F[par].transpose(-1, -2)[None] @ trans[..., None])[..., 0]
    new_trans[:, 0] = trans[:, 0]
    ch = ["Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"]
    keep = [j for j in range(J) if not bvh.names[j].endswith("/end")]
    cols = []
    for j in keep:
        cols += [new_trans[:, j], roma.rotmat_to_euler("ZXY", new_rot[:, j], degrees=True)]
    motion = torch.cat(cols, 1).numpy()
    offsets = new_trans[0].numpy().copy()
    offsets[0] = 0.0  # the root's position channels add to its OFFSET
    for j in range(J):
        if bvh.names[j].endswith("/end"):
            offsets[j] = (F[bvh.parents[j]].T @ torch.as_tensor(bvh.offsets[j])).numpy()
    channels = [ch if j in keep else [] for j in range(J)]
    index, col = [], 0
    for c in channels:
        index.append(list(range(col, col + len(c))))
        col += len(c)
    return BVHMotion(names=list(bvh.names), parents=list(bvh.parents), offsets=offsets, channels=channels,
                     motion=motion, frame_time=bvh.frame_time, channel_index=index)


def test_rerigged_rest_frames_do_not_become_twist(tmp_path, shared_data):
    """A CMU clip re-exported with bones along the parent's x axis, random joint-frame twists and six channels
    imports as the same SMPL motion: the rest-frame differences are absorbed, not turned into twist."""
    src = parse_bvh(shared_data / "bvh" / "cmu_dance" / "martial_04.bvh")
    src.motion = src.motion[:600:2]
    p = write_bvh(_rerig(src), tmp_path / "rerig.bvh")
    rerig = parse_bvh(p)
    assert rerig.translation_mode == "replace"
    from glamr.data.bvh import bvh_fk

    np.testing.assert_allclose(bvh_fk(rerig)[0].numpy(), bvh_fk(src)[0].numpy(), atol=1e-3)  # same positions
    rest = SkeletonBodyModel().rest_joints(None).double()
    a = retarget(src, rest, "auto", unit_scale=0.01)
    b = retarget(rerig, rest, "auto", unit_scale=0.01)
    assert a["tpose"] and not b["tpose"]
    from glamr.data.bvh_retarget import HINGES, world_rotations

    def diff(x, y):
        Gx, Gy = world_rotations(x["root_orient"], x["body_pose"]), world_rotations(y["root_orient"], y["body_pose"])
        return torch.rad2deg(roma.rotmat_geodesic_distance(Gx, Gy))  # (T, 24)

    # the clip-based correspondence absorbs the exporter's joint frames exactly
    exact = diff(retarget(src, rest, "auto", unit_scale=0.01, rest_frames="clip"), b)
    assert float(exact.max()) < 0.05, exact.max(0).values
    # hinge joints (hips, knees, ankles, shoulders, elbows) take their twist from the anatomy in both readings
    assert float(diff(a, b)[:, sorted(HINGES)].mean()) < 2.0


@pytest.fixture(scope="module")
def bandai(tmp_path_factory, shared_data):
    src = shared_data / "bvh" / "bandai_locomotion"
    dst = tmp_path_factory.mktemp("bandai")
    for name in BANDAI_WALKS:
        shutil.copy(src / name, dst / name)
    return dst


def test_bandai_imports_twist_free(bandai):
    for name in BANDAI_WALKS[:2]:
        bvh = parse_bvh(bandai / name)
        assert bvh.translation_mode == "replace" and choose_preset(bvh)[0] == "maya"
        out, c = _check(bandai / name)
        assert len(out["mapped"]) >= 23 and not out["tpose"]
        assert c["bone_deg"] < 2.0 and c["hinge_twist_deg"] < 5.0 and c["frame_twist_deg"] < 5.0, c


def test_cmuconvert_renamed_cmu_clip(tmp_path, shared_data):
    """A CMU Poser clip with its joints renamed to the cmuconvert / 3ds Max naming imports as well as the original."""
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from benchmarks_bvh_rename import rename_to_cmuconvert

    src = shared_data / "bvh" / "cmu_dance" / "martial_04.bvh"
    p = rename_to_cmuconvert(src, tmp_path / "martial_04_cmuconvert.bvh", frames=400)
    bvh = parse_bvh(p)
    assert "LHipJoint" not in bvh.names and "LeftHip" in bvh.names and choose_preset(bvh)[0] == "cmuconvert"
    out, c = _check(p)
    assert len(out["mapped"]) >= 23 and c["bone_deg"] < 2.0 and c["hinge_twist_deg"] < 5.0, c


# ------------------------------------------------------------------------------------------------ bad input
def _prepare(cfg_factory, root, *extra):
    from glamr.data.prepare import run

    return run(cfg_factory("prepare", ["data=bvh", f"data.root={root}", *extra]))


def test_bad_files_are_skipped_and_bad_frames_dropped(tmp_path, cfg_factory, capsys):
    root = tmp_path / "mixed"
    root.mkdir()
    for i in range(3):
        (root / f"good_{i}.bvh").write_text(make_bvh(NAMINGS["cmuconvert"], frames=60, seed=i))
    (root / "odd.bvh").write_text(make_bvh({g: f"bone{i}" for i, g in enumerate(_GENERIC)}))
    lines = make_bvh(NAMINGS["maya"], frames=60).splitlines()
    start = lines.index("Frame Time: 0.0333333") + 1
    for k in range(20, 25):  # 5 frames of NaN in the middle
        lines[start + k] = " ".join(["nan"] * len(lines[start + k].split()))
    (root / "holes.bvh").write_text("\n".join(lines) + "\n")
    (root / "empty.bvh").write_text(make_bvh(NAMINGS["maya"], frames=3).replace("Frames: 3", "Frames: 0"))
    folder = _prepare(cfg_factory, root)
    out = capsys.readouterr().out
    assert "2 file(s) skipped, 5 bad frame(s) dropped" in out
    from glamr.data.cache import load_split, read_manifest

    man = read_manifest(folder)
    reasons = dict(man["skipped"])
    assert "unmapped" in reasons[str(root / "odd.bvh")] and "Frames: 0" in reasons[str(root / "empty.bvh")]
    names = np.concatenate([load_split(f"{folder}/{s}.npz").names for s in ("train", "val", "test")])
    assert {"holes#0", "holes#1"} <= set(names.tolist())  # both finite runs of the file with NaN frames kept


def test_nothing_usable_fails_with_the_first_reason(tmp_path):
    root = tmp_path / "odd"
    root.mkdir()
    (root / "odd.bvh").write_text(make_bvh({g: f"bone{i}" for i, g in enumerate(_GENERIC)}))
    r = subprocess.run([sys.executable, "-m", "glamr.data.prepare", "data=bvh", f"data.root={root}",
                        f"paths.cache_dir={tmp_path}/cache", f"hydra.run.dir={tmp_path}/h"],
                       capture_output=True, text=True)
    assert r.returncode == 2, r.stderr
    err = [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]
    assert len(err) == 1 and "odd.bvh" in err[0] and "data.joint_map" in err[0] and "Traceback" not in r.stderr


@pytest.mark.parametrize("override,match", [
    ("data.fps_override=0", "data.fps_override=0"), ("data.fps_override=-30", "data.fps_override=-30"),
    ("data.batch_size=0", "data.batch_size=0"), ("data.root=/nonexistent/bvh", "/nonexistent/bvh not found"),
    ("data.joint_map=nope", "data.joint_map='nope' is not a preset"), ("data.unit_scale=-1", "data.unit_scale=-1"),
    ("data.joint_map={left_elbw: x}", "'left_elbw' is not an SMPL joint")])
def test_bad_settings_one_line(tmp_path, cfg_factory, capsys, override, match):
    root = tmp_path / "ok"
    root.mkdir()
    (root / "a.bvh").write_text(make_bvh(NAMINGS["maya"], frames=20))
    with pytest.raises(SystemExit) as e:
        _prepare(cfg_factory, root, override)
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and len(err) == 1 and match in err[0] and not (tmp_path / "cache").exists()


def test_frame_time_zero_names_the_file_and_the_fix(tmp_path, cfg_factory, capsys):
    root = tmp_path / "ft"
    root.mkdir()
    (root / "zero.bvh").write_text(make_bvh(NAMINGS["maya"], frames=20).replace("Frame Time: 0.0333333", "Frame Time: 0"))
    with pytest.raises(SystemExit):
        _prepare(cfg_factory, root)
    assert "zero.bvh: 'Frame Time: 0' must be > 0: fix the header or set data.fps_override" in capsys.readouterr().err
    folder = _prepare(cfg_factory, root, "data.fps_override=30")  # the override makes the file usable
    from glamr.data.cache import read_manifest

    assert not read_manifest(folder)["skipped"]


def test_missing_data_fails_before_anything_is_built(cfg_factory, tmp_path):
    """train.py builds the data module first: its constructor checks the data folder (nothing prepared)."""
    from glamr.train import instantiate

    cfg = cfg_factory("train", ["data=amass", f"data.root={tmp_path}/none"])
    with pytest.raises(UserError, match=r"none not found: set data.root=.*https://amass.is.tue.mpg.de/"):
        instantiate(cfg.data, _recursive_=False)
    cfg = cfg_factory("train", ["data=bvh", f"data.root={tmp_path}/none"])
    with pytest.raises(UserError, match="none not found: set data.root="):
        instantiate(cfg.data, _recursive_=False)
    assert not (tmp_path / "cache").exists()


# ------------------------------------------------------------------------------------------ Bandai, prepare
def test_prepare_bandai_needs_no_map_and_walks_at_walking_speed(bandai, cfg_factory, capsys):
    folder = _prepare(cfg_factory, bandai)
    assert "0 file(s) skipped" in capsys.readouterr().out
    from glamr.data.cache import load_split
    from glamr.data.inspect import walking_speed

    speeds = {}
    for s in ("train", "val", "test"):
        a = load_split(f"{folder}/{s}.npz")
        for k, n in enumerate(a.names):
            speeds[str(n)] = walking_speed(a.trans[a.offsets[k]:a.offsets[k + 1]], a.fps)
    walks = [v for n, v in speeds.items() if "_walk" in n]
    assert len(walks) == 2 and all(0.9 <= v <= 1.5 for v in walks), speeds
    assert speeds["dataset-2_run_normal_008"] > max(walks)


# -------------------------------------------------------------------------------------------------- inspect
def test_inspect_file_and_folder(bandai, tmp_path):
    r = subprocess.run([sys.executable, "-m", "glamr.data.inspect", str(bandai / BANDAI_WALKS[0])],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    out = r.stdout
    for text in ("hierarchy:", "UpperLeg_L  [Xposition", "replace the OFFSETs", "230 at 30 fps", "unit: cm",
                 "up axis: y", "preset maya, 24/24", "not a T-pose", "walking speed 1.0"):
        assert text in out, text
    (tmp_path / "f").mkdir()
    (tmp_path / "f" / "odd.bvh").write_text(make_bvh({g: f"bone{i}" for i, g in enumerate(_GENERIC)}))
    (tmp_path / "f" / "ok.bvh").write_text(make_bvh(NAMINGS["lafan"]))
    r = subprocess.run([sys.executable, "-m", "glamr.data.inspect", str(tmp_path / "f")], capture_output=True, text=True)
    assert r.returncode == 0 and "1/2 file(s) importable" in r.stdout and "ok.bvh: lafan 24/24" in r.stdout
    r = subprocess.run([sys.executable, "-m", "glamr.data.inspect", str(tmp_path / "nope")], capture_output=True, text=True)
    assert r.returncode == 2 and "not found" in r.stderr


# ------------------------------------------------------------------------------------------------------ mix
def test_mix_of_sources_weights_and_per_source_test(tmp_path, cfg_factory):
    root = tmp_path / "clips"
    root.mkdir()
    for i in range(4):
        (root / f"c{i}.bvh").write_text(make_bvh(NAMINGS["lafan"], frames=90, seed=i))
    cfg = cfg_factory("train", [
        "data=mix", "data.window=20", "data.batch_size=4", "data.test_source=clips", "data.test_windows=4",
        f"data.sources=[{{name: proc, source: synthetic, weight: 1.0, num_sequences: 8, num_frames: 60}}, "
        f"{{name: clips, source: bvh, root: {root}, weight: 3.0, test_fraction: 0.25, val_fraction: 0.25}}]"])
    import hydra

    dm = hydra.utils.instantiate(cfg.data, _recursive_=False)
    dm.setup()
    from glamr.data.mix import source_of

    for split in ("train", "val", "test"):
        assert set(source_of(dm.splits[split].names)) == {"proc", "clips"}, split
    a = dm.splits["train"]
    share = {s: float((a.weights * a.lengths)[source_of(a.names) == s].sum()) for s in ("proc", "clips")}
    assert share["clips"] / share["proc"] == pytest.approx(3.0, rel=1e-6)
    ds = dm.dataset("train")
    seqs, _, _ = ds._locate(list(range(2000)))
    drawn = source_of(a.names[seqs])
    assert 0.70 < float((drawn == "clips").mean()) < 0.80
    assert dm.test_source == "clips"  # data.test_source narrows the test split to one member
    assert set(source_of(dm.dataset("test").a.names)) == {"clips"}
    dm.test_source = None
    assert set(source_of(dm.dataset("test").a.names)) == {"proc", "clips"}
    # metrics per member: one test run each
    import lightning as L

    from conftest import TINY_INFILLER
    from glamr.data.mix import test_per_source
    from glamr.models.infiller import InfillerModule

    model = InfillerModule(body={"_target_": "glamr.body.SkeletonBodyModel"}, net=TINY_INFILLER, window=20,
                           num_samples=1)
    trainer = L.Trainer(accelerator="cpu", logger=False, enable_checkpointing=False, enable_progress_bar=False,
                        enable_model_summary=False, limit_test_batches=1)
    res = test_per_source(trainer, model, dm)
    assert list(res) == ["proc", "clips"] and dm.test_source is None
    assert all(np.isfinite(r["test/slerp_pa_mpjpe"]) for r in res.values())
    assert res["proc"]["test/slerp_pa_mpjpe"] != res["clips"]["test/slerp_pa_mpjpe"]
    with pytest.raises(UserError, match="data.sources.clips.weight"):
        from glamr.data.mix import mix_members

        mix_members({"sources": [{"name": "clips", "source": "bvh", "root": str(root), "weight": 0}]})
