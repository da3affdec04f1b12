"""Components and the shared CVAE scaffolding, on random tensors (tiny sizes, CPU)."""
from __future__ import annotations

import math

import pytest
import torch

from glamr.models.components import MLP, BiLSTM, QueryTransformer, TimeEncoding, TransformerStack, masked_mean
from glamr.models.cvae import DiagGaussian, GaussianHead

torch.set_num_threads(1)


def test_time_encoding_uses_time_index():
    enc = TimeEncoding(16)
    t = torch.tensor([[0.0, 1.0, 2.0], [5.0, 6.0, 7.0]])
    e = enc(t)
    assert e.shape == (2, 3, 16)
    assert torch.allclose(e[0, 0, 0::2], torch.zeros(8)) and torch.allclose(e[0, 0, 1::2], torch.ones(8))
    # same time index -> same code, wherever it sits in the sequence
    assert torch.allclose(enc(torch.tensor([[6.0]]))[0, 0], e[1, 1])
    assert torch.allclose(e[0, 1, 0], torch.tensor(math.sin(1.0)))
    with pytest.raises(ValueError):
        TimeEncoding(7)


def test_mlp_and_transformers_shapes():
    assert MLP(10, (32, 16))(torch.randn(2, 5, 10)).shape == (2, 5, 16)
    assert MLP(10, (32, 16), 4)(torch.randn(2, 5, 10)).shape == (2, 5, 4)
    x = torch.randn(2, 7, 16)
    mask = torch.ones(2, 7, dtype=torch.bool)
    mask[1, 5:] = False
    stack = TransformerStack(16, 2, 2, 32, 0.0).eval()
    y = stack(x, mask)
    assert y.shape == x.shape and torch.isfinite(y).all()
    # padded tokens do not change the real ones
    x2 = x.clone()
    x2[1, 5:] = 100.0
    assert torch.allclose(stack(x2, mask)[1, :5], y[1, :5], atol=1e-5)
    q = QueryTransformer(2, 16, 2, 2, 32, 0.0)(x, mask)
    assert q.shape == (2, 2, 16)


def test_bilstm_mask_and_pool():
    lstm = BiLSTM(4, 8, 2)
    x = torch.randn(2, 6, 4)
    mask = torch.ones(2, 6, dtype=torch.bool)
    mask[0, 4:] = False
    y = lstm(x, mask)
    assert y.shape == (2, 6, 16)
    # a padded sequence gives the same outputs on its real frames as the unpadded one
    assert torch.allclose(lstm(x[:1, :4])[0], y[0, :4], atol=1e-5)
    m = masked_mean(y, mask)
    assert torch.allclose(m[0], y[0, :4].mean(0), atol=1e-6)


def test_gaussian_kl_matches_torch():
    torch.manual_seed(0)
    q = DiagGaussian(torch.randn(3, 5), torch.randn(3, 5))
    p = DiagGaussian(torch.randn(3, 5), torch.randn(3, 5))
    ref = torch.distributions.kl_divergence(torch.distributions.Normal(q.mu, q.std),
                                            torch.distributions.Normal(p.mu, p.std)).sum(-1)
    assert torch.allclose(q.kl(p), ref, atol=1e-5)
    assert torch.allclose(q.kl(q), torch.zeros(3), atol=1e-6)
    g = torch.Generator().manual_seed(1)
    s = q.rsample(4, generator=g)
    assert s.shape == (4, 3, 5)
    assert torch.equal(s, q.rsample(4, generator=torch.Generator().manual_seed(1)))
    head = GaussianHead(8, 5)
    d = head(torch.randn(3, 8), torch.randn(3, 8))
    assert d.mu.shape == d.logvar.shape == (3, 5)
