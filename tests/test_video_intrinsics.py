"""Focal length from the people's perspective (glamr.video.intrinsics): known-focal skeletons, tracks, config."""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from glamr.video.intrinsics import (LANDMARKS_USED, estimate_focal, estimate_focal_from_tracks, focal_for_video,
                                    ray_rotations, synthetic_views)

SIZE = (960, 540)


def _focal(fov):
    return 480.0 / math.tan(math.radians(fov) / 2)


@pytest.mark.parametrize("fov", [45.0, 75.0, 100.0])
def test_focal_of_projected_skeletons_is_recovered_under_pixel_noise(fov):
    shape, uv, w, anchor = synthetic_views(_focal(fov), 120, np.random.default_rng(int(fov)), noise_px=2.0)
    est = estimate_focal(shape, uv, w, SIZE, anchor_uv=anchor)
    assert est.focal == pytest.approx(_focal(fov), rel=0.04)
    assert est.fov_deg == pytest.approx(fov, abs=2.0)
    assert not est.at_bound and est.samples == 120
    # the curve has its minimum there and rises on both sides
    cost = np.array(est.curve["cost_px"])
    assert cost[0] > cost.min() * 1.05 and cost[-1] > cost.min() * 1.05


def test_the_assumed_focal_is_not_what_comes_back():
    """A 60-deg assumption must not leak in: skeletons of a 90-deg lens read as ~90 deg, not ~60."""
    shape, uv, w, anchor = synthetic_views(_focal(90.0), 120, np.random.default_rng(1), noise_px=1.0)
    est = estimate_focal(shape, uv, w, SIZE, anchor_uv=anchor)
    assert abs(est.fov_deg - 90.0) < 2.0 < abs(est.fov_deg - 60.0)


def test_ray_rotation_takes_the_optical_axis_onto_the_ray():
    c = np.array([480.0, 270.0])
    uv = np.array([[900.0, 20.0], [480.0, 270.0]])
    R = ray_rotations(uv, 700.0, c)
    d = R @ np.array([0.0, 0, 1])
    ray = np.concatenate([(uv - c) / 700.0, np.ones((2, 1))], -1)
    np.testing.assert_allclose(d, ray / np.linalg.norm(ray, axis=-1, keepdims=True), atol=1e-12)
    np.testing.assert_allclose(R[1], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), (2, 3, 3)), atol=1e-12)


def _tracks(fov, n=90, seed=0):
    """Stage-1 tracks (MediaPipe layout: 33 landmarks) holding skeleton joints of a lens of ``fov``: the used
    landmark slots take skeleton joints, the hips (23, 24) both the pelvis, whose ray the crop looked along."""
    shape, uv, w, anchor = synthetic_views(_focal(fov), n, np.random.default_rng(seed), noise_px=1.0)
    joints = [0, 16, 17, 18, 19, 20, 21, 0, 0, 4, 5, 7, 8, 10, 11, 12, 15]  # one skeleton joint per used slot
    lm2d = np.zeros((n, 33, 3))
    lmw = np.zeros((n, 33, 3))
    lm2d[:, list(LANDMARKS_USED), :2] = uv[:, joints]
    lm2d[:, list(LANDMARKS_USED), 2] = 0.9 * w[:, joints]
    lmw[:, list(LANDMARKS_USED)] = shape[:, joints]
    lm2d[:, [23, 24], :2] = anchor[:, None]
    vis = np.ones(n, bool)
    vis[:5] = False  # not seen: left out
    lm2d[:5] = np.nan
    return [SimpleNamespace(frames=np.arange(n), vis=vis, lm2d=lm2d, lmw=lmw)]


def test_estimate_from_tracks_uses_the_visible_frames():
    est = estimate_focal_from_tracks(_tracks(80.0), SIZE)
    assert est.samples == 85
    assert est.fov_deg == pytest.approx(80.0, abs=3.0)
    with pytest.raises(ValueError, match="no visible person-frames"):
        estimate_focal_from_tracks([SimpleNamespace(vis=np.zeros(3, bool), lm2d=np.zeros((3, 33, 3)),
                                                    lmw=np.zeros((3, 33, 3)))], SIZE)


def test_focal_estimate_config_key_sets_the_intrinsics(capsys):
    """``focal_estimate`` composed through conf/video.yaml: false (default) reports only; true replaces the
    fov's focal; a focal of the user's wins over it."""
    from glamr.geometry import intrinsics_from_image_size
    from glamr.video.demo import compose_video_config

    tracks = _tracks(90.0, seed=3)
    for overrides, want_used in (([], False), (["focal_estimate=true"], True),
                                 (["focal_estimate=true", "focal=700"], False)):
        cfg = compose_video_config(overrides)
        K = intrinsics_from_image_size(*SIZE, float(cfg.fov_deg), cfg.focal).numpy().astype(np.float64)
        rep, K2 = focal_for_video(tracks, SIZE, K, bool(cfg.focal_estimate), cfg.focal)
        out = capsys.readouterr().out
        assert rep["used"] is want_used and "focal length from the people's perspective" in out
        assert rep["fov_deg"] == pytest.approx(90.0, abs=3.0)
        if want_used:
            assert K2[0, 0] == K2[1, 1] == pytest.approx(rep["focal_px"], abs=0.1)
            assert K2[0, 0] < 0.7 * K[0, 0]  # a 90-deg lens: a shorter focal than 60 deg's 831 px
            assert "used instead of fov 60.0 deg" in out
        else:
            np.testing.assert_array_equal(K2, K)
            assert K[0, 0] == pytest.approx(700.0 if cfg.focal else _focal(60.0))
