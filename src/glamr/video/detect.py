"""People detection (OpenCV's HOG people detector) and 2D/3D body landmarks (MediaPipe Pose).

Both models ship inside their wheels (``cv2.HOGDescriptor_getDefaultPeopleDetector`` and MediaPipe
0.10.21's ``solutions.pose`` graph with ``pose_landmark_full.tflite``); nothing is downloaded.

Conventions
-----------
- Boxes are ``(N, 4)`` xyxy in full-resolution pixels of the frame they came from, scores ``(N,)``.
- Landmarks follow MediaPipe's 33-point topology (:data:`MP_NAMES`; "left" is the person's left):
  ``lm2d (33, 3)`` = pixel x, pixel y, visibility in [0, 1]; ``lmw (33, 3)`` = MediaPipe's metric
  "world" landmarks, origin between the hips, axes aligned with the image (x right, y down, z away from
  the camera): the OpenCV camera frame up to a translation.
"""
from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..utils.errors import UserError

log = logging.getLogger(__name__)

__all__ = ["MP_NAMES", "MP_INDEX", "HogDetector", "PoseLandmarker", "LandmarkResult", "nms", "box_iou",
           "require_video_extra", "person_box_from_landmarks"]

MP_NAMES: tuple[str, ...] = (
    "nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner", "right_eye", "right_eye_outer",
    "left_ear", "right_ear", "mouth_left", "mouth_right", "left_shoulder", "right_shoulder", "left_elbow",
    "right_elbow", "left_wrist", "right_wrist", "left_pinky", "right_pinky", "left_index", "right_index",
    "left_thumb", "right_thumb", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle",
    "right_ankle", "left_heel", "right_heel", "left_foot_index", "right_foot_index",
)
MP_INDEX = {n: i for i, n in enumerate(MP_NAMES)}

#: the 12 limb landmarks whose visibility decides whether a frame shows the body
BODY_LANDMARKS = tuple(MP_INDEX[n] for n in (
    "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
    "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle"))


def require_video_extra() -> None:
    """Import check of the ``video`` extra with one actionable line when it is missing."""
    missing = []
    for mod in ("cv2", "mediapipe", "av", "lap", "filterpy"):
        try:
            __import__(mod)
        except ImportError:
            missing.append(mod)
    if missing:
        raise UserError(f"the video pipeline needs {', '.join(missing)}: pip install -e '.[video]' "
                        "(or make demo, which installs it)")


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU matrix ``(N, M)`` of xyxy boxes ``a (N, 4)`` and ``b (M, 4)``."""
    a = np.asarray(a, np.float64).reshape(-1, 4)
    b = np.asarray(b, np.float64).reshape(-1, 4)
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.clip(rb - lt, 0, None).prod(-1)
    area_a = np.clip(a[:, 2:] - a[:, :2], 0, None).prod(-1)
    area_b = np.clip(b[:, 2:] - b[:, :2], 0, None).prod(-1)
    return inter / np.maximum(area_a[:, None] + area_b[None, :] - inter, 1e-9)


def nms(boxes: np.ndarray, scores: np.ndarray, iou_thresh: float = 0.4) -> np.ndarray:
    """Indices kept by greedy non-maximum suppression, best score first."""
    order = np.argsort(-np.asarray(scores))
    keep: list[int] = []
    while order.size:
        i = int(order[0])
        keep.append(i)
        if order.size == 1:
            break
        iou = box_iou(boxes[i:i + 1], boxes[order[1:]])[0]
        # also drop boxes mostly inside the kept one (HOG fires on a person's upper body at a smaller scale)
        b = boxes[order[1:]]
        inter_w = np.clip(np.minimum(b[:, 2], boxes[i, 2]) - np.maximum(b[:, 0], boxes[i, 0]), 0, None)
        inter_h = np.clip(np.minimum(b[:, 3], boxes[i, 3]) - np.maximum(b[:, 1], boxes[i, 1]), 0, None)
        inside = inter_w * inter_h / np.maximum((b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1]), 1e-9)
        order = order[1:][(iou < iou_thresh) & (inside < 0.8)]
    return np.asarray(keep, dtype=np.int64)


class HogDetector:
    """OpenCV's default HOG + linear SVM people detector, run on a downscaled frame.

    Args:
        max_side: the frame is resized so its longer side is at most this (speed; the detector's window is
            64x128 pixels, so people smaller than ``128 * scale`` pixels tall are missed).
        min_score: SVM margin below which a window is discarded.
        hit_threshold, win_stride, scale: ``detectMultiScale`` settings.
    """

    def __init__(self, max_side: int = 640, min_score: float = 0.3, hit_threshold: float = 0.0,
                 win_stride: int = 8, scale: float = 1.05, nms_iou: float = 0.4) -> None:
        import cv2

        self.cv2 = cv2
        self.hog = cv2.HOGDescriptor()
        self.hog.setSVMDetector(cv2.HOGDescriptor_getDefaultPeopleDetector())
        self.max_side, self.min_score, self.hit_threshold = int(max_side), float(min_score), float(hit_threshold)
        self.win_stride, self.scale, self.nms_iou = int(win_stride), float(scale), float(nms_iou)

    def __call__(self, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``frame (H, W, 3)`` uint8 RGB -> boxes ``(N, 4)`` xyxy full-res pixels, scores ``(N,)``."""
        h, w = frame.shape[:2]
        s = min(1.0, self.max_side / max(h, w))
        img = frame if s == 1.0 else self.cv2.resize(frame, (round(w * s), round(h * s)),
                                                     interpolation=self.cv2.INTER_AREA)
        gray = self.cv2.cvtColor(img, self.cv2.COLOR_RGB2GRAY)
        rects, weights = self.hog.detectMultiScale(gray, hitThreshold=self.hit_threshold,
                                                   winStride=(self.win_stride, self.win_stride),
                                                   padding=(8, 8), scale=self.scale)
        if len(rects) == 0:
            return np.zeros((0, 4), np.float32), np.zeros((0,), np.float32)
        rects = np.asarray(rects, np.float32).reshape(-1, 4) / s
        scores = np.asarray(weights, np.float32).reshape(-1)
        boxes = np.concatenate([rects[:, :2], rects[:, :2] + rects[:, 2:]], axis=1)
        ok = scores >= self.min_score
        boxes, scores = boxes[ok], scores[ok]
        keep = nms(boxes, scores, self.nms_iou)
        return boxes[keep], scores[keep]


@dataclass
class LandmarkResult:
    lm2d: np.ndarray  # (33, 3) pixel x, pixel y, visibility
    lmw: np.ndarray  # (33, 3) metric, hip-centred, image-aligned axes


class PoseLandmarker:
    """MediaPipe Pose (``solutions.pose``, model_complexity 1) on square crops of one person's box.

    One instance per track: in video mode MediaPipe follows the body from crop to crop and re-detects it
    when lost. :meth:`reset` forgets that state (after a wrong lock-on).
    """

    def __init__(self, model_complexity: int = 1, min_detection_confidence: float = 0.5,
                 min_tracking_confidence: float = 0.5, crop_size: int = 320) -> None:
        os.environ.setdefault("GLOG_minloglevel", "2")
        self.kw = dict(static_image_mode=False, model_complexity=int(model_complexity), smooth_landmarks=True,
                       enable_segmentation=False, min_detection_confidence=float(min_detection_confidence),
                       min_tracking_confidence=float(min_tracking_confidence))
        self.crop_size = int(crop_size)
        self._pose: Any = None

    def _model(self):
        if self._pose is None:
            from mediapipe.python.solutions import pose as mp_pose

            self._pose = mp_pose.Pose(**self.kw)
        return self._pose

    def reset(self) -> None:
        if self._pose is not None:
            self._pose.close()
        self._pose = None

    close = reset

    def __call__(self, frame: np.ndarray, box: np.ndarray | None = None, margin: float = 1.15
                 ) -> LandmarkResult | None:
        """Landmarks of the person in ``box`` (xyxy; ``None``: the whole frame), or ``None`` if none found.

        The crop is the square of side ``margin * max(box w, box h)`` centred on the box (zero-padded
        outside the frame), resized to ``crop_size``.
        """
        import cv2

        H, W = frame.shape[:2]
        if box is None:
            x0, y0, side_x, side_y = 0.0, 0.0, float(W), float(H)
            crop = frame
        else:
            cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
            side = max(float(margin * max(box[2] - box[0], box[3] - box[1])), 32.0)
            x0, y0 = cx - side / 2, cy - side / 2
            side_x = side_y = side
            M = np.array([[self.crop_size / side, 0, -x0 * self.crop_size / side],
                          [0, self.crop_size / side, -y0 * self.crop_size / side]], np.float64)
            crop = cv2.warpAffine(frame, M, (self.crop_size, self.crop_size), flags=cv2.INTER_LINEAR,
                                  borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0))
        res = self._model().process(np.ascontiguousarray(crop))
        if res.pose_landmarks is None or res.pose_world_landmarks is None:
            return None
        lm = np.array([(p.x, p.y, p.visibility) for p in res.pose_landmarks.landmark], np.float32)
        lmw = np.array([(p.x, p.y, p.z) for p in res.pose_world_landmarks.landmark], np.float32)
        lm[:, 0] = x0 + lm[:, 0] * side_x
        lm[:, 1] = y0 + lm[:, 1] * side_y
        return LandmarkResult(lm2d=lm, lmw=lmw)


def person_box_from_landmarks(lm2d: np.ndarray, min_vis: float = 0.3) -> np.ndarray | None:
    """Tight person box xyxy ``(4,)`` from 2D landmarks ``(33, 3)`` (head top estimated), or ``None``."""
    ok = lm2d[:, 2] >= min_vis
    if ok.sum() < 4:
        return None
    xy = lm2d[ok, :2]
    x0, y0 = xy.min(0)
    x1, y1 = xy.max(0)
    h = max(y1 - y0, 1.0)
    # landmarks stop at the eyes/ears and the toes: extend to the head top and a little below the feet
    return np.array([x0 - 0.05 * h, y0 - 0.12 * h, x1 + 0.05 * h, y1 + 0.03 * h], np.float32)
