"""``data=mix``: several motion sources behind one data module, each with a sampling weight.

``data.sources`` is a list of source configs (``source: synthetic | amass | bvh`` and that source's keys,
defaults from its schema) with ``weight`` and a ``name`` (default: the source, numbered when repeated).
Every member is loaded by its own loader (resampled to ``data.target_fps``, 30), keeps its own held-out clips (its ``val`` / ``test`` rule), and its sequences are
named ``<member>/<sequence>``. Training windows come from member ``i`` with probability
``weight_i / sum(weights)`` (within a member, in proportion to sequence length). :class:`MixDataModule`
tests one member at a time (``test_source``), and :func:`test_per_source` reports metrics per member.
"""
from __future__ import annotations

import dataclasses
import logging
from typing import Any

import numpy as np
import torch

from ..config import to_plain as _plain
from ..utils.errors import UserError
from .datamodule import MotionDataModule, WindowDataset

log = logging.getLogger(__name__)

__all__ = ["mix_members", "load_mix", "subset_by_source", "source_of", "MixDataModule", "test_per_source"]

_INHERITED = ("target_fps", "seed")


def _schema(source: str) -> dict[str, Any]:
    from ..config.data import AMASSDataConfig, BVHDataConfig, SyntheticDataConfig

    cls = {"synthetic": SyntheticDataConfig, "amass": AMASSDataConfig, "bvh": BVHDataConfig}.get(source)
    if cls is None:
        raise UserError(f"data.sources: source={source!r}: a mix member is synthetic, amass or bvh")
    return {f.name: (f.default if f.default is not dataclasses.MISSING else f.default_factory())  # type: ignore[misc]
            for f in dataclasses.fields(cls) if f.name not in ("_target_", "body", "occlusion")}


def mix_members(cfg: Any) -> dict[str, dict[str, Any]]:
    """``{name: full source config with weight}`` of a ``data=mix`` config, in list order (schema defaults filled in)."""
    get = cfg.get if hasattr(cfg, "get") else lambda k, d=None: getattr(cfg, k, d)
    sources = _plain(get("sources"))
    if not isinstance(sources, list) or not sources:
        raise UserError("data.sources: give a list of {source: synthetic|amass|bvh, weight: w, ...}, e.g. "
                        "data.sources='[{source: synthetic}, {name: cmu, source: bvh, root: /data/cmu, weight: 2}]'")
    out: dict[str, dict[str, Any]] = {}
    for i, member in enumerate(sources):
        if not isinstance(member, dict) or "source" not in member:
            raise UserError(f"data.sources[{i}]: give {{source: synthetic|amass|bvh, weight: w, ...}}")
        name = str(member.get("name") or member["source"])
        if name in out:
            name = f"{name}{i}"
        if "/" in name:
            raise UserError(f"data.sources[{i}].name={name!r}: a member name cannot hold '/'")
        full = _schema(member["source"])
        full.update({k: get(k) for k in _INHERITED if get(k) is not None})
        full.update({k: v for k, v in member.items() if k != "name"})
        w = full.get("weight", 1.0)
        if not isinstance(w, (int, float)) or isinstance(w, bool) or not w > 0:
            raise UserError(f"data.sources.{name}.weight={w!r}: must be a number > 0")
        full["weight"] = float(w)
        out[str(name)] = full
    return out


def load_mix(cfg: Any, body: torch.nn.Module, report: Any, progress: bool = True) -> dict[str, list]:
    """Every member's splits, names prefixed ``<member>/``, with ``meta["sample_weight"]`` on train sequences."""
    from .sources import SPLITS, LoadReport, load_source

    members = mix_members(cfg)
    out: dict[str, list] = {s: [] for s in SPLITS}
    for name, member in members.items():
        sub = LoadReport()
        try:
            splits = load_source(member, body, sub, progress=progress)
        except UserError as e:
            raise UserError(f"data.sources.{name}: {e}") from None
        report.files += sub.files
        report.skipped += [(f, f"{name}: {why}") for f, why in sub.skipped]
        report.dropped += sub.dropped
        frames = sum(s.num_frames for s in splits["train"]) or 1
        for split, seqs in splits.items():
            for s in seqs:
                s.name = f"{name}/{s.name}"
                s.meta = dict(s.meta, mix_source=name, sample_weight=member["weight"] / frames)
                out[split].append(s)
        log.info("mix member %s (weight %g): %s", name, member["weight"],
                 ", ".join(f"{k} {len(v)}" for k, v in splits.items()))
    return out


def source_of(names: np.ndarray) -> np.ndarray:
    """Member name of every sequence name ``<member>/<sequence>``."""
    return np.asarray([str(n).split("/", 1)[0] for n in names])


def subset_by_source(arrays: Any, source: str) -> Any:
    """The sequences of one mix member in a split (a new :class:`~glamr.data.cache.MotionArrays`)."""
    from .cache import MotionArrays

    keep = np.flatnonzero(source_of(arrays.names) == source)
    idx = np.concatenate([np.arange(arrays.offsets[s], arrays.offsets[s + 1]) for s in keep]) if len(keep) else \
        np.zeros(0, np.int64)
    lengths = np.diff(arrays.offsets)[keep]
    frame_keys = ("root_orient", "body_pose", "trans", "joints", "joints_local")
    return MotionArrays(**{k: getattr(arrays, k)[idx] for k in frame_keys}, betas=arrays.betas[keep],
                        offsets=np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64), names=arrays.names[keep],
                        genders=arrays.genders[keep], fps=arrays.fps, weights=arrays.weights[keep])


class MixDataModule(MotionDataModule):
    """:class:`MotionDataModule` over ``data=mix``; ``test_source`` (a member name or None) narrows the test split."""

    def __init__(self, *args: Any, test_source: str | None = None, **kwargs: Any) -> None:
        # plain containers only: the checkpoint keeps these as hyper-parameters and is read with weights_only
        kwargs = {k: _plain(v) for k, v in kwargs.items()}
        super().__init__(*args, **kwargs)
        self.test_source = test_source
        self.members = list(mix_members(self.source_cfg))

    def dataset(self, split: str) -> WindowDataset:
        if split != "test" or self.test_source is None:
            return super().dataset(split)
        if self.test_source not in self.members:
            raise UserError(f"test_source={self.test_source!r}: not a member of data.sources ({', '.join(self.members)})")
        if not self.splits:
            self.setup()
        full = self.splits["test"]
        self.splits["test"] = subset_by_source(full, self.test_source)
        try:
            return super().dataset(split)
        finally:
            self.splits["test"] = full


def test_per_source(trainer: Any, model: Any, datamodule: MixDataModule, **test_kwargs: Any) -> dict[str, dict]:
    """Run ``trainer.test`` once per mix member; ``{member: {metric: value}}`` (also logged)."""
    results: dict[str, dict] = {}
    for name in datamodule.members:
        datamodule.test_source = name
        rows = trainer.test(model=model, datamodule=datamodule, **test_kwargs)
        results[name] = {k: float(v) for k, v in (rows[0] if rows else {}).items()}
        log.info("test on %s: %s", name, ", ".join(f"{k}={v:.2f}" for k, v in results[name].items()))
    datamodule.test_source = None
    return results
