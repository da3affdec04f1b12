"""The simulated estimator's leg swing lost in depth (``dataset.estimator.leg_swing_depth_damp``)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from glamr.body import JOINT_INDEX
from glamr.scenes.estimator import LEG_JOINTS, damp_depth_swing

LEGS = [JOINT_INDEX[j] - 1 for j in LEG_JOINTS]


def _walk(T=90):
    """A gait-like swing of every joint about a fixed posture (rad)."""
    t = np.arange(T) / 30.0
    pose = np.zeros((T, 23, 3))
    pose[:, :, 0] = 0.1 + 0.4 * np.sin(2 * np.pi * t)[:, None]
    return pose


def _facing(yaw_deg, T=90):
    """Camera-frame root orientation of an upright body (camera y down) turned by ``yaw_deg`` from facing the
    camera's +z (walking away from it)."""
    upright = Rotation.from_euler("x", 180, degrees=True)  # body y up -> camera -y
    return (Rotation.from_euler("y", yaw_deg, degrees=True) * upright).as_rotvec()[None].repeat(T, 0)


def _swing(pose):
    return pose[:, :, 0].std(0)


@pytest.mark.parametrize("yaw,expected", [(0.0, 0.5), (180.0, 0.5), (90.0, 1.0), (45.0, 0.75)])
def test_the_swing_shrinks_with_the_facing_angle_to_the_optical_axis(yaw, expected):
    pose = _walk()
    out = damp_depth_swing(pose, _facing(yaw), 0.5, window=30)
    mid = slice(30, -30)  # the running mean is exact away from the ends
    ratio = _swing(out[mid])[LEGS] / _swing(pose[mid])[LEGS]
    np.testing.assert_allclose(ratio, expected, atol=0.02)
    others = [i for i in range(23) if i not in LEGS]
    np.testing.assert_array_equal(out[:, others], pose[:, others])  # arms, spine and head untouched
    np.testing.assert_allclose(out[:, LEGS].mean(0), pose[:, LEGS].mean(0), atol=0.02)  # the posture kept


def test_off_returns_the_pose_and_the_split_keeps_its_cache_key(cfg_factory):
    from glamr.scenes.datasets import dataset_key

    pose = _walk()
    assert damp_depth_swing(pose, _facing(0.0), 0.0, window=30) is pose
    base = cfg_factory("evaluate", ["results=unused"])
    off = cfg_factory("evaluate", ["results=unused", "dataset.estimator.leg_swing_depth_damp=0.0"])
    on = cfg_factory("evaluate", ["results=unused", "dataset.estimator.leg_swing_depth_damp=0.4"])
    assert dataset_key(base.dataset) == dataset_key(off.dataset) != dataset_key(on.dataset)


def test_a_synthetic_scene_loses_leg_swing_in_depth(cfg_factory):
    """On a generated scene the key shrinks the estimated legs' swing and changes nothing else of the estimate."""
    from glamr.body import SkeletonBodyModel
    from glamr.scenes.synthetic import generate_scene
    from test_scenes_synthetic import walk_motion

    def scene(value):
        cfg = cfg_factory("evaluate", ["results=unused", "estimator@dataset.estimator=clean",
                                       f"dataset.estimator.leg_swing_depth_damp={value}"])
        return generate_scene([walk_motion(240, 1)], "s", cfg.dataset, SkeletonBodyModel(), np.random.default_rng(0),
                              num_frames=240)

    a, b = scene(0.0).persons[0], scene(0.6).persons[0]
    v = a.vis
    np.testing.assert_allclose(a.est_body_pose[v], a.gt_body_pose[v], atol=1e-5)  # clean: the truth
    ratio = _swing(b.est_body_pose[v])[LEGS].mean() / _swing(a.est_body_pose[v])[LEGS].mean()
    assert 0.4 - 1e-3 <= ratio < 0.999
    np.testing.assert_array_equal(b.est_trans, a.est_trans)  # nothing else of the estimate changes
    np.testing.assert_array_equal(b.kp2d, a.kp2d)


def test_undo_gives_the_lost_swing_back_and_skips_frames_without_a_pose():
    pose, R = _walk(), _facing(20.0)
    lost = damp_depth_swing(pose, R, 0.45, window=30)
    back = damp_depth_swing(lost, R, 0.45, window=30, undo=True)
    np.testing.assert_allclose(back[30:-30], pose[30:-30], atol=1e-6)  # the running mean is exact in the middle
    valid = np.ones(len(pose), bool)
    valid[40:50] = False
    gap = lost.copy()
    gap[~valid] = 0.0  # an estimate holds zeros where the person is not seen
    out = damp_depth_swing(gap, R, 0.45, window=30, undo=True, valid=valid)
    np.testing.assert_array_equal(out[~valid], 0.0)
    assert np.abs(out[valid][:, LEGS]).max() < 1.5 * np.abs(pose[:, LEGS]).max()  # zeros did not enter the mean
