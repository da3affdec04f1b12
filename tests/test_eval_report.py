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
    for k in ("MPJPE", "PA-MPJPE", "WA-MPJPE100", "W-MPJPE100", "RTE", "Rel. trans.", "Best-of-N PA-MPJPE (occ)"):
        assert abs(off[k]) < 0.05, (k, off[k])
    for k in ("Jitter", "Foot sliding"):  # a rigid offset does not change them
        assert off[k] == pytest.approx(perfect[k], rel=1e-3)
    head = rep["methods"]["head"]["summary"]
    for k in ("MPJPE", "MPJPE (vis)", "MPJPE (occ)", "G-MPJPE"):
        if head[k] is not None:
            assert head[k] == pytest.approx(100.0 / 24, abs=1e-2), k
    assert head["Cam ATE"] == pytest.approx(0.0, abs=1e-4)
    assert set(rep["methods"]["perfect"]["sequences"]) == {s.name for s in scenes}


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
