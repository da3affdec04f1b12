"""Time resampling and small clean-up helpers shared by every motion source.

Rotations are resampled by spherical linear interpolation of unit quaternions (roma, xyzw), translations
linearly. Output frames sit at ``k / fps_out`` for ``k = 0, 1, ...`` up to the last input time, so a clip
keeps its duration.
"""
from __future__ import annotations

import math

import numpy as np
import roma
import torch

from ..geometry.temporal import slerp_rotvec
from .record import MotionSequence

__all__ = ["CANONICAL_FPS", "slerp_rotvec", "resample_times", "resample_sequence", "true_runs",
           "finite_segments", "split_finite", "rotate_world", "torch_threads"]

CANONICAL_FPS = 30.0


def resample_times(num_frames: int, fps_in: float, fps_out: float) -> tuple[np.ndarray, np.ndarray]:
    """Source frame index ``i0`` ``(T_out,)`` and blend weight ``alpha`` for output frames at ``fps_out``."""
    if num_frames < 1 or fps_in <= 0 or fps_out <= 0:
        raise ValueError(f"resample_times: bad arguments T={num_frames}, fps_in={fps_in}, fps_out={fps_out}")
    duration = (num_frames - 1) / fps_in
    n_out = int(math.floor(duration * fps_out + 1e-6)) + 1
    src = np.arange(n_out) * (fps_in / fps_out)
    i0 = np.minimum(np.floor(src + 1e-9).astype(np.int64), num_frames - 1)
    alpha = np.clip(src - i0, 0.0, 1.0)
    return i0, alpha


def resample_sequence(seq: MotionSequence, fps_out: float = CANONICAL_FPS) -> MotionSequence:
    """``seq`` at ``fps_out``: slerp for root orientation and body pose, linear for translation."""
    if abs(seq.fps - fps_out) < 1e-6:
        return seq
    T = seq.num_frames
    i0, alpha = resample_times(T, seq.fps, fps_out)
    i1 = np.minimum(i0 + 1, T - 1)
    rots = np.concatenate([seq.root_orient[:, None], seq.body_pose], axis=1)  # (T, 24, 3)
    r = torch.as_tensor(rots, dtype=torch.float64)
    a = torch.as_tensor(alpha, dtype=torch.float64)[:, None].expand(-1, 24)
    out = slerp_rotvec(r[i0], r[i1], a).numpy()
    trans = seq.trans[i0] * (1.0 - alpha)[:, None] + seq.trans[i1] * alpha[:, None]
    meta = dict(seq.meta, source_fps=seq.meta.get("source_fps", seq.fps))
    return MotionSequence(name=seq.name, source=seq.source, fps=float(fps_out),
                          root_orient=out[:, 0].astype(np.float32), body_pose=out[:, 1:].astype(np.float32),
                          trans=trans.astype(np.float32), betas=seq.betas, gender=seq.gender, meta=meta)


def true_runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Starts and stops (exclusive) of the maximal runs of True in a 1-D boolean ``mask``."""
    edges = np.diff(np.concatenate([[0], np.asarray(mask).astype(np.int8), [0]]))
    return np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)


def finite_segments(*arrays: np.ndarray) -> list[tuple[int, int]]:
    """Maximal ``[start, stop)`` runs of frames where every array (leading dim T) is finite."""
    ok = np.ones(arrays[0].shape[0], dtype=bool)
    for a in arrays:
        ok &= np.isfinite(a.reshape(a.shape[0], -1)).all(axis=1)
    return [(int(a), int(b)) for a, b in zip(*true_runs(ok))]


def split_finite(seq: MotionSequence, min_frames: int = 2) -> list[MotionSequence]:
    """Cut ``seq`` at non-finite frames; keep the finite runs of at least ``min_frames`` frames."""
    segs = [s for s in finite_segments(seq.root_orient, seq.body_pose, seq.trans) if s[1] - s[0] >= min_frames]
    if len(segs) == 1 and segs[0] == (0, seq.num_frames):
        return [seq]
    out = []
    for k, (a, b) in enumerate(segs):
        part = seq.slice(a, b)
        part.name = f"{seq.name}#{k}"
        part.meta["frames"] = (a, b)
        out.append(part)
    return out


def rotate_world(seq: MotionSequence, R: np.ndarray, rest_pelvis: np.ndarray) -> MotionSequence:
    """Re-express a sequence in a rotated world frame (``x_new = R x_old``), e.g. y-up -> z-up.

    SMPL places the pelvis at ``trans + rest_pelvis`` without rotating it, so the new translation is
    ``R (trans + rest_pelvis) - rest_pelvis``.
    """
    R = np.asarray(R, dtype=np.float64)
    root = roma.rotmat_to_rotvec(torch.as_tensor(R) @ roma.rotvec_to_rotmat(torch.as_tensor(seq.root_orient,
                                                                                           dtype=torch.float64)))
    trans = (seq.trans.astype(np.float64) + rest_pelvis) @ R.T - rest_pelvis
    return MotionSequence(name=seq.name, source=seq.source, fps=seq.fps, root_orient=root.numpy().astype(np.float32),
                          body_pose=seq.body_pose, trans=trans.astype(np.float32), betas=seq.betas,
                          gender=seq.gender, meta=dict(seq.meta))


class torch_threads:
    """Context manager: run small-tensor preprocessing with ``n`` intra-op threads, then restore.

    Preprocessing works on many small tensors, where thread start-up dominates (and shared CPUs thrash).
    """

    def __init__(self, n: int = 1) -> None:
        self.n = n
        self.prev = 0

    def __enter__(self) -> "torch_threads":
        self.prev = torch.get_num_threads()
        torch.set_num_threads(self.n)
        return self

    def __exit__(self, *exc: object) -> None:
        torch.set_num_threads(self.prev)
