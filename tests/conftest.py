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


def compose(config_name: str, overrides: list[str] | None = None, output_dir: Path | None = None):
    """Compose ``conf/<config_name>.yaml`` with overrides; ``paths.output_dir`` points at ``output_dir``."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from glamr.config import config_dir, register_configs

    register_configs()
    GlobalHydra.instance().clear()
    ov = list(overrides or [])
    if output_dir is not None:
        ov += [f"paths.output_dir={output_dir}", f"paths.log_dir={output_dir}", f"paths.cache_dir={output_dir}/cache"]
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        return hydra_compose(config_name=config_name, overrides=ov)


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
