"""Trajectory predictor, its baselines and the infill -> predict pipeline (tiny sizes, random tensors)."""
from __future__ import annotations

import math

import pytest
import roma
import torch

from glamr.geometry import aa_to_matrix, ego_to_global, global_to_ego, heading_angle, rot_z
from glamr.models.baselines import standing_still, walk_straight
from glamr.models.infiller import InfillerModule
from glamr.models.metrics import path_stats, root_errors
from glamr.models.traj_pred import TrajPredModule, canonicalize, jitter_pose, predict_trajectory, psi_to_global

torch.set_num_threads(1)

TINY = dict(lstm_hidden=8, lstm_layers=2, mlp_hidden=[16, 8], latent_dim=4)


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return TrajPredModule(body={"name": "skeleton"}, net=TINY, window=30, num_samples=2).eval()


def _traj(B=2, T=30):
    g = torch.Generator().manual_seed(3)
    root = torch.randn(B, T, 3, generator=g) * 0.2 + torch.tensor([math.pi / 2, 0.0, 0.0])
    trans = torch.cumsum(torch.randn(B, T, 3, generator=g) * 0.03, dim=1) + torch.tensor([2.0, -1.0, 0.9])
    return trans, aa_to_matrix(root)


def test_canonicalize_starts_at_origin_heading_zero():
    trans, R = _traj()
    t, Rc = canonicalize(trans, R)
    assert torch.allclose(t[:, 0, :2], torch.zeros(2, 2), atol=1e-6)
    assert torch.allclose(heading_angle(Rc[:, 0]), torch.zeros(2), atol=1e-5)
    assert torch.allclose(t[..., 2], trans[..., 2], atol=1e-6)  # height kept
    psi = global_to_ego(t, Rc)
    assert torch.allclose(psi[:, 0, [0, 1, 3]], torch.zeros(2, 3), atol=1e-5)
    t2, R2 = psi_to_global(psi)
    assert torch.allclose(t2, t, atol=1e-4) and torch.allclose(R2, Rc, atol=1e-4)
    # invariant to a world yaw + planar shift
    Q = rot_z(torch.tensor(0.7))
    t3, R3 = canonicalize(trans @ Q.T + torch.tensor([5.0, 3.0, 0.0]), Q @ R)
    assert torch.allclose(t3, t, atol=1e-4) and torch.allclose(R3, Rc, atol=1e-4)


def test_training_step_and_metrics(model):
    trans, R = _traj()
    B, T = trans.shape[:2]
    pose = torch.randn(B, T, 23, 3) * 0.2
    from glamr.geometry import matrix_to_aa
    batch = {"body_pose": pose, "root_orient": matrix_to_aa(R), "trans": trans,
             "joints_local": model.body(pose).joints, "pad_mask": torch.ones(B, T, dtype=torch.bool)}
    model.train()
    cond, target, _, _ = model.batch_cond(batch)
    out = model.net(cond, target)
    out.loss.backward()
    assert torch.isfinite(out.loss) and {"psi_xy", "psi_dphi", "kl"} <= set(out.terms)
    model.zero_grad()
    model.eval()
    model._eval_step(batch, 0, "val", model.val_metrics)
    assert all(math.isfinite(float(m.compute())) for m in model.val_metrics.values())


def test_heading_loss_on_the_circle(model):
    net = model.net
    target = torch.zeros(1, 4, 10)
    pred = target.clone()
    pred[..., 3] = 2 * math.pi / float(net.psi_scale[3])  # a full turn is no error
    loss, terms = net.reconstruction_loss(pred, target, {"pad": torch.ones(1, 4, dtype=torch.bool)})
    assert float(terms["psi_dphi"]) < 1e-6


def test_predict_shapes(model):
    pose = torch.randn(40, 23, 3) * 0.2
    out = predict_trajectory(model, pose, num_samples=3, seed=0)
    assert out["psi"].shape == (3, 40, 10) and out["trans"].shape == (3, 40, 3) and out["R"].shape == (3, 40, 3, 3)
    assert torch.allclose(out["trans"][:, 0, :2], torch.zeros(3, 2))
    t, R = ego_to_global(out["psi"])
    assert torch.allclose(t, out["trans"])
    out = predict_trajectory(model, pose[None].repeat(2, 1, 1, 1), betas=torch.zeros(4), mean=True)
    assert out["psi"].shape == (1, 2, 40, 10)
    assert torch.allclose(out["psi"][0, 0], out["psi"][0, 1], atol=1e-5)


def test_trajectory_baselines_and_errors():
    T = 11
    t = torch.zeros(1, T, 3)
    t[0, :, 1] = torch.arange(T) * 0.1  # walking along +y = heading 0
    t[..., 2] = 0.9
    # body y up -> world z, body z (forward) -> world y
    R = (rot_z(torch.tensor(math.pi)) @ aa_to_matrix(torch.tensor([math.pi / 2, 0.0, 0.0]))).expand(1, T, 3, 3)
    assert abs(float(heading_angle(R[0, 0]))) < 1e-5
    st, sR = walk_straight(t, R)
    assert torch.allclose(st, t, atol=1e-5)
    e = root_errors(st, sR, t, R)
    assert float(e["pos"]) < 1e-5 and float(e["heading_deg"]) < 1e-3
    still = root_errors(*standing_still(t, R), t, R)
    assert abs(float(still["final_pos"]) - 1.0) < 1e-5 and abs(float(still["pos"]) - 0.5) < 1e-5


def _upright(phi):
    """Root orientations of a body standing upright with heading angles ``phi (..., T)``."""
    return rot_z(phi) @ rot_z(torch.tensor(math.pi)) @ aa_to_matrix(torch.tensor([math.pi / 2, 0.0, 0.0]))


def test_path_stats_by_hand():
    # (0,0) -> (1,0) -> (1,2) -> (1,2): 1 + 2 + 0 = 3 m; heading 0, 90, 180, 270 (= -90) deg: three left
    # quarter turns, +270 deg (the last step wraps from 180 to -90, still +90)
    t = torch.tensor([[[0.0, 0, 0.9], [1, 0, 0.9], [1, 2, 0.9], [1, 2, 0.9]]])
    R = _upright(torch.tensor([[0.0, 90.0, 180.0, -90.0]]) * math.pi / 180)
    p = path_stats(t, R)
    assert torch.allclose(p["length"], torch.tensor([3.0])) and torch.allclose(p["turn_deg"], torch.tensor([270.0]), atol=1e-3)
    # the last frame padded: its step counts 0
    p = path_stats(t, R, torch.tensor([[True, True, True, False]]))
    assert torch.allclose(p["length"], torch.tensor([3.0])) and torch.allclose(p["turn_deg"], torch.tensor([180.0]), atol=1e-3)
    # a right turn is negative
    p = path_stats(t, _upright(torch.tensor([[0.0, -20.0, -40.0, -45.0]]) * math.pi / 180))
    assert torch.allclose(p["turn_deg"], torch.tensor([-45.0]), atol=1e-3)


def test_speed_ratio_and_turn_sign_in_the_test_step(model):
    """The baselines' speed ratio and turn columns, by hand: window 0 walks 0.05 m/frame straight ahead,
    window 1 walks the same speed along a left turn of 58 deg (a turning window), window 2 stands."""
    from glamr.geometry import matrix_to_aa

    T = 30
    phi = torch.stack([torch.zeros(T), torch.linspace(0, 1.0, T), torch.zeros(T)])  # rad
    step = torch.stack([torch.full((T,), 0.05), torch.full((T,), 0.05), torch.zeros(T)])
    R = _upright(phi)
    fwd = torch.stack([-torch.sin(phi), torch.cos(phi)], -1)  # heading vector in the xy plane
    xy = torch.cumsum(fwd * step[..., None], dim=1) - fwd[:, :1] * step[:, :1, None]
    trans = torch.cat([xy, torch.full((3, T, 1), 0.9)], -1)
    pose = torch.zeros(3, T, 23, 3)
    batch = {"body_pose": pose, "root_orient": matrix_to_aa(R), "trans": trans,
             "joints_local": model.body(pose).joints, "pad_mask": torch.ones(3, T, dtype=torch.bool)}
    m = model.test_metrics
    for v in m.values():
        v.reset()
    model.eval()
    model._eval_step(batch, 0, "test", m)
    assert float(m["turning_windows"].compute()) == 1.0
    # standing still: no path (ratio 0), no turn (sign wrong on the one turning window, error 57.3 deg)
    assert float(m["still_speed_ratio"].compute()) == 0.0
    assert float(m["still_turn_sign_acc"].compute()) == 0.0
    assert abs(float(m["still_turn_err_deg"].compute()) - math.degrees(1.0)) < 0.05
    # straight at the true mean speed: the true path length (ratio 1), no turn
    assert abs(float(m["straight_speed_ratio"].compute()) - 1.0) < 1e-4
    assert abs(float(m["straight_turn_err_deg"].compute()) - math.degrees(1.0)) < 0.05
    # the posterior reconstruction and samples give values in range
    assert 0.0 <= float(m["model_turn_sign_acc"].compute()) <= 1.0 and float(m["model_speed_ratio"].compute()) >= 0


def test_prediction_at_another_frame_rate_keeps_the_frame_count(model):
    pose = torch.randn(45, 23, 3) * 0.3
    at15 = predict_trajectory(model, pose, mean=True, fps=15.0)
    assert at15["psi"].shape == (1, 45, 10) and at15["trans"].shape == (1, 45, 3)
    assert torch.equal(predict_trajectory(model, pose, mean=True, fps=30.0)["psi"],
                       predict_trajectory(model, pose, mean=True)["psi"])
    with pytest.raises(ValueError, match="fps=15"):
        predict_trajectory(model, pose, num_samples=2, fps=15.0)


def test_pose_noise_augmentation_only_in_training():
    """``pose_noise_deg``: training batches see jittered joints, evaluation the batch's own."""
    torch.manual_seed(0)
    m = TrajPredModule(body={"name": "skeleton"}, net=TINY, window=30, pose_noise_deg=5.0, arm_aug_prob=0.0)
    trans, R = _traj()
    B, T = trans.shape[:2]
    pose = torch.randn(B, T, 23, 3) * 0.2
    from glamr.geometry import matrix_to_aa

    clean = m.body(pose).joints
    batch = {"body_pose": pose, "root_orient": matrix_to_aa(R), "trans": trans, "joints_local": clean,
             "pad_mask": torch.ones(B, T, dtype=torch.bool)}
    m.eval()
    assert torch.equal(m.batch_cond(batch)[0]["joints"], clean)
    m.train()
    noisy = m.batch_cond(batch)[0]["joints"]
    d = (noisy - clean).norm(dim=-1)
    assert 1e-4 < float(d.mean()) < 0.05  # a few degrees at the joints: millimetres to centimetres
    assert torch.allclose(m.body(jitter_pose(pose, 0.0)).joints, clean, atol=1e-5)  # zero noise: the clean joints
    arms = TrajPredModule(body={"name": "skeleton"}, net=TINY, window=30, arm_aug_prob=1.0, pose_noise_deg=0.0)
    arms.eval()
    assert torch.equal(arms.batch_cond(batch)[0]["joints"], clean)
    arms.train()
    moved = (arms.batch_cond(batch)[0]["joints"] - clean).norm(dim=-1).amax((0, 1))  # (24,) per joint
    assert float(moved[[1, 2, 4, 5, 7, 8, 10, 11]].max()) < 1e-5 and float(moved[20:].min()) > 1e-3  # legs / wrists, hands


def test_randomize_arms_changes_only_the_arms():
    """``arm_aug_prob``: the chosen sequences' arm swing shrinks about its mean and the posture turns by at
    most ``arm_aug_deg``; legs, spine and head are untouched, as are the sequences not chosen."""
    from glamr.body import JOINT_INDEX
    from glamr.models.traj_pred import ARM_JOINTS, TORSO_JOINTS, randomize_arms

    torch.manual_seed(0)
    pose = torch.randn(6, 40, 23, 3) * 0.3
    arm = [JOINT_INDEX[j] - 1 for j in ARM_JOINTS]
    rest = [i for i in range(23) if i not in arm]
    assert torch.equal(randomize_arms(pose, 0.0, 30.0), pose)
    out = randomize_arms(pose, 1.0, 0.0)  # swing scaled only
    assert torch.equal(out[:, :, rest], pose[:, :, rest])
    mean = pose[:, :, arm].mean(1, keepdim=True)
    assert bool(((out[:, :, arm] - mean).norm(dim=-1) <= (pose[:, :, arm] - mean).norm(dim=-1) + 1e-5).all())
    assert not torch.allclose(out[:, :, arm], pose[:, :, arm])
    # the same draws with and without the posture change: they differ by a fixed turn of at most 30 degrees
    torch.manual_seed(1)
    a = randomize_arms(pose, 1.0, 0.0)
    torch.manual_seed(1)
    b = randomize_arms(pose, 1.0, 30.0)
    assert torch.equal(b[:, :, rest], pose[:, :, rest])
    Ra, Rb = roma.rotvec_to_rotmat(a[:, :, arm]), roma.rotvec_to_rotmat(b[:, :, arm])
    turn = Rb @ Ra.transpose(-1, -2)  # (B, T, A, 3, 3), constant over T
    assert torch.allclose(turn, turn[:, :1].expand_as(turn), atol=1e-4)
    ang = torch.rad2deg(roma.rotmat_geodesic_distance(Ra, Rb))
    assert 5.0 < float(ang.max()) <= 30.0 + 1e-3
    torch.manual_seed(2)
    changed = (randomize_arms(pose, 0.5, 30.0) != pose).flatten(1).any(1)
    assert 0 < int(changed.sum()) < 6
    # torso_deg: spine, neck and head turned by a fixed rotation of at most that angle; legs still untouched
    torso = [JOINT_INDEX[j] - 1 for j in TORSO_JOINTS]
    legs = [i for i in rest if i not in torso]
    c = randomize_arms(pose, 1.0, 30.0, torso_deg=10.0)
    assert torch.equal(c[:, :, legs], pose[:, :, legs])
    Rc, R0 = roma.rotvec_to_rotmat(c[:, :, torso]), roma.rotvec_to_rotmat(pose[:, :, torso])
    turn = Rc @ R0.transpose(-1, -2)
    assert torch.allclose(turn, turn[:, :1].expand_as(turn), atol=1e-4)
    ang = torch.rad2deg(roma.rotmat_geodesic_distance(Rc, R0))
    assert 1.0 < float(ang.max()) <= 10.0 + 1e-3


def _planted_foot(T=60, speed=0.04, omega=0.02, foot=(0.1, 0.3)):
    """Root-free joints and ankle frames of a pelvis walking an arc (``speed`` m and ``omega`` rad per frame)
    over a left toe planted in the world at ``foot`` (world xy, 0 m high); every other joint 0.5 m higher."""
    t = torch.arange(T, dtype=torch.float32)
    phi = omega * t
    # arc of the pelvis: heading phi, moving along its heading vector (-sin phi, cos phi)
    x = torch.cumsum(-torch.sin(phi) * speed, 0) - (-torch.sin(phi[0]) * speed)
    y = torch.cumsum(torch.cos(phi) * speed, 0) - torch.cos(phi[0]) * speed
    d = torch.tensor(foot)[None] - torch.stack([x, y], -1)  # (T, 2) world offset pelvis -> foot
    c, s = torch.cos(phi), torch.sin(phi)
    hx, hy = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]  # into the heading coordinate
    J = torch.zeros(1, T, 24, 3)
    J[..., 1] = -0.4  # body y (up): every joint 0.5 m above the toe
    J[0, :, 10] = torch.stack([-hx, torch.full_like(hx, -0.9), hy], -1)  # heading (x, y, z) -> body (-x, z, y)
    J[0, :, 7] = J[0, :, 10] + torch.tensor([0.0, 0.08, 0.0])  # its ankle above it
    # the planted foot keeps its world yaw: in the body it turns by -phi about body y (up)
    rv = torch.zeros(1, T, 2, 3)
    rv[0, :, 0, 1] = -phi
    return J, roma.rotvec_to_rotmat(rv), speed, omega


def test_contact_odometry_follows_a_planted_foot():
    from glamr.models.baselines import contact_odometry

    J, rots, speed, omega = _planted_foot()
    dxy, dphi = contact_odometry(J, rots)
    inner = slice(6, -6)  # away from the ends of the smoothing window
    assert torch.allclose(dphi[0, inner], torch.full_like(dphi[0, inner], omega), atol=2e-3)
    assert torch.allclose(dxy[0, inner, 0], torch.zeros_like(dxy[0, inner, 0]), atol=2e-3)  # no sideways step
    assert torch.allclose(dxy[0, inner, 1], torch.full_like(dxy[0, inner, 1], speed), atol=2e-3)
    # without the feet's frames the heading comes from the ankle-to-toe direction: here vertical, so no turn
    _, dphi_pos = contact_odometry(J)
    assert float(dphi_pos[0, inner].abs().max()) < 1e-4
    # a right turn reads negative
    J, rots, _, _ = _planted_foot(omega=-0.02)
    assert float(contact_odometry(J, rots)[1][0, inner].mean()) < -0.015


def test_odometry_network_starts_at_the_odometry_and_needs_the_feet():
    from glamr.models.baselines import contact_odometry, foot_rotations
    from glamr.models.traj_pred import DPHI, TrajPredNet, make_cond

    torch.manual_seed(0)
    net = TrajPredNet(**TINY, odometry=True).eval()
    pose = torch.randn(2, 30, 23, 3) * 0.3
    joints = TrajPredModule(body={"name": "skeleton"}, net=TINY).body(pose).joints
    rots = foot_rotations(pose)
    psi = net.denormalize(net.sample(make_cond(joints, foot_rots=rots), mean=True))
    dxy, dphi = contact_odometry(joints, rots)
    # the last layer starts at zero: dx, dy, dphi are the odometry's, the rest psi_offset
    assert torch.allclose(psi[..., :2], dxy, atol=1e-6) and torch.allclose(psi[..., DPHI], dphi, atol=1e-6)
    assert torch.allclose(psi[..., 2], torch.full_like(psi[..., 2], 0.9))
    with pytest.raises(ValueError, match="foot_rots"):
        net.sample(make_cond(joints), mean=True)
    # trained or not, the network scales the feet's steps: feet that stay put give no step
    with torch.no_grad():
        net.dec_mlp.net[-1].weight.normal_(0.0, 1.0)
        net.dec_mlp.net[-1].bias.normal_(0.0, 1.0)
    still = torch.zeros(1, 30, 23, 3)
    sj = TrajPredModule(body={"name": "skeleton"}, net=TINY).body(still).joints
    ps = net.denormalize(net.sample(make_cond(sj, foot_rots=foot_rotations(still)), mean=True))
    assert float(ps[..., :2].abs().max()) < 1e-6 and float(ps[..., DPHI].abs().max()) < 1e-6
    # the inference API passes the feet of the pose it is given
    m = TrajPredModule(body={"name": "skeleton"}, net=dict(TINY, odometry=True), window=30).eval()
    out = predict_trajectory(m, pose[0], mean=True)
    assert torch.allclose(out["psi"][0, 1:, DPHI], dphi[0, 1:], atol=1e-5)


def test_turn_odometry_takes_only_the_heading_change_from_the_feet():
    """odometry="turn": dphi is the feet's, dx, dy and the rest the decoder's (feet that stay put still get the
    network's steps); the input features are those of the paper's network."""
    from glamr.models.baselines import contact_odometry, foot_rotations
    from glamr.models.traj_pred import DPHI, TrajPredNet, make_cond

    torch.manual_seed(0)
    net = TrajPredNet(**TINY, odometry="turn").eval()
    with torch.no_grad():
        net.dec_mlp.net[-1].weight.normal_(0.0, 1.0)
        net.dec_mlp.net[-1].bias.normal_(0.0, 1.0)
    body = TrajPredModule(body={"name": "skeleton"}, net=TINY).body
    pose = torch.randn(2, 30, 23, 3) * 0.3
    joints, rots = body(pose).joints, foot_rotations(pose)
    psi = net.denormalize(net.sample(make_cond(joints, foot_rots=rots), mean=True))
    assert torch.allclose(psi[..., DPHI], contact_odometry(joints, rots)[1], atol=1e-6)
    still = torch.zeros(1, 30, 23, 3)
    ps = net.denormalize(net.sample(make_cond(body(still).joints, foot_rots=foot_rotations(still)), mean=True))
    assert float(ps[..., DPHI].abs().max()) < 1e-6 and float(ps[..., :2].abs().max()) > 1e-3
    assert net.ctx_mlp.net[0].in_features == TrajPredNet(**TINY).ctx_mlp.net[0].in_features
    with pytest.raises(ValueError, match="foot_rots"):
        net.sample(make_cond(joints), mean=True)


def test_odometry_row_in_the_test_step(model):
    """The feet's odometry is scored next to the other baselines (a standing body: no path, no turn)."""
    from glamr.geometry import matrix_to_aa

    trans, R = _traj(B=2, T=30)
    pose = torch.zeros(2, 30, 23, 3)
    batch = {"body_pose": pose, "root_orient": matrix_to_aa(R), "trans": trans,
             "joints_local": model.body(pose).joints, "pad_mask": torch.ones(2, 30, dtype=torch.bool)}
    m = model.test_metrics
    for v in m.values():
        v.reset()
    model._eval_step(batch, 0, "test", m)
    still, odo = float(m["still_pos"].compute()), float(m["odometry_pos"].compute())
    assert abs(odo - still) < 1e-5 and float(m["odometry_speed_ratio"].compute()) == 0.0
