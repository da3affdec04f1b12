"""The simulated stage-2 estimator: camera-frame estimates and 2D keypoints from ground truth plus noise.

On the frames where a person is visible it produces, from the GT camera-frame SMPL root (see
:mod:`glamr.scenes.camera`), body pose and shape:

- depth (scale): the camera-frame pelvis is scaled along its viewing ray by ``exp(d_t + e_t)`` where ``d_t``
  is a slow Ornstein-Uhlenbeck drift (std ``depth_drift_std``, correlation time ``depth_drift_time`` s) and
  ``e_t`` per-frame noise (std ``depth_noise_std``) — the monocular depth ambiguity: the projection barely
  changes, the distance does; plus per-frame ``lateral_noise_std`` (m) in camera x and y;
- root orientation ``R~ = exp(n) R~_gt`` with ``n ~ N(0, root_noise_deg^2)`` per axis; body pose likewise
  per joint with ``pose_noise_deg``; betas + ``N(0, betas_noise_std^2)`` once per track;
- the leg swing lost in depth (``leg_swing_depth_damp``, :func:`damp_depth_swing`): the hip, knee and ankle
  rotations' swing about their 1-second running mean scaled by ``1 - leg_swing_depth_damp * cos^2(a)``, ``a``
  the angle between the body's facing direction and the optical axis in the ground plane (a person walking
  towards or away from the camera swings the legs in depth, which a monocular fit hardly recovers);
- ``est_trans`` such that the estimated pelvis is ``est_trans + rest_pelvis(est_betas)``;
- 2D keypoints: projected GT joints + ``N(0, kp_noise_px^2)``, confidences uniform in ``[kp_conf_min, 1]``,
  each joint dropped (confidence 0) with ``kp_drop_prob``, joints off the image or behind the camera 0.

Invisible frames get zeros everywhere (estimates are valid where ``vis``). Presets: ``conf/estimator``
(``clean``: no noise, ``realistic``, ``hard``). All randomness comes from the ``rng`` passed in.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import torch
from scipy.signal import lfilter

from ..geometry import project

__all__ = ["simulate_estimates", "ou_noise", "perturb_rotations", "damp_depth_swing", "LEG_JOINTS"]

#: the joints whose swing :func:`damp_depth_swing` scales (body-pose index = SMPL joint index - 1)
LEG_JOINTS = ("left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle")


def _get(cfg: Any, key: str) -> float:
    return float(cfg[key] if isinstance(cfg, dict) else getattr(cfg, key))


def damp_depth_swing(body_pose: np.ndarray, cam_root_orient: np.ndarray, amount: float,
                     window: int, undo: bool = False, valid: np.ndarray | None = None) -> np.ndarray:
    """``body_pose (T, 23, 3)`` with the leg swing a monocular fit loses in depth.

    Per frame the hip, knee and ankle axis-angles' deviation from their centred running mean over ``window``
    frames is scaled by ``1 - amount * cos^2(a)``, ``a`` the angle between the body's facing direction (its
    local +z, through ``cam_root_orient (T, 3)``, the camera-frame root orientation) and the optical axis, both
    in the camera's x-z plane: facing the camera or away from it ``1 - amount``, side-on 1. ``undo``: divided
    instead (an estimate whose swing was lost so is given it back). ``valid (T,)``: the frames that hold a pose
    (the running mean is over those; the other frames are returned as they are).
    """
    from scipy.ndimage import uniform_filter1d
    from scipy.spatial.transform import Rotation

    from ..body.joints import JOINT_INDEX

    if amount <= 0 or len(body_pose) == 0:
        return body_pose
    face = Rotation.from_rotvec(np.asarray(cam_root_orient, np.float64)).as_matrix()[:, :, 2]  # (T, 3)
    cos2 = face[:, 2] ** 2 / np.maximum(face[:, 0] ** 2 + face[:, 2] ** 2, 1e-12)
    scale = 1.0 - float(amount) * cos2
    if undo:
        scale = 1.0 / np.maximum(scale, 1e-3)
    idx = [JOINT_INDEX[j] - 1 for j in LEG_JOINTS]
    legs = np.asarray(body_pose, np.float64)[:, idx]
    m = np.ones(len(legs)) if valid is None else np.asarray(valid, np.float64)
    size = max(1, int(window))
    num = uniform_filter1d(legs * m[:, None, None], size=size, axis=0, mode="nearest")
    mean = num / np.maximum(uniform_filter1d(m, size=size, mode="nearest"), 1e-9)[:, None, None]
    out = np.array(body_pose, dtype=np.float64)
    new = mean + scale[:, None, None] * (legs - mean)
    out[:, idx] = np.where(m[:, None, None] > 0, new, legs)
    return out


def ou_noise(T: int, std: float, tau_frames: float, rng: np.random.Generator) -> np.ndarray:
    """Stationary Ornstein-Uhlenbeck sequence ``(T,)`` with standard deviation ``std``."""
    if std <= 0 or T == 0:
        return np.zeros(T)
    a = float(np.exp(-1.0 / max(tau_frames, 1e-6)))
    e = rng.normal(size=T) * std * np.sqrt(1 - a * a)
    e[0] = rng.normal() * std
    return lfilter([1.0], [1.0, -a], e)


def perturb_rotations(aa: np.ndarray, std_deg: float, rng: np.random.Generator) -> np.ndarray:
    """Left-multiply rotations ``(..., 3)`` aa by random rotations with per-axis std ``std_deg``."""
    if std_deg <= 0:
        return aa.copy()
    from scipy.spatial.transform import Rotation  # C implementation: much faster than torch here

    n = rng.normal(size=aa.shape) * np.deg2rad(std_deg)
    flat = (Rotation.from_rotvec(n.reshape(-1, 3)) * Rotation.from_rotvec(aa.reshape(-1, 3).astype(np.float64)))
    return flat.as_rotvec().reshape(aa.shape)


def simulate_estimates(
    cam_root_orient: np.ndarray,
    cam_trans: np.ndarray,
    body_pose: np.ndarray,
    betas: np.ndarray,
    cam_joints: np.ndarray,
    vis: np.ndarray,
    K: np.ndarray,
    image_size: tuple[int, int],
    fps: float,
    noise: Any,
    rng: np.random.Generator,
    body: torch.nn.Module,
) -> dict[str, np.ndarray]:
    """Simulated estimates of one track.

    Args:
        cam_root_orient: ``(T, 3)`` GT camera-frame root orientation R~ (aa).
        cam_trans: ``(T, 3)`` GT camera-frame SMPL translation T~.
        body_pose: ``(T, 23, 3)`` GT body pose (aa); betas ``(K,)`` GT shape.
        cam_joints: ``(T, 24, 3)`` GT joints in the camera frame.
        vis: ``(T,)`` bool visibility.
        K: ``(3, 3)`` intrinsics; image_size (w, h).
        noise: an :class:`glamr.config.dataset.EstimatorConfig` (or mapping with its keys).
    Returns:
        dict with ``est_body_pose (T, 23, 3)``, ``est_root_orient (T, 3)``, ``est_trans (T, 3)``,
        ``est_betas (K,)``, ``kp2d (T, 24, 3)`` — float32, zeros on invisible frames.
    """
    T = cam_trans.shape[0]
    vis = np.asarray(vis, dtype=bool)
    est_betas = betas + rng.normal(size=betas.shape) * _get(noise, "betas_noise_std")
    with torch.no_grad():
        j0_gt = body.rest_joints(torch.as_tensor(betas, dtype=torch.float32))[0].double().numpy()
        j0_est = body.rest_joints(torch.as_tensor(est_betas, dtype=torch.float32))[0].double().numpy()
    pelvis = cam_trans.astype(np.float64) + j0_gt
    log_s = ou_noise(T, _get(noise, "depth_drift_std"), _get(noise, "depth_drift_time") * fps, rng)
    log_s = log_s + rng.normal(size=T) * _get(noise, "depth_noise_std")
    pelvis_est = pelvis * np.exp(log_s)[:, None]
    pelvis_est[:, :2] += rng.normal(size=(T, 2)) * _get(noise, "lateral_noise_std")
    est_trans = pelvis_est - j0_est
    est_root = perturb_rotations(cam_root_orient.astype(np.float64), _get(noise, "root_noise_deg"), rng)
    pose = damp_depth_swing(body_pose, cam_root_orient, _get(noise, "leg_swing_depth_damp"), round(fps))
    est_pose = perturb_rotations(np.asarray(pose, np.float64), _get(noise, "pose_noise_deg"), rng)

    uv = project(torch.as_tensor(cam_joints, dtype=torch.float64), torch.as_tensor(K, dtype=torch.float64)).numpy()
    uv = uv + rng.normal(size=uv.shape) * _get(noise, "kp_noise_px")
    cmin = _get(noise, "kp_conf_min")
    conf = rng.uniform(cmin, 1.0, size=uv.shape[:2]) if cmin < 1.0 else np.ones(uv.shape[:2])
    conf[rng.random(size=conf.shape) < _get(noise, "kp_drop_prob")] = 0.0
    w, h = image_size
    on_image = (cam_joints[..., 2] > 0.1) & (uv[..., 0] >= 0) & (uv[..., 0] < w) & (uv[..., 1] >= 0) & (uv[..., 1] < h)
    conf = np.where(on_image, conf, 0.0)
    kp2d = np.concatenate([uv, conf[..., None]], axis=-1)

    m = vis[:, None]
    return {
        "est_body_pose": np.where(m[..., None], est_pose, 0.0).astype(np.float32),
        "est_root_orient": np.where(m, est_root, 0.0).astype(np.float32),
        "est_trans": np.where(m, est_trans, 0.0).astype(np.float32),
        "est_betas": est_betas.astype(np.float32),
        "kp2d": np.where(m[..., None], kp2d, 0.0).astype(np.float32),
    }
