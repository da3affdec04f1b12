"""Synthetic dynamic-camera scenes: structure, consistency of the record, caching, timing."""
from __future__ import annotations

import math
import time

import numpy as np
import torch

from glamr.body import SkeletonBodyModel
from glamr.data.record import MotionSequence
from glamr.geometry import aa_to_matrix, project
from glamr.scenes.camera import world_to_camera
from glamr.scenes.datasets import load_dataset, prepare_scenes
from glamr.scenes.synthetic import generate_scene, look_at


def walk_motion(num_frames: int, seed: int = 0, speed: float = 1.2, name: str = "walk") -> MotionSequence:
    """A hand-built stand-in motion: an upright body walking along a gently curving path (30 fps, z up)."""
    rng = np.random.default_rng(seed)
    t = np.arange(num_frames) / 30.0
    turn = rng.uniform(-0.2, 0.2)
    heading = turn * t  # heading angle phi: forward = (-sin phi, cos phi)
    step = np.cumsum(np.stack([-np.sin(heading), np.cos(heading)], -1) * speed / 30.0, axis=0)
    up = aa_to_matrix(torch.tensor([math.pi / 2, 0.0, 0.0], dtype=torch.float64))  # body y -> world z
    # body forward z -> world -y; turn so that it faces the walking direction
    Rz = [torch.tensor([[math.cos(a + math.pi), -math.sin(a + math.pi), 0], [math.sin(a + math.pi), math.cos(a + math.pi), 0],
                        [0, 0, 1.0]], dtype=torch.float64) for a in heading]
    R = torch.stack(Rz) @ up
    from glamr.geometry import matrix_to_aa

    root_orient = matrix_to_aa(R).numpy()
    pose = np.zeros((num_frames, 23, 3))
    swing = 0.5 * np.sin(2 * np.pi * 1.0 * t)
    pose[:, 0, 0], pose[:, 1, 0] = swing, -swing  # hips
    pose[:, 3, 0], pose[:, 4, 0] = np.clip(-swing, 0, None), np.clip(swing, 0, None)  # knees
    pose[:, 15, 2], pose[:, 16, 2] = -1.3, 1.3  # arms down (shoulders)
    body = SkeletonBodyModel()
    j0 = body.rest_joints(None)[0].numpy()
    pelvis = np.concatenate([step, np.full((num_frames, 1), 0.93)], -1)
    return MotionSequence(name=f"{name}{seed}", source="test", fps=30.0, root_orient=root_orient.astype(np.float32),
                          body_pose=pose.astype(np.float32), trans=(pelvis - j0).astype(np.float32),
                          betas=rng.normal(size=4).astype(np.float32) * 0.5)


def walk_fn(P, F, seed):
    return [walk_motion(F, seed + k) for k in range(P)]


def test_look_at_conventions():
    T = look_at(np.array([[0.0, -5.0, 1.5]]), np.array([[0.0, 0.0, 1.5]]))[0]
    # the target is straight ahead, world up is image up (negative y), world +x is image right
    assert np.allclose(T[:3, :3] @ np.array([0, 0, 1.5]) + T[:3, 3], [0, 0, 5])
    assert np.allclose(T[:3, :3] @ np.array([0, 0, 1.0]), [0, -1, 0])
    assert np.allclose(T[:3, :3] @ np.array([1.0, 0, 0]), [1, 0, 0])


def test_scene_record_is_consistent(cfg_factory):
    cfg = cfg_factory("evaluate", ["estimator@dataset.estimator=clean", "dataset.camera.jitter_prob=1.0",
                                   "results=unused"])
    body = SkeletonBodyModel()
    rng = np.random.default_rng(0)
    sc = generate_scene([walk_motion(300, 1), walk_motion(200, 2)], "s", cfg.dataset, body, rng, num_frames=300)
    assert sc.num_frames == 300 and len(sc.persons) == 2 and sc.gt_T_w2c.shape == (300, 4, 4)
    p1 = sc.persons[1]
    assert p1.num_frames <= 200 and p1.frames[-1] <= 299
    for p in sc.persons:
        # a track runs from the first to the last frame the person is seen (dataset.track_span=visible)
        assert p.vis[0] and p.vis[-1]
        v = p.vis
        assert v.any()
        # clean estimator: camera-frame estimate == GT mapped by the GT camera (world_to_camera semantics)
        Tc = torch.as_tensor(sc.gt_T_w2c[p.frames], dtype=torch.float64)
        j0 = body.rest_joints(torch.as_tensor(p.gt_betas))[0].double()
        ro, tr = world_to_camera(torch.as_tensor(p.gt_root_orient, dtype=torch.float64),
                                 torch.as_tensor(p.gt_trans, dtype=torch.float64), Tc, j0)
        np.testing.assert_allclose(p.est_trans[v], tr.numpy()[v], atol=1e-4)
        np.testing.assert_allclose(p.est_betas, p.gt_betas, atol=1e-6)
        # keypoints are the projected GT joints
        jc = p.gt_joints @ sc.gt_T_w2c[p.frames, :3, :3].transpose(0, 2, 1) + sc.gt_T_w2c[p.frames, None, :3, 3]
        uv = project(torch.as_tensor(jc), torch.as_tensor(sc.K, dtype=torch.float64)).numpy()
        ok = p.kp2d[..., 2] > 0
        assert ok[v].mean() > 0.9 and not ok[~v].any()
        np.testing.assert_allclose(p.kp2d[..., :2][ok], uv[ok], atol=1e-2)
        # people stand on the ground: feet near z = 0
        assert abs(float(p.gt_joints[:, [10, 11], 2].min())) < 0.15


def test_occlusion_window_hides_about_half(cfg_factory):
    cfg = cfg_factory("evaluate", ["dataset.window.enabled=true", "dataset.camera.modes=[pan]",
                                   "dataset.camera.follow=group", "dataset.camera.lag_seconds=[0.0,0.0]",
                                   "dataset.camera.distance=[6.0,6.0]", "results=unused"])
    sc = generate_scene([walk_motion(600, 3, speed=0.8)], "w", cfg.dataset, SkeletonBodyModel(),
                        np.random.default_rng(1))
    frac = sc.persons[0].vis.mean()
    assert 0.25 < frac < 0.75


def test_split_cached_and_fast(cfg_factory):
    cfg = cfg_factory("evaluate", ["dataset.num_sequences=4", "dataset.seconds=[10.0,15.0]", "results=unused"])
    t0 = time.perf_counter()
    folder = prepare_scenes(cfg.dataset, cfg.body, motion_fn=walk_fn)
    dt = time.perf_counter() - t0
    scenes = load_dataset(cfg.dataset, cfg.body, motion_fn=walk_fn)
    assert len(scenes) == 4 and all(300 <= s.num_frames <= 450 for s in scenes)
    assert all(1 <= len(s.persons) <= 3 for s in scenes)
    assert dt < 20, f"4 scenes took {dt:.1f} s"
    # cached: same folder, nothing regenerated; another seed gives another folder
    mtime = (folder / "index.json").stat().st_mtime
    assert prepare_scenes(cfg.dataset, cfg.body, motion_fn=walk_fn) == folder
    assert (folder / "index.json").stat().st_mtime == mtime
    cfg2 = cfg_factory("evaluate", ["dataset.num_sequences=1", "dataset.seconds=[10.0,15.0]", "results=unused"])
    assert prepare_scenes(cfg2.dataset, cfg2.body, motion_fn=walk_fn) != folder
    # some scenes have frames where a person is out of view, and the camera moves
    assert any((~p.vis).any() for s in scenes for p in s.persons)
    assert all(np.ptp(s.gt_T_w2c, axis=0).max() > 1e-3 for s in scenes)


def test_track_span(cfg_factory):
    """``track_span=visible`` trims each track to first..last sighting; ``scene`` keeps the whole motion."""
    motions = [walk_motion(300, 1), walk_motion(200, 2)]
    out = {}
    for span in ("visible", "scene"):
        cfg = cfg_factory("evaluate", [f"dataset.track_span={span}", "dataset.camera.modes=[pan]", "results=unused"])
        out[span] = generate_scene(motions, "s", cfg.dataset, SkeletonBodyModel(), np.random.default_rng(5),
                                   num_frames=300)
    for full, cut in zip(out["scene"].persons, out["visible"].persons):
        seen = np.flatnonzero(full.vis)
        assert full.num_frames in (300, 200)
        np.testing.assert_array_equal(cut.frames, full.frames[seen[0]:seen[-1] + 1])
        np.testing.assert_array_equal(cut.gt_joints, full.gt_joints[seen[0]:seen[-1] + 1])
        np.testing.assert_array_equal(cut.est_trans, full.est_trans[seen[0]:seen[-1] + 1])
        np.testing.assert_array_equal(cut.est_betas, full.est_betas)
    assert any(c.num_frames < f.num_frames for f, c in zip(out["scene"].persons, out["visible"].persons))
    bad = cfg_factory("evaluate", ["dataset.track_span=all", "results=unused"])
    import pytest

    from glamr.utils.errors import UserError

    with pytest.raises(UserError, match="dataset.track_span"):
        generate_scene(motions, "s", bad.dataset, SkeletonBodyModel(), np.random.default_rng(5), num_frames=300)
