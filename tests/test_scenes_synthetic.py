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
        # people walking freely from a camera further off: someone is out of view at the start or the end
        cfg = cfg_factory("evaluate", [f"dataset.track_span={span}", "dataset.camera.modes=[pan]", "results=unused",
                                       "dataset.camera.person_range=null", "dataset.camera.distance=[4.0,8.0]"])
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


# ---------------------------------------------------------------- people kept in range, visibility, summary
def _ground_distance(sc):
    """Camera-pelvis ground distance (m) of every person on all their frames (track_span=scene)."""
    R, t = sc.gt_T_w2c[:, :3, :3], sc.gt_T_w2c[:, :3, 3]
    centre = -np.einsum("fji,fj->fi", R, t)
    return [np.linalg.norm(p.gt_joints[:, 0, :2] - centre[p.frames, :2], axis=-1) for p in sc.persons]


def _steering_turn_deg(steered, free):
    """Per-frame change (degrees) of the yaw that steering added to root orientations ``free`` (axis-angle)."""
    R = aa_to_matrix(torch.as_tensor(np.asarray(steered), dtype=torch.float64))
    extra = (R @ aa_to_matrix(torch.as_tensor(np.asarray(free), dtype=torch.float64)).transpose(-1, -2)).numpy()
    return np.degrees(np.abs(np.diff(np.unwrap(np.arctan2(extra[:, 1, 0], extra[:, 0, 0])))))


def _walkers(cfg_factory, overrides, seed=3, frames=900):
    cfg = cfg_factory("evaluate", ["dataset.track_span=scene", "dataset.camera.jitter_prob=0.0", "results=unused",
                                   *overrides])
    motions = [walk_motion(frames, seed, speed=1.3), walk_motion(frames, seed + 1, speed=1.3)]
    return generate_scene(motions, "r", cfg.dataset, SkeletonBodyModel(), np.random.default_rng(seed),
                          num_frames=frames)


def test_person_range_keeps_walkers_near_the_camera(cfg_factory):
    """30 s of two people walking straight on: steered, they stay in [min, max] of the camera on nearly all
    frames; with dataset.camera.person_range=null they walk 15 m+ away; steer_deg_per_s=0 steers nobody."""
    pan = ["dataset.camera.modes=[pan]", "dataset.camera.distance=[4.0,4.0]"]
    kept = _walkers(cfg_factory, [*pan, "dataset.camera.person_range=[3.0,7.0]"])
    free = _walkers(cfg_factory, [*pan, "dataset.camera.person_range=null"])
    still = _walkers(cfg_factory, [*pan, "dataset.camera.person_range=[3.0,7.0]", "dataset.camera.steer_deg_per_s=0"])
    d_kept = np.concatenate(_ground_distance(kept))
    assert np.percentile(d_kept, 95) < 7.5 and d_kept.max() < 9.0
    assert ((d_kept > 2.0) & (d_kept < 8.0)).mean() > 0.95
    assert np.concatenate(_ground_distance(free)).max() > 15.0
    for a, b in zip(free.persons, still.persons):
        np.testing.assert_array_equal(a.gt_trans, b.gt_trans)
    assert max(kept.meta["steered_deg"]) > 90 and free.meta["steered_deg"] == [0.0, 0.0]
    # no teleporting: per-frame steps no longer than the unsteered motion's, heading turns at most the steer rate
    for k, f in zip(kept.persons, free.persons):
        step_k = np.linalg.norm(np.diff(k.gt_joints[:, 0, :2], axis=0), axis=-1)
        step_f = np.linalg.norm(np.diff(f.gt_joints[:, 0, :2], axis=0), axis=-1)
        assert step_k.max() <= step_f.max() + 1e-4
        assert _steering_turn_deg(k.gt_root_orient, f.gt_root_orient).max() <= 45.0 / 30.0 + 1e-3
        np.testing.assert_array_equal(k.gt_body_pose, f.gt_body_pose)


def test_group_radius_keeps_people_together(cfg_factory):
    """With a wide camera range only cohesion steers: group_radius=2 keeps the pair close, null lets it part."""
    wide = ["dataset.camera.modes=[pan]", "dataset.camera.person_range=[0.0,200.0]"]
    apart = _walkers(cfg_factory, [*wide, "dataset.camera.group_radius=null"], seed=7)
    close = _walkers(cfg_factory, [*wide, "dataset.camera.group_radius=2.0"], seed=7)
    def pair(sc):
        return np.linalg.norm(sc.persons[0].gt_joints[:, 0, :2] - sc.persons[1].gt_joints[:, 0, :2], axis=-1)

    assert pair(apart).max() > 10.0
    assert np.percentile(pair(close), 95) < 4.0


def test_a_walker_heading_at_a_standing_person_passes_at_the_clearance():
    """Walking straight at someone standing 4 m ahead (0.2 m to the side): with a clearance of 1 m the walker
    bends round them, pelvis never nearer than ~1 m, turning no faster than the steer rate; without one they
    walk through."""
    from types import SimpleNamespace

    from glamr.scenes.camera_path import simulate

    F = 150
    body = SkeletonBodyModel()
    j0 = body.rest_joints(None)[0].numpy().astype(np.float64)
    stand = walk_motion(F, 1, speed=0.0)
    walk = walk_motion(F, 2, speed=1.2)
    walk.root_orient[:] = walk.root_orient[0]
    walk.trans[:, 0] = 0.2 - j0[0]
    walk.trans[:, 1] = -4.0 + 1.2 * np.arange(F) / 30.0 - j0[1]  # straight along +y through (0.2, 0)
    stand.trans[:, :2] = -j0[:2]
    cam = SimpleNamespace(person_range=[0.0, 100.0], steer_deg_per_s=45.0, group_radius=None)
    plan = {"mode": "static", "who": np.full(F, -1), "lag": 0.0, "dist": 6.0, "height": 1.5, "theta": 0.0, "w": 0.0}

    def pelvis_gap(clearance):
        out, _, _ = simulate([stand, walk], [0, 0], [j0, j0], F, plan, cam, 30.0, clearance=clearance)
        a, b = (np.asarray(m.trans, np.float64)[:, :2] + j0[:2] for m in out)
        return np.linalg.norm(a - b, axis=-1).min(), out

    through, _ = pelvis_gap(0.0)
    around, out = pelvis_gap(1.0)
    assert through < 0.3 and around > 0.9, (through, around)
    np.testing.assert_array_equal(out[0].trans, stand.trans)  # the standing person is not moved
    assert 0.0 < out[1].meta["steered_deg"] < 90.0
    assert _steering_turn_deg(out[1].root_orient, walk.root_orient).max() <= 45.0 / 30.0 + 1e-3


def test_person_range_must_be_an_interval(cfg_factory):
    import pytest

    from glamr.utils.errors import UserError

    with pytest.raises(UserError, match=r"dataset.camera.person_range"):
        _walkers(cfg_factory, ["dataset.camera.person_range=[6.0,2.0]"], frames=60)


def test_visible_in_image_by_construction():
    from glamr.scenes.visibility import visible_in_image

    size = (1280, 720)
    boxes = np.array([[600, 200, 700, 500],    # 300 px tall, well inside
                      [600, 300, 640, 380],    # 80 px tall: too small
                      [1230, 200, 1280, 500],  # touches the right border: 16 of its 50 px in the margin
                      [4, 200, 104, 500]])     # left edge 4 px from the border, 12 px of 100 in the margin
    np.testing.assert_array_equal(visible_in_image(boxes, size, 0.8, 16.0, 100.0), [True, False, False, True])
    np.testing.assert_array_equal(visible_in_image(boxes, size, 0.95, 16.0, 100.0), [True, False, False, False])
    np.testing.assert_array_equal(visible_in_image(boxes, size, 0.8, 0.0, 0.0), [True, True, True, True])


def test_min_height_and_border_margin_reach_visibility(cfg_factory):
    """dataset.min_height_px and dataset.border_margin_px, composed: each hides frames the defaults show."""
    base = ["dataset.camera.modes=[pan]", "dataset.camera.distance=[6.0,6.0]", "dataset.min_visible_fraction=0.0"]
    def vis(extra):
        return np.concatenate([p.vis for p in _walkers(cfg_factory, [*base, *extra], frames=300).persons])

    v0 = vis([])
    assert v0.mean() > 0.5
    tall = vis(["dataset.min_height_px=400"])  # 6 m away a person is about 320 px tall
    assert tall.mean() < 0.5 * v0.mean() and not (tall & ~v0).any()
    margin = vis(["dataset.border_margin_px=300"])
    assert margin.mean() < v0.mean() and not (margin & ~v0).any()


def test_summary_reports_the_distributions(cfg_factory, capsys):
    """index.json keeps the split's summary; python -m glamr.scenes.summary prints it for a folder."""
    import json

    from glamr.scenes.summary import format_summary, main, split_summary

    cfg = cfg_factory("evaluate", ["dataset.num_sequences=2", "dataset.seconds=[8.0,8.0]", "dataset.people=[2,2]",
                                   "results=unused"])
    folder = prepare_scenes(cfg.dataset, cfg.body, motion_fn=walk_fn)
    scenes = load_dataset(cfg.dataset, cfg.body, motion_fn=walk_fn)
    saved = json.loads((folder / "index.json").read_text())["summary"]
    s = split_summary(scenes)
    assert saved["camera_person_m"]["p50"] == s["camera_person_m"]["p50"] and s["scenes"] == 2 and s["people"] == 4
    vis = np.concatenate([p.vis for sc in scenes for p in sc.persons])
    assert s["camera_person_m"]["n"] == s["height_px"]["n"] == int(vis.sum())
    assert 2.0 < s["camera_person_m"]["p5"] <= s["camera_person_m"]["p50"] <= s["camera_person_m"]["p95"] < 12.0
    assert s["height_px"]["min"] >= 100.0 and 0 < s["pair_m"]["n"] <= s["camera_person_m"]["n"] / 2
    assert 0.1 <= s["visible_fraction"]["min"] <= s["visible_fraction"]["max"] <= 1.0
    text = format_summary(s)
    for label in ("camera-person distance m", "pair distance m", "person height px", "visible fraction", "p95",
                  "beyond 10 m"):
        assert label in text
    assert main([str(folder)]) == 0
    assert capsys.readouterr().out.strip() == text
    assert main([str(folder / "nothing")]) == 2
    assert "no scene .npz files" in capsys.readouterr().err


def test_steered_procedural_people_turn_their_bodies(cfg_factory, monkeypatch):
    """Steering a procedural walker makes its motion again with the turn in its own plan: the body turns with
    the path (what the trajectory predictor reads), the path and heading stay those of the steered path."""
    import glamr.scenes.synthetic as synth
    from glamr.data.synthetic import generate_motion
    from glamr.geometry import heading_angle

    cfg = cfg_factory("evaluate", ["dataset.track_span=scene", "dataset.camera.jitter_prob=0.0", "results=unused",
                                   "dataset.camera.modes=[pan]", "dataset.camera.person_range=[2.0,5.0]"])
    motions = generate_motion(2, 450, seed=4)
    body = SkeletonBodyModel()
    turned = generate_scene(motions, "t", cfg.dataset, body, np.random.default_rng(3), num_frames=450)
    monkeypatch.setattr(synth, "_turn_bodies", lambda steered, placed, motions, body, j0s: steered)
    rigid = generate_scene(motions, "t", cfg.dataset, body, np.random.default_rng(3), num_frames=450)
    assert max(turned.meta["steered_deg"]) > 30

    def heading(p):
        return heading_angle(aa_to_matrix(torch.as_tensor(p.gt_root_orient, dtype=torch.float64))).numpy()

    for a, b, deg in zip(turned.persons, rigid.persons, turned.meta["steered_deg"]):
        if deg == 0.0:
            np.testing.assert_array_equal(a.gt_body_pose, b.gt_body_pose)
            continue
        assert np.abs(a.gt_body_pose - b.gt_body_pose).max() > 0.05  # rigid steering kept the pose
        assert np.abs(a.gt_trans[:, :2] - b.gt_trans[:, :2]).max() < 1.0
        dh = np.angle(np.exp(1j * (heading(a) - heading(b))))
        assert np.degrees(np.median(np.abs(dh))) < 10.0
