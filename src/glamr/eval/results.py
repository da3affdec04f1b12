"""The result file of a method on one sequence: ``<results>/<method>/<sequence>.npz``.

Written by the global optimizer (``glamr.optim``) and any baseline; read by ``evaluate.py``. Arrays cover all
F camera frames of the sequence (index = global frame index of the scene record) and the P people in the
scene record's order; values outside a person's track frames are ignored (NaN allowed).

Keys (float32 unless noted; world z up, metres, axis-angle, SMPL joint order):
    T_w2c        (F, 4, 4)     estimated camera extrinsics, world -> camera (OpenCV)      required
    joints       (P, F, 24, 3) world joints of each person                              required
    root_orient  (P, F, 3)     world root orientation (body -> world)                   required
    trans        (P, F, 3)     world SMPL translation (pelvis = trans + rest pelvis)     required
    body_pose    (P, F, 23, 3) body pose                                                optional
    betas        (P, K)        shape                                                    optional
    vertices     (P, F, V, 3)  world mesh vertices (for G-PVE)                          optional
    samples_joints (P, S, F, 24, 3) S sampled motions (world joints) for best-of-N      optional
    K            (3, 3)        intrinsics used                                          optional
    meta         str           JSON (method name, settings, timings)                    optional
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..utils.errors import UserError
from ..utils.io import safe_name, save_npz_atomic

__all__ = ["ResultRecord", "ResultFormatError", "save_result", "load_result", "result_from_scene", "list_methods",
           "with_safe_names"]


class ResultFormatError(UserError, ValueError):
    """A result file with a missing key or a wrong shape (the message names file and key)."""


@dataclass
class ResultRecord:
    T_w2c: np.ndarray
    joints: np.ndarray
    root_orient: np.ndarray
    trans: np.ndarray
    body_pose: np.ndarray | None = None
    betas: np.ndarray | None = None
    vertices: np.ndarray | None = None
    samples_joints: np.ndarray | None = None
    K: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def num_persons(self) -> int:
        return int(self.joints.shape[0])

    @property
    def num_frames(self) -> int:
        return int(self.T_w2c.shape[0])

    def validate(self, where: str = "result", num_frames: int | None = None, num_persons: int | None = None
                 ) -> "ResultRecord":
        def chk(key, want):
            v = getattr(self, key)
            if v is None:
                return
            v = np.asarray(v, dtype=np.float32)
            setattr(self, key, v)
            if v.ndim != len(want) or any(w is not None and s != w for s, w in zip(v.shape, want)):
                pretty = "(" + ", ".join("?" if w is None else str(w) for w in want) + ")"
                raise ResultFormatError(f"{where}: {key} has shape {tuple(v.shape)}, expected {pretty}")

        for key in ("T_w2c", "joints", "root_orient", "trans"):
            if getattr(self, key) is None:
                raise ResultFormatError(f"{where}: missing key {key}")
        F = num_frames if num_frames is not None else np.asarray(self.T_w2c).shape[0]
        P = num_persons if num_persons is not None else np.asarray(self.joints).shape[0]
        chk("T_w2c", (F, 4, 4))
        chk("joints", (P, F, 24, 3))
        chk("root_orient", (P, F, 3))
        chk("trans", (P, F, 3))
        chk("body_pose", (P, F, 23, 3))
        chk("betas", (P, None))
        chk("vertices", (P, F, None, 3))
        chk("samples_joints", (P, None, F, 24, 3))
        chk("K", (3, 3))
        return self


def save_result(path: str | os.PathLike, result: ResultRecord) -> Path:
    """Validate and write a result file atomically (never one with a NaN where a value is expected)."""
    result.validate(str(path))
    _check_finite(result, str(path))
    arrays = {k: getattr(result, k) for k in ("T_w2c", "joints", "root_orient", "trans", "body_pose", "betas",
                                               "vertices", "samples_joints", "K") if getattr(result, k) is not None}
    return save_npz_atomic(path, meta=np.array(json.dumps(result.meta, default=str)), **arrays)


def _check_finite(r: ResultRecord, where: str) -> None:
    """Cameras, shapes and K finite; no inf; per person a frame is wholly finite or wholly NaN (not in a track)."""
    def fail(key: str) -> None:
        raise ResultFormatError(f"{where}: refused to write a result with non-finite {key} (the method diverged "
                                "or got non-finite inputs); nothing was written")

    for key in ("T_w2c", "betas", "K"):
        if getattr(r, key) is not None and not np.isfinite(getattr(r, key)).all():
            fail(key)
    for key in ("joints", "root_orient", "trans", "body_pose", "vertices", "samples_joints"):
        if getattr(r, key) is not None and np.isinf(getattr(r, key)).any():
            fail(key)
    frame = np.isfinite(r.joints).all((-1, -2))  # (P, F) frames with a value; the others must be all NaN
    if not (frame | np.isnan(r.joints).all((-1, -2))).all():
        fail("joints")
    for key in ("root_orient", "trans"):
        if not np.isfinite(getattr(r, key)).all(-1)[frame].all():
            fail(key)


def load_result(path: str | os.PathLike, scene: Any = None) -> ResultRecord:
    """Read and validate a result file (against a ``SceneRecord``'s F and P when given)."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise ResultFormatError(f"{path}: no such result file") from None
    except Exception as e:  # noqa: BLE001
        raise ResultFormatError(f"{path}: not a readable .npz result file ({e})") from None
    meta = json.loads(str(arrays.pop("meta", "{}")))
    known = {"T_w2c", "joints", "root_orient", "trans", "body_pose", "betas", "vertices", "samples_joints", "K"}
    rec = ResultRecord(**{k: v for k, v in arrays.items() if k in known}, meta=meta) if all(
        k in arrays for k in ("T_w2c", "joints", "root_orient", "trans")) else None
    if rec is None:
        missing = next(k for k in ("T_w2c", "joints", "root_orient", "trans") if k not in arrays)
        raise ResultFormatError(f"{path}: missing key {missing}")
    F = None if scene is None else int(scene.num_frames)
    P = None if scene is None else len(scene.persons)
    rec.validate(str(path), F, P)
    if scene is not None:
        for i, p in enumerate(scene.persons):
            ok = np.isfinite(rec.joints[i, p.frames]).all(axis=(-1, -2))
            # all NaN: the method left this person out (too few visible frames); partly NaN is an error
            if ok.any() and not ok.all():
                raise ResultFormatError(f"{path}: joints of person {i} are not finite on its track frames")
    return rec


def result_from_scene(scene: Any, method: str = "gt") -> ResultRecord:
    """The perfect result of a scene with ground truth (GT world motion and GT cameras): metrics are 0."""
    F, P = int(scene.num_frames), len(scene.persons)
    if not scene.has_gt or scene.gt_T_w2c is None:
        raise ValueError(f"{scene.name}: no ground truth to build a result from")
    nan = np.float32("nan")
    joints = np.full((P, F, 24, 3), nan, np.float32)
    ro = np.full((P, F, 3), nan, np.float32)
    tr = np.full((P, F, 3), nan, np.float32)
    bp = np.full((P, F, 23, 3), nan, np.float32)
    K = max(len(p.gt_betas) for p in scene.persons)
    betas = np.zeros((P, K), np.float32)
    for i, p in enumerate(scene.persons):
        joints[i, p.frames], ro[i, p.frames], tr[i, p.frames] = p.gt_joints, p.gt_root_orient, p.gt_trans
        if p.gt_body_pose is not None:
            bp[i, p.frames] = p.gt_body_pose
        betas[i, : len(p.gt_betas)] = p.gt_betas
    return ResultRecord(T_w2c=np.asarray(scene.gt_T_w2c, np.float32), joints=joints, root_orient=ro, trans=tr,
                        body_pose=bp, betas=betas, K=np.asarray(scene.K, np.float32), meta={"method": method})


def list_methods(results_dir: str | os.PathLike) -> list[str]:
    """Method folders of ``results_dir`` that hold at least one ``.npz`` result file, sorted."""
    d = Path(results_dir)
    return sorted(p.name for p in d.iterdir() if p.is_dir() and any(p.glob("*.npz")))


def with_safe_names(scenes: list[Any], where: str = "dataset") -> list[Any]:
    """The scene records with names that are plain file names (:func:`glamr.utils.io.safe_name`): a result
    file is ``<results>/<method>/<name>.npz``, so a name such as ``../../x`` must not reach a path. Usual
    names are unchanged; two scenes whose names give one file name are a UserError naming both."""
    import dataclasses

    out, seen = [], {}
    for sc in scenes:
        name = safe_name(sc.name)
        if name in seen:
            raise UserError(f"{where}: scenes {seen[name]!r} and {sc.name!r} would share the result file "
                            f"{name}.npz; give every scene its own name")
        seen[name] = sc.name
        if name != sc.name:
            import logging

            logging.getLogger(__name__).warning("%s: scene name %r is not a plain file name; its results are "
                                                "<method>/%s.npz", where, sc.name, name)
            sc = dataclasses.replace(sc, name=name)
        out.append(sc)
    return out
