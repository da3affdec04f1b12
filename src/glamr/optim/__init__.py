"""Global optimization of every person's world trajectory and the per-frame camera (SPEC section 5).

Per scene: :mod:`.prepare` -> :mod:`.initialise` -> :mod:`.fitter` (with :mod:`.readout`) -> the result
record (:mod:`.pipeline`); loss terms in :mod:`.losses`, Eq. 1 and placement in :mod:`.camera_init`.
"""
from .camera_init import (
    fill_camera_gaps,
    implied_cameras,
    init_cameras,
    interpolate_camera_gaps,
    placement_to_reference,
    pose_matrix,
)
from .fitter import LOSS_TERMS, TERMS, FitInputs, FitResult, FitState, GlobalFitter, fit, stage_variables
from .losses import (
    PSI_WEIGHTS_PAPER,
    camera_frame_loss,
    camera_smoothness,
    penetration_loss,
    reprojection_loss,
    trajectory_regularizer,
)

__all__ = [
    "fill_camera_gaps", "implied_cameras", "interpolate_camera_gaps", "init_cameras", "placement_to_reference",
    "pose_matrix", "LOSS_TERMS", "TERMS", "FitInputs", "FitResult", "FitState", "GlobalFitter", "fit",
    "stage_variables", "PSI_WEIGHTS_PAPER", "camera_frame_loss", "camera_smoothness", "penetration_loss",
    "reprojection_loss", "trajectory_regularizer",
]
