"""Synthetic motion: determinism, world conventions, variety, foot contact."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from glamr.body import SkeletonBodyModel
from glamr.data.record import sequence_joints
from glamr.data.synthetic import generate_motion


@pytest.fixture(scope="module")
def seqs():
    torch.set_num_threads(1)
    return generate_motion(10, 450, seed=3)


def test_deterministic_per_sequence_rng(seqs):
    again = generate_motion(2, 450, seed=3, start_index=4)
    for a, b in zip(seqs[4:6], again):
        np.testing.assert_array_equal(a.body_pose, b.body_pose)
        np.testing.assert_array_equal(a.trans, b.trans)
    other = generate_motion(1, 450, seed=4)[0]
    assert not np.allclose(other.body_pose, seqs[0].body_pose)
    lens = [s.num_frames for s in generate_motion(4, (40, 80), seed=0)]
    assert all(40 <= n <= 80 for n in lens) and len(set(lens)) > 1


def test_world_conventions_and_ground(seqs):
    body = SkeletonBodyModel()
    for s in seqs:
        assert s.fps == 30 and s.source == "synthetic" and s.body_pose.shape == (450, 23, 3)
        j = sequence_joints(body, s)
        assert np.isfinite(j).all()
        R = torch.as_tensor(s.root_orient).double()
        import roma

        up = roma.rotvec_to_rotmat(R)[:, :, 1]  # body y axis in the world
        assert (up[:, 2] > 0.85).all()  # standing upright in a z-up world
        low = j[:, [7, 8, 10, 11], 2].min(1)
        contact = s.meta["contact"].any(1)
        assert np.abs(low[contact] - np.median(low[contact])).max() < 0.03  # feet on the ground when in contact
        assert 0.0 < np.median(low[contact]) < 0.06  # the sole offset
        assert (j[:, 15, 2] > 1.2).mean() > 0.9


def test_standing_pose_convention():
    s = generate_motion(1, 60, seed=0)[0]
    import roma

    R = roma.rotvec_to_rotmat(torch.as_tensor(s.root_orient[0]).double())
    Rx = roma.rotvec_to_rotmat(torch.tensor([math.pi / 2, 0.0, 0.0], dtype=torch.float64))
    Z = R @ Rx.T  # ~ rot_z(phi) times small body sway
    assert abs(Z[2, 2]) > 0.97


def test_variety(seqs):
    kinds = {k for s in seqs for k, _, _ in s.meta["activities"]}
    assert kinds == {"idle", "walk", "run", "sidestep", "turn", "jump"}
    speeds = []
    body = SkeletonBodyModel()
    for s in seqs:
        v = np.linalg.norm(np.diff(s.trans[:, :2], axis=0), axis=-1) * 30
        speeds.append(v)
        assert np.ptp(s.root_orient, axis=0).max() > 0.2  # turns
    v = np.concatenate(speeds)
    assert v.min() < 0.1 and v.max() > 2.5  # standing still ... running
    assert len({tuple(np.round(s.betas, 3)) for s in seqs}) == len(seqs)  # body proportions vary
    heights = [sequence_joints(body, s)[:, 15, 2].max() for s in seqs]
    assert np.ptp(heights) > 0.05
    # gait: the knees really bend and the legs swing
    knee = np.linalg.norm(np.concatenate([s.body_pose[:, 3] for s in seqs]), axis=-1)
    assert np.percentile(knee, 95) > math.radians(50)


def test_foot_sliding_small(seqs):
    """Mean horizontal speed of the stance foot's toe (what a stance foot stands on, flat or rolling over it)
    < 0.05 m/s; of any ankle at sole height (which also catches swing feet skimming the ground just before
    touch-down) < 0.2 m/s."""
    body = SkeletonBodyModel()
    labelled, detected = [], []
    for s in seqs:
        j = sequence_joints(body, s)
        ankles = j[:, [7, 8]]
        v = np.linalg.norm(np.diff(ankles[..., :2], axis=0), axis=-1) * 30  # (T-1, 2)
        v_toe = np.linalg.norm(np.diff(j[:, [10, 11], :2], axis=0), axis=-1) * 30
        c = s.meta["contact"]
        labelled.append(v_toe[c[1:] & c[:-1]])
        h = ankles[..., 2]
        ground = np.percentile(h, 5)
        near = (h[1:] < ground + 0.005) & (h[:-1] < ground + 0.005)  # ankle at sole height in both frames
        detected.append(v[near])
    lab, det = np.concatenate(labelled).mean(), np.concatenate(detected).mean()
    print(f"foot sliding: labelled contact {lab:.3f} m/s, height-detected contact {det:.3f} m/s")
    assert lab < 0.05 and det < 0.2


def _world_joints_and_frames(body, s):
    """World joints ``(T, 24, 3)`` and joint frames ``(T, 24, 3, 3)`` of sequence ``s``."""
    with torch.no_grad():
        out = body(torch.as_tensor(s.body_pose), global_orient=torch.as_tensor(s.root_orient),
                   betas=torch.as_tensor(s.betas), transl=torch.as_tensor(s.trans))
    return out.joints.numpy(), out.global_rots.numpy()


def test_planted_feet_keep_their_yaw_through_turns(seqs):
    """Turns show in the body pose: a stance foot does not spin on the ground while the pelvis turns over it
    (so heading change is observable from the body pose alone, as the trajectory predictor needs). The foot's
    yaw is that of its ankle frame's lateral axis, the axis it pitches about as the heel rises."""
    body = SkeletonBodyModel()
    foot_rate, heading_rate = [], []
    for s in seqs:
        j, G = _world_joints_and_frames(body, s)
        c = s.meta["contact"]
        for ankle, k in ((7, 0), (8, 1)):
            v = G[:, ankle, :2, 0]
            yaw = np.unwrap(np.arctan2(v[:, 1], v[:, 0]))
            foot_rate.append(np.abs(np.diff(yaw))[c[1:, k] & c[:-1, k]] * 30)
        across = j[:, 1, :2] - j[:, 2, :2]  # pelvis left-right axis
        h = np.unwrap(np.arctan2(across[:, 1], across[:, 0]))
        heading_rate.append(np.abs(np.diff(h)) * 30)
    foot, head = np.degrees(np.concatenate(foot_rate).mean()), np.degrees(np.concatenate(heading_rate).mean())
    print(f"stance-foot yaw rate {foot:.1f} deg/s, pelvis yaw rate {head:.1f} deg/s")
    assert foot < 5.0 and head > 3 * foot


def test_walkers_stride_from_the_knee_and_the_foot_not_the_hip_alone():
    """Walking forwards at 0.9-1.6 m/s the thigh swings 26-40 degrees per metre of stride, about as captured
    walkers' do (the Bandai-Namco walks, measured the same way: 34, docs/RESULTS.md; without the roll-over
    over the toe this generator's walkers swing 43), and the stance heel rises before toe-off while the toe
    stays on the ground."""
    body = SkeletonBodyModel()
    per_metre, heel_rise = [], []
    for s in generate_motion(48, 300, seed=5):
        j, G = _world_joints_and_frames(body, s)
        fwd = G[:, 0, :2, 2]
        fwd /= np.linalg.norm(fwd, axis=1, keepdims=True)
        for kind, a, b in s.meta["activities"]:
            a, b = a + 20, b - 20
            if kind != "walk" or b - a < 60:
                continue
            step = np.diff(j[a:b, 0, :2], axis=0)
            speed = np.linalg.norm(step, axis=1).sum() * 30 / (b - a - 1)
            if not 0.9 <= speed < 1.6 or (step.sum(0) @ fwd[a:b].mean(0)) < 0:  # forwards only
                continue
            sep = ((j[a:b, 7, :2] - j[a:b, 8, :2]) * fwd[a:b]).sum(1)
            strides = np.sum(np.diff(np.sign(sep - sep.mean())) != 0) / 2
            thigh = []
            for hip, knee in ((1, 4), (2, 5)):
                bone = j[a:b, knee] - j[a:b, hip]
                ang = np.degrees(np.arctan2((bone[:, :2] * fwd[a:b]).sum(1), -bone[:, 2]))
                thigh.append(np.percentile(ang, 97) - np.percentile(ang, 3))
            per_metre.append(np.mean(thigh) / (speed * (b - a) / 30 / strides))
            for ankle, toe, k in ((7, 10, 0), (8, 11, 1)):
                c = s.meta["contact"][a:b, k]
                on = c & (j[a:b, toe, 2] < j[a:b, [10, 11], 2].min() + 0.01)  # toe on the ground
                heel_rise.append(np.ptp(j[a:b, ankle, 2][on]))
    print(f"thigh swing {np.median(per_metre):.1f} deg per metre of stride ({len(per_metre)} walks), "
          f"ankle rise over a standing toe {np.median(heel_rise) * 100:.1f} cm")
    assert len(per_metre) >= 5
    assert 26.0 < np.median(per_metre) < 40.0
    assert np.median(heel_rise) > 0.03


def test_regenerate_turning_adds_the_turn_to_the_plan():
    from glamr.data.synthetic import regenerate_turning
    from glamr.geometry import aa_to_matrix, heading_angle

    for frames in (150, (120, 160)):
        m = generate_motion(2, frames, seed=11)[1]
        same = regenerate_turning(m, np.zeros(m.num_frames))
        np.testing.assert_array_equal(same.body_pose, m.body_pose)
        np.testing.assert_array_equal(same.trans, m.trans)
    rate = 0.6  # rad/s, over 150 frames at 30 fps: 3 rad more
    turned = regenerate_turning(m, np.full(m.num_frames, rate))
    def h(s):
        return np.unwrap(heading_angle(aa_to_matrix(torch.as_tensor(s.root_orient, dtype=torch.float64))).numpy())
    extra = (h(turned) - h(turned)[0]) - (h(m) - h(m)[0])
    assert abs(extra[-1] - rate * (m.num_frames - 1) / 30.0) < 0.15
    assert np.abs(turned.body_pose - m.body_pose).max() > 0.01  # the body turns too (feet, spine, lean)
    np.testing.assert_array_equal(turned.betas, m.betas)
    prefix = regenerate_turning(m.slice(0, 90), np.zeros(90))  # a prefix is made again as a prefix
    np.testing.assert_array_equal(prefix.body_pose, m.body_pose[:90])
    assert "procedural" not in m.slice(5, 90).meta  # any other slice cannot be
    other = dataclasses.replace(m, meta={})
    assert regenerate_turning(other, np.zeros(m.num_frames)) is None
