"""Checkpoints: read without running code, refused or mismatched in one line (exit 2), ``last.ckpt`` is the
true last state, a resume/score with the wrong model names the keys and the command that works, and
``train=false ckpt_path=X`` scores that checkpoint. Tiny networks, a few batches, CPU, tmp folders."""
from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
from pathlib import Path

import lightning
import pytest
import torch
from omegaconf import OmegaConf

from conftest import REPO, compose, save_tiny_checkpoint
from test_train_models import _overrides

torch.set_num_threads(1)


class Payload:
    """Unpickling this creates ``path``: stands for any code a hostile checkpoint would run."""

    def __init__(self, path: Path) -> None:
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def _cli(args: list[str], cwd: Path, timeout: int = 300) -> subprocess.CompletedProcess:
    env = dict(os.environ, OMP_NUM_THREADS="1", HYDRA_FULL_ERROR="0", PYTHONPATH=str(REPO / "src"))
    return subprocess.run([sys.executable, str(REPO / "train.py"), *args, f"paths.log_dir={cwd}",
                           f"paths.cache_dir={cwd}/cache"], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)


def _one_error_line(proc: subprocess.CompletedProcess) -> str:
    assert proc.returncode == 2, proc.stderr[-2000:]
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr[-2000:]
    return lines[0]


def _tiny_module(model: str):
    import hydra

    cfg = compose("train", _overrides(model))
    return hydra.utils.instantiate(cfg.model, _recursive_=False), cfg


def _hostile(tmp_path: Path, model: str = "infiller") -> tuple[Path, Path]:
    """A working tiny checkpoint with an injected ``__reduce__`` payload; the payload's marker file."""
    module, _ = _tiny_module(model)
    marker = tmp_path / "payload-ran"
    ckpt = {"state_dict": module.state_dict(), "hyper_parameters": dict(module.hparams),
            "pytorch-lightning_version": lightning.__version__, "epoch": 0, "global_step": 0,
            "extra": Payload(marker)}
    path = tmp_path / "hostile.ckpt"
    torch.save(ckpt, path)
    return path, marker


def test_payload_would_run_without_weights_only(tmp_path):
    """The hostile file is real: loading it the old way (weights_only=False) runs the payload."""
    path, marker = _hostile(tmp_path)
    torch.load(path, weights_only=False)
    assert marker.is_file()


def test_injected_payload_is_refused_everywhere(tmp_path):
    from glamr.models.infiller import InfillerModule
    from glamr.optimize import load_network
    from glamr.utils.checkpoint import load_module
    from glamr.utils.errors import UserError

    path, marker = _hostile(tmp_path)
    with pytest.raises(UserError, match=r"refused, it names the Python object io\.open"):
        load_module(InfillerModule, path, "infiller_ckpt")
    with pytest.raises(UserError, match="refused") as e:  # optimize.py and demo.py load networks through this
        load_network(OmegaConf.create({"infiller_ckpt": str(path)}), "infiller_ckpt")
    assert str(path) in str(e.value) and "infiller_ckpt" in str(e.value)
    assert not marker.exists()
    # train.py: resuming from it and scoring it
    for extra in ([], ["train=false"]):
        line = _one_error_line(_cli([*_overrides("infiller"), f"ckpt_path={path}", *extra], tmp_path))
        assert str(path) in line and "refused" in line and "io.open" in line
    assert not marker.exists()


@pytest.mark.parametrize("model", ["infiller", "traj_pred"])
def test_real_tiny_checkpoint_loads(tmp_path, model):
    """A checkpoint glamr's training wrote (Lightning's full state) reads with weights_only=True."""
    import hydra

    from glamr.optimize import load_network
    from glamr.train import train
    from glamr.utils.checkpoint import load_module, read_checkpoint

    cfg = compose("train", _overrides(model, ["trainer.max_epochs=1", "test=false"]), output_dir=tmp_path)
    train(cfg)
    last = tmp_path / "checkpoints" / "last.ckpt"
    state = read_checkpoint(last)
    assert {"loops", "callbacks", "optimizer_states"} <= set(state) and state["global_step"] == 2
    cls = hydra.utils.get_class(cfg.model._target_)
    net = load_module(cls, last)
    assert all(torch.equal(v, net.state_dict()[k]) for k, v in state["state_dict"].items())
    key = "infiller_ckpt" if model == "infiller" else "traj_pred_ckpt"
    loaded = load_network(OmegaConf.create({key: str(last)}), key)
    assert not loaded.training and type(loaded) is cls


def test_corrupt_and_wrong_model_checkpoints_one_line(tmp_path):
    from glamr.models.traj_pred import TrajPredModule
    from glamr.optimize import load_network
    from glamr.utils.errors import UserError

    inf, _ = _tiny_module("infiller")
    good = tmp_path / "inf.ckpt"
    save_tiny_checkpoint(inf, good)
    corrupt = tmp_path / "corrupt.ckpt"
    corrupt.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    line = _one_error_line(_cli([*_overrides("infiller"), f"ckpt_path={corrupt}"], tmp_path))
    assert line.startswith(f"error: {corrupt}: not a readable checkpoint (corrupt or truncated") and "ckpt_path=" in line
    # an infiller checkpoint where a trajectory predictor is expected
    line = _one_error_line(_cli([*_overrides("traj_pred"), f"ckpt_path={good}"], tmp_path))
    assert str(good) in line and "different network" in line and "model=/experiment=" in line
    with pytest.raises(UserError, match="different network than TrajPredModule") as e:
        load_network(OmegaConf.create({"traj_pred_ckpt": str(good)}), "traj_pred_ckpt")
    assert "\n" not in str(e.value) and "context_frac" in str(e.value)
    with pytest.raises(UserError, match="not a readable checkpoint"):
        load_network(OmegaConf.create({"traj_pred_ckpt": str(corrupt)}), "traj_pred_ckpt")
    assert issubclass(TrajPredModule, lightning.LightningModule)
    # the right settings but weights of another shape (Lightning would print one "size mismatch" per tensor)
    state = torch.load(good, weights_only=True)
    name = next(k for k in state["state_dict"] if k.startswith("net."))
    state["state_dict"][name] = torch.zeros(3, 5)
    bad = tmp_path / "reshaped.ckpt"
    torch.save(state, bad)
    from glamr.train import train

    with pytest.raises(UserError, match=f"its weights do not fit InfillerModule .*e.g. {name}") as e:
        train(compose("train", _overrides("infiller", [f"ckpt_path={bad}"]), output_dir=tmp_path / "o"))
    assert "\n" not in str(e.value)
    with pytest.raises(UserError, match="its weights do not fit InfillerModule"):
        load_network(OmegaConf.create({"infiller_ckpt": str(bad)}), "infiller_ckpt")


def test_last_ckpt_is_the_true_last_state(tmp_path):
    """The monitored metric never improves after epoch 0 (the hold baseline does not depend on the network):
    best stays at step 2, last.ckpt must hold the state after the third epoch (step 6)."""
    from glamr.train import train
    from glamr.utils.checkpoint import read_checkpoint

    cfg = compose("train", _overrides("infiller", ["trainer.max_epochs=3", "test=false",
                                                   "callbacks.model_checkpoint.monitor=val/hold_pa_mpjpe"]),
                  output_dir=tmp_path)
    train(cfg)
    ckpts = tmp_path / "checkpoints"
    (best,) = ckpts.glob("best-*.ckpt")
    assert best.name == "best-000.ckpt" and read_checkpoint(best)["global_step"] == 2
    last = read_checkpoint(ckpts / "last.ckpt")
    assert last["global_step"] == 6 and last["epoch"] == 2


def test_resume_with_the_wrong_model_names_keys_and_the_command(tmp_path):
    """A run trained with its own model settings, resumed as ``python train.py model=infiller ckpt_path=...``
    (the README's line): one line, exit 2; the command it prints resumes the run."""
    run_dir = tmp_path / "first"
    proc = _cli([*_overrides("infiller"), "trainer.max_epochs=1", "test=false", f"hydra.run.dir={run_dir}"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    last = run_dir / "checkpoints" / "last.ckpt"
    assert (run_dir / "config.yaml").is_file() and last.is_file()

    line = _one_error_line(_cli(["model=infiller", f"ckpt_path={last}", "trainer.max_epochs=2"], tmp_path))
    assert str(last) in line and "model.net.d_model=16 (config: 256)" in line
    assert "size mismatch" not in line
    cmd = shlex.split(line.split("to resume it run: ", 1)[1])
    assert cmd[:2] == ["python", "train.py"] and f"ckpt_path={last}" in cmd and "trainer.max_epochs=2" in cmd
    assert "model.net.d_model=16" in cmd  # the run's own overrides (from its .hydra record)

    resumed = tmp_path / "resumed"
    proc = _cli([*cmd[2:], f"hydra.run.dir={resumed}", "test=false"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    from glamr.utils.checkpoint import read_checkpoint

    assert read_checkpoint(resumed / "checkpoints" / "last.ckpt")["global_step"] == 4


def test_mismatch_without_a_run_record_sets_the_keys(tmp_path):
    """An exported checkpoint (no run folder): the command sets the differing keys to the checkpoint's values."""
    from glamr.train import train
    from glamr.utils.errors import UserError

    module, _ = _tiny_module("infiller")
    path = tmp_path / "exported.ckpt"
    save_tiny_checkpoint(module, path)
    cfg = compose("train", ["model=infiller", f"ckpt_path={path}", "train=false"], output_dir=tmp_path / "o")
    with pytest.raises(UserError) as e:
        train(cfg)
    msg = str(e.value)
    assert "to score it run: python train.py" in msg and msg.endswith(f"ckpt_path={path} train=false")
    cmd = shlex.split(msg.split("run: python train.py ", 1)[1])
    fixed = compose("train", cmd, output_dir=tmp_path / "o")
    from glamr.utils.checkpoint import model_differences

    assert model_differences(dict(module.hparams), fixed.model, ("num_samples", "monitor", "sweep_metrics",
                                                                 "optimizer")) == []


def test_scoring_a_checkpoint_equals_the_trained_runs_test_score(tmp_path):
    from glamr.train import train
    from glamr.utils.errors import UserError

    trained = train(compose("train", _overrides("infiller", ["trainer.max_epochs=2"]), output_dir=tmp_path / "a"))
    (best,) = (tmp_path / "a" / "checkpoints").glob("best-*.ckpt")
    scored = train(compose("train", _overrides("infiller", ["train=false", f"ckpt_path={best}"]),
                           output_dir=tmp_path / "b"))
    test_keys = [k for k in trained if k.startswith("test/")]
    assert {"test/sample_pa_mpjpe", "test/recon_pa_mpjpe"} <= set(test_keys)
    assert {k: scored[k] for k in test_keys} == {k: trained[k] for k in test_keys}
    summary = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert summary["tested_ckpt"] == str(best) and summary["best_ckpt"] is None
    # an untrained network of the same shape scores differently: the checkpoint was used
    untrained = train(compose("train", _overrides("infiller", ["train=false", f"ckpt_path={_untrained(tmp_path)}"]),
                              output_dir=tmp_path / "c"))
    assert untrained["test/recon_pa_mpjpe"] != trained["test/recon_pa_mpjpe"]
    with pytest.raises(UserError, match="train=false tests a trained network: set ckpt_path="):
        train(compose("train", _overrides("infiller", ["train=false"]), output_dir=tmp_path / "d"))


def _untrained(tmp_path: Path) -> Path:
    torch.manual_seed(123)
    module, _ = _tiny_module("infiller")
    path = tmp_path / "untrained.ckpt"
    save_tiny_checkpoint(module, path)
    return path


def test_a_checkpoint_written_before_a_key_holds_its_legacy_value():
    """An infiller checkpoint without ``net.posterior_input`` holds the paper's posterior: a config that builds
    the ``gap`` posterior differs from it (and names the key), one with ``pose`` does not."""
    from glamr.models.infiller import InfillerModule
    from glamr.utils.checkpoint import model_differences

    module, _ = _tiny_module("infiller")
    saved = dict(module.hparams)
    saved["net"] = {k: v for k, v in saved["net"].items() if k != "posterior_input"}  # written before the key
    free = ("num_samples", "monitor", "sweep_metrics", "optimizer")
    cfg = compose("train", _overrides("infiller"))
    assert cfg.model.net.posterior_input == "gap"
    assert model_differences(saved, cfg.model, free) == [("net.posterior_input", "pose", "gap")]
    cfg = compose("train", _overrides("infiller", ["model.net.posterior_input=pose"]))
    assert model_differences(saved, cfg.model, free) == []
    assert InfillerModule(**saved).net.posterior_input == "pose"
