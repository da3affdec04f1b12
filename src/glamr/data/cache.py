"""Prepared splits: one uncompressed ``.npz`` per split with every frame's pose and body-model joints.

Layout: ``<cache_dir>/<source>-<key>/{train,val,test}.npz`` and ``manifest.json``. ``key`` hashes the
source options and the body config; the manifest also records every source file's size and modification
time, so a cache is rebuilt when a source file changes and skipped when it is newer than its sources.

Arrays of a split (N frames over S sequences, concatenated; K = the body model's shape dims):
``root_orient (N, 3)``, ``body_pose (N, 23, 3)``, ``trans (N, 3)``, ``joints (N, 24, 3)`` world,
``joints_local (N, 24, 3)`` (no root rotation / translation), ``betas (S, K)``, ``offsets (S + 1,)``,
``names (S,)``, ``genders (S,)``, ``weights (S,)`` (training-window sampling weight per frame; ones except
for ``data=mix``), ``fps ()``.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from ..config import to_plain as _plain
from ..utils.errors import UserError
from ..utils.io import atomic_path, write_json_atomic
from .record import MotionSequence, sequence_joints
from .resample import finite_segments, torch_threads
from .sources import SPLITS, LoadReport, _get, load_source, source_files

log = logging.getLogger(__name__)

__all__ = ["CACHE_VERSION", "MotionArrays", "cache_folder", "prepare_cache", "load_split", "sequences_to_arrays"]

CACHE_VERSION = 4
#: data keys that change what a source yields (everything else, e.g. batch size, does not)
_SOURCE_KEYS = ("source", "root", "num_sequences", "num_frames", "seed", "val_fraction", "test_fraction",
                "test_subsets", "val_subsets", "up_axis", "fps_override", "joint_map", "unit_scale", "target_fps", "sources")


@dataclass
class MotionArrays:
    """One split in memory (see the module docstring for the arrays)."""

    root_orient: np.ndarray
    body_pose: np.ndarray
    trans: np.ndarray
    joints: np.ndarray
    joints_local: np.ndarray
    betas: np.ndarray
    offsets: np.ndarray
    names: np.ndarray
    genders: np.ndarray
    fps: float
    weights: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.weights is None:
            self.weights = np.ones(self.offsets.shape[0] - 1, np.float64)

    @property
    def num_sequences(self) -> int:
        return int(self.offsets.shape[0] - 1)

    @property
    def lengths(self) -> np.ndarray:
        return np.diff(self.offsets)

    @property
    def num_frames(self) -> int:
        return int(self.offsets[-1])


def _body_key(body_cfg: Any) -> dict:
    b = _plain(body_cfg) if body_cfg is not None else {"name": "skeleton"}
    return {k: v for k, v in dict(b).items() if k != "_target_"} if isinstance(b, dict) else {"body": str(b)}


def _options(cfg: Any) -> dict:
    out = {}
    for k in _SOURCE_KEYS:
        v = _plain(_get(cfg, k))
        if k == "root" and v is not None:
            v = str(Path(str(v)).expanduser().resolve())
        if k == "seed" and _get(cfg, "source") != "synthetic":
            continue
        out[k] = v
    return out


def cache_folder(cfg: Any, body_cfg: Any) -> Path:
    """Where the prepared splits of this source / body combination live."""
    key = json.dumps({"v": CACHE_VERSION, "opt": _options(cfg), "body": _body_key(body_cfg)}, sort_keys=True,
                     default=str)
    digest = hashlib.sha1(key.encode()).hexdigest()[:12]
    base = _get(cfg, "cache_dir") or ".cache/glamr/motion"
    return Path(str(base)).expanduser() / f"{_get(cfg, 'source')}-{digest}"


def _file_list(cfg: Any) -> list[list]:
    if _get(cfg, "source") == "mix":
        from .mix import mix_members

        return [[f"{name}/{rel}", size, mtime] for name, m in mix_members(cfg).items() for rel, size, mtime in _file_list(m)]
    files = source_files(cfg)
    root = Path(str(_get(cfg, "root", "."))).expanduser()
    out = []
    for f in files:
        st = f.stat()
        out.append([f.relative_to(root).as_posix(), st.st_size, st.st_mtime_ns])
    return out


def sequences_to_arrays(seqs: list[MotionSequence], body: torch.nn.Module, progress: bool = False,
                        desc: str = "joints") -> MotionArrays:
    """Concatenate sequences and compute their joints through ``body`` (non-finite frames cut out)."""
    K = max(int(getattr(body, "num_betas", 0)), 1)
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("root_orient", "body_pose", "trans", "joints", "joints_local")}
    betas, names, genders, lengths, weights = [], [], [], [], []
    fps = float(seqs[0].fps) if seqs else 30.0
    with torch_threads(1):
        for seq in tqdm(seqs, desc=desc, disable=not progress, leave=False):
            jw = sequence_joints(body, seq, world=True)
            jl = sequence_joints(body, seq, world=False)
            for a, b in finite_segments(seq.root_orient, seq.body_pose, seq.trans, jw, jl):
                if b - a < 2:
                    continue
                parts["root_orient"].append(seq.root_orient[a:b])
                parts["body_pose"].append(seq.body_pose[a:b])
                parts["trans"].append(seq.trans[a:b])
                parts["joints"].append(jw[a:b])
                parts["joints_local"].append(jl[a:b])
                bt = np.zeros(K, np.float32)
                n = min(K, seq.betas.shape[0])
                bt[:n] = seq.betas[:n]
                betas.append(bt)
                names.append(seq.name)
                genders.append(seq.gender)
                lengths.append(b - a)
                weights.append(float(seq.meta.get("sample_weight", 1.0)))
    cat = {k: (np.concatenate(v).astype(np.float32) if v else np.zeros((0,) + shape, np.float32))
           for (k, v), shape in zip(parts.items(), [(3,), (23, 3), (3,), (24, 3), (24, 3)])}
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    return MotionArrays(**cat, betas=np.asarray(betas, np.float32).reshape(-1, K), offsets=offsets,
                        names=np.asarray(names, dtype=str), genders=np.asarray(genders, dtype=str), fps=fps,
                        weights=np.asarray(weights, np.float64))


def _save(path: Path, arr: MotionArrays) -> None:
    with atomic_path(path, suffix=".npz") as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **{k: getattr(arr, k) for k in ("root_orient", "body_pose", "trans", "joints", "joints_local",
                                                          "betas", "offsets", "names", "genders", "weights")},
                     fps=np.float64(arr.fps))


def load_split(path: str | Path) -> MotionArrays:
    """A prepared split file -> :class:`MotionArrays` (validated: finite, consistent offsets)."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as d:
            arr = MotionArrays(**{k: d[k] for k in ("root_orient", "body_pose", "trans", "joints", "joints_local",
                                                    "betas", "offsets", "names", "genders")}, fps=float(d["fps"]),
                              weights=d["weights"] if "weights" in d.files else None)
    except (OSError, KeyError, ValueError) as e:
        raise UserError(f"{path}: unreadable prepared split ({e}): delete it (or set data.rebuild=true) and rerun") from None
    if arr.offsets[-1] != arr.root_orient.shape[0] or not all(
            np.isfinite(getattr(arr, k)).all() for k in ("root_orient", "body_pose", "trans", "joints")):
        raise UserError(f"{path}: inconsistent prepared split: delete it (or set data.rebuild=true) and rerun")
    return arr


def prepare_cache(cfg: Any, body: torch.nn.Module | None = None, body_cfg: Any = None, force: bool = False,
                  progress: bool = True) -> Path:
    """Build the prepared splits of ``cfg``'s source unless an up-to-date cache exists; returns the folder."""
    from ..body import build_body_model

    body_cfg = body_cfg if body_cfg is not None else _get(cfg, "body")
    folder = cache_folder(cfg, body_cfg)
    manifest_path = folder / "manifest.json"
    files = _file_list(cfg)
    fingerprint = {"v": CACHE_VERSION, "opt": _options(cfg), "body": _body_key(body_cfg), "files": files}
    force = force or bool(_get(cfg, "rebuild", False))
    if not force and manifest_path.is_file():
        try:
            manifest = json.loads(manifest_path.read_text())
        except (OSError, ValueError):
            manifest = {}
        split_files = [folder / f"{s}.npz" for s in SPLITS]
        newest = max((f[2] for f in files), default=0)
        if manifest.get("fingerprint") == json.loads(json.dumps(fingerprint, default=str)) and all(
                p.is_file() and p.stat().st_mtime_ns >= newest for p in split_files):
            log.info("prepared %s is up to date: %s", _get(cfg, "source"), folder)
            return folder
    body = body if body is not None else build_body_model(body_cfg)
    report = LoadReport()
    splits = load_source(cfg, body, report, progress=progress)
    counts = {}
    for split in SPLITS:
        arr = sequences_to_arrays(splits.get(split, []), body, progress=progress, desc=f"joints {split}")
        _save(folder / f"{split}.npz", arr)
        counts[split] = {"sequences": arr.num_sequences, "frames": arr.num_frames}
    write_json_atomic(manifest_path, {"fingerprint": fingerprint, "counts": counts, "files": report.files,
                                      "skipped": report.skipped, "dropped": report.dropped, "pid": os.getpid()})
    log.info("prepared %s -> %s (%s; %d file(s) skipped, %d bad frame(s) dropped)", _get(cfg, "source"), folder,
             ", ".join(f"{k} {v['sequences']} seq / {v['frames']} frames" for k, v in counts.items()),
             len(report.skipped), report.frames_dropped)
    return folder


def read_manifest(folder: str | Path) -> dict:
    return json.loads((Path(folder) / "manifest.json").read_text())
