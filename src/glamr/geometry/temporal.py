"""Temporal masked-signal helpers: signals along time with a visibility mask ``vis`` (True = seen).

Time is the last axis of ``vis`` and the matching axis of the signal (``(T, ...)`` or ``(B, T, ...)``, as each
function says). Frames where ``vis`` is false are filled from the visible ones: nearest, linear, slerp; or
smoothed over the visible ones only. Quaternions are roma's (xyzw).
"""
from __future__ import annotations

import math

import roma
import torch

from .rotation import aa_to_quat, quat_to_aa

__all__ = ["nearest_visible", "nearest_visible_index", "fill_nearest", "interpolate_linear", "quat_slerp",
           "slerp_rotvec", "slerp_fill", "smooth_rotations", "smooth_visible"]


def nearest_visible(vis: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Index of the nearest visible frame at or before / at or after each frame ``(..., T)`` (-1 / T if none)."""
    T = vis.shape[-1]
    idx = torch.arange(T, device=vis.device).expand_as(vis)
    prev = torch.where(vis, idx, torch.full_like(idx, -1)).cummax(-1).values
    nxt = torch.where(vis, idx, torch.full_like(idx, T)).flip(-1).cummin(-1).values.flip(-1)
    return prev, nxt


def nearest_visible_index(vis: torch.Tensor) -> torch.Tensor:
    """``(T,)`` index of the visible frame nearest to each frame (the earlier one on a tie); needs one visible."""
    iv = torch.nonzero(vis).squeeze(-1)
    t = torch.arange(vis.shape[0], device=iv.device)
    return iv[(t[:, None] - iv[None]).abs().argmin(-1)]


def fill_nearest(x: torch.Tensor, vis: torch.Tensor) -> torch.Tensor:
    """``x (T, ...)`` with frames that are not visible copied from the nearest visible one (unchanged if none)."""
    if not bool(vis.any()):
        return x.clone()
    return x[nearest_visible_index(vis)]


def interpolate_linear(x: torch.Tensor, vis: torch.Tensor) -> torch.Tensor:
    """Linear interpolation of ``x`` ``(T, D)`` over frames where ``vis`` is false (ends held)."""
    T = x.shape[0]
    idx = torch.arange(T, dtype=x.dtype)
    v = torch.nonzero(vis).squeeze(-1)
    if v.numel() == 0:
        return x.clone()
    out = x.clone()
    xs = idx[v]
    pos = torch.searchsorted(xs.contiguous(), idx.contiguous()).clamp(1, max(v.numel() - 1, 1))
    if v.numel() == 1:
        return x[v].expand(T, *x.shape[1:]).clone()
    lo, hi = pos - 1, pos
    w = ((idx - xs[lo]) / (xs[hi] - xs[lo]).clamp(min=1e-9)).clamp(0.0, 1.0)
    interp = x[v[lo]] * (1 - w)[:, None] + x[v[hi]] * w[:, None]
    out[~vis] = interp[~vis]
    return out


def quat_slerp(q0: torch.Tensor, q1: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """Element-wise shortest-arc slerp of unit quaternions ``(..., 4)`` with weights ``w (...)`` in [0, 1]
    (roma's slerp is an outer product over the weights)."""
    dot = (q0 * q1).sum(-1, keepdim=True)
    q1 = torch.where(dot < 0, -q1, q1)
    dot = dot.abs().clamp(max=1.0)
    theta = torch.acos(dot)
    sin = torch.sin(theta)
    w = w[..., None]
    small = sin < 1e-6
    a = torch.where(small, 1.0 - w, torch.sin((1.0 - w) * theta) / sin.clamp(min=1e-6))
    b = torch.where(small, w, torch.sin(w * theta) / sin.clamp(min=1e-6))
    q = a * q0 + b * q1
    return q / q.norm(dim=-1, keepdim=True).clamp(min=1e-12)


def slerp_rotvec(r0: torch.Tensor, r1: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
    """Element-wise slerp between rotation vectors ``r0, r1`` ``(..., 3)`` at ``alpha`` (broadcast, ``(...)``).

    Shortest arc (``roma.unitquat_to_rotvec`` picks it), exact at ``alpha`` 0 and 1.
    """
    q0, q1 = roma.rotvec_to_unitquat(r0), roma.rotvec_to_unitquat(r1)
    rel = roma.unitquat_to_rotvec(roma.quat_product(roma.quat_conjugation(q0), q1), shortest_arc=True)
    step = roma.rotvec_to_unitquat(rel * alpha[..., None])
    return roma.unitquat_to_rotvec(roma.quat_product(q0, step))


def _gather_time(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """``x (B, T, ...)`` gathered at ``idx (B, T)`` along time."""
    shape = idx.shape + (1,) * (x.dim() - 2)
    return x.gather(1, idx.reshape(shape).expand(*idx.shape, *x.shape[2:]))


def slerp_fill(rotvec: torch.Tensor, vis: torch.Tensor) -> torch.Tensor:
    """Per-joint slerp of axis-angle ``(B, T, J, 3)`` between the nearest visible frames before and after
    (``vis (B, T)``); the nearest visible frame is copied at the ends, zeros where nothing is visible;
    visible frames are returned unchanged."""
    T = vis.shape[-1]
    prev, nxt = nearest_visible(vis)
    has_prev, has_next = prev >= 0, nxt < T
    p = torch.where(has_prev, prev, nxt.clamp(max=T - 1))
    n = torch.where(has_next, nxt, p)
    p = p.clamp(min=0)
    t = torch.arange(T, device=vis.device).expand_as(vis)
    w = torch.where(n > p, (t - p).to(rotvec.dtype) / (n - p).clamp(min=1).to(rotvec.dtype),
                    torch.zeros_like(t, dtype=rotvec.dtype))
    q = aa_to_quat(rotvec)
    out = quat_to_aa(quat_slerp(_gather_time(q, p), _gather_time(q, n), w[..., None].expand(q.shape[:-1])))
    none = ~(has_prev | has_next)
    out = torch.where(none[..., None, None], torch.zeros_like(out), out)
    return torch.where(vis[..., None, None], rotvec, out)


def _conv_time(z: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
    """``sum_s k[s - t] z[s]`` at every frame t of ``z (T, C)`` for an odd kernel centred on its middle entry
    (zero padding)."""
    r = (k.shape[0] - 1) // 2
    return torch.nn.functional.conv1d(z.T[:, None], k[None, None], padding=r)[:, 0].T[: z.shape[0]]


def _gauss_visible(x: torch.Tensor, vis: torch.Tensor, sigma: float) -> torch.Tensor:
    """Visibility-weighted Gaussian average (``sigma`` frames) of ``x (T, C)`` along time at every frame."""
    r = int(math.ceil(3 * sigma))
    k = torch.exp(-0.5 * (torch.arange(-r, r + 1, dtype=x.dtype) / sigma) ** 2)
    w = vis.to(x.dtype)[:, None]
    return _conv_time(x * w, k) / _conv_time(w, k).clamp(min=1e-9)


def smooth_visible(x: torch.Tensor, vis: torch.Tensor, sigma: float) -> torch.Tensor:
    """Local-linear Gaussian smoothing (``sigma`` frames) of a signal ``(T, ...)`` over its visible frames.

    Each visible frame takes the value at that frame of the straight line fitted by least squares to the
    visible frames around it, weighted by a Gaussian of ``sigma`` frames: a signal that moves at a steady rate
    is kept as it is, also at the ends of a track and beside a gap, where a plain weighted mean would lag
    towards the frames on one side. Where fewer than two visible frames carry weight, the weighted mean.
    Frames that are not visible neither contribute nor change; ``sigma <= 0`` returns the input.
    """
    if sigma <= 0 or x.shape[0] < 2 or not bool(vis.any()):
        return x
    y = x.reshape(x.shape[0], -1).double()
    r = int(math.ceil(3 * sigma))
    d = torch.arange(-r, r + 1, dtype=y.dtype)
    g = torch.exp(-0.5 * (d / sigma) ** 2)
    w = vis.to(y.dtype)[:, None]
    s0, s1, s2 = _conv_time(w, g), _conv_time(w, d * g), _conv_time(w, d * d * g)
    t0, t1 = _conv_time(w * y, g), _conv_time(w * y, d * g)
    det = s0 * s2 - s1 * s1
    mean = t0 / s0.clamp(min=1e-12)
    line = (s2 * t0 - s1 * t1) / det.clamp(min=1e-12)
    out = torch.where(det > 1e-6 * s0 * s0, line, mean).reshape(x.shape).to(x.dtype)
    return torch.where(vis.reshape(-1, *([1] * (x.dim() - 1))), out, x)


def smooth_rotations(rotvec: torch.Tensor, vis: torch.Tensor, sigma: float) -> torch.Tensor:
    """Gaussian temporal smoothing (``sigma`` frames) of axis-angle rotations ``(T, J, 3)`` over visible frames.

    Quaternions are sign-aligned from one visible frame to the next, averaged with a visibility-weighted
    Gaussian window (so frames that are not visible neither contribute nor change) and renormalised;
    ``sigma <= 0`` returns the input.
    """
    if sigma <= 0 or rotvec.shape[0] < 2 or not bool(vis.any()):
        return rotvec
    q = roma.rotvec_to_unitquat(rotvec.double())  # (T, J, 4)
    iv = torch.nonzero(vis).squeeze(-1)  # signs chained over the visible frames (gaps hold no rotation)
    qv = q[iv]
    sign = torch.where((qv[1:] * qv[:-1]).sum(-1) < 0, -1.0, 1.0).to(q.dtype)
    q = q.clone()
    q[iv] = qv * torch.cat([torch.ones_like(sign[:1]), torch.cumprod(sign, 0)])[..., None]
    out = _gauss_visible(q.reshape(q.shape[0], -1), vis, float(sigma)).reshape(q.shape)
    out = out / out.norm(dim=-1, keepdim=True).clamp(min=1e-12)
    return torch.where(vis[:, None, None], roma.unitquat_to_rotvec(out).to(rotvec.dtype), rotvec)
