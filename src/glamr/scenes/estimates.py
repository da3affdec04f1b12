"""Stage-2 estimates from files (``dataset.estimates=file``), for the real-data loaders.

``estimates_format: glamr`` — one ``<estimates_dir>/<sequence>.npz`` per sequence, arrays over the
sequence's F frames for its P people (the dataset's person order), camera frame, semantics of
:mod:`glamr.scenes.camera`:
    body_pose (P, F, 23, 3) aa, root_orient (P, F, 3) aa (R~), trans (P, F, 3) SMPL translation (T~),
    betas (P, K) or (P, F, K), optional kp2d (P, F, 24, 3) pixels + confidence (SMPL order),
    optional vis (P, F) bool (frames with an estimate; default: all).

``estimates_format: hybrik`` — the common HybrIK-style output, one file per person,
``<estimates_dir>/<sequence>/person<i>.npz`` (or ``.pkl``) with per-frame keys
    pred_thetas (F, 24, 3, 3) | (F, 216) rotation matrices or (F, 72) axis-angle, joint 0 = root (camera frame),
    pred_betas (F, 10), transl (F, 3) the **pelvis** position in the camera frame,
    optional pred_uv / kp2d (F, 24, 2|3) pixels, optional vis (F,).
    ``trans`` is derived as ``transl - rest_pelvis(betas)``. Missing 2D keypoints are the projected estimated
    joints with confidence 1.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..geometry import matrix_to_aa, project
from ..utils.errors import MissingFileError, UserError
from ..utils.safe_pickle import load_pickle

__all__ = ["load_estimates", "person_estimates"]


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
            path = next((p for p in (root / seq / f"person{i}.npz", root / seq / f"person{i}.pkl") if p.is_file()), None)
            if path is None:
                raise MissingFileError(root / seq / f"person{i}.npz", "dataset.estimates_dir",
                                       "HybrIK-style per-person estimate files")
            d = _read(path)
            th = _need(d, "pred_thetas", path).astype(np.float64)
            if th.shape[-1] == 72 and th.ndim == 2:
                aa = th.reshape(-1, 24, 3)
            else:
                aa = matrix_to_aa(torch.as_tensor(th.reshape(-1, 24, 3, 3))).numpy()
            betas = _need(d, "pred_betas", path).reshape(aa.shape[0], -1)
            with torch.no_grad():
                j0 = body.rest_joints(torch.as_tensor(betas, dtype=torch.float32))[:, 0].double().numpy()
            e = {"root_orient": aa[:, 0], "body_pose": aa[:, 1:], "betas": betas,
                 "trans": _need(d, "transl", path).reshape(-1, 3) - j0,
                 "vis": d["vis"].astype(bool) if "vis" in d else np.ones(aa.shape[0], bool)}
            kp = d.get("kp2d", d.get("pred_uv"))
            if kp is not None and kp.shape[-1] == 2:
                kp = np.concatenate([kp, np.ones(kp.shape[:-1] + (1,))], -1)
            e["kp2d"] = kp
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
