"""evaluate.py end to end: a perfect result gives zeros, a known offset gives its value."""
from __future__ import annotations

import json

import numpy as np
import pytest

from glamr.eval.results import ResultFormatError, load_result, result_from_scene, save_result
from glamr.scenes.datasets import load_dataset, prepare_scenes
from test_scenes_synthetic import walk_fn  # the private stand-in motion


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    from conftest import compose

    tmp_path = tmp_path_factory.mktemp("eval")
    cfg = compose("evaluate", ["dataset.num_sequences=2", "dataset.seconds=[10.0,12.0]",
                               f"results={tmp_path}/results"], output_dir=tmp_path)
    scenes = load_dataset(cfg.dataset, cfg.body, motion_fn=walk_fn)
    for sc in scenes:
        perfect = result_from_scene(sc)
        save_result(tmp_path / "results" / "perfect" / f"{sc.name}.npz", perfect)
        up = result_from_scene(sc)
        up.joints[..., 2] += 0.05  # whole body 5 cm too high in the world
        up.trans[..., 2] += 0.05
        up.samples_joints = np.stack([up.joints, perfect.joints], axis=1)
        save_result(tmp_path / "results" / "offset" / f"{sc.name}.npz", up)
        head = result_from_scene(sc)
        head.joints[..., 15, 0] += 0.1  # one of 24 joints 10 cm off
        save_result(tmp_path / "results" / "head" / f"{sc.name}.npz", head)
    return cfg, scenes, tmp_path


def test_evaluate_perfect_and_offsets(setup):
    cfg, scenes, tmp_path = setup
    from glamr.evaluate import run

    value = run(cfg)
    rep = json.loads((tmp_path / "results" / "metrics.json").read_text())
    md = (tmp_path / "results" / "metrics.md").read_text()
    assert "| Metric | head | offset | perfect |" in md and scenes[0].name in md
    perfect = rep["methods"]["perfect"]["summary"]
    for k, v in perfect.items():
        if v is not None and k not in ("Jitter", "Foot sliding"):  # those two describe the motion itself
            assert abs(v) < 1e-2, (k, v)
    assert perfect["G-MPJPE"] == 0.0 or perfect["G-MPJPE"] < 1e-3
    assert value == pytest.approx(rep["methods"]["head"]["summary"]["G-MPJPE"])
    off = rep["methods"]["offset"]["summary"]
    # a height offset: the global protocol sees 50 mm, root-centred and aligned metrics see nothing
    assert off["G-MPJPE"] == pytest.approx(50.0, abs=0.05)
    for k in ("MPJPE", "PA-MPJPE", "WA-MPJPE100", "W-MPJPE100", "RTE", "Rel. trans.", "Best-of-N PA-MPJPE (occ)",
              "Accel (GLAMR)", "Accel (WHAM)"):
        assert abs(off[k]) < 0.05, (k, off[k])
    for k in ("Jitter", "Foot sliding"):  # a rigid offset does not change them
        assert off[k] == pytest.approx(perfect[k], rel=1e-3)
    head = rep["methods"]["head"]["summary"]
    for k in ("MPJPE", "MPJPE (vis)", "MPJPE (occ)", "G-MPJPE"):
        if head[k] is not None:
            assert head[k] == pytest.approx(100.0 / 24, abs=1e-2), k
    assert head["Cam ATE"] == pytest.approx(0.0, abs=1e-4)
    assert set(rep["methods"]["perfect"]["sequences"]) == {s.name for s in scenes}
    # every block is headed by its protocols; nothing was left out
    for line in ("## Acceleration (GLAMR's and WHAM's protocols)", "**Accel (GLAMR)** (mm/frame²) — GLAMR (ACCEL)",
                 "**Accel (WHAM)** (m/s²) — WHAM", "| Jitter (10 m/s³) |", "**RTE** (%) — WHAM / GVHMR (RTE)",
                 "- perfect: 0 sequences without a result file; 0 people left out by the method"):
        assert line in md, line
    assert rep["methods"]["perfect"]["left_out"] == [] and not any(rep["methods"]["perfect"]["skipped"].values())


def test_result_validation_and_missing_results(setup):
    cfg, scenes, tmp_path = setup
    cfg = cfg.copy()
    sc = scenes[0]
    r = result_from_scene(sc)
    r.trans = r.trans[:, :-1]
    with pytest.raises(ResultFormatError, match=r"trans has shape"):
        save_result(tmp_path / "bad.npz", r)
    good = tmp_path / "results" / "perfect" / f"{sc.name}.npz"
    arrays = dict(np.load(good))
    del arrays["T_w2c"]
    np.savez(tmp_path / "bad2.npz", **arrays)
    with pytest.raises(ResultFormatError, match=r"bad2\.npz: missing key T_w2c"):
        load_result(tmp_path / "bad2.npz", sc)
    from glamr.evaluate import run

    cfg.results = str(tmp_path / "nowhere")
    with pytest.raises(SystemExit) as e:
        run(cfg)
    assert e.value.code == 2
    assert prepare_scenes(cfg.dataset, cfg.body, motion_fn=walk_fn).is_dir()


def test_relative_translation_split_by_visibility(setup):
    """``Rel. trans. (vis)`` counts only frames where both people are visible, ``(occ)`` the others."""
    import copy
    import dataclasses

    from glamr.eval.report import _value, evaluate_sequence, metric_set

    _, scenes, _ = setup
    sc = copy.deepcopy(scenes[0])
    a = sc.persons[0]
    b = dataclasses.replace(a, gt_joints=a.gt_joints + np.array([3.0, 0.0, 0.0], np.float32),
                            gt_trans=a.gt_trans + np.array([3.0, 0.0, 0.0], np.float32), vis=a.vis.copy())
    sc.persons = [a, b]
    half = len(a.frames) // 2
    b.vis[:half] = False  # b unseen on the first half
    res = result_from_scene(sc)
    res.joints[1, b.frames[:half]] += np.array([1.0, 0.0, 0.0], np.float32)  # and 1 m off there
    m = metric_set(["relative"], None, 30.0, None)
    evaluate_sequence(sc, res, m, None)
    both = a.vis[half:].sum()
    assert _value(m["Rel. trans. (vis)"]) == pytest.approx(0.0, abs=1e-5)
    assert _value(m["Rel. trans."]) == pytest.approx(half / len(a.frames), abs=1e-3)
    assert _value(m["Rel. trans. (occ)"]) == pytest.approx(1.0, abs=1e-4)  # b's 1 m offset, only where unseen
    assert both > 0


# ------------------------------------------------------------------ hand-made scenes: holes, left-out people
def _person(frames, gt_joints):
    from glamr.scenes.record import PersonTrack

    T = len(frames)
    z = np.zeros
    return PersonTrack(frames=np.asarray(frames), bbox=z((T, 4)), vis=np.ones(T, bool), est_body_pose=z((T, 23, 3)),
                       est_root_orient=z((T, 3)), est_trans=z((T, 3)), est_betas=z(10), kp2d=z((T, 24, 3)),
                       gt_body_pose=z((T, 23, 3)), gt_root_orient=z((T, 3)), gt_trans=gt_joints[:, 0].copy(),
                       gt_betas=z(10), gt_joints=gt_joints.astype(np.float32))


def _scene(F, persons):
    from glamr.scenes.record import SceneRecord

    return SceneRecord(name="holes", fps=30.0, image_size=np.array([1280, 720]), K=np.eye(3), num_frames=F,
                       persons=persons, gt_T_w2c=np.tile(np.eye(4), (F, 1, 1))).validate()


def _body(T, seed=0):
    """A still body (the same joints on every frame) with the hips at +-0.1 m in x about the origin."""
    j = np.random.default_rng(seed).normal(size=(24, 3)) * 0.3
    j[1], j[2] = (0.1, 0.0, 0.0), (-0.1, 0.0, 0.0)
    return np.repeat(j[None], T, axis=0)


def _run(scene, joints, groups=("camera", "wham")):
    from glamr.eval.report import _value, evaluate_sequence, metric_set

    res = result_from_scene(scene)
    res.joints[:] = np.nan
    for i, j in enumerate(joints):
        if j is not None:
            res.joints[i, scene.persons[i].frames] = j
    m = metric_set(list(groups), None, 30.0, None)
    unscored = evaluate_sequence(scene, res, m, None)
    return {k: _value(v) for k, v in m.items()}, {k: int(v.skipped) for k, v in m.items()}, unscored


def test_a_track_with_a_hole_is_its_existing_frames_concatenated():
    frames = [0, 1, 2, 3, 4, 9, 10, 11, 12, 13]  # frames 5..8 missing: 10 existing frames
    gt = _body(10)
    sc = _scene(14, [_person(frames, gt)])
    # the whole body 0.1 m off in x after the hole
    shift = gt.copy()
    shift[5:, :, 0] += 0.1
    v, skipped, unscored = _run(sc, [shift])
    # W-MPJPE100: one chunk of the 10 frames, aligned on frames 0, 1 (exact): 0 x 5, 100 mm x 5 -> 50 mm
    # (restarting after the hole it would be 0)
    assert v["W-MPJPE100"] == pytest.approx(50.0, abs=1e-3)
    # jitter: a 0.1 m step at concatenated frame 5 gives third differences 0.1, 0.2, 0.1 m on every joint among
    # the 7 entries: 0.4 m x 30³ / 10 / 7 (10 m/s³)
    assert v["Jitter"] == pytest.approx(0.4 * 2700 / 7, rel=1e-5)
    # the GT does not move: its path length is 0, so RTE has no finite frame, and says so
    assert v["RTE"] is None and skipped["RTE"] == 10
    assert unscored == {"left_out": [], "no_gt": [], "no_gt_camera": []}
    # the head (joint 15) 24 mm off after the hole: second differences of 24 mm at concatenated entries 3 and 4
    # on one joint of 24 -> 1 mm/frame² at 2 of the 8 entries
    head = gt.copy()
    head[5:, 15, 0] += 0.024
    v, _, _ = _run(sc, [head])
    assert v["Accel (GLAMR)"] == pytest.approx(2 / 8, rel=1e-5)
    # WHAM (camera = world here): 0.9 m/s² at 2 of the 6 entries kept after dropping the first and the last
    assert v["Accel (WHAM)"] == pytest.approx(1.8 / 6, rel=1e-5)


def test_wa_mpjpe_chunks_run_across_a_hole():
    from glamr.eval import metrics as M

    frames = list(range(60)) + list(range(70, 160))  # 150 existing frames, a hole at 60..69
    gt = _body(150, seed=1)
    sc = _scene(160, [_person(frames, gt)])
    # 0.3 m off on the first 100 existing frames: the first chunk is exactly that set, so WA (and W) remove it
    pred = gt.copy()
    pred[:100, :, 0] += 0.3
    v, _, _ = _run(sc, [pred], groups=("wham",))
    assert v["WA-MPJPE100"] == pytest.approx(0.0, abs=1e-3) and v["W-MPJPE100"] == pytest.approx(0.0, abs=1e-3)
    # restarting the chunks after the hole (frames 60.. of the track) mixes offset and exact frames
    import torch

    p, g = torch.as_tensor(pred[60:], dtype=torch.float64), torch.as_tensor(gt[60:], dtype=torch.float64)
    assert float(M.wa_mpjpe(p, g).mean()) > 10.0


def test_people_left_out_are_counted_in_the_report(tmp_path):
    from glamr.eval.report import write_report

    gt = _body(10)
    sc = _scene(10, [_person(list(range(10)), gt), _person(list(range(10)), gt + 2.0)])
    v, _, unscored = _run(sc, [gt, None], groups=("camera",))
    assert unscored["left_out"] == ["holes/person 1"] and v["MPJPE"] == pytest.approx(0.0, abs=1e-6)
    rep = {"results": "r", "joints": "all", "metrics": ["MPJPE"], "units": {"MPJPE": "mm"}, "protocols": {},
           "methods": {"m": {"summary": {"MPJPE": 1.5}, "skipped": {"MPJPE": 3}, "sequences": {"holes": {"MPJPE": 1.5}},
                             "sequences_skipped": {"holes": {"MPJPE": 3}}, "missing": [], "no_gt": [],
                             "no_gt_camera": [], **unscored}}}
    md = write_report(rep, tmp_path)[0].read_text()
    assert "1 people left out by the method (holes/person 1)" in md and "| MPJPE (mm) | 1.5 (3 skipped) |" in md
