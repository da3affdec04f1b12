"""``MotionDataModule``: fixed-length windows of prepared motion with synthetic occlusion.

Training windows are drawn at random, each sequence in proportion to its length and the start uniformly
within it; an "epoch" is ``frames_per_epoch`` frames (``frames_per_epoch // window`` windows). Every
window is decoded from an integer key with its own RNG (``sample_rng(seed, split, key)``), so batches do
not depend on the number of workers. Under DDP the key sampler shards itself by rank (it is a
``DistributedSampler``, so Lightning leaves it as it is): every rank draws different windows and
``frames_per_epoch`` is the total over all ranks. Validation / test windows tile the held-out sequences (at most ``val_windows`` / ``test_windows``,
evenly chosen) with fixed occlusion masks.

Batch (B windows of T = ``window`` frames), float32 unless noted:
``body_pose (B, T, 23, 3)``, ``body_pose_6d (B, T, 23, 6)``, ``root_orient (B, T, 3)``,
``root_orient_6d (B, T, 6)``, ``trans (B, T, 3)``, ``betas (B, K)``, ``joints (B, T, 24, 3)`` world,
``joints_local (B, T, 24, 3)`` (no root rotation / translation), ``vis_mask (B, T)`` bool (True = visible),
``pad_mask (B, T)`` bool (True = real frame; padded frames repeat the last real one), ``time (B, T)``
(frame index in the window), ``seq (B,)`` int64 (the window's sequence in its split).
"""
from __future__ import annotations

import logging
from typing import Any, Iterator

import lightning as L
import numpy as np
import roma
import torch
from torch.utils.data import DataLoader, Dataset, DistributedSampler

from ..geometry import matrix_to_rot6d
from ..utils.errors import UserError
from .cache import MotionArrays, load_split, prepare_cache, read_manifest
from .occlusion import DropFrames, sample_rng, window_occlusion
from ..config import to_plain as _plain
from .sources import SPLITS

log = logging.getLogger(__name__)

__all__ = ["MotionDataModule", "WindowDataset", "KeySampler", "collate_windows", "BATCH_KEYS"]

BATCH_KEYS = ("body_pose", "body_pose_6d", "root_orient", "root_orient_6d", "trans", "betas", "joints",
              "joints_local", "vis_mask", "pad_mask", "time", "seq")
_SPLIT_ID = {"train": 0, "val": 1, "test": 2}


def _passthrough(batch: Any) -> Any:
    """``collate_fn``: :meth:`WindowDataset.__getitems__` already returns a collated batch."""
    return batch


class KeySampler(DistributedSampler):
    """Yields window keys, ``num_samples`` per epoch over all ranks, distinct across epochs and ranks.

    Epoch ``e`` holds the keys ``[e * total, (e + 1) * total)`` (``total``: ``num_samples`` rounded up to a
    multiple of ``num_replicas``); rank ``r`` takes every ``num_replicas``-th of them from ``r``, so every rank
    yields ``ceil(num_samples / num_replicas)`` keys. A ``DistributedSampler`` so that Lightning does not wrap
    it again. Lightning calls :meth:`set_epoch`; without it each new iteration moves on to the next epoch.
    """

    def __init__(self, num_samples: int, num_replicas: int = 1, rank: int = 0) -> None:
        super().__init__(range(int(num_samples)), num_replicas=int(num_replicas), rank=int(rank), shuffle=False)
        self._used: int | None = None

    def __len__(self) -> int:
        return self.num_samples  # per rank (DistributedSampler: ceil(num_samples / num_replicas))

    def __iter__(self) -> Iterator[int]:
        if self._used == self.epoch:
            self.epoch += 1
        self._used = self.epoch
        base = self.epoch * self.total_size
        return iter(range(base + self.rank, base + self.total_size, self.num_replicas))


class WindowDataset(Dataset):
    """Windows of a split, decoded from integer keys; ``__getitems__`` builds a whole batch at once."""

    def __init__(self, arrays: MotionArrays, window: int, seed: int, split: str, occlusion: DropFrames | None,
                 short_sequences: str = "pad", min_frames: int = 10, num_windows: int | None = None,
                 random_windows: bool = True) -> None:
        self.a = arrays
        self.window = int(window)
        self.seed = int(seed)
        self.split_id = _SPLIT_ID.get(split, 3)
        self.occlusion = occlusion
        lengths = arrays.lengths
        if short_sequences not in ("pad", "skip"):
            raise UserError(f"data.short_sequences={short_sequences!r}: choose pad or skip")
        ok = lengths >= self.window
        if short_sequences == "pad":
            ok |= lengths >= max(int(min_frames), 1)
        self.eligible = np.flatnonzero(ok)
        self.num_short_skipped = int(((lengths < self.window) & ~ok).sum())
        self.random_windows = random_windows
        if len(self.eligible) == 0:
            self.cum = np.zeros(1)
            self.fixed = np.zeros((0, 2), np.int64)
            self.length = 0
            return
        w = lengths[self.eligible] * arrays.weights[self.eligible]  # data=mix: per-member weights
        self.cum = np.cumsum(w) / w.sum()
        if random_windows:
            self.length = int(num_windows or 0)
            self.fixed = np.zeros((0, 2), np.int64)
        else:  # tile each sequence with non-overlapping windows
            rows = []
            for s in self.eligible:
                L_ = int(lengths[s])
                starts = range(0, max(L_ - self.window, 0) + 1, self.window)
                rows += [(s, st) for st in starts]
            fixed = np.asarray(rows, np.int64).reshape(-1, 2)
            if num_windows is not None and len(fixed) > num_windows:
                fixed = fixed[np.linspace(0, len(fixed) - 1, int(num_windows)).round().astype(np.int64)]
            self.fixed = fixed
            self.length = len(fixed)

    def __len__(self) -> int:
        return self.length

    def _locate(self, keys: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        B, W = len(keys), self.window
        seq = np.empty(B, np.int64)
        start = np.empty(B, np.int64)
        vis = np.ones((B, W), bool)
        lengths = self.a.lengths
        for b, key in enumerate(keys):
            rng = sample_rng(self.seed, self.split_id, key)
            if self.random_windows:
                s = self.eligible[min(int(np.searchsorted(self.cum, rng.random(), side="right")), len(self.eligible) - 1)]
                st = int(rng.integers(0, max(int(lengths[s]) - W, 0) + 1))
            else:
                s, st = self.fixed[key % max(len(self.fixed), 1)]
            seq[b], start[b] = s, st
            if self.occlusion is not None:
                vis[b] = self.occlusion(vis[b], rng)
        return seq, start, vis

    def __getitems__(self, keys: list[int]) -> dict[str, torch.Tensor]:
        seq, start, vis = self._locate(list(keys))
        return collate_windows(self.a, seq, start, vis, self.window)

    def __getitem__(self, key: int) -> dict[str, torch.Tensor]:
        return {k: v[0] for k, v in self.__getitems__([key]).items()}


def collate_windows(a: MotionArrays, seq: np.ndarray, start: np.ndarray, vis: np.ndarray, window: int) -> dict:
    """Slice windows ``(seq, start)`` out of a split and build the batch dict (see the module docstring)."""
    B, W = len(seq), int(window)
    first = a.offsets[seq] + start
    end = a.offsets[seq + 1]
    idx = first[:, None] + np.arange(W)[None]
    pad = idx < end[:, None]
    idx = np.minimum(idx, end[:, None] - 1)
    body_pose = torch.from_numpy(a.body_pose[idx])
    root = torch.from_numpy(a.root_orient[idx])
    rots = roma.rotvec_to_rotmat(torch.cat([root[:, :, None], body_pose], dim=2))  # (B, W, 24, 3, 3)
    r6 = matrix_to_rot6d(rots)
    return {
        "body_pose": body_pose,
        "body_pose_6d": r6[:, :, 1:].contiguous(),
        "root_orient": root,
        "root_orient_6d": r6[:, :, 0].contiguous(),
        "trans": torch.from_numpy(a.trans[idx]),
        "betas": torch.from_numpy(a.betas[seq]),
        "joints": torch.from_numpy(a.joints[idx]),
        "joints_local": torch.from_numpy(a.joints_local[idx]),
        "vis_mask": torch.from_numpy(vis & pad),
        "pad_mask": torch.from_numpy(pad),
        "time": torch.arange(W, dtype=torch.float32).expand(B, W).contiguous(),
        "seq": torch.from_numpy(np.asarray(seq, np.int64)),
    }


class MotionDataModule(L.LightningDataModule):
    """Motion windows from a prepared source (``synthetic``, ``amass``, ``bvh``) for the infiller / predictor.

    Args (the ``data`` config): ``source``; ``body`` (the body config, a plain dict); ``window`` frames;
    ``seed``; ``batch_size``; ``num_workers``; ``frames_per_epoch``; ``val_windows`` / ``test_windows``;
    ``short_sequences`` (``pad`` with a frame mask, or ``skip``) and ``min_frames`` (shorter ones always
    skipped); ``occlusion`` (``enabled``, ``context``, ``min_len``, ``max_len``, ``prob``; nulls scale with
    the window); ``cache_dir``, ``rebuild``, ``pin_memory``, ``target_fps``; and the source's own keys
    (``root``, ``num_sequences``, ``fps_override``, ``joint_map``, ...).
    """

    def __init__(self, source: str = "synthetic", body: Any = None, window: int = 50, seed: int = 42,
                 batch_size: int = 64, num_workers: int = 0, frames_per_epoch: int = 20000, val_windows: int = 256,
                 test_windows: int = 256, short_sequences: str = "pad", min_frames: int = 10,
                 occlusion: Any = None, cache_dir: str = ".cache/glamr/motion", rebuild: bool = False,
                 pin_memory: bool = False, target_fps: float = 30.0, **options: Any) -> None:
        super().__init__()
        body = _plain(body) if body is not None else {"name": "skeleton"}
        occlusion = _plain(occlusion) if occlusion is not None else {}
        options = {k: _plain(v) for k, v in options.items()}
        self.save_hyperparameters(logger=False)
        from .sources import check_data_config  # settings and data folders, before anything is built

        check_data_config(dict(options, source=source, batch_size=batch_size, window=window))
        self.body_cfg = body
        self.window = int(window)
        self.seed = int(seed)
        self.batch_size = int(batch_size)
        self.num_workers = int(num_workers)
        self.frames_per_epoch = int(frames_per_epoch)
        self.val_windows, self.test_windows = int(val_windows), int(test_windows)
        self.short_sequences, self.min_frames = str(short_sequences), int(min_frames)
        self.pin_memory = bool(pin_memory)
        occ = dict(occlusion)
        self.occlusion = window_occlusion(self.window, occ.get("context"), occ.get("min_len"), occ.get("max_len"),
                                          float(occ.get("prob", 1.0))) if occ.get("enabled", True) else None
        self.source_cfg = dict(options, source=source, seed=self.seed, cache_dir=cache_dir, rebuild=bool(rebuild),
                               target_fps=float(target_fps))
        self.splits: dict[str, MotionArrays] = {}
        self.folder = None
        self._prepared = False

    # ------------------------------------------------------------------------------------------ preparation
    def prepare_data(self) -> None:
        self.folder = prepare_cache(self.source_cfg, body_cfg=self.body_cfg)
        self._prepared = True

    def setup(self, stage: str | None = None) -> None:
        if self.splits:
            return
        if not self._prepared:
            self.prepare_data()
        for split in SPLITS:
            self.splits[split] = load_split(self.folder / f"{split}.npz")
        manifest = read_manifest(self.folder)
        if manifest.get("skipped"):
            log.warning("data=%s: %d of %d file(s) were skipped as corrupt or incomplete (listed in %s)",
                        self.source_cfg["source"], len(manifest["skipped"]), manifest.get("files", 0),
                        self.folder / "manifest.json")
        if self.splits["train"].num_sequences == 0:
            raise UserError(f"data={self.source_cfg['source']}: the training split is empty "
                            f"(prepared in {self.folder}): add training sequences or check data.root")
        for name in ("val", "test"):
            if self.splits[name].num_sequences == 0:
                other = "test" if name == "val" and self.splits["test"].num_sequences else "train"
                log.warning("data: the %s split is empty; using the %s split in its place", name, other)
                self.splits[name] = self.splits[other]

    @property
    def skipped_files(self) -> list:
        return read_manifest(self.folder).get("skipped", []) if self.folder else []

    # --------------------------------------------------------------------------------------------- loaders
    def dataset(self, split: str) -> WindowDataset:
        if not self.splits:
            self.setup()
        if split == "train":
            n = max(self.frames_per_epoch // self.window, 1)
            ds = WindowDataset(self.splits["train"], self.window, self.seed, "train", self.occlusion,
                               self.short_sequences, self.min_frames, num_windows=n, random_windows=True)
        else:
            cap = self.val_windows if split == "val" else self.test_windows
            ds = WindowDataset(self.splits[split], self.window, self.seed, split, self.occlusion,
                               self.short_sequences, self.min_frames, num_windows=cap, random_windows=False)
        if len(ds.eligible) == 0:
            raise UserError(f"data: no {split} sequence has {self.window} frames (data.window) or, with "
                            f"data.short_sequences=pad, {self.min_frames} (data.min_frames)")
        if ds.num_short_skipped:
            log.info("data: %d %s sequence(s) shorter than the window skipped", ds.num_short_skipped, split)
        return ds

    def _loader(self, split: str) -> DataLoader:
        ds = self.dataset(split)
        sampler = KeySampler(len(ds), *self._replicas()) if split == "train" else None
        return DataLoader(ds, batch_size=self.batch_size, sampler=sampler, shuffle=False,
                          num_workers=self.num_workers, collate_fn=_passthrough, pin_memory=self.pin_memory,
                          persistent_workers=self.num_workers > 0, drop_last=False)

    def _replicas(self) -> tuple[int, int]:
        """``(world size, global rank)`` of the trainer (or of ``torch.distributed``); ``(1, 0)`` alone."""
        if self.trainer is not None:
            return int(self.trainer.world_size), int(self.trainer.global_rank)
        if torch.distributed.is_available() and torch.distributed.is_initialized():
            return torch.distributed.get_world_size(), torch.distributed.get_rank()
        return 1, 0

    def train_dataloader(self) -> DataLoader:
        return self._loader("train")

    def val_dataloader(self) -> DataLoader:
        return self._loader("val")

    def test_dataloader(self) -> DataLoader:
        return self._loader("test")
