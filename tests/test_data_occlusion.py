"""Occlusion synthesis: invariants of the mask transforms (lengths, protected frames, determinism)."""
from __future__ import annotations

import numpy as np
import pytest

from glamr.data.occlusion import (
    Compose, DropFrames, LongGaps, make_mask, sample_rng, window_occlusion,
)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    edges = np.diff(np.concatenate([[0], (~mask).astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)))


def test_drop_frames_paper_setting():
    t = DropFrames(min_len=10, max_len=40, context=10)
    lengths = []
    for key in range(400):
        m = make_mask(50, t, 7, key)
        runs = _runs(m)
        assert len(runs) == 1
        a, b = runs[0]
        assert a >= 10 and m[:10].all()  # the context frames are never occluded
        assert 10 <= b - a <= 40
        lengths.append(b - a)
    assert min(lengths) <= 12 and max(lengths) >= 38  # covers U[10, 40]


def test_same_seed_same_mask_and_no_global_state():
    t = window_occlusion(50)
    np.random.seed(0)
    a = make_mask(50, t, 3, 11)
    np.random.seed(123)
    b = make_mask(50, t, 3, 11)
    assert (a == b).all()
    assert any((make_mask(50, t, 3, k) != a).any() for k in range(12, 20))
    state = np.random.get_state()[1].copy()
    make_mask(50, t, 4, 1)
    assert (np.random.get_state()[1] == state).all()


@pytest.mark.parametrize("window", [10, 30, 50, 100])
def test_window_scaling(window):
    t = window_occlusion(window)
    assert t.context == int(np.ceil(0.2 * window))
    for key in range(50):
        m = make_mask(window, t, 0, key)
        assert m[: t.context].all()
        n = int((~m).sum())
        assert t.min_len <= n <= t.max_len <= window - t.context
    assert (window_occlusion(50).min_len, window_occlusion(50).max_len, window_occlusion(50).context) == (10, 40, 10)


def test_long_gaps_test_setting():
    t = LongGaps(min_len=5, max_len=200, mean_spacing=300, context=10)
    many = 0
    for key in range(60):
        m = make_mask(1800, t, 1, key)
        runs = _runs(m)
        assert runs and m[:10].all()
        assert all(5 <= b - a <= 200 for a, b in runs)
        many += len(runs) > 1
    assert many > 30  # several gaps per long sequence


def test_compose_and_view_window():
    t = Compose([DropFrames(5, 5, 0), DropFrames(5, 5, 0)])
    m = t(np.ones(40, bool), sample_rng(0, 1))
    assert 5 <= (~m).sum() <= 10
    # the view-window rule lives in glamr.scenes.visibility (one copy)
    from glamr.scenes.visibility import box_inside_fraction, oscillating_window, points_in_box

    T = 300
    centers = np.tile([500.0, 400.0], (T, 1))
    win = oscillating_window(centers, fps=30, width=300, height=600, period=4.8, magnitude=200)
    boxes = np.tile([450.0, 200.0, 550.0, 600.0], (T, 1))  # a 100 px wide person at the centre
    vis = box_inside_fraction(boxes, win) >= 0.8
    assert vis[0] and not vis.all() and vis.any()
    # occluded exactly when less than 80% of the box is inside the window
    off = np.abs(win[:, 0] + 150 - 500)
    assert (vis == (off <= 150 - 50 + 0.2 * 100 + 1e-9)).all()
    j2d = np.repeat(centers[:, None], 17, 1)
    assert ((points_in_box(j2d, win).sum(-1) >= 15) == (off < 150)).all()  # all joints at the centre
