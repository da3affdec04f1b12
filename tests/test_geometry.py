"""Property tests of glamr.geometry (float64 round trips, edge rotations, gradients, shapes)."""
import math

import pytest
import torch

from glamr import geometry as G


def random_trajectory(batch=3, T=240, seed=0, dtype=torch.float64):
    """Walking with turns, standing still and running, plus tilt and height changes."""
    g = torch.Generator().manual_seed(seed)
    speed = torch.rand(batch, T, generator=g, dtype=dtype) * 4.0  # up to running
    speed[:, 60:90] = 0.0  # standing
    turn = torch.cumsum(torch.randn(batch, T, generator=g, dtype=dtype) * 0.05, dim=1)
    phi = torch.cumsum(turn * 0.05, dim=1)
    step = torch.stack([-torch.sin(phi), torch.cos(phi)], dim=-1) * speed[..., None] / 30.0
    xy = torch.cumsum(step, dim=1)
    z = 0.9 + 0.05 * torch.sin(torch.linspace(0, 20, T, dtype=dtype))[None].expand(batch, T)
    trans = torch.cat([xy, z[..., None]], dim=-1)
    tilt = torch.randn(batch, T, 3, generator=g, dtype=dtype) * 0.15
    R = G.rot_z(phi) @ G.aa_to_matrix(torch.tensor([math.pi / 2, 0, 0], dtype=dtype)) @ G.aa_to_matrix(tilt)
    return trans, R


def test_ego_round_trip_float64():
    trans, R = random_trajectory()
    psi = G.global_to_ego(trans, R)
    assert psi.shape == (3, 240, G.PSI_DIM)
    trans2, R2 = G.ego_to_global(psi)
    assert torch.allclose(trans, trans2, atol=1e-6)
    assert torch.allclose(R, R2, atol=1e-6)


def test_ego_is_invariant_to_world_yaw_and_xy():
    trans, R = random_trajectory(batch=1)
    yaw = torch.tensor(1.234, dtype=torch.float64)
    Rz = G.rot_z(yaw)
    trans_b = (trans @ Rz.T) + torch.tensor([5.0, -3.0, 0.0], dtype=torch.float64)
    psi_a = G.global_to_ego(trans, R)
    psi_b = G.global_to_ego(trans_b, Rz @ R)
    # everything but frame 0's placement (dx, dy, dphi) is identical
    assert torch.allclose(psi_a[:, 1:], psi_b[:, 1:], atol=1e-9)
    assert torch.allclose(psi_a[:, :, 2], psi_b[:, :, 2])
    assert torch.allclose(psi_a[:, :, 4:], psi_b[:, :, 4:], atol=1e-9)


def test_heading_of_upright_body():
    # SMPL body (y up, z forward) stood up in a z-up world faces -y; rotated by yaw it faces rot_z(yaw) @ -y
    stand = G.aa_to_matrix(torch.tensor([math.pi / 2, 0, 0], dtype=torch.float64))
    for yaw in (0.0, 0.5, -2.0, math.pi):
        R = G.rot_z(torch.tensor(yaw, dtype=torch.float64)) @ stand
        h = G.heading_vector(R)
        expect = G.rot_z(torch.tensor(yaw, dtype=torch.float64)) @ torch.tensor([0.0, -1.0, 0.0], dtype=torch.float64)
        assert torch.allclose(h, expect, atol=1e-9)
        assert abs(float(G.wrap_angle(G.heading_angle(R) - (yaw + math.pi)))) < 1e-9


def test_heading_ignores_tilt_about_heading_axes():
    stand = G.aa_to_matrix(torch.tensor([math.pi / 2, 0, 0], dtype=torch.float64))
    lean = G.aa_to_matrix(torch.tensor([0.3, 0.0, 0.0], dtype=torch.float64))  # lean forward about world x
    R = lean @ stand
    assert torch.allclose(G.heading_vector(R), torch.tensor([0.0, -1.0, 0.0], dtype=torch.float64), atol=1e-9)


def test_rotations_by_zero_and_pi():
    zero = torch.zeros(3, dtype=torch.float64)
    assert torch.allclose(G.aa_to_matrix(zero), torch.eye(3, dtype=torch.float64))
    for axis in torch.eye(3, dtype=torch.float64):
        aa = axis * math.pi
        R = G.aa_to_matrix(aa)
        assert torch.allclose(R @ R, torch.eye(3, dtype=torch.float64), atol=1e-12)
        assert torch.allclose(G.aa_to_matrix(G.matrix_to_aa(R)), R, atol=1e-9)
        assert torch.allclose(G.rot6d_to_matrix(G.matrix_to_rot6d(R)), R, atol=1e-12)
        assert torch.allclose(G.quat_to_matrix(G.matrix_to_quat(R)), R, atol=1e-12)
    assert torch.allclose(G.wrap_angle(torch.tensor([math.pi, -math.pi, 3 * math.pi])), torch.full((3,), math.pi))


def test_conversion_round_trips_random_batch():
    aa = torch.randn(5, 7, 3, dtype=torch.float64)
    R = G.aa_to_matrix(aa)
    assert torch.allclose(G.rot6d_to_matrix(G.aa_to_rot6d(aa)), R, atol=1e-12)
    assert torch.allclose(G.aa_to_matrix(G.rot6d_to_aa(G.aa_to_rot6d(aa))), R, atol=1e-9)
    assert torch.allclose(G.quat_to_matrix(G.aa_to_quat(aa)), R, atol=1e-12)
    assert G.matrix_to_rot6d(R).shape == (5, 7, 6)


def test_transforms_compose_invert_apply_omega():
    g = torch.Generator().manual_seed(1)
    R = G.aa_to_matrix(torch.randn(4, 3, generator=g, dtype=torch.float64))
    t = torch.randn(4, 3, generator=g, dtype=torch.float64)
    T = G.make_transform(R, t)
    eye = G.compose(T, G.invert(T))
    assert torch.allclose(eye, torch.eye(4, dtype=torch.float64).expand(4, 4, 4), atol=1e-12)
    x = torch.randn(4, 10, 3, generator=g, dtype=torch.float64)
    assert torch.allclose(G.apply(G.invert(T), G.apply(T, x)), x, atol=1e-12)
    noisy = T + 0.01 * torch.randn(4, 4, 4, generator=g, dtype=torch.float64)
    P = G.omega(noisy)
    Rp, tp = G.split_transform(P)
    assert torch.allclose(Rp @ Rp.transpose(-1, -2), torch.eye(3, dtype=torch.float64).expand(4, 3, 3), atol=1e-10)
    assert torch.allclose(torch.linalg.det(Rp), torch.ones(4, dtype=torch.float64))
    assert torch.allclose(tp, noisy[..., :3, 3])
    assert torch.allclose(P[..., 3, :], torch.tensor([0, 0, 0, 1.0], dtype=torch.float64).expand(4, 4))
    assert torch.allclose(G.omega(T), T, atol=1e-10)
    assert torch.allclose(G.omega(noisy[..., :3, :3]), Rp)


def test_camera_intrinsics_and_projection():
    K = G.intrinsics_from_image_size(960, 540, fov_deg=60.0, dtype=torch.float64)
    f = 480.0 / math.tan(math.radians(30.0))
    assert torch.allclose(K, torch.tensor([[f, 0, 480.0], [0, f, 270.0], [0, 0, 1.0]], dtype=torch.float64))
    pts = torch.tensor([[0.0, 0.0, 5.0], [1.0, -0.5, 2.0]], dtype=torch.float64)
    uv = G.project(pts, K)
    assert torch.allclose(uv[0], torch.tensor([480.0, 270.0], dtype=torch.float64))
    assert torch.allclose(uv[1], torch.tensor([480.0 + f * 0.5, 270.0 - f * 0.25], dtype=torch.float64))
    with pytest.raises(ValueError):
        G.intrinsics_from_image_size(960, 540, fov_deg=0.0)


def test_gradients_are_finite():
    trans, R = random_trajectory(batch=2, T=50)
    psi = G.global_to_ego(trans, R).detach().requires_grad_(True)
    trans2, R2 = G.ego_to_global(psi)
    (trans2.square().sum() + R2.sum()).backward()
    assert torch.isfinite(psi.grad).all()
    R = R.clone().requires_grad_(True)
    G.heading_angle(R).sum().backward()
    assert torch.isfinite(R.grad).all()
    straight = G.aa_to_matrix(torch.tensor([math.pi / 2, 0, 0], dtype=torch.float64)).requires_grad_(True)
    G.heading_angle(straight).backward()
    assert torch.isfinite(straight.grad).all()


@pytest.mark.parametrize(
    "fn,arg",
    [
        (G.aa_to_matrix, torch.zeros(4, 2)),
        (G.rot6d_to_matrix, torch.zeros(4, 5)),
        (G.matrix_to_rot6d, torch.zeros(4, 3, 2)),
        (G.ego_to_global, torch.zeros(4, 9)),
        (G.invert, torch.zeros(3, 3)),
        (G.apply, None),
    ],
)
def test_wrong_shapes_raise_value_error(fn, arg):
    with pytest.raises(ValueError):
        if fn is G.apply:
            fn(torch.eye(4), torch.zeros(5, 2))
        else:
            fn(arg)
    with pytest.raises(ValueError):
        G.global_to_ego(torch.zeros(10, 3), torch.eye(3).expand(9, 3, 3))
