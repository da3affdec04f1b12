"""Motion data: sources (``synthetic``, ``amass``, ``bvh``), occlusion synthesis, the Lightning data module.

Every source yields :class:`MotionSequence` records (world z-up, 30 fps, SMPL 24-joint tree);
:func:`load_source` reads one by split, :func:`prepare_cache` caches the splits with body-model joints,
:class:`~glamr.data.datamodule.MotionDataModule` serves windows with visibility masks.
"""
from .record import MotionSequence, sequence_joints
from .sources import SOURCES, SPLITS, LoadReport, load_source

__all__ = ["MotionSequence", "sequence_joints", "load_source", "LoadReport", "SOURCES", "SPLITS",
           "prepare_cache", "MotionDataModule", "generate_motion"]


def __getattr__(name: str):  # lazy: keep `import glamr.data` light
    if name == "prepare_cache":
        from .cache import prepare_cache

        return prepare_cache
    if name == "MotionDataModule":
        from .datamodule import MotionDataModule

        return MotionDataModule
    if name == "generate_motion":
        from .synthetic import generate_motion

        return generate_motion
    raise AttributeError(name)
