"""Training entry point with the model configs: every model / experiment composes, a tiny fit + test runs,
resume continues from the checkpoint's step, ``load_from_checkpoint`` rebuilds identical models, and a
two-window multirun writes its summary table. Tiny networks, a few batches, CPU, tmp folders."""
from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import hydra
import pytest
import torch

from conftest import REPO, compose

torch.set_num_threads(1)

TINY = {
    "infiller": ["model.net.d_model=16", "model.net.nhead=2", "model.net.num_layers=1", "model.net.ff_dim=32",
                 "model.net.mlp_hidden=[32,16]", "model.net.latent_dim=8", "model.num_samples=2"],
    "traj_pred": ["model.net.lstm_hidden=8", "model.net.lstm_layers=1", "model.net.mlp_hidden=[16,8]",
                  "model.net.latent_dim=4", "model.num_samples=2"],
}
DATA = ["data.num_sequences=6", "data.num_frames=90", "data.batch_size=4", "data.frames_per_epoch=400",
        "data.val_windows=4", "data.test_windows=4", "logger=csv",
        "+trainer.limit_train_batches=2", "+trainer.limit_val_batches=1", "+trainer.limit_test_batches=1"]


def _overrides(model: str, extra: list[str] | None = None) -> list[str]:
    window = 20 if model == "infiller" else 30
    return [f"model={model}", f"data.window={window}", *TINY[model], *DATA, *(extra or [])]


@pytest.mark.parametrize("experiment", sorted(p.stem for p in (REPO / "conf" / "experiment").glob("*.yaml")))
def test_experiments_compose_and_build(cfg_factory, experiment):
    cfg = cfg_factory("train", [f"experiment={experiment}"])
    paper = experiment.endswith("_paper")
    model = hydra.utils.instantiate(cfg.model, _recursive_=False)
    assert model.hparams.window == cfg.data.window == (50 if "infiller" in experiment else 100)
    if paper:
        assert cfg.trainer.max_epochs == 2000
        assert cfg.data.batch_size == (1024 if "infiller" in experiment else 256)
        assert cfg.data.frames_per_epoch == (10_000_000 if "infiller" in experiment else 2_000_000)
    net = cfg.model.net
    if "infiller" in experiment and paper:
        assert (net.d_model, net.nhead, net.num_layers, net.ff_dim, net.latent_dim) == (256, 8, 2, 512, 128)
        assert list(net.mlp_hidden) == [512, 256] and net.dropout == 0.1 and cfg.model.optimizer.lr == 1e-3
    if "traj" in experiment and paper:
        assert (net.lstm_hidden, net.lstm_layers, net.latent_dim) == (256, 2, 128) and cfg.model.optimizer.lr == 1e-4
    assert cfg.model.kl_weight == 1e-3 and cfg.trainer.gradient_clip_val == 5.0


def test_window_follows_data_window(cfg_factory):
    cfg = cfg_factory("train", ["model=infiller", "data.window=30"])
    assert cfg.model.window == 30
    assert cfg_factory("train", ["model=traj_pred"]).data.window == 100
    with pytest.raises(Exception):
        cfg_factory("train", ["model=infiller", "model.net.d_modle=3"])  # misspelt key fails loudly


def _last_ckpt(out: Path) -> Path:
    return out / "checkpoints" / "last.ckpt"


@pytest.mark.parametrize("model", ["infiller", "traj_pred"])
def test_fit_resume_and_reload(cfg_factory, tmp_path, model):
    from glamr.train import train

    cfg = cfg_factory("train", _overrides(model, ["trainer.max_epochs=1"]))
    metrics = train(cfg)
    monitor = cfg.model.monitor
    assert monitor in metrics and f"test/{monitor.split('/', 1)[1]}" in metrics
    if model == "traj_pred":  # whole held-out sequences next to the windows
        assert {"test/seq_pos_err", "test/seq_straight_pos_err", "test/seq_still_pos_err"} <= set(metrics)
    ckpt = _last_ckpt(tmp_path)
    assert ckpt.is_file() and any(p.name.startswith("best-") for p in ckpt.parent.iterdir())
    steps = torch.load(ckpt, weights_only=True)["global_step"]
    assert steps == 2

    # resume: continues at the saved step and runs only the remaining epoch
    out2 = tmp_path / "resumed"
    cfg2 = compose("train", _overrides(model, ["trainer.max_epochs=2", f"ckpt_path={ckpt}", "test=false"]),
                   output_dir=out2)
    train(cfg2)
    state = torch.load(_last_ckpt(out2), weights_only=True)
    assert state["global_step"] == 4 and state["epoch"] == 1
    rows = list(csv.DictReader(open(next(out2.rglob("metrics.csv")))))
    assert {r["epoch"] for r in rows if r.get(monitor)} == {"1"}

    # load_from_checkpoint: no arguments, identical outputs
    cls = hydra.utils.get_class(cfg.model._target_)
    a = cls.load_from_checkpoint(_last_ckpt(out2), map_location="cpu").eval()
    b = cls.load_from_checkpoint(_last_ckpt(out2), map_location="cpu").eval()
    pose = torch.randn(40, 23, 3) * 0.3
    if model == "infiller":
        from glamr.models.infiller import infill

        vis = torch.ones(40, dtype=torch.bool)
        vis[8:30] = False
        ya, yb = infill(a, pose, vis, 2, seed=3), infill(b, pose, vis, 2, seed=3)
    else:
        from glamr.models.traj_pred import predict_trajectory

        ya, yb = predict_trajectory(a, pose, seed=3)["psi"], predict_trajectory(b, pose, seed=3)["psi"]
    assert torch.equal(ya, yb)
    sd = torch.load(_last_ckpt(out2), weights_only=True)["state_dict"]
    assert all(torch.equal(v, a.state_dict()[k]) for k, v in sd.items())


def test_window_sweep_multirun(tmp_path):
    """A real ``python train.py -m`` over two tiny windows (and one failing job) writes one summary table."""
    env = dict(os.environ, OMP_NUM_THREADS="1", WANDB_MODE="offline", HYDRA_FULL_ERROR="0")
    sweep = tmp_path / "sweep"
    ov = [o for o in _overrides("infiller") if not o.startswith("data.window")]
    cmd = [sys.executable, str(REPO / "train.py"), "-m", "data.window=12,-1,16", *ov, "trainer.max_epochs=1",
           f"paths.log_dir={tmp_path}", f"paths.cache_dir={tmp_path}/cache", f"hydra.sweep.dir={sweep}"]
    proc = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((sweep / "summary.json").read_text())
    rows = {r["overrides"]["data.window"]: r for r in summary["rows"]}
    assert rows["12"]["status"] == rows["16"]["status"] == "ok" and rows["-1"]["status"] == "failed"
    assert "test/sample_pa_mpjpe" in summary["columns"] and "test/recon_pa_mpjpe" in summary["columns"]
    assert rows["12"]["metrics"]["test/sample_pa_mpjpe"] > 0
    table = (sweep / "summary.md").read_text()
    assert "data.window" in table and len(table.strip().splitlines()) == 5
    assert "run failed" in proc.stdout + proc.stderr or "error" in (proc.stdout + proc.stderr).lower()


def test_mix_training_reports_metrics_per_source(cfg_factory, tmp_path):
    from glamr.train import train

    sources = ("data.sources=[{name: walk, source: synthetic, weight: 1.0, num_sequences: 6, num_frames: 90}, "
               "{name: other, source: synthetic, weight: 1.0, num_sequences: 6, num_frames: 90, seed: 5}]")
    extra = [o for o in DATA if not o.startswith(("data.num_sequences", "data.num_frames"))]
    cfg = cfg_factory("train", ["model=infiller", "data=mix", "data.window=20", *TINY["infiller"], *extra,
                                sources, "trainer.max_epochs=1"])
    metrics = train(cfg)
    per = {k for k in metrics if k.startswith(("test/walk/", "test/other/"))}
    assert {"test/walk/slerp_pa_mpjpe", "test/other/slerp_pa_mpjpe"} <= per
    assert metrics["test/walk/slerp_pa_mpjpe"] != metrics["test/other/slerp_pa_mpjpe"]
    summary = json.loads(next(tmp_path.rglob("metrics.json")).read_text())
    assert "test/walk/slerp_pa_mpjpe" in summary["metrics"]
