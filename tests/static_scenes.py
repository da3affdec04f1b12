"""A synthetic static-camera scene with two people (one standing, one walking) and its measured camera motion:
shared by tests/test_optim_static.py and benchmarks/static_camera.py."""
from __future__ import annotations

import math

import numpy as np
import torch

from glamr.geometry import aa_to_matrix, invert
from glamr.scenes.record import SceneRecord
from glamr.scenes.synthetic import generate_scene
from test_scenes_synthetic import walk_motion


def static_two_people(dataset_cfg, body, num_frames: int = 150, seed: int = 0) -> SceneRecord:
    """A static camera (``dataset.camera.modes=[static]``) filming person 0 standing still and person 1 walking."""
    stand = walk_motion(num_frames, seed + 1, speed=0.0)
    stand.body_pose[:, [0, 1, 3, 4], 0] = 0.0  # legs still: standing, not walking on the spot
    motions = [stand, walk_motion(num_frames, seed + 2, speed=1.0)]
    return generate_scene(motions, "static2", dataset_cfg, body, np.random.default_rng(seed), num_frames=num_frames)


def measured_steps(T_w2c: np.ndarray, noise_deg: float = 0.0, bias_deg: float = 0.0, noise_m: float = 0.0,
                   seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The true steps ``T_{c_{t+1} <- c_t}`` of cameras ``T_w2c (F, 4, 4)`` with Gaussian rotation noise
    (``noise_deg`` per axis), a constant rotation bias about the camera's vertical axis (``bias_deg`` per
    step: a slow pan that a step-only term lets accumulate) and translation noise (``noise_m``);
    ``(cam_rel (F-1, 4, 4), cam_rel_w (F-1,))``."""
    T = torch.as_tensor(T_w2c, dtype=torch.float64)
    rel = T[1:] @ invert(T[:-1])
    g = torch.Generator().manual_seed(seed)
    aa = torch.randn(rel.shape[0], 3, generator=g, dtype=torch.float64) * math.radians(noise_deg)
    aa[:, 1] += math.radians(bias_deg)
    rel[:, :3, :3] = aa_to_matrix(aa) @ rel[:, :3, :3]
    rel[:, :3, 3] += torch.randn(rel.shape[0], 3, generator=g, dtype=torch.float64) * noise_m
    return rel.numpy().astype(np.float32), np.ones(rel.shape[0], np.float32)


def camera_drift(T_w2c: np.ndarray, gt_T_w2c: np.ndarray) -> tuple[float, float]:
    """Largest error (degrees, metres) over the frames of the recovered cameras' motion from the first frame
    against the true one: rotation ``R_t R_0^T`` and camera-centre displacement ``c_t - c_0`` (each camera's
    own world; the two worlds are compared through the first frame's camera)."""
    out = []
    for T in (np.asarray(T_w2c, np.float64), np.asarray(gt_T_w2c, np.float64)):
        R = T[:, :3, :3]
        c = -np.einsum("fji,fj->fi", R, T[:, :3, 3])  # camera centre in the world
        rel_R = np.einsum("fij,kj->fik", R, R[0])  # R_t R_0^T
        disp_c0 = np.einsum("ij,fj->fi", R[0], c - c[0])  # displacement in camera 0 coordinates
        out.append((rel_R, disp_c0))
    (Ra, da), (Rb, db) = out
    d = np.einsum("fij,fkj->fik", Ra, Rb)
    cos = np.clip((np.trace(d, axis1=1, axis2=2) - 1) / 2, -1, 1)
    return float(np.degrees(np.arccos(cos)).max()), float(np.linalg.norm(da - db, axis=-1).max())


def path_length(trans: np.ndarray) -> float:
    """Length (m) of a world path ``(F, 3)`` on the ground (xy), over its finite frames."""
    xy = np.asarray(trans)[:, :2]
    xy = xy[np.isfinite(xy).all(-1)]
    return float(np.linalg.norm(np.diff(xy, axis=0), axis=-1).sum())
