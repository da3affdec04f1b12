"""Scenes: the scene record every dataset is converted to, and its generators / loaders.

- :mod:`glamr.scenes.record`: ``SceneRecord`` / ``PersonTrack``, one ``.npz`` per sequence.
- :mod:`glamr.scenes.camera`: world <-> camera conversion of the SMPL root (``world_to_camera``).
- :mod:`glamr.scenes.estimator`: the simulated stage-2 estimator (presets clean / realistic / hard).
- :mod:`glamr.scenes.synthetic`: multi-person dynamic-camera scenes from any motion source.
- :mod:`glamr.scenes.pw3d`, :mod:`glamr.scenes.h36m`: 3DPW, Human3.6M and Dynamic Human3.6M.
- :func:`glamr.scenes.datasets.prepare_scenes`: the ``dataset`` config -> a cached folder of scene files.
"""
from .camera import camera_to_world, root_from_transform, root_transform, world_to_camera
from .record import PersonTrack, SceneFormatError, SceneRecord, load_scene, load_scene_dir, save_scene

__all__ = [
    "PersonTrack", "SceneRecord", "SceneFormatError", "load_scene", "load_scene_dir", "save_scene",
    "world_to_camera", "camera_to_world", "root_transform", "root_from_transform",
]
