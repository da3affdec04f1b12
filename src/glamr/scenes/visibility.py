"""Boxes, image-border visibility and the Dynamic-Human3.6M view window (SPEC section 6).

Pixels: (0, 0) is the top-left corner of the image; boxes are ``(..., 4)`` xyxy; windows are boxes too.
"""
from __future__ import annotations

import numpy as np

__all__ = ["bbox_from_points", "box_inside_fraction", "visible_in_image", "points_in_box", "oscillating_window",
           "window_occlusion"]


def bbox_from_points(uv: np.ndarray, pad: float = 0.1, valid: np.ndarray | None = None) -> np.ndarray:
    """Box ``(..., 4)`` around points ``(..., N, 2)``, enlarged by ``pad`` of its size on every side.

    ``valid`` ``(..., N)`` restricts the points (a frame with none gives a zero box).
    """
    if valid is None:
        lo, hi = uv.min(-2), uv.max(-2)
    else:
        big = np.where(valid[..., None], uv, np.inf)
        small = np.where(valid[..., None], uv, -np.inf)
        lo, hi = big.min(-2), small.max(-2)
        none = ~valid.any(-1)
        lo[none], hi[none] = 0.0, 0.0
    size = hi - lo
    return np.concatenate([lo - pad * size, hi + pad * size], axis=-1)


def box_inside_fraction(box: np.ndarray, window: np.ndarray) -> np.ndarray:
    """Fraction ``(...)`` of the area of ``box`` ``(..., 4)`` inside ``window`` ``(..., 4)`` (0 for empty boxes)."""
    x0 = np.maximum(box[..., 0], window[..., 0])
    y0 = np.maximum(box[..., 1], window[..., 1])
    x1 = np.minimum(box[..., 2], window[..., 2])
    y1 = np.minimum(box[..., 3], window[..., 3])
    inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
    area = (box[..., 2] - box[..., 0]) * (box[..., 3] - box[..., 1])
    return np.where(area > 0, inter / np.where(area > 0, area, 1.0), 0.0)


def visible_in_image(box: np.ndarray, image_size: tuple[int, int], min_box_inside: float = 0.8,
                     margin_px: float = 0.0, min_height_px: float = 0.0) -> np.ndarray:
    """``(...)`` bool: ``box`` ``(..., 4)`` is at least ``min_height_px`` tall and at least ``min_box_inside`` of
    its area lies inside the image ``(w, h)`` shrunk by ``margin_px`` on every side."""
    w, h = image_size
    inner = np.array([margin_px, margin_px, w - margin_px, h - margin_px], dtype=np.float64)
    tall = (box[..., 3] - box[..., 1]) >= min_height_px
    return tall & (box_inside_fraction(box, inner) >= min_box_inside)


def points_in_box(uv: np.ndarray, box: np.ndarray) -> np.ndarray:
    """``(..., N)`` bool: points ``(..., N, 2)`` inside ``box`` ``(..., 4)``."""
    b = box[..., None, :]
    return (uv[..., 0] >= b[..., 0]) & (uv[..., 0] < b[..., 2]) & (uv[..., 1] >= b[..., 1]) & (uv[..., 1] < b[..., 3])


def oscillating_window(
    centres: np.ndarray, fps: float, width: float = 300, height: float = 600, period: float = 4.8,
    magnitude: float = 200.0, phase: float = 0.0,
) -> np.ndarray:
    """View windows ``(T, 4)`` xyxy: ``width x height`` centred at ``centre + (magnitude sin(2 pi t / period + phase), 0)``.

    ``centres`` ``(T, 2)`` are the person's box centres; ``t`` is the frame time in seconds.
    """
    t = np.arange(centres.shape[0]) / fps
    cx = centres[:, 0] + magnitude * np.sin(2 * np.pi * t / period + phase)
    cy = centres[:, 1]
    return np.stack([cx - width / 2, cy - height / 2, cx + width / 2, cy + height / 2], axis=-1)


def window_occlusion(
    bbox: np.ndarray, uv: np.ndarray, window: np.ndarray, min_box_fraction: float = 0.8, min_joints: int = 15,
    valid: np.ndarray | None = None,
) -> np.ndarray:
    """``(T,)`` bool, True = occluded: under ``min_box_fraction`` of the box or under ``min_joints`` joints in the window."""
    inside = points_in_box(uv, window)
    if valid is not None:
        inside &= valid
    return (box_inside_fraction(bbox, window) < min_box_fraction) | (inside.sum(-1) < min_joints)
