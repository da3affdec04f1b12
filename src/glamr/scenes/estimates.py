"""Stage-2 estimates from files (``dataset.estimates=file``), for the real-data loaders.

``estimates_format: glamr`` — one ``<estimates_dir>/<sequence>.npz`` per sequence, arrays over the
sequence's F frames for its P people (the dataset's person order), camera frame, semantics of
:mod:`glamr.scenes.camera`:
    body_pose (P, F, 23, 3) aa, root_orient (P, F, 3) aa (R~), trans (P, F, 3) SMPL translation (T~),
    betas (P, K) or (P, F, K), optional kp2d (P, F, 24, 3) pixels + confidence (SMPL order),
    optional vis (P, F) bool (frames with an estimate; default: all).

``estimates_format: hybrik`` — HybrIK (Li et al., CVPR 2021; the estimator GLAMR's paper uses), one run per
person. Looked up in this order for person i of a sequence:

1. ``<estimates_dir>/<sequence>/person<i>/res.pk`` (or ``<sequence>/res.pk`` for a one-person sequence): the
   file HybrIK's ``scripts/demo_video.py --save-pk`` writes, a pickle of per-frame arrays over the N frames
   where it found the person: ``pred_thetas`` (N, 96) the 24 joint rotations as quaternions (w, x, y, z)
   (or (N, 216) rotation matrices), ``pred_betas`` (N, 10), ``transl_camsys`` (N, 3) the pelvis in a camera
   of focal ``HYBRIK_FOCAL`` = 1000 px centred on the image (or ``transl`` (N, 3) in the per-frame camera of
   focal ``1000 / 256 * box width``), ``pred_uvd`` (N, 29, 3) joints in box units (pixels =
   ``uv * box width + box centre``, the first 24 are SMPL's), ``pred_scores`` (N, 29), ``bbox`` (N, 4) xyxy,
   ``img_path`` (N,) the frame files ``<video>-<k:06d>.png`` (ffmpeg numbering from 1: frame ``k - 1``).
   The pelvis is moved along its viewing ray to the dataset camera's focal length (pixels unchanged);
2. ``<estimates_dir>/<sequence>/person<i>.npz`` (or ``.pkl``), one row per sequence frame (F rows):
   ``pred_thetas`` (F, 24, 3, 3) | (F, 216) | (F, 96) | (F, 72) axis-angle, joint 0 = root (camera frame),
   ``pred_betas`` (F, 10), ``transl`` (F, 3) the **pelvis** position in the dataset's camera frame,
   optional ``pred_uv`` / ``kp2d`` (F, 24, 2|3) pixels, optional ``vis`` (F,).

``trans`` is derived as ``pelvis - rest_pelvis(betas)``. Missing 2D keypoints are the projected estimated
joints with confidence 1. Pickles are read through :mod:`glamr.utils.safe_pickle` (data only).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

import re

from ..geometry import matrix_to_aa, project, quat_to_matrix
from ..utils.errors import MissingFileError, UserError
from ..utils.safe_pickle import load_pickle

__all__ = ["load_estimates", "person_estimates", "read_hybrik_res", "HYBRIK_FOCAL"]

#: the focal length (pixels) of the camera HybrIK's demo assumes for ``transl_camsys``
HYBRIK_FOCAL = 1000.0
#: HybrIK's box side in its network input (``transl`` is for focal ``HYBRIK_FOCAL / HYBRIK_INPUT * box width``)
HYBRIK_INPUT = 256.0


def _rotations_aa(th: np.ndarray, path: Path) -> np.ndarray:
    """(N, 24, 3) axis-angle from (N, 72) aa, (N, 96) wxyz quaternions, (N, 216) / (N, 24, 3, 3) matrices."""
    n = th.shape[0]
    if th.size == n * 72 and th.shape[-1] in (72, 3) and th.shape[-2:] != (3, 3):
        return th.reshape(n, 24, 3)
    if th.size == n * 96:
        q = torch.as_tensor(th.reshape(n, 24, 4))
        q = q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)
        return matrix_to_aa(quat_to_matrix(q[..., [1, 2, 3, 0]])).numpy()  # wxyz -> xyzw
    if th.size == n * 216:
        return matrix_to_aa(torch.as_tensor(th.reshape(n, 24, 3, 3))).numpy()
    raise UserError(f"{path}: pred_thetas has shape {th.shape}, expected (N, 72) axis-angle, (N, 96) quaternions "
                    "or (N, 216) rotation matrices for 24 joints")


def _frame_number(p: Any) -> int | None:
    m = re.search(r"(\d+)\D*$", str(p).replace("\\", "/").rsplit("/", 1)[-1])
    return int(m.group(1)) if m else None


def read_hybrik_res(path: Path, F: int, K: np.ndarray) -> dict[str, np.ndarray]:
    """Per-sequence-frame arrays (F rows) of one HybrIK ``res.pk``: ``thetas`` aa (F, 24, 3), ``betas``,
    ``pelvis`` (F, 3) in the camera of ``K``, ``kp2d`` (F, 24, 3), ``vis`` (F,) (frames HybrIK saw)."""
    d = _read(path)
    th = _need(d, "pred_thetas", path).astype(np.float64)
    n = th.shape[0]
    aa = _rotations_aa(th, path)
    betas = _need(d, "pred_betas", path).reshape(n, -1).astype(np.float64)
    fx = float(K[0, 0])
    if "transl_camsys" in d:
        pelvis = np.asarray(d["transl_camsys"], np.float64).reshape(n, 3) * fx / HYBRIK_FOCAL
    else:
        box = _need(d, "bbox", path).reshape(n, 4).astype(np.float64)
        f_box = HYBRIK_FOCAL / HYBRIK_INPUT * (box[:, 2] - box[:, 0])
        pelvis = _need(d, "transl", path).reshape(n, 3).astype(np.float64) * (fx / f_box)[:, None]
    kp = None
    if "pred_uvd" in d and "bbox" in d:
        box = np.asarray(d["bbox"], np.float64).reshape(n, 4)
        w, c = box[:, 2] - box[:, 0], 0.5 * (box[:, :2] + box[:, 2:])
        uv = np.asarray(d["pred_uvd"], np.float64).reshape(n, -1, 3)[:, :24, :2] * w[:, None, None] + c[:, None]
        conf = (np.clip(np.asarray(d["pred_scores"], np.float64).reshape(n, -1)[:, :24], 0.0, 1.0)
                if "pred_scores" in d else np.ones((n, 24)))
        kp = np.concatenate([uv, conf[..., None]], -1)
    # rows -> sequence frames: one row per frame, or the frame numbers of img_path (ffmpeg counts from 1)
    if n == F and "img_path" not in d:
        idx = np.arange(F)
    else:
        names = d.get("img_path")
        nums = [_frame_number(p) for p in (names if names is not None else [])]
        if len(nums) != n or any(k is None for k in nums):
            raise UserError(f"{path}: {n} rows for a {F}-frame sequence and no frame numbers in img_path "
                            "(HybrIK's demo writes <video>-<k:06d>.png)")
        idx = np.asarray(nums, np.int64) - 1
        if idx.min() < 0 or idx.max() >= F or len(np.unique(idx)) != n:
            raise UserError(f"{path}: img_path frame numbers {int(idx.min()) + 1}..{int(idx.max()) + 1} do not fit "
                            f"the sequence's {F} frames (1-based, one row per frame)")
    out = {"thetas": np.zeros((F, 24, 3)), "betas": np.zeros((F, betas.shape[1])), "pelvis": np.zeros((F, 3)),
           "kp2d": None if kp is None else np.zeros((F, 24, 3)), "vis": np.zeros(F, bool)}
    out["thetas"][idx], out["betas"][idx], out["pelvis"][idx], out["vis"][idx] = aa, betas, pelvis, True
    out["betas"][~out["vis"]] = betas.mean(0)
    if kp is not None:
        out["kp2d"][idx] = kp
    return out


def _read(path: Path) -> dict[str, np.ndarray]:
    if path.suffix in (".pkl", ".pk"):
        d = load_pickle(path)
        if not isinstance(d, dict):
            raise UserError(f"{path}: holds a {type(d).__name__}, expected a dict of arrays (estimates file)")
        return {k: v if k == "img_path" else np.asarray(v) for k, v in d.items()}
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except ValueError as e:  # an object array needs pickle: refused
        raise UserError(f"{path}: not a plain-array .npz ({e}); save the estimates as numeric arrays") from None
    except Exception as e:  # noqa: BLE001 - a corrupt file is a user-fixable problem
        raise UserError(f"{path}: not a readable .npz ({e})") from None


def _need(d: dict, key: str, path: Path) -> np.ndarray:
    if key not in d:
        raise UserError(f"{path}: missing key {key} (estimates file, see glamr.scenes.estimates)")
    return np.asarray(d[key])


def load_estimates(cfg: Any, seq: str, P: int, F: int, K: np.ndarray, body: Any) -> list[dict[str, np.ndarray]]:
    """Per person: ``body_pose (F,23,3)``, ``root_orient (F,3)``, ``trans (F,3)``, ``betas (F,K)``, ``kp2d (F,24,3)``, ``vis (F,)``."""
    if not cfg.estimates_dir:
        raise MissingFileError("dataset.estimates_dir", "dataset.estimates_dir",
                               "a folder of per-sequence estimate files (or use dataset.estimates=simulated)")
    root = Path(cfg.estimates_dir)
    fmt = cfg.estimates_format
    out = []
    if fmt == "glamr":
        path = root / f"{seq}.npz"
        if not path.is_file():
            raise MissingFileError(path, "dataset.estimates_dir", f"a folder with {seq}.npz (glamr estimates format)")
        d = _read(path)
        for i in range(P):
            betas = _need(d, "betas", path)[i]
            e = {"body_pose": _need(d, "body_pose", path)[i].reshape(F, 23, 3),
                 "root_orient": _need(d, "root_orient", path)[i].reshape(F, 3),
                 "trans": _need(d, "trans", path)[i].reshape(F, 3),
                 "betas": np.broadcast_to(betas, (F, betas.shape[-1])) if betas.ndim == 1 else betas,
                 "vis": d["vis"][i].astype(bool) if "vis" in d else np.ones(F, bool)}
            e["kp2d"] = d["kp2d"][i] if "kp2d" in d else None
            out.append(e)
    elif fmt == "hybrik":
        for i in range(P):
            cands = [root / seq / f"person{i}" / "res.pk", *([root / seq / "res.pk"] if P == 1 else []),
                     root / seq / f"person{i}.npz", root / seq / f"person{i}.pkl"]
            path = next((p for p in cands if p.is_file()), None)
            if path is None:
                raise MissingFileError(cands[0], "dataset.estimates_dir",
                                       "HybrIK outputs per person (demo_video.py --save-pk's res.pk)")
            if path.name == "res.pk":
                h = read_hybrik_res(path, F, K)
                aa, betas, pelvis, vis, kp = h["thetas"], h["betas"], h["pelvis"], h["vis"], h["kp2d"]
            else:
                d = _read(path)
                aa = _rotations_aa(_need(d, "pred_thetas", path).astype(np.float64), path)
                betas = _need(d, "pred_betas", path).reshape(aa.shape[0], -1)
                pelvis = _need(d, "transl", path).reshape(-1, 3)
                vis = d["vis"].astype(bool) if "vis" in d else np.ones(aa.shape[0], bool)
                kp = d.get("kp2d", d.get("pred_uv"))
                if kp is not None and kp.shape[-1] == 2:
                    kp = np.concatenate([kp, np.ones(kp.shape[:-1] + (1,))], -1)
            with torch.no_grad():
                j0 = body.rest_joints(torch.as_tensor(betas, dtype=torch.float32))[:, 0].double().numpy()
            e = {"root_orient": aa[:, 0], "body_pose": aa[:, 1:], "betas": betas, "trans": pelvis - j0, "vis": vis,
                 "kp2d": kp}
            if e["trans"].shape[0] != F:
                raise UserError(f"{path}: {e['trans'].shape[0]} frames, the sequence has {F}")
            out.append(e)
    else:
        raise UserError(f"dataset.estimates_format={fmt!r}: choose glamr or hybrik")
    for e in out:
        if e["kp2d"] is None:
            with torch.no_grad():
                j = body(torch.as_tensor(e["body_pose"], dtype=torch.float32),
                         global_orient=torch.as_tensor(e["root_orient"], dtype=torch.float32),
                         betas=torch.as_tensor(e["betas"], dtype=torch.float32),
                         transl=torch.as_tensor(e["trans"], dtype=torch.float32)).joints
                uv = project(j.double(), torch.as_tensor(K, dtype=torch.float64)).numpy()
            e["kp2d"] = np.concatenate([uv, np.ones(uv.shape[:-1] + (1,))], -1)
    return out


def person_estimates(e: dict[str, np.ndarray], frames: np.ndarray, vis: np.ndarray) -> dict[str, np.ndarray]:
    """Record fields of one track from per-frame estimates (``vis`` narrowed to frames with an estimate)."""
    v = vis & e["vis"][frames]
    m = v[:, None]
    betas = e["betas"][frames][v].mean(0) if v.any() else e["betas"][frames].mean(0)
    return {
        "vis": v,
        "est_body_pose": np.where(m[..., None], e["body_pose"][frames], 0.0).astype(np.float32),
        "est_root_orient": np.where(m, e["root_orient"][frames], 0.0).astype(np.float32),
        "est_trans": np.where(m, e["trans"][frames], 0.0).astype(np.float32),
        "est_betas": betas.astype(np.float32),
        "kp2d": np.where(m[..., None], e["kp2d"][frames], 0.0).astype(np.float32),
    }
