"""Typed schema of ``conf/video.yaml`` (``python demo.py video=<file> [key=value ...]``).

The dataclasses hold every default of the video stages once: the YAML file picks the config groups, the
code (:mod:`.track`, :mod:`.pose_fit`) reads the same dataclasses when called without a config, and a
misspelt key on the command line fails at start naming the key.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, List, Optional

__all__ = ["TrackConfig", "PoseConfig", "CameraMotionConfig", "ExportConfig", "ViserConfig", "VideoConfig",
           "register"]


@dataclass
class TrackConfig:
    """Stage 1 (:mod:`glamr.video.track`)."""

    detect_every: int = 4  # HOG every N frames (MediaPipe's boxes keep tracks in between)
    detect_max_side: int = 640  # HOG runs on the frame downscaled to this longer side
    hog_min_score: float = 0.3  # SVM margin of a HOG detection
    iou_match: float = 0.2  # minimum IoU of a detection with a track's predicted box
    max_age: int = 12  # frames a track survives without a detection or landmark update
    max_tracks: int = 6  # people followed at once (MediaPipe runs once per track and frame)
    model_complexity: int = 1  # MediaPipe Pose 0 | 1 (the models in the wheel)
    crop_size: int = 320  # MediaPipe input crop (pixels)
    crop_margin: float = 1.15  # crop side / tracked box side
    min_body_visibility: float = 0.5  # mean visibility of the 12 limb landmarks for a visible frame
    min_visible_frames: int = 10  # tracks with fewer visible frames are dropped
    hog_to_person: float = 0.62  # person height / HOG box height
    give_up_after: int = 12  # MediaPipe tries on a track that never showed a body


@dataclass
class PoseConfig:
    """Stage 2 (:mod:`glamr.video.pose_fit`)."""

    iters: int = 150  # rotation fit to the 3D landmark directions
    refine_iters: int = 100  # joint refinement with 2D reprojection (0: skip)
    lr: float = 0.05
    prior_weight: float = 0.02  # pose prior on joints the landmarks constrain
    free_prior_weight: float = 0.5  # ... and on those they do not (spine split, collars, hands, toes, head)
    smooth_weight: float = 2.0  # temporal smoothness of the rotations (per 30-fps frame)
    # Gaussian low-pass (sigma, seconds) of the root orientation R~: the landmarks' torso sway over a gait cycle
    # (~15 deg seen from behind) swings the camera of Eq. 1 by metres at 7 m; 0 keeps every wobble
    root_lowpass_s: float = 0.5
    flip_outlier_deg: float = 60.0  # frames whose root is this far off the low-passed one are not visible
    head_weight: float = 0.3  # head facing from nose and ears
    trans_smooth: List[float] = field(default_factory=lambda: [5.0, 5.0, 50.0])  # T~ (x, y, depth)
    reproj_weight: float = 1.0
    min_conf: float = 0.3  # keypoints below this visibility are left out


@dataclass
class CameraMotionConfig:
    """Stage 2b (:mod:`glamr.video.camera_motion`): the camera's motion from the static ground."""

    enabled: bool = True  # false: the camera's motion comes from the people alone (GLAMR as published)
    max_features: int = 400  # ground corners tracked per frame
    quality: float = 0.005  # Shi-Tomasi quality level
    min_distance: int = 7  # pixels between corners
    max_depth: float = 25.0  # ground points farther than this (m) are left out
    box_margin: float = 0.15  # people's boxes, widened by this fraction, are masked out
    foot_height: float = 0.03  # the fitted toe joints' height above the floor (m)
    plane_smooth_frames: float = 5.0  # Gaussian smoothing of the floor's height over time (frames)
    fb_max_px: float = 0.5  # forward-backward flow check (pixels)
    ransac_iters: int = 200
    ransac_tol: float = 0.01  # inlier distance relative to depth
    min_inliers: int = 30  # a frame pair with fewer agreeing ground points is not measured
    # the floor's normal fitted by the frame pairs whose camera steps at least tilt_min_step (m), within a prior
    # of tilt_sigma (radians) about the people's up; corrected when tilt_min_pairs pairs saw it, the correction is
    # at most tilt_max (radians) and it explains the pairs' pixels better (tilt_sigma 0: off)
    tilt_sigma: float = 0.1
    tilt_max: float = 0.17
    tilt_min_step: float = 0.01
    tilt_min_pairs: int = 10
    seed: int = 0


@dataclass
class ExportConfig:
    bvh: bool = True
    overlay: bool = True
    world_view: bool = True
    world_view_video: bool = True
    viser: bool = True
    draw: str = "mesh"  # overlay and viser: mesh (anny's, or the body's own) | skeleton | both


@dataclass
class ViserConfig:
    serve: bool = False  # keep a viewer on 127.0.0.1:<port> after the run (Ctrl-C to stop)
    port: int = 8080


@dataclass
class VideoConfig:
    task_name: str = "video"
    # what to run (python demo.py, conf/demo.yaml); neither video nor videos: the synthetic chain
    video: Optional[str] = None  # one video file, its name taken literally
    videos: Optional[str] = None  # a folder: every video file in it, each into its own output folder
    retrain: bool = False  # synthetic chain: train the networks even if ckpt_dir holds them
    ckpt_dir: str = "checkpoints"  # synthetic chain: where the trained networks go
    scenes: Optional[int] = None  # synthetic chain: test scenes to optimize (null: 6, or 2 with quick)
    quick: bool = False  # synthetic chain: one short epoch per network, optim=fast, 2 scenes
    out_dir: Optional[str] = None  # null: <paths.log_dir>/video/<the video's file name without extension>
    fov_deg: float = 60.0
    focal: Optional[float] = None
    # true: with focal null, use the focal length estimated from the people's perspective
    # (glamr.video.intrinsics) instead of fov_deg; it is estimated and reported in summary.json either way
    focal_estimate: bool = False
    capture_fps: Optional[float] = None
    infiller_ckpt: str = "checkpoints/infiller.ckpt"
    traj_pred_ckpt: str = "checkpoints/traj_pred.ckpt"
    train_missing: bool = True
    window: int = 50
    scene: Optional[str] = None
    redo: Optional[str] = None
    seed: int = 0
    progress: bool = True
    min_visible_frames: int = 5
    track: TrackConfig = field(default_factory=TrackConfig)
    pose: PoseConfig = field(default_factory=PoseConfig)
    camera_motion: CameraMotionConfig = field(default_factory=CameraMotionConfig)
    export: ExportConfig = field(default_factory=ExportConfig)
    viser: ViserConfig = field(default_factory=ViserConfig)
    # config groups (their own schemas check them)
    paths: Any = None
    body: Any = None
    optim: Any = None
    methods: Any = None


def register() -> None:
    from hydra.core.config_store import ConfigStore

    ConfigStore.instance().store(name="video_schema", node=VideoConfig)
