"""optimize.py end to end on tiny networks and tiny synthetic scenes; robustness of the fitter."""
import math
import subprocess
import sys

import numpy as np
import pytest
import torch

from conftest import REPO, compose
from glamr.eval.results import load_result
from glamr.config.optim import MethodConfig, OptimConfig, StageConfig, optim_config
from glamr.optim import FitInputs, GlobalFitter, stage_variables
from glamr.scenes.record import load_scene_dir

def optimize_cfg(tmp_path, ckpts, extra=(), synthetic=True):
    small = ["dataset.num_sequences=2", "dataset.seconds=[3.0,5.0]", "dataset.people=[2,2]"] if synthetic else []
    return compose("optimize", [
        f"infiller_ckpt={ckpts[0]}", f"traj_pred_ckpt={ckpts[1]}", "optim=fast", "progress=false", *small,
        f"results_dir={tmp_path}/results", *extra], output_dir=tmp_path)


def test_optimize_runs_every_method_writes_results_and_skips_on_rerun(tmp_path, tiny_ckpts):
    from glamr.optimize import optimize

    cfg = optimize_cfg(tmp_path, tiny_ckpts, ["dataset.num_sequences=1"])
    summary = optimize(cfg)
    methods = list(cfg.run)
    assert summary["optimized"] == len(methods) and summary["skipped"] == 0
    rep = summary["report"]
    assert set(rep["methods"]) == set(methods)
    for m in methods:
        assert rep["methods"][m]["summary"]["G-MPJPE"] is not None
    scene_dir = next((tmp_path / "cache" / "scenes").iterdir())
    scenes = load_scene_dir(scene_dir)
    for sc in scenes:
        res = load_result(tmp_path / "results" / "glamr" / f"{sc.name}.npz", sc)  # validates shapes and finiteness
        assert res.meta["losses"]["main"]["total"], "loss curves are saved"
        assert len(res.meta["losses"]["main"]["total"]) == 50
        assert np.isfinite(res.T_w2c).all()
    assert (tmp_path / "results" / "metrics.md").is_file()
    again = optimize(cfg)
    assert again["optimized"] == 0 and again["skipped"] == len(methods)


def test_shards_split_the_sequences(tmp_path, tiny_ckpts):
    from glamr.optimize import optimize

    a = optimize(optimize_cfg(tmp_path, tiny_ckpts, ["run=[cam_only]", "shard.count=2", "shard.index=0"]))
    b = optimize(optimize_cfg(tmp_path, tiny_ckpts, ["run=[cam_only]", "shard.count=2", "shard.index=1"]))
    assert a["optimized"] == 1 and b["optimized"] == 1
    assert len(list((tmp_path / "results" / "cam_only").glob("*.npz"))) == 2


def test_missing_checkpoint_is_one_line_exit_2(tmp_path):
    r = subprocess.run([sys.executable, "optimize.py", f"infiller_ckpt={tmp_path}/none.ckpt",
                        f"paths.log_dir={tmp_path}", f"paths.cache_dir={tmp_path}/c", "hydra.run.dir=" + str(tmp_path)],
                       cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and "infiller_ckpt" in lines[0] and "train.py model=infiller" in lines[0]


def test_bad_stage_weight_names_the_key(tmp_path, tiny_ckpts):
    from hydra.errors import HydraException

    with pytest.raises(HydraException, match="l3d"):
        optimize_cfg(tmp_path, tiny_ckpts, ["optim.stages.main.weights.l3d=1"])
    with pytest.raises(ValueError, match=r"optim.stages.main.vars: unknown \['cameras'\]"):
        optim_config(compose("optimize", ["optim.stages.main.vars=[cameras]"]).optim)
    with pytest.raises(ValueError, match="optim.stages.warmup.solo_vars.*trajectory"):
        optim_config(compose("optimize", ["optim.stages.warmup.solo_vars=[trajectory]"]).optim)


def robustness_scene(tmp_path, tiny_ckpts):
    """The synthetic scene with an all-occluded person, a one-frame track, NaN keypoints, zero confidence."""
    from glamr.scenes.datasets import load_dataset

    cfg = optimize_cfg(tmp_path, tiny_ckpts, ["dataset.num_sequences=1", "dataset.people=[3,3]"])
    sc = load_dataset(cfg.dataset, cfg.body, None)[0]
    p0, p1, p2 = sc.persons
    p1.vis[:] = False  # never visible
    keep = slice(0, 1)  # a single-frame track
    for k in ("frames", "bbox", "vis", "est_body_pose", "est_root_orient", "est_trans", "kp2d",
              "gt_body_pose", "gt_root_orient", "gt_trans", "gt_joints"):
        setattr(p2, k, getattr(p2, k)[keep])
    p2.vis[:] = True
    vis_idx = np.flatnonzero(p0.vis)
    p0.kp2d[vis_idx[:5], :, :2] = np.nan
    p0.kp2d[vis_idx[5:10], :, 2] = 0.0
    return cfg, sc


def test_degenerate_tracks_are_reported_and_results_stay_finite(tmp_path, tiny_ckpts):
    from glamr.body import build_body_model
    from glamr.optim.pipeline import Networks, optimize_scene
    from glamr.optimize import load_network

    cfg, sc = robustness_scene(tmp_path, tiny_ckpts)
    inf, traj = load_network(cfg, "infiller_ckpt"), load_network(cfg, "traj_pred_ckpt")
    optim = OptimConfig(stages={"main": StageConfig(iters=10)})
    nets = Networks(build_body_model(cfg.body), inf, traj)
    kw = dict(name="glamr", num_samples=0, seed=0, progress=False)
    res, info = optimize_scene(sc, nets, MethodConfig(), optim, min_visible=1, **kw)
    assert [e["person"] for e in info["excluded"]] == [1]
    f0, f2 = sc.persons[0].frames, sc.persons[2].frames
    assert np.isfinite(res.joints[0, f0]).all() and np.isfinite(res.joints[2, f2]).all()
    assert np.isnan(res.joints[1]).all()  # left out cleanly
    assert np.isfinite(res.T_w2c).all()
    # a larger minimum leaves the single-frame person out too
    _, info2 = optimize_scene(sc, nets, MethodConfig(), optim, min_visible=5, **kw)
    assert sorted(e["person"] for e in info2["excluded"]) == [1, 2]


def tiny_inputs(P=1, F=20):
    g = torch.Generator().manual_seed(0)
    psi = torch.zeros(P, F, 10)
    psi[..., 1] = 0.04
    psi[..., 2] = 0.9
    psi[..., 4] = 1.0
    psi[..., 7] = 1.0
    T = torch.eye(4).expand(F, 4, 4).clone()
    T[:, 2, 3] = -5.0
    return FitInputs(K=torch.tensor([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]]),
                     exists=torch.ones(P, F, dtype=torch.bool), vis=torch.ones(P, F, dtype=torch.bool),
                     psi_hat=psi, body_joints=torch.randn(P, F, 24, 3, generator=g) * 0.3, j0=torch.zeros(P, 3),
                     kp2d=torch.cat([torch.rand(P, F, 24, 2, generator=g) * 400, torch.ones(P, F, 24, 1)], -1),
                     est_c_pelvis=torch.randn(P, F, 3, generator=g) + torch.tensor([0, 0, 5.0]),
                     est_c_R=torch.eye(3).expand(P, F, 3, 3).clone(), T_c2w_init=T)


def test_non_finite_loss_stops_the_stage_and_keeps_the_last_finite_state(monkeypatch):
    import glamr.optim.fitter as fitter_mod

    f = GlobalFitter(tiny_inputs(), OptimConfig(), progress=False)
    calls = {"n": 0}
    real = fitter_mod.camera_smoothness

    def flaky(*a, **k):
        calls["n"] += 1
        v = real(*a, **k)
        return v * float("nan") if calls["n"] == 6 else v

    monkeypatch.setattr(fitter_mod, "camera_smoothness", flaky)
    res = f.run({"s": StageConfig(lr=1e-2, iters=20)})
    assert "cam" in res.stopped["s"] and "iteration 5" in res.stopped["s"]
    assert len(res.losses["s"]["total"]) == 5
    assert torch.isfinite(res.joints).all() and torch.isfinite(res.T_w2c).all()


def test_solo_vars_apply_when_no_two_people_are_seen_together():
    """The default first stage moves only the camera unless two people are visible in the same frame."""
    st = StageConfig(solo_vars=["camera"], lr=1e-2, iters=30)
    assert stage_variables(st, False) == ("camera",) and stage_variables(st, True) == ("traj", "camera")
    assert stage_variables(StageConfig(), False) == ("traj", "camera")
    apart = tiny_inputs(P=2, F=20)
    apart.vis[0, 10:] = False
    apart.vis[1, :10] = False  # two people, never visible in the same frame
    for x, traj_moves in ((tiny_inputs(P=1), False), (apart, False), (tiny_inputs(P=2), True)):
        f = GlobalFitter(x, OptimConfig(), progress=False)
        cam0 = f.cam_pos.detach().clone()
        res = f.run({"warmup": st})
        assert (f.d_psi.detach().abs().max() > 0) == traj_moves
        assert not torch.allclose(f.cam_pos.detach(), cam0)
        assert res.losses["warmup"]["total"][-1] < res.losses["warmup"]["total"][0]
    default = optim_config(compose("optimize", []).optim)
    assert default.stages["warmup"].solo_vars == ["camera"] and default.stages["main"].solo_vars is None


def test_fitter_reduces_the_loss_and_is_vectorised_over_people():
    f = GlobalFitter(tiny_inputs(P=2, F=30), OptimConfig(), progress=False)
    res = f.run({"s": StageConfig(lr=1e-2, iters=60)})
    curve = res.losses["s"]["total"]
    assert curve[-1] < curve[0]
    assert res.joints.shape == (2, 30, 24, 3) and res.T_w2c.shape == (30, 4, 4)
    assert max(res.losses["s"]["pen"]) >= 0.0


def test_optimize_on_3dpw_format(tmp_path, tiny_ckpts):
    """optimize.py dataset=3dpw on pickles in 3DPW's real format (written by the scenes tests' helper)."""
    from test_scenes_pw3d import _write_3dpw

    from glamr.optimize import optimize

    syn = compose("evaluate", ["estimator@dataset.estimator=clean", "dataset.track_span=scene", "results=x"],
                  output_dir=tmp_path / "syn")  # whole-motion tracks (the 3DPW writer needs every frame)
    _write_3dpw(tmp_path / "3dpw", syn)
    cfg = optimize_cfg(tmp_path, tiny_ckpts, ["dataset=3dpw", f"dataset.root={tmp_path}/3dpw", "dataset.image_size=[1280,720]",
                                              "run=[glamr,no_opt]"], synthetic=False)
    summary = optimize(cfg)
    assert summary["optimized"] == 2
    rep = summary["report"]["methods"]
    for m in ("glamr", "no_opt"):
        assert rep[m]["summary"]["PA-MPJPE"] is not None and rep[m]["summary"]["Rel. trans."] is not None


def test_optimize_on_dynamic_h36m_format(tmp_path, tiny_ckpts):
    from test_scenes_h36m import _write_h36m

    from glamr.optimize import optimize

    _write_h36m(tmp_path / "h36m", T50=600, smpl=True)
    cfg = optimize_cfg(tmp_path, tiny_ckpts, ["dataset=dynamic_h36m", f"dataset.root={tmp_path}/h36m",
                                              "dataset.subjects=[S9]", "optim=h36m", "run=[glamr,cam_only]",
                                              "optim.stages.warmup.iters=10", "optim.stages.main.iters=10"], synthetic=False)
    summary = optimize(cfg)
    assert summary["optimized"] == 2
    for m in ("glamr", "cam_only"):
        assert summary["report"]["methods"][m]["summary"]["G-MPJPE"] is not None


def test_pose_smoothing_reduces_jitter_and_leaves_occluded_frames():
    from glamr.geometry import smooth_rotations as smooth_pose

    g = torch.Generator().manual_seed(0)
    T = 90
    t = torch.arange(T, dtype=torch.float64) / 30.0
    clean = torch.zeros(T, 23, 3, dtype=torch.float64)
    clean[:, :, 0] = 0.6 * torch.sin(2 * torch.pi * 1.0 * t)[:, None]  # a 1 Hz swing on every joint
    noisy = clean + 0.08 * torch.randn(T, 23, 3, generator=g, dtype=torch.float64)
    vis = torch.ones(T, dtype=torch.bool)
    vis[40:50] = False
    noisy[~vis] = 7.0  # whatever an occluded frame holds is kept and never averaged in
    out = smooth_pose(noisy, vis, 1.0)
    err = lambda x: (x[vis] - clean[vis]).norm(dim=-1).mean()  # noqa: E731
    assert err(out) < 0.6 * err(noisy)
    assert torch.equal(out[~vis], noisy[~vis])
    assert torch.equal(smooth_pose(noisy, vis, 0.0), noisy)
    # rotations near pi (sign flips of the quaternion) do not average to garbage
    flip = torch.zeros(T, 1, 3, dtype=torch.float64)
    flip[:, 0, 2] = torch.pi - 0.01 + 0.02 * (torch.arange(T) % 2)
    sm = smooth_pose(flip, torch.ones(T, dtype=torch.bool), 1.0)
    assert (sm.norm(dim=-1) > torch.pi - 0.05).all()
    # ... also across gaps, whose frames hold zeros: the camera-frame root R~ is ~pi from the identity, and
    # chaining quaternion signs through the gaps' identity rotations would average q with -q
    every_other = torch.arange(T) % 2 == 0
    away = torch.zeros(T, 1, 3, dtype=torch.float64)
    away[:, 0, 2] = torch.where(torch.arange(T) % 4 == 0, torch.pi - 0.03, -(torch.pi - 0.03))  # 0.06 rad apart
    away[~every_other] = 0.0
    sm = smooth_pose(away, every_other, 2.0)
    assert (sm[every_other].norm(dim=-1) > torch.pi - 0.1).all() and torch.equal(sm[~every_other], away[~every_other])


def test_trajectory_prediction_runs_at_30_fps_whatever_the_video_rate(monkeypatch):
    """A clip at 15 fps is predicted at 30 fps and brought back: the same walk covers the same ground."""
    import glamr.models.traj_infer as TI
    from glamr.geometry import aa_to_matrix, ego_to_global, global_to_ego

    real = TI.predict_trajectory

    def fake_predict(model, body_pose, betas=None, num_samples=1, *, mean=False, generator=None, seed=None,
                     fps=None):
        T = body_pose.shape[0]  # 1 m/s straight ahead while turning 0.3 rad/s, at 30 fps per frame
        t = torch.arange(T, dtype=torch.float64) / 30.0
        heading = 0.3 * t
        pos = torch.stack([torch.sin(heading) / 0.3, (1 - torch.cos(heading)) / 0.3, torch.full_like(t, 0.9)], -1)
        R = aa_to_matrix(torch.stack([torch.zeros_like(t), torch.zeros_like(t), heading], -1))
        return {"psi": global_to_ego(pos, R)[None].to(body_pose.dtype)}

    monkeypatch.setattr(TI, "predict_trajectory", fake_predict)  # the 30 fps prediction inside
    pose = torch.zeros(61, 23, 3)
    at30 = fake_predict(None, torch.zeros(121, 23, 3))["psi"][0]
    at15 = real(None, pose, torch.zeros(4), mean=True, fps=15.0)["psi"][0]
    assert at15.shape == (61, 10)
    p30, _ = ego_to_global(at30.double())
    p15, _ = ego_to_global(at15.double())
    torch.testing.assert_close(p15, p30[::2], atol=1e-4, rtol=0)  # 4 s of walking either way


def test_observed_root_follows_the_camera_on_visible_frames_and_fades_in_gaps():
    import roma

    from glamr.optim.readout import observed_root

    g = torch.Generator().manual_seed(3)
    T = 40
    root_R = roma.rotvec_to_rotmat(0.3 * torch.randn(T, 3, generator=g, dtype=torch.float64))
    T_c2w = torch.eye(4, dtype=torch.float64).repeat(T, 1, 1)
    T_c2w[:, :3, :3] = roma.rotvec_to_rotmat(0.2 * torch.randn(T, 3, generator=g, dtype=torch.float64))
    c_R = roma.rotvec_to_rotmat(0.5 * torch.randn(T, 3, generator=g, dtype=torch.float64))
    vis = torch.ones(T, dtype=torch.bool)
    vis[20:] = False
    out = observed_root(root_R, T_c2w, c_R, vis, 5.0, 0.0)
    assert torch.allclose(out[:20], T_c2w[:20, :3, :3] @ c_R[:20], atol=1e-9)
    # past the last visible frame the last correction fades: exp(-d / 5) of its angle
    last = roma.rotmat_geodesic_distance(T_c2w[19, :3, :3] @ c_R[19], root_R[19])
    for d in (1, 5, 15):
        ang = roma.rotmat_geodesic_distance(out[19 + d], root_R[19 + d])
        assert torch.isclose(ang, last * math.exp(-d / 5.0), atol=1e-6)
    assert torch.equal(observed_root(root_R, T_c2w, c_R, torch.zeros(T, dtype=torch.bool), 15.0, 0.0), root_R)
    # sigma smooths the correction: a constant one passes unchanged, frame-to-frame noise in it shrinks
    fix = roma.rotvec_to_rotmat(torch.tensor([0.0, 0.0, 0.4], dtype=torch.float64))
    c_const = T_c2w[:, :3, :3].transpose(-1, -2) @ fix @ root_R
    out = observed_root(root_R, T_c2w, c_const, vis, 15.0, 3.0)
    assert torch.allclose(out[:20], fix @ root_R[:20], atol=1e-6)
    jitter = roma.rotvec_to_rotmat(0.05 * torch.randn(T, 3, generator=g, dtype=torch.float64))
    noisy = c_const @ jitter
    raw = observed_root(root_R, T_c2w, noisy, vis, 15.0, 0.0)
    smooth = observed_root(root_R, T_c2w, noisy, vis, 15.0, 3.0)
    err = lambda R: roma.rotmat_geodesic_distance(R[:20], fix @ root_R[:20]).mean()  # noqa: E731
    assert err(smooth) < 0.6 * err(raw)


def test_observed_root_fades_each_side_of_a_gap_between_two_sightings():
    """Inside a gap each half fades the correction of its own side (nearest sighting)."""
    import roma

    from glamr.optim.readout import observed_root

    T = 30
    root_R = torch.eye(3, dtype=torch.float64).repeat(T, 1, 1)
    T_c2w = torch.eye(4, dtype=torch.float64).repeat(T, 1, 1)
    yaw = lambda a: roma.rotvec_to_rotmat(torch.tensor([0.0, 0.0, a], dtype=torch.float64))  # noqa: E731
    c_R = torch.stack([yaw(0.2) if t < 10 else yaw(0.6) for t in range(T)])
    vis = torch.zeros(T, dtype=torch.bool)
    vis[:10] = True
    vis[20:25] = True  # seen on 0-9 and 20-24, a gap 10-19 between, unseen after 24
    faded = roma.rotmat_to_rotvec(observed_root(root_R, T_c2w, c_R, vis, 5.0, 0.0))[:, 2]
    assert torch.allclose(faded[:10], torch.full((10,), 0.2, dtype=torch.float64), atol=1e-9)
    assert torch.isclose(faded[14], torch.tensor(0.2 * math.exp(-1.0), dtype=torch.float64), atol=1e-9)
    assert torch.isclose(faded[15], torch.tensor(0.6 * math.exp(-1.0), dtype=torch.float64), atol=1e-9)
    assert torch.isclose(faded[27], torch.tensor(0.6 * math.exp(-3 / 5.0), dtype=torch.float64), atol=1e-9)


@pytest.mark.parametrize("override,key", [("optim.observed_root_fade=-3", "optim.observed_root_fade"),
                                          ("optim.root_smooth_sigma=-1", "optim.root_smooth_sigma"),
                                          ("optim.occluded_step_context=-1", "optim.occluded_step_context"),
                                          ("optim.unseen_turn_trust=2", "optim.unseen_turn_trust"),
                                          ("optim.camera_gaps=hold", "optim.camera_gaps"),
                                          ("optim.camera_init=mean", "optim.camera_init"),
                                          ("optim.stages.main.iters=-1", "optim.stages.main.iters"),
                                          ("optim.stages.warmup.iters=-5", "optim.stages.warmup.iters")])
def test_bad_optim_settings_are_one_line(override, key):
    cfg = compose("optimize", [override])
    with pytest.raises(ValueError, match=key) as e:
        optim_config(cfg.optim)
    assert "\n" not in str(e.value)
    o = optim_config(compose("optimize", []).optim)
    assert o.root_smooth_sigma == 2.0 and o.observed_root_fade is None and list(o.stages) == ["warmup", "main", "common"]


def test_negative_iterations_on_the_command_line_are_one_line_exit_2(tmp_path):
    r = subprocess.run([sys.executable, "optimize.py", "optim.stages.main.iters=-1", f"paths.log_dir={tmp_path}",
                        f"paths.cache_dir={tmp_path}/c", "hydra.run.dir=" + str(tmp_path), "run=[cam_only]"],
                       cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and "optim.stages.main.iters=-1" in lines[0]


def _following_camera_world(F=60, speed=0.04):
    """One person walking +y at ``speed`` m/frame, a camera 6 m behind following; returns the pieces."""
    from glamr.geometry import global_to_ego, invert, make_transform, project

    g = torch.Generator().manual_seed(3)
    c, s = math.cos(math.pi), math.sin(math.pi)
    up_facing_y = torch.tensor([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]) @ torch.tensor([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    R = up_facing_y.expand(1, F, 3, 3).clone()  # stood up (body y -> world z), facing +y
    trans = torch.zeros(1, F, 3)
    trans[..., 1], trans[..., 2] = torch.arange(F) * speed, 0.9
    psi = global_to_ego(trans, R)
    bj = torch.randn(1, F, 24, 3, generator=g).mul(0.3).expand(1, F, 24, 3).clone()
    bj[:, :, 0] = 0.0
    bj[:, 1:] = bj[:, :1]
    joints = torch.einsum("pfij,pfkj->pfki", R, bj) + trans[:, :, None]
    R_c2w = torch.tensor([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]).expand(F, 3, 3)
    T_c2w = make_transform(R_c2w, trans[0] + torch.tensor([0.0, -6.0, 0.8]))
    T_w2c = invert(T_c2w)
    K = torch.tensor([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    jc = torch.einsum("fij,pfkj->pfki", T_w2c[:, :3, :3], joints) + T_w2c[None, :, None, :3, 3]
    kp = torch.cat([project(jc, K), torch.ones(1, F, 24, 1)], -1)
    c_R = T_w2c[None, :, :3, :3] @ R
    return dict(psi=psi, trans=trans, R=R, bj=bj, K=K, kp=kp, c_R=c_R, c_pelvis=jc[:, :, 0], T_c2w=T_c2w)


@pytest.mark.parametrize("measured", [True, False])
def test_measured_camera_motion_moves_a_lone_person_off_a_wrong_prediction(measured):
    """One person: without a camera cue the result is the predictor's trajectory (here: standing, turning);
    with the cameras' measured frame-to-frame motion (term vo) it follows the true walk."""
    from glamr.geometry import invert
    from glamr.optim.camera_init import chain_cameras, implied_cameras, init_cameras, pose_matrix
    from glamr.geometry import ego_to_global
    from glamr.optim.initialise import observed_psi

    F = 60
    w = _following_camera_world(F)
    psi_hat = w["psi"].clone()
    psi_hat[:, 1:, :2] = 0.0  # the predictor says: standing still ...
    psi_hat[:, 1:, 3] = 0.01  # ... and turning 34 degrees
    trans0, R0 = ego_to_global(psi_hat)
    vis = torch.ones(1, F, dtype=torch.bool)
    T_c2w = init_cameras(implied_cameras(pose_matrix(R0, trans0), pose_matrix(w["c_R"], w["c_pelvis"])), vis, "copy")
    cam_rel = cam_rel_w = psi_init = None
    if measured:
        cam_rel = invert(w["T_c2w"][1:]) @ w["T_c2w"][:-1]
        cam_rel_w = torch.ones(F - 1)
        T_c2w = chain_cameras(T_c2w, cam_rel, cam_rel_w, 0)
        pad = dict(c_R=w["c_R"], c_pelvis=w["c_pelvis"], j0=torch.zeros(1, 3), vis=vis, exists=vis, psi=psi_hat)
        psi_init = observed_psi(pad, T_c2w)
    x = FitInputs(K=w["K"], exists=vis, vis=vis, psi_hat=psi_hat, body_joints=w["bj"], j0=torch.zeros(1, 3),
                  kp2d=w["kp"], est_c_pelvis=w["c_pelvis"], est_c_R=w["c_R"], T_c2w_init=T_c2w,
                  cam_rel=cam_rel, cam_rel_w=cam_rel_w, psi_init=psi_init)
    assert x.shared_view == measured  # a measured camera ties the trajectory to the world
    optim = optim_config(compose("optimize", []).optim)
    assert all(st.weights.vo > 0 for st in optim.stages.values())
    res = GlobalFitter(x, optim, progress=False).run(optim.stages)
    walked = float(res.trans[0, -1, 1] - res.trans[0, 0, 1])
    true = float(w["trans"][0, -1, 1] - w["trans"][0, 0, 1])  # 2.36 m
    rel = w["R"][0, -1].T @ res.root_R[0, -1]  # orientation error at the last frame
    heading = math.degrees(math.acos(max(-1.0, min(1.0, (float(torch.trace(rel)) - 1) / 2))))
    if measured:
        assert abs(walked - true) < 0.1 * true and abs(heading) < 3.0
        assert res.losses["main"]["vo"][-1] > 0
    else:
        assert walked < 0.5 * true and heading > 15.0


@pytest.mark.parametrize("place_step_scale", [1.0, 0.05])
def test_a_misplaced_person_is_moved_as_a_whole(place_step_scale):
    """The prediction is right but placed 1 m off (its first-frame dx, the person's position in the world):
    with the cameras known, the fit moves the whole trajectory back. With the first frame's step scaled
    down like a velocity (0.05, the old behaviour) it can only bend the trajectory towards the data."""
    import dataclasses

    F = 60
    w = _following_camera_world(F)
    psi_hat = w["psi"].clone()
    psi_hat[:, 0, 0] += 1.0
    vis = torch.ones(1, F, dtype=torch.bool)
    x = FitInputs(K=w["K"], exists=vis, vis=vis, psi_hat=psi_hat, body_joints=w["bj"], j0=torch.zeros(1, 3),
                  kp2d=w["kp"], est_c_pelvis=w["c_pelvis"], est_c_R=w["c_R"], T_c2w_init=w["T_c2w"])
    optim = optim_config(compose("optimize", []).optim)
    assert optim.place_step_scale == 1.0  # the default
    stages = {k: dataclasses.replace(st, vars=["traj"], solo_vars=None)  # cameras held; the data-fitting stages
              for k, st in optim.stages.items() if k != "common"}
    optim = dataclasses.replace(optim, place_step_scale=place_step_scale, stages=stages)
    res = GlobalFitter(x, optim, progress=False).run(optim.stages)
    err = (res.trans[0] - w["trans"][0]).norm(dim=-1)
    if place_step_scale == 1.0:
        assert float(err.max()) < 0.1 and float(err.mean()) < 0.03  # 8 cm at the start, 8 mm on average
    else:
        assert float(err[0]) > 0.5 and float(err.mean()) > 0.1  # 0.92 m at the start, 0.25 m on average


def test_only_a_tracks_first_frame_steps_like_a_position():
    """A track with a hole: the entry after the hole is a step from the frame before it, so it keeps the
    velocity step scale; only the first existing frame takes place_step_scale."""
    x = tiny_inputs(P=2, F=20)
    x.exists[0, :3] = False  # person 0 starts at frame 3
    x.exists[0, 8:11] = False  # and has a hole 8-10
    f = GlobalFitter(x, OptimConfig(place_step_scale=1.0), progress=False)
    first = f.psi_scale[..., 0] == 1.0
    assert first[0].nonzero().flatten().tolist() == [3] and first[1].nonzero().flatten().tolist() == [0]
    assert float(f.psi_scale[0, 11, 0]) == pytest.approx(0.05) and float(f.psi_scale[0, 3, 3]) == 1.0


def test_optimize_from_python_with_the_composed_config_is_the_cli_result(tmp_path, tiny_ckpts):
    """``optimize_from_config`` with only the composed config gives exactly what ``python optimize.py`` wrote."""
    from glamr.body import build_body_model
    from glamr.optim.pipeline import Networks, optimize_from_config
    from glamr.optimize import load_network
    from glamr.scenes.datasets import load_dataset

    ov = [f"infiller_ckpt={tiny_ckpts[0]}", f"traj_pred_ckpt={tiny_ckpts[1]}", "optim=fast", "progress=false",
          "dataset.num_sequences=1", "dataset.seconds=[3.0,4.0]", "dataset.people=[2,2]", "run=[glamr]",
          "evaluate=false", f"results_dir={tmp_path}/results"]
    paths = [f"paths.output_dir={tmp_path}", f"paths.log_dir={tmp_path}", f"paths.cache_dir={tmp_path}/cache"]
    r = subprocess.run([sys.executable, "optimize.py", *ov, *paths, f"hydra.run.dir={tmp_path}/hydra"], cwd=REPO,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    cfg = compose("optimize", ov, output_dir=tmp_path)
    sc = load_dataset(cfg.dataset, cfg.body, None)[0]
    nets = Networks(build_body_model(cfg.body), load_network(cfg, "infiller_ckpt"), load_network(cfg, "traj_pred_ckpt"))
    res, _ = optimize_from_config(sc, nets, cfg, "glamr")
    cli = load_result(tmp_path / "results" / "glamr" / f"{sc.name}.npz", sc)
    for key in ("joints", "trans", "root_orient", "body_pose", "betas", "T_w2c"):
        assert np.array_equal(getattr(res, key), getattr(cli, key), equal_nan=True), key
    assert len(cli.meta["losses"]["main"]["total"]) == 50  # optim=fast: the CLI ran the fit


def test_the_observed_start_sits_on_the_observations_and_bridges_gaps():
    """observed_psi: a track that starts at frame 3, whose prior is placed 2 m and 30 degrees off the
    observations, with a gap (frames 20-29) and an unseen tail: on visible frames the start is the
    observation (the first frame's placement included); across the gap and the tail the prior's motion
    continues from the observed ends without a jump."""
    from glamr.geometry import aa_to_matrix, ego_to_global, global_to_ego, make_transform, rot_z
    from glamr.optim.initialise import observed_psi

    F, lo = 50, 3
    t = torch.arange(F - lo, dtype=torch.float32)
    walk = torch.stack([0.03 * t, 0.01 * t, torch.full_like(t, 0.9)], -1)  # 1.0 m/s, a slight curve
    R_true = rot_z(0.002 * t) @ aa_to_matrix(torch.tensor([0.05, 0.0, 0.0])).expand(F - lo, 3, 3)
    off = rot_z(torch.tensor(math.radians(30.0)))
    prior_trans = walk @ off.T + torch.tensor([2.0, -1.0, 0.0])
    prior_R = off @ R_true
    psi = torch.zeros(1, F, 10)
    psi[..., 4], psi[..., 7] = 1.0, 1.0
    psi[0, lo:] = global_to_ego(prior_trans, prior_R)
    exists = torch.zeros(1, F, dtype=torch.bool)
    exists[0, lo:] = True
    vis = exists.clone()
    vis[0, 20:30] = False
    vis[0, 40:] = False
    T_c2w = make_transform(torch.eye(3), torch.tensor([0.0, -5.0, 1.5])).expand(F, 4, 4).clone()
    T_w2c = torch.linalg.inv(T_c2w)
    full_trans = torch.zeros(F, 3)
    full_R = torch.eye(3).expand(F, 3, 3).clone()
    full_trans[lo:], full_R[lo:] = walk, R_true
    c_pelvis = (T_w2c[:, :3, :3] @ full_trans[..., None]).squeeze(-1) + T_w2c[:, :3, 3]
    c_R = T_w2c[:, :3, :3] @ full_R
    x = dict(c_R=c_R[None], c_pelvis=c_pelvis[None], j0=torch.zeros(1, 3), vis=vis, exists=exists, psi=psi)
    trans, R = ego_to_global(observed_psi(x, T_c2w))
    v = vis[0]
    assert torch.allclose(trans[0, v], full_trans[v], atol=1e-4)  # visible frames: on the observations
    assert torch.allclose(R[0, v], full_R[v], atol=1e-4)
    steps = (trans[0, lo + 1:, :2] - trans[0, lo:-1, :2]).norm(dim=-1)
    assert steps.max() < 0.04  # no jump anywhere: the gap and the tail continue the 3.2 cm/frame walk
    assert torch.allclose(trans[0, 20:30], full_trans[20:30], atol=1e-3)  # the prior's motion = the truth's here
    assert torch.allclose(trans[0, 40:], full_trans[40:], atol=1e-3)


def test_the_observed_start_smooths_the_per_frame_depth_error_away():
    """observed_psi with optim.observed_smooth_sigma: a walker seen with a ±0.3 m depth error alternating
    from frame to frame (what a per-frame estimate's depth does to the world path) starts on the noisy
    observations without smoothing and within a few cm of the true path with it; frames that are not visible
    neither feed nor lose the smoothing (the gap is still bridged without a jump)."""
    from glamr.geometry import ego_to_global, global_to_ego, make_transform
    from glamr.optim.initialise import observed_psi

    F = 90
    t = torch.arange(F, dtype=torch.float32)
    walk = torch.stack([0.04 * t, torch.zeros_like(t), torch.full_like(t, 0.9)], -1)  # 1.2 m/s along x
    psi = global_to_ego(walk, torch.eye(3).expand(F, 3, 3))[None]
    exists = torch.ones(1, F, dtype=torch.bool)
    vis = exists.clone()
    vis[0, 40:55] = False
    # the camera 6 m away looks along world +y (its optical axis, camera z): depth error moves along y
    R_c2w = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    T_c2w = make_transform(R_c2w, torch.tensor([2.0, -6.0, 1.0])).expand(F, 4, 4).clone()
    T_w2c = torch.linalg.inv(T_c2w)
    c_pelvis = (T_w2c[:, :3, :3] @ walk[..., None]).squeeze(-1) + T_w2c[:, :3, 3]
    c_pelvis[:, 2] += 0.3 * (1 - 2 * (t % 2))  # +-0.3 m along the optical axis, alternating
    c_R = T_w2c[:, :3, :3].clone()
    x = dict(c_R=c_R[None], c_pelvis=c_pelvis[None], j0=torch.zeros(1, 3), vis=vis, exists=exists, psi=psi)
    v = vis[0]
    raw, _ = ego_to_global(observed_psi(x, T_c2w))
    assert torch.allclose((raw[0, v] - walk[v])[:, 1].abs(), torch.full((int(v.sum()),), 0.3), atol=1e-4)
    smooth, _ = ego_to_global(observed_psi(x, T_c2w, sigma=8.0))
    err = (smooth[0, v] - walk[v]).norm(dim=-1)
    assert float(err.max()) < 0.06 and float(err.mean()) < 0.03
    steps = (smooth[0, 1:, :2] - smooth[0, :-1, :2]).norm(dim=-1)
    assert float(steps.max()) < 0.06  # across the gap too: no jump


def test_occluded_steps_bridge_the_gap_from_the_steps_around_it():
    """A walker whose infilled poses read as standing in a gap: the steps there blend from the mean step before
    the gap into the mean after it; a gap at the track's end holds the last side; frame 0 and seen frames stay."""
    from glamr.optim.prepare import bridge_occluded_steps

    T = 40
    psi = torch.zeros(T, 10)
    psi[:, 1] = 0.04  # walking 0.04 m per frame forward ...
    psi[19:, 1] = 0.06  # ... then 0.06 from the gap's end on
    psi[0, :2] = torch.tensor([3.0, 4.0])  # the placement
    vis = torch.ones(T, dtype=torch.bool)
    vis[10:19] = False  # a 9-frame gap
    vis[35:] = False  # the track's end
    pred = psi.clone()
    pred[10:19, :2] = 0.0  # the predictor read the infilled poses as standing
    pred[35:, :2] = 0.0
    out = bridge_occluded_steps(pred, vis, context=5)
    assert torch.equal(out[vis], pred[vis]) and torch.equal(out[0], pred[0])
    assert torch.allclose(out[10:19, 1], 0.04 + (0.06 - 0.04) * torch.arange(1, 10) / 10.0)
    assert torch.allclose(out[10:19, 0], torch.zeros(9))
    assert torch.allclose(out[35:, 1], torch.full((5,), 0.06))
    assert torch.equal(out[:, 2:], pred[:, 2:])  # height, heading change and tilt stay the predictor's
    assert torch.equal(bridge_occluded_steps(pred, torch.zeros(T, dtype=torch.bool), 5), pred)


def test_occluded_step_context_reaches_the_prepared_prior(tmp_path, tiny_ckpts, monkeypatch):
    """optim.occluded_step_context through the composed config: the predicted steps of the scene's occluded
    frames are bridged in the batch stage 5 fits; 0 keeps the predictor's."""
    import glamr.models.traj_pred as tp
    from glamr.body import build_body_model
    from glamr.config.optim import method_config
    from glamr.optim.pipeline import Networks
    from glamr.optim.prepare import prepare_scene
    from glamr.optimize import load_network
    from glamr.scenes.datasets import load_dataset

    def reads_standing(model, body_pose, **kw):  # a walk read as standing on the infilled frames 20-49
        psi = torch.zeros(body_pose.shape[0], 10)
        psi[1:, 1] = 0.04
        psi[20:50, 1] = 0.0
        psi[:, 4], psi[:, 7] = 1.0, 1.0
        return {"psi": psi[None]}

    monkeypatch.setattr(tp, "predict_trajectory", reads_standing)
    cfg = optimize_cfg(tmp_path, tiny_ckpts, ["dataset.num_sequences=1", "dataset.people=[1,1]"])
    sc = load_dataset(cfg.dataset, cfg.body, None)[0]
    p = sc.persons[0]
    p.vis[:] = True
    p.vis[20:50] = False
    nets = Networks(build_body_model(cfg.body), load_network(cfg, "infiller_ckpt"), load_network(cfg, "traj_pred_ckpt"))
    method = method_config(cfg.methods.glamr, "glamr")

    def steps(extra):
        o = optim_config(compose("optimize", ["optim.pose_smooth_sigma=0", *extra]).optim)
        return prepare_scene(sc, [0], nets, method, o, 0, 0).psi_pred[0, p.frames, 1]

    off, on = steps([]), steps(["optim.occluded_step_context=0.5"])
    gap = slice(20, 50)
    assert float(off[gap].abs().max()) < 1e-6  # the predictor read the gap as standing
    assert torch.allclose(on[gap], torch.full_like(on[gap], 0.04), atol=1e-5)
    assert torch.equal(on[p.vis], off[p.vis])


def _two_walkers(F=60, gap=(20, 40)):
    """Two people walking +y side by side (x = 0 and 1.5 m), the camera 6 m behind following; person 0 unseen on
    frames ``gap`` (person 1 seen alone there). Returns the fitter's inputs with true priors, and the truth."""
    w = _following_camera_world(F)
    from glamr.geometry import global_to_ego, invert, project

    trans = torch.cat([w["trans"], w["trans"] + torch.tensor([1.5, 0.0, 0.0])])
    R = w["R"].expand(2, F, 3, 3).clone()
    bj = w["bj"].expand(2, F, 24, 3).clone()
    joints = torch.einsum("pfij,pfkj->pfki", R, bj) + trans[:, :, None]
    T_w2c = invert(w["T_c2w"])
    jc = torch.einsum("fij,pfkj->pfki", T_w2c[:, :3, :3], joints) + T_w2c[None, :, None, :3, 3]
    kp = torch.cat([project(jc, w["K"]), torch.ones(2, F, 24, 1)], -1)
    vis = torch.ones(2, F, dtype=torch.bool)
    vis[0, gap[0]:gap[1]] = False
    x = FitInputs(K=w["K"], exists=torch.ones(2, F, dtype=torch.bool), vis=vis, psi_hat=global_to_ego(trans, R),
                  body_joints=bj, j0=torch.zeros(2, 3), kp2d=kp, est_c_pelvis=jc[:, :, 0],
                  est_c_R=T_w2c[None, :, :3, :3] @ R, T_c2w_init=w["T_c2w"])
    return x, trans


def test_a_correction_between_sightings_goes_into_the_unseen_steps():
    """Person 0's predicted walk is 40% short while nobody sees it; person 1, seen alone meanwhile, is predicted
    right. The people seen together again afterwards need person 0 moved on: with L_reg's steps cheaper where a
    person is unseen (``reg_unseen_weight``) the fit takes that from person 0's unseen steps and leaves
    person 1's seen steps nearer its (true) prediction than the paper's L_reg, which shares it out."""
    import dataclasses

    x, trans = _two_walkers()
    psi_hat = x.psi_hat.clone()
    psi_hat[0, 20:40, :2] *= 0.6  # 0.32 m short by frame 40
    x = dataclasses.replace(x, psi_hat=psi_hat)
    base = optim_config(compose("optimize", ["optim=fast"]).optim)

    def run(weight):
        optim = dataclasses.replace(base, reg_unseen_weight=weight)
        res = GlobalFitter(x, optim, progress=False).run(optim.stages)
        d1 = res.psi[1, 20:40, :2] - x.psi_hat[1, 20:40, :2]  # person 1's seen steps off its true prediction
        return float(d1.norm(dim=-1).sum()), float((res.psi[0, 20:40, :2] - psi_hat[0, 20:40, :2]).norm(dim=-1).sum())

    paper_moved_1, paper_moved_0 = run(1.0)
    cheap_moved_1, cheap_moved_0 = run(0.05)
    # measured: person 1's seen steps moved 0.025 m in all (paper) vs 0.005 m; person 0's unseen 0.016 vs 0.078 m
    assert cheap_moved_0 > 2 * paper_moved_0  # more of the correction in the unseen stretch
    assert cheap_moved_1 < 0.5 * paper_moved_1  # and less of it bent into the path the camera sees



def _turning_walker(F=70, gap=(20, 50), turn_deg=40.0):
    """One person walking 3 cm/frame and turning ``turn_deg`` evenly over the frames ``gap``, seen by a fixed
    camera except there. Returns (psi of the truth (1, F, 10), exists, vis, T_c2w, c_R)."""
    from glamr.geometry import global_to_ego, invert, make_transform, rot_z

    rate = torch.zeros(F)
    rate[gap[0] + 1:gap[1] + 1] = math.radians(turn_deg) / (gap[1] - gap[0])
    yaw = torch.cumsum(rate, 0)
    step = torch.stack([-torch.sin(yaw), torch.cos(yaw), torch.zeros(F)], -1) * 0.03
    trans = torch.cumsum(step, 0) + torch.tensor([0.0, 0.0, 0.9])
    R = rot_z(yaw)
    T_c2w = make_transform(torch.tensor([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]), torch.tensor([0.0, -6.0, 1.5]))
    T_c2w = T_c2w.expand(F, 4, 4).clone()
    c_R = invert(T_c2w)[None, :, :3, :3] @ R[None]
    exists = torch.ones(1, F, dtype=torch.bool)
    vis = exists.clone()
    vis[0, gap[0]:gap[1]] = False
    return global_to_ego(trans[None], R[None]), exists, vis, T_c2w, c_R


def test_an_unseen_stretch_is_re_wound_by_whole_turns():
    """unseen_winding: the truth turns +40 degrees while unseen (frames 20-49); a prior that winds the person a
    whole turn further (+400) there is re-wound to the observed +40 across the stretch, with its path joined to
    both ends and every frame outside the stretch where it was; a prior 150 degrees off (less than half a turn
    from the observation) is left exactly as it is, for the fit to correct. Where the truth turns +200, a prior
    of +230 keeps its winding with trust 0.3 and is taken the short way round (-160) with trust 0."""
    from glamr.geometry import ego_to_global, heading_angle, wrap_angle
    from glamr.optim.initialise import unseen_winding

    def prior(truth, extra_deg):
        psi = truth.clone()
        psi[0, 21:51, 3] += math.radians(extra_deg) / 30  # turns the extra over the unseen frames
        return psi

    def net_turn(psi):  # unwrapped heading change from frame 19 (last seen) to 50 (seen again), degrees
        _, R = ego_to_global(psi)
        return math.degrees(float(wrap_angle(torch.diff(heading_angle(R[0, 19:51]))).sum()))

    truth, exists, vis, T_c2w, c_R = _turning_walker(turn_deg=40.0)
    spun = prior(truth, 360.0)
    assert abs(net_turn(spun) - 400.0) < 0.5
    out = unseen_winding(spun, exists, vis, T_c2w, c_R, 0.3)
    assert abs(net_turn(out) - 40.0) < 0.5
    t0, R0 = ego_to_global(spun)
    t1, R1 = ego_to_global(out)
    outside = torch.ones(70, dtype=torch.bool)
    outside[20:50] = False
    assert torch.allclose(t1[0, outside], t0[0, outside], atol=1e-4)
    assert torch.allclose(R1[0, outside], R0[0, outside], atol=1e-4)
    steps = (t1[0, 1:, :2] - t1[0, :-1, :2]).norm(dim=-1)
    assert float(steps.max()) < 0.1  # the path is joined at both ends: no jump
    for trust in (0.0, 0.3, 1.0):
        off = prior(truth, 150.0)
        assert torch.equal(unseen_winding(off, exists, vis, T_c2w, c_R, trust), off)
    assert torch.equal(unseen_winding(spun, exists, vis, T_c2w, c_R, 1.0), spun)

    truth, exists, vis, T_c2w, c_R = _turning_walker(turn_deg=200.0)
    right = prior(truth, 30.0)
    assert torch.equal(unseen_winding(right, exists, vis, T_c2w, c_R, 0.3), right)
    assert abs(net_turn(unseen_winding(right, exists, vis, T_c2w, c_R, 0.0)) - (230.0 - 360.0)) < 0.5


@pytest.mark.parametrize("trust", [None, 1.0])
def test_unseen_turn_trust_reaches_the_prior_stage_5_fits(tmp_path, tiny_ckpts, monkeypatch, trust):
    """optim.unseen_turn_trust through the composed config: a predictor that turns a person on the spot by a
    whole turn while nobody sees them (frames 20-49) leaves the fit's prior a whole turn round there with 1,
    and none with the default; methods that do not optimize keep the predictor's winding."""
    import glamr.models.traj_pred as tp
    from glamr.body import build_body_model
    from glamr.config.optim import method_config
    from glamr.geometry import ego_to_global, heading_angle, wrap_angle
    from glamr.optim.initialise import initialise
    from glamr.optim.pipeline import Networks
    from glamr.optim.prepare import prepare_scene
    from glamr.optimize import load_network
    from glamr.scenes.datasets import load_dataset

    def spins_unseen(model, body_pose, **kw):  # the gap read as a 360-degree turn on the spot
        psi = torch.zeros(body_pose.shape[0], 10)
        psi[:, 4], psi[:, 7] = 1.0, 1.0
        psi[21:51, 3] = 2 * math.pi / 30
        return {"psi": psi[None]}

    monkeypatch.setattr(tp, "predict_trajectory", spins_unseen)
    extra = [] if trust is None else [f"optim.unseen_turn_trust={trust}"]
    cfg = optimize_cfg(tmp_path, tiny_ckpts, ["dataset.num_sequences=1", "dataset.people=[1,1]", *extra])
    sc = load_dataset(cfg.dataset, cfg.body, None)[0]
    p = sc.persons[0]
    p.vis[:] = True
    p.vis[20:50] = False
    nets = Networks(build_body_model(cfg.body), load_network(cfg, "infiller_ckpt"), load_network(cfg, "traj_pred_ckpt"))
    o = optim_config(cfg.optim)
    assert (o.unseen_turn_trust < 1) == (trust is None)
    for name, optimizes in (("glamr", True), ("no_opt", False)):
        method = method_config(cfg.methods[name], name)
        assert method.optimize == optimizes
        x = initialise(prepare_scene(sc, [0], nets, method, o, 0, 0), sc, method, o)
        _, R = ego_to_global(x.psi_hat)
        turn = math.degrees(float(wrap_angle(torch.diff(heading_angle(R[0, 19:51]))).sum()))
        assert abs(turn - (0.0 if trust is None and optimizes else 360.0)) < 20.0, (name, turn)
