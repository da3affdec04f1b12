"""benchmarks/w_by_visibility.py: frame classes, the chunk relative-motion error and the chunk heading error on a
hand-made scene."""
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from w_by_visibility import chunk_heading_errors, chunk_relative_errors, frame_classes, unseen_turn_errors  # noqa: E402


def _scene():
    F = 240
    t = np.arange(F, dtype=float)
    def person(frames, vis, path):
        j = np.zeros((len(frames), 24, 3))
        j[:, :, :2] = path[frames][:, None]
        return SimpleNamespace(frames=np.asarray(frames), vis=np.asarray(vis, bool), gt_joints=j)
    a = np.stack([0.04 * t, np.zeros(F)], -1)  # walks along x
    b = np.stack([np.zeros(F), 2.0 + 0.03 * t], -1)  # walks along y
    frames_b = np.arange(40, F)
    vis_a = np.ones(F, bool)
    vis_a[100:120] = False
    return SimpleNamespace(num_frames=F, persons=[person(np.arange(F), vis_a, a), person(frames_b, np.ones(len(frames_b)), b)])


def _joints(scene):
    J = np.full((2, scene.num_frames, 24, 3), np.nan)
    for i, p in enumerate(scene.persons):
        J[i, p.frames] = p.gt_joints
    return J


def test_frame_classes_read_who_is_seen_with_whom():
    sc = _scene()
    a, b = frame_classes(sc)
    assert (a[:40] == 1).all() and (a[40:100] == 2).all() and (a[100:120] == 0).all() and (a[120:] == 2).all()
    assert (b[:60] == 2).all() and (b[60:80] == 1).all() and len(b) == 200


def test_chunk_relative_error_is_zero_for_the_truth_whatever_the_yaw_and_not_for_a_slow_walker():
    sc = _scene()
    J = _joints(sc)
    assert max(chunk_relative_errors(sc, J)) < 1e-9
    c, s = np.cos(0.7), np.sin(0.7)
    Jr = J.copy()
    Jr[..., 0], Jr[..., 1] = c * J[..., 0] - s * J[..., 1] + 5.0, s * J[..., 0] + c * J[..., 1] - 3.0
    assert max(chunk_relative_errors(sc, Jr)) < 1e-9  # the world's yaw and position are not scored
    slow = J.copy()
    slow[1, :, :, 1] = 2.0 + 0.5 * (J[1, :, :, 1] - 2.0)  # person b at half speed
    errs = chunk_relative_errors(sc, slow)
    assert len(errs) == 2 and min(errs) > 0.1


def test_left_out_people_and_one_frame_tails_are_not_scored():
    sc = _scene()
    J = _joints(sc)
    J[1] = np.nan  # the method left person b out
    assert chunk_relative_errors(sc, J) == []
    sc.persons[0].vis[:] = True
    sc.persons[0].vis[140:] = False  # co-visible frames 40..139 and nothing else: one full chunk
    assert len(chunk_relative_errors(sc, _joints(sc))) == 1


def _hips(scene):
    """Hips across each walker's path (left hip 1, right hip 2): a body facing the way it walks."""
    for p in scene.persons:
        d = p.gt_joints[-1, 0, :2] - p.gt_joints[0, 0, :2]
        fwd = d / np.linalg.norm(d)
        left = np.array([-fwd[1], fwd[0]])  # forward = left x up
        p.gt_joints[:, 1, :2] += 0.1 * left
        p.gt_joints[:, 2, :2] -= 0.1 * left
    return scene


def test_chunk_heading_error_is_zero_for_the_truth_whatever_the_yaw_and_reads_a_turned_path():
    sc = _hips(_scene())
    J = _joints(sc)
    errs = chunk_heading_errors(sc, J)
    assert len(errs) == 5 and max(errs) < 1e-6  # a: chunks of 4.0, 4.0 and 1.6 m; b: 3.0 and 3.0 m
    c, s = np.cos(0.7), np.sin(0.7)
    Jr = J.copy()
    Jr[..., 0], Jr[..., 1] = c * J[..., 0] - s * J[..., 1] + 5.0, s * J[..., 0] + c * J[..., 1] - 3.0
    assert max(chunk_heading_errors(sc, Jr)) < 1e-6  # the world's yaw and position are not scored
    side = J.copy()  # person a's body turned 20 degrees off its path (the path itself unchanged)
    for k in (1, 2):
        rel = J[0, :, k, :2] - J[0, :, 0, :2]
        c, s = np.cos(np.radians(20)), np.sin(np.radians(20))
        turned = np.stack([c * rel[:, 0] - s * rel[:, 1], s * rel[:, 0] + c * rel[:, 1]], -1)
        side[0, :, k, :2] = J[0, :, 0, :2] + turned
    errs = chunk_heading_errors(sc, side)
    assert sorted(round(e, 6) for e in errs) == [0.0, 0.0, 20.0, 20.0, 20.0]


def test_unseen_turn_error_counts_whole_turns_a_sighting_cannot_tell():
    """A walker turning +40 degrees while unseen (frames 100-139): the truth scores 0, a result that turns +400
    there (the same facing when seen again) scores +360, one turning -320 scores -360; a stretch under 30 frames
    and the unseen tail after the last sighting are not scored."""
    F = 200
    yaw = np.zeros(F)
    yaw[100:141] = np.linspace(0.0, np.radians(40.0), 41)
    yaw[141:] = np.radians(40.0)

    def joints(y):
        j = np.zeros((F, 24, 3))
        left = np.stack([-np.sin(y + np.pi / 2), np.cos(y + np.pi / 2)], -1) * 0.1  # the left hip, facing y
        j[:, 1, :2], j[:, 2, :2] = left, -left
        return j

    vis = np.ones(F, bool)
    vis[100:140] = False
    vis[160:170] = False  # too short
    vis[190:] = False  # the tail
    p = SimpleNamespace(frames=np.arange(F), vis=vis, gt_joints=joints(yaw))
    sc = SimpleNamespace(num_frames=F, persons=[p])
    assert np.allclose(unseen_turn_errors(sc, joints(yaw)[None]), [0.0], atol=1e-6)
    for extra in (360.0, -360.0):
        y = yaw.copy()
        y[100:141] += np.linspace(0.0, np.radians(extra), 41)
        y[141:] += np.radians(extra)
        assert np.allclose(unseen_turn_errors(sc, joints(y)[None]), [extra], atol=1e-3)
