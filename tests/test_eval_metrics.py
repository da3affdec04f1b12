"""Metrics on hand-computed cases: each asserts the value its protocol gives, worked out by hand."""
from __future__ import annotations

import math

import pytest
import torch

from glamr.eval import meters, metrics as M
from glamr.eval.alignment import similarity_transform
from glamr.eval.protocol import protocol_of
from glamr.geometry import aa_to_matrix, make_transform, rot_z

D = torch.float64


def _joints(T=6, J=24, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(T, J, 3, generator=g, dtype=D)


def _mean(meter, *updates):
    for args in updates:
        meter.update(*args)
    return float(meter.compute())


def test_every_metric_names_its_protocol():
    for fn in (M.mpjpe, M.pa_mpjpe, M.accel_glamr, M.accel_wham, M.g_mpjpe, M.g_pve, M.w_mpjpe, M.wa_mpjpe,
               M.rte, M.jitter, M.foot_sliding, M.relative_errors, M.camera_errors, M.best_of_n):
        p = protocol_of(fn)
        assert p.source and p.unit and p.pooling and p.centre and p.alignment and p.joints
        assert "Protocol" in fn.__doc__ and p.definition in fn.__doc__
    assert protocol_of(M.accel_glamr).unit == "mm/frame²" and protocol_of(M.accel_wham).unit == "m/s²"
    assert protocol_of(M.jitter).unit == "10 m/s³"
    for name in meters.__all__[1:]:
        assert getattr(meters, name)().protocol is protocol_of(getattr(meters, name).fn)


def test_mpjpe_centre_is_the_mean_of_the_two_hips():
    gt = _joints()
    assert M.mpjpe(gt + 5.0, gt).abs().max() < 1e-9
    # the left hip 0.1 m off: the mid-hip centre moves 0.05 m, so every joint is 0.05 m off -> 50 mm
    # (centred on joint 0 it would be 100 mm / 24 joints)
    pred = gt.clone()
    pred[:, M.HIP_JOINTS[0], 0] += 0.1
    assert torch.allclose(M.mpjpe(pred, gt), torch.full((6,), 50.0, dtype=D))
    # a non-hip joint 0.1 m off: 100 mm / 24 joints
    pred = gt.clone()
    pred[:, 15, 2] += 0.1
    assert torch.allclose(M.mpjpe(pred, gt), torch.full((6,), 100 / 24, dtype=D))
    # a similarity transform of the body is removed by PA only
    R = aa_to_matrix(torch.tensor([0.3, -0.2, 1.0], dtype=D))
    sim = 1.3 * gt @ R.T + torch.tensor([1.0, 2.0, 3.0], dtype=D)
    assert M.pa_mpjpe(sim, gt).max() < 1e-6 and M.mpjpe(sim, gt).min() > 10
    # all / visible / occluded frames: 10 mm on frames 3..5
    pred2 = gt.clone()
    pred2[3:, 5, 0] += 0.24
    vis = torch.tensor([1, 1, 1, 0, 0, 0], dtype=torch.bool)
    out = {sub: _mean(meters.MPJPE(subset=sub), (pred2, gt, vis)) for sub in ("all", "visible", "occluded")}
    assert out == pytest.approx({"all": 5.0, "visible": 0.0, "occluded": 10.0})


def test_pa_mpjpe_is_one_function_in_mm():
    from glamr.models import metrics as model_metrics

    assert model_metrics.pa_mpjpe is M.pa_mpjpe
    gt = torch.tensor([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]] * 4, dtype=D)
    # every joint collapsed onto one point: the best similarity puts it at the GT centroid, 1 m from each joint
    assert float(M.pa_mpjpe(torch.zeros_like(gt)[None], gt[None])) == pytest.approx(1000.0)


def _accel_body(T=6, a=0.0024):
    """Hips at +-0.1 m in x (mid-hip = origin); the head (joint 15) accelerates a m/frame² along x."""
    j = torch.zeros(T, 24, 3, dtype=D)
    j[:, 1, 0], j[:, 2, 0] = 0.1, -0.1
    j[:, 15, 0] = 0.5 * a * torch.arange(T, dtype=D) ** 2
    return j


def test_accel_glamr_world_frame_and_wham_camera_frame():
    moving, still = _accel_body(), _accel_body(a=0.0)
    # GLAMR: world joints, 2.4 mm/frame² on one joint of 24 -> 0.1 mm/frame² per frame triple (T-2 = 4)
    assert torch.allclose(M.accel_glamr(moving, still), torch.full((4,), 0.1, dtype=D))
    # WHAM: the same in m/s² (x 30²: 0.09), first and last of the T-2 entries dropped
    assert torch.allclose(M.accel_wham(moving, still, fps=30.0), torch.full((2,), 0.09, dtype=D))
    # a constant camera error (the predicted camera turned 180° about its optical axis), world motion exact:
    # GLAMR's world-frame accel sees nothing; WHAM's camera-frame accel sees the head's accel turned by 180°,
    # |(-a) - a| = 4.8 mm/frame² on one of 24 joints -> 0.2 mm/frame² = 0.18 m/s²
    C = rot_z(torch.tensor(math.pi, dtype=D))
    assert M.accel_glamr(moving, moving).abs().max() < 1e-12
    assert torch.allclose(M.accel_wham(moving @ C.T, moving, fps=30.0), torch.full((2,), 0.18, dtype=D))


def test_jitter_in_ten_metres_per_second_cubed():
    t = torch.arange(5, dtype=D)
    pj = torch.zeros(5, 1, 3, dtype=D)
    pj[:, 0, 0] = t**3 / 6  # third difference 1 m per frame: 27000 m/s³ = 2700 x 10 m/s³
    assert torch.allclose(M.jitter(pj, fps=30.0), torch.full((2,), 2700.0, dtype=D))


def _upright(T, seed=1):
    gt = _joints(T, seed=seed) * 0.3
    gt[..., 2] += 1.0
    R = aa_to_matrix(torch.tensor([math.pi / 2, 0.0, 0.0], dtype=D)).expand(T, 3, 3)
    return gt, R


def test_g_mpjpe_removes_yaw_and_planar_offset_keeps_height():
    T = 300
    gt, gt_R = _upright(T)
    Rz = rot_z(torch.tensor(0.7, dtype=D))
    pred, pred_R = gt @ Rz.T + torch.tensor([3.0, -2.0, 0.0], dtype=D), Rz @ gt_R
    assert M.g_mpjpe(pred, gt, pred_R, gt_R).max() < 1e-6
    up = pred + torch.tensor([0.0, 0.0, 0.05], dtype=D)
    assert torch.allclose(M.g_mpjpe(up, gt, pred_R, gt_R), torch.full((T,), 50.0, dtype=D))


def test_g_mpjpe_windows_anchor_at_frame_0_then_250i_minus_1():
    assert M.g_windows(520) == [(0, 0, 250), (249, 250, 500), (499, 500, 520)]
    T = 300
    gt, R = _upright(T)
    # a 1 m planar jump from frame 250 on: frames 250..299 are anchored at frame 249 (before the jump), so all
    # 50 of them are 1 m off -> 50 * 1000 / 300 mm (anchored at frame 250, as before, they would be 0)
    jump = gt.clone()
    jump[250:, :, 0] += 1.0
    e = M.g_mpjpe(jump, gt, R, R)
    assert e[:250].max() < 1e-6 and torch.allclose(e[250:], torch.full((50,), 1000.0, dtype=D))
    assert float(e.mean()) == pytest.approx(50 * 1000 / 300)
    # the jump from frame 249 on: frame 249 belongs to the first window (anchor 0) -> 1 m off; the second
    # window is anchored on the jumped frame 249 -> 0
    jump = gt.clone()
    jump[249:, :, 0] += 1.0
    e = M.g_mpjpe(jump, gt, R, R)
    assert float(e[249]) == pytest.approx(1000.0) and float(e.mean()) == pytest.approx(1000 / 300)
    # G-PVE takes vertices (T, V, 3) with the roots given apart
    verts = gt[:, 3:9]
    ev = M.g_pve(verts + torch.tensor([0, 0, 0.02], dtype=D), verts, gt[:, 0], gt[:, 0], R, R)
    assert torch.allclose(ev, torch.full((T,), 20.0, dtype=D))


def test_w_and_wa_mpjpe():
    T = 150
    gt = _joints(T, seed=2)
    R = rot_z(torch.tensor(1.0, dtype=D))
    sim = 2.0 * gt @ R.T + 1.0
    assert M.w_mpjpe(sim, gt).max() < 1e-6 and M.wa_mpjpe(sim, gt).max() < 1e-6
    # a constant offset after the first two frames of the first chunk: W sees all of it
    off = gt.clone()
    off[2:100] += torch.tensor([0.1, 0.0, 0.0], dtype=D)
    w = M.w_mpjpe(off, gt)
    assert torch.allclose(w[2:100], torch.full((98,), 100.0, dtype=D), atol=1e-6) and w[100:].max() < 1e-6


def _line(n, z):
    """Root trajectory along x (1 m per frame) with vertical offsets ``z`` (their sum and their moment about
    the middle frame are 0, so the rigid fit leaves them where they are)."""
    gt = torch.zeros(n, 3, dtype=D)
    gt[:, 0] = torch.arange(n, dtype=D)
    pred = gt.clone()
    pred[:, 2] = torch.tensor(z, dtype=D)
    return pred, gt


def test_rte_pools_the_frames_of_all_sequences():
    a, b = _line(3, [0.1, -0.2, 0.1]), _line(5, [0.4, -0.4, 0.0, -0.4, 0.4])
    # per frame: error / GT path length x 100: 0.1/2, 0.2/2, 0.1/2 and 0.4/4 (four times), 0
    assert torch.allclose(M.rte(*a), torch.tensor([5.0, 10.0, 5.0], dtype=D), atol=1e-9)
    assert torch.allclose(M.rte(*b), torch.tensor([10.0, 10.0, 0.0, 10.0, 10.0], dtype=D), atol=1e-9)
    # WHAM / GVHMR: all 8 frames in one mean = 60 / 8 (the mean of the two sequence means would be 7.33)
    assert _mean(meters.RTE(), a, b) == pytest.approx(7.5)
    # a rigid motion of the whole trajectory is removed
    R = rot_z(torch.tensor(1.0, dtype=D))
    assert M.rte(b[1] @ R.T + 4.0, b[1]).abs().max() < 1e-6


def test_best_of_n_takes_the_best_sample_per_frame():
    g = torch.tensor([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]] * 4, dtype=D)
    T, S = 6, 5
    gt = g.expand(T, 24, 3).clone()
    vis = torch.tensor([0, 0, 0, 0, 0, 1], dtype=torch.bool)  # frames 0..4 occluded
    # sample s is exact on frame s for s < 4 and collapsed onto a point (1000 mm, see above) elsewhere
    samples = torch.zeros(S, T, 24, 3, dtype=D)
    for s in range(4):
        samples[s, s] = gt[s]
    # per occluded frame the best sample: 0, 0, 0, 0, 1000 -> 200 mm (GLAMR); the best sample's mean would be
    # 800 mm (4 collapsed frames of 5)
    err = M.pa_mpjpe(samples, gt.expand_as(samples))
    assert torch.allclose(M.best_of_n(err, ~vis), torch.tensor([0.0, 0, 0, 0, 1000], dtype=D), atol=1e-6)
    m = meters.BestOfN()
    assert _mean(m, (samples, gt, vis)) == pytest.approx(200.0, abs=1e-6) and int(m.count) == 5
    assert float(err[:, ~vis].mean(-1).min()) == pytest.approx(800.0, abs=1e-6)


def test_non_finite_entries_are_counted_not_dropped_silently():
    T = 150
    gt = _joints(T, seed=5)
    pred = gt.clone()
    pred[50] = float("nan")
    w, wa = meters.WMPJPE(), meters.WAMPJPE()
    w.update(pred, gt)
    wa.update(pred, gt)
    # W's chunk is aligned on its first two frames: only the NaN frame is lost; WA's fit over the chunk is
    # NaN, so the whole first chunk (100 frames) is
    assert (int(w.count), int(w.skipped)) == (149, 1) and (int(wa.count), int(wa.skipped)) == (50, 100)
    rte = meters.RTE()
    rte.update(gt[:, 0] * 0, gt[:, 0] * 0)  # GT that does not move: no path length, 150 non-finite frames
    assert (int(rte.count), int(rte.skipped)) == (0, 150) and math.isnan(float(rte.compute()))


def test_foot_sliding():
    T = 4
    gt = torch.zeros(T, 24, 3, dtype=D)
    pred = gt.clone()
    pred[:, 7, 0] = torch.arange(T, dtype=D) * 0.004  # left ankle slides 4 mm/frame
    v = M.foot_sliding(pred, gt)
    assert v.numel() == 3 * 4 and float(v.mean()) == pytest.approx(1.0)


def test_relative_errors():
    T = 3
    eye = torch.eye(3, dtype=D).expand(T, 3, 3)
    p = torch.zeros(T, 3, dtype=D)
    q = torch.tensor([2.0, 0.0, 0.0], dtype=D).expand(T, 3)
    A = make_transform(aa_to_matrix(torch.tensor([0.1, 0.5, -0.3], dtype=D)), torch.tensor([1.0, 2, 3.0], dtype=D))
    Ra, ta = A[:3, :3], A[:3, 3]
    te, re = M.relative_errors((p @ Ra.T + ta, Ra @ eye), (q @ Ra.T + ta, Ra @ eye), (p, eye), (q, eye))
    assert te.max() < 1e-9 and re.max() < 1e-4
    Rq = rot_z(torch.tensor(math.radians(10.0), dtype=D)).expand(T, 3, 3)
    te, re = M.relative_errors((p, eye), (q * 1.15, Rq), (p, eye), (q, eye))
    assert torch.allclose(te, torch.full((T,), 0.3, dtype=D))
    assert torch.allclose(re, torch.full((T,), 10.0, dtype=D), atol=1e-4)


def test_camera_errors():
    F = 20
    g = torch.Generator().manual_seed(3)
    R = aa_to_matrix(torch.randn(F, 3, generator=g, dtype=D) * 0.2)
    gt = make_transform(R, torch.randn(F, 3, generator=g, dtype=D))
    S = make_transform(aa_to_matrix(torch.tensor([0.2, 0.1, 1.0], dtype=D)), torch.tensor([5.0, 0, 1], dtype=D))
    ate, rot = M.camera_errors(gt @ torch.linalg.inv(S), gt)
    assert ate.max() < 1e-6 and rot.max() < 1e-4
    st = make_transform(torch.eye(3, dtype=D), torch.zeros(3, dtype=D)).expand(F, 4, 4)
    pr = st.clone()
    pr[10:, 0, 3] = -0.2  # camera centre +0.2 in x on half the frames
    assert float(M.camera_errors(pr, st)[0].mean()) == pytest.approx(0.1)
    assert _mean(meters.CameraATE(), (pr, st)) == pytest.approx(0.1)


def test_degenerate_alignment_is_finite():
    x = torch.zeros(5, 3, dtype=D)
    R, t, s = similarity_transform(x, x + 1.0)
    assert torch.isfinite(R).all() and torch.isfinite(t).all() and float(s) == 1.0
