"""Hostile scene inputs: non-finite values masked on load with counts, bad values one line, no NaN written."""
from __future__ import annotations

import pickle
import subprocess
import sys

import numpy as np
import pytest

from conftest import REPO
from glamr.eval.results import ResultFormatError, load_result, result_from_scene, save_result
from glamr.scenes.record import SceneFormatError, load_scene, save_scene
from glamr.utils.errors import UserError
from glamr.utils.io import save_npz_atomic


@pytest.fixture
def scene(cfg_factory):
    """A small two-person synthetic scene with GT (clean estimates: every visible value is finite)."""
    from glamr.scenes.datasets import load_dataset

    cfg = cfg_factory("evaluate", ["dataset.num_sequences=1", "dataset.seconds=[3.0,3.0]", "dataset.people=[2,2]",
                                   "estimator@dataset.estimator=clean", "results=x"])
    (sc,) = load_dataset(cfg.dataset, cfg.body)
    assert "input_checks" not in sc.meta
    return sc


def _write_raw(sc, path):
    """The scene's arrays written as they are (no validation): what a foreign producer may hand over."""
    save_npz_atomic(path, **sc.to_arrays())
    return path


def test_non_finite_estimates_are_masked_on_load_with_counts(scene, tmp_path, caplog):
    p0, p1 = scene.persons
    v0, v1 = np.flatnonzero(p0.vis), np.flatnonzero(p1.vis)
    n_vis0, n_vis1 = len(v0), len(v1)
    p0.est_betas[:] = np.nan  # a NaN body shape for one person
    p1.kp2d[v1[:3], 5] = [np.nan, np.nan, 1.0]  # NaN keypoints with confidence 1
    p1.kp2d[v1[3:13], 7, 0] = np.inf  # an infinite keypoint on 10 frames
    p0.est_trans[v0[:2]] = np.nan  # NaN translation
    p0.est_trans[v0[2:4]] = 0.0  # zero translation: the person at the camera
    p1.est_root_orient[v1[20]] = np.nan
    back = load_scene(_write_raw(scene, tmp_path / "bad.npz"))
    q0, q1 = back.persons
    assert np.array_equal(q0.est_betas, np.zeros_like(q0.est_betas))  # the mean shape
    assert q0.vis.sum() == n_vis0 - 4 and not q0.vis[v0[:4]].any()
    assert q1.vis.sum() == n_vis1 - 1 and not q1.vis[v1[20]]
    assert (q1.kp2d[v1[:3], 5] == 0).all() and (q1.kp2d[v1[3:13], 7] == 0).all()
    assert (q1.kp2d[v1[13:20], 7, 2] > 0).all()  # the good keypoints stay
    for p in back.persons:
        for k in ("est_body_pose", "est_root_orient", "est_trans", "est_betas", "kp2d", "bbox"):
            assert np.isfinite(getattr(p, k)).all(), k
    chk = back.meta["input_checks"]
    assert chk["masked_frames"] == 5 and chk["p0_masked_frames"] == 4 and chk["p1_masked_frames"] == 1
    assert chk["masked_keypoints"] == 13 and chk["betas_replaced"] == len(q0.est_betas)
    assert any("masked 5 visible frame(s)" in n and "13 non-finite keypoint(s)" in n for n in back.meta["notes"])
    assert "masked bad scene inputs" in caplog.text and "p0_masked_frames=4" in caplog.text
    # saving and loading again keeps the counts (nothing left to mask, nothing counted twice)
    again = load_scene(save_scene(back, tmp_path / "again.npz"))
    assert again.meta["input_checks"] == chk
    # and the metrics report says so under its title
    from glamr.eval.report import evaluate_results, write_report

    save_result(tmp_path / "res" / "gt" / f"{again.name}.npz", result_from_scene(again))
    md, _ = write_report(evaluate_results([again], tmp_path / "res", groups=["camera"]), tmp_path)
    assert f"> **Note:** {again.name}: input checks masked 5 visible frame(s)" in md.read_text()


def test_nan_shape_and_inf_keypoints_no_longer_corrupt_the_optimization(scene, tmp_path, tiny_ckpts, cfg_factory):
    from glamr.body import build_body_model
    from glamr.optim.pipeline import Networks, optimize_from_config
    from glamr.optimize import load_network

    p0, p1 = scene.persons
    p0.est_betas[:] = np.nan
    v1 = np.flatnonzero(p1.vis)
    p1.kp2d[v1[:10], 3, 1] = np.inf
    sc = load_scene(_write_raw(scene, tmp_path / "bad.npz"))
    cfg = cfg_factory("optimize", [f"infiller_ckpt={tiny_ckpts[0]}", f"traj_pred_ckpt={tiny_ckpts[1]}",
                                   "optim.stages.warmup.iters=0", "optim.stages.main.iters=10", "min_visible_frames=1"])
    inf, traj = load_network(cfg, "infiller_ckpt"), load_network(cfg, "traj_pred_ckpt")
    res, info = optimize_from_config(sc, Networks(build_body_model(cfg.body), inf, traj), cfg, "glamr", progress=False)
    assert not info["stopped"], info["stopped"]  # the optimization ran (not skipped by a non-finite loss)
    assert np.isfinite(res.T_w2c).all()
    for i, p in enumerate(sc.persons):
        assert np.isfinite(res.joints[i, p.frames]).all()
    save_result(tmp_path / "r.npz", res)
    load_result(tmp_path / "r.npz", sc)


def test_a_result_with_nan_is_never_written(scene, tmp_path):
    res = result_from_scene(scene)
    res.T_w2c = res.T_w2c.copy()  # (a view of the scene's GT cameras)
    res.T_w2c[3, 0, 0] = np.nan
    with pytest.raises(ResultFormatError, match=r"out/r\.npz: refused to write a result with non-finite T_w2c"):
        save_result(tmp_path / "out" / "r.npz", res)
    res = result_from_scene(scene)
    f = scene.persons[0].frames
    res.joints[0, f[4], 2, 1] = np.nan  # one joint of one track frame
    with pytest.raises(ResultFormatError, match="non-finite joints"):
        save_result(tmp_path / "out" / "r.npz", res)
    res = result_from_scene(scene)
    res.trans[1, scene.persons[1].frames[0]] = np.inf
    with pytest.raises(ResultFormatError, match="non-finite trans"):
        save_result(tmp_path / "out" / "r.npz", res)
    assert not (tmp_path / "out").exists()  # nothing half-written
    save_result(tmp_path / "r.npz", result_from_scene(scene))  # NaN outside the tracks is the format
    assert load_result(tmp_path / "r.npz", scene).num_persons == 2


@pytest.mark.parametrize("edit, match", [
    (dict(fps=np.array(0.0)), r"fps is 0.0, expected a positive frame rate"),
    (dict(fps=np.array(np.nan)), r"fps is nan"),
    (dict(K=np.diag([0.0, 0.0, 1.0])), r"K has focal length 0.0, expected > 0"),
    (dict(K=np.full((3, 3), np.nan)), r"K is not finite"),
    (dict(image_size=np.array([0, 720])), r"image_size is \[0, 720\]"),
    (dict(p0_bbox=np.array([{"x": 1}], dtype=object)), r"key p0_bbox is an object array \(needs pickle\)"),
    (dict(fps=np.array(["a", "b"])), r"fps is \['a', 'b'\], expected one number"),
    (dict(meta=np.array("{oops")), r"meta is not JSON"),
])
def test_bad_scene_values_name_the_file_and_key(scene, tmp_path, edit, match):
    arrays = {**scene.to_arrays(), **edit}
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    with pytest.raises(SceneFormatError, match=rf"bad.npz: {match}"):
        load_scene(path)


def test_non_finite_ground_truth_is_an_error(scene, tmp_path):
    scene.persons[1].gt_joints[2, 0, 0] = np.nan
    with pytest.raises(SceneFormatError, match=r"bad.npz: p1_gt_joints has 1 non-finite values"):
        load_scene(_write_raw(scene, tmp_path / "bad.npz"))


def test_bad_scene_file_through_evaluate_is_one_line_exit_2(scene, tmp_path):
    folder = tmp_path / "scenes"
    folder.mkdir()
    np.savez(folder / "s.npz", **{**scene.to_arrays(), "fps": np.array(0.0)})
    (tmp_path / "res" / "gt").mkdir(parents=True)
    save_result(tmp_path / "res" / "gt" / "s.npz", result_from_scene(scene))
    r = subprocess.run([sys.executable, "evaluate.py", f"dataset.scene_dir={folder}", f"results={tmp_path}/res",
                        f"hydra.run.dir={tmp_path}/h", f"paths.cache_dir={tmp_path}/c"],
                       cwd=REPO, capture_output=True, text=True, timeout=180)
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert "s.npz: fps is 0.0, expected a positive frame rate" in lines[0]


@pytest.mark.parametrize("override, match", [
    ("dataset.fov_deg=0", r"dataset.fov_deg=0.0: set the camera's horizontal field of view"),
    ("dataset.fps=0", r"dataset.fps=0.0: set a positive frame rate"),
    ("dataset.image_size=[0,720]", r"dataset.image_size=\[0, 720\]"),
    ("dataset.num_sequences=-1", r"dataset.num_sequences=-1: set how many scenes to generate"),
])
def test_bad_dataset_values_are_named(cfg_factory, override, match):
    from glamr.scenes.datasets import load_dataset

    cfg = cfg_factory("evaluate", ["dataset.num_sequences=1", override, "results=x"])
    with pytest.raises(UserError, match=match):
        load_dataset(cfg.dataset, cfg.body)


@pytest.mark.parametrize("payload, match", [
    (b"not a pickle at all", r"not a readable pickle"),
    (pickle.dumps([1, 2, 3], protocol=2), r"holds a list, expected a dict"),
    (pickle.dumps({"poses": [np.zeros((4, 72))]}, protocol=2), r"missing key trans"),
    (pickle.dumps({"poses": [np.zeros((4, 72))], "trans": [np.zeros((4, 3))], "betas": [np.zeros(10)],
                   "cam_poses": np.zeros((4, 3, 3)), "cam_intrinsics": np.eye(3), "campose_valid": [np.ones(4)],
                   "genders": ["m"]}, protocol=2), r"cam_poses has shape \(4, 3, 3\), expected \(F, 4, 4\)"),
    (pickle.dumps({"poses": [np.zeros((4, 72)), np.zeros((4, 72))], "trans": [np.zeros((4, 3))],
                   "betas": [np.zeros(10)] * 2, "cam_poses": np.tile(np.eye(4), (4, 1, 1)),
                   "cam_intrinsics": np.eye(3), "campose_valid": [np.ones(4)] * 2, "genders": ["m", "f"]},
                  protocol=2), r"trans has 1 people, poses has 2"),
    (pickle.dumps({"poses": [np.zeros((4, 69))], "trans": [np.zeros((4, 3))], "betas": [np.zeros(10)],
                   "cam_poses": np.tile(np.eye(4), (4, 1, 1)), "cam_intrinsics": np.eye(3),
                   "campose_valid": [np.ones(4)], "genders": ["m"]}, protocol=2),
     r"poses\[0\] has shape \(4, 69\), expected \(4, 72\)"),
])
def test_malformed_3dpw_pickles_are_one_line(cfg_factory, tmp_path, payload, match):
    from glamr.scenes.datasets import load_dataset

    folder = tmp_path / "3dpw" / "sequenceFiles" / "test"
    folder.mkdir(parents=True)
    (folder / "bad_00.pkl").write_bytes(payload)
    cfg = cfg_factory("evaluate", ["dataset=3dpw", f"dataset.root={tmp_path}/3dpw", "results=x"])
    with pytest.raises(UserError, match=rf"bad_00.pkl: (not a 3DPW sequence file: )?{match}") as e:
        load_dataset(cfg.dataset, cfg.body)
    assert "\n" not in str(e.value)
