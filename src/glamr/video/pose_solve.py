"""Numerical pieces of the stage-2 pose fit (:mod:`glamr.video.pose_fit`): the viewing-ray rotation, the
per-frame translation solve, the banded temporal smoother and the robust rotation low-pass."""
from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from ..geometry import rotation_between

__all__ = ["ray_rotation", "solve_translation", "smooth_series", "lowpass_rotations"]


def ray_rotation(uv: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """Rotations ``(..., 3, 3)`` taking the optical axis (0, 0, 1) onto the viewing ray of pixels ``uv (..., 2)``.

    The smallest such rotation (:func:`glamr.geometry.rotation_between`); identity at the principal point.
    """
    d = torch.stack([(uv[..., 0] - K[0, 2]) / K[0, 0], (uv[..., 1] - K[1, 2]) / K[1, 1], torch.ones_like(uv[..., 0])],
                    dim=-1)
    d = d / d.norm(dim=-1, keepdim=True)
    z = torch.zeros_like(d)
    z[..., 2] = 1.0
    return rotation_between(z, d)


def solve_translation(joints: torch.Tensor, kp2d: torch.Tensor, K: torch.Tensor, min_depth: float = 0.5
                      ) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-frame translation ``t (T, 3)`` minimising the algebraic reprojection error of ``joints + t``.

    Args:
        joints: ``(T, N, 3)`` camera-frame joints of the posed body before translation.
        kp2d: ``(T, N, 3)`` pixels + confidence (0 = unused).
        K: ``(3, 3)``.
    Returns:
        ``t (T, 3)`` and ``ok (T,)`` (frames with at least 3 confident keypoints and a depth beyond
        ``min_depth``).
    """
    f = torch.stack([K[0, 0], K[1, 1]])
    c = torch.stack([K[0, 2], K[1, 2]])
    w = kp2d[..., 2].clamp(min=0)  # (T, N)
    r = kp2d[..., :2] - c  # (T, N, 2) centred pixels
    # rows for axis a (0: x, 1: y): f_a t_a - r_a t_z = r_a Z - f_a X_a
    T, N = joints.shape[:2]
    A = torch.zeros(T, N, 2, 3, dtype=joints.dtype)
    A[..., 0, 0] = f[0]
    A[..., 1, 1] = f[1]
    A[..., :, 2] = -r
    b = r * joints[..., 2:3] - f * joints[..., :2]  # (T, N, 2)
    sw = w.sqrt()[..., None]
    A = (A * sw[..., None]).reshape(T, 2 * N, 3)
    b = (b * sw).reshape(T, 2 * N)
    AtA = A.transpose(1, 2) @ A + 1e-6 * torch.eye(3, dtype=A.dtype)
    t = torch.linalg.solve(AtA, (A.transpose(1, 2) @ b[..., None]))[..., 0]
    ok = ((w > 0).sum(-1) >= 3) & ((joints[..., 2].mean(-1) + t[:, 2]) > min_depth)
    return t, ok


def smooth_series(x: np.ndarray, w: np.ndarray, lam: float | Sequence[float]) -> np.ndarray:
    """Weighted smoothing ``argmin_y sum_t w_t |y_t - x_t|^2 + lam sum_t |y_{t+1} - 2 y_t + y_{t-1}|^2``.

    ``x (T, D)``, ``w (T,)`` (0 = no observation: the smoother interpolates, holding a straight line at
    the ends), ``lam`` scalar or per-dimension ``(D,)``. Exact banded solve per dimension.
    """
    x = np.asarray(x, np.float64)
    T, D = x.shape
    lam = np.broadcast_to(np.asarray(lam, np.float64), (D,))
    w = np.asarray(w, np.float64)
    if T < 3:
        return x.copy()
    from scipy.linalg import solveh_banded

    # D^T D of the second-difference operator, as the 3 upper bands of a symmetric banded matrix
    e = np.zeros((T - 2, T))
    i = np.arange(T - 2)
    e[i, i], e[i, i + 1], e[i, i + 2] = 1.0, -2.0, 1.0
    DtD = e.T @ e
    bands = np.zeros((3, T))
    for k in range(3):
        bands[2 - k, k:] = np.diagonal(DtD, k)
    out = np.empty_like(x)
    for d in range(D):
        ab = bands * lam[d]
        ab[2] += w + 1e-9
        out[:, d] = solveh_banded(ab, w * x[:, d])
    return out


def lowpass_rotations(R: torch.Tensor, w: torch.Tensor, sigma_frames: float, outlier_deg: float = 60.0,
                      iters: int = 3) -> tuple[torch.Tensor, torch.Tensor]:
    """Gaussian low-pass of a rotation sequence, robust to outlier frames.

    Args:
        R: ``(T, 3, 3)``; w: ``(T,)`` bool or weights (0 = no observation); sigma_frames: Gaussian sigma.
    Returns:
        the smoothed rotations ``(T, 3, 3)`` (weighted chordal mean of the neighbours, projected onto SO(3),
        defined on every frame) and ``inlier (T,)``: frames within ``outlier_deg`` of the smoothed rotation
        (an outlier gets no weight in the next of ``iters`` passes).
    """
    T = R.shape[0]
    t = torch.arange(T, dtype=R.dtype)
    G = torch.exp(-0.5 * ((t[:, None] - t[None]) / max(sigma_frames, 1e-3)) ** 2)
    w0 = torch.as_tensor(w, dtype=R.dtype)
    wk = w0.clone()
    inlier = torch.ones(T, dtype=torch.bool)
    R_s = R
    for _ in range(max(1, iters)):
        Mw = G * wk[None]
        M = (Mw @ R.reshape(T, 9)) / Mw.sum(-1, keepdim=True).clamp(min=1e-9)
        U, _, Vh = torch.linalg.svd(M.reshape(T, 3, 3))
        d = torch.sign(torch.linalg.det(U @ Vh))
        U = torch.cat([U[..., :2], U[..., 2:] * d[:, None, None]], -1)
        R_s = U @ Vh
        cos = (((R_s * R).sum((-1, -2)) - 1) / 2).clamp(-1, 1)
        inlier = torch.rad2deg(torch.arccos(cos)) <= outlier_deg
        wk = w0 * inlier
    return R_s, inlier | (w0 <= 0)
