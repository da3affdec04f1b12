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


def register() -> None:
    store("body", "skeleton_schema", SkeletonBodyConfig)
    store("body", "smpl_schema", SMPLBodyConfig)
