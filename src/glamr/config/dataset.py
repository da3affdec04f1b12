"""Schemas of the ``dataset`` group (and of the ``estimator`` presets the datasets nest).

Every dataset config says where its scene records come from; :func:`glamr.scenes.datasets.prepare_scenes`
turns it into a cached folder of scene ``.npz`` files (keyed by a hash of the config).
Select an estimator preset with ``estimator@dataset.estimator=clean|realistic|hard`` and change one value
with e.g. ``dataset.estimator.pose_noise_deg=8``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

from ..video.config import CameraMotionConfig as VideoCameraMotionConfig
from ..video.config import PoseConfig as VideoPoseConfig
from ..video.config import TrackConfig as VideoTrackConfig
from . import store


@dataclass
class EstimatorConfig:
    """The simulated stage-2 estimator (see :mod:`glamr.scenes.estimator`)."""

    name: str = "realistic"
    depth_drift_std: float = 0.08  # std of the slow log-depth (scale) drift per track
    depth_drift_time: float = 3.0  # correlation time (s) of the drift
    depth_noise_std: float = 0.02  # per-frame log-depth noise
    lateral_noise_std: float = 0.01  # per-frame noise (m) of the camera-frame root position, x and y
    root_noise_deg: float = 4.0  # per-frame root-orientation noise (per-axis std, degrees)
    pose_noise_deg: float = 5.0  # per-frame, per-joint body-pose noise (per-axis std, degrees)
    # fraction of the hip, knee and ankle swing lost facing along the optical axis (the swing is in depth):
    # swing x (1 - value * cos^2(facing, optical axis)); 0: off
    leg_swing_depth_damp: float = 0.0
    betas_noise_std: float = 0.3  # shape noise, once per track
    kp_noise_px: float = 3.0  # 2D keypoint noise (pixels)
    kp_conf_min: float = 0.5  # confidences uniform in [kp_conf_min, 1]
    kp_drop_prob: float = 0.05  # probability that a keypoint is missing (confidence 0)
    bbox_noise_px: float = 2.0  # box corner noise (pixels)


@dataclass
class WindowConfig:
    """The Dynamic-Human3.6M view window (SPEC section 6)."""

    enabled: bool = False
    width: int = 300
    height: int = 600
    period: float = 4.8  # seconds
    magnitude: float = 200.0  # pixels
    min_box_fraction: float = 0.8  # occluded when less of the box lies in the window
    min_joints: int = 15  # ... or fewer joints


@dataclass
class CameraMotionConfig:
    modes: list[str] = field(default_factory=lambda: ["pan", "dolly", "orbit"])  # also: static
    distance: list[float] = field(default_factory=lambda: [3.0, 6.0])  # m from the followed person, sampled
    height: list[float] = field(default_factory=lambda: [1.0, 2.0])  # camera height (m)
    follow: str = "switch"  # switch: follow one person at a time; group: their centroid
    switch_seconds: list[float] = field(default_factory=lambda: [4.0, 10.0])
    lag_seconds: list[float] = field(default_factory=lambda: [0.3, 1.5])  # smoothing of the followed point
    orbit_deg_per_s: list[float] = field(default_factory=lambda: [5.0, 20.0])
    jitter_prob: float = 0.5  # probability of hand-held jitter
    jitter_deg: float = 0.5  # rotational jitter std (degrees)
    jitter_m: float = 0.01  # positional jitter std (m)
    # people walking out of this ground distance (m, camera to pelvis) turn back into it; null: walk freely
    person_range: Optional[list[float]] = field(default_factory=lambda: [2.0, 10.0])
    steer_deg_per_s: float = 45.0  # the fastest turn that steering adds to a person's path
    # ... and people farther than this (m) from the others' centroid turn back toward them; null: no cohesion
    group_radius: Optional[float] = 3.0


@dataclass
class SyntheticDatasetConfig:
    name: str = "synthetic"
    split: str = "test"
    num_sequences: int = 20
    seconds: list[float] = field(default_factory=lambda: [10.0, 40.0])
    people: list[int] = field(default_factory=lambda: [1, 3])
    seed: int = 1234
    fps: float = 30.0
    image_size: list[int] = field(default_factory=lambda: [1280, 720])
    fov_deg: float = 60.0
    min_distance: float = 1.0  # people never closer than this (pelvis, m): placed apart, walkers steer round others
    spread: float = 3.0  # start positions within this radius (m)
    min_box_inside: float = 0.8  # visible only when this fraction of the box is in the image (less a margin)
    border_margin_px: float = 16.0  # ... the image shrunk by this many pixels on every side
    min_height_px: float = 100.0  # ... and the box (projected joints padded by 10%) at least this tall
    min_visible_fraction: float = 0.1  # redraw the camera until every person is visible this often
    track_span: str = "visible"  # visible: a track runs from a person's first to last visible frame; scene: whole motion
    camera: CameraMotionConfig = field(default_factory=CameraMotionConfig)
    window: WindowConfig = field(default_factory=WindowConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    scene_dir: Optional[str] = None  # a ready folder of scene files (skips generation)
    cache_dir: str = ".cache/glamr"
    eval_joints: str = "all"
    metrics: list[str] = field(default_factory=lambda: ["camera", "global", "wham", "relative", "camera_traj",
                                                        "best_of_n"])


@dataclass
class RenderConfig:
    """How ``dataset=rendered`` draws its scenes (:mod:`glamr.scenes.render_scene`)."""

    mesh_source: str = "anny"  # the anny template: anny (phenotype model) | base (raw base mesh, for tests)
    ground_size: float = 120.0  # side of the square ground (m)
    tile_m: float = 4.0  # side of one checker tile of the ground texture (m)
    texture_px: int = 512  # ground texture side (pixels; 8 x 8 tiles)
    sky: list[float] = field(default_factory=lambda: [0.62, 0.76, 0.92])  # background rgb in [0, 1]
    boxes: int = 4  # boxes on a ring around the people
    pillars: int = 2  # pillars on that ring
    prop_ring: list[float] = field(default_factory=lambda: [4.0, 12.0])  # ring radii (m)
    occluders: int = 1  # pillars between the first camera position and a person
    crf: int = 18  # H.264 quality of the mp4 (lower: better)


@dataclass
class RenderedDatasetConfig(SyntheticDatasetConfig):
    """``dataset=rendered``: the synthetic scenes rendered to mp4 and run through the video front end."""

    name: str = "rendered"
    num_sequences: int = 8
    seconds: list[float] = field(default_factory=lambda: [10.0, 10.0])
    people: list[int] = field(default_factory=lambda: [1, 2])
    seed: int = 2112
    image_size: list[int] = field(default_factory=lambda: [960, 540])
    # what counts as seen comes from the rendered pixels (min_visibility) and the front end; the generator's
    # size and border rules (which decide only the camera redraws here) are off
    min_height_px: float = 0.0
    border_margin_px: float = 0.0
    camera: CameraMotionConfig = field(default_factory=lambda: CameraMotionConfig(distance=[5.0, 8.0],
                                                                                  height=[1.4, 2.0]))
    front_end: str = "video"  # video: detection, tracking, MediaPipe, pose fit, camera motion | simulated
    associate_iou: float = 0.3  # a track's box labels a frame with the person it overlaps at least this much
    min_visibility: float = 0.5  # a person's frame counts as visible with this fraction of their pixels seen
    # the front end's K: false: the render's known K; true: the people's focal estimate (glamr.video.intrinsics,
    # as the demo's focal_estimate=true), so the split measures the scale error the estimate brings. The
    # estimate against the known K is reported either way (front_end.md).
    focal_estimate: bool = False
    render: RenderConfig = field(default_factory=RenderConfig)
    # the video front end's settings (the same schemas as conf/video.yaml's track.*, pose.*, camera_motion.*)
    track: VideoTrackConfig = field(default_factory=VideoTrackConfig)
    pose: VideoPoseConfig = field(default_factory=VideoPoseConfig)
    camera_motion: VideoCameraMotionConfig = field(default_factory=VideoCameraMotionConfig)


@dataclass
class PW3DDatasetConfig:
    name: str = "3dpw"
    root: str = "data/3dpw"
    split: str = "test"
    sequences: Optional[list[str]] = None  # subset of sequence names (null: all of the split)
    image_size: Optional[list[int]] = None  # (w, h); null: read from the first image, else 1080x1920
    estimates: str = "simulated"  # simulated | file
    estimates_dir: Optional[str] = None
    estimates_format: str = "glamr"  # glamr | hybrik
    seed: int = 0
    min_box_inside: float = 0.8
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    scene_dir: Optional[str] = None
    cache_dir: str = ".cache/glamr"
    eval_joints: str = "eval14"
    metrics: list[str] = field(default_factory=lambda: ["camera", "relative"])


@dataclass
class H36MDatasetConfig:
    name: str = "h36m"
    root: str = "data/h36m"
    subjects: list[str] = field(default_factory=lambda: ["S9", "S11"])
    actions: Optional[list[str]] = None  # null: all
    cameras: Optional[list[str]] = None  # camera ids; null: all four
    source_fps: float = 50.0
    fps: float = 30.0
    max_frames: Optional[int] = None  # cut long sequences (null: keep all)
    estimates: str = "simulated"  # simulated | file
    estimates_dir: Optional[str] = None
    estimates_format: str = "glamr"
    seed: int = 0
    min_box_inside: float = 0.8
    window: WindowConfig = field(default_factory=WindowConfig)
    write_images: bool = False  # dynamic_h36m: write cropped window images when the frames exist
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    scene_dir: Optional[str] = None
    cache_dir: str = ".cache/glamr"
    eval_joints: str = "eval14"
    metrics: list[str] = field(default_factory=lambda: ["camera", "global", "wham", "best_of_n"])


def register() -> None:
    store("dataset", "synthetic_schema", SyntheticDatasetConfig)
    store("dataset", "rendered_schema", RenderedDatasetConfig)
    store("dataset", "3dpw_schema", PW3DDatasetConfig)
    store("dataset", "h36m_schema", H36MDatasetConfig)
    store("dataset", "dynamic_h36m_schema", H36MDatasetConfig)
    for preset in ("clean", "realistic", "hard"):
        store("estimator", f"{preset}_schema", EstimatorConfig)


def as_dict(cfg: Any) -> dict:
    """A plain dict of a (Dict)Config or dataclass."""
    from omegaconf import OmegaConf

    if isinstance(cfg, dict):
        return cfg
    return OmegaConf.to_container(OmegaConf.structured(cfg) if not OmegaConf.is_config(cfg) else cfg, resolve=True)
