"""The loss-term recipe of docs/ARCHITECTURE.md: one function, one LossWeights field, one line in TERMS."""
import dataclasses

import pytest
import torch

from glamr.config.optim import LossWeights, OptimConfig, StageConfig
from glamr.optim import LOSS_TERMS, TERMS, GlobalFitter
from test_optimize import tiny_inputs


def test_the_terms_are_the_fields_of_loss_weights():
    assert set(TERMS) == set(LOSS_TERMS) == {f.name for f in dataclasses.fields(LossWeights)}


def test_a_new_loss_term_is_one_function_one_field_one_line(monkeypatch):
    import glamr.optim.fitter as fitter

    def height_loss(joints: torch.Tensor) -> torch.Tensor:  # (1) the function: mean squared joint height
        return joints[..., 2].square().mean()

    # (2) the LossWeights field (a subclass here, instead of editing glamr/config/optim.py)
    Weights = dataclasses.make_dataclass("Weights", [("height", float, 0.0)], bases=(LossWeights,))
    # (3) the line in TERMS
    monkeypatch.setitem(fitter.TERMS, "height", lambda s: height_loss(s.joints))

    def run(w: float):
        stage = StageConfig(lr=1e-2, iters=30, weights=Weights(height=w))
        f = GlobalFitter(tiny_inputs(P=1, F=20), OptimConfig(), progress=False)
        return f.run({"s": stage})

    off, on = run(0.0), run(1e4)
    assert off.losses["s"]["height"] == [0.0] * 30  # a curve for the new term, 0 while its weight is 0
    assert on.losses["s"]["height"][0] > 0 and on.losses["s"]["height"][-1] < on.losses["s"]["height"][0]
    assert float(on.joints[..., 2].square().mean()) < 0.8 * float(off.joints[..., 2].square().mean())
    on_total, off_total = on.losses["s"]["total"][0], off.losses["s"]["total"][0]
    assert on_total == pytest.approx(off_total + on.losses["s"]["height"][0], rel=1e-5)


def test_a_weight_without_a_term_is_refused():
    Weights = dataclasses.make_dataclass("Weights", [("nothing", float, 1.0)], bases=(LossWeights,))
    f = GlobalFitter(tiny_inputs(P=1, F=10), OptimConfig(), progress=False)
    with pytest.raises(ValueError, match="nothing"):
        f.run({"s": StageConfig(iters=1, weights=Weights())})
