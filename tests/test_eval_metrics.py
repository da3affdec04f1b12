"""Metrics on hand-computed cases (mm for joints, m / degrees / % elsewhere)."""
from __future__ import annotations

import math

import pytest
import torch

from glamr.eval import metrics as M
from glamr.eval.alignment import similarity_transform
from glamr.geometry import aa_to_matrix, make_transform, rot_z


def _joints(T=6, J=24, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(T, J, 3, generator=g, dtype=torch.float64)


def test_mpjpe_pa_mpjpe_hand_cases():
    gt = _joints()
    # a global translation is removed by root centring
    assert M.mpjpe(gt + 5.0, gt).abs().max() < 1e-9
    # one joint (not the root) off by 0.1 m: 100 mm / 24 joints
    pred = gt.clone()
    pred[:, 5, 2] += 0.1
    assert torch.allclose(M.mpjpe(pred, gt), torch.full((6,), 100 / 24, dtype=torch.float64))
    # a similarity transform of the body is removed by PA
    R = aa_to_matrix(torch.tensor([0.3, -0.2, 1.0], dtype=torch.float64))
    sim = 1.3 * gt @ R.T + torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64)
    assert M.pa_mpjpe(sim, gt).max() < 1e-6
    assert M.mpjpe(sim, gt).min() > 10
    # all / visible / occluded subsets
    pred2 = gt.clone()
    pred2[3:, 1, 0] += 0.24  # 10 mm per frame on frames 3..5
    vis = torch.tensor([1, 1, 1, 0, 0, 0], dtype=torch.bool)
    out = {}
    for sub in ("all", "visible", "occluded"):
        m = M.MPJPE(subset=sub)
        m.update(pred2, gt, vis)
        out[sub] = float(m.compute())
    assert out == pytest.approx({"all": 5.0, "visible": 0.0, "occluded": 10.0})


def test_accel_error_and_jitter():
    T = 5
    gt = torch.zeros(T, 2, 3, dtype=torch.float64)
    pred = gt.clone()
    t = torch.arange(T, dtype=torch.float64)
    pred[:, 1, 0] = 0.5 * 0.002 * t**2  # constant acceleration 2 mm/frame^2 on joint 1 of 2
    assert torch.allclose(M.accel_error(pred, gt), torch.full((3,), 1.0, dtype=torch.float64))
    m = M.AccelError()
    m.update(pred, gt)
    assert float(m.compute()) == pytest.approx(1.0)
    # jitter: cubic motion x = t^3 / 6 per frame has third difference 1 m
    pj = torch.zeros(T, 1, 3, dtype=torch.float64)
    pj[:, 0, 0] = t**3 / 6
    assert torch.allclose(M.jitter(pj, fps=30.0), torch.full((2,), 27000.0, dtype=torch.float64))


def test_g_mpjpe_removes_yaw_and_planar_offset_keeps_height():
    T = 300
    gt = _joints(T, seed=1) * 0.3
    gt[..., 2] += 1.0
    gt_R = aa_to_matrix(torch.tensor([math.pi / 2, 0.0, 0.0], dtype=torch.float64)).expand(T, 3, 3)  # upright
    Rz = rot_z(torch.tensor(0.7, dtype=torch.float64))
    pred = gt @ Rz.T + torch.tensor([3.0, -2.0, 0.0], dtype=torch.float64)
    pred_R = Rz @ gt_R
    assert M.g_mpjpe(pred, gt, pred_R, gt_R).max() < 1e-6
    up = pred + torch.tensor([0.0, 0.0, 0.05], dtype=torch.float64)
    assert torch.allclose(M.g_mpjpe(up, gt, pred_R, gt_R), torch.full((T,), 50.0, dtype=torch.float64))
    # a planar drift after frame 250 is removed only by the second window's re-anchoring
    drift = pred.clone()
    drift[250:, :, 0] += 1.0
    e = M.g_mpjpe(drift, gt, pred_R, gt_R, window=250)
    assert e[:250].max() < 1e-6 and e[250:].max() < 1e-6
    e100 = M.g_mpjpe(drift, gt, pred_R, gt_R, window=100)  # window 200..299 contains the jump
    assert torch.allclose(e100[250:], torch.full((50,), 1000.0, dtype=torch.float64))


def test_wham_metrics():
    T = 150
    gt = _joints(T, seed=2)
    R = rot_z(torch.tensor(1.0, dtype=torch.float64))
    sim = 2.0 * gt @ R.T + 1.0
    assert M.w_mpjpe(sim, gt).max() < 1e-6 and M.wa_mpjpe(sim, gt).max() < 1e-6
    # a constant offset after the first two frames of each chunk: W sees it, WA partly absorbs it
    off = gt.clone()
    off[2:100] += torch.tensor([0.1, 0.0, 0.0], dtype=torch.float64)
    w = M.w_mpjpe(off, gt)
    assert torch.allclose(w[2:100], torch.full((98,), 100.0, dtype=torch.float64), atol=1e-6)
    assert w[100:].max() < 1e-6
    # RTE: a straight 10 m walk predicted with 0.5 m constant error on half the frames after rigid fit
    root = torch.zeros(11, 3, dtype=torch.float64)
    root[:, 0] = torch.arange(11, dtype=torch.float64)
    assert float(M.rte(root @ R.T + 4.0, root)) == pytest.approx(0.0, abs=1e-6)
    bent = root.clone()
    bent[:, 2] = torch.tensor([1.0, -1.0] * 5 + [1.0], dtype=torch.float64) * 0.5
    # best rigid fit keeps the mean height offset (1/11 * 0.5); error mean then divided by 10 m
    err = (bent[:, 2] - bent[:, 2].mean()).abs().mean()
    assert float(M.rte(bent, root)) == pytest.approx(float(err) / 10 * 100, rel=1e-3)


def test_foot_sliding():
    T = 4
    gt = torch.zeros(T, 24, 3, dtype=torch.float64)
    pred = gt.clone()
    pred[:, 7, 0] = torch.arange(T, dtype=torch.float64) * 0.004  # left ankle slides 4 mm/frame
    v = M.foot_sliding(pred, gt)
    assert v.numel() == 3 * 4 and float(v.mean()) == pytest.approx(1.0)


def test_relative_errors():
    T = 3
    eye = torch.eye(3, dtype=torch.float64).expand(T, 3, 3)
    p = torch.zeros(T, 3, dtype=torch.float64)
    q = torch.tensor([2.0, 0.0, 0.0], dtype=torch.float64).expand(T, 3)
    # a common rigid motion of both people changes nothing
    A = make_transform(aa_to_matrix(torch.tensor([0.1, 0.5, -0.3], dtype=torch.float64)), torch.tensor([1.0, 2, 3.0], dtype=torch.float64))
    Ra, ta = A[:3, :3], A[:3, 3]
    te, re = M.relative_errors((p @ Ra.T + ta, Ra @ eye), (q @ Ra.T + ta, Ra @ eye), (p, eye), (q, eye))
    assert te.max() < 1e-9 and re.max() < 1e-4
    # second person 0.3 m too far and turned by 10 degrees
    Rq = rot_z(torch.tensor(math.radians(10.0), dtype=torch.float64)).expand(T, 3, 3)
    te, re = M.relative_errors((p, eye), (q * 1.15, Rq), (p, eye), (q, eye))
    assert torch.allclose(te, torch.full((T,), 0.3, dtype=torch.float64))
    assert torch.allclose(re, torch.full((T,), 10.0, dtype=torch.float64), atol=1e-4)


def test_camera_errors():
    F = 20
    g = torch.Generator().manual_seed(3)
    R = aa_to_matrix(torch.randn(F, 3, generator=g, dtype=torch.float64) * 0.2)
    t = torch.randn(F, 3, generator=g, dtype=torch.float64)
    gt = make_transform(R, t)
    # the same cameras in another world frame (similarity): zero error
    S = make_transform(aa_to_matrix(torch.tensor([0.2, 0.1, 1.0], dtype=torch.float64)), torch.tensor([5.0, 0, 1], dtype=torch.float64))
    pred = gt @ torch.linalg.inv(S)
    ate, rot = M.camera_errors(pred, gt)
    assert ate.max() < 1e-6 and rot.max() < 1e-4
    # a static GT camera and a prediction offset by 0.2 m on one axis in half the frames
    st = make_transform(torch.eye(3, dtype=torch.float64), torch.zeros(3, dtype=torch.float64)).expand(F, 4, 4)
    pr = st.clone()
    pr[10:, 0, 3] = -0.2  # camera centre +0.2 in x
    ate, rot = M.camera_errors(pr, st)
    assert float(ate.mean()) == pytest.approx(0.1)
    m = M.CameraATE()
    m.update(pr, st)
    assert float(m.compute()) == pytest.approx(0.1)


def test_best_of_n_and_alignment():
    gt = _joints(4, seed=4)
    good = gt.clone()
    bad = gt.clone()
    bad[:, 3] += 0.5
    vis = torch.tensor([1, 0, 0, 1], dtype=torch.bool)
    m = M.BestOfN()
    m.update(torch.stack([bad, good]), gt, vis)
    assert float(m.compute()) == pytest.approx(0.0, abs=1e-6)
    # degenerate point sets give finite transforms
    x = torch.zeros(5, 3, dtype=torch.float64)
    R, t, s = similarity_transform(x, x + 1.0)
    assert torch.isfinite(R).all() and torch.isfinite(t).all() and float(s) == 1.0
