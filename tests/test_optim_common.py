"""The scene's common motion (stage variables ``common``): one yaw and ground-plane shift per frame applied to
every person and the camera, which no data term sees and L_reg sets."""
from __future__ import annotations

import dataclasses
import math

import torch

from glamr.config.optim import LossWeights, OptimConfig, StageConfig
from glamr.geometry import ego_to_global, global_to_ego, invert, rot_z
from glamr.optim.fitter import GlobalFitter
from test_optimize import tiny_inputs


def _two_people_at(xs, F=3):
    """tiny_inputs with two people standing still at (x, 0) each, facing +x (pivot: their midpoint)."""
    x = tiny_inputs(P=2, F=F)
    psi = torch.zeros(2, F, 10)
    psi[..., 4], psi[..., 7] = 1.0, 1.0
    psi[:, 0, 0] = torch.tensor(xs)  # the first step places them; no motion after it
    psi[..., 2] = 0.9
    return dataclasses.replace(x, psi_hat=psi)


def test_common_motion_turns_everybody_about_the_pivot_and_shifts_them():
    f = GlobalFitter(_two_people_at([0.0, 2.0]), OptimConfig(), progress=False)
    f._params(["common"])  # a stage moving `common` switches it on
    with torch.no_grad():
        f.d_common[1] = torch.tensor([(math.pi / 2) / 0.1, 0.0, 0.0])  # yaw +90 deg from frame 1 on (step 0.1)
        f.d_common[2] = torch.tensor([0.0, 0.5, 0.0])  # then 0.5 m along +x
    psi, trans, R, joints = f.world()
    pel = trans[..., :2]  # j0 = 0: the SMPL translation is the pelvis
    # frame 0 untouched; frame 1: (0,0) and (2,0) turned 90 deg about (1,0); frame 2: shifted by +0.5 m in x
    torch.testing.assert_close(pel[:, 0], torch.tensor([[0.0, 0.0], [2.0, 0.0]]))
    torch.testing.assert_close(pel[:, 1], torch.tensor([[1.0, -1.0], [1.0, 1.0]]), atol=1e-5, rtol=0)
    torch.testing.assert_close(pel[:, 2], torch.tensor([[1.5, -1.0], [1.5, 1.0]]), atol=1e-5, rtol=0)
    assert torch.allclose(trans[..., 2], torch.full((2, 3), 0.9))  # the height is not moved
    torch.testing.assert_close(R[:, 2], rot_z(torch.tensor(math.pi / 2)).expand(2, 3, 3), atol=1e-5, rtol=0)
    # psi is read off the moved trajectory: at frame 1 each person turned by 90 deg and stepped by (1, -1) / (-1, 1)
    # in the world, i.e. by (-1, 1) / (1, -1) in frame 0's heading frame (the identity root's heading is pi)
    torch.testing.assert_close(psi[:, 1, :4], torch.tensor([[-1.0, 1.0, 0.9, math.pi / 2], [1.0, -1.0, 0.9, math.pi / 2]]),
                               atol=1e-5, rtol=0)
    # the camera moves with the scene: frame 2's camera centre (0, 0, -5) turned about (1, 0) and shifted
    C = f.T_c2w()
    torch.testing.assert_close(C[2, :3, 3], torch.tensor([1.5, -1.0, -5.0]), atol=1e-5, rtol=0)


def test_the_data_terms_do_not_see_the_common_motion_and_l_reg_does():
    f = GlobalFitter(tiny_inputs(P=2, F=12), OptimConfig(), progress=False)
    w = LossWeights(l2d=1.0, traj=1.0, reg=1.0, cam=1.0, pen=1.0, vo=0.0)
    before = {k: float(v.detach()) for k, v in f.loss_terms(w).items()}
    f._params(["common"])
    with torch.no_grad():
        f.d_common.copy_(torch.randn(12, 3, generator=torch.Generator().manual_seed(1)) * 0.05)
    after = {k: float(v.detach()) for k, v in f.loss_terms(w).items()}
    for k in ("l2d", "traj", "pen"):
        assert math.isclose(after[k], before[k], rel_tol=1e-4, abs_tol=1e-6), k
    assert after["reg"] > before["reg"] + 1e-3 and after["cam"] != before["cam"]


def test_a_common_stage_brings_a_drifted_scene_back_to_the_predicted_motion():
    """Everybody and the camera turned by a growing yaw (a common drift): the data terms are unchanged, and
    the common stage undoes the drift, so each person's path is the predictor's again."""
    F = 20
    x = tiny_inputs(P=2, F=F)
    psi_hat = x.psi_hat.clone()
    psi_hat[1, 0, 0] = 2.0  # person 1 walks beside person 0, 2 m away
    t_hat, R_hat = ego_to_global(psi_hat)
    psi_hat = global_to_ego(t_hat, R_hat)  # eta relative to the heading, as global_to_ego writes it
    yaw = torch.linspace(0.0, 0.4, F)  # the drift: 0.4 rad by the last frame, about the origin
    Rz = rot_z(yaw)
    t_d = torch.einsum("fij,pfj->pfi", Rz, t_hat)
    t_d[..., 2] = t_hat[..., 2]
    psi_init = global_to_ego(t_d, Rz[None] @ R_hat)
    T = x.T_c2w_init.clone()
    T[:, :3, :3] = Rz @ T[:, :3, :3]
    T[:, :3, 3] = torch.einsum("fij,fj->fi", Rz, T[:, :3, 3])
    x = dataclasses.replace(x, psi_hat=psi_hat, psi_init=psi_init, T_c2w_init=T)
    stage = StageConfig(vars=["common"], lr=1e-2, iters=300,
                        weights=LossWeights(l2d=0.0, traj=0.0, reg=1.0, cam=0.0, pen=0.0, vo=0.0))
    f = GlobalFitter(x, OptimConfig(), progress=False)
    steps = lambda psi: psi[:, 1:, [0, 1, 3]]  # noqa: E731  the per-frame steps (dx, dy, dphi) after the placement
    err0 = float((steps(f.result().psi) - steps(psi_hat)).abs().amax())
    res = f.run({"common": stage})
    err = float((steps(res.psi) - steps(psi_hat)).abs().amax())
    # start: each step turned by the drift (0.021 rad/frame, and 4 cm steps bent sideways); after: the
    # predictor's steps again, up to Adam's last moves (a constant turn of the whole scene is free here)
    assert err0 > 0.02 and err < 0.003, (err0, err)
    assert res.losses["common"]["reg"][-1] < 0.05 * res.losses["common"]["reg"][0]
    # the cameras moved with the people: every person's camera-frame root is unchanged
    c_before = torch.einsum("fij,pfj->pfi", invert(T)[:, :3, :3], t_d) + invert(T)[None, :, :3, 3]
    c_after = torch.einsum("fij,pfj->pfi", res.T_w2c[:, :3, :3], res.trans) + res.T_w2c[None, :, :3, 3]
    torch.testing.assert_close(c_after, c_before, atol=1e-4, rtol=0)
