"""3DPW (``dataset=3dpw``): ``<root>/sequenceFiles/{split}/*.pkl`` -> scene records.

Each pickle (Python-2 era, read with ``encoding="latin1"``) holds ``poses`` (P lists of (F, 72) SMPL
axis-angle), ``trans`` (P, F, 3), ``betas`` (P, 10+), ``cam_poses`` (F, 4, 4) world -> camera,
``cam_intrinsics`` (3, 3), ``poses2d`` (P, F, 3, 18) OpenPose/COCO-18 with confidence, ``campose_valid``
(P, F), ``img_frame_ids`` (F,), ``genders`` ('m' / 'f').

World frame: 3DPW's world is not z-up. Per sequence the up axis is found from the GT bodies (the mean
body-up direction snapped to the nearest +-axis), rotated onto +z, and the lowest GT foot joint is put at
z = 0; ``gt_T_w2c`` is the 3DPW camera composed with that change, so camera-frame quantities are exactly
3DPW's. A person's track covers its ``campose_valid`` frames; visible = valid and the box in the image.
Image size: ``dataset.image_size``, else the first image's, else twice the principal point.
Estimates: ``simulated`` (the noise model on GT) or ``file`` (:mod:`glamr.scenes.estimates`); with files,
missing 2D keypoints come from ``poses2d`` (COCO joints mapped onto SMPL joints, the others confidence 0).
Global GT of 3DPW is IMU-based: evaluate camera-frame and relative-person metrics (the dataset's default).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..body import JOINT_INDEX
from ..geometry import aa_to_matrix
from ..utils.errors import MissingFileError, UserError
from ..utils.safe_pickle import load_pickle
from .builder import estimates_meta, make_track, rigid_world_change
from .estimates import load_estimates
from .record import SceneRecord

__all__ = ["load_3dpw", "read_3dpw_pickle", "COCO18_TO_SMPL", "DOWNLOAD"]

DOWNLOAD = ("the 3DPW folder holding sequenceFiles/ (download sequenceFiles.zip and imageFiles.zip from "
            "https://virtualhumans.mpi-inf.mpg.de/3DPW/)")

#: OpenPose COCO-18 index -> SMPL joint index for the joints both have
COCO18_TO_SMPL = {1: JOINT_INDEX["neck"], 2: JOINT_INDEX["right_shoulder"], 3: JOINT_INDEX["right_elbow"],
                  4: JOINT_INDEX["right_wrist"], 5: JOINT_INDEX["left_shoulder"], 6: JOINT_INDEX["left_elbow"],
                  7: JOINT_INDEX["left_wrist"], 8: JOINT_INDEX["right_hip"], 9: JOINT_INDEX["right_knee"],
                  10: JOINT_INDEX["right_ankle"], 11: JOINT_INDEX["left_hip"], 12: JOINT_INDEX["left_knee"],
                  13: JOINT_INDEX["left_ankle"]}

_KEYS = ("poses", "trans", "betas", "cam_poses", "cam_intrinsics", "campose_valid", "genders")


def _bad(path: Path, what: str) -> UserError:
    return UserError(f"{path}: {what} (not a 3DPW sequence file; re-download sequenceFiles.zip from "
                     "https://virtualhumans.mpi-inf.mpg.de/3DPW/)")


def read_3dpw_pickle(path: Path) -> dict[str, Any]:
    """The sequence dict of one 3DPW pickle (read through the data-only unpickler), shapes checked.

    Every error names the file and the key: a wrong type, a wrong shape, people or frames that disagree.
    """
    d = load_pickle(path)
    if not isinstance(d, dict):
        raise _bad(path, f"holds a {type(d).__name__}, expected a dict")
    for k in _KEYS:
        if k not in d:
            raise _bad(path, f"missing key {k}")
    try:
        cam = np.asarray(d["cam_poses"], np.float64)
        K = np.asarray(d["cam_intrinsics"], np.float64)
    except (TypeError, ValueError):
        raise _bad(path, "cam_poses / cam_intrinsics are not numeric arrays") from None
    if cam.ndim != 3 or cam.shape[1:] != (4, 4) or cam.shape[0] == 0:
        raise _bad(path, f"cam_poses has shape {cam.shape}, expected (F, 4, 4)")
    if K.shape != (3, 3):
        raise _bad(path, f"cam_intrinsics has shape {K.shape}, expected (3, 3)")
    F = cam.shape[0]
    if not isinstance(d["poses"], (list, tuple, np.ndarray)) or len(d["poses"]) == 0:
        raise _bad(path, "poses is not a list of per-person arrays")
    P = len(d["poses"])
    want = {"poses": (F, 72), "trans": (F, 3), "campose_valid": (F,)}
    for k in ("poses", "trans", "betas", "campose_valid") + (("poses2d",) if "poses2d" in d else ()):
        try:
            arrs = [np.asarray(v, np.float64) for v in d[k]]
        except (TypeError, ValueError):
            raise _bad(path, f"{k} is not a list of numeric arrays") from None
        if len(arrs) != P:
            raise _bad(path, f"{k} has {len(arrs)} people, poses has {P}")
        for i, a in enumerate(arrs):
            if k in want and a.shape[: len(want[k])] != want[k]:
                raise _bad(path, f"{k}[{i}] has shape {a.shape}, expected {want[k]}")
            if k == "betas" and a.size < 10:
                raise _bad(path, f"betas[{i}] has {a.size} values, expected at least 10")
            if k == "poses2d" and (a.ndim != 3 or a.shape[0] != F or a.shape[1] != 3):
                raise _bad(path, f"poses2d[{i}] has shape {a.shape}, expected ({F}, 3, J)")
    return d


def _image_size(cfg: Any, root: Path, seq: str, K: np.ndarray) -> tuple[int, int]:
    if cfg.image_size:
        return int(cfg.image_size[0]), int(cfg.image_size[1])
    img = root / "imageFiles" / seq / "image_00000.jpg"
    if img.is_file():
        from PIL import Image

        with Image.open(img) as im:
            return im.size
    return int(round(2 * K[0, 2])), int(round(2 * K[1, 2]))


def _coco_to_smpl(p2d: np.ndarray) -> np.ndarray:
    """(F, 3, 18) COCO-18 -> (F, 24, 3) SMPL order, unmapped joints confidence 0."""
    F = p2d.shape[0]
    out = np.zeros((F, 24, 3), np.float32)
    for c, s in COCO18_TO_SMPL.items():
        out[:, s] = p2d[:, :, c]
    return out


def _up_alignment(body, poses, trans, betas, valid) -> tuple[np.ndarray, np.ndarray]:
    ups = []
    for p, v in zip(poses, valid):
        R = aa_to_matrix(torch.as_tensor(p[v, :3], dtype=torch.float64)).numpy()
        if len(R):
            ups.append(R[:, :, 1].mean(0))
    up = np.mean(ups, 0) if ups else np.array([0.0, 1.0, 0.0])
    axis = int(np.argmax(np.abs(up)))
    e = np.zeros(3)
    e[axis] = np.sign(up[axis])
    # rotation taking e onto +z (a proper rotation permuting axes)
    if axis == 2:
        A = np.diag([1.0, 1.0, 1.0]) if e[2] > 0 else np.diag([1.0, -1.0, -1.0])
    else:
        z = e
        x = np.zeros(3)
        x[(axis + 1) % 3] = 1.0
        y = np.cross(z, x)
        A = np.stack([x, y, z])  # rows: new axes in old coordinates
    return A, np.zeros(3)


def load_3dpw(cfg: Any, body: Any) -> list[SceneRecord]:
    root = Path(cfg.root)
    folder = root / "sequenceFiles" / cfg.split
    if not folder.is_dir():
        raise MissingFileError(folder, "dataset.root", DOWNLOAD)
    files = sorted(folder.glob("*.pkl"))
    if cfg.sequences:
        want = set(cfg.sequences)
        files = [f for f in files if f.stem in want]
    if not files:
        raise MissingFileError(folder / "*.pkl", "dataset.root", DOWNLOAD)
    scenes = []
    for k, path in enumerate(files):
        d = read_3dpw_pickle(path)
        seq = path.stem
        poses = [np.asarray(p, np.float64) for p in d["poses"]]
        trans = [np.asarray(t, np.float64) for t in d["trans"]]
        betas = [np.asarray(b, np.float64).reshape(-1)[:10] for b in d["betas"]]
        valid = [np.asarray(v).astype(bool) for v in d["campose_valid"]]
        cam = np.asarray(d["cam_poses"], np.float64)
        K = np.asarray(d["cam_intrinsics"], np.float64)
        F, P = cam.shape[0], len(poses)
        w, h = _image_size(cfg, root, seq, K)
        A, b = _up_alignment(body, poses, trans, betas, valid)
        # world change x' = A x + b (b puts the lowest foot on the ground, found below)
        people = []
        zmin = np.inf
        for i in range(P):
            j0 = body.rest_joints(torch.as_tensor(betas[i], dtype=torch.float32))[0].double().numpy()
            ro, tr = rigid_world_change(A, b, poses[i][:, :3], trans[i], j0)
            with torch.no_grad():
                j = body(torch.as_tensor(poses[i][:, 3:72], dtype=torch.float32).reshape(F, 23, 3),
                         global_orient=torch.as_tensor(ro, dtype=torch.float32),
                         betas=torch.as_tensor(betas[i], dtype=torch.float32),
                         transl=torch.as_tensor(tr, dtype=torch.float32)).joints.double().numpy()
            if valid[i].any():
                zmin = min(zmin, float(j[valid[i]][:, [7, 8, 10, 11], 2].min()))
            people.append((ro, tr, j, j0))
        zmin = 0.0 if not np.isfinite(zmin) else zmin
        Tw = np.eye(4)
        Tw[:3, :3], Tw[2, 3] = A, -zmin
        gt_T_w2c = cam @ np.linalg.inv(Tw)  # new world -> old world -> camera
        est = load_estimates(cfg, seq, P, F, K, body) if cfg.estimates == "file" else None
        if est is not None and "poses2d" in d:
            for i, e in enumerate(est):
                if np.all(e["kp2d"][..., 2] == 1.0) and len(d["poses2d"]) > i:
                    e["kp2d"] = _coco_to_smpl(np.asarray(d["poses2d"][i], np.float32))
        rng = np.random.default_rng([int(cfg.seed), k])
        persons = []
        genders = list(d.get("genders", ["n"] * P))
        for i, (ro, tr, j, j0) in enumerate(people):
            frames = np.nonzero(valid[i])[0]
            if len(frames) == 0:
                continue
            tr_g = tr.copy()
            tr_g[:, 2] -= zmin
            jw = j.copy()
            jw[..., 2] -= zmin
            gt = {"root_orient": ro[frames], "trans": tr_g[frames],
                  "body_pose": poses[i][frames, 3:72].reshape(-1, 23, 3), "betas": betas[i]}
            g = {"m": "male", "f": "female"}.get(str(genders[i])[:1], "neutral")
            persons.append(make_track(frames, jw[frames], gt_T_w2c[frames], K, (w, h), cfg, body, rng, 30.0,
                                      gt_smpl=gt, estimates=None if est is None else est[i], pid=f"{i}", gender=g))
        scenes.append(SceneRecord(name=seq, fps=30.0, image_size=np.array([w, h]), K=K, num_frames=F,
                                  persons=persons, gt_T_w2c=gt_T_w2c, source="3dpw",
                                  meta={"img_frame_ids": np.asarray(d.get("img_frame_ids", np.arange(F))).tolist(),
                                        "up_axis_change": A.tolist(), "ground_shift": -zmin,
                                        **estimates_meta(cfg, body, "3DPW")}).validate(str(path)))
    return scenes
