"""Console hygiene for training runs: each Lightning log line once, no adverts, no wandb deprecation notices.

* Lightning's package ``lightning`` attaches its own console handler (``INFO: ...``) when imported; under a
  Hydra app the root logger already prints every record (Hydra's format, and into the run's log file), so
  that handler made every Lightning line appear twice. :func:`tame_lightning_logging` removes it when the
  root logger has handlers, and drops Lightning's "try litlogger" advert.
* :class:`WandbLogger` is Lightning's wandb logger without the two arguments that make wandb print
  deprecation warnings on every run (``anonymous``, always passed; ``resume``, ignored offline), and with
  wandb's own console summary turned off; without wandb installed it stops with one line saying what to
  install.
"""
from __future__ import annotations

import logging
import warnings
from typing import Any

from .errors import UserError

__all__ = ["WandbLogger", "tame_lightning_logging"]

# substrings of Lightning records that are adverts, not information about the run
ADVERTS = ("litlogger",)


class _DropAdverts(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        msg = record.getMessage()
        return not any(a in msg for a in ADVERTS)


_FILTER = _DropAdverts()


def tame_lightning_logging() -> None:
    """Idempotent; call after ``import lightning`` and after the application configured logging."""
    import lightning  # noqa: F401 - its import is what attaches the handler

    lg = logging.getLogger("lightning")
    if logging.getLogger().handlers:
        console = getattr(lightning, "_console", None)
        for h in list(lg.handlers):
            if h is console:
                lg.removeHandler(h)
    for name in ("lightning.pytorch.utilities.rank_zero", "lightning.fabric.utilities.rank_zero"):
        target = logging.getLogger(name)
        if _FILTER not in target.filters:
            target.addFilter(_FILTER)
    # Lightning's pytree helper uses a torch class that torch deprecates; the user can do nothing about it
    warnings.filterwarnings("ignore", message=r".*isinstance\(treespec, LeafSpec\).*")


def _wandb_base() -> type:
    from lightning.pytorch.loggers.wandb import WandbLogger as _Base

    return _Base


class WandbLogger(_wandb_base()):  # type: ignore[misc]
    """``lightning.pytorch.loggers.WandbLogger`` (same arguments) that needs ``pip install 'glamr[wandb]'``."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        try:
            import wandb
        except ModuleNotFoundError:
            raise UserError("logger=wandb needs the wandb package: pip install 'glamr[wandb]' "
                            "(or use logger=csv, the default, or logger=tensorboard)") from None
        super().__init__(*args, **kwargs)
        if not kwargs.get("anonymous"):
            self._wandb_init.pop("anonymous", None)
        if self._offline:
            self._wandb_init.pop("resume", None)
        self._wandb_init.setdefault("settings", wandb.Settings(quiet=True))
