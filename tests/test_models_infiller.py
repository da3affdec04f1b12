"""Motion infiller: network, sliding-window ``infill``, baselines (tiny sizes, random tensors)."""
from __future__ import annotations

import math

import pytest
import torch

from glamr.geometry import aa_to_rot6d
from glamr.geometry import nearest_visible
from glamr.models.baselines import hold_infill, slerp_infill
from glamr.models.infiller import InfillerModule, infill, keeps_network, pseudo_gap_mask, slerp_check, window_split

torch.set_num_threads(1)

TINY = dict(d_model=16, nhead=2, num_layers=1, ff_dim=32, dropout=0.1, mlp_hidden=[32, 16], latent_dim=8)


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return InfillerModule(body={"name": "skeleton"}, net=TINY, window=20, num_samples=3).eval()


def _batch(B=3, T=20):
    aa = torch.randn(B, T, 23, 3) * 0.3
    vis = torch.ones(B, T, dtype=torch.bool)
    vis[:, 5:14] = False
    pad = torch.ones(B, T, dtype=torch.bool)
    pad[0, 17:] = False
    return {"body_pose": aa, "body_pose_6d": aa_to_rot6d(aa), "vis_mask": vis & pad, "pad_mask": pad,
            "time": torch.arange(T, dtype=torch.float32).expand(B, T), "betas": torch.zeros(B, 4)}


def test_forward_loss_and_gradients(model):
    model.train()
    cond, target = model.batch_cond(_batch())
    out = model.net(cond, target)
    out.loss.backward()
    assert torch.isfinite(out.loss)
    assert {"recon", "kl"} <= set(out.terms)
    grads = [p.grad for p in model.net.parameters() if p.requires_grad]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)
    model.zero_grad()
    model.eval()
    # invisible frames are zeroed in the condition
    assert torch.all(cond["pose"][:, 5:14] == 0)


@pytest.mark.parametrize("T,h,hc,hl", [(200, 50, 10, 10), (37, 50, 10, 10), (120, 50, 0, 0), (101, 30, 6, 6),
                                       (1, 5, 1, 1)])
def test_window_split_covers_every_frame_once(T, h, hc, hl):
    steps = window_split(T, h, hc, hl)
    filled = torch.zeros(T, dtype=torch.long)
    prev_end = 0
    for a, f0, f1 in steps:
        assert f0 == prev_end and f1 > f0 and a <= f0 and f1 <= min(a + h, T)
        assert f0 - a <= hc or a == 0 or a + h == T  # the last window may look further back
        filled[f0:f1] += 1
        prev_end = f1
    assert torch.all(filled == 1)


def test_infill_keeps_visible_frames(model):
    torch.manual_seed(1)
    T = 75
    pose = torch.randn(T, 23, 3) * 0.3
    vis = torch.ones(T, dtype=torch.bool)
    vis[10:30] = False
    vis[50:52] = False
    vis[70:] = False
    out = infill(model, pose, vis, num_samples=2, seed=0, check_frames=0)  # the network, unchecked
    assert out.shape == (2, T, 23, 3) and torch.isfinite(out).all()
    assert torch.equal(out[:, vis], pose[vis].expand(2, -1, -1, -1))
    assert not torch.allclose(out[0, ~vis], out[1, ~vis])  # two different samples
    # deterministic given the seed; numpy input works
    assert torch.equal(infill(model, pose.numpy(), vis.numpy(), num_samples=2, seed=0, check_frames=0), out)
    # all visible: returned as is
    assert torch.equal(infill(model, pose, torch.ones(T, dtype=torch.bool))[0], pose)


def test_infill_unconditional_and_short(model):
    pose = torch.randn(45, 23, 3) * 0.3
    none = torch.zeros(45, dtype=torch.bool)
    out = infill(model, pose, none, window=20, context=0, lookahead=0, num_samples=2, seed=0)
    assert out.shape == (2, 45, 23, 3) and torch.isfinite(out).all()
    out = infill(model, pose[:7], torch.tensor([1, 0, 0, 1, 0, 0, 1], dtype=torch.bool), mean=True)
    assert out.shape == (1, 7, 23, 3) and torch.isfinite(out).all()
    with pytest.raises(ValueError):
        infill(model, pose, none[:10])


def test_eval_step_metrics(model):
    for m in model.val_metrics.values():
        m.reset()
    model._eval_step(_batch(), 0, "val", model.val_metrics)
    vals = {k: float(m.compute()) for k, m in model.val_metrics.items()}
    assert set(vals) == {"recon", "sample", "single", "slerp", "hold"}
    assert vals["sample"] <= vals["single"] + 1e-6  # best-of-3 includes the single sample
    assert all(math.isfinite(v) and v > 0 for v in vals.values())


def test_baselines():
    vis = torch.tensor([[False, True, False, False, True, False]])
    prev, nxt = nearest_visible(vis)
    assert prev.tolist() == [[-1, 1, 1, 1, 4, 4]] and nxt.tolist() == [[1, 1, 4, 4, 4, 6]]
    pose = torch.zeros(1, 6, 23, 3)
    pose[0, 1, :, 2] = 0.3
    pose[0, 4, :, 2] = 0.9
    s = slerp_infill(pose, vis)
    assert torch.allclose(s[0, 2, :, 2], torch.full((23,), 0.5), atol=1e-5)
    assert torch.allclose(s[0, 3, :, 2], torch.full((23,), 0.7), atol=1e-5)
    assert torch.allclose(s[0, 0], pose[0, 1]) and torch.allclose(s[0, 5], pose[0, 4])
    h = hold_infill(pose, vis)
    assert torch.equal(h[0, 2], pose[0, 1]) and torch.equal(h[0, 5], pose[0, 4]) and torch.equal(h[0, 0], pose[0, 1])
    assert torch.equal(slerp_infill(pose, torch.zeros(1, 6, dtype=torch.bool)), torch.zeros_like(pose))


# -- residual structure, free bits, KL annealing ------------------------------------------------------------
def _residual(**kw):
    torch.manual_seed(0)
    return InfillerModule(body={"name": "skeleton"}, net={**TINY, "residual": True}, window=20, **kw).eval()


def test_untrained_residual_infiller_is_slerp():
    m = _residual()
    b = _batch(B=2, T=20)
    b["pad_mask"][:] = True
    vis = torch.ones(2, 20, dtype=torch.bool)
    vis[0, 3:11] = False
    vis[1, 12:19] = False  # a gap ending one frame before the window's end
    b["vis_mask"] = vis
    want = slerp_infill(b["body_pose"], vis)
    for s in range(2):
        out = infill(m, b["body_pose"][s], vis[s], num_samples=3, seed=1)
        occ = ~vis[s]
        assert torch.allclose(out[:, occ], want[s, occ].expand(3, -1, -1, -1), atol=1e-5)
        assert torch.equal(out[:, vis[s]], b["body_pose"][s, vis[s]].expand(3, -1, -1, -1))  # visible kept
    # and the network's own decode (every frame, 6D) is the slerp baseline
    cond, _ = m.batch_cond(b)
    y = m.net.sample(cond, 2, generator=torch.Generator().manual_seed(0))
    assert torch.allclose(y, aa_to_rot6d(want).flatten(-2).repeat(2, 1, 1), atol=1e-5)


def test_residual_infiller_learns_a_correction():
    m = _residual()
    cond, target = m.batch_cond(_batch())
    m.train()
    out = m.net(cond, target)
    out.loss.backward()
    last = m.net.dec_out.net[-1]
    assert last.weight.grad.abs().sum() > 0  # the zero-initialised correction layer is trained
    m.zero_grad()


def test_free_bits_raise_the_kl_term():
    from glamr.models.cvae import DiagGaussian

    m = _residual(kl_free_bits=0.5)
    q = DiagGaussian(torch.tensor([[0.1, 2.0, 0.0]]), torch.zeros(1, 3))
    p = DiagGaussian(torch.zeros(1, 3), torch.zeros(1, 3))
    pen, kl = m.net.kl_penalty(q, p)
    per_dim = torch.tensor([0.005, 2.0, 0.0])  # 0.5 * mu^2
    assert torch.allclose(kl, per_dim.sum())
    assert torch.allclose(pen, per_dim.clamp(min=0.5).sum())  # 0.5 + 2.0 + 0.5
    m.net.free_bits = 0.0
    pen0, _ = m.net.kl_penalty(q, p)
    assert torch.allclose(pen0, kl)


def test_kl_annealing_scales_the_kl_weight():
    m = _residual(kl_anneal_steps=10, kl_weight=0.5)
    assert [m.kl_scale(s) for s in (0, 5, 10, 20)] == [0.0, 0.5, 1.0, 1.0]
    assert _residual().kl_scale(0) == 1.0
    cond, target = m.batch_cond(_batch())
    m.train()
    torch.manual_seed(3)
    m.net.kl_scale = m.kl_scale(0)
    l0 = m.net(cond, target)
    torch.manual_seed(3)
    m.net.kl_scale = m.kl_scale(5)
    l5 = m.net(cond, target)
    assert torch.allclose(l0.loss, l0.terms["recon"])  # no KL term at step 0
    assert torch.allclose(l5.loss, l5.terms["recon"] + 0.25 * l5.terms["kl"], atol=1e-6)


def test_infiller_config_keys_compose(cfg_factory):
    from hydra.utils import instantiate

    cfg = cfg_factory("train", ["experiment=infiller_cpu", "model.net.d_model=16", "model.net.nhead=2",
                                "model.net.ff_dim=32", "model.net.mlp_hidden=[32,16]", "model.net.latent_dim=8"])
    assert cfg.model.net.residual is True and cfg.model.kl_free_bits == 0.1 and cfg.model.kl_anneal_steps == 100
    assert cfg.model.joint_loss_weight == 1.0
    cfg = cfg_factory("train", ["experiment=infiller_cpu", "model.net.d_model=16", "model.net.nhead=2",
                                "model.net.ff_dim=32", "model.net.mlp_hidden=[32,16]", "model.net.latent_dim=8",
                                "model.net.residual=false", "model.kl_free_bits=0.25", "model.kl_anneal_steps=7",
                                "model.joint_loss_weight=3.0"])
    m = instantiate(cfg.model, _recursive_=False)
    assert m.net.residual is False and m.net.free_bits == 0.25 and m.kl_scale(7) == 1.0 and m.kl_scale(0) == 0.0
    assert m.net.joint_weight == 3.0
    # the direct network does not start at slerp (its last layer is not zero)
    assert m.net.dec_out.net[-1].weight.abs().sum() > 0


def test_checkpoint_structure_mismatch_is_one_line():
    from glamr.utils.errors import UserError

    m = _residual()
    with pytest.raises(UserError, match="model.net.residual=false"):
        m.on_load_checkpoint({"hyper_parameters": {"net": dict(TINY)}})
    m.on_load_checkpoint({"hyper_parameters": {"net": {**TINY, "residual": True}}})


def test_joint_loss_weight_adds_the_joint_error():
    m = _residual(joint_loss_weight=2.0)
    b = _batch()
    cond, target = m.batch_cond(b)
    pred = target + 0.1
    loss, terms = m.net.reconstruction_loss(pred, target, cond)
    w = cond["pad"].float()
    se6 = (((pred - target) ** 2).mean(-1) * w).sum() / w.sum()
    sj = ((m.joints(pred, b["betas"]) - m.joints(target, b["betas"])) ** 2).sum(-1).mean(-1)
    joint = (sj * w).sum() / w.sum()
    assert joint > 0 and torch.allclose(terms["joint"], joint) and torch.allclose(loss, se6 + 2.0 * joint)
    assert torch.allclose(_residual().net.reconstruction_loss(pred, target, cond)[0], se6)


def _spread(m):
    """A residual infiller whose correction depends on the latent (the untrained one is slerp whatever z is)."""
    torch.manual_seed(1)
    torch.nn.init.normal_(m.net.dec_out.net[-1].weight, std=0.1)
    return m


def test_best_of_scores_the_best_prior_sample_of_each_window():
    m = _spread(_residual(best_of=4, joint_loss_weight=1.5))  # eval mode: no dropout in the comparison
    cond, target = m.batch_cond(_batch())
    torch.manual_seed(5)
    bom = m.net.best_of_loss(cond, target)
    torch.manual_seed(5)
    z = m.net.prior(cond).rsample(4)  # (K, B, Z), the same draws
    rows = []
    for k in range(4):
        loss_k = [m.net.reconstruction_loss(m.net.decode(z[k, b:b + 1], {n: v[b:b + 1] for n, v in cond.items()}),
                                            target[b:b + 1], {n: v[b:b + 1] for n, v in cond.items()})[0]
                  for b in range(target.shape[0])]
        rows.append(torch.stack(loss_k))
    per = torch.stack(rows)  # (K, B) each window's loss for each sample
    assert torch.allclose(bom, per.amin(0).mean(), atol=1e-6)
    assert bom < per.mean() - 1e-6  # the samples differ; the best is below their mean
    # the training loss carries it with its weight (the same draws: the posterior's sample, then the K prior
    # samples); evaluation and best_of=0 do not
    from glamr.models.cvae import CVAE

    m.net.best_of_weight = 0.5
    m.train()
    torch.manual_seed(2)
    out = m.net(cond, target)
    torch.manual_seed(2)
    base = CVAE.forward(m.net, cond, target)
    bom2 = m.net.best_of_loss(cond, target)
    assert torch.allclose(out.terms["best_of"], bom2) and torch.allclose(out.loss, base.loss + 0.5 * bom2, atol=1e-6)
    assert float(out.terms["best_of"]) > 0
    m.eval()
    assert "best_of" not in m.net(cond, target).terms
    m0 = _residual()
    m0.train()
    assert "best_of" not in m0.net(cond, target).terms


def test_best_of_trains_the_prior():
    """Without a KL term the plain loss does not reach the prior (only the posterior's sample is decoded); the
    best-of term does."""
    for best_of, expect in ((0, False), (3, True)):
        m = _spread(_residual(best_of=best_of, kl_weight=0.0))
        m.train()
        cond, target = m.batch_cond(_batch())
        m.net(cond, target).loss.backward()
        g = m.net.prior_head.mu.weight.grad
        assert (g is not None and bool(g.abs().sum() > 0)) == expect


def test_bad_best_of_is_one_line():
    from glamr.utils.errors import UserError

    with pytest.raises(UserError, match="model.best_of=-1"):
        _residual(best_of=-1)


# -- the check against slerp ---------------------------------------------------------------------------------
def test_pseudo_gap_mask_hides_frames_beside_every_gap():
    vis = torch.tensor([1, 1, 1, 1, 0, 0, 1, 1, 1, 1, 1, 0], dtype=torch.bool)
    want = torch.tensor([1, 1, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0], dtype=torch.bool)
    assert torch.equal(pseudo_gap_mask(vis, 2), want)
    assert torch.equal(pseudo_gap_mask(vis, 0), vis)
    pad = torch.tensor([1] * 10 + [0, 0], dtype=torch.bool)  # padded frames are no gap
    assert torch.equal(pseudo_gap_mask(vis & pad, 1, pad), torch.tensor([1, 1, 1, 0, 0, 0, 0, 1, 1, 1, 0, 0],
                                                                         dtype=torch.bool))


def _smooth_motion(T=60):
    t = torch.arange(T, dtype=torch.float32)[:, None, None]
    return 0.4 * torch.sin(2 * math.pi * t / 40 + torch.arange(23.0)[None, :, None] * 0.3) * torch.ones(1, 1, 3)


def test_the_check_falls_back_to_slerp_where_the_network_is_worse(model):
    # an untrained direct network fills smooth motion far worse than slerp: every sample is the slerp
    pose = _smooth_motion()
    vis = torch.ones(60, dtype=torch.bool)
    vis[22:34] = False
    assert not slerp_check(model, aa_to_rot6d(pose).flatten(-2), vis, 6, 1.1, window=20, context=4, lookahead=4)
    out = infill(model, pose, vis, num_samples=2, seed=0)
    want = slerp_infill(pose[None], vis[None])[0]
    assert torch.allclose(out, want.expand(2, -1, -1, -1), atol=1e-5)
    # with no check (or an unreachable margin) it is the network's own fill again
    net = infill(model, pose, vis, num_samples=2, seed=0, check_frames=0)
    assert not torch.allclose(net[:, ~vis], want[~vis].expand(2, -1, -1, -1), atol=1e-2)
    assert torch.equal(infill(model, pose, vis, num_samples=2, seed=0, check_margin=1e9), net)
    # the decision on its own, and handed back so that a second call does not check again
    assert not keeps_network(model, pose, vis)
    assert keeps_network(model, pose, vis, check_frames=0) and keeps_network(model, pose, vis, check_margin=1e9)
    assert keeps_network(model, pose, torch.ones(60, dtype=torch.bool))  # no gap: nothing to decide
    assert torch.equal(infill(model, pose, vis, num_samples=2, seed=0, network=False), out)
    assert torch.equal(infill(model, pose, vis, num_samples=2, seed=0, network=True), net)


def test_the_check_keeps_a_network_that_beats_slerp(monkeypatch):
    # a "network" that decodes the true motion wins on the hidden frames and is kept
    m = _residual(check_frames=4)
    pose = _smooth_motion()
    truth = aa_to_rot6d(pose).flatten(-2)
    vis = torch.ones(60, dtype=torch.bool)
    vis[22:34] = False
    monkeypatch.setattr(m.net, "decode", lambda z, cond: truth[:cond["pose"].shape[1]].expand(z.shape[0], -1, -1))
    assert slerp_check(m, truth, vis, 4, 1.0, window=60, context=0, lookahead=0)
    out = infill(m, pose, vis, num_samples=1, seed=0, window=60, context=0, lookahead=0)
    assert torch.allclose(aa_to_rot6d(out[0]).flatten(-2), truth, atol=1e-4)


def test_the_test_step_reports_the_checked_metrics(model):
    from glamr.utils.errors import UserError

    b = _batch(B=4)
    b["seq"] = torch.tensor([0, 0, 1, 1])
    for margin, want in ((1e-9, "slerp"), (1e9, "sample")):
        m = InfillerModule(body={"name": "skeleton"}, net=TINY, window=20, num_samples=3, check_margin=margin).eval()
        m.load_state_dict(model.state_dict())
        for k in m.test_metrics.values():
            k.reset()
        m.on_test_epoch_start()
        m._eval_step(b, 0, "test", m.test_metrics)
        rows = m._checked_metrics()
        assert rows["check_fallback"] == (1.0 if want == "slerp" else 0.0)
        assert rows["checked"] == pytest.approx(float(m.test_metrics[want].compute()), rel=1e-5)
    with pytest.raises(UserError, match="model.check_frames=-1"):
        InfillerModule(body={"name": "skeleton"}, net=TINY, window=20, check_frames=-1)


def test_gap_posterior_reads_only_what_the_visible_frames_slerp_misses():
    """``posterior_input=gap``: q(z | .) sees the true pose minus the visible frames' slerp on the hidden
    frames (and where they are); ``pose`` (the paper's) sees the true pose of every frame."""
    batch = _batch()
    torch.manual_seed(0)
    gap = InfillerModule(body={"name": "skeleton"}, net={**TINY, "residual": True, "posterior_input": "gap"},
                         window=20).eval()
    torch.manual_seed(0)
    pose = InfillerModule(body={"name": "skeleton"}, net={**TINY, "residual": True}, window=20).eval()
    assert gap.net.posterior_input == "gap" and pose.net.posterior_input == "pose"
    cond, target = gap.batch_cond(batch)
    seen = cond["vis"][..., None]
    moved_seen = target + 0.5 * seen  # the true pose changed on visible frames only
    moved_hidden = target + 0.5 * ~seen
    with torch.no_grad():
        q = gap.net.posterior(cond, target).mu
        # the visible frames' truth is the condition: the gap posterior does not read it again
        assert torch.allclose(gap.net.posterior(cond, moved_seen).mu, q, atol=1e-6)
        assert not torch.allclose(gap.net.posterior(cond, moved_hidden).mu, q, atol=1e-3)
        pc, pt = pose.batch_cond(batch)
        assert not torch.allclose(pose.net.posterior(pc, moved_seen).mu, pose.net.posterior(pc, pt).mu, atol=1e-3)


def test_posterior_input_bad_value_and_old_checkpoints():
    from glamr.utils.errors import UserError

    with pytest.raises(UserError, match="model.net.posterior_input='truth'"):
        InfillerModule(body={"name": "skeleton"}, net={**TINY, "posterior_input": "truth"}, window=20)
    # a checkpoint written before the key (its net has no posterior_input) rebuilds the paper's posterior
    old = InfillerModule(body={"name": "skeleton"}, net={**TINY, "residual": True}, window=20)
    assert old.net.posterior_input == "pose" and old.net.post_in.net[0].in_features == 138
