"""AMASS motion (SPEC section 6): one ``.npz`` per sequence, ``<root>/<Subset>/<subject>/<seq>_poses.npz``.

Keys read: ``poses`` (T x 156 SMPL-H, T x 165 SMPL-X or T x 72 SMPL axis-angle), ``trans`` (T x 3), ``betas``,
``mocap_framerate`` or ``mocap_frame_rate``, ``gender``. The 24 SMPL joints are kept: root, the 21 body joints
shared by SMPL, SMPL-H and SMPL-X, and the two SMPL hand joints (zero for SMPL-H / SMPL-X, which model the
hands with finger joints instead). AMASS is z-up as distributed. Every sequence is resampled to 30 fps.
Split by subset: Transitions, SSM and HumanEva are test, every other subset trains (a configured fraction
of training sequences, chosen by a stable hash of the name, is held out for validation).
"""
from __future__ import annotations

import logging
import zipfile
import zlib
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from .record import MotionSequence
from .resample import CANONICAL_FPS, resample_sequence, split_finite

log = logging.getLogger(__name__)

__all__ = ["AMASS_TEST_SUBSETS", "find_amass_files", "read_amass_npz", "amass_split", "stable_fraction",
           "BadFile"]

AMASS_TEST_SUBSETS = ("Transitions", "SSM", "HumanEva")
_NOT_SEQUENCES = {"shape.npz", "neutral_stagei.npz", "female_stagei.npz", "male_stagei.npz"}


class BadFile(Exception):
    """A file that cannot be used; ``key`` names the offending key ("" for the file as a whole)."""

    def __init__(self, path: Any, key: str, why: str) -> None:
        self.path, self.key, self.why = str(path), key, why
        super().__init__(f"{path}: {('key ' + repr(key) + ': ') if key else ''}{why}")


def find_amass_files(root: str | Path) -> list[Path]:
    """Every sequence ``.npz`` under ``root`` (sorted), without AMASS's per-subject ``shape.npz`` files."""
    root = Path(root)
    return sorted(p for p in root.rglob("*.npz") if p.name not in _NOT_SEQUENCES)


def stable_fraction(name: str) -> float:
    """A number in [0, 1) fixed by ``name`` (crc32), for reproducible hold-out splits."""
    return (zlib.crc32(name.encode()) & 0xFFFFFFFF) / 2**32


def amass_split(rel: Path, test_subsets: Iterable[str], val_subsets: Iterable[str], val_fraction: float) -> str:
    """``train`` / ``val`` / ``test`` of a file from its subset (the first folder under the root)."""
    subset = rel.parts[0].lower() if len(rel.parts) > 1 else ""
    if any(subset.startswith(s.lower()) for s in test_subsets):
        return "test"
    if any(subset.startswith(s.lower()) for s in val_subsets):
        return "val"
    return "val" if stable_fraction(rel.as_posix()) < val_fraction else "train"


def _gender(v: Any) -> str:
    g = v.item() if isinstance(v, np.ndarray) and v.size == 1 else v
    if isinstance(g, bytes):
        g = g.decode(errors="replace")
    g = str(g).strip().lower()
    return g if g in ("male", "female", "neutral") else "neutral"


def read_amass_npz(path: str | Path, name: str, fps_out: float = CANONICAL_FPS) -> list[MotionSequence]:
    """One AMASS file -> its finite pieces at ``fps_out`` (usually one). Raises :class:`BadFile`."""
    path = Path(path)
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
        raise BadFile(path, "", f"not a readable .npz ({type(e).__name__}: {e})") from None
    try:
        with data:
            keys = set(data.files)
            for key in ("poses", "trans", "betas"):
                if key not in keys:
                    raise BadFile(path, key, "missing")
            fps_key = "mocap_framerate" if "mocap_framerate" in keys else (
                "mocap_frame_rate" if "mocap_frame_rate" in keys else None)
            if fps_key is None:
                raise BadFile(path, "mocap_framerate", "missing (nor mocap_frame_rate)")
            try:
                poses = np.asarray(data["poses"], dtype=np.float64)
                trans = np.asarray(data["trans"], dtype=np.float64)
                betas = np.asarray(data["betas"], dtype=np.float64).reshape(-1)
                fps = float(np.asarray(data[fps_key]).reshape(-1)[0])
                gender = _gender(data["gender"]) if "gender" in keys else "neutral"
            except (ValueError, OSError, zipfile.BadZipFile, EOFError, zlib.error, IndexError) as e:
                raise BadFile(path, "", f"corrupt data ({type(e).__name__}: {e})") from None
    except BadFile:
        raise
    except (OSError, zipfile.BadZipFile, EOFError, zlib.error) as e:
        raise BadFile(path, "", f"corrupt data ({type(e).__name__}: {e})") from None
    if poses.ndim != 2 or poses.shape[1] < 66 or poses.shape[1] % 3:
        raise BadFile(path, "poses", f"shape {poses.shape}, expected (T, 156 | 165 | 72)")
    T = poses.shape[0]
    if T < 2:
        raise BadFile(path, "poses", f"only {T} frame(s)")
    if trans.shape != (T, 3):
        raise BadFile(path, "trans", f"shape {trans.shape}, expected ({T}, 3)")
    if not np.isfinite(fps) or fps <= 0:
        raise BadFile(path, fps_key, f"frame rate {fps}")
    if betas.size == 0:
        betas = np.zeros(10)
    betas = np.where(np.isfinite(betas), betas, 0.0)
    if poses.shape[1] == 72:
        body = poses[:, 3:72]
    else:  # SMPL-H / SMPL-X: 21 shared body joints, SMPL's two hand joints at rest
        body = np.concatenate([poses[:, 3:66], np.zeros((T, 6))], axis=1)
    seq = MotionSequence(name=name, source="amass", fps=fps, root_orient=poses[:, :3].astype(np.float32),
                         body_pose=body.reshape(T, 23, 3).astype(np.float32), trans=trans.astype(np.float32),
                         betas=betas.astype(np.float32), gender=gender,
                         meta={"file": str(path), "source_fps": fps, "pose_dims": int(poses.shape[1])})
    pieces = split_finite(seq)
    if not pieces:
        raise BadFile(path, "poses", "no run of 2 or more finite frames")
    if len(pieces) != 1 or pieces[0] is not seq:
        bad = T - sum(p.num_frames for p in pieces)
        log.warning("%s: key 'poses'/'trans': %d non-finite frame(s) dropped, %d clean piece(s) kept", path, bad,
                    len(pieces))
        for p in pieces:
            p.meta["dropped_frames"] = bad
    return [resample_sequence(p, fps_out) for p in pieces]
