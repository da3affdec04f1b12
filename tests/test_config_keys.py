"""Every key of conf/optim, conf/method, conf/estimator, conf/debug, conf/callbacks and conf/experiment, and the
model keys (optimizer.lr, net sizes and dropout, context / lookahead fractions, kl_weight, monitor, sweep_metrics,
the trajectory predictor's psi normalisation, input scales and augmentations) and data.target_fps, composed through
the real config with a non-default value, its effect on what the code does asserted."""
from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import hydra
import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from conftest import REPO, TINY_INFILLER, TINY_TRAJ, compose

# a tiny scene: two people, two to three seconds, a short schedule
BASE = ["dataset.num_sequences=1", "dataset.seconds=[2.0,3.0]", "dataset.people=[2,2]", "optim=fast",
        "optim.stages.warmup.iters=5", "optim.stages.main.iters=10", "progress=false"]


def _config(tmp, ckpts, extra=()):
    return compose("optimize", [f"infiller_ckpt={ckpts[0]}", f"traj_pred_ckpt={ckpts[1]}", *BASE, *extra],
                   output_dir=tmp)


def _run(cfg, people_together=True):
    from glamr.body import build_body_model
    from glamr.optim.pipeline import Networks, optimize_from_config
    from glamr.optimize import load_network
    from glamr.scenes.datasets import load_dataset

    sc = load_dataset(cfg.dataset, cfg.body, None)[0]
    F = sc.num_frames
    for p in sc.persons:  # nobody visible on the middle frames: the camera-gap rule has something to do
        p.vis[(p.frames > F // 3) & (p.frames < F // 3 + 8)] = False
    if not people_together:  # person 1 never visible with person 0
        seen0 = set(sc.persons[0].frames[sc.persons[0].vis].tolist())
        p1 = sc.persons[1]
        p1.vis[np.isin(p1.frames, list(seen0))] = False
    nets = Networks(build_body_model(cfg.body), load_network(cfg, "infiller_ckpt"), load_network(cfg, "traj_pred_ckpt"))
    res, info = optimize_from_config(sc, nets, cfg, "glamr")
    return res, info


@pytest.fixture(scope="module")
def baseline(tmp_path_factory, tiny_ckpts):
    tmp = tmp_path_factory.mktemp("keys")
    return tmp, {True: _run(_config(tmp, tiny_ckpts))[0], False: _run(_config(tmp, tiny_ckpts), False)[0]}


def _differs(a, b) -> bool:
    return not (np.array_equal(a.joints, b.joints, equal_nan=True) and np.array_equal(a.T_w2c, b.T_w2c))


@pytest.mark.parametrize("override,together", [
    ("optim.psi_weights=[30.0,100.0,10000.0,50.0,10000.0]", True),
    ("optim.psi_step_scale=[0.5,0.5,1.0,0.2,1.0]", True),
    ("optim.reg_still_gain=1e6", True),
    ("optim.reg_unseen_weight=0.5", True),
    ("optim.place_step_scale=0.1", True),
    ("optim.robust_sigma=5.0", True),
    ("optim.traj_rot_weight=10.0", True),
    ("optim.traj_depth_weight=0.1", True),
    ("optim.camera_gaps=copy", True),
    ("optim.camera_init=eq1", True),
    ("optim.camera_init=consensus", True),
    ("optim.pose_smooth_sigma=0.0", True),
    ("optim.root_smooth_sigma=0.0", True),
    ("optim.observed_root_fade=15.0", True),
    ("optim.stages.main.lr=0.01", True),
    ("optim.stages.main.iters=3", True),
    ("optim.stages.main.vars=[camera]", True),
    ("optim.stages.warmup.solo_vars=null", False),
    ("optim.stages.common.iters=0", True),
    ("optim.stages.common.weights.reg=0.0", True),
    ("optim.stages.main.weights.l2d=0.0", True),
    ("optim.stages.main.weights.traj=0.0", True),
    ("optim.stages.main.weights.reg=0.0", True),
    ("optim.stages.main.weights.cam=0.0", True),
    ("methods.glamr.infill=slerp", True),
    ("methods.glamr.trajectory=camera", True),
    ("methods.glamr.camera=static", True),
    ("methods.glamr.optimize=false", True),
])
def test_an_optim_or_method_key_changes_the_result(baseline, tiny_ckpts, override, together):
    tmp, base = baseline
    res, _ = _run(_config(tmp, tiny_ckpts, [override]), together)
    assert _differs(res, base[together]), f"{override} changed nothing"


@pytest.mark.parametrize("enable,key,a,b", [
    ("optim.observed_root_fade=15.0", "optim.observed_root_sigma", "0.0", "3.0"),  # smooths the read-out
    ("optim.reg_still_gain=1e6", "optim.reg_still_step", "0.001", "0.05"),  # what counts as standing
])
def test_a_key_that_acts_once_another_is_set_changes_the_result(baseline, tiny_ckpts, enable, key, a, b):
    tmp, _ = baseline
    one, _ = _run(_config(tmp, tiny_ckpts, [enable, f"{key}={a}"]))
    two, _ = _run(_config(tmp, tiny_ckpts, [enable, f"{key}={b}"]))
    assert _differs(one, two), f"{key}={a} and ={b} gave the same result with {enable}"


@pytest.mark.parametrize("start", ["eq1", "consensus"])
def test_the_consensus_and_drift_starts_act_only_where_people_are_seen_together(baseline, tiny_ckpts, start):
    tmp, base = baseline
    res, _ = _run(_config(tmp, tiny_ckpts, [f"optim.camera_init={start}"]), False)
    assert not _differs(res, base[False])


@pytest.mark.parametrize("term", ["pen", "vo", "vo_chain"])
def test_the_penetration_and_camera_motion_weights_change_the_fit(term):
    """pen and vo act only with overlapping people / a measured camera motion: on the fitter's tiny inputs."""
    from glamr.config.optim import optim_config
    from glamr.geometry import invert
    from glamr.optim import GlobalFitter
    from test_optimize import tiny_inputs

    def fit(extra):
        optim = optim_config(compose("optimize", ["optim=fast", *extra]).optim)
        x = tiny_inputs(P=2, F=20)  # random joints of two people at one place: their bodies overlap
        if term in ("vo", "vo_chain"):
            T = x.T_c2w_init.clone()
            T[:, 0, 3] = torch.arange(20) * 0.05  # the measured camera moves sideways
            x = dataclasses.replace(x, cam_rel=invert(T[1:]) @ T[:-1], cam_rel_w=torch.ones(19))
        return GlobalFitter(x, optim, progress=False).run(optim.stages)

    on, off = fit([]), fit([f"optim.stages.warmup.weights.{term}=0", f"optim.stages.main.weights.{term}=0"])
    assert max(on.losses["main"][term]) > 0 and max(off.losses["main"][term]) == 0
    assert not torch.equal(on.joints, off.joints)


def test_optim_variants_override_only_what_they_change():
    from glamr.config.optim import optim_config

    default = optim_config(compose("optimize", []).optim)
    for f in sorted((REPO / "conf" / "optim").glob("*.yaml")):
        o = optim_config(compose("optimize", [f"optim={f.stem}"]).optim)
        assert o.name == f.stem and list(o.stages) == ["warmup", "main", "common"]
        written = OmegaConf.load(f)
        for name, st in o.stages.items():
            given = written.get("stages", {}).get(name, {})
            for key in ("lr", "iters", "vars"):
                want = given[key] if key in given else getattr(default.stages[name], key)
                assert getattr(st, key) == (list(want) if key == "vars" else want)
            for term, w in dataclasses.asdict(st.weights).items():
                want = given.get("weights", {}).get(term, getattr(default.stages[name].weights, term))
                assert w == want
    paper = optim_config(compose("optimize", ["optim=paper"]).optim)
    assert dataclasses.astuple(paper.stages["main"].weights) == (1.0, 1e5, 100.0, 1e4, 1e5, 0.0, 0.0)
    assert paper.stages["warmup"].solo_vars is None
    assert paper.camera_init == "eq1" and default.camera_init == "drift"
    assert paper.stages["common"].iters == 0 and default.stages["common"].vars == ["common"]  # not in the paper
    assert paper.reg_unseen_weight == 1.0 != default.reg_unseen_weight
    assert paper.unseen_turn_trust == 1.0 != default.unseen_turn_trust  # the predictor's winding


@pytest.mark.parametrize("key", ["depth_drift_std", "depth_drift_time", "depth_noise_std", "lateral_noise_std",
                                 "root_noise_deg", "pose_noise_deg", "betas_noise_std", "kp_noise_px",
                                 "kp_conf_min", "kp_drop_prob", "bbox_noise_px"])
def test_an_estimator_key_changes_the_estimates(tmp_path, key):
    from glamr.scenes.datasets import load_dataset

    small = ["dataset.num_sequences=1", "dataset.seconds=[2.0,2.0]", "dataset.people=[1,1]"]
    cfg0 = compose("optimize", small, output_dir=tmp_path / "a")
    value = {"kp_conf_min": 0.9, "kp_drop_prob": 0.5, "depth_drift_time": 0.5}.get(key, 0.0)
    if float(cfg0.dataset.estimator[key]) == value:
        value = 0.3
    cfg1 = compose("optimize", [*small, f"dataset.estimator.{key}={value}"], output_dir=tmp_path / "b")
    p0 = load_dataset(cfg0.dataset, cfg0.body, None)[0].persons[0]
    p1 = load_dataset(cfg1.dataset, cfg1.body, None)[0].persons[0]
    fields = ("est_trans", "est_root_orient", "est_body_pose", "est_betas", "kp2d", "bbox")
    assert any(not np.array_equal(getattr(p0, f), getattr(p1, f), equal_nan=True) for f in fields)


def test_estimator_presets_order_the_noise(tmp_path):
    from glamr.scenes.datasets import load_dataset

    small = ["dataset.num_sequences=1", "dataset.seconds=[3.0,3.0]", "dataset.people=[1,1]"]
    err = {}
    for name in ("clean", "realistic", "hard"):
        cfg = compose("optimize", [*small, f"estimator@dataset.estimator={name}"], output_dir=tmp_path / name)
        p = load_dataset(cfg.dataset, cfg.body, None)[0].persons[0]
        v = p.vis
        err[name] = float(np.abs(p.est_body_pose[v] - p.gt_body_pose[v]).mean())
    assert err["clean"] < 1e-6 < err["realistic"] < err["hard"]


@pytest.mark.parametrize("debug,check", [
    ("fast_dev_run", lambda t: t.fast_dev_run is True or t.fast_dev_run == 1),
    ("limit", lambda t: (t.limit_train_batches, t.limit_val_batches, t.max_epochs) == (4, 2, 2)),
    ("overfit", lambda t: (t.overfit_batches, t.max_epochs) == (4, 50)),
])
def test_debug_presets_reach_the_trainer(cfg_factory, debug, check):
    from glamr.train import instantiate_list

    cfg = cfg_factory("train", ["model=traj_pred", f"debug={debug}", "trainer=cpu"])
    trainer = hydra.utils.instantiate(cfg.trainer, logger=False, callbacks=instantiate_list(cfg.get("callbacks")),
                                      enable_progress_bar=False)
    assert check(trainer)
    if debug == "fast_dev_run":
        assert cfg.logger is None and not any(type(c).__name__ == "LearningRateMonitor" for c in trainer.callbacks)


def test_callbacks_none_builds_no_callback(cfg_factory):
    from glamr.train import instantiate_list

    assert {type(c).__name__ for c in instantiate_list(cfg_factory("train", ["model=infiller"]).callbacks)} == {
        "ModelCheckpoint", "LearningRateMonitor"}
    assert instantiate_list(cfg_factory("train", ["model=infiller", "callbacks=none"]).get("callbacks")) == []


def _flat(node, prefix=""):
    for k, v in node.items():
        if k == "defaults":
            continue
        if isinstance(v, dict):
            yield from _flat(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}", v


@pytest.mark.parametrize("path", sorted((REPO / "conf" / "experiment").glob("*.yaml")), ids=lambda p: p.stem)
def test_every_experiment_composes_applies_its_keys_and_builds(cfg_factory, path: Path):
    cfg = cfg_factory("train", [f"experiment={path.stem}"])
    written = OmegaConf.to_container(OmegaConf.load(path))
    for key, value in _flat(written):
        assert OmegaConf.select(cfg, key) == value, key
    model = hydra.utils.instantiate(cfg.model, _recursive_=False)
    for key, value in _flat(written.get("model", {}).get("net", {})):
        assert model.hparams.net[key] == value


@pytest.mark.parametrize("override", ["model.torso_aug_deg=15.0", "model.arm_aug_deg=60.0", "model.arm_aug_prob=1.0",
                                      "model.pose_noise_deg=20.0"])
def test_a_trajectory_augmentation_key_changes_the_training_poses(cfg_factory, override):
    from glamr.body import JOINT_INDEX

    def augmented(extra):
        cfg = cfg_factory("train", ["model=traj_pred", *[f"model.net.{k}={v}" for k, v in TINY_TRAJ.items()
                                                         if not isinstance(v, list)], *extra])
        model = hydra.utils.instantiate(cfg.model, _recursive_=False)
        torch.manual_seed(0)
        return model.augment_pose(torch.zeros(8, 10, 23, 3))

    base, other = augmented([]), augmented([override])
    assert not torch.equal(base, other)
    if override.startswith("model.torso"):
        torso = [JOINT_INDEX[j] - 1 for j in ("spine1", "spine2", "spine3", "neck", "head")]
        assert base[:, :, torso].abs().max() < other[:, :, torso].abs().max()


def test_tiny_network_sizes_reach_the_modules(cfg_factory):
    for model, net in (("infiller", TINY_INFILLER), ("traj_pred", TINY_TRAJ)):
        ov = [f"model.net.{k}={v}" for k, v in net.items()]
        big = hydra.utils.instantiate(cfg_factory("train", [f"model={model}"]).model, _recursive_=False)
        small = hydra.utils.instantiate(cfg_factory("train", [f"model={model}", *ov]).model, _recursive_=False)
        count = lambda m: sum(p.numel() for p in m.net.parameters())  # noqa: E731
        assert count(small) < count(big) / 10


# -- the model, data and estimator keys not covered above --------------------------------------------------------
def _tiny_model(cfg_factory, model, extra=(), data=()):
    net = TINY_INFILLER if model == "infiller" else TINY_TRAJ
    ov = [f"model={model}", *[f"model.net.{k}={v}" for k, v in net.items()], *extra]
    cfg = cfg_factory("train", [*ov, *data])
    torch.manual_seed(0)
    return cfg, hydra.utils.instantiate(cfg.model, _recursive_=False)


@pytest.mark.parametrize("model", ["infiller", "traj_pred"])
def test_optimizer_lr_reaches_the_param_groups(cfg_factory, model):
    _, m = _tiny_model(cfg_factory, model, ["model.optimizer.lr=0.0123"])
    opt = m.configure_optimizers()
    assert [g["lr"] for g in opt.param_groups] == [0.0123]


def test_net_dropout_reaches_every_dropout_module(cfg_factory):
    _, base = _tiny_model(cfg_factory, "infiller")
    _, m = _tiny_model(cfg_factory, "infiller", ["model.net.dropout=0.37"])
    ps = {mod.p for mod in m.net.modules() if isinstance(mod, torch.nn.Dropout)}
    assert ps == {0.37} and {mod.p for mod in base.net.modules() if isinstance(mod, torch.nn.Dropout)} == {0.1}


@pytest.mark.parametrize("model", ["infiller", "traj_pred"])
def test_default_window_is_the_data_window_unless_data_window_is_set(cfg_factory, model):
    cfg, m = _tiny_model(cfg_factory, model, ["model.default_window=30"])
    assert cfg.data.window == 30 and m.hparams.window == 30
    cfg, m = _tiny_model(cfg_factory, model, ["model.default_window=30"], data=["data.window=40"])
    assert cfg.data.window == 40 and m.hparams.window == 40


def test_context_and_lookahead_fractions_set_the_window_split(cfg_factory):
    _, base = _tiny_model(cfg_factory, "infiller", data=["data.window=40"])
    _, m = _tiny_model(cfg_factory, "infiller", ["model.context_frac=0.25", "model.lookahead_frac=0.1"],
                       data=["data.window=40"])
    assert (base.context, base.lookahead) == (8, 8)
    assert (m.context, m.lookahead) == (10, 4)


def test_kl_weight_scales_the_kl_term_of_the_loss(cfg_factory):
    from test_models_infiller import _batch

    losses = {}
    for w in (1e-3, 0.5):
        # free bits and the joint term off, so the loss is exactly recon + weight * KL
        _, m = _tiny_model(cfg_factory, "infiller", [f"model.kl_weight={w}", "model.kl_free_bits=0",
                                                     "model.joint_loss_weight=0"])
        m.eval()
        cond, target = m.batch_cond(_batch())
        torch.manual_seed(1)
        out = m.net(cond, target)
        assert float(out.terms["kl"]) > 0
        assert torch.allclose(out.loss, out.terms["recon"] + w * out.terms["kl"])
        losses[w] = (out.loss, out.terms["kl"])
    # same weights, same posterior sample: the losses differ by exactly the weight change times the KL
    assert torch.allclose(losses[0.5][0] - losses[1e-3][0], (0.5 - 1e-3) * losses[0.5][1], atol=1e-5)


def test_num_samples_is_the_n_of_the_best_of_n_validation_error(cfg_factory):
    from test_models_infiller import _batch

    _, m = _tiny_model(cfg_factory, "infiller", ["model.num_samples=3"], data=["data.window=20"])
    m.eval()
    asked, sample = [], m.net.sample

    def spy(cond, num_samples=1, **kw):
        asked.append(num_samples)
        return sample(cond, num_samples, **kw)

    m.net.sample = spy
    with torch.no_grad(), warnings.catch_warnings():  # self.log without a trainer: a warning, nothing logged
        warnings.simplefilter("ignore")
        m._eval_step(_batch(), 0, "val", m.val_metrics)
    assert asked == [3] and m.val_metrics["sample"].compute() > 0


def test_check_frames_and_margin_decide_the_fallback_to_slerp(cfg_factory):
    from test_models_infiller import _smooth_motion

    from glamr.models.baselines import slerp_infill
    from glamr.models.infiller import infill

    direct = ["model.net.residual=false"]  # untrained: far worse than slerp
    cfg, m = _tiny_model(cfg_factory, "infiller", direct, data=["data.window=20"])
    assert (cfg.model.check_frames, cfg.model.check_margin) == (6, 1.1)
    pose = _smooth_motion()
    vis = torch.ones(60, dtype=torch.bool)
    vis[22:34] = False
    slerp = slerp_infill(pose[None], vis[None])[0]
    m.eval()
    assert torch.allclose(infill(m, pose, vis, seed=0)[0], slerp, atol=1e-5)  # the untrained net falls back
    for ov in (["model.check_frames=0"], ["model.check_margin=1e9"], ["model.check_frames=3", "model.check_margin=1e9"]):
        _, m2 = _tiny_model(cfg_factory, "infiller", direct + ov, data=["data.window=20"])
        m2.load_state_dict(m.state_dict())
        m2.eval()
        assert not torch.allclose(infill(m2, pose, vis, seed=0)[0], slerp, atol=1e-2), ov
    _, m3 = _tiny_model(cfg_factory, "infiller", ["model.check_frames=3"], data=["data.window=20"])
    assert m3.hparams.check_frames == 3


def test_posterior_input_reaches_the_net(cfg_factory):
    from test_models_infiller import _batch

    got = {}
    for ov in ([], ["model.net.posterior_input=pose"]):
        cfg, m = _tiny_model(cfg_factory, "infiller", ov)
        m.eval()  # no dropout in the comparison
        cond, target = m.batch_cond(_batch())
        with torch.no_grad():  # the true pose changed on the visible frames only
            q = m.net.posterior(cond, target).mu
            moved = m.net.posterior(cond, target + 0.5 * cond["vis"][..., None]).mu
        got[cfg.model.net.posterior_input] = (m.net.post_in.net[0].in_features, torch.allclose(q, moved, atol=1e-6))
    assert got == {"gap": (139, True), "pose": (138, False)}


def test_best_of_and_its_weight_change_the_training_loss(cfg_factory):
    from test_models_infiller import _batch

    losses = {}
    for ov in ([], ["model.best_of=3"], ["model.best_of=3", "model.best_of_weight=2.0"]):
        cfg, m = _tiny_model(cfg_factory, "infiller", ov)
        torch.nn.init.normal_(m.net.dec_out.net[-1].weight, std=0.1)  # a correction that depends on z
        m.train()
        cond, target = m.batch_cond(_batch())
        torch.manual_seed(4)
        out = m.net(cond, target)
        losses[tuple(ov)] = (out.loss, out.terms.get("best_of"))
    assert (cfg.model.best_of, cfg.model.best_of_weight) == (3, 2.0)
    assert losses[()][1] is None
    one, two = losses[("model.best_of=3",)], losses[("model.best_of=3", "model.best_of_weight=2.0")]
    assert torch.allclose(one[1], two[1]) and float(one[1]) > 0
    assert torch.allclose(one[0] - losses[()][0], one[1], atol=1e-5)  # same draws: the term with weight 1
    assert torch.allclose(two[0] - losses[()][0], 2.0 * two[1], atol=1e-5)


def test_traj_pred_kl_weight_reaches_the_net(cfg_factory):
    _, m = _tiny_model(cfg_factory, "traj_pred", ["model.kl_weight=0.25"])
    assert m.net.kl_weight == 0.25


@pytest.mark.parametrize("model", ["infiller", "traj_pred"])
def test_monitor_is_the_checkpoint_metric_and_the_sweep_objective(cfg_factory, model, monkeypatch):
    import glamr.train as train_mod
    from glamr.train import instantiate_list

    cfg = cfg_factory("train", [f"model={model}", "model.monitor=val/loss"])
    ckpt = [c for c in instantiate_list(cfg.callbacks) if type(c).__name__ == "ModelCheckpoint"]
    assert [c.monitor for c in ckpt] == ["val/loss"]
    monkeypatch.setattr(train_mod, "train", lambda c: {"val/loss": 1.5, "val/pos_err": 2.0,
                                                       "val/sample_pa_mpjpe": 3.0})
    assert train_mod.run(cfg) == 1.5  # the value a sweeper minimises


def test_sweep_metrics_are_the_summary_columns(cfg_factory, tmp_path):
    import json

    from glamr.utils.sweep import summarize_sweep

    cfg = cfg_factory("train", ["model=infiller", "model.sweep_metrics=[test/kl,test/loss]"])
    for j, w in enumerate((30, 50)):
        job = tmp_path / "sweep" / str(j)
        job.mkdir(parents=True)
        OmegaConf.save(cfg, job / "config.yaml")
        (job / "metrics.json").write_text(json.dumps({"metrics": {"test/kl": 0.5 + j, "test/loss": 2.0,
                                                                  "test/sample_pa_mpjpe": 9.0},
                                                      "overrides": [f"data.window={w}"]}))
    table, _ = summarize_sweep(tmp_path / "sweep")
    assert table.splitlines()[0] == "| job | data.window | test/kl | test/loss | status |"
    assert "| 1 | 50 | 1.50 | 2.00 | ok |" in table


def test_psi_offset_and_scale_set_the_trajectory_normalisation(cfg_factory):
    off = [0.1, -0.1, 1.2, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    scale = [0.5] * 10
    _, m = _tiny_model(cfg_factory, "traj_pred", [f"model.net.psi_offset={off}", f"model.net.psi_scale={scale}"])
    assert torch.allclose(m.net.denormalize(torch.zeros(10)), torch.tensor(off))
    assert torch.allclose(m.net.denormalize(torch.ones(10)) - m.net.denormalize(torch.zeros(10)),
                          torch.tensor(scale))


@pytest.mark.parametrize("override", ["model.net.joint_scale=0.5", "model.net.velocity_scale=0.5",
                                      "model.net.input_velocity=false"])
def test_a_trajectory_input_key_changes_the_features(cfg_factory, override):
    g = torch.Generator().manual_seed(0)
    joints, rest = torch.randn(2, 6, 24, 3, generator=g), torch.randn(2, 24, 3, generator=g)
    _, base = _tiny_model(cfg_factory, "traj_pred")
    _, m = _tiny_model(cfg_factory, "traj_pred", [override])
    f0, f1 = base.net.features(joints, rest), m.net.features(joints, rest)
    n = 24 * 3
    if override.endswith("input_velocity=false"):
        assert f0.shape[-1] == 2 * n and f1.shape[-1] == n and torch.equal(f1, f0[..., :n])
    elif "joint_scale" in override:  # offsets from the rest pose / joint_scale: 0.2 -> 0.5
        assert torch.allclose(f1[..., :n] * 0.5, f0[..., :n] * 0.2) and torch.equal(f1[..., n:], f0[..., n:])
    else:  # velocities / velocity_scale: 0.05 -> 0.5
        assert torch.allclose(f1[..., n:] * 0.5, f0[..., n:] * 0.05) and torch.equal(f1[..., :n], f0[..., :n])


def test_target_fps_resamples_the_training_sequences(cfg_factory):
    def lengths(extra):
        cfg = cfg_factory("train", ["model=traj_pred", "data.num_sequences=3", "data.num_frames=60",
                                    "data.window=10", *extra])
        dm = hydra.utils.instantiate(cfg.data)
        dm.setup()
        return dm, dm.splits["train"]

    dm30, a30 = lengths([])
    dm15, a15 = lengths(["data.target_fps=15"])
    assert dm15.source_cfg["target_fps"] == 15.0
    assert a30.num_sequences == a15.num_sequences and set(a30.lengths.tolist()) == {60}
    assert all(abs(n - 30) <= 1 for n in a15.lengths.tolist())  # two seconds at 15 fps


def test_estimator_name_labels_the_simulated_estimates(cfg_factory):
    from glamr.body import build_body_model
    from glamr.scenes.builder import estimates_meta

    cfg = compose("optimize", ["dataset=3dpw", "estimator@dataset.estimator=hard", "dataset.estimator.name=mine"])
    assert cfg.dataset.estimates != "file"
    meta = estimates_meta(cfg.dataset, build_body_model(cfg.body), "3dpw")
    assert "mine noise" in meta["estimator"] and "mine noise" in meta["notes"][0]


def test_trajectory_odometry_key_adds_the_feet_odometry(cfg_factory):
    """model.net.odometry (none by default: the paper's network): turn reads the body as none does and takes
    dphi from the feet; full adds three input features and scales the odometry's dx, dy; anything else is
    refused with the key's name."""
    from glamr.geometry import matrix_to_aa, rot_z
    from glamr.utils.errors import UserError

    _, base = _tiny_model(cfg_factory, "traj_pred")
    _, m = _tiny_model(cfg_factory, "traj_pred", ["model.net.odometry=full"])
    _, turn = _tiny_model(cfg_factory, "traj_pred", ["model.net.odometry=turn"])
    assert not base.net.odometry and m.net.odometry and turn.net.odometry
    assert (base.net.odometry_mode, turn.net.odometry_mode, m.net.odometry_mode) == ("none", "turn", "full")
    assert m.net.ctx_mlp.net[0].in_features == base.net.ctx_mlp.net[0].in_features + 3
    assert turn.net.ctx_mlp.net[0].in_features == base.net.ctx_mlp.net[0].in_features
    with pytest.raises(hydra.errors.InstantiationException) as e:
        _tiny_model(cfg_factory, "traj_pred", ["model.net.odometry=steps"])
    assert isinstance(e.value.__cause__, UserError) and "model.net.odometry='steps'" in str(e.value.__cause__)
    B, T = 2, 12
    pose = torch.randn(B, T, 23, 3) * 0.3
    R = rot_z(torch.zeros(B, T)) @ torch.tensor([[-1.0, 0, 0], [0, 0, 1], [0, 1, 0]])
    batch = {"body_pose": pose, "root_orient": matrix_to_aa(R), "trans": torch.zeros(B, T, 3),
             "joints_local": m.body(pose).joints, "pad_mask": torch.ones(B, T, dtype=torch.bool)}
    m.train()
    cond, target, _, _ = m.batch_cond(batch)
    assert cond["foot_rots"].shape == (B, T, 2, 3, 3) and "foot_rots" not in base.batch_cond(batch)[0]
    assert turn.batch_cond(batch)[0]["foot_rots"].shape == (B, T, 2, 3, 3)
    m.net(cond, target).loss.backward()
    assert m.net.ctx_mlp.net[0].weight.grad is not None
