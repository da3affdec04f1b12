"""Focal length of a video without calibration, from the people's 2D/3D consistency under perspective.

A person's 3D shape (MediaPipe's metric world landmarks: hip-centred, in the axes of the crop it looked at)
and its 2D keypoints agree exactly through the true intrinsics only: with a focal ``f`` the shape is turned
onto the viewing ray through the hips (``R_ray(f)``, as stage 2 does), placed by the translation that best
reprojects it (linear in the translation, as :func:`glamr.video.pose_fit.solve_translation`), and leaves a
reprojection residual. A longer focal flattens the perspective (near parts no larger than far ones) and turns
off-centre people less; a shorter one exaggerates both. :func:`estimate_focal` scans the field of view on a
log-focal grid, sums a robust (Huber) residual over every visible person-frame and refines the minimum with a
parabola.

The cue is the body's depth extent relative to its distance (~0.3 m at 5 m: ~6% size difference between near
and far limbs): strong for people near the camera, weak beyond ~8 m, and only as good as the landmarks' 3D
depths. ``benchmarks/focal_estimate.py`` measures the error on projected skeletons of known focal; the
estimate is reported (``summary.json``: ``focal_estimate``) and used only with ``focal_estimate=people``.

Principal point at the image centre, square pixels, no distortion (as :func:`glamr.geometry.camera
.intrinsics_from_image_size`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

__all__ = ["FocalEstimate", "ray_rotations", "reprojection_cost", "estimate_focal", "estimate_focal_from_tracks",
           "focal_for_video", "synthetic_views",
           "LANDMARKS_USED"]

#: MediaPipe landmarks used (nose, shoulders .. wrists, hips .. foot tips): hands and face detail left out
LANDMARKS_USED = (0, 11, 12, 13, 14, 15, 16, 23, 24, 25, 26, 27, 28, 29, 30, 31, 32)
_HIPS = (23, 24)


@dataclass
class FocalEstimate:
    """``focal`` (pixels) and ``fov_deg`` (along the longer image side) of the minimum; ``curve``: the cost
    (mean Huber residual, pixels) over the scanned fields of view; ``samples``: person-frames used;
    ``relative_width``: the fov span (deg) where the cost stays within 5% of its minimum above it (a flat
    curve: a weak estimate); ``at_bound``: the minimum lies at the end of the scanned range."""

    focal: float
    fov_deg: float
    samples: int
    relative_width: float
    at_bound: bool
    curve: dict[str, list[float]] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {"focal_px": round(self.focal, 1), "fov_deg": round(self.fov_deg, 2), "samples": self.samples,
                "fov_span_within_5pct_deg": round(self.relative_width, 1), "at_bound": self.at_bound}


def ray_rotations(uv: np.ndarray, f: float, c: np.ndarray) -> np.ndarray:
    """Rotations ``(..., 3, 3)`` taking the optical axis onto the ray of pixels ``uv (..., 2)`` (focal ``f``,
    principal point ``c``): the smallest rotation, as :func:`glamr.video.pose_fit.ray_rotation`."""
    d = np.concatenate([(uv - c) / f, np.ones(uv.shape[:-1] + (1,))], -1)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    v = np.cross(np.array([0.0, 0.0, 1.0]), d)
    cz = d[..., 2]
    vx = np.zeros(d.shape[:-1] + (3, 3))
    vx[..., 0, 1], vx[..., 0, 2] = -v[..., 2], v[..., 1]
    vx[..., 1, 0], vx[..., 1, 2] = v[..., 2], -v[..., 0]
    vx[..., 2, 0], vx[..., 2, 1] = -v[..., 1], v[..., 0]
    return np.eye(3) + vx + vx @ vx / np.maximum(1.0 + cz, 1e-6)[..., None, None]


def _huber(e: np.ndarray, delta: float) -> np.ndarray:
    return np.where(e <= delta, 0.5 * e ** 2, delta * (e - 0.5 * delta)) / delta


def reprojection_cost(f: float, pts3d: np.ndarray, uv: np.ndarray, w: np.ndarray, anchor_uv: np.ndarray | None,
                      c: np.ndarray, delta: float = 3.0) -> np.ndarray:
    """Per-sample cost ``(N,)`` (weighted mean Huber residual, pixels) of the shapes under focal ``f``.

    ``pts3d (N, L, 3)``: shapes in the axes of their crop (``anchor_uv`` ``(N, 2)``: the pixel whose ray the
    crop looked along; ``None``: already in camera axes); ``uv (N, L, 2)`` pixels; ``w (N, L)`` weights
    (0: unused). The translation of each sample is the linear least-squares one, then the residual is in pixels.
    """
    X = pts3d if anchor_uv is None else np.einsum("nij,nlj->nli", ray_rotations(anchor_uv, f, c), pts3d)
    r = uv - c  # centred pixels
    # f t_a - r_a t_z = r_a Z - f X_a for axis a
    N, L = X.shape[:2]
    A = np.zeros((N, L, 2, 3))
    A[..., 0, 0] = f
    A[..., 1, 1] = f
    A[..., :, 2] = -r
    b = r * X[..., 2:3] - f * X[..., :2]
    sw = np.sqrt(np.clip(w, 0, None))[..., None]
    A = (A * sw[..., None]).reshape(N, 2 * L, 3)
    b = (b * sw).reshape(N, 2 * L)
    AtA = np.einsum("nki,nkj->nij", A, A) + 1e-9 * np.eye(3)
    t = np.linalg.solve(AtA, np.einsum("nki,nk->ni", A, b)[..., None])[..., 0]
    Y = X + t[:, None]
    z = np.maximum(Y[..., 2:3], 1e-3)
    e = np.linalg.norm(f * Y[..., :2] / z + c - uv, axis=-1)
    return (w * _huber(e, delta)).sum(-1) / np.maximum(w.sum(-1), 1e-9)


def estimate_focal(pts3d: np.ndarray, uv: np.ndarray, w: np.ndarray, image_size: Sequence[float],
                   anchor_uv: np.ndarray | None = None, fov_range: tuple[float, float] = (20.0, 120.0),
                   steps: int = 41, delta: float = 3.0) -> FocalEstimate:
    """The focal (pixels) whose perspective best explains every sample (see :func:`reprojection_cost`).

    ``image_size (w, h)``; the field of view is along the longer side, scanned over ``fov_range`` (deg).
    """
    W, H = (float(v) for v in image_size)
    c = np.array([W / 2, H / 2])
    half = 0.5 * max(W, H)
    fovs = np.linspace(*fov_range, steps)
    focals = half / np.tan(np.radians(fovs) / 2)
    if len(pts3d) == 0:
        raise ValueError("no person-frames to estimate the focal length from")
    cost = np.array([float(reprojection_cost(f, pts3d, uv, w, anchor_uv, c, delta).mean()) for f in focals])
    k = int(np.argmin(cost))
    fov = float(fovs[k])
    if 0 < k < steps - 1:  # parabola through the minimum and its neighbours
        y0, y1, y2 = cost[k - 1: k + 2]
        den = y0 - 2 * y1 + y2
        if den > 0:
            fov = float(fovs[k] + 0.5 * (y0 - y2) / den * (fovs[1] - fovs[0]))
    within = fovs[cost <= cost[k] + 0.05 * abs(cost[k])]
    return FocalEstimate(focal=half / math.tan(math.radians(fov) / 2), fov_deg=fov, samples=int(len(pts3d)),
                         relative_width=float(within.max() - within.min()), at_bound=k in (0, steps - 1),
                         curve={"fov_deg": [round(float(v), 2) for v in fovs],
                                "cost_px": [round(float(v), 4) for v in cost]})


def estimate_focal_from_tracks(tracks: Sequence[Any], image_size: Sequence[float], min_visibility: float = 0.5,
                               **kw: Any) -> FocalEstimate:
    """:func:`estimate_focal` on stage-1 tracks (:class:`glamr.video.track.Track`: MediaPipe ``lm2d (T, 33, 3)``
    pixels + visibility, ``lmw (T, 33, 3)`` metric world landmarks, ``vis (T,)``) on their visible frames."""
    P3, P2, Ws, A = [], [], [], []
    idx = list(LANDMARKS_USED)
    for tr in tracks:
        vis = np.asarray(tr.vis, bool)
        lm2d, lmw = np.asarray(tr.lm2d, np.float64)[vis], np.asarray(tr.lmw, np.float64)[vis]
        ok = np.isfinite(lm2d).all(-1) & np.isfinite(lmw).all(-1)
        ok &= ok[:, list(_HIPS)].all(-1, keepdims=True)
        lm2d, lmw = np.where(ok[..., None], lm2d, 0.0), np.where(ok[..., None], lmw, 0.0)
        wt = np.where(ok & (lm2d[..., 2] >= min_visibility), lm2d[..., 2], 0.0)[:, idx]
        keep = (wt > 0).sum(-1) >= 8
        P3.append(lmw[keep][:, idx])
        P2.append(lm2d[keep][:, idx, :2])
        Ws.append(wt[keep])
        A.append(lm2d[keep][:, list(_HIPS), :2].mean(1))
    if not P3 or sum(len(p) for p in P3) == 0:
        raise ValueError("no visible person-frames with enough landmarks to estimate the focal length from")
    return estimate_focal(np.concatenate(P3), np.concatenate(P2), np.concatenate(Ws), image_size,
                          anchor_uv=np.concatenate(A), **kw)


def focal_for_video(tracks: Sequence[Any], image_size: Sequence[float], K: np.ndarray, use: bool,
                    user_focal: float | None) -> tuple[dict[str, Any] | None, np.ndarray]:
    """The video demo's focal: the people's estimate is measured and printed; with ``use`` (config
    ``focal_estimate=true``) and no ``focal`` of the user's, ``K`` takes it. Returns (report, K)."""
    try:
        est = estimate_focal_from_tracks(tracks, image_size)
    except ValueError as e:
        print(f"    focal length: not estimated ({e})")
        return None, K
    rep = est.as_dict()
    applied = bool(use) and user_focal is None
    fov_now = math.degrees(2 * math.atan(0.5 * max(float(v) for v in image_size) / float(K[0, 0])))
    print(f"    focal length from the people's perspective: {est.focal:.0f} px (fov {est.fov_deg:.1f} deg along the "
          f"longer side; within 5% of the best cost: a {est.relative_width:.0f} deg span of fov) -- "
          + (f"used instead of fov {fov_now:.1f} deg" if applied else f"not used (fov {fov_now:.1f} deg; "
             "focal_estimate=true uses it)"), flush=True)
    rep["used"] = applied
    if applied:
        K = K.copy()
        K[0, 0] = K[1, 1] = est.focal
    return rep, K


def synthetic_views(f_true: float, n: int, rng: np.random.Generator, noise_px: float = 0.0, noise_3d: float = 0.0,
                   dist: tuple[float, float] = (3.0, 10.0), size: tuple[int, int] = (960, 540)):
    """``n`` views of a skeleton through a camera of focal ``f_true`` (pixels; image ``size``, centred principal
    point), for tests and ``benchmarks/focal_estimate.py``: walking-like poses of the skeleton body model's SMPL
    tree, upright, facing anywhere, the camera pitched by -5..15 deg, the pelvis at a distance in ``dist`` (m)
    anywhere in the image. Returns shapes in their crop's axes ``(n, 24, 3)`` (pelvis-centred, turned back from
    the ray through the pelvis pixel, plus ``noise_3d`` m of Gaussian noise), pixels ``(n, 24, 2)`` (plus
    ``noise_px``), weights ``(n, 24)`` (1 inside the image) and the pelvis pixels ``(n, 2)``."""
    import torch

    from ..body import SkeletonBodyModel

    body = SkeletonBodyModel()
    W, H = size
    c = np.array([W / 2, H / 2])
    pose = np.zeros((n, 23, 3))
    ph = rng.uniform(0, 2 * math.pi, n)
    swing = 0.5 * np.sin(ph)
    pose[:, 0, 0], pose[:, 1, 0] = swing, -swing  # hips
    pose[:, 3, 0], pose[:, 4, 0] = np.clip(-swing, 0, None) * 1.2, np.clip(swing, 0, None) * 1.2  # knees
    pose[:, 15, 2], pose[:, 16, 2] = -1.3, 1.3  # arms down
    pose[:, 15, 0], pose[:, 16, 0] = -0.4 * swing, 0.4 * swing  # arm swing
    with torch.no_grad():
        J = body(torch.as_tensor(pose, dtype=torch.float32),
                 global_orient=torch.zeros(n, 3), betas=torch.zeros(n, 4)).joints.double().numpy()
    J = J - J[:, :1]  # pelvis-centred, body frame: y up, z forward
    # world (z up): body y -> world z, turned by a random yaw
    yaw = rng.uniform(-math.pi, math.pi, n)
    up = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # body (x, y, z) -> world (x, -z, y)
    Rz = np.stack([np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]]) for a in yaw])
    Xw = np.einsum("nij,jk,nlk->nli", Rz, up, J)
    # camera: looking along world +y, pitched down by p; world z up -> camera -y
    pitch = np.radians(rng.uniform(-5, 15, n))
    base = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # world (x, y, z) -> camera (x, -z, y)
    Rp = np.stack([np.array([[1, 0, 0], [0, math.cos(p), -math.sin(p)], [0, math.sin(p), math.cos(p)]])
                   for p in pitch])
    Xc = np.einsum("nij,jk,nlk->nli", Rp, base, Xw)
    d = rng.uniform(*dist, n)
    # pelvis anywhere on the image away from the border (the person must fit)
    margin = np.clip(1.1 * f_true / d, 0, min(W, H) / 2 - 1)
    u = rng.uniform(margin * 0.4, W - margin * 0.4)
    v = rng.uniform(np.minimum(margin, H / 2), np.maximum(H - margin, H / 2))
    ray = np.stack([(u - c[0]) / f_true, (v - c[1]) / f_true, np.ones(n)], -1)
    pel = ray / np.linalg.norm(ray, axis=-1, keepdims=True) * d[:, None]
    Y = Xc + pel[:, None]
    uv = f_true * Y[..., :2] / Y[..., 2:3] + c
    anchor = f_true * pel[:, :2] / pel[:, 2:3] + c
    shape = np.einsum("nji,nlj->nli", ray_rotations(anchor, f_true, c), Xc)  # into the crop's axes
    shape = shape + rng.normal(0, noise_3d, shape.shape)
    uv = uv + rng.normal(0, noise_px, uv.shape)
    w = ((uv >= 0) & (uv <= np.array([W, H]))).all(-1).astype(np.float64)
    return shape, uv, w, anchor
