"""Motion infiller: network, sliding-window ``infill``, baselines (tiny sizes, random tensors)."""
from __future__ import annotations

import math

import pytest
import torch

from glamr.geometry import aa_to_rot6d
from glamr.geometry import nearest_visible
from glamr.models.baselines import hold_infill, slerp_infill
from glamr.models.infiller import InfillerModule, infill, window_split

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
    out = infill(model, pose, vis, num_samples=2, seed=0)
    assert out.shape == (2, T, 23, 3) and torch.isfinite(out).all()
    assert torch.equal(out[:, vis], pose[vis].expand(2, -1, -1, -1))
    assert not torch.allclose(out[0, ~vis], out[1, ~vis])  # two different samples
    # deterministic given the seed; numpy input works
    assert torch.equal(infill(model, pose.numpy(), vis.numpy(), num_samples=2, seed=0), out)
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
    assert set(vals) == {"recon", "sample", "slerp", "hold"}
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
