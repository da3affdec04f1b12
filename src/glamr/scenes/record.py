"""The scene record: everything the global optimizer reads about one sequence, from any dataset.

One ``.npz`` per sequence (:func:`save_scene` / :func:`load_scene`); loading validates every array and a
wrong shape or a missing key raises :class:`SceneFormatError` naming the file and the key.

Conventions
-----------
- World z up, metres; camera OpenCV (x right, y down, z forward); ``T_w2c`` maps world to camera.
- Frames are global camera-frame indices ``0 .. F-1`` of the sequence at ``fps``.
- Rotations axis-angle; joints in SMPL's 24-joint order (:mod:`glamr.body.joints`).
- Camera-frame estimates follow :mod:`glamr.scenes.camera`: the body posed with ``est_root_orient`` and
  ``est_trans`` (and ``est_betas``) *is* the person in camera coordinates; SMPL rotates about the pelvis.

Scene level (``SceneRecord``)
    name, source (dataset name), fps, image_size ``(2,)`` int (w, h), K ``(3, 3)`` (the intrinsics the
    method assumes), num_frames F, persons, gt_T_w2c ``(F, 4, 4)`` or None, gt_K ``(F, 3, 3)`` or None
    (exact per-frame intrinsics where they differ from ``K``, e.g. the Dynamic-H36M window), meta (JSON dict);
    optional measured camera motion (from the static background, e.g. :mod:`glamr.video.camera_motion`, or
    any visual odometry / SLAM): cam_rel ``(F-1, 4, 4)`` the rigid motion ``T_{c_{t+1} <- c_t}`` of camera
    coordinates from frame t to t+1 (metres), cam_rel_w ``(F-1,)`` its confidence (0 = no measurement).
Per person (``PersonTrack``), T frames of the track:
    frames ``(T,)`` int64 increasing global indices; bbox ``(T, 4)`` xyxy pixels; vis ``(T,)`` bool;
    est_body_pose ``(T, 23, 3)``, est_root_orient ``(T, 3)`` (R~), est_trans ``(T, 3)`` (T~), est_betas
    ``(K,)`` — valid where vis (zeros elsewhere); kp2d ``(T, 24, 3)`` pixels + confidence (0 = missing);
    ground truth or None: gt_body_pose ``(T, 23, 3)``, gt_root_orient ``(T, 3)`` world, gt_trans ``(T, 3)``
    world, gt_betas ``(K',)``, gt_joints ``(T, 24, 3)`` world; gender; id.

Values (checked by ``validate``, so on every load and save): ``fps`` > 0, ``image_size`` > 0, ``K`` finite
with positive focal lengths, ground truth and cameras finite — else ``SceneFormatError``. Estimates must be
finite where visible: a visible frame whose ``est_body_pose`` / ``est_root_orient`` / ``est_trans`` / ``bbox``
is not finite, or whose root is not in front of the camera (``est_trans`` z <= ``MIN_DEPTH``), is masked
(``vis`` false); a keypoint with a non-finite value or a negative confidence gets confidence 0 and pixel
(0, 0); non-finite ``est_betas`` entries become 0 (the mean shape); non-finite values elsewhere become 0.
The counts are logged and kept in ``meta["input_checks"]`` and ``meta["notes"]`` (shown in the metrics
report).
"""
from __future__ import annotations

import json
import logging
import os
import re
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from ..utils.errors import UserError
from ..utils.io import save_npz_atomic

__all__ = ["PersonTrack", "SceneRecord", "SceneFormatError", "save_scene", "load_scene", "load_scene_dir",
           "FORMAT_VERSION", "MIN_DEPTH"]

log = logging.getLogger(__name__)

FORMAT_VERSION = 1

#: a visible frame's estimated root must lie at least this far in front of the camera (m)
MIN_DEPTH = 0.01

_EST = ("est_body_pose", "est_root_orient", "est_trans", "est_betas", "kp2d")
_GT = ("gt_body_pose", "gt_root_orient", "gt_trans", "gt_betas", "gt_joints")


class SceneFormatError(UserError, ValueError):
    """A scene file (or record) with a missing key or a wrong shape; the message names file and key."""


def _shape_spec(T: int) -> dict[str, tuple]:
    # None = any size for that dim (the shape vector length K)
    return {
        "frames": (T,), "bbox": (T, 4), "vis": (T,),
        "est_body_pose": (T, 23, 3), "est_root_orient": (T, 3), "est_trans": (T, 3), "est_betas": (None,),
        "kp2d": (T, 24, 3),
        "gt_body_pose": (T, 23, 3), "gt_root_orient": (T, 3), "gt_trans": (T, 3), "gt_betas": (None,),
        "gt_joints": (T, 24, 3),
    }


def _check(arr: np.ndarray, want: tuple, where: str, key: str) -> None:
    if arr.ndim != len(want) or any(w is not None and s != w for s, w in zip(arr.shape, want)):
        pretty = "(" + ", ".join("K" if w is None else str(w) for w in want) + ")"
        raise SceneFormatError(f"{where}: {key} has shape {tuple(arr.shape)}, expected {pretty}")


def _check_intrinsics(K: np.ndarray, where: str, key: str) -> None:
    """Finite intrinsics ``(..., 3, 3)`` with positive focal lengths."""
    if not np.isfinite(K).all():
        raise SceneFormatError(f"{where}: {key} is not finite")
    f = K[..., [0, 1], [0, 1]]
    if (f <= 0).any():
        raise SceneFormatError(f"{where}: {key} has focal length {float(f.min())}, expected > 0 pixels "
                               "(set the camera's focal length or field of view)")


@dataclass
class PersonTrack:
    frames: np.ndarray
    bbox: np.ndarray
    vis: np.ndarray
    est_body_pose: np.ndarray
    est_root_orient: np.ndarray
    est_trans: np.ndarray
    est_betas: np.ndarray
    kp2d: np.ndarray
    gt_body_pose: np.ndarray | None = None
    gt_root_orient: np.ndarray | None = None
    gt_trans: np.ndarray | None = None
    gt_betas: np.ndarray | None = None
    gt_joints: np.ndarray | None = None
    gender: str = "neutral"
    id: str = ""

    def validate(self, where: str = "person", prefix: str = "") -> None:
        """Coerce dtypes and check shapes; errors read ``<where>: <prefix><key> ...``."""
        self.frames = np.asarray(self.frames, dtype=np.int64)
        self.vis = np.asarray(self.vis, dtype=bool)
        if self.frames.ndim != 1:
            raise SceneFormatError(f"{where}: {prefix}frames has shape {tuple(self.frames.shape)}, expected (T,)")
        T = self.frames.shape[0]
        if T > 1 and np.any(np.diff(self.frames) <= 0):
            raise SceneFormatError(f"{where}: {prefix}frames must be strictly increasing")
        for key, want in _shape_spec(T).items():
            v = getattr(self, key)
            if v is None:
                if key in _GT:
                    continue
                raise SceneFormatError(f"{where}: missing key {prefix}{key}")
            if key not in ("frames", "vis"):
                v = np.asarray(v, dtype=np.float32)
                setattr(self, key, v)
            _check(v, want, where, prefix + key)
        for key in _GT:
            v = getattr(self, key)
            if v is not None and not np.isfinite(v).all():
                raise SceneFormatError(f"{where}: {prefix}{key} has {int((~np.isfinite(v)).sum())} non-finite "
                                       "values (ground truth must be finite: fix or regenerate the file)")

    def sanitize(self) -> dict[str, int]:
        """Mask what cannot be used (see the module doc); returns the counts of what was changed."""
        T = self.num_frames
        est = (self.est_body_pose.reshape(T, -1), self.est_root_orient, self.est_trans, self.bbox)
        with np.errstate(invalid="ignore"):
            ok = np.isfinite(np.concatenate(est, axis=1)).all(1) & (self.est_trans[:, 2] > MIN_DEPTH)
        bad = self.vis & ~ok
        self.vis = self.vis & ok
        kp = self.kp2d
        with np.errstate(invalid="ignore"):
            kp_bad = ~np.isfinite(kp).all(-1) | ~(kp[..., 2] >= 0)
        n_kp = int((kp_bad & (kp[..., 2] != 0) & self.vis[:, None]).sum())  # used as observations before
        kp_bad |= bad[:, None]  # a masked frame's keypoints are not observations either
        if kp_bad.any():
            self.kp2d = np.where(kp_bad[..., None], 0.0, kp).astype(np.float32)
        n_betas = int((~np.isfinite(self.est_betas)).sum())
        for key in ("est_body_pose", "est_root_orient", "est_trans", "est_betas", "bbox"):
            v = getattr(self, key)
            if not np.isfinite(v).all():
                setattr(self, key, np.nan_to_num(v, nan=0.0, posinf=0.0, neginf=0.0).astype(np.float32))
        return {"masked_frames": int(bad.sum()), "masked_keypoints": n_kp, "betas_replaced": n_betas}

    @property
    def num_frames(self) -> int:
        return int(self.frames.shape[0])

    @property
    def has_gt(self) -> bool:
        return self.gt_joints is not None

    def slice(self, start: int, stop: int) -> "PersonTrack":
        """The track's frames ``[start, stop)`` (indices into the track, not scene frames); shapes kept."""
        per_frame = {k for k, spec in _shape_spec(0).items() if spec[0] == 0}
        return PersonTrack(**{k: v[start:stop] if k in per_frame and v is not None else v
                              for k, v in vars(self).items()})


@dataclass
class SceneRecord:
    name: str
    fps: float
    image_size: np.ndarray  # (2,) w, h
    K: np.ndarray  # (3, 3)
    num_frames: int
    persons: list[PersonTrack]
    gt_T_w2c: np.ndarray | None = None  # (F, 4, 4)
    gt_K: np.ndarray | None = None  # (F, 3, 3)
    source: str = ""
    meta: dict[str, Any] = field(default_factory=dict)
    cam_rel: np.ndarray | None = None  # (F-1, 4, 4) measured T_{c_{t+1} <- c_t}
    cam_rel_w: np.ndarray | None = None  # (F-1,) its confidence, 0 = none

    def validate(self, where: str | None = None) -> "SceneRecord":
        where = where or self.name
        try:
            self.fps = float(self.fps)
        except (TypeError, ValueError):
            raise SceneFormatError(f"{where}: fps is {self.fps!r}, expected a number") from None
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise SceneFormatError(f"{where}: fps is {self.fps}, expected a positive frame rate (frames per second)")
        self.image_size = np.asarray(self.image_size, dtype=np.int64).reshape(-1)
        _check(self.image_size, (2,), where, "image_size")
        if (self.image_size <= 0).any():
            raise SceneFormatError(f"{where}: image_size is {self.image_size.tolist()}, expected positive (w, h)")
        self.K = np.asarray(self.K, dtype=np.float32)
        _check(self.K, (3, 3), where, "K")
        _check_intrinsics(self.K, where, "K")
        F = int(self.num_frames)
        if F < 1:
            raise SceneFormatError(f"{where}: num_frames is {F}, expected at least 1")
        for key in ("gt_T_w2c", "gt_K"):
            v = getattr(self, key)
            if v is not None:
                v = np.asarray(v, dtype=np.float32)
                setattr(self, key, v)
                _check(v, (F, 4, 4) if key == "gt_T_w2c" else (F, 3, 3), where, key)
                if key == "gt_K":
                    _check_intrinsics(v, where, key)
                elif not np.isfinite(v).all():
                    raise SceneFormatError(f"{where}: gt_T_w2c is not finite on "
                                           f"{int((~np.isfinite(v).all((1, 2))).sum())} frames")
        if (self.cam_rel is None) != (self.cam_rel_w is None):
            raise SceneFormatError(f"{where}: cam_rel and cam_rel_w come together (one is missing)")
        if self.cam_rel is not None:
            self.cam_rel = np.asarray(self.cam_rel, dtype=np.float32)
            self.cam_rel_w = np.asarray(self.cam_rel_w, dtype=np.float32)
            _check(self.cam_rel, (max(F - 1, 0), 4, 4), where, "cam_rel")
            _check(self.cam_rel_w, (max(F - 1, 0),), where, "cam_rel_w")
            if not (np.isfinite(self.cam_rel).all() and np.isfinite(self.cam_rel_w).all()
                    and (self.cam_rel_w >= 0).all()):
                raise SceneFormatError(f"{where}: cam_rel / cam_rel_w must be finite, weights >= 0")
        counts: dict[str, int] = {}
        for i, p in enumerate(self.persons):
            p.validate(where, prefix=f"p{i}_")
            if p.num_frames and (p.frames[0] < 0 or p.frames[-1] >= F):
                raise SceneFormatError(f"{where}: person {i} frames outside 0..{F - 1}")
            for k, n in p.sanitize().items():
                if n:
                    counts[k] = counts.get(k, 0) + n
                    counts[f"p{i}_{k}"] = n
        if counts:
            self._record_checks(where, counts)
        return self

    def _record_checks(self, where: str, counts: dict[str, int]) -> None:
        total = dict(self.meta.get("input_checks", {}))
        for k, n in counts.items():
            total[k] = int(total.get(k, 0)) + n
        self.meta["input_checks"] = total
        note = (f"{self.name}: input checks masked {total.get('masked_frames', 0)} visible frame(s) with non-finite "
                f"or behind-camera estimates, {total.get('masked_keypoints', 0)} non-finite keypoint(s), and set "
                f"{total.get('betas_replaced', 0)} non-finite shape value(s) to the mean shape")
        self.meta["notes"] = [n for n in self.meta.get("notes", []) if not n.startswith(f"{self.name}: input checks")]
        self.meta["notes"].append(note)
        per = ", ".join(f"{k}={n}" for k, n in counts.items() if k.startswith("p"))
        log.warning("%s: masked bad scene inputs (%s)", where, per)

    @property
    def has_gt(self) -> bool:
        return bool(self.persons) and all(p.has_gt for p in self.persons)

    def to_arrays(self) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {
            "format_version": np.array(FORMAT_VERSION), "name": np.array(self.name), "source": np.array(self.source),
            "fps": np.array(float(self.fps)), "image_size": np.asarray(self.image_size), "K": np.asarray(self.K),
            "num_frames": np.array(int(self.num_frames)), "num_persons": np.array(len(self.persons)),
            "meta": np.array(json.dumps(self.meta, sort_keys=True, default=_json_default)),
        }
        for key in ("gt_T_w2c", "gt_K", "cam_rel", "cam_rel_w"):
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        for i, p in enumerate(self.persons):
            for f in fields(p):
                v = getattr(p, f.name)
                if v is not None:
                    out[f"p{i}_{f.name}"] = np.asarray(v)
        return out


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)


def save_scene(scene: SceneRecord, path: str | os.PathLike) -> Path:
    """Validate and write ``scene`` atomically to ``path`` (``.npz``)."""
    scene.validate()
    return save_npz_atomic(path, **scene.to_arrays())


_SCENE_KEYS = ("name", "fps", "image_size", "K", "num_frames", "num_persons")
_PERSON_RE = re.compile(r"^p(\d+)_(.+)$")


def load_scene(path: str | os.PathLike) -> SceneRecord:
    """Read and validate one scene file; ``SceneFormatError`` names the file and the offending key."""
    path = Path(path)
    try:
        data = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise SceneFormatError(f"{path}: no such scene file") from None
    except Exception as e:  # noqa: BLE001 - a corrupt file is a user-fixable problem
        raise SceneFormatError(f"{path}: not a readable .npz scene file ({e})") from None
    arrays = {}
    with data:
        for k in data.files:
            try:
                arrays[k] = data[k]
            except ValueError:  # an object array: would need pickle, which can run code
                raise SceneFormatError(f"{path}: key {k} is an object array (needs pickle); scene files hold "
                                       "numeric and string arrays only: re-save it with glamr.scenes.save_scene"
                                       ) from None
            except Exception as e:  # noqa: BLE001 - a corrupt member is a user-fixable problem
                raise SceneFormatError(f"{path}: key {k} is not readable ({e})") from None
    for key in _SCENE_KEYS:
        if key not in arrays:
            raise SceneFormatError(f"{path}: missing key {key}")
    for key in ("fps", "num_frames", "num_persons"):
        if arrays[key].size != 1 or arrays[key].dtype.kind not in "iuf":
            raise SceneFormatError(f"{path}: {key} is {arrays[key].tolist()!r}, expected one number")
    n = int(arrays["num_persons"])
    per: list[dict[str, np.ndarray]] = [{} for _ in range(n)]
    for k, v in arrays.items():
        m = _PERSON_RE.match(k)
        if m and int(m.group(1)) < n:
            per[int(m.group(1))][m.group(2)] = v
    person_fields = {f.name for f in fields(PersonTrack)}
    persons = []
    for i, d in enumerate(per):
        for key in ("frames", "bbox", "vis") + _EST:
            if key not in d:
                raise SceneFormatError(f"{path}: missing key p{i}_{key}")
        kw = {k: (str(v) if k in ("gender", "id") else v) for k, v in d.items() if k in person_fields}
        persons.append(PersonTrack(**kw))
    scene = SceneRecord(
        name=str(arrays["name"]), fps=float(arrays["fps"]), image_size=arrays["image_size"], K=arrays["K"],
        num_frames=int(arrays["num_frames"]), persons=persons,
        gt_T_w2c=arrays.get("gt_T_w2c"), gt_K=arrays.get("gt_K"),
        cam_rel=arrays.get("cam_rel"), cam_rel_w=arrays.get("cam_rel_w"),
        source=str(arrays.get("source", "")), meta=_meta(path, arrays.get("meta")),
    )
    try:
        scene.validate(str(path))
    except SceneFormatError as e:
        msg = str(e)
        raise SceneFormatError(msg if msg.startswith(str(path)) else f"{path}: {msg}") from None
    return scene


def _meta(path: Path, v: Any) -> dict[str, Any]:
    try:
        meta = json.loads(str(v)) if v is not None else {}
    except json.JSONDecodeError:
        raise SceneFormatError(f"{path}: meta is not JSON") from None
    if not isinstance(meta, dict):
        raise SceneFormatError(f"{path}: meta is not a JSON object")
    return meta


def load_scene_dir(folder: str | os.PathLike) -> list[SceneRecord]:
    """Every ``*.npz`` scene of a folder, sorted by name."""
    folder = Path(folder)
    return [load_scene(p) for p in sorted(folder.glob("*.npz"))]
