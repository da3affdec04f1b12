"""Human3.6M (``dataset=h36m``) and Dynamic Human3.6M (``dataset=dynamic_h36m``, SPEC section 6).

Layout under ``dataset.root`` (the widely used VideoPose3D-style preprocessing):

    data_3d_h36m.npz        positions_3d: {subject: {action: (T, 32, 3)}} world joints in metres, 50 fps
                            (a pickled dict inside the npz, as VideoPose3D's prepare_data_h36m.py writes it)
    cameras.json            {subject: [4 x {"id": "54138969", "orientation": [w, x, y, z] (camera -> world
                            rotation), "translation": [x, y, z] camera centre in world, **mm**,
                            "center": [cx, cy], "focal_length": [fx, fy], "res_w": 1000, "res_h": 1002}]}
    smpl/<S>/<action>.npz   optional SMPL fits in the same world and frames: poses (T, 72), trans (T, 3),
                            betas (10,) — needed for simulated estimates and GT rotations
    images/<S>/<action>.<camera id>/<frame:06d>.jpg   optional frames (Dynamic-H36M crops)

The 32 H36M joints are mapped onto SMPL's 24 (pelvis, hips, knees, ankles, toes, thorax -> spine3, neck,
head, shoulders, elbows, wrists); spine1/2, collars and hands are interpolated, so evaluate on ``eval14``
(the dataset default). Without SMPL fits the GT root orientation comes from the hips and the spine.
Frames are resampled from ``source_fps`` to ``fps`` (nearest frame). One scene per (subject, action, camera).

Dynamic H36M: every frame is cropped by a 300x600 window oscillating horizontally around the person's box
centre (period 4.8 s, magnitude 200 px); a frame is occluded when under 80% of the box or under 15 of the
16 H36M body joints lie in the window. Keypoints and boxes are in window pixels, the image size is the
window's and ``K`` has the principal point at the window's centre (what the method assumes); the exact
per-frame intrinsics of the crop are ``gt_K``. ``write_images`` writes the cropped frames when they exist.
"""
from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..body import JOINT_INDEX as J
from ..geometry import quat_to_matrix
from ..utils.errors import MissingFileError, UserError
from .builder import estimates_meta, make_track, project_points, root_orient_from_joints
from .estimates import load_estimates
from .record import SceneRecord
from .visibility import bbox_from_points, oscillating_window, window_occlusion

__all__ = ["load_h36m", "h36m_to_smpl_joints", "H36M32_TO_SMPL", "REAL_JOINTS", "DOWNLOAD"]

log = logging.getLogger(__name__)

DOWNLOAD = ("a Human3.6M folder with data_3d_h36m.npz and cameras.json (register at http://vision.imar.ro/human3.6m, "
            "then preprocess as VideoPose3D's data/prepare_data_h36m.py does)")

#: H36M 32-joint index -> SMPL joint index
H36M32_TO_SMPL = {0: J["pelvis"], 1: J["right_hip"], 2: J["right_knee"], 3: J["right_ankle"], 4: J["right_foot"],
                  6: J["left_hip"], 7: J["left_knee"], 8: J["left_ankle"], 9: J["left_foot"], 13: J["spine3"],
                  14: J["neck"], 15: J["head"], 17: J["left_shoulder"], 18: J["left_elbow"], 19: J["left_wrist"],
                  25: J["right_shoulder"], 26: J["right_elbow"], 27: J["right_wrist"]}
#: SMPL joints that are real H36M body joints (not interpolated, no toes): used for the window's joint count
REAL_JOINTS = tuple(J[n] for n in ("pelvis", "right_hip", "right_knee", "right_ankle", "left_hip", "left_knee",
                                   "left_ankle", "spine3", "neck", "head", "left_shoulder", "left_elbow",
                                   "left_wrist", "right_shoulder", "right_elbow", "right_wrist"))


def h36m_to_smpl_joints(p32: np.ndarray) -> np.ndarray:
    """``(T, 32, 3)`` H36M joints -> ``(T, 24, 3)`` in SMPL order (interpolating the joints H36M lacks)."""
    out = np.zeros(p32.shape[:-2] + (24, 3), dtype=np.float64)
    for h, s in H36M32_TO_SMPL.items():
        out[..., s, :] = p32[..., h, :]
    pel, sp3 = out[..., J["pelvis"], :], out[..., J["spine3"], :]
    out[..., J["spine1"], :] = pel + (sp3 - pel) / 3
    out[..., J["spine2"], :] = pel + 2 * (sp3 - pel) / 3
    for side in ("left", "right"):
        out[..., J[f"{side}_collar"], :] = 0.5 * (out[..., J["neck"], :] + out[..., J[f"{side}_shoulder"], :])
        w, e = out[..., J[f"{side}_wrist"], :], out[..., J[f"{side}_elbow"], :]
        out[..., J[f"{side}_hand"], :] = w + 0.3 * (w - e)
    return out


def _load_positions(root: Path) -> dict:
    path = root / "data_3d_h36m.npz"
    if not path.is_file():
        raise MissingFileError(root, "dataset.root", DOWNLOAD)
    return read_pickled_npz_member(path, "positions_3d")


def read_pickled_npz_member(path: Path, key: str) -> Any:
    """``np.load(path, allow_pickle=True)[key].item()`` read through the data-only unpickler.

    VideoPose3D stores a dict as a 0-d object array, i.e. a pickle inside the ``.npy`` member: numpy would
    unpickle it with the plain unpickler; here the header is read with numpy and the payload with
    :func:`glamr.utils.safe_pickle.loads_pickle`.
    """
    import zipfile

    from ..utils.safe_pickle import loads_pickle

    try:
        with zipfile.ZipFile(path) as zf:
            if f"{key}.npy" not in zf.namelist():
                raise UserError(f"{path}: missing key {key}")
            with zf.open(f"{key}.npy") as f:
                version = np.lib.format.read_magic(f)
                read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                               else np.lib.format.read_array_header_2_0)
                shape, _, dtype = read_header(f)
                payload = f.read()
    except (zipfile.BadZipFile, ValueError, OSError) as e:
        raise UserError(f"{path}: not a readable .npz ({e}); regenerate it with VideoPose3D's "
                        "prepare_data_h36m.py") from None
    if not dtype.hasobject:
        raise UserError(f"{path}: {key} is a plain {dtype} array, expected the pickled dict VideoPose3D writes")
    arr = loads_pickle(payload, f"{path}:{key}")
    obj = arr.item() if isinstance(arr, np.ndarray) and arr.size == 1 else arr
    if not isinstance(obj, dict):
        raise UserError(f"{path}: {key} holds a {type(obj).__name__}, expected {{subject: {{action: array}}}}")
    return obj


def _cameras(root: Path) -> dict:
    path = root / "cameras.json"
    if not path.is_file():
        raise MissingFileError(path, "dataset.root", DOWNLOAD)
    return json.loads(path.read_text())


def _camera_matrices(c: dict) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    w, x, y, z = c["orientation"]
    R_c2w = quat_to_matrix(torch.tensor([x, y, z, w], dtype=torch.float64)).numpy()
    centre = np.asarray(c["translation"], np.float64) / 1000.0
    T = np.eye(4)
    T[:3, :3] = R_c2w.T
    T[:3, 3] = -R_c2w.T @ centre
    f, cc = c["focal_length"], c["center"]
    K = np.array([[f[0], 0, cc[0]], [0, f[1], cc[1]], [0, 0, 1.0]])
    return T, K, (int(c["res_w"]), int(c["res_h"]))


def _resample(n: int, src: float, dst: float) -> np.ndarray:
    m = int(np.floor((n - 1) * dst / src)) + 1
    return np.clip(np.round(np.arange(m) * src / dst).astype(int), 0, n - 1)


def load_h36m(cfg: Any, body: Any, dynamic: bool = False) -> list[SceneRecord]:
    root = Path(cfg.root)
    positions = _load_positions(root)
    cameras = _cameras(root)
    scenes = []
    k = 0
    for subject in cfg.subjects:
        if subject not in positions:
            raise UserError(f"{root / 'data_3d_h36m.npz'}: no subject {subject} (set dataset.subjects)")
        for action in sorted(positions[subject]):
            if cfg.actions and action not in cfg.actions:
                continue
            p32 = np.asarray(positions[subject][action], np.float64)
            idx = _resample(p32.shape[0], float(cfg.source_fps), float(cfg.fps))
            if cfg.max_frames:
                idx = idx[: int(cfg.max_frames)]
            joints = h36m_to_smpl_joints(p32[idx])
            F = len(idx)
            smpl_path = root / "smpl" / subject / f"{action}.npz"
            gt = None
            if smpl_path.is_file():
                with np.load(smpl_path) as z:
                    gt = {"root_orient": z["poses"][idx, :3], "trans": z["trans"][idx],
                          "body_pose": z["poses"][idx, 3:72].reshape(F, 23, 3), "betas": z["betas"].reshape(-1)}
            for cam in cameras[subject]:
                if cfg.cameras and str(cam["id"]) not in [str(c) for c in cfg.cameras]:
                    continue
                name = f"{subject}_{action.replace(' ', '_')}_{cam['id']}"
                T, K, (w, h) = _camera_matrices(cam)
                T_w2c = np.tile(T, (F, 1, 1))
                rng = np.random.default_rng([int(cfg.seed), k])
                k += 1
                est = load_estimates(cfg, name, 1, F, K, body)[0] if cfg.estimates == "file" else None
                gt_root = gt["root_orient"] if gt is not None else root_orient_from_joints(joints)
                frames = np.arange(F)
                meta: dict[str, Any] = {"subject": subject, "action": action, "camera": str(cam["id"]),
                                        **estimates_meta(cfg, body, "Dynamic Human3.6M" if dynamic else "Human3.6M")}
                rec_K, size, gt_K, uv_win, occ = K, (w, h), None, None, None
                if dynamic:
                    win_cfg = cfg.window
                    _, uv = project_points(T_w2c, K, joints)
                    bbox = bbox_from_points(uv[:, list(REAL_JOINTS)], 0.1)
                    centres = 0.5 * (bbox[:, :2] + bbox[:, 2:])
                    win = oscillating_window(centres, float(cfg.fps), win_cfg.width, win_cfg.height, win_cfg.period,
                                             win_cfg.magnitude)
                    occ = window_occlusion(bbox, uv[:, list(REAL_JOINTS)], win, win_cfg.min_box_fraction,
                                           win_cfg.min_joints)
                    uv_win = uv - win[:, None, :2]
                    size = (int(win_cfg.width), int(win_cfg.height))
                    rec_K = np.array([[K[0, 0], 0, size[0] / 2], [0, K[1, 1], size[1] / 2], [0, 0, 1.0]])
                    gt_K = np.tile(K, (F, 1, 1))
                    gt_K[:, 0, 2] -= win[:, 0]
                    gt_K[:, 1, 2] -= win[:, 1]
                    meta["window"] = win.tolist()
                    if cfg.write_images:
                        meta["image_dir"] = _crop_images(cfg, root, subject, action, str(cam["id"]), idx, win, name)
                track = make_track(frames, joints, T_w2c, K, size, cfg, body, rng, float(cfg.fps),
                                   gt_smpl=None if gt is None else {**gt, "root_orient": gt_root},
                                   estimates=est, occluded=occ, uv_override=uv_win, pid="0")
                if gt is None:
                    track.gt_root_orient = gt_root.astype(np.float32)
                scenes.append(SceneRecord(name=name, fps=float(cfg.fps), image_size=np.array(size), K=rec_K,
                                          num_frames=F, persons=[track], gt_T_w2c=T_w2c, gt_K=gt_K,
                                          source="dynamic_h36m" if dynamic else "h36m", meta=meta).validate())
    if not scenes:
        raise UserError(f"{root}: no sequence matches dataset.subjects / actions / cameras")
    return scenes


def _crop_images(cfg, root, subject, action, cam, idx, win, name) -> str | None:
    src = root / "images" / subject / f"{action}.{cam}"
    if not src.is_dir():
        log.warning("%s not found: no cropped images for %s", src, name)
        return None
    from PIL import Image

    out = Path(cfg.cache_dir) / "dynamic_h36m_images" / name
    out.mkdir(parents=True, exist_ok=True)
    for t, (i, w) in enumerate(zip(idx, win)):
        f = src / f"{int(i) + 1:06d}.jpg"
        if f.is_file():
            with Image.open(f) as im:
                im.crop(tuple(int(round(v)) for v in w)).save(out / f"{t:06d}.jpg")
    return str(out)
