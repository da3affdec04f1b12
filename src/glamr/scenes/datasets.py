"""``dataset`` config -> a folder of scene records, generated or converted once and cached.

The cache folder is ``<dataset.cache_dir>/scenes/<name>-<split>-<hash>/`` where the hash covers the
resolved dataset config, the body config and the motion-source (``data``) config, so changing any of them
regenerates; ``index.json`` (written last) marks a complete folder. ``dataset.scene_dir`` points at a ready
folder instead (nothing is generated).
"""
from __future__ import annotations

import hashlib
import json
import logging
import shutil
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
from omegaconf import DictConfig, OmegaConf

from ..config import to_plain as _plain
from ..utils.errors import MissingFileError, UserError
from ..utils.io import safe_name, write_json_atomic
from .record import FORMAT_VERSION, SceneRecord, load_scene, save_scene

__all__ = ["prepare_scenes", "load_dataset", "dataset_key", "default_motion_fn", "GENERATOR_VERSION"]

log = logging.getLogger(__name__)

#: bump when a generator, loader or the rendered split's front end changes what it writes (invalidates caches)
GENERATOR_VERSION = 10

_IGNORED_KEYS = ("cache_dir", "scene_dir", "eval_joints", "metrics")
#: (group, key) of settings added after records were cached: at 0 (off) they are left out of the hash
_ADDED_OFF_KEYS = (("estimator", "leg_swing_depth_damp"),)


def _as_config(cfg: Any) -> DictConfig:
    if isinstance(cfg, DictConfig):
        return cfg
    return OmegaConf.create(_plain(cfg))


def dataset_key(cfg_dataset: Any, body_cfg: Any = None, data_cfg: Any = None) -> str:
    """Hash (12 hex digits) of everything that changes the generated records."""
    d = {k: v for k, v in _plain(cfg_dataset).items() if k not in _IGNORED_KEYS}
    for group, key in _ADDED_OFF_KEYS:  # off: the records made before the key existed stay current
        sub = d.get(group)
        if isinstance(sub, dict) and not sub.get(key, 0.0):
            d[group] = {k: v for k, v in sub.items() if k != key}
    blob = json.dumps({"dataset": d, "body": _plain(body_cfg), "data": _plain(data_cfg),
                       "format": FORMAT_VERSION, "generator": GENERATOR_VERSION}, sort_keys=True, default=str)
    return hashlib.sha1(blob.encode()).hexdigest()[:12]


MotionFn = Callable[[int, int, int], list]


def default_motion_fn(data_cfg: Any, body: Any, fps: float = 30.0) -> MotionFn:
    """Motions for the synthetic scenes: the synthetic generator, or the ``data`` source's test split."""
    if data_cfg is None:
        try:
            from ..data.synthetic import generate_motion
        except ImportError as e:  # pragma: no cover - depends on another module being present
            raise UserError(f"the synthetic motion generator (glamr.data.synthetic) is unavailable: {e}") from None
        return lambda P, F, seed: generate_motion(num_sequences=P, num_frames=F, seed=seed, body=body, fps=fps)
    from ..data.sources import load_source

    splits = load_source(data_cfg, body, progress=False)
    pool = splits.get("test") or next((v for v in splits.values() if v), [])
    if not pool:
        raise UserError("the data source gave no motion sequences for the synthetic scenes")

    def fn(P: int, F: int, seed: int) -> list:
        rng = np.random.default_rng(seed)
        out = []
        for k in rng.choice(len(pool), size=P, replace=len(pool) < P):
            m = pool[int(k)]
            if m.num_frames > F:
                s = int(rng.integers(0, m.num_frames - F + 1))
                m = m.slice(s, s + F)
            out.append(m)
        return out

    return fn


def _check_values(cfg: DictConfig) -> None:
    """The dataset values that no generator can use, each named with what to set (before anything is built)."""
    for key in ("fps", "source_fps"):
        v = cfg.get(key)
        if v is not None and not (float(v) > 0 and np.isfinite(float(v))):
            raise UserError(f"dataset.{key}={v}: set a positive frame rate (frames per second)")
    fov = cfg.get("fov_deg")
    if fov is not None and not 0.0 < float(fov) < 180.0:
        raise UserError(f"dataset.fov_deg={fov}: set the camera's horizontal field of view in degrees, in (0, 180)")
    n = cfg.get("num_sequences")
    if n is not None and int(n) < 1:
        raise UserError(f"dataset.num_sequences={n}: set how many scenes to generate, a whole number >= 1")
    size = cfg.get("image_size")
    if size is not None and (len(size) != 2 or min(int(v) for v in size) <= 0):
        raise UserError(f"dataset.image_size={list(size)}: set [width, height] in pixels, both positive")


def _scene_folder(cfg: DictConfig, body_cfg: Any, data_cfg: Any) -> Path:
    """Where the dataset's scene files are cached (one folder per dataset, split and settings)."""
    key = dataset_key(cfg, body_cfg, data_cfg)
    return Path(cfg.cache_dir) / "scenes" / f"{cfg.name}-{cfg.get('split', 'test')}-{key}"


def check_dataset(cfg_dataset: Any, body_cfg: Any = None, data_cfg: Any = None) -> None:
    """The dataset's settings and, for a real dataset not converted yet, its folder: one line naming the key
    (run before networks or bodies are built)."""
    cfg = _as_config(cfg_dataset)
    if cfg.get("scene_dir"):
        return
    _check_values(cfg)
    if cfg.name not in ("3dpw", "h36m", "dynamic_h36m"):
        return
    if (_scene_folder(cfg, body_cfg, data_cfg) / "index.json").is_file():
        return  # converted before: the scene files are used
    root = cfg.get("root")
    if root in (None, "", "???") or not Path(str(root)).expanduser().is_dir():
        if cfg.name == "3dpw":
            from .pw3d import DOWNLOAD
        else:
            from .h36m import DOWNLOAD
        raise MissingFileError(root, "dataset.root", DOWNLOAD)


def _build(cfg: DictConfig, body_cfg: Any, data_cfg: Any, motion_fn: MotionFn | None) -> list[SceneRecord]:
    from ..body import build_body_model

    body = build_body_model(body_cfg)
    name = cfg.name
    if name == "synthetic":
        from .synthetic import generate_synthetic

        return generate_synthetic(cfg, body, motion_fn or default_motion_fn(data_cfg, body, cfg.fps))
    if name == "rendered":
        from .rendered import generate_rendered

        return generate_rendered(cfg, body, motion_fn or default_motion_fn(data_cfg, body, cfg.fps), body_cfg,
                                 data_cfg)
    if name == "3dpw":
        from .pw3d import load_3dpw

        return load_3dpw(cfg, body)
    if name in ("h36m", "dynamic_h36m"):
        from .h36m import load_h36m

        return load_h36m(cfg, body, dynamic=name == "dynamic_h36m")
    raise UserError(f"dataset.name={name!r}: choose synthetic, rendered, 3dpw, h36m or dynamic_h36m")


def prepare_scenes(
    cfg_dataset: Any, body_cfg: Any = None, data_cfg: Any = None, motion_fn: MotionFn | None = None,
    force: bool = False,
) -> Path:
    """The folder of scene files for ``cfg_dataset`` (generating / converting them on first use)."""
    cfg = _as_config(cfg_dataset)
    if cfg.get("scene_dir"):
        d = Path(cfg.scene_dir)
        if not d.is_dir() or not any(d.glob("*.npz")):
            raise MissingFileError(d, "dataset.scene_dir", "a folder of scene .npz files (or null to generate)")
        return d
    _check_values(cfg)
    key = dataset_key(cfg, body_cfg, data_cfg)
    out = _scene_folder(cfg, body_cfg, data_cfg)
    index = out / "index.json"
    if index.is_file() and not force:
        return out
    if out.exists():
        shutil.rmtree(out)
    t0 = time.perf_counter()
    scenes = _build(cfg, body_cfg, data_cfg, motion_fn)
    for sc in scenes:
        save_scene(sc, out / f"{safe_name(sc.name)}.npz")  # a name from data is never a path
    from .summary import format_summary, split_summary

    # what a generated split looks like (distances, sizes, visibility; python -m glamr.scenes.summary DIR)
    summary = split_summary(scenes) if cfg.name in ("synthetic", "rendered") else None
    write_json_atomic(index, {"dataset": _plain(cfg), "body": _plain(body_cfg), "data": _plain(data_cfg),
                              "sequences": [s.name for s in scenes], "key": key,
                              "seconds": round(time.perf_counter() - t0, 3), "summary": summary})
    log.info("wrote %d scenes to %s in %.1f s%s", len(scenes), out, time.perf_counter() - t0,
             "" if summary is None else "\n" + format_summary(summary))
    return out


def load_dataset(cfg_dataset: Any, body_cfg: Any = None, data_cfg: Any = None, motion_fn: MotionFn | None = None
                 ) -> list[SceneRecord]:
    """Every scene record of the dataset, in the index's order."""
    folder = prepare_scenes(cfg_dataset, body_cfg, data_cfg, motion_fn)
    index = folder / "index.json"
    if index.is_file():
        names = json.loads(index.read_text())["sequences"]
        scenes = [load_scene(folder / f"{safe_name(n)}.npz") for n in names]
    else:
        scenes = [load_scene(p) for p in sorted(folder.glob("*.npz"))]
    for note in dict.fromkeys(n for sc in scenes for n in sc.meta.get("notes", []) if "SIMULATED" in n):
        log.warning("%s", note)  # on the console as well as in the metrics report
    return scenes
