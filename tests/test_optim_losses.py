"""Each loss term of the global optimization alone, on hand-computed cases, and Eq. 1 camera init."""
import math

import pytest
import torch

from glamr import geometry as G
from glamr.optim import (
    camera_frame_loss,
    camera_smoothness,
    fill_camera_gaps,
    implied_cameras,
    init_cameras,
    penetration_loss,
    placement_to_reference,
    pose_matrix,
    reprojection_loss,
    trajectory_regularizer,
)
from glamr.optim.losses import geman_mcclure


def test_reprojection_zero_when_exact_and_known_offset():
    K = G.intrinsics_from_image_size(640, 480, dtype=torch.float64)
    T_w2c = torch.eye(4, dtype=torch.float64).expand(2, 4, 4)
    joints = torch.tensor([0.1, -0.2, 3.0], dtype=torch.float64).expand(1, 2, 24, 3).clone()
    uv = G.project(joints, K)
    kp = torch.cat([uv, torch.ones(1, 2, 24, 1, dtype=torch.float64)], dim=-1)
    vis = torch.ones(1, 2, dtype=torch.bool)
    assert float(reprojection_loss(joints, T_w2c, K, kp, vis, 100.0)) == pytest.approx(0.0, abs=1e-9)
    kp_off = kp.clone()
    kp_off[..., 0] += 3.0  # 3 px: GM(9) with sigma 100
    expect = float(geman_mcclure(torch.tensor(9.0, dtype=torch.float64), 100.0))
    assert float(reprojection_loss(joints, T_w2c, K, kp_off, vis, 100.0)) == pytest.approx(expect, rel=1e-9)
    # invisible frames, zero confidence and NaN keypoints do not count
    kp_off[0, 1, :, 0] = float("nan")
    kp_off[0, 1, :, 2] = 0.0
    assert float(reprojection_loss(joints, T_w2c, K, kp_off, vis, 100.0)) == pytest.approx(expect, rel=1e-9)
    assert float(reprojection_loss(joints, T_w2c, K, kp_off, torch.zeros_like(vis), 100.0)) == 0.0


def test_camera_frame_loss_translation_and_rotation():
    w_pelvis = torch.tensor([[[1.0, 2.0, 3.0]]], dtype=torch.float64)
    R = torch.eye(3, dtype=torch.float64).expand(1, 1, 3, 3)
    T = torch.eye(4, dtype=torch.float64).expand(1, 4, 4)
    vis = torch.ones(1, 1, dtype=torch.bool)
    assert float(camera_frame_loss(w_pelvis, R, T, w_pelvis, R, vis, 1.0, 1.0)) == 0.0
    assert float(camera_frame_loss(w_pelvis, R, T, w_pelvis + torch.tensor([0.0, 0.3, 0.4]), R, vis, 1.0, 1.0)) == pytest.approx(0.25)
    Rz = G.rot_z(torch.tensor(math.pi / 2, dtype=torch.float64)).expand(1, 1, 3, 3)
    # 6D of identity vs rot_z(90): columns (1,0,0),(0,1,0) vs (0,1,0),(-1,0,0): squared diff 4
    assert float(camera_frame_loss(w_pelvis, R, T, w_pelvis, Rz, vis, 1.0, 1.0)) == pytest.approx(4.0)
    # the depth weight scales the optical-axis part
    est = w_pelvis + torch.tensor([0.3, 0.0, 0.6], dtype=torch.float64)
    assert float(camera_frame_loss(w_pelvis, R, T, est, R, vis, rot_weight=1.0, depth_weight=0.5)) == pytest.approx(0.09 + 0.18)


def test_trajectory_regularizer_weights_and_circle():
    psi_hat = torch.zeros(1, 2, 10, dtype=torch.float64)
    psi = psi_hat.clone()
    psi[0, 0, 2] = 0.1  # z: 10000 * 0.01 = 100
    psi[0, 1, 3] = 2 * math.pi  # a full turn costs nothing on the circle
    exists = torch.ones(1, 2, dtype=torch.bool)
    assert float(trajectory_regularizer(psi, psi_hat, exists)) == pytest.approx(50.0)
    psi[0, 1, 0] = 1.0  # dx weight 3
    assert float(trajectory_regularizer(psi, psi_hat, exists)) == pytest.approx(51.5)


def test_trajectory_regularizer_holds_a_standing_person_harder_than_a_walker():
    """reg_still: the step weights grow by 1 + gain * exp(-|predicted step| / still_step); other channels and
    gain 0 keep the paper's weights."""
    psi_hat = torch.zeros(1, 2, 10, dtype=torch.float64)
    psi_hat[0, 1, 0] = 0.05  # frame 1: the predictor walks 5 cm per frame; frame 0: it stands
    exists = torch.ones(1, 2, dtype=torch.bool)
    psi = psi_hat.clone()
    psi[0, :, 1] += 0.1  # the same sideways deviation on both frames: dy weight 10 -> 0.1 per frame
    paper = float(trajectory_regularizer(psi, psi_hat, exists))
    assert paper == pytest.approx(0.1)
    still = float(trajectory_regularizer(psi, psi_hat, exists, still_gain=100.0, still_step=0.01))
    assert still == pytest.approx(0.5 * (0.1 * 101.0 + 0.1 * (1.0 + 100.0 * math.exp(-5.0))))
    assert float(trajectory_regularizer(psi, psi_hat, exists, still_gain=0.0)) == paper
    z = psi_hat.clone()
    z[0, :, 2] += 0.1  # height is not a step: unchanged
    assert float(trajectory_regularizer(z, psi_hat, exists, still_gain=100.0)) == pytest.approx(100.0)


def test_trajectory_regularizer_step_factor_scales_the_steps_only():
    """step_factor (reg_unseen_weight on unseen frames): dx, dy and dphi of a frame times its factor; height and
    tilt keep their weights."""
    psi_hat = torch.zeros(1, 2, 10, dtype=torch.float64)
    exists = torch.ones(1, 2, dtype=torch.bool)
    factor = torch.tensor([[1.0, 0.1]], dtype=torch.float64)  # frame 1 unseen
    psi = psi_hat.clone()
    psi[0, :, 0] += 1.0  # dx weight 3 on both frames
    psi[0, :, 3] += 0.5  # dphi weight 5: 1.25 per frame
    assert float(trajectory_regularizer(psi, psi_hat, exists)) == pytest.approx(3.0 + 1.25)
    assert float(trajectory_regularizer(psi, psi_hat, exists, step_factor=factor)) == pytest.approx(
        0.5 * ((3.0 + 1.25) + 0.1 * (3.0 + 1.25)))
    z = psi_hat.clone()
    z[0, :, 2] += 0.1  # height: 10000 * 0.01 = 100 on every frame, whatever the factor
    assert float(trajectory_regularizer(z, psi_hat, exists, step_factor=factor)) == pytest.approx(100.0)


def test_camera_smoothness_is_first_order():
    pos = torch.stack([torch.tensor([t * 0.1, 0.0, 0.0]) for t in range(5)]).double()
    T = G.make_transform(torch.eye(3, dtype=torch.float64).expand(5, 3, 3), pos)
    assert float(camera_smoothness(T)) == pytest.approx(0.01)
    assert float(camera_smoothness(T[:1])) == 0.0


def test_penetration_only_between_overlapping_people():
    radii = torch.full((24,), 0.1, dtype=torch.float64)
    a = torch.zeros(1, 3, 24, 3, dtype=torch.float64)
    b = a.clone()
    b[..., 0] += 0.15  # every sphere overlaps its twin by 0.05
    exists = torch.ones(2, 3, dtype=torch.bool)
    loss = penetration_loss(torch.cat([a, b]), exists, radii)
    assert float(loss) == pytest.approx(24 * 24 * 0.05**2, rel=1e-6)
    far = b.clone()
    far[..., 0] += 5.0
    assert float(penetration_loss(torch.cat([a, far]), exists, radii)) == 0.0
    assert float(penetration_loss(a, exists[:1], radii)) == 0.0


def test_eq1_recovers_camera_from_consistent_people():
    g = torch.Generator().manual_seed(0)
    F = 6
    C_true = G.make_transform(G.aa_to_matrix(torch.randn(F, 3, generator=g, dtype=torch.float64) * 0.3),
                              torch.randn(F, 3, generator=g, dtype=torch.float64))
    P_cam = G.make_transform(G.aa_to_matrix(torch.randn(2, F, 3, generator=g, dtype=torch.float64)),
                             torch.randn(2, F, 3, generator=g, dtype=torch.float64) + torch.tensor([0, 0, 5.0]))
    P_global = G.compose(C_true, P_cam)
    vis = torch.ones(2, F, dtype=torch.bool)
    vis[1, 2] = False
    vis[:, 4] = False  # nobody visible: copies frame 3
    C = init_cameras(implied_cameras(P_global, P_cam), vis, "copy")
    assert torch.allclose(C[[0, 1, 2, 3, 5]], C_true[[0, 1, 2, 3, 5]], atol=1e-9)
    assert torch.allclose(C[4], C_true[3], atol=1e-9)
    assert torch.allclose(pose_matrix(P_cam[..., :3, :3], P_cam[..., :3, 3]), P_cam)


def test_fill_camera_gaps_leading_frames_copy_first():
    C = torch.arange(4, dtype=torch.float64)[:, None, None].expand(4, 4, 4).clone()
    has = torch.tensor([False, True, False, True])
    out = fill_camera_gaps(C, has)
    assert out[:, 0, 0].tolist() == [1.0, 1.0, 1.0, 3.0]
    assert torch.allclose(fill_camera_gaps(C, torch.zeros(4, dtype=torch.bool)), torch.eye(4, dtype=torch.float64).expand(4, 4, 4))


def test_placement_recovers_yaw_and_ground_shift():
    g = torch.Generator().manual_seed(1)
    F = 8
    C_ref = G.make_transform(G.aa_to_matrix(torch.randn(F, 3, generator=g, dtype=torch.float64) * 0.2),
                             torch.randn(F, 3, generator=g, dtype=torch.float64))
    A = G.make_transform(G.rot_z(torch.tensor(0.7, dtype=torch.float64)), torch.tensor([1.0, -2.0, 0.0], dtype=torch.float64))
    C_person = G.compose(G.invert(A), C_ref)  # the same cameras seen from the person's own world
    vis_p = torch.ones(F, dtype=torch.bool)
    vis_r = torch.zeros(F, dtype=torch.bool)
    vis_r[::2] = True
    A_hat = placement_to_reference(C_person, vis_p, C_ref, vis_p)
    assert torch.allclose(A_hat, A, atol=1e-9)
    # with the reference visible on only some frames, nearest frames are used: still close for slow cameras
    C_slow = G.make_transform(torch.eye(3, dtype=torch.float64).expand(F, 3, 3),
                              torch.linspace(0, 0.05, F, dtype=torch.float64)[:, None].expand(F, 3))
    A_hat2 = placement_to_reference(G.compose(G.invert(A), C_slow), vis_p, C_slow, vis_r)
    assert torch.allclose(A_hat2[:3, :3], A[:3, :3], atol=1e-9)
    assert torch.allclose(A_hat2[:3, 3], A[:3, 3], atol=0.02)
    # never visible together, fast camera: the frames closest in time decide, not the average over the track
    F = 120
    C_fast = G.make_transform(torch.eye(3, dtype=torch.float64).expand(F, 3, 3),
                              torch.stack([torch.linspace(0, 12.0, F, dtype=torch.float64),
                                           torch.zeros(F, dtype=torch.float64), torch.ones(F, dtype=torch.float64)], -1))
    vis_ref, vis_person = torch.zeros(F, dtype=torch.bool), torch.zeros(F, dtype=torch.bool)
    vis_ref[:40], vis_person[44:] = True, True  # 4 frames where nobody is seen, then only the person
    A_hat3 = placement_to_reference(G.compose(G.invert(A), C_fast), vis_person, C_fast, vis_ref)
    assert torch.allclose(A_hat3[:3, :3], A[:3, :3], atol=1e-9)
    assert (A_hat3[:3, 3] - A[:3, 3]).norm() < 1.0  # the camera moves 0.1 m per frame; nearest frames 5 apart


def test_interpolated_camera_gaps():
    from glamr.optim import interpolate_camera_gaps

    F = 6
    pos = torch.zeros(F, 3, dtype=torch.float64)
    pos[:, 0] = torch.arange(F, dtype=torch.float64)
    yaw = torch.linspace(0, 1.0, F, dtype=torch.float64)
    C = G.make_transform(G.rot_z(yaw), pos)
    has = torch.tensor([False, True, False, False, True, False])
    out = interpolate_camera_gaps(C.clone(), has)
    assert torch.allclose(out[1:5], C[1:5], atol=1e-9)  # linear motion and uniform yaw are recovered
    assert torch.allclose(out[0], C[1]) and torch.allclose(out[5], C[4])  # ends copy the nearest


def _panning_scene(drift_deg: float, pan_deg: float = 30.0):
    """A camera panning ``pan_deg`` over 120 frames and two people whose predicted worlds drift in yaw by
    +-drift_deg over the clip (person 0 alone on 0-39, both on 40-79, person 1 alone on 80-119)."""
    F = 120
    t = torch.arange(F, dtype=torch.float64)
    C_true = G.make_transform(G.rot_z(torch.deg2rad(pan_deg * t / F)) @ G.aa_to_matrix(torch.tensor([-1.7, 0.0, 0.0], dtype=torch.float64)),
                              torch.stack([0.01 * t * (pan_deg != 0), 0 * t, 1.5 + 0 * t], -1))
    P_cam = G.make_transform(G.aa_to_matrix(torch.tensor([[3.0, 0.2, 0.1], [2.9, -0.4, 0.0]], dtype=torch.float64))[:, None].expand(2, F, 3, 3),
                             torch.tensor([[0.5, 0.3, 5.0], [-0.8, 0.3, 7.0]], dtype=torch.float64)[:, None].expand(2, F, 3))
    drift = torch.stack([t, -t]) / F * math.radians(drift_deg)  # (2, F)
    A = G.make_transform(G.rot_z(drift), torch.zeros(2, F, 3, dtype=torch.float64))
    P_global = G.compose(A, G.compose(C_true, P_cam))
    vis = torch.zeros(2, F, dtype=torch.bool)
    vis[0, :80], vis[1, 40:] = True, True
    return C_true, P_global, P_cam, vis


def _steps_deg(C):
    R = C[1:, :3, :3].transpose(-1, -2) @ C[:-1, :3, :3]
    return torch.rad2deg(torch.acos(((R.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1, 1)))


def test_consensus_cameras_are_the_camera_when_the_people_agree():
    from glamr.optim.camera_init import consensus_cameras

    C_true, P_global, P_cam, vis = _panning_scene(0.0, pan_deg=0.0)
    C_imp = implied_cameras(P_global, P_cam)
    C = consensus_cameras(C_imp, vis, P_global, P_cam, init_cameras(C_imp, vis, "interpolate"))
    assert torch.allclose(C, C_true, atol=1e-6)


def _relative_error(P_est: torch.Tensor, P_true: torch.Tensor, frames: torch.Tensor) -> torch.Tensor:
    """Per frame, the ground distance (m) between where person 1 stands in person 0's heading frame in ``P_est``
    and in ``P_true`` (``(2, F, 4, 4)``): the relative placement, whatever the world's yaw."""
    def rel(P):
        d = P[1, frames, :3, 3] - P[0, frames, :3, 3]
        yaw = G.heading_angle(P[0, frames, :3, :3])
        return (G.rot_z(-yaw) @ d[..., None])[..., :2, 0]
    return (rel(P_est) - rel(P_true)).norm(dim=-1)


def test_drift_correction_changes_nothing_when_the_people_agree():
    from glamr.optim.camera_init import drift_corrected

    C_true, P_global, P_cam, vis = _panning_scene(0.0)
    C_eq1 = init_cameras(implied_cameras(P_global, P_cam), vis, "interpolate")
    assert torch.allclose(drift_corrected(vis, P_global, P_cam, C_eq1), P_global, atol=1e-6)


def test_drift_correction_places_the_people_where_they_see_each_other():
    """Two predicted worlds drifting +-40 degrees apart: on the frames both are seen, the corrected poses place
    person 1 relative to person 0 as the camera sees them (the camera's own pan is never used), and a person's
    path turns with its body (the heading stays the direction of its steps)."""
    from glamr.optim.camera_init import drift_corrected

    C_true, P_global, P_cam, vis = _panning_scene(40.0)
    C_eq1 = init_cameras(implied_cameras(P_global, P_cam), vis, "interpolate")
    P_true = G.compose(C_true, P_cam)
    both = torch.arange(40, 80)
    before = _relative_error(P_global, P_true, both)
    after = _relative_error(drift_corrected(vis, P_global, P_cam, C_eq1), P_true, both)
    assert float(before.mean()) > 1.0
    assert float(after.mean()) < 0.25 * float(before.mean())
    # a walker (steps along its heading) keeps walking along its heading after the correction
    F = vis.shape[1]
    yaw = torch.linspace(0.0, 0.5, F, dtype=torch.float64)
    steps = torch.stack([torch.cos(yaw), torch.sin(yaw), 0 * yaw], -1) * 0.04
    walker = G.make_transform(G.rot_z(yaw) @ P_true[0, :, :3, :3], torch.cumsum(steps, 0))
    P_w = torch.stack([walker, P_global[1]])
    C_w = init_cameras(implied_cameras(P_w, torch.stack([G.compose(G.invert(C_true), walker), P_cam[1]])), vis,
                       "interpolate")
    out = drift_corrected(vis, P_w, torch.stack([G.compose(G.invert(C_true), walker), P_cam[1]]), C_w)
    d = out[0, 1:, :2, 3] - out[0, :-1, :2, 3]
    turn = G.wrap_angle(torch.atan2(d[:, 1], d[:, 0]) - torch.atan2(steps[1:, 1], steps[1:, 0]))
    body_turn = G.wrap_angle(G.heading_angle(out[0, 1:, :3, :3]) - G.heading_angle(walker[1:, :3, :3]))
    assert float((turn - body_turn).abs().max()) < 0.02


def test_consensus_cameras_move_smoothly_where_the_visible_people_change():
    """Eq. 1 jumps by the people's disagreement where the visible set changes; the consensus camera does
    not, and it stays nearer the true camera than Eq. 1's average."""
    from glamr.optim.camera_init import consensus_cameras

    C_true, P_global, P_cam, vis = _panning_scene(40.0)
    C_imp = implied_cameras(P_global, P_cam)
    C_eq1 = init_cameras(C_imp, vis, "interpolate")
    C = consensus_cameras(C_imp, vis, P_global, P_cam, C_eq1)
    eq1_steps, steps, true_steps = _steps_deg(C_eq1), _steps_deg(C), _steps_deg(C_true)
    assert float(eq1_steps[[39, 79]].min()) > 5.0  # the jumps the change of people makes
    assert float(steps.max()) < 0.6 and float(true_steps.max()) < 0.3
    err = lambda X: _steps_deg(torch.stack([X, C_true], 1).reshape(-1, 4, 4))[::2]  # noqa: E731  per-frame angle
    assert float(err(C).mean()) < 0.7 * float(err(C_eq1).mean())
