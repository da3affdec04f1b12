"""What a training run prints and needs: each Lightning line once, no adverts or wandb deprecation notices,
the csv logger by default (no extra package), and one line naming the extra when wandb / smplx is missing.
Tiny runs of the real ``train.py``, output captured."""
from __future__ import annotations

import os
import subprocess
import sys
import tomllib

import pytest

from conftest import REPO, compose
from test_train_models import _overrides

NOISE = ("litlogger", "💡", "LeafSpec", "anonymous setting", "`resume` will be ignored", "deprecated", "INFO: ")


def _run(tmp_path, *extra: str) -> str:
    env = dict(os.environ, OMP_NUM_THREADS="1", HYDRA_FULL_ERROR="0", PYTHONPATH=str(REPO / "src"))
    for k in ("WANDB_SILENT", "WANDB_MODE"):  # the run must be quiet by itself, not through test settings
        env.pop(k, None)
    cmd = [sys.executable, str(REPO / "train.py"), *_overrides("infiller"), "trainer.max_epochs=1",
           f"hydra.run.dir={tmp_path}/run", f"paths.log_dir={tmp_path}", f"paths.cache_dir={tmp_path}/cache", *extra]
    proc = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout + proc.stderr


def _assert_quiet(out: str) -> None:
    for line in ("`Trainer.fit` stopped: `max_epochs=1` reached.", "GPU available: False, used: False",
                 "Loaded model weights from the checkpoint at"):
        assert out.count(line) == 1, (line, out[-3000:])
    for noise in NOISE:
        assert noise not in out, (noise, out[-3000:])


def test_default_run_prints_each_line_once_and_logs_to_csv(tmp_path):
    out = _run(tmp_path)
    _assert_quiet(out)
    run = tmp_path / "run"
    assert list(run.glob("csv/*/metrics.csv")) and not (run / "wandb").exists()
    # the Hydra-formatted line went to the run's log file too
    assert "`Trainer.fit` stopped" in (run / "train.log").read_text()


def test_wandb_run_prints_no_deprecation_notices(tmp_path):
    pytest.importorskip("wandb")
    out = _run(tmp_path, "logger=wandb")
    _assert_quiet(out)
    assert "wandb: WARNING" not in out
    assert list((tmp_path / "run" / "wandb").glob("offline-run-*"))


def test_default_logger_needs_no_extra_package():
    cfg = compose("train")
    assert [n._target_ for n in cfg.logger.values()] == ["lightning.pytorch.loggers.csv_logs.CSVLogger"]
    meta = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    core = " ".join(meta["dependencies"])
    assert "wandb" not in core and "smplx" not in core
    assert meta["optional-dependencies"]["wandb"] == ["wandb>=0.16"]
    assert meta["optional-dependencies"]["smpl"] == ["smplx>=0.1.28"]
    extras = next(ln for ln in (REPO / "Makefile").read_text().splitlines() if ln.startswith("EXTRAS ?="))
    assert set(extras.split("=", 1)[1].strip().split(",")) >= {"dev", "video", "smpl", "wandb"}


def test_missing_wandb_or_smplx_is_one_line(monkeypatch, tmp_path):
    import hydra

    from glamr.body import build_body_model
    from glamr.utils.errors import UserError

    monkeypatch.setitem(sys.modules, "wandb", None)  # as if not installed
    cfg = compose("train", ["logger=wandb"], output_dir=tmp_path)
    with pytest.raises(hydra.errors.InstantiationException) as e:
        hydra.utils.instantiate(cfg.logger.wandb)
    assert isinstance(e.value.__cause__, UserError) and "pip install 'glamr[wandb]'" in str(e.value.__cause__)
    from glamr.train import instantiate

    with pytest.raises(UserError, match=r"logger=wandb needs the wandb package: pip install 'glamr\[wandb\]'"):
        instantiate(cfg.logger.wandb)
    monkeypatch.setattr("lightning.fabric.loggers.tensorboard._TENSORBOARD_AVAILABLE", False)
    monkeypatch.setattr("lightning.fabric.loggers.tensorboard._TENSORBOARDX_AVAILABLE", False)
    tb = compose("train", ["logger=tensorboard"], output_dir=tmp_path).logger.tensorboard
    with pytest.raises(UserError, match=r"TensorBoardLogger cannot start: .*tensorboard.*; install it"):
        instantiate(tb)
    monkeypatch.setitem(sys.modules, "smplx", None)
    with pytest.raises(UserError, match=r"body=smpl needs the smplx package: pip install 'glamr\[smpl\]'"):
        build_body_model({"name": "smpl", "model_path": str(tmp_path)})
