"""Typed config schemas (dataclasses in Hydra's ConfigStore).

Every YAML option of a schema-backed group starts with ``defaults: [<name>_schema, _self_]``, so a misspelt
key in a YAML file or a wrong type on the command line fails at start with a message naming the key.
Schemas live beside the group they check (``glamr.config.<group>``); ``register_configs`` stores them all.
"""
from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

from hydra.core.config_store import ConfigStore

#: schema modules, one per config group
SCHEMA_MODULES = ("body", "data", "model", "dataset", "optim")

_registered = False


def config_dir() -> str:
    """Absolute path of the repository's ``conf/`` folder (or ``$GLAMR_CONFIG_DIR``)."""
    import os

    env = os.environ.get("GLAMR_CONFIG_DIR")
    if env:
        return str(Path(env).resolve())
    return str((Path(__file__).resolve().parents[3] / "conf"))


def to_plain(x: Any) -> Any:
    """OmegaConf containers (and config dataclasses) -> plain Python dicts/lists, resolved; else unchanged."""
    from omegaconf import OmegaConf

    if OmegaConf.is_config(x):
        return OmegaConf.to_container(x, resolve=True)
    if hasattr(x, "__dataclass_fields__") and not isinstance(x, type):
        return OmegaConf.to_container(OmegaConf.structured(x), resolve=True)
    return x


def store(group: str, name: str, node: type) -> None:
    ConfigStore.instance().store(group=group, name=name, node=node)


def register_configs() -> None:
    """Store every schema once (idempotent)."""
    global _registered
    if _registered:
        return
    for mod in SCHEMA_MODULES:
        try:
            m = importlib.import_module(f"{__name__}.{mod}")
        except ModuleNotFoundError as e:  # a group without a schema module yet
            if e.name != f"{__name__}.{mod}":
                raise
            continue
        m.register()
    _registered = True
