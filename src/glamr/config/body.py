"""Schemas of the ``body`` group."""
from __future__ import annotations

from dataclasses import dataclass

from . import store


@dataclass
class SkeletonBodyConfig:
    name: str = "skeleton"
    height: float = 1.70


@dataclass
class SMPLBodyConfig:
    name: str = "smpl"
    model_path: str = "data/smpl"
    gender: str = "neutral"
    num_betas: int = 10


@dataclass
class AnnyBodyConfig:
    name: str = "anny"
    height: float = 1.70
    # anny: the phenotype model (built once, 1.5-4 min); base: anny's raw MakeHuman base mesh (seconds)
    source: str = "anny"
    cache_dir: str = ".cache/glamr"  # the template lives in <cache_dir>/body/


def register() -> None:
    store("body", "skeleton_schema", SkeletonBodyConfig)
    store("body", "smpl_schema", SMPLBodyConfig)
    store("body", "anny_schema", AnnyBodyConfig)
