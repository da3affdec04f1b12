"""Static cameras (issue 25): the windowed camera-motion term (vo_chain) and static-clip detection."""
import dataclasses
import math

import numpy as np
import pytest
import torch

from conftest import compose
from glamr.config.optim import optim_config
from glamr.geometry import aa_to_matrix, invert
from glamr.optim import FitInputs, GlobalFitter
from glamr.optim.losses import camera_chain_loss, chain_windows


def _angle_deg(R: torch.Tensor) -> torch.Tensor:
    return torch.rad2deg(torch.acos(((R.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1, 1)))


def test_chain_windows_are_the_products_of_the_steps_and_skip_unmeasured_steps():
    g = torch.Generator().manual_seed(0)
    F = 12
    steps = torch.eye(4).repeat(F - 1, 1, 1)
    steps[:, :3, :3] = aa_to_matrix(torch.randn(F - 1, 3, generator=g) * 0.1)
    steps[:, :3, 3] = torch.randn(F - 1, 3, generator=g)
    w = torch.ones(F - 1)
    w[5] = 0.0
    wins = dict((k, (rel, ww)) for k, rel, ww in chain_windows(steps, w, [1, 3, 40]))
    assert sorted(wins) == [1, 3, 11]  # a span longer than the clip is the whole clip
    rel3, w3 = wins[3]
    assert torch.allclose(rel3[2], steps[4] @ steps[3] @ steps[2], atol=1e-5)
    assert w3.tolist() == [1, 1, 1, 0, 0, 0, 1, 1, 1]  # windows 3..5, 4..6, 5..7 hold the unmeasured step 5
    assert torch.allclose(wins[1][0], steps, atol=1e-5) and float(wins[11][1][0]) == 0.0
    # cameras that move exactly as measured score 0; turning one camera scores the windows over it
    T_c2w = [torch.eye(4)]
    for s in steps:
        T_c2w.append(T_c2w[-1] @ invert(s))
    T_c2w = torch.stack(T_c2w)
    windows = chain_windows(steps, w, [1, 3, 40])
    assert float(camera_chain_loss(T_c2w, windows)) < 1e-8
    T_bad = T_c2w.clone()
    T_bad[-1, :3, :3] = T_bad[-1, :3, :3] @ aa_to_matrix(torch.tensor([0.0, 0.1, 0.0]))
    assert float(camera_chain_loss(T_bad, windows)) > 1e-4


def _static_camera_standing_person(F=60, bias_deg=0.01):
    """One person standing 6 m in front of a static camera; the predictor says the person turns 34 degrees
    (which the camera can absorb by turning with them: every data term is unchanged), the measured steps are
    the true (identity) ones with a slow pan bias of ``bias_deg`` per step."""
    from glamr.optim.camera_init import implied_cameras, init_cameras, pose_matrix
    from glamr.geometry import ego_to_global
    from test_optimize import _following_camera_world

    w = _following_camera_world(F, speed=0.0)
    psi_hat = w["psi"].clone()
    psi_hat[:, 1:, 3] = 0.01
    trans0, R0 = ego_to_global(psi_hat)
    vis = torch.ones(1, F, dtype=torch.bool)
    T_c2w = init_cameras(implied_cameras(pose_matrix(R0, trans0), pose_matrix(w["c_R"], w["c_pelvis"])), vis, "copy")
    cam_rel = torch.eye(4).repeat(F - 1, 1, 1)
    cam_rel[:, :3, :3] = aa_to_matrix(torch.tensor([0.0, math.radians(bias_deg), 0.0])).expand(F - 1, 3, 3)
    x = FitInputs(K=w["K"], exists=vis, vis=vis, psi_hat=psi_hat, body_joints=w["bj"], j0=torch.zeros(1, 3),
                  kp2d=w["kp"], est_c_pelvis=w["c_pelvis"], est_c_R=w["c_R"], T_c2w_init=T_c2w,
                  cam_rel=cam_rel, cam_rel_w=torch.ones(F - 1))
    return x, cam_rel


@pytest.mark.parametrize("chain", [True, False])
def test_the_window_term_keeps_the_integrated_rotation_on_the_measured_one(chain):
    x, cam_rel = _static_camera_standing_person()
    optim = optim_config(compose("optimize", []).optim)
    assert all(st.weights.vo_chain > 0 for st in optim.stages.values())  # on by default
    # the window term alone: the last stage (the scene's common motion under L_reg + L_vo) also turns the
    # cameras and is left out in both cases
    optim = dataclasses.replace(optim, stages={k: st for k, st in optim.stages.items() if "common" not in st.vars})
    if not chain:
        stages = {k: dataclasses.replace(st, weights=dataclasses.replace(st.weights, vo_chain=0.0))
                  for k, st in optim.stages.items()}
        optim = dataclasses.replace(optim, stages=stages)
    res = GlobalFitter(x, optim, progress=False).run(optim.stages)
    T_c2w = invert(res.T_w2c)
    got = invert(T_c2w[-1]) @ T_c2w[0]  # the cameras' motion over the clip
    measured = chain_windows(cam_rel, x.cam_rel_w, [10 ** 6])[0][1][0]  # 0.59 degrees
    err = float(_angle_deg(got[:3, :3].T @ measured[:3, :3]))
    if chain:
        assert err < 0.2  # 0.0
    else:
        assert err > 0.8  # 1.16: the steps alone let the camera turn with the predicted person


# -- through the stage-5 pipeline ------------------------------------------------------------------------
SHORT = ["optim=fast", "optim.stages.warmup.iters=20", "optim.stages.main.iters=40", "progress=false",
         "dataset.camera.modes=[static]", "dataset.camera.jitter_prob=0", "estimator@dataset.estimator=clean"]


def _cfg(ckpts, extra=()):
    return compose("optimize", [f"infiller_ckpt={ckpts[0]}", f"traj_pred_ckpt={ckpts[1]}", *SHORT, *extra])


def _scene(cfg, measured=True, **noise):
    from glamr.body import build_body_model
    from static_scenes import measured_steps, static_two_people

    sc = static_two_people(cfg.dataset, build_body_model(cfg.body), num_frames=60)
    if measured:
        sc.cam_rel, sc.cam_rel_w = measured_steps(sc.gt_T_w2c, **{"noise_deg": 0.01, "noise_m": 0.001, **noise})
    return sc


def _optimize(cfg, sc):
    from glamr.body import build_body_model
    from glamr.optim.pipeline import Networks, optimize_from_config
    from glamr.optimize import load_network

    nets = Networks(build_body_model(cfg.body), load_network(cfg, "infiller_ckpt"), load_network(cfg, "traj_pred_ckpt"))
    return optimize_from_config(sc, nets, cfg, "glamr")


@pytest.mark.parametrize("camera_motion", ["auto", "moving"])
def test_a_static_camera_with_two_people_stays_static(tiny_ckpts, camera_motion, caplog):
    """Two people (one standing, one walking) filmed by a static camera whose steps are measured with noise:
    the recovered camera is within 1 degree / 5 cm of the truth on every frame and the standing person's world
    path is under 0.3 m; auto detects the static clip and says so, moving fits a camera per frame."""
    from static_scenes import camera_drift, path_length

    cfg = _cfg(tiny_ckpts, [f"optim.camera_motion={camera_motion}"])
    sc = _scene(cfg)
    with caplog.at_level("INFO", logger="glamr.optim.pipeline"):
        res, info = _optimize(cfg, sc)
    mode = info["camera_motion"]
    assert res.meta["camera_motion"] == mode
    deg, m = camera_drift(res.T_w2c, sc.gt_T_w2c)
    stand = path_length(res.trans[0])
    print("STATIC", camera_motion, deg, m, stand, path_length(res.trans[1]))
    assert deg < 1.0 and m < 0.05
    assert stand < 0.3
    if camera_motion == "auto":
        assert mode["mode"] == "static" and mode["by"] == "measured" and mode["deg"] < 2.0
        assert np.allclose(res.T_w2c, res.T_w2c[:1])  # one camera for every frame
        assert "static camera" in caplog.text and "auto" in caplog.text
    else:
        assert mode == {**mode, "mode": "moving", "by": "forced"}
        assert not np.allclose(res.T_w2c, res.T_w2c[:1])


def test_the_observed_start_smoothing_keeps_a_per_frame_depth_error_out_of_the_path(tiny_ckpts):
    """optim.observed_smooth_sigma through the pipeline: the walker's estimated depth off by +-0.2 m from frame
    to frame; its recovered world path is far less jagged with the default smoothing than without (0)."""
    def jag(res):
        x = np.asarray(res.trans[1], np.float64)
        return float(np.linalg.norm(np.diff(x[np.isfinite(x).all(1)], 2, axis=0), axis=-1).mean())

    out = {}
    for sigma in (None, 0.0):
        cfg = _cfg(tiny_ckpts, [] if sigma is None else [f"optim.observed_smooth_sigma={sigma}"])
        sc = _scene(cfg)
        p = sc.persons[1]
        p.est_trans = p.est_trans.copy()
        p.est_trans[:, 2] += 0.2 * (1 - 2 * (np.arange(len(p.frames)) % 2))
        out[sigma] = jag(_optimize(cfg, sc)[0])
    assert optim_config(_cfg(tiny_ckpts).optim).observed_smooth_sigma > 0
    assert out[None] < 0.3 * out[0.0], out


def _pan_scene(cfg, deg_per_step=0.0, m_per_step=0.0, F=60):
    """A scene record whose measured steps pan by ``deg_per_step`` and move sideways by ``m_per_step``."""
    from static_scenes import static_two_people

    from glamr.body import build_body_model

    sc = static_two_people(cfg.dataset, build_body_model(cfg.body), num_frames=F)
    rel = np.tile(np.eye(4, dtype=np.float32), (F - 1, 1, 1))
    rel[:, :3, :3] = aa_to_matrix(torch.tensor([0.0, math.radians(deg_per_step), 0.0])).numpy()
    rel[:, 0, 3] = m_per_step
    sc.cam_rel, sc.cam_rel_w = rel, np.ones(F - 1, np.float32)
    return sc


@pytest.mark.parametrize("key,value,deg,m", [
    ("static_max_deg", 0.5, 0.02, 0.0),  # 1.18 degrees over the clip: static by default (2), moving under 0.5
    ("static_max_m", 0.05, 0.0, 0.0015),  # 8.9 cm: static by default (0.15 m), moving under 0.05 m
])
def test_the_static_thresholds_decide_both_ways(key, value, deg, m):
    from glamr.config.optim import method_config
    from glamr.optim.initialise import camera_motion_mode, measured_camera_motion

    default = compose("optimize", SHORT)
    sc = _pan_scene(default, deg, m)
    got_deg, got_m = measured_camera_motion(sc)
    assert got_deg == pytest.approx(59 * deg, abs=1e-3) and got_m == pytest.approx(59 * m, rel=1e-3, abs=1e-5)
    method = method_config(default.methods.glamr)
    assert camera_motion_mode(sc, method, optim_config(default.optim))["mode"] == "static"
    strict = compose("optimize", [*SHORT, f"optim.{key}={value}"])
    assert getattr(optim_config(strict.optim), key) == value
    assert camera_motion_mode(sc, method, optim_config(strict.optim)) == {
        "mode": "moving", "by": "measured", "deg": got_deg, "m": got_m}
    # an unmeasured step is no motion: a pan measured on no step at all is no measurement
    sc.cam_rel_w[:] = 0.0
    assert measured_camera_motion(sc) is None
    assert camera_motion_mode(sc, method, optim_config(strict.optim))["by"] == "unmeasured"


def test_a_method_without_optimization_keeps_its_cameras():
    from glamr.config.optim import method_config
    from glamr.optim.initialise import camera_motion_mode

    cfg = compose("optimize", SHORT)
    sc = _pan_scene(cfg)
    o = optim_config(cfg.optim)
    assert camera_motion_mode(sc, method_config(cfg.methods.no_opt), o)["by"] == "no_optimization"
    assert camera_motion_mode(sc, method_config(cfg.methods.cam_only), o)["by"] == "method"  # camera=static


def test_a_forced_static_camera_is_one_pose_without_any_measurement(tiny_ckpts):
    cfg = _cfg(tiny_ckpts, ["optim.camera_motion=static"])
    sc = _scene(cfg, measured=False)
    res, info = _optimize(cfg, sc)
    assert info["camera_motion"] == {"mode": "static", "by": "forced", "deg": None, "m": None}
    assert np.allclose(res.T_w2c, res.T_w2c[:1]) and np.isfinite(res.joints[0]).all()
    auto, info = _optimize(_cfg(tiny_ckpts), sc)  # without a measurement auto is moving
    assert info["camera_motion"]["by"] == "unmeasured" and not np.allclose(auto.T_w2c, auto.T_w2c[:1])


def test_the_window_spans_change_the_fit():
    """optim.vo_windows through the composed config: other spans, another chained term and another fit."""
    from test_optimize import tiny_inputs

    def fit(extra):
        optim = optim_config(compose("optimize", ["optim=fast", *extra]).optim)
        x = tiny_inputs(P=2, F=20)
        T = x.T_c2w_init.clone()
        T[:, 0, 3] = torch.arange(20) * 0.05  # the measured camera moves sideways
        x = dataclasses.replace(x, cam_rel=invert(T[1:]) @ T[:-1], cam_rel_w=torch.ones(19))
        return optim, GlobalFitter(x, optim, progress=False).run(optim.stages)

    o_def, default = fit([])
    o_two, two = fit(["optim.vo_windows=[2]"])
    assert o_two.vo_windows == [2] and o_def.vo_windows != [2]
    assert default.losses["main"]["vo_chain"] != two.losses["main"]["vo_chain"]
    assert not torch.equal(default.joints, two.joints)


@pytest.mark.parametrize("override,key", [("optim.camera_motion=sideways", "optim.camera_motion"),
                                          ("optim.vo_windows=[0]", "optim.vo_windows"),
                                          ("optim.static_max_deg=-1", "optim.static_max_deg")])
def test_bad_camera_motion_settings_are_one_line(override, key):
    with pytest.raises(ValueError) as e:
        optim_config(compose("optimize", [override]).optim)
    assert str(e.value).startswith(key) and "\n" not in str(e.value)
