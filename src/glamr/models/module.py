"""The LightningModule layer shared by both CVAE networks: steps, logging and the optimizer.

Subclasses build ``self.net`` (a :class:`glamr.models.cvae.CVAE`), ``self.val_metrics`` and
``self.test_metrics``, and implement ``batch_cond(batch)`` (whose first two items are the condition dict
and the training target) and ``_eval_step(batch, batch_idx, stage, metrics)``.
"""
from __future__ import annotations

from typing import Any

import hydra
import lightning as L
import torch
from torch import nn

__all__ = ["CVAEModule"]


class CVAEModule(L.LightningModule):
    net: nn.Module
    val_metrics: nn.ModuleDict
    test_metrics: nn.ModuleDict

    @classmethod
    def from_checkpoint(cls, path: str, key: str = "ckpt_path") -> "CVAEModule":
        """The module rebuilt from a glamr checkpoint, read with ``weights_only=True`` (CPU, weights strict).

        A file that would run code when loaded, a corrupt one, or one holding another network stops with one
        line (a :class:`glamr.utils.errors.UserError`) naming the file and ``key``.
        """
        from ..utils.checkpoint import load_module

        return load_module(cls, path, key)

    def batch_cond(self, batch: dict[str, torch.Tensor]) -> tuple:  # pragma: no cover - interface
        raise NotImplementedError

    def _eval_step(self, batch: dict[str, torch.Tensor], batch_idx: int, stage: str,
                   metrics: nn.ModuleDict) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def training_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        cond, target = self.batch_cond(batch)[:2]
        out = self.net(cond, target)
        bs = target.shape[0]
        self.log("train/loss", out.loss, prog_bar=True, batch_size=bs)
        for k, v in out.terms.items():
            self.log(f"train/{k}", v, batch_size=bs)
        return out.loss

    def validation_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> None:
        self._eval_step(batch, batch_idx, "val", self.val_metrics)

    def test_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> None:
        self._eval_step(batch, batch_idx, "test", self.test_metrics)

    def configure_optimizers(self) -> Any:
        opt = hydra.utils.instantiate(self.hparams.optimizer, _convert_="all")
        return opt(params=[p for p in self.parameters() if p.requires_grad])
