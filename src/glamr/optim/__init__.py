"""Global optimization of every person's world trajectory and the per-frame camera (SPEC section 5)."""
from .camera_init import (
    fill_camera_gaps,
    implied_cameras,
    init_cameras,
    interpolate_camera_gaps,
    placement_to_reference,
    pose_matrix,
)
from .fitter import LOSS_TERMS, FitInputs, FitResult, GlobalFitter, Stage
from .losses import (
    PSI_WEIGHTS_PAPER,
    camera_frame_loss,
    camera_smoothness,
    penetration_loss,
    reprojection_loss,
    trajectory_regularizer,
)

__all__ = [
    "fill_camera_gaps", "implied_cameras", "interpolate_camera_gaps", "init_cameras", "placement_to_reference", "pose_matrix",
    "LOSS_TERMS", "FitInputs", "FitResult", "GlobalFitter", "Stage", "PSI_WEIGHTS_PAPER",
    "camera_frame_loss", "camera_smoothness", "penetration_loss", "reprojection_loss", "trajectory_regularizer",
]
