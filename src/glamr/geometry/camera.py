"""Pinhole camera: intrinsics from image size, perspective projection.

Camera frame is OpenCV's: x right, y down, z forward (points in front have z > 0).
Intrinsics ``K`` ``(..., 3, 3)`` = ``[[f, 0, cx], [0, f, cy], [0, 0, 1]]``; pixels have (0, 0) at the
top-left corner of the top-left pixel.
"""
from __future__ import annotations

import math

import numpy as np
import torch

from .rotation import check_shape

__all__ = ["focal_from_fov", "intrinsics_from_image_size", "project", "project_np", "DEFAULT_FOV_DEG"]

#: Default field of view (degrees) along the larger image side when a video has no calibration.
DEFAULT_FOV_DEG = 60.0


def focal_from_fov(width: float, height: float, fov_deg: float = DEFAULT_FOV_DEG) -> float:
    """Focal length in pixels for a horizontal-or-vertical FOV measured along the larger side."""
    if not (0.0 < fov_deg < 180.0):
        raise ValueError(f"fov_deg must be in (0, 180), got {fov_deg}")
    if width <= 0 or height <= 0:
        raise ValueError(f"image size must be positive, got {width}x{height}")
    return 0.5 * max(width, height) / math.tan(math.radians(fov_deg) / 2.0)


def intrinsics_from_image_size(
    width: float,
    height: float,
    fov_deg: float = DEFAULT_FOV_DEG,
    focal: float | None = None,
    dtype: torch.dtype = torch.float32,
) -> torch.Tensor:
    """``K`` ``(3, 3)`` with the principal point at the image centre ``(w/2, h/2)``.

    ``focal`` (pixels) overrides the one derived from ``fov_deg``.
    """
    f = focal_from_fov(width, height, fov_deg) if focal is None else float(focal)
    return torch.tensor([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]], dtype=dtype)


def project(x_cam: torch.Tensor, K: torch.Tensor, min_depth: float = 1e-3) -> torch.Tensor:
    """Perspective projection of camera-frame points ``(..., N, 3)`` with ``K`` ``(..., 3, 3)``.

    Returns pixels ``(..., N, 2)``. Depth is clamped to ``min_depth`` so points behind the camera give
    finite (if meaningless) pixels; callers mask them with ``x_cam[..., 2] > 0``.
    """
    check_shape(x_cam, (3,), "camera points")
    check_shape(K, (3, 3), "intrinsics")
    z = x_cam[..., 2:3].clamp(min=min_depth)
    xy = x_cam[..., :2] / z
    f = torch.stack([K[..., 0, 0], K[..., 1, 1]], dim=-1).unsqueeze(-2)
    c = torch.stack([K[..., 0, 2], K[..., 1, 2]], dim=-1).unsqueeze(-2)
    return xy * f + c


def project_np(x_cam: np.ndarray, K: np.ndarray, min_depth: float = 1e-3) -> np.ndarray:
    """:func:`project` for numpy: pixels ``(..., N, 2)`` of camera-frame points ``(..., N, 3)``, one ``K (3, 3)``."""
    return x_cam[..., :2] / np.clip(x_cam[..., 2:3], min_depth, None) * K[[0, 1], [0, 1]] + K[:2, 2]
