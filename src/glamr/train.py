"""Training entry point: ``python train.py model=infiller|traj_pred [data=...] [experiment=...]``.

Builds the data module, the LightningModule, loggers and callbacks from the composed config, fits, tests,
and returns the monitored metric (for sweepers). The resolved config is saved in the run folder.
"""
from __future__ import annotations

import logging
import math
import shutil
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

from .config import config_dir, register_configs
from .utils.errors import UserError, report_user_errors
from .utils.io import write_json_atomic, write_text_atomic

log = logging.getLogger(__name__)

register_configs()


def instantiate(node: Any, **kwargs: Any) -> Any:
    """``hydra.utils.instantiate`` that lets a :class:`UserError` through as itself (one line, exit 2); a
    component whose optional package is missing (logger=tensorboard without tensorboard) is one too."""
    from hydra.errors import InstantiationException

    try:
        return hydra.utils.instantiate(node, **kwargs)
    except InstantiationException as e:
        if isinstance(e.__cause__, UserError):
            raise e.__cause__ from None
        if isinstance(e.__cause__, ModuleNotFoundError):
            why = str(e.__cause__).strip().splitlines()[0] if str(e.__cause__).strip() else "a package is missing"
            raise UserError(f"{node.get('_target_', 'a component')} cannot start: {why}; install it or choose "
                            f"another option of that config group") from None
        raise


def instantiate_list(cfg: DictConfig | None) -> list[Any]:
    """Instantiate every ``_target_`` entry of a mapping (callbacks, loggers)."""
    out: list[Any] = []
    if not cfg:
        return out
    for _, node in cfg.items():
        if isinstance(node, DictConfig) and "_target_" in node:
            out.append(instantiate(node))
    return out


def save_resolved_config(cfg: DictConfig, output_dir: str | Path) -> Path:
    path = Path(output_dir) / "config.yaml"
    write_text_atomic(path, OmegaConf.to_yaml(cfg, resolve=True))
    return path


def is_multirun() -> bool:
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    return HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN


def train(cfg: DictConfig) -> dict[str, float]:
    """Fit (and test) from a composed config; returns the logged metrics as floats.

    ``ckpt_path`` resumes a fit (``train=true``) or names the network to score (``train=false``, which
    needs it); either way the checkpoint is read without running code and its model settings must be the
    config's (else one line names the differing keys and the command that matches the checkpoint).
    """
    import lightning as L
    import torch

    from .utils.checkpoint import FREE_KEYS, check_model_config, check_weights, read_checkpoint, safe_loading
    from .utils.logs import tame_lightning_logging

    tame_lightning_logging()
    ckpt = cfg.get("ckpt_path")
    if not cfg.train and cfg.test and not ckpt:
        raise UserError("train=false tests a trained network: set ckpt_path=... to its checkpoint "
                        "(a run's checkpoints/best-*.ckpt or last.ckpt)")
    saved = read_checkpoint(ckpt) if ckpt else None
    if saved is not None:
        scoring = not cfg.train
        check_model_config(saved, ckpt, cfg.model, what="score" if scoring else "resume",
                           current_overrides=_overrides(), extra=["train=false"] if scoring else None,
                           free=(*FREE_KEYS, *_SCORING_FREE_EXTRA) if scoring else FREE_KEYS)
    L.seed_everything(cfg.seed, workers=True, verbose=False)
    torch.set_float32_matmul_precision("high")
    out_dir = Path(cfg.paths.output_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    save_resolved_config(cfg, out_dir)

    datamodule = instantiate(cfg.data, _recursive_=False)
    model = instantiate(cfg.model, _recursive_=False)
    if saved is not None:
        check_weights(saved, ckpt, model)
        del saved
    loggers = instantiate_list(cfg.get("logger"))
    callbacks = instantiate_list(cfg.get("callbacks"))
    trainer = instantiate(cfg.trainer, logger=loggers or False, callbacks=callbacks)

    metrics: dict[str, float] = {}
    scored = None
    try:
        with safe_loading():
            if cfg.train:
                trainer.fit(model=model, datamodule=datamodule, ckpt_path=ckpt, weights_only=True)
                metrics.update(_floats(trainer.callback_metrics))
            if cfg.test and not trainer.fast_dev_run:
                scored = _best_checkpoint(trainer) if cfg.train else str(ckpt)
                # the test's random draws (the loss's posterior sample) start from the seed, so a checkpoint
                # scores the same in the run that trained it and in a later train=false run
                L.seed_everything(cfg.seed, workers=True, verbose=False)
                trainer.test(model=model, datamodule=datamodule, ckpt_path=scored, weights_only=True)
                metrics.update(_floats(trainer.callback_metrics))
                metrics.update(_per_source_metrics(trainer, model, datamodule, scored))
        # a train=false run trains nothing: the best path Lightning restored from the scored file is not its own
        best = _best_checkpoint(trainer) if cfg.train else None
        if trainer.is_global_zero:  # under DDP (strategy=ddp, Slurm) every rank runs this: one writes
            if best and cfg.get("export_ckpt"):
                dst = Path(cfg.export_ckpt)
                dst.parent.mkdir(parents=True, exist_ok=True)
                tmp = dst.with_suffix(".tmp")
                shutil.copyfile(best, tmp)
                tmp.replace(dst)
                log.info("exported %s -> %s", best, dst)
            summary = {"metrics": metrics, "best_ckpt": best, "tested_ckpt": scored, "output_dir": str(out_dir),
                       "overrides": _overrides()}
            write_json_atomic(out_dir / "metrics.json", summary)
    finally:
        for lg in loggers:
            _close_logger(lg)
    return metrics


# model settings that may differ from the checkpoint's: when resuming, the evaluation-only ones
# (glamr.utils.checkpoint.FREE_KEYS); when scoring, these and the optimizer, which a test never uses
_SCORING_FREE_EXTRA = ("optimizer",)


def _per_source_metrics(trainer: Any, model: Any, datamodule: Any, scored: str | None) -> dict[str, float]:
    """``test/<member>/<metric>`` for each member of a ``data=mix`` (none for one source or a narrowed test)."""
    from .data.mix import MixDataModule, test_per_source

    if not isinstance(datamodule, MixDataModule) or datamodule.test_source is not None:
        return {}
    per = test_per_source(trainer, model, datamodule, ckpt_path=scored, weights_only=True)
    return {k.replace("test/", f"test/{name}/", 1): v for name, row in per.items() for k, v in row.items()}


def _overrides() -> list[str]:
    from hydra.core.hydra_config import HydraConfig

    return list(HydraConfig.get().overrides.task) if HydraConfig.initialized() else []


def _best_checkpoint(trainer: Any) -> str | None:
    cb = getattr(trainer, "checkpoint_callback", None)
    if cb is None:
        return None
    for path in (getattr(cb, "best_model_path", ""), getattr(cb, "last_model_path", "")):
        if path and Path(path).is_file():
            return path
    return None


def _floats(d: Any) -> dict[str, float]:
    out = {}
    for k, v in dict(d).items():
        try:
            out[k] = float(v)
        except (TypeError, ValueError):
            continue
    return out


def _close_logger(lg: Any) -> None:
    try:
        lg.finalize("success")
    except Exception:  # noqa: BLE001 - closing must never mask the real error
        pass
    if type(lg).__name__ == "WandbLogger":
        try:
            import wandb

            if wandb.run is not None:
                wandb.finish()
        except Exception:  # noqa: BLE001
            pass


@report_user_errors
def run(cfg: DictConfig) -> float | None:
    try:
        metrics = train(cfg)
    except Exception as e:
        if not is_multirun():
            raise
        # one failed run must not stop the sweep: log it and hand the sweeper a NaN
        if isinstance(e, UserError):
            log.error("run failed (the sweep goes on): %s", e)
        else:
            log.exception("run failed; the sweep goes on")
        return math.nan
    monitor = cfg.model.get("monitor")
    return metrics.get(monitor) if monitor else None


@hydra.main(version_base="1.3", config_path=config_dir(), config_name="train")
def main(cfg: DictConfig) -> float | None:
    return run(cfg)


if __name__ == "__main__":
    main()
