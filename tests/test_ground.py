"""Ground alignment (glamr.geometry.ground): a synthetic walk with a known floor, sunk and noisy."""
from __future__ import annotations

import numpy as np
import pytest

from glamr.eval.results import ResultRecord
from glamr.geometry import align_ground
from glamr.geometry.ground import FOOT_JOINTS, foot_height_stats, foot_heights
from glamr.scenes.synthetic import look_at
from glamr.video.export import project_result

FPS = 30.0
TOE = 0.03  # toe joints' height above the sole


def _walk(F: int = 150, speed: float = 1.2, x0: float = 0.0, y0: float = 0.0) -> np.ndarray:
    """``(F, 24, 3)`` world joints of a walk along +x on the floor ``z = 0``: the stance foot planted (toe at
    ``TOE``, ankle 5 cm above it), the swing foot moving forward at twice the speed, lifted by up to 12 cm."""
    t = np.arange(F) / FPS
    step = 0.7  # m per step; one step = one stance phase of a foot
    period = step / speed
    J = np.zeros((F, 24, 3))
    pel = np.stack([x0 + speed * t, np.full(F, y0), np.full(F, 0.95)], -1)
    rng = np.random.default_rng(0)
    offsets = rng.normal(0, 0.25, (24, 3))
    offsets[:, 2] = np.abs(offsets[:, 2]) + 0.3  # upper body above the pelvis
    J[:] = pel[:, None] + offsets
    for side, (ankle, toe), dy in ((0, (7, 10), 0.1), (1, (8, 11), -0.1)):
        u = t / period + side  # the feet half a gait cycle apart
        phase = u % 2.0  # [0, 1): stance, [1, 2): swing
        plant = x0 + speed * period * (2 * np.floor(u / 2.0) + 0.5 - side)  # under the pelvis at mid-stance
        stance = phase < 1.0
        s = np.clip(phase - 1.0, 0, 1)
        x = np.where(stance, plant, plant + 2 * speed * period * s)
        lift = np.where(stance, 0.0, 0.12 * np.sin(np.pi * s))
        J[:, toe] = np.stack([x + 0.12, np.full(F, y0 + dy), TOE + lift], -1)
        J[:, ankle] = np.stack([x, np.full(F, y0 + dy), TOE + 0.05 + lift], -1)
    return J


def _result(joints: np.ndarray) -> ResultRecord:
    P, F = joints.shape[:2]
    pel = joints[:, :, 0]
    target = np.nanmean(pel, 0)
    cam = target + np.array([-1.0, -5.0, 0.6])  # a camera following beside, 1.5 m up
    T = look_at(cam, target)
    trans = pel - np.array([0, 0, 0.2])
    return ResultRecord(T_w2c=T.astype(np.float32), joints=joints.astype(np.float32),
                        root_orient=np.zeros((P, F, 3), np.float32), trans=trans.astype(np.float32))


def _sunk(J: np.ndarray, depth: float, noise: float, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    out = J.copy()
    out[..., 2] -= depth
    out[..., 2] += rng.normal(0, noise, out.shape[:-2])[..., None]  # whole-body height jitter per frame
    return out


def test_walk_has_a_known_floor():
    J = _walk()[None]
    h = foot_heights(J, clearance=TOE)
    assert np.abs(h).max() < 1e-9  # one foot planted on every frame, its toe at TOE


def test_sunk_walk_is_lifted_onto_the_floor_and_reprojection_is_unchanged():
    K = np.array([[800.0, 0, 480], [0, 800, 270], [0, 0, 1]])
    r = _result(_sunk(_walk()[None], depth=0.12, noise=0.01))
    uv0, z0 = project_result(r, K)
    before = foot_height_stats(r.joints, clearance=TOE)[0]
    assert before["median_m"] == pytest.approx(-0.12, abs=0.02)
    assert before["frames_below_ground"] > 0.9 * before["frames"]
    ga = align_ground(r, fps=FPS, clearance=TOE)
    after = ga.stats["people"][0]["after"]
    assert abs(after["contact_median_m"]) < 0.01
    assert abs(after["median_m"]) < 0.01
    assert after["contact_frames"] > 50  # the planted feet were found
    assert ga.floor == pytest.approx(-0.12, abs=0.01)
    uv1, z1 = project_result(r, K)
    np.testing.assert_allclose(uv1, uv0, atol=1e-2)  # pixels
    np.testing.assert_allclose(z1, z0, atol=1e-4)
    # people and cameras moved together: the pelvis and trans moved up by the same amount
    assert float(np.median(r.joints[0, :, 0, 2] - r.trans[0, :, 2])) == pytest.approx(0.2, abs=1e-5)


def test_shared_floor_of_two_people_and_per_person_residuals():
    J = np.stack([_walk(), _walk(y0=2.0)])
    J[1, ..., 2] += 0.04  # the second person floats 4 cm above the first
    J = _sunk(J, depth=0.3, noise=0.005)
    J[1, :40] = np.nan  # not yet in the scene
    r = _result(J)
    ga = align_ground(r, fps=FPS, clearance=TOE)
    assert ga.floor == pytest.approx(-0.3, abs=0.03)
    assert ga.contact_height[1] - ga.contact_height[0] == pytest.approx(0.04, abs=0.01)
    people = ga.stats["people"]
    assert people[1]["before"]["frames"] == 110
    assert -0.01 < people[0]["after"]["contact_median_m"] < 0.05
    assert -0.01 < people[1]["after"]["contact_median_m"] < 0.05
    assert np.isnan(r.joints[1, :40]).all()


def test_drift_correction_follows_a_slow_camera_height_drift():
    K = np.array([[800.0, 0, 480], [0, 800, 270], [0, 0, 1]])
    J = _walk(F=240)[None].copy()
    drift = np.linspace(-0.2, 0.1, 240)
    J[..., 2] += drift[None, :, None]
    r = _result(J)
    # the camera drifts with the world: a camera-height drift
    T = r.T_w2c.astype(np.float64)
    T[:, :3, 3] -= np.einsum("fij,fj->fi", T[:, :3, :3], np.stack([0 * drift, 0 * drift, drift], -1))
    r.T_w2c = T.astype(np.float32)
    uv0, _ = project_result(r, K)
    constant = _result(J.copy())
    constant.T_w2c = r.T_w2c.copy()
    align_ground(constant, fps=FPS, clearance=TOE)
    ga = align_ground(r, fps=FPS, clearance=TOE, drift_window_s=1.0)
    h = foot_heights(r.joints, TOE)[0]
    h_const = foot_heights(constant.joints, TOE)[0]
    assert np.abs(h[30:-30]).max() < 0.02  # the drift is gone ...
    assert np.abs(h_const).max() > 0.1  # ... which one constant shift cannot do
    np.testing.assert_allclose(-ga.shift, drift, atol=0.02)
    uv1, _ = project_result(r, K)
    np.testing.assert_allclose(uv1, uv0, atol=1e-2)


def test_foot_joints_are_the_ankles_and_toes():
    from glamr.body import SMPL_JOINT_NAMES

    assert [SMPL_JOINT_NAMES[j] for j in FOOT_JOINTS] == ["left_ankle", "right_ankle", "left_foot", "right_foot"]


def test_video_demo_writes_the_foot_heights_in_summary_json(tmp_path, cfg_factory, tiny_ckpts):
    """The video demo on a scene record (stages 1-2 skipped): the world result it saves stands on z = 0 and
    summary.json carries the foot-height statistics before and after."""
    import json

    from test_scenes_synthetic import walk_motion

    from glamr.body import SkeletonBodyModel
    from glamr.eval.results import load_result
    from glamr.scenes.record import save_scene
    from glamr.scenes.synthetic import generate_scene
    from glamr.video.demo import run_video
    from glamr.video.frames import VideoWriter

    cfg = cfg_factory("evaluate", ["estimator@dataset.estimator=clean", "results=unused"])
    F = 60
    scene = generate_scene([walk_motion(F, 1)], "walk", cfg.dataset, SkeletonBodyModel(), np.random.default_rng(0))
    w, h = (int(v) for v in scene.image_size)
    video = tmp_path / "walk.mp4"
    with VideoWriter(video, scene.fps) as wr:
        for _ in range(F):
            wr.write(np.zeros((h, w, 3), np.uint8))
    save_scene(scene, tmp_path / "walk.npz")
    out = tmp_path / "out"
    summary = run_video(video, [f"infiller_ckpt={tiny_ckpts[0]}", f"traj_pred_ckpt={tiny_ckpts[1]}",
                                "train_missing=false", "optim=fast", f"out_dir={out}", "progress=false",
                                f"scene={tmp_path / 'walk.npz'}", "camera_motion.enabled=false", "export.bvh=false",
                                "export.overlay=false", "export.world_view=false", "export.viser=false"])
    s = json.loads((out / "summary.json").read_text())
    g = s["ground"]
    assert g == summary["ground"] and g["clearance_m"] == pytest.approx(0.03)
    p = g["people"][0]
    for key in ("frames_below_ground", "frames_joint_below_z0", "median_m", "min_m", "p5_m", "contact_median_m"):
        assert key in p["before"] and key in p["after"]
    assert p["after"]["frames"] == int(scene.persons[0].vis.sum())
    assert p["before"]["median_m"] - p["after"]["median_m"] == pytest.approx(g["floor_before_m"], abs=1e-3)
    res = load_result(out / "result.npz", scene)
    vis = np.asarray(scene.persons[0].frames)[scene.persons[0].vis]
    low = foot_heights(res.joints[:1, vis], clearance=0.03)[0]
    assert float(np.median(low)) == pytest.approx(p["after"]["median_m"], abs=1e-3)
    assert p["after"]["contact_frames"] >= 5 and abs(p["after"]["contact_median_m"]) < 1e-3
