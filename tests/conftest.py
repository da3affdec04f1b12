"""Shared test fixtures: real configs composed with Hydra's compose API, CPU, tiny sizes, tmp folders."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("WANDB_MODE", "offline")
os.environ.setdefault("WANDB_SILENT", "true")
os.environ.setdefault("WANDB_DISABLE_GIT", "true")

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
SHARED_DATA = SHARED / "data"


def compose(config_name: str, overrides: list[str] | None = None, output_dir: Path | None = None,
            return_hydra_config: bool = False):
    """Compose ``conf/<config_name>.yaml`` with overrides (:func:`glamr.config.compose`, the one helper);
    ``paths.output_dir`` / ``log_dir`` / ``cache_dir`` point into ``output_dir``."""
    from glamr.config import compose as glamr_compose

    ov = list(overrides or [])
    if output_dir is not None:
        ov += [f"paths.output_dir={output_dir}", f"paths.log_dir={output_dir}", f"paths.cache_dir={output_dir}/cache"]
    return glamr_compose(config_name, ov, return_hydra_config=return_hydra_config)


@pytest.fixture
def cfg_factory(tmp_path):
    def make(config_name: str = "train", overrides: list[str] | None = None):
        return compose(config_name, overrides, output_dir=tmp_path)

    return make


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f"{SHARED_DATA} not present")
    return SHARED_DATA


TINY_INFILLER = dict(d_model=16, nhead=2, num_layers=1, ff_dim=32, mlp_hidden=[16], latent_dim=8)
TINY_TRAJ = dict(lstm_hidden=8, lstm_layers=1, mlp_hidden=[16], latent_dim=8)


def save_tiny_checkpoint(module, path):
    """A Lightning-format checkpoint of an (untrained) module: enough for ``load_from_checkpoint``."""
    import lightning
    import torch

    torch.save({"state_dict": module.state_dict(), "hyper_parameters": dict(module.hparams),
                "pytorch-lightning_version": lightning.__version__, "epoch": 0, "global_step": 0}, path)


def write_tiny_checkpoints(folder: Path) -> tuple[Path, Path]:
    """Untrained tiny infiller and trajectory predictor: the pipeline tests check plumbing, not quality."""
    import torch

    from glamr.models.infiller import InfillerModule
    from glamr.models.traj_pred import TrajPredModule

    torch.manual_seed(0)
    body = {"name": "skeleton", "height": 1.7}
    save_tiny_checkpoint(InfillerModule(body=body, net=TINY_INFILLER), folder / "inf.ckpt")
    save_tiny_checkpoint(TrajPredModule(body=body, net=TINY_TRAJ), folder / "traj.ckpt")
    return folder / "inf.ckpt", folder / "traj.ckpt"


@pytest.fixture(scope="module")
def tiny_ckpts(tmp_path_factory):
    return write_tiny_checkpoints(tmp_path_factory.mktemp("ckpt"))
