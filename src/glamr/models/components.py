"""Pure network components shared by the motion infiller and the trajectory predictor.

Every module is batch-first: sequences are ``(B, T, C)``; masks are bool ``(B, T)`` with True = real frame.
No component knows about poses, trajectories or losses (see :mod:`glamr.models.cvae` and the systems).
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

__all__ = ["MLP", "TimeEncoding", "TransformerStack", "QueryTransformer", "BiLSTM", "masked_mean"]


class MLP(nn.Module):
    """Token-wise MLP: ``in_dim -> hidden... -> out_dim`` with ReLU between layers.

    ``out_dim=None`` ends on the last hidden layer (activated), so it can be used as a feature extractor.
    """

    def __init__(self, in_dim: int, hidden: Sequence[int] = (512, 256), out_dim: int | None = None) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        d = in_dim
        for h in hidden:
            layers += [nn.Linear(d, int(h)), nn.ReLU()]
            d = int(h)
        if out_dim is not None:
            layers.append(nn.Linear(d, out_dim))
            d = out_dim
        self.net = nn.Sequential(*layers)
        self.out_dim = d

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class TimeEncoding(nn.Module):
    """Sinusoidal encoding of the frame's *time index* (Vaswani et al.'s form, position := time).

    ``forward(time (B, T)) -> (B, T, dim)``; time may be any real frame index (not only 0..T-1).
    """

    def __init__(self, dim: int, max_period: float = 10000.0) -> None:
        super().__init__()
        if dim % 2:
            raise ValueError(f"TimeEncoding: dim must be even, got {dim}")
        freq = torch.exp(-math.log(max_period) * torch.arange(0, dim, 2, dtype=torch.float32) / dim)
        self.register_buffer("freq", freq, persistent=False)
        self.dim = dim

    def forward(self, time: torch.Tensor) -> torch.Tensor:
        ang = time.to(self.freq.dtype)[..., None] * self.freq
        out = torch.stack([torch.sin(ang), torch.cos(ang)], dim=-1)  # interleave sin / cos
        return out.flatten(-2)


class TransformerStack(nn.Module):
    """Self-attention transformer encoder: ``num_layers`` blocks of (MHA, feed-forward), pre-norm."""

    def __init__(self, d_model: int = 256, nhead: int = 8, num_layers: int = 2, ff_dim: int = 512,
                 dropout: float = 0.1) -> None:
        super().__init__()
        layer = nn.TransformerEncoderLayer(d_model, nhead, ff_dim, dropout, batch_first=True, norm_first=True)
        self.layers = nn.TransformerEncoder(layer, num_layers, norm=nn.LayerNorm(d_model),
                                            enable_nested_tensor=False)

    def forward(self, x: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """``x (B, T, D)``, ``mask (B, T)`` True = real token -> ``(B, T, D)``."""
        return self.layers(x, src_key_padding_mask=None if mask is None else ~mask)


class QueryTransformer(nn.Module):
    """``num_queries`` learnable query tokens cross-attending to a sequence (transformer decoder blocks)."""

    def __init__(self, num_queries: int = 2, d_model: int = 256, nhead: int = 8, num_layers: int = 2,
                 ff_dim: int = 512, dropout: float = 0.1) -> None:
        super().__init__()
        self.queries = nn.Parameter(torch.randn(num_queries, d_model) * 0.02)
        layer = nn.TransformerDecoderLayer(d_model, nhead, ff_dim, dropout, batch_first=True, norm_first=True)
        self.layers = nn.TransformerDecoder(layer, num_layers, norm=nn.LayerNorm(d_model))

    def forward(self, memory: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """``memory (B, T, D)``, ``mask (B, T)`` -> query outputs ``(B, num_queries, D)``."""
        q = self.queries.unsqueeze(0).expand(memory.shape[0], -1, -1)
        return self.layers(q, memory, memory_key_padding_mask=None if mask is None else ~mask)


class BiLSTM(nn.Module):
    """Bidirectional LSTM ``(B, T, in_dim) -> (B, T, 2 * hidden)``; padded frames are skipped when masked.

    ``norm=True`` layer-normalises the outputs (LSTM outputs start tiny; stacked blocks otherwise train slowly).
    """

    def __init__(self, in_dim: int, hidden: int = 256, num_layers: int = 2, dropout: float = 0.0,
                 norm: bool = True) -> None:
        super().__init__()
        self.lstm = nn.LSTM(in_dim, hidden, num_layers=num_layers, batch_first=True, bidirectional=True,
                            dropout=dropout if num_layers > 1 else 0.0)
        self.norm = nn.LayerNorm(2 * hidden) if norm else nn.Identity()
        self.out_dim = 2 * hidden

    def forward(self, x: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        return self.norm(self._run(x, mask))

    def _run(self, x: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
        if mask is None or bool(mask.all()):
            return self.lstm(x)[0]
        lengths = mask.sum(-1).clamp(min=1).cpu()
        packed = nn.utils.rnn.pack_padded_sequence(x, lengths, batch_first=True, enforce_sorted=False)
        out, _ = self.lstm(packed)
        out, _ = nn.utils.rnn.pad_packed_sequence(out, batch_first=True, total_length=x.shape[1])
        return out


def masked_mean(x: torch.Tensor, mask: torch.Tensor | None, dim: int = 1) -> torch.Tensor:
    """Mean of ``x (B, T, C)`` over real tokens (``mask (B, T)`` True = real)."""
    if mask is None:
        return x.mean(dim)
    w = mask.to(x.dtype).unsqueeze(-1)
    return (x * w).sum(dim) / w.sum(dim).clamp(min=1.0)
