"""glamr's checkpoints: read without running code, checked against the config, and a true ``last.ckpt``.

* :func:`read_checkpoint` loads a file with ``torch.load(weights_only=True)``: tensors, numbers, strings,
  lists and dicts only, plus the globals in :data:`SAFE_GLOBALS`. A file that names any other Python object
  (a pickled ``__reduce__`` payload, a whole pickled module) is refused with one line saying which object.
* :func:`model_differences` / :func:`check_model_config` compare a checkpoint's hyper-parameters with the
  composed ``model`` config, so a resume or a scoring run with the wrong ``model=`` / ``experiment=`` stops
  with the differing keys and the command that matches the checkpoint.
* :func:`load_module` rebuilds a LightningModule from a checkpoint (its hyper-parameters are its
  constructor's arguments) and loads its weights strictly.
* :class:`ModelCheckpoint` writes ``last.ckpt`` after every epoch's validation, improving or not.
"""
from __future__ import annotations

import contextlib
import inspect
import pickle
import re
import shlex
from pathlib import Path
from typing import Any, Iterator

from .errors import UserError

__all__ = [
    "FREE_KEYS", "SAFE_GLOBALS", "ModelCheckpoint", "check_model_config", "check_weights", "load_module", "model_differences",
    "read_checkpoint", "safe_loading",
]

# Python objects a glamr checkpoint may name besides tensors and builtins. Lightning writes its state
# (loops, callbacks, optimizer states, hyper-parameters) as dicts, lists, numbers, strings and tensors, and
# glamr's modules keep their hyper-parameters as plain values, so nothing else is needed today. A config
# node saved as an OmegaConf object would need ``omegaconf`` classes here; glamr stores plain dicts instead.
SAFE_GLOBALS: tuple[Any, ...] = ()

# Settings that only steer evaluation or bookkeeping: they may differ between a checkpoint and the run that
# resumes or scores it.
FREE_KEYS = ("num_samples", "monitor", "sweep_metrics")

_MISSING = object()

# override prefixes that never change the network, kept from the command that was refused
_CARRY = ("trainer", "logger", "callbacks", "paths.", "seed=", "tags=", "task_name=", "test=")


@contextlib.contextmanager
def safe_loading() -> Iterator[None]:
    """Within the block, ``torch.load(weights_only=True)`` also accepts :data:`SAFE_GLOBALS`."""
    import torch

    with torch.serialization.safe_globals(list(SAFE_GLOBALS)):
        yield


def read_checkpoint(path: str | Path, key: str = "ckpt_path") -> dict[str, Any]:
    """The checkpoint dict at ``path``; a :class:`UserError` (one line naming ``key``) if it cannot be used."""
    import torch

    path = Path(str(path))
    if not path.is_file():
        raise UserError(f"{path} not found: set {key}=... to a glamr checkpoint (a run's checkpoints/last.ckpt)")
    try:
        with safe_loading():
            ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        found = re.search(r"GLOBAL ([\w.]+)", str(e))
        what = f"the Python object {found.group(1)}" if found else "Python objects beyond tensors and plain values"
        raise UserError(f"{path}: refused, it names {what}, which would run code when loaded (glamr's checkpoints "
                        f"hold only tensors and plain values); set {key}=... to a checkpoint that glamr's "
                        f"training wrote") from None
    except Exception as e:  # noqa: BLE001 - a truncated or foreign file is the user's to fix
        reason = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise UserError(f"{path}: not a readable checkpoint (corrupt or truncated: {reason}); set {key}=... to a "
                        f"run's checkpoints/last.ckpt or retrain") from None
    if not isinstance(ckpt, dict) or "state_dict" not in ckpt or "hyper_parameters" not in ckpt:
        raise UserError(f"{path}: not a glamr training checkpoint (no state_dict / hyper_parameters); set {key}=... "
                        f"to a run's checkpoints/last.ckpt")
    return ckpt


def _flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    if isinstance(d, dict):
        for k, v in d.items():
            out.update(_flatten(v, f"{prefix}{k}."))
        return out
    if isinstance(d, tuple):
        d = list(d)
    out[prefix[:-1]] = d
    return out


def _plain(node: Any) -> Any:
    from omegaconf import DictConfig, ListConfig, OmegaConf

    if isinstance(node, (DictConfig, ListConfig)):
        return OmegaConf.to_container(node, resolve=True)
    return node


def model_differences(saved: dict[str, Any], model_cfg: Any, free: tuple[str, ...] = FREE_KEYS,
                      ) -> list[tuple[str, Any, Any]]:
    """``(key, checkpoint value, config value)`` for every model setting that differs (dotted keys).

    A key the config has and the checkpoint lacks (a setting added after the checkpoint was written) is
    not a difference, unless the module's class names the value such a checkpoint holds
    (``LEGACY_HPARAMS``, dotted keys: e.g. the infiller's ``net.posterior_input`` is ``pose`` in a checkpoint
    written before the key); a key only the checkpoint has is a difference (the config builds another network).
    """
    plain = dict(_plain(model_cfg))
    want = {k: v for k, v in plain.items() if k != "_target_"}
    a = {**_legacy_hparams(plain.get("_target_")), **_flatten(dict(saved))}
    a = {k: v for k, v in a.items() if k.split(".")[0] not in free}
    b = {k: v for k, v in _flatten(want).items() if k.split(".")[0] not in free}
    diffs = []
    for k in sorted(a):
        if b.get(k, _MISSING) != a[k]:
            diffs.append((k, a[k], b.get(k, _MISSING)))
    return diffs


def _legacy_hparams(target: Any) -> dict[str, Any]:
    """``LEGACY_HPARAMS`` of the module class ``target`` names (dotted path), or {}."""
    if not target:
        return {}
    try:
        from hydra.utils import get_class

        return dict(getattr(get_class(str(target)), "LEGACY_HPARAMS", {}))
    except Exception:  # noqa: BLE001 - an unknown target has no legacy values
        return {}


def _value(v: Any) -> str:
    if v is _MISSING:
        return "absent"
    if isinstance(v, list):
        return "[" + ",".join(str(x) for x in v) + "]"
    return "null" if v is None else str(v)


def _run_overrides(ckpt: Path) -> list[str] | None:
    """The overrides the run that wrote ``<run>/checkpoints/<file>`` was started with (Hydra's record)."""
    rec = ckpt.resolve().parent.parent / ".hydra" / "overrides.yaml"
    if not rec.is_file():
        return None
    try:
        from omegaconf import OmegaConf

        ovs = [str(o) for o in OmegaConf.load(rec)]
    except Exception:  # noqa: BLE001 - an unreadable record only loses the suggestion
        return None
    drop = ("ckpt_path=", "train=", "test=", "export_ckpt=", "hydra.", "paths.")
    return [o for o in ovs if not o.lstrip("+~").startswith(drop)]


def _key(override: str) -> str:
    return override.split("=", 1)[0].lstrip("+~")


def _composes_to(overrides: list[str], saved: dict[str, Any], free: tuple[str, ...]) -> bool:
    """Whether ``python train.py <overrides>`` builds the checkpoint's model (needs an initialised Hydra)."""
    from hydra.core.global_hydra import GlobalHydra

    if not GlobalHydra.instance().is_initialized():
        return False
    try:
        import hydra

        cfg = hydra.compose(config_name="train", overrides=overrides)
        return not model_differences(saved, cfg.model, free)
    except Exception:  # noqa: BLE001 - a failed composition only loses the suggestion
        return False


def check_model_config(ckpt: dict[str, Any], path: str | Path, model_cfg: Any, *, what: str = "resume",
                       current_overrides: list[str] | None = None, extra: list[str] | None = None,
                       free: tuple[str, ...] = FREE_KEYS) -> None:
    """Stop with one line if the checkpoint's network is not the one ``model_cfg`` builds.

    The line names the differing keys (checkpoint value, this config's value) and a command that builds the
    checkpoint's network: the overrides of the run that wrote it when Hydra recorded them and they compose
    to it, else this run's overrides with the differing keys set to the checkpoint's values.
    """
    saved = ckpt.get("hyper_parameters") or {}
    diffs = model_differences(saved, model_cfg, free)
    if not diffs:
        return
    path = Path(str(path))
    tail = [f"ckpt_path={path}", *(extra or [])]
    shown = ", ".join(f"model.{k}={_value(a)} (config: {_value(b)})" for k, a, b in diffs[:6])
    more = f" and {len(diffs) - 6} more" if len(diffs) > 6 else ""
    run_ovs = _run_overrides(path)
    # this run's settings that do not touch the network (a longer schedule, another logger) carry over
    carry = [o for o in (current_overrides or []) if o.lstrip("+~").startswith(_CARRY)
             and _key(o) not in {_key(t) for t in tail}]
    if run_ovs is not None:
        run_ovs = [o for o in run_ovs if _key(o) not in {_key(c) for c in carry}]
    if run_ovs is not None and _composes_to(run_ovs + carry + tail, saved, free):
        cmd = run_ovs + carry + tail
    elif any(b is _MISSING for _, _, b in diffs):
        raise UserError(f"{path}: holds a different network than this config's model ({shown}{more}); pass the "
                        f"model=/experiment= it was trained with (see its run folder's config.yaml)")
    else:
        fixed = {*(_key(t) for t in tail), *(f"model.{k}" for k, _, _ in diffs)}
        keep = [o for o in (current_overrides or []) if _key(o) not in fixed]
        cmd = keep + [f"model.{k}={_value(a)}" for k, a, _ in diffs] + tail
    raise UserError(f"{path}: the checkpoint's model differs from this config's ({shown}{more}); to {what} it run: "
                    f"python train.py {' '.join(shlex.quote(c) for c in cmd)}")


def load_module(cls: type, path: str | Path, key: str = "ckpt_path") -> Any:
    """``cls`` rebuilt from the checkpoint at ``path`` (read safely), weights loaded strictly, CPU."""
    ckpt = read_checkpoint(path, key)
    hp = dict(ckpt["hyper_parameters"])
    params = inspect.signature(cls.__init__).parameters
    if not any(p.kind is p.VAR_KEYWORD for p in params.values()):
        unknown = sorted(set(hp) - set(params))
        if unknown:
            raise UserError(f"{path}: holds a different network than {cls.__name__} (settings {unknown} are not "
                            f"its); set {key}=... to a {cls.__name__} checkpoint")
    try:
        model = cls(**hp)
    except Exception as e:  # noqa: BLE001
        raise UserError(f"{path}: cannot rebuild {cls.__name__} from its settings ({type(e).__name__}: "
                        f"{str(e).splitlines()[0] if str(e) else ''}); set {key}=...") from None
    check_weights(ckpt, path, model, key)
    model.load_state_dict(ckpt["state_dict"], strict=True)
    return model


def check_weights(ckpt: dict[str, Any], path: str | Path, model: Any, key: str = "ckpt_path") -> None:
    """One line instead of Lightning's list of "size mismatch" errors when the weights do not fit ``model``."""
    import torch

    own = model.state_dict()
    sd = ckpt["state_dict"]
    if not isinstance(sd, dict) or not all(isinstance(v, torch.Tensor) for v in sd.values()):
        raise UserError(f"{path}: its state_dict is not a mapping of tensors; set {key}=... to a checkpoint "
                        f"glamr's training wrote")
    missing = [k for k in own if k not in sd]
    unexpected = [k for k in sd if k not in own]
    shape = [k for k in own if k in sd and tuple(sd[k].shape) != tuple(own[k].shape)]
    if missing or unexpected or shape:
        first = (shape or missing or unexpected)[0]
        raise UserError(f"{path}: its weights do not fit {type(model).__name__} ({len(missing)} missing, "
                        f"{len(unexpected)} unexpected, {len(shape)} of another shape, e.g. {first}); "
                        f"set {key}=... to a checkpoint glamr's training wrote with these model settings")


def _model_checkpoint_base() -> type:
    from lightning.pytorch.callbacks import ModelCheckpoint as _Base

    return _Base


class ModelCheckpoint(_model_checkpoint_base()):  # type: ignore[misc]
    """Lightning's ``ModelCheckpoint`` whose ``save_last=True`` keeps the true last state.

    Lightning 2.6 writes ``last.ckpt`` only when a top-k checkpoint was written at the same step, so after an
    epoch that did not improve the monitored metric ``last.ckpt`` still held the last improving epoch. Here
    ``last.ckpt`` is (re)written after every epoch's validation (or at every training epoch's end when there
    is no validation), whatever the metric did; top-k saving is unchanged.
    """

    def on_validation_end(self, trainer: Any, pl_module: Any) -> None:
        super().on_validation_end(trainer, pl_module)
        if not self._should_save_on_train_epoch_end(trainer):
            self._save_missed_last(trainer)

    def on_train_epoch_end(self, trainer: Any, pl_module: Any) -> None:
        super().on_train_epoch_end(trainer, pl_module)
        if self._should_save_on_train_epoch_end(trainer):
            self._save_missed_last(trainer)

    def _save_missed_last(self, trainer: Any) -> None:
        # skips during sanity checks, outside fitting, under fast_dev_run, and when this step is already saved
        if self.save_last and not self._should_skip_saving_checkpoint(trainer):
            self._save_last_checkpoint(trainer, self._monitor_candidates(trainer))
