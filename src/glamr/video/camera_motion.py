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
#: a corrected floor normal is kept only if the pairs' summed pixel cost drops by at least this fraction
TILT_MIN_GAIN = 0.02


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
                 smooth_frames: float = 5.0, up: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The floor in camera coordinates from the fitted people: ``(up (3,), height (F,), seen (F,) bool)``.

    ``up . X = height`` on the floor; ``seen`` marks frames where some person's feet were visible (others
    take the nearest seen frame's height). ``up``: the floor's normal when known (default: the people's mean
    body up axis); the height is then the people's feet along it. Raises ``ValueError`` when nobody is visible.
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
    up = np.concatenate(ups).mean(0) if up is None else np.asarray(up, np.float64)
    up = up / np.linalg.norm(up)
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


def _psd(I: np.ndarray) -> np.ndarray:
    """The symmetric matrix ``I`` with its negative eigenvalues set to 0."""
    lam, V = np.linalg.eigh(0.5 * (I + I.T))
    return (V * np.clip(lam, 0.0, None)) @ V.T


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


def _tilted(up: np.ndarray, d: np.ndarray) -> np.ndarray:
    """``up`` tilted by the small angles ``d (2,)`` (radians) about two axes perpendicular to it."""
    e1 = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    n = up + d[0] * e1 + d[1] * np.cross(up, e1)
    return n / np.linalg.norm(n)


def _refine_in_image(R: np.ndarray, t: np.ndarray, p: np.ndarray, q: np.ndarray, K_inv: np.ndarray,
                     K: np.ndarray, up: np.ndarray, height: float, tilt_sigma: float = 0.0,
                     anchor_px: np.ndarray | None = None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """``(R, t)`` refined so that the floor pixels ``p (N, 2)`` lifted onto ``up . X = height`` and moved by it
    project onto their tracked pixels ``q (N, 2)`` in the next frame (robust least squares in pixels);
    ``(R, t, tilt (2,), information (2, 2), cost)``: the tilt's information from the pixels (its inverse
    covariance, the prior taken out; zeros when the normal is not fitted) and the fit's robust cost (soft-l1 of
    the pixel residuals, px^2; inf when the fit failed).

    The 3D fit of lifted points turns any error of the floor plane into motion: with the floor tilted by a few
    degrees, a camera that only turns sees its floor points lifted at scales that change as it turns, which the
    rigid fit reads as a step along the optical axis. In the image a rotation moves every pixel the same way at
    any depth, so a turning camera's flow is explained with no step whatever the plane. ``tilt_sigma > 0``
    (radians): the plane's normal is fitted too (:func:`_tilted`, a Gaussian prior of that width): a camera
    that moves sees the floor's orientation in the plane-induced flow (its homography), one that only turns does
    not and keeps ``up``. A tilted floor turns about the floor point seen at pixel ``anchor_px`` (the people's
    feet, which set its height; default: the image centre).
    """
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    free = tilt_sigma > 0
    f, c = np.diag(K)[:2], K[:2, 2]
    pivot = None  # the floor point the tilted floor turns about (only when the normal is fitted)
    if free:
        P, lam = _lift((c if anchor_px is None else np.asarray(anchor_px, np.float64))[None], K_inv, up, height)
        pivot = P[0] if lam[0] > 0 else None

    def residual(x: np.ndarray) -> np.ndarray:
        if free:
            n = _tilted(up, x[6:])
            A = _lift(p, K_inv, n, height if pivot is None else float(n @ pivot))[0]
        else:
            A = _lift(p, K_inv, up, height)[0]
        X = A @ Rotation.from_rotvec(x[:3]).as_matrix().T + x[3:6]
        z = np.maximum(X[:, 2], 1e-3)
        r = (X[:, :2] / z[:, None] * f + c - q).ravel()
        return np.r_[r, x[6:] / tilt_sigma] if free else r

    x0 = np.r_[Rotation.from_matrix(R).as_rotvec(), t, np.zeros(2 if free else 0)]
    sol = least_squares(residual, x0, loss="soft_l1", f_scale=1.0, max_nfev=50 if not free else 80, x_scale="jac")
    if not np.isfinite(sol.x).all():
        return R, t, np.zeros(2), np.zeros((2, 2)), float("inf")
    info = np.zeros((2, 2))
    if free:  # the tilt's marginal information (Gauss-Newton), less the prior's
        H = sol.jac.T @ sol.jac
        try:
            info = np.linalg.inv(np.linalg.inv(H)[6:, 6:]) - np.eye(2) / tilt_sigma ** 2
        except np.linalg.LinAlgError:
            info = np.zeros((2, 2))
    return (Rotation.from_rotvec(sol.x[:3]).as_matrix(), sol.x[3:6], (sol.x[6:] if free else np.zeros(2)), info,
            float(sol.cost))


def _tilt_candidates(tilts: list[tuple[np.ndarray, np.ndarray]], sigma: float) -> list[np.ndarray]:
    """The floor's tilt (2,) from the moving pairs' own fits: their information-weighted mean within one prior
    of width ``sigma`` for the clip (a sideways step sees the roll, hardly the pitch, which it confuses with a
    turn), and their per-component median (robust to a few pairs that saw a wrong tilt)."""
    infos = [_psd(I) for _, I in tilts]
    weighted = np.linalg.solve(sum(infos) + np.eye(2) / sigma ** 2, sum(I @ d for (d, _), I in zip(tilts, infos)))
    return [weighted, np.median(np.stack([d for d, _ in tilts]), axis=0)]


def _correct_tilt(up: np.ndarray, height: np.ndarray, tilts: list[tuple[np.ndarray, np.ndarray]],
                  pairs: dict[int, tuple[np.ndarray, np.ndarray]], cost: dict[int, float], rel: np.ndarray,
                  scene: SceneRecord, body: BodyModel, K_inv: np.ndarray, K: np.ndarray, c: dict[str, Any]
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The floor's normal and heights after the tilt correction, and ``rel`` refitted on it in place.

    Each candidate tilt (:func:`_tilt_candidates`) no larger than ``tilt_max`` refits every measured pair on
    its floor; the one whose pairs' summed robust pixel cost is lowest wins if it explains the pixels at least
    ``TILT_MIN_GAIN`` better than the people's floor did, otherwise nothing changes (a camera that only
    turns cannot see the floor's tilt, so no candidate gains there)."""
    base = sum(cost.values())
    best = None
    for tilt in _tilt_candidates(tilts, float(c["tilt_sigma"])):
        if not np.isfinite(tilt).all() or np.linalg.norm(tilt) > float(c["tilt_max"]):
            continue
        n = _tilted(up, tilt)
        _, h, _ = ground_plane(scene, body, float(c["foot_height"]), float(c["plane_smooth_frames"]), up=n)
        fits = {k: _refine_in_image(rel[k, :3, :3].astype(np.float64), rel[k, :3, 3].astype(np.float64), q0, q1,
                                    K_inv, K, n, h[k]) for k, (q0, q1) in pairs.items()}
        total = sum(f[4] for f in fits.values())
        if total <= (1.0 - TILT_MIN_GAIN) * base and (best is None or total < best[0]):
            best = (total, n, h, fits)
    if best is None:
        return up, height
    _, n, h, fits = best
    log.info("camera motion: the floor's normal corrected by %.1f deg (the pairs' pixel cost %.3g -> %.3g)",
             np.degrees(np.arccos(np.clip(float(n @ up), -1.0, 1.0))), base, best[0])
    for k, f in fits.items():
        rel[k, :3, :3], rel[k, :3, 3] = f[0], f[1]
    return n, h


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
    pairs: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # measured pairs' floor pixels, for the second pass
    cost: dict[int, float] = {}  # each measured pair's robust pixel cost on the people's floor
    tilts: list[tuple[np.ndarray, np.ndarray]] = []  # (tilt (2,), information (2, 2)) of the moving pairs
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
                            q0 = p0[ok, 0].astype(np.float64)[good][inl]
                            q1 = p1[ok, 0].astype(np.float64)[good][inl]
                            R, tr, _, _, cost[k] = _refine_in_image(R, tr, q0, q1, K_inv, K, up, height[k])
                            rel[k, :3, :3], rel[k, :3, 3], weight[k] = R, tr, 1.0
                            pairs[k] = (q0, q1)
                            if float(c["tilt_sigma"]) > 0 and np.linalg.norm(tr) >= float(c["tilt_min_step"]):
                                b = boxes[k]
                                feet = np.c_[(b[:, 0] + b[:, 2]) / 2, b[:, 3]].mean(0) if len(b) else None
                                tilts.append(_refine_in_image(R, tr, q0, q1, K_inv, K, up, height[k],
                                                              float(c["tilt_sigma"]), feet)[2:4])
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
    if len(tilts) >= int(c["tilt_min_pairs"]):
        up, height = _correct_tilt(up, height, tilts, pairs, cost, rel, scene, body, K_inv, K, c)
    return CameraMotion(rel=rel, weight=weight, inliers=inliers, up=up.astype(np.float32),
                        height=height.astype(np.float32))

