"""Stage 1: people tracks with boxes, visibility and MediaPipe landmarks per frame.

A SORT-style tracker: every track is a constant-velocity Kalman filter (``filterpy``) on its box
``(cx, cy, area, aspect)``; detections are assigned to the predicted boxes by IoU with ``lap``'s
Jonker-Volgenant solver. Detections come from two sources:

- OpenCV's HOG people detector every ``detect_every`` frames (finds people and starts tracks);
- the person box of the track's own MediaPipe landmarks on every frame (keeps tracks tight between HOG
  frames and through HOG misses). MediaPipe runs per track on a square crop around the predicted box.

A frame is *visible* for a track when MediaPipe found the body there and its limb landmarks are
confident. Tracks with too few visible frames (false detections, passers-by) are dropped.

Output: :class:`TrackSet` (saved as ``tracks.npz``), per track ``frames (T,)``, ``bbox (T, 4)`` xyxy,
``vis (T,)``, ``lm2d (T, 33, 3)`` (pixels + visibility, zeros where not visible) and ``lmw (T, 33, 3)``
(MediaPipe world landmarks, see :mod:`glamr.video.detect`).
"""
from __future__ import annotations

import json
import logging
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from ..utils.errors import UserError
from ..utils.io import save_npz_atomic
from .config import TrackConfig
from .detect import BODY_LANDMARKS, HogDetector, LandmarkResult, PoseLandmarker, box_iou, person_box_from_landmarks

log = logging.getLogger(__name__)

__all__ = ["Track", "TrackSet", "KalmanBox", "SortTracker", "track_video", "save_tracks", "load_tracks",
           "DEFAULT_TRACK_CFG"]

#: tracking settings (the defaults of ``track.*`` in conf/video.yaml)
DEFAULT_TRACK_CFG: dict[str, Any] = asdict(TrackConfig())


class KalmanBox:
    """SORT's constant-velocity Kalman filter on ``(cx, cy, s = area, r = w / h)`` (r has no velocity)."""

    def __init__(self, box: np.ndarray) -> None:
        from filterpy.kalman import KalmanFilter

        kf = KalmanFilter(dim_x=7, dim_z=4)
        kf.F = np.eye(7)
        kf.F[0, 4] = kf.F[1, 5] = kf.F[2, 6] = 1.0
        kf.H = np.eye(4, 7)
        kf.R[2:, 2:] *= 10.0
        kf.P[4:, 4:] *= 1000.0  # velocities unknown at first
        kf.P *= 10.0
        kf.Q[-1, -1] *= 0.01
        kf.Q[4:, 4:] *= 0.01
        kf.x[:4, 0] = self.to_z(box)
        self.kf = kf

    @staticmethod
    def to_z(box: np.ndarray) -> np.ndarray:
        w, h = max(box[2] - box[0], 1.0), max(box[3] - box[1], 1.0)
        return np.array([(box[0] + box[2]) / 2, (box[1] + box[3]) / 2, w * h, w / h], np.float64)

    @staticmethod
    def to_box(x: np.ndarray) -> np.ndarray:
        s, r = max(float(x[2]), 1.0), max(float(x[3]), 1e-3)
        w = np.sqrt(s * r)
        h = s / w
        return np.array([x[0] - w / 2, x[1] - h / 2, x[0] + w / 2, x[1] + h / 2], np.float32)

    def predict(self) -> np.ndarray:
        if self.kf.x[2, 0] + self.kf.x[6, 0] <= 0:
            self.kf.x[6, 0] = 0.0
        self.kf.predict()
        return self.box

    def update(self, box: np.ndarray) -> None:
        self.kf.update(self.to_z(box))

    @property
    def box(self) -> np.ndarray:
        return self.to_box(self.kf.x[:4, 0])


@dataclass
class _LiveTrack:
    id: int
    kf: KalmanBox
    landmarker: PoseLandmarker
    start: int
    since_update: int = 0
    tries: int = 0
    found: int = 0
    frames: list[int] = field(default_factory=list)
    boxes: list[np.ndarray] = field(default_factory=list)
    vis: list[bool] = field(default_factory=list)
    lm2d: list[np.ndarray] = field(default_factory=list)
    lmw: list[np.ndarray] = field(default_factory=list)


class SortTracker:
    """Assignment of boxes to live tracks: IoU cost, ``lap.lapjv`` with a cost limit."""

    def __init__(self, iou_match: float = 0.2) -> None:
        self.iou_match = float(iou_match)

    def assign(self, track_boxes: np.ndarray, det_boxes: np.ndarray) -> tuple[list[tuple[int, int]], list[int]]:
        """Matches ``(track index, det index)`` and the unmatched detection indices."""
        import lap

        nt, nd = len(track_boxes), len(det_boxes)
        if nt == 0 or nd == 0:
            return [], list(range(nd))
        cost = 1.0 - box_iou(track_boxes, det_boxes)
        _, x, _ = lap.lapjv(cost, extend_cost=True, cost_limit=1.0 - self.iou_match)
        matches = [(i, int(j)) for i, j in enumerate(x) if j >= 0]
        matched = {j for _, j in matches}
        return matches, [j for j in range(nd) if j not in matched]


@dataclass
class Track:
    """One person's stage-1 output over ``T`` frames (its first to last visible frame)."""

    id: int
    frames: np.ndarray  # (T,) int64
    bbox: np.ndarray  # (T, 4) xyxy
    vis: np.ndarray  # (T,) bool
    lm2d: np.ndarray  # (T, 33, 3)
    lmw: np.ndarray  # (T, 33, 3)


@dataclass
class TrackSet:
    video: str
    fps: float
    image_size: tuple[int, int]  # (w, h)
    num_frames: int
    tracks: list[Track]
    meta: dict[str, Any] = field(default_factory=dict)


def _body_visibility(lm: LandmarkResult) -> float:
    return float(lm.lm2d[list(BODY_LANDMARKS), 2].mean())


def _hog_like(person_box: np.ndarray, ratio: float) -> np.ndarray:
    """A tight person box grown to the proportions of a HOG window (height / ratio, width = height / 2)."""
    cx, cy = (person_box[0] + person_box[2]) / 2, (person_box[1] + person_box[3]) / 2
    h = (person_box[3] - person_box[1]) / ratio
    w = max(h / 2, (person_box[2] - person_box[0]) * 1.1)
    return np.array([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], np.float32)


def track_video(frames: Iterable[np.ndarray], num_frames: int | None = None, cfg: Mapping[str, Any] | None = None,
                progress: bool = True) -> list[Track]:
    """Run detection, tracking and landmarks over ``frames`` (an iterable of ``(H, W, 3)`` uint8 RGB).

    Returns the kept tracks, ordered by their first frame; ids are ``0 .. N-1`` in that order.
    """
    from tqdm.auto import tqdm

    c = {**DEFAULT_TRACK_CFG, **dict(cfg or {})}
    hog = HogDetector(max_side=int(c["detect_max_side"]), min_score=float(c["hog_min_score"]))
    sort = SortTracker(float(c["iou_match"]))
    live: list[_LiveTrack] = []
    done: list[_LiveTrack] = []
    next_id = 0
    every = max(1, int(c["detect_every"]))
    ratio = float(c["hog_to_person"])
    bar = tqdm(frames, total=num_frames, desc="1/4 track people", disable=not progress, dynamic_ncols=True,
               unit="frame")
    for t, frame in enumerate(bar):
        H, W = frame.shape[:2]
        for tr in live:
            tr.kf.predict()
        if t % every == 0:
            dets, _ = hog(frame)
            matches, new = sort.assign(np.array([tr.kf.box for tr in live]).reshape(-1, 4), dets)
            for i, j in matches:
                live[i].kf.update(dets[j])
                live[i].since_update = -1  # counted back to 0 below
            for j in new:
                if len(live) >= int(c["max_tracks"]):
                    break
                live.append(_LiveTrack(id=next_id, kf=KalmanBox(dets[j]), start=t, landmarker=PoseLandmarker(
                    int(c["model_complexity"]), crop_size=int(c["crop_size"]))))
                live[-1].since_update = -1
                next_id += 1
        for tr in live:
            box = tr.kf.box
            lm = None
            if tr.found > 0 or tr.tries < int(c["give_up_after"]):
                tr.tries += 1
                lm = tr.landmarker(frame, box, margin=float(c["crop_margin"]))
            visible = False
            if lm is not None:
                pbox = person_box_from_landmarks(lm.lm2d)
                if pbox is not None and box_iou(_hog_like(pbox, ratio)[None], box[None])[0, 0] > 0.1:
                    tr.kf.update(_hog_like(pbox, ratio))
                    tr.since_update = -1
                    tr.found += 1
                    visible = _body_visibility(lm) >= float(c["min_body_visibility"])
                    box = pbox
                else:  # locked onto something else: start MediaPipe afresh on the next frame
                    tr.landmarker.reset()
                    lm = None
            tr.since_update += 1
            tr.frames.append(t)
            tr.boxes.append(np.asarray(box, np.float32))
            tr.vis.append(bool(visible))
            tr.lm2d.append(lm.lm2d if visible else np.zeros((33, 3), np.float32))
            tr.lmw.append(lm.lmw if visible else np.zeros((33, 3), np.float32))
        # duplicates: two tracks on one body (same landmark box) -> keep the older
        boxes = np.array([tr.boxes[-1] for tr in live]).reshape(-1, 4)
        iou = box_iou(boxes, boxes)
        drop = set()
        for a in range(len(live)):
            for b in range(a + 1, len(live)):
                if iou[a, b] > 0.6 and live[a].vis[-1] and live[b].vis[-1]:
                    drop.add(b if live[a].start <= live[b].start else a)
        still = []
        for k, tr in enumerate(live):
            gone = k in drop or tr.since_update > int(c["max_age"])
            off = tr.boxes[-1][2] < 0 or tr.boxes[-1][0] > W or tr.boxes[-1][3] < 0 or tr.boxes[-1][1] > H
            if gone or off:
                tr.landmarker.close()
                done.append(tr)
            else:
                still.append(tr)
        live = still
    for tr in live:
        tr.landmarker.close()
    done.extend(live)

    out: list[Track] = []
    for tr in sorted(done, key=lambda x: x.start):
        vis = np.asarray(tr.vis, bool)
        if vis.sum() < int(c["min_visible_frames"]):
            continue
        idx = np.nonzero(vis)[0]
        sl = slice(int(idx[0]), int(idx[-1]) + 1)  # trim the coasting ends
        out.append(Track(id=len(out), frames=np.asarray(tr.frames[sl], np.int64), bbox=np.stack(tr.boxes[sl]),
                         vis=vis[sl], lm2d=np.stack(tr.lm2d[sl]), lmw=np.stack(tr.lmw[sl])))
    return out


def save_tracks(ts: TrackSet, path: str | os.PathLike) -> Path:
    arrays: dict[str, Any] = {"video": np.array(ts.video), "fps": np.array(ts.fps),
                              "image_size": np.asarray(ts.image_size, np.int64),
                              "num_frames": np.array(ts.num_frames), "num_tracks": np.array(len(ts.tracks)),
                              "meta": np.array(json.dumps(ts.meta, sort_keys=True, default=str))}
    for i, tr in enumerate(ts.tracks):
        for k in ("frames", "bbox", "vis", "lm2d", "lmw"):
            arrays[f"t{i}_{k}"] = getattr(tr, k)
        arrays[f"t{i}_id"] = np.array(tr.id)
    return save_npz_atomic(path, **arrays)


def load_tracks(path: str | os.PathLike) -> TrackSet:
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as d:
            a = {k: d[k] for k in d.files}
        tracks = [Track(id=int(a[f"t{i}_id"]), frames=a[f"t{i}_frames"], bbox=a[f"t{i}_bbox"],
                        vis=a[f"t{i}_vis"].astype(bool), lm2d=a[f"t{i}_lm2d"], lmw=a[f"t{i}_lmw"])
                  for i in range(int(a["num_tracks"]))]
        return TrackSet(video=str(a["video"]), fps=float(a["fps"]), image_size=tuple(int(v) for v in a["image_size"]),
                        num_frames=int(a["num_frames"]), tracks=tracks, meta=json.loads(str(a["meta"])))
    except (OSError, KeyError, ValueError) as e:
        raise UserError(f"{path}: not a readable tracks file ({type(e).__name__}: {e})") from None
