"""Schemas of the ``data`` group (``synthetic``, ``amass``, ``bvh``, ``mix``): all build ``MotionDataModule``."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, List, Optional

from . import store


@dataclass
class OcclusionConfig:
    enabled: bool = True
    # context frames never occluded; null: ceil(0.2 * window) (hc = 10 for 50)
    context: Optional[int] = None
    # occluded run length Hocc ~ U[min_len, max_len]; null: 0.2 / 0.8 * window (10..40 for 50)
    min_len: Optional[int] = None
    max_len: Optional[int] = None
    prob: float = 1.0


@dataclass
class DataConfig:
    _target_: str = "glamr.data.datamodule.MotionDataModule"
    source: str = "synthetic"
    body: Any = None
    window: int = 50
    seed: int = 42
    batch_size: int = 64
    num_workers: int = 0
    pin_memory: bool = False
    frames_per_epoch: int = 20000
    val_windows: int = 256
    test_windows: int = 256
    short_sequences: str = "pad"  # pad | skip
    min_frames: int = 10
    occlusion: OcclusionConfig = field(default_factory=OcclusionConfig)
    cache_dir: str = ".cache/glamr/motion"
    rebuild: bool = False
    target_fps: float = 30.0


@dataclass
class SyntheticDataConfig(DataConfig):
    source: str = "synthetic"
    num_sequences: int = 256
    num_frames: Any = 300  # int, or [min, max] for random lengths
    val_fraction: float = 0.1
    test_fraction: float = 0.1


@dataclass
class AMASSDataConfig(DataConfig):
    source: str = "amass"
    root: str = "???"
    test_subsets: List[str] = field(default_factory=lambda: ["Transitions", "SSM", "HumanEva"])
    val_subsets: List[str] = field(default_factory=list)
    val_fraction: float = 0.05
    up_axis: str = "z"


@dataclass
class BVHDataConfig(DataConfig):
    source: str = "bvh"
    root: str = "???"
    fps_override: Any = None  # null (header), a number, or {file-stem glob: fps}
    # auto | cmu_poser | cmuconvert | maya | mixamo | lafan | {smpl_joint: bvh_joint | [candidates] | {joint: weight}}
    joint_map: Any = "auto"
    unit_scale: Any = "auto"  # auto | m | cm | mm | inch | metres per file unit
    up_axis: str = "y"
    val_fraction: float = 0.1
    test_fraction: float = 0.1


@dataclass
class MixDataConfig(DataConfig):
    _target_: str = "glamr.data.mix.MixDataModule"
    source: str = "mix"
    # list of {source: synthetic | amass | bvh, name: label (default: the source), weight: w > 0, that source's keys}
    sources: List[Any] = field(default_factory=lambda: [{"name": "procedural", "source": "synthetic", "weight": 1.0}])
    test_source: Optional[str] = None  # test one member only (null: all)


def register() -> None:
    store("data", "synthetic_schema", SyntheticDataConfig)
    store("data", "amass_schema", AMASSDataConfig)
    store("data", "bvh_schema", BVHDataConfig)
    store("data", "mix_schema", MixDataConfig)
