"""Motion sources behind one loader: ``load_source(cfg, body) -> {split: [MotionSequence]}``.

``cfg`` is a ``data`` config (``source: synthetic | amass | bvh | mix`` plus that source's keys). Bad files
are skipped with one warning each naming the file and the reason (an unknown joint naming, a broken
header, ...), bad frames (non-finite values) are cut out with a count; the :class:`LoadReport` records
both, and a source that yields no usable sequence raises :class:`~glamr.utils.errors.UserError` naming the
first reason. :func:`check_data_config` validates the settings and data paths before anything is built.
"""
from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import torch
from tqdm.auto import tqdm

from ..config import to_plain as _plain
from ..utils.errors import MissingFileError, UserError
from .amass import BadFile, amass_split, find_amass_files, read_amass_npz, stable_fraction
from .record import MotionSequence
from .resample import resample_sequence, split_finite, torch_threads

log = logging.getLogger(__name__)

__all__ = ["LoadReport", "load_source", "source_files", "SPLITS", "SOURCES"]

SPLITS = ("train", "val", "test")
SOURCES = ("synthetic", "amass", "bvh", "mix")
AMASS_URL = "https://amass.is.tue.mpg.de/"
_ROOT_WHAT = {"amass": f"a folder of AMASS .npz files (<root>/<Subset>/<subject>/<seq>_poses.npz; download the "
                       f"SMPL+H body data from {AMASS_URL} after registering)",
              "bvh": "a folder of .bvh files (e.g. from the CMU motion capture database)"}


@dataclass
class LoadReport:
    """What a load read and skipped."""

    files: int = 0
    skipped: list[tuple[str, str]] = field(default_factory=list)  # (file, reason)
    dropped: list[tuple[str, int, str]] = field(default_factory=list)  # (file, frames, reason)

    @property
    def frames_dropped(self) -> int:
        return sum(n for _, n, _ in self.dropped)

    def drop(self, path: Any, frames: int, why: str) -> None:
        log.warning("%s: %d bad frame(s) dropped (%s); the rest of the file is kept", path, frames, why)
        self.dropped.append((str(path), int(frames), why))

    def skip(self, path: Any, key: str, why: str) -> None:
        msg = f"{path}: {('key ' + repr(key) + ': ') if key else ''}{why}; skipped"
        log.warning(msg)  # once, on the console through the application's logging
        self.skipped.append((str(path), f"{key}: {why}" if key else why))


_NO_DEFAULT = object()


def _schema_default(source: Any, key: str) -> Any:
    """The typed schema's default of ``key`` for a ``data.source`` (None where the schema has no such key)."""
    from ..config.data import AMASSDataConfig, BVHDataConfig, DataConfig, MixDataConfig, SyntheticDataConfig

    schema = {"synthetic": SyntheticDataConfig, "amass": AMASSDataConfig, "bvh": BVHDataConfig,
              "mix": MixDataConfig}.get(str(source), DataConfig)
    f = schema.__dataclass_fields__.get(key)
    if f is None:
        return None
    value = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
    return None if value == "???" else value


def _get(cfg: Any, key: str, default: Any = _NO_DEFAULT) -> Any:
    """``cfg[key]``; a key the config (e.g. a ``data=mix`` member) leaves out takes the schema's default."""
    present = key in cfg if hasattr(cfg, "keys") else hasattr(cfg, key)
    if present:
        return cfg[key] if hasattr(cfg, "keys") else getattr(cfg, key)
    if default is not _NO_DEFAULT:
        return default
    return _schema_default(_get(cfg, "source", "synthetic") if key != "source" else "synthetic", key)


def _root(cfg: Any, what: str, key: str = "data.root") -> Path:
    root = _get(cfg, "root")
    if root in (None, "", "???"):
        raise UserError(f"{key} is not set: set {key}=... to {what}")
    p = Path(str(root)).expanduser()
    if not p.is_dir():
        raise MissingFileError(p, key, what)
    return p


def check_data_config(cfg: Any, prefix: str = "data") -> None:
    """One-line :class:`UserError` for a bad ``data`` setting or a missing data folder, before anything is built."""
    source = _get(cfg, "source")
    if source not in SOURCES:
        raise UserError(f"{prefix}.source={source!r}: choose one of {', '.join(SOURCES)}")
    for key in ("batch_size", "window"):
        v = _get(cfg, key)
        if v is not None and (not isinstance(v, int) or isinstance(v, bool) or v < 1):
            raise UserError(f"{prefix}.{key}={v!r}: must be a whole number >= 1")
    if source in _ROOT_WHAT:
        _root(cfg, _ROOT_WHAT[source], f"{prefix}.root")
    if source == "bvh":
        from .bvh import check_fps_override, unit_scale_of
        from .bvh_presets import check_joint_map

        try:
            check_fps_override(_plain(_get(cfg, "fps_override")))
            check_joint_map(_plain(_get(cfg, "joint_map")))
            if _get(cfg, "unit_scale") not in (None, "auto"):
                unit_scale_of(_get(cfg, "unit_scale"), None)
            if _get(cfg, "up_axis") not in ("y", "z"):
                raise UserError(f"data.up_axis={_get(cfg, 'up_axis')!r}: choose y or z")
        except UserError as e:
            raise UserError(str(e).replace("data.", f"{prefix}.", 1)) from None
    if source == "mix":
        from .mix import mix_members

        for name, member in mix_members(cfg).items():
            check_data_config(member, f"{prefix}.sources.{name}")


def source_files(cfg: Any) -> list[Path]:
    """The files a source reads (empty for ``synthetic``), for cache fingerprints."""
    source = _get(cfg, "source")
    if source == "amass":
        return find_amass_files(_root(cfg, _ROOT_WHAT["amass"]))
    if source == "bvh":
        return sorted(_root(cfg, _ROOT_WHAT["bvh"]).rglob("*.bvh"))
    if source == "mix":
        from .mix import mix_members

        return [f for m in mix_members(cfg).values() for f in source_files(m)]
    return []


def _holdout(names: list[str], fractions: dict[str, float]) -> dict[str, str]:
    """Stable assignment of names to hold-out splits: ``ceil(f * N)`` each (>= 1 when f > 0 and N >= 3)."""
    order = sorted(names, key=lambda n: (stable_fraction(n), n))
    out, i = {}, 0
    for split, f in fractions.items():
        k = math.ceil(f * len(names)) if f > 0 else 0
        if f > 0 and len(names) >= 3:
            k = max(k, 1)
        k = min(k, max(len(names) - i - 1, 0))
        for n in order[i:i + k]:
            out[n] = split
        i += k
    return out


def load_source(cfg: Any, body: torch.nn.Module, report: LoadReport | None = None,
                progress: bool = True) -> dict[str, list[MotionSequence]]:
    """All sequences of a source by split (``train``, ``val``, ``test``), at ``cfg.target_fps`` (30)."""
    report = report if report is not None else LoadReport()
    source = _get(cfg, "source")
    if source == "mix":
        from .mix import load_mix

        return load_mix(cfg, body, report, progress)
    loaders: dict[str, Callable[..., dict[str, list[MotionSequence]]]] = {
        "synthetic": _load_synthetic, "amass": _load_amass, "bvh": _load_bvh}
    if source not in loaders:
        raise UserError(f"data.source={source!r}: choose one of {', '.join(SOURCES)}")
    with torch_threads(1):
        splits = loaders[source](cfg, body, report, progress)
    total = sum(len(v) for v in splits.values())
    if report.skipped:
        log.warning("%s: %d of %d file(s) skipped (see the warnings above)", source, len(report.skipped), report.files)
    if total == 0:
        first = f"; first: {report.skipped[0][0]}: {report.skipped[0][1]}" if report.skipped else ""
        raise UserError(f"data={source}: no usable motion sequence"
                        + (f" in {_get(cfg, 'root')} ({report.files} file(s) read, {len(report.skipped)} skipped"
                           f"{first})" if source != "synthetic" else "")
                        + ": check data.root and the warnings above")
    log.info("%s: %s", source, ", ".join(f"{k} {len(v)} sequences" for k, v in splits.items()))
    return splits


def _load_synthetic(cfg: Any, body: torch.nn.Module, report: LoadReport, progress: bool) -> dict[str, list]:
    from .synthetic import generate_motion

    n = int(_get(cfg, "num_sequences"))
    frames = _get(cfg, "num_frames")
    frames = int(frames) if isinstance(frames, (int, float, str)) else tuple(int(x) for x in frames)
    seed = int(_get(cfg, "seed"))
    n_test = math.ceil(float(_get(cfg, "test_fraction")) * n)
    n_val = math.ceil(float(_get(cfg, "val_fraction")) * n)
    n_train = max(n - n_val - n_test, 1)
    seqs = []
    for i in tqdm(range(n_train + n_val + n_test), desc="synthetic", disable=not progress, leave=False):
        seqs += generate_motion(1, frames, seed=seed, body=body, start_index=i)
    fps = float(_get(cfg, "target_fps"))
    seqs = [resample_sequence(s, fps) for s in seqs]
    return {"train": seqs[:n_train], "val": seqs[n_train:n_train + n_val], "test": seqs[n_train + n_val:]}


def _load_amass(cfg: Any, body: torch.nn.Module, report: LoadReport, progress: bool) -> dict[str, list]:
    root = _root(cfg, _ROOT_WHAT["amass"])
    files = find_amass_files(root)
    report.files = len(files)
    if not files:
        raise UserError(f"{root}: no .npz file found: set data.root=... to a folder of AMASS .npz files")
    test_subsets = list(_get(cfg, "test_subsets") or [])
    val_subsets = list(_get(cfg, "val_subsets") or [])
    val_fraction = float(_get(cfg, "val_fraction"))
    fps = float(_get(cfg, "target_fps"))
    up_axis = str(_get(cfg, "up_axis"))
    out: dict[str, list[MotionSequence]] = {s: [] for s in SPLITS}
    for path in tqdm(files, desc="amass", disable=not progress, leave=False):
        rel = path.relative_to(root)
        name = rel.with_suffix("").as_posix()
        try:
            pieces = read_amass_npz(path, name, fps)
        except BadFile as e:
            report.skip(e.path, e.key, e.why)
            continue
        bad = sum(int(p.meta.get("dropped_frames", 0)) for p in pieces[:1])
        if bad:
            report.drop(path, bad, "non-finite poses / trans")
        if up_axis == "y":
            from .bvh import Y_UP_TO_Z_UP
            from .resample import rotate_world

            rest0 = body.rest_joints(None if not body.num_betas else torch.zeros(body.num_betas))[..., 0, :]
            pieces = [rotate_world(p, Y_UP_TO_Z_UP, rest0.double().numpy()) for p in pieces]
        out[amass_split(rel, test_subsets, val_subsets, val_fraction)].extend(pieces)
    if not out["val"] and val_fraction > 0 and len(out["train"]) >= 2:  # tiny roots: hold one out
        out["val"].append(out["train"].pop(min(range(len(out["train"])),
                                                key=lambda i: stable_fraction(out["train"][i].name))))
    return out


def _load_bvh(cfg: Any, body: torch.nn.Module, report: LoadReport, progress: bool) -> dict[str, list]:
    from .bvh import load_bvh

    root = _root(cfg, _ROOT_WHAT["bvh"])
    files = sorted(root.rglob("*.bvh"))
    report.files = len(files)
    if not files:
        raise UserError(f"{root}: no .bvh file found: set data.root=... to a folder of .bvh files")
    fps = float(_get(cfg, "target_fps"))
    seqs = []
    for path in tqdm(files, desc="bvh", disable=not progress, leave=False):
        name = path.relative_to(root).with_suffix("").as_posix()
        try:
            seq = load_bvh(path, body, joint_map=_plain(_get(cfg, "joint_map")),
                           unit_scale=_get(cfg, "unit_scale"), up_axis=str(_get(cfg, "up_axis")),
                           fps_override=_plain(_get(cfg, "fps_override")), name=name)
        except (ValueError, OSError, UnicodeError) as e:
            report.skip(path, "", str(e).replace(f"{path}: ", ""))
            continue
        if seq.meta.get("dropped_frames"):
            report.drop(path, seq.meta["dropped_frames"], "non-finite channel values")
        for piece in split_finite(seq):
            seqs.append(resample_sequence(piece, fps))
    assign = _holdout(sorted({s.name.split("#")[0] for s in seqs}), {"test": float(_get(cfg, "test_fraction")),
                                               "val": float(_get(cfg, "val_fraction"))})
    out: dict[str, list[MotionSequence]] = {s: [] for s in SPLITS}
    for s in seqs:
        out[assign.get(s.name.split("#")[0], "train")].append(s)
    return out

