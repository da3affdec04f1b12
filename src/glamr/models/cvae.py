"""Shared CVAE scaffolding: diagonal Gaussians, Gaussian heads, KL, reparameterisation, sampling.

A concrete CVAE (the motion infiller, the trajectory predictor) subclasses :class:`CVAE` and implements
three networks on its own data:

- ``prior(cond) -> DiagGaussian``          p(z | condition)
- ``posterior(cond, target) -> DiagGaussian``  q(z | target, condition)
- ``decode(z, cond) -> prediction``

plus ``reconstruction_loss(pred, target, cond) -> (loss, terms)``. The base class gives the training
forward pass (posterior z, loss = reconstruction + kl_weight * kl_scale * KL(q || p)) and sampling from the
prior. ``free_bits`` (nats per latent dimension) leaves that much of each dimension's batch-mean KL
unpenalised (Kingma et al. 2016), so the posterior can carry information the prior cannot predict;
``kl_scale`` (1 unless the training loop anneals it) multiplies the KL weight.
``cond`` / ``target`` are whatever the subclass wants (usually dicts of tensors).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

__all__ = ["DiagGaussian", "GaussianHead", "CVAE", "CVAEOutput"]

LOGVAR_RANGE = (-12.0, 8.0)


@dataclass
class DiagGaussian:
    """Diagonal Gaussian with ``mu``, ``logvar`` ``(B, Z)``."""

    mu: torch.Tensor
    logvar: torch.Tensor

    @property
    def std(self) -> torch.Tensor:
        return torch.exp(0.5 * self.logvar)

    def rsample(self, num_samples: int | None = None, generator: torch.Generator | None = None) -> torch.Tensor:
        """Reparameterised sample ``(B, Z)`` (or ``(S, B, Z)`` for ``num_samples=S``)."""
        shape = self.mu.shape if num_samples is None else (num_samples, *self.mu.shape)
        device = generator.device if generator is not None else self.mu.device
        eps = torch.randn(shape, generator=generator, dtype=self.mu.dtype, device=device).to(self.mu.device)
        return self.mu + self.std * eps

    def kl(self, other: "DiagGaussian") -> torch.Tensor:
        """KL(self || other) summed over Z -> ``(B,)``."""
        return self.kl_per_dim(other).sum(-1)

    def kl_per_dim(self, other: "DiagGaussian") -> torch.Tensor:
        """KL(self || other) of each latent dimension -> ``(B, Z)``."""
        var_ratio = torch.exp(self.logvar - other.logvar)
        diff = (self.mu - other.mu) ** 2 * torch.exp(-other.logvar)
        return 0.5 * (var_ratio + diff - 1.0 - self.logvar + other.logvar)

    def expand(self, num_samples: int) -> "DiagGaussian":
        """Repeat each batch row ``num_samples`` times (sample-major: row ``s * B + b``)."""
        return DiagGaussian(self.mu.repeat(num_samples, 1), self.logvar.repeat(num_samples, 1))


class GaussianHead(nn.Module):
    """Linear map of features to a diagonal Gaussian.

    ``forward(feat (B, D))`` -> Gaussian from a single feature (mean and log-variance from one linear layer);
    ``forward(feat_mu (B, D), feat_std (B, D))`` -> mean from one token, log-variance from the other
    (the infiller's two learnable tokens).
    """

    def __init__(self, in_dim: int, latent_dim: int) -> None:
        super().__init__()
        self.mu = nn.Linear(in_dim, latent_dim)
        self.logvar = nn.Linear(in_dim, latent_dim)
        self.latent_dim = latent_dim

    def forward(self, feat: torch.Tensor, feat_std: torch.Tensor | None = None) -> DiagGaussian:
        logvar = self.logvar(feat if feat_std is None else feat_std).clamp(*LOGVAR_RANGE)
        return DiagGaussian(self.mu(feat), logvar)


@dataclass
class CVAEOutput:
    pred: Any
    q: DiagGaussian
    p: DiagGaussian
    loss: torch.Tensor
    terms: dict[str, torch.Tensor]


class CVAE(nn.Module):
    """Base CVAE: training pass with the posterior, sampling with the prior."""

    def __init__(self, latent_dim: int, kl_weight: float = 1e-3, free_bits: float = 0.0) -> None:
        super().__init__()
        if free_bits < 0:
            raise ValueError(f"free_bits={free_bits}: must be >= 0 (nats per latent dimension)")
        self.latent_dim = latent_dim
        self.kl_weight = kl_weight
        self.free_bits = float(free_bits)
        self.kl_scale = 1.0  # factor on kl_weight; a training loop may anneal it from 0 to 1

    def kl_penalty(self, q: DiagGaussian, p: DiagGaussian) -> tuple[torch.Tensor, torch.Tensor]:
        """``(penalised KL, KL)``: the batch-mean KL(q || p) summed over Z, and the same with each dimension's
        batch mean raised to at least ``free_bits`` (its gradient is zero below that)."""
        per_dim = q.kl_per_dim(p).mean(0)
        return per_dim.clamp(min=self.free_bits).sum(), per_dim.sum()

    # -- to implement -------------------------------------------------------------------------------
    def prior(self, cond: Any) -> DiagGaussian:  # pragma: no cover - interface
        raise NotImplementedError

    def posterior(self, cond: Any, target: Any) -> DiagGaussian:  # pragma: no cover - interface
        raise NotImplementedError

    def decode(self, z: torch.Tensor, cond: Any) -> Any:  # pragma: no cover - interface
        raise NotImplementedError

    def reconstruction_loss(self, pred: Any, target: Any, cond: Any) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        raise NotImplementedError  # pragma: no cover - interface

    def repeat_cond(self, cond: Any, num_samples: int) -> Any:
        """Repeat a condition sample-major (row ``s * B + b``); dicts / tensors handled here."""
        if isinstance(cond, torch.Tensor):
            return cond.repeat(num_samples, *([1] * (cond.dim() - 1)))
        if isinstance(cond, dict):
            return {k: self.repeat_cond(v, num_samples) for k, v in cond.items()}
        return cond

    # -- provided ----------------------------------------------------------------------------------
    def forward(self, cond: Any, target: Any) -> CVAEOutput:
        """Training pass: z ~ q(z | target, cond) (reparameterised),
        loss = recon + kl_weight * kl_scale * max(KL(q || p), free bits) (see :meth:`kl_penalty`)."""
        q = self.posterior(cond, target)
        p = self.prior(cond)
        pred = self.decode(q.rsample(), cond)
        recon, terms = self.reconstruction_loss(pred, target, cond)
        kl_pen, kl = self.kl_penalty(q, p)
        loss = recon + self.kl_weight * self.kl_scale * kl_pen
        terms = {**terms, "recon": recon.detach(), "kl": kl.detach()}
        return CVAEOutput(pred, q, p, loss, terms)

    @torch.no_grad()
    def reconstruct(self, cond: Any, target: Any) -> Any:
        """Decode the posterior mean (the reconstruction the paper's "recon error" measures)."""
        return self.decode(self.posterior(cond, target).mu, cond)

    def sample(self, cond: Any, num_samples: int = 1, generator: torch.Generator | None = None,
               mean: bool = False) -> Any:
        """Decode ``num_samples`` prior samples; rows ordered sample-major (``s * B + b``).

        ``mean=True`` decodes the prior mean (a deterministic "most likely" output; num_samples must be 1).
        """
        p = self.prior(cond)
        if mean:
            return self.decode(p.mu, cond)
        z = p.rsample(num_samples, generator=generator).flatten(0, 1)
        return self.decode(z, self.repeat_cond(cond, num_samples))
