"""Camera motion from the static ground: frame-to-frame visual odometry, metric through the people's feet.

With one person in view, GLAMR cannot tell the camera's motion from the person's: every data term is
unchanged when both move together, so the world trajectory is the trajectory predictor's alone. Real footage
has one more cue the method does not use: the static background. This module measures the camera's motion
from the ground around the people and hands it to the optimization (``L_vo``, :mod:`glamr.optim.losses`).

1. **Ground plane** in camera coordinates (:func:`ground_plane`): its normal is the people's mean body up
   axis (a standing or walking person is upright on average), its height per frame the lowest foot joint of
   the fitted people (``foot_height`` above the floor), smoothed over time. The people's depth -- known from
   their size -- is what makes the result metric.
2. **Ground points** (:func:`estimate_camera_motion`): corners (Shi-Tomasi) below the horizon, nearer than
   ``max_depth`` and outside every person's box, tracked to the next frame by pyramidal Lucas-Kanade with a
   forward-backward check, and lifted onto the plane of each frame.
3. **Rigid motion** ``X_{t+1} = R X_t + t`` of the lifted points by RANSAC over 3-point rigid fits and a
   least-squares refit on the inliers. A frame pair with fewer than ``min_inliers`` inliers gets weight 0
   (no measurement) -- plain walls, a textureless floor, a crowd.

The ground plane's tilt is the weak point: at a person 7 m away one degree of camera pitch moves the floor
by 12 cm, which scales the metric translation. Rotation and direction of travel are robust to it.
"""
from __future__ import annotations

import logging
from dataclasses import asdict, dataclass
from typing import Any, Iterable, Mapping

import numpy as np

from ..body import JOINT_INDEX as J
from ..body import BodyModel
from ..scenes.record import SceneRecord
from .config import CameraMotionConfig

log = logging.getLogger(__name__)

__all__ = ["CameraMotion", "ground_plane", "estimate_camera_motion", "DEFAULT_CAMERA_MOTION_CFG"]

#: the defaults of ``camera_motion.*`` in conf/video.yaml
DEFAULT_CAMERA_MOTION_CFG: dict[str, Any] = asdict(CameraMotionConfig())

_FEET = (J["left_foot"], J["right_foot"], J["left_ankle"], J["right_ankle"])
#: how far each of ``_FEET`` sits above the floor when the foot is flat (m), toes first
_FOOT_LIFT = np.array([0.0, 0.0, 0.05, 0.05])


@dataclass
class CameraMotion:
    """``rel (F-1, 4, 4)``: ``T_{c_{t+1} <- c_t}``; ``weight (F-1,)`` 1 where measured, 0 where not;
    ``inliers (F-1,)``: ground points that agree; ``up (3,)`` and ``height (F,)``: the ground plane
    ``up . X = height`` (camera coordinates) it was measured on."""

    rel: np.ndarray
    weight: np.ndarray
    inliers: np.ndarray
    up: np.ndarray
    height: np.ndarray

    @property
    def path_length(self) -> float:
        """Length (m) of the measured camera path (unmeasured steps count 0)."""
        return float((np.linalg.norm(self.rel[:, :3, 3], axis=-1) * (self.weight > 0)).sum())


def _cfg(cfg: Mapping[str, Any] | None) -> dict[str, Any]:
    c = dict(DEFAULT_CAMERA_MOTION_CFG)
    c.update(dict(cfg or {}))
    return c


def ground_plane(scene: SceneRecord, body: BodyModel, foot_height: float = 0.03,
                 smooth_frames: float = 5.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The floor in camera coordinates from the fitted people: ``(up (3,), height (F,), seen (F,) bool)``.

    ``up . X = height`` on the floor; ``seen`` marks frames where some person's feet were visible (others
    take the nearest seen frame's height). Raises ``ValueError`` when nobody is visible.
    """
    import roma
    import torch
    from scipy.ndimage import gaussian_filter1d, median_filter

    F = int(scene.num_frames)
    ups, per_frame = [], [[] for _ in range(F)]
    for p in scene.persons:
        vis = np.asarray(p.vis, bool)
        if not vis.any():
            continue
        frames = np.asarray(p.frames)[vis]
        ro = torch.as_tensor(np.asarray(p.est_root_orient)[vis], dtype=torch.float32)
        betas = torch.as_tensor(np.asarray(p.est_betas), dtype=torch.float32) if np.size(p.est_betas) else None
        with torch.no_grad():
            out = body(torch.as_tensor(np.asarray(p.est_body_pose)[vis], dtype=torch.float32), global_orient=ro,
                       betas=None if betas is None else betas[None].expand(len(frames), -1),
                       transl=torch.as_tensor(np.asarray(p.est_trans)[vis], dtype=torch.float32))
        ups.append(roma.rotvec_to_rotmat(ro).numpy()[:, :, 1])
        per_frame_feet = out.joints.numpy()[:, list(_FEET)].astype(np.float64)
        for f, feet in zip(frames, per_frame_feet):
            per_frame[int(f)].append(feet)
    if not ups:
        raise ValueError("no visible person to find the ground from")
    up = np.concatenate(ups).mean(0)
    up /= np.linalg.norm(up)
    h = np.full(F, np.nan)
    for f, feet_list in enumerate(per_frame):
        if feet_list:
            # the lowest foot joint of each person, less its height above a flat floor; people's floors averaged
            h[f] = np.mean([((feet @ up) - _FOOT_LIFT).min() - foot_height for feet in feet_list])
    seen = np.isfinite(h)
    idx = np.arange(F)
    h = np.interp(idx, idx[seen], h[seen])
    if smooth_frames > 0 and F > 2:
        h = gaussian_filter1d(median_filter(h, size=max(3, int(3 * smooth_frames) | 1), mode="nearest"),
                              smooth_frames, mode="nearest")
    return up, h, seen


def _lift(pts: np.ndarray, K_inv: np.ndarray, up: np.ndarray, height: float) -> tuple[np.ndarray, np.ndarray]:
    """Pixels ``(N, 2)`` -> points on the plane ``up . X = height`` ``(N, 3)`` and their ray parameter."""
    r = np.c_[pts, np.ones(len(pts))] @ K_inv.T
    denom = r @ up
    lam = np.where(np.abs(denom) > 1e-9, height / np.where(np.abs(denom) > 1e-9, denom, 1.0), -1.0)
    return lam[:, None] * r, lam


def _pixel_rays(shape: tuple[int, int], K_inv: np.ndarray) -> np.ndarray:
    """Viewing rays ``(H * W, 3)`` (z = 1) of every pixel, row-major."""
    H, W = shape
    v, u = np.mgrid[0:H, 0:W]
    return np.stack([u, v, np.ones_like(u)], -1).reshape(-1, 3).astype(np.float64) @ K_inv.T


def _ground_mask(shape: tuple[int, int], rays: np.ndarray, up: np.ndarray, height: float, max_depth: float,
                 boxes: np.ndarray, margin: float) -> np.ndarray:
    H, W = shape
    r = rays
    denom = r @ up
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = np.where(np.abs(denom) > 1e-9, height / denom, -1.0) * r[:, 2]
    mask = ((depth > 0) & (depth < max_depth)).reshape(H, W).astype(np.uint8) * 255
    for x0, y0, x1, y1 in boxes:
        if not np.isfinite([x0, y0, x1, y1]).all():
            continue
        mw, mh = margin * (x1 - x0), 0.3 * margin * (y1 - y0)
        mask[max(int(y0 - mh), 0):max(int(y1 + mh), 0), max(int(x0 - mw), 0):max(int(x1 + mw), 0)] = 0
    return mask


def _boxes_per_frame(scene: SceneRecord) -> list[np.ndarray]:
    F = int(scene.num_frames)
    out: list[list[np.ndarray]] = [[] for _ in range(F)]
    for p in scene.persons:
        for f, b in zip(np.asarray(p.frames), np.asarray(p.bbox, np.float64)):
            out[int(f)].append(b)
    return [np.array(b).reshape(-1, 4) for b in out]


def _gray(frame: np.ndarray) -> np.ndarray:
    import cv2

    return frame if frame.ndim == 2 else cv2.cvtColor(np.ascontiguousarray(frame), cv2.COLOR_RGB2GRAY)


def _rigid_ransac(A: np.ndarray, B: np.ndarray, rng: np.random.Generator, iters: int, tol: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rigid ``(R, t)`` with ``B ~ R A + t`` (points ``(N, 3)``) by RANSAC over 3-point samples, every
    hypothesis fitted at once (:func:`glamr.geometry.similarity_transform`), refitted on the inliers."""
    import torch

    from ..geometry import similarity_transform

    idx = np.stack([rng.choice(len(A), 3, replace=False) for _ in range(iters)])  # (iters, 3)
    At, Bt = torch.as_tensor(A), torch.as_tensor(B)
    R, t, _ = similarity_transform(At[idx], Bt[idx], scale=False)  # (iters, 3, 3), (iters, 3)
    err = (torch.einsum("hij,nj->hni", R, At) + t[:, None] - Bt).norm(dim=-1) / At[:, 2].clamp(min=1.0)
    counts = (err < tol).sum(-1)
    best = (err[int(counts.argmax())] < tol).numpy()
    if best.sum() < 3:
        return np.eye(3), np.zeros(3), best
    R1, t1, _ = similarity_transform(At[best], Bt[best], scale=False)
    return R1.numpy(), t1.numpy(), best


def _refine_in_image(R: np.ndarray, t: np.ndarray, A: np.ndarray, q: np.ndarray, K: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """``(R, t)`` refined so that the lifted points ``A (N, 3)`` moved by it project onto their tracked pixels
    ``q (N, 2)`` in the next frame (robust least squares in pixels).

    The 3D fit of lifted points turns any error of the floor plane into motion: with the floor tilted by a few
    degrees, a camera that only turns sees its floor points lifted at scales that change as it turns, which the
    rigid fit reads as a step along the optical axis. In the image a rotation moves every pixel the same way at
    any depth, so a turning camera's flow is explained with no step whatever the plane.
    """
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    def residual(x: np.ndarray) -> np.ndarray:
        X = A @ Rotation.from_rotvec(x[:3]).as_matrix().T + x[3:]
        z = np.maximum(X[:, 2], 1e-3)
        u = X[:, :2] / z[:, None] * np.diag(K)[:2] + K[:2, 2]
        return (u - q).ravel()

    x0 = np.r_[Rotation.from_matrix(R).as_rotvec(), t]
    sol = least_squares(residual, x0, loss="soft_l1", f_scale=1.0, max_nfev=50, x_scale="jac")
    if not np.isfinite(sol.x).all():
        return R, t
    return Rotation.from_rotvec(sol.x[:3]).as_matrix(), sol.x[3:]


def estimate_camera_motion(frames: Iterable[np.ndarray], scene: SceneRecord, body: BodyModel,
                           cfg: Mapping[str, Any] | None = None, progress: bool = False) -> CameraMotion:
    """Frame-to-frame camera motion of ``scene``'s video from the ground (see the module docstring).

    ``frames``: the video's frames in order (RGB ``(H, W, 3)`` or gray), as many as ``scene.num_frames``.
    """
    import cv2

    c = _cfg(cfg)
    F = int(scene.num_frames)
    K = np.asarray(scene.K, np.float64)
    K_inv = np.linalg.inv(K)
    up, height, _ = ground_plane(scene, body, float(c["foot_height"]), float(c["plane_smooth_frames"]))
    boxes = _boxes_per_frame(scene)
    rng = np.random.default_rng(int(c["seed"]))
    rel = np.tile(np.eye(4, dtype=np.float32), (max(F - 1, 0), 1, 1))
    weight = np.zeros(max(F - 1, 0), np.float32)
    inliers = np.zeros(max(F - 1, 0), np.int64)
    lk = dict(winSize=(21, 21), maxLevel=3, criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01))
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=max(F - 1, 0), desc="camera motion", leave=False, dynamic_ncols=True)
    prev = None
    mask = rays = None
    t = -1
    try:
        for t, frame in enumerate(frames):
            if t >= F:
                break
            cur = _gray(frame)
            if prev is not None:
                k = t - 1
                p0 = cv2.goodFeaturesToTrack(prev, int(c["max_features"]), float(c["quality"]),
                                             int(c["min_distance"]), mask=mask)
                if p0 is not None and len(p0) >= max(3, int(c["min_inliers"])):
                    p1, st, _ = cv2.calcOpticalFlowPyrLK(prev, cur, p0, None, **lk)
                    pb, st2, _ = cv2.calcOpticalFlowPyrLK(cur, prev, p1, None, **lk)
                    ok = (st[:, 0] == 1) & (st2[:, 0] == 1) & \
                        (np.linalg.norm((pb - p0)[:, 0], axis=1) < float(c["fb_max_px"]))
                    A, la = _lift(p0[ok, 0].astype(np.float64), K_inv, up, height[k])
                    B, lb = _lift(p1[ok, 0].astype(np.float64), K_inv, up, height[k + 1])
                    good = (la > 0) & (lb > 0) & (A[:, 2] < float(c["max_depth"]))
                    A, B = A[good], B[good]
                    if len(A) >= max(3, int(c["min_inliers"])):
                        R, tr, inl = _rigid_ransac(A, B, rng, int(c["ransac_iters"]), float(c["ransac_tol"]))
                        inliers[k] = int(inl.sum())
                        if inl.sum() >= int(c["min_inliers"]):
                            q1 = p1[ok, 0].astype(np.float64)[good][inl]
                            R, tr = _refine_in_image(R, tr, A[inl], q1, K)
                            rel[k, :3, :3], rel[k, :3, 3], weight[k] = R, tr, 1.0
                if bar is not None:
                    bar.update(1)
            prev = cur
            if t < F - 1:
                if rays is None:
                    rays = _pixel_rays(cur.shape, K_inv)
                mask = _ground_mask(cur.shape, rays, up, height[t], float(c["max_depth"]), boxes[t],
                                    float(c["box_margin"]))
    finally:
        if bar is not None:
            bar.close()
    if t + 1 < F:
        log.warning("camera motion: the video gave %d frames, the scene has %d; the rest are unmeasured", t + 1, F)
    return CameraMotion(rel=rel, weight=weight, inliers=inliers, up=up.astype(np.float32),
                        height=height.astype(np.float32))

