"""Prepare (cache) a motion source: ``python -m glamr.data.prepare data=synthetic|amass|bvh|mix data.root=...``.

Reads every file of the source (progress bar), resamples to 30 fps, computes body-model joints and writes
one file per split (see :mod:`glamr.data.cache`); does nothing when the cache is newer than its sources.
"""
from __future__ import annotations

import logging

import hydra
from omegaconf import DictConfig, OmegaConf

from ..config import config_dir, register_configs
from ..utils.errors import report_user_errors

log = logging.getLogger(__name__)

register_configs()


@report_user_errors
def run(cfg: DictConfig) -> str:
    from .cache import prepare_cache, read_manifest
    from .sources import check_data_config

    data = OmegaConf.to_container(cfg.data, resolve=True)
    body_cfg = data.pop("body", None)
    check_data_config(data)
    folder = prepare_cache(data, body_cfg=body_cfg, force=bool(data.get("rebuild", False)))
    manifest = read_manifest(folder)
    counts = ", ".join(f"{k}: {v['sequences']} sequences / {v['frames']} frames" for k, v in manifest["counts"].items())
    dropped = sum(int(d[1]) for d in manifest.get("dropped", []))
    print(f"prepared {data['source']} in {folder} ({counts}; {len(manifest.get('skipped', []))} file(s) skipped, "
          f"{dropped} bad frame(s) dropped)")
    return str(folder)


@hydra.main(version_base="1.3", config_path=config_dir(), config_name="prepare")
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
