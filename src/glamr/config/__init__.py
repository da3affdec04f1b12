"""Typed config schemas (dataclasses in Hydra's ConfigStore).

Every YAML option of a schema-backed group starts with ``defaults: [<name>_schema, _self_]``, so a misspelt
key in a YAML file or a wrong type on the command line fails at start with a message naming the key.
Schemas live beside the group they check (``glamr.config.<group>``); ``register_configs`` stores them all.
"""
from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any, Sequence

from hydra.core.config_store import ConfigStore

#: schema modules, one per config group (``video`` is the schema of conf/video.yaml and conf/demo.yaml)
SCHEMA_MODULES = ("body", "data", "model", "dataset", "optim")

_registered = False


#: the package that carries the configs in an installed wheel (``conf/`` mapped as package data)
CONFIG_PACKAGE = "glamr._conf"


def config_dir() -> str:
    """Absolute path of the config folder: ``$GLAMR_CONFIG_DIR``, else the configs shipped inside the
    installed package (``glamr/_conf``, Hydra's ``pkg://glamr._conf``), else the checkout's ``conf/``."""
    import os

    env = os.environ.get("GLAMR_CONFIG_DIR")
    if env:
        return str(Path(env).resolve())
    here = Path(__file__).resolve().parents[1]  # the glamr package
    packaged = here / "_conf"
    if (packaged / "train.yaml").is_file():
        return str(packaged)
    return str(here.parents[1] / "conf")


def compose(config_name: str, overrides: Sequence[str] = (), return_hydra_config: bool = False) -> Any:
    """``<config dir>/<config_name>.yaml`` composed with command-line style ``overrides``, exactly as the
    entry points see it (Hydra's compose API; every schema registered). The one compose helper of glamr:
    tests, the notebook, the benchmarks and the video pipeline call it."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    register_configs()
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=config_dir(), version_base="1.3"):
            return hydra_compose(config_name=config_name, overrides=list(overrides),
                                 return_hydra_config=return_hydra_config)
    finally:
        GlobalHydra.instance().clear()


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
    """Store every schema once (idempotent), and keep the schemas out of Hydra's lists of choices."""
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
    from ..video.config import register as register_video

    register_video()
    _hide_schema_options()
    _registered = True


SCHEMA_SUFFIX = "_schema"


def _hide_schema_options() -> None:
    """``--help``'s "Available options" and Hydra's "not found, available options" messages list the options
    of each config group; the ``*_schema`` nodes stored beside the YAML options are not choices. Hydra has no
    setting to hide a stored node from those lists, so its repository's option listing drops them (the
    schemas are still found by name, which is how the YAML files' defaults lists use them)."""
    from hydra._internal.config_repository import ConfigRepository
    from hydra.core.object_type import ObjectType

    if getattr(ConfigRepository.get_group_options, "_glamr_hides_schemas", False):
        return
    original = ConfigRepository.get_group_options

    def get_group_options(self, group_name: str, results_filter: Any = ObjectType.CONFIG) -> list[str]:
        options = original(self, group_name, results_filter)
        if results_filter == ObjectType.CONFIG:
            options = [o for o in options if not o.endswith(SCHEMA_SUFFIX)]
        return options

    get_group_options._glamr_hides_schemas = True  # type: ignore[attr-defined]
    ConfigRepository.get_group_options = get_group_options  # type: ignore[method-assign]
