"""Scale-out: DDP sampling and a two-process (gloo) training run, the launcher presets, and a sharded
``optimize.py`` sweep through the submitit local launcher that a rerun skips."""
from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import torch
from lightning.pytorch.callbacks import Callback

from conftest import REPO, compose

TINY_NET = ["model.net.d_model=16", "model.net.nhead=2", "model.net.num_layers=1", "model.net.ff_dim=32",
            "model.net.mlp_hidden=[16]", "model.net.latent_dim=8", "model.num_samples=2"]
TINY_DATA = ["data.num_sequences=12", "data.num_frames=120", "data.batch_size=4", "data.val_windows=4",
             "data.test_windows=4"]


def _env(tmp_path: Path) -> dict[str, str]:
    # one BLAS thread per process: the two ranks / jobs share a small CPU
    return dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", WANDB_MODE="offline",
                PYTHONPATH=os.pathsep.join([str(REPO / "tests"), os.environ.get("PYTHONPATH", "")]))


class BatchLog(Callback):
    """Test helper: each rank writes its sampler, the number of its batches and a fingerprint of each batch."""

    def __init__(self, out_dir: str) -> None:
        self.out_dir = Path(out_dir)
        self.batches: list[str] = []

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        h = hashlib.sha1()
        for k in ("trans", "body_pose", "vis_mask"):
            h.update(batch[k].cpu().numpy().tobytes())
        self.batches.append(h.hexdigest())

    def on_train_end(self, trainer, pl_module) -> None:
        s = trainer.train_dataloader.sampler
        info = {"global_rank": trainer.global_rank, "world_size": trainer.world_size,
                "sampler": type(s).__name__, "sampler_rank": s.rank, "sampler_replicas": s.num_replicas,
                "sampler_len": len(s), "batches_per_epoch": len(trainer.train_dataloader), "batches": self.batches,
                "global_step": trainer.global_step}
        (self.out_dir / f"batches.rank{trainer.global_rank}.json").write_text(json.dumps(info))


# ------------------------------------------------------------------------------------------ DDP sampling
def test_key_sampler_shards_by_rank_and_keeps_the_total():
    from torch.utils.data import DistributedSampler

    from glamr.data.datamodule import KeySampler

    for n, world in ((10, 2), (7, 3), (5, 1)):
        samplers = [KeySampler(n, world, r) for r in range(world)]
        per_rank = -(-n // world)
        for epoch in (0, 1):
            keys = []
            for s in samplers:
                s.set_epoch(epoch)
                got = list(s)
                assert len(got) == len(s) == per_rank  # every rank the same number of batches
                keys.append(set(got))
            assert sum(map(len, keys)) == len(set().union(*keys)) == per_rank * world  # disjoint, total kept
            assert min(min(k) for k in keys) == epoch * per_rank * world  # epochs draw new keys
    assert isinstance(KeySampler(4, 2, 1), DistributedSampler)  # so Lightning does not wrap it again


def test_datamodule_ranks_draw_different_windows(cfg_factory):
    import hydra

    cfg = cfg_factory("train", ["model=infiller", *TINY_DATA, "data.frames_per_epoch=800"])
    dm = hydra.utils.instantiate(cfg.data, _recursive_=False)
    dm.setup()
    total = cfg.data.frames_per_epoch // cfg.data.window
    seen = []
    for rank in (0, 1):
        dm.trainer = SimpleNamespace(world_size=2, global_rank=rank)
        dl = dm.train_dataloader()
        assert len(dl.sampler) == total // 2  # frames_per_epoch is the total over the ranks
        seen.append(torch.cat([b["trans"].flatten(1) for b in dl]))
    a, b = seen
    assert not any(torch.equal(x, y) for x in a for y in b)  # no window drawn twice across ranks
    dm.trainer = None
    assert len(dm.train_dataloader().sampler) == total


def test_ddp_spawn_two_ranks_train_and_one_checkpoint_is_written(tmp_path):
    run = tmp_path / "run"
    steps = 4
    cmd = [sys.executable, "train.py", "model=infiller", "trainer=ddp_cpu", "logger=csv", *TINY_NET, *TINY_DATA,
           "data.frames_per_epoch=800", f"+trainer.max_steps={steps}", "trainer.enable_progress_bar=false",
           "test=false", f"+callbacks.batch_log._target_={__name__}.BatchLog",
           f"+callbacks.batch_log.out_dir={tmp_path}", f"paths.log_dir={tmp_path}",
           f"paths.cache_dir={tmp_path}/cache", f"hydra.run.dir={run}"]
    r = subprocess.run(cmd, cwd=REPO, env=_env(tmp_path), capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr[-3000:]
    logs = [json.loads((tmp_path / f"batches.rank{k}.json").read_text()) for k in (0, 1)]
    for k, info in enumerate(logs):
        assert info["world_size"] == 2 and info["global_rank"] == k
        assert info["sampler"] == "KeySampler" and (info["sampler_rank"], info["sampler_replicas"]) == (k, 2)
        assert info["global_step"] == steps and len(info["batches"]) == steps  # both ranks trained every step
    # 800 frames / window 50 = 16 windows per epoch in all: 8 per rank, 2 batches of 4
    assert sum(info["sampler_len"] for info in logs) == 16 and logs[0]["batches_per_epoch"] == 2
    assert not set(logs[0]["batches"]) & set(logs[1]["batches"]), "the two ranks saw the same windows"
    ckpts = sorted(p.name for p in (run / "checkpoints").iterdir())
    assert len(ckpts) == 2 and "last.ckpt" in ckpts and ckpts[0].startswith("best-"), ckpts  # not one per rank
    ckpt = torch.load(run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    assert ckpt["global_step"] == steps
    summary = json.loads((run / "metrics.json").read_text())
    assert Path(summary["best_ckpt"]).is_file() and "val/sample_pa_mpjpe" in summary["metrics"]
    assert [p.name for p in (run / "csv").iterdir()] == ["version_0"]  # rank zero logs


# --------------------------------------------------------------------------------------------- launchers
def test_trainer_and_launcher_presets_compose(tmp_path):
    from omegaconf import OmegaConf

    ddp = compose("train", ["trainer=ddp", "trainer.devices=4", "trainer.num_nodes=2"], output_dir=tmp_path).trainer
    assert (ddp.strategy, ddp.accelerator, ddp.devices, ddp.num_nodes) == ("ddp", "gpu", 4, 2)
    cpu = compose("train", ["trainer=ddp_cpu"], output_dir=tmp_path).trainer
    assert (cpu.strategy, cpu.accelerator, cpu.devices) == ("ddp_spawn", "cpu", 2)

    slurm = compose("train", ["hydra/launcher=slurm_ddp", "hydra.launcher.partition=gpu", "trainer=ddp",
                              "trainer.devices=4", "trainer.num_nodes=2"], return_hydra_config=True)
    local = compose("optimize", ["hydra/launcher=submitit_local"], return_hydra_config=True)
    launcher = OmegaConf.to_container(slurm.hydra.launcher, resolve=True)
    assert "SlurmLauncher" in launcher["_target_"] and launcher["partition"] == "gpu"
    # one Slurm task per GPU, as Lightning's SLURM environment expects, on trainer.num_nodes nodes
    assert (launcher["tasks_per_node"], launcher["gpus_per_node"], launcher["nodes"]) == (4, 4, 2)
    assert "LocalLauncher" in local.hydra.launcher._target_


def test_sharded_optimize_through_submitit_local_then_rerun_skips(tmp_path):
    from glamr.evaluate import evaluate
    from conftest import write_tiny_checkpoints
    from glamr.scenes.datasets import load_dataset

    write_tiny_checkpoints(tmp_path)
    data = ["dataset.num_sequences=2", "dataset.seconds=[3.0,5.0]", "dataset.people=[1,1]"]
    paths = [f"paths.log_dir={tmp_path}/out", f"paths.cache_dir={tmp_path}/cache"]
    # build the scene cache once, before the jobs start (they would all generate it at the same time)
    cfg = compose("optimize", [*data, *paths])
    scenes = load_dataset(cfg.dataset, cfg.body, None)
    assert len(scenes) == 2

    cmd = [sys.executable, "optimize.py", "-m", "hydra/launcher=submitit_local", "shard.count=2", "shard.index=0,1",
           "run=[cam_only,glamr]", "optim=fast", *data, "progress=false", f"infiller_ckpt={tmp_path}/inf.ckpt",
           f"traj_pred_ckpt={tmp_path}/traj.ckpt", *paths, f"hydra.sweep.dir={tmp_path}/sweep"]
    results = tmp_path / "out" / "optimize" / "synthetic" / "results"
    for attempt, (optimized, skipped) in enumerate(((2, 0), (0, 2))):
        r = subprocess.run(cmd, cwd=REPO, env=_env(tmp_path), capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr[-3000:]
        for k in (0, 1):  # one job per shard, one sequence each, two methods
            summary = json.loads((results / f"run.shard{k}.json").read_text())
            assert (summary["optimized"], summary["skipped"]) == (optimized, skipped), (attempt, k, summary)
        assert len(list((tmp_path / "sweep" / ".submitit").glob("*/*_result.pkl"))) == 2 * (attempt + 1)
    for method in ("cam_only", "glamr"):
        assert sorted(p.name for p in (results / method).glob("*.npz")) == sorted(f"{s.name}.npz" for s in scenes)
    assert not (results.parent / "metrics.md").exists()  # a sharded run leaves the metrics to evaluate.py
    report = evaluate(compose("evaluate", [*data, *paths, f"results={results}"]))
    assert set(report["methods"]) == {"cam_only", "glamr"}
    assert report["methods"]["glamr"]["summary"]["G-MPJPE"] is not None
    assert (results / "metrics.md").is_file()
