"""Occlusion synthesis: composable visibility-mask transforms, each drawing from a per-sample RNG.

A mask is a boolean array ``(T,)``, True = visible. A transform is called as ``transform(mask, rng)`` with a
``np.random.Generator`` made for that sample (:func:`sample_rng`), never global RNG state, and returns a new
mask; :class:`Compose` chains them. The same seed gives the same mask.

- :class:`DropFrames`: the paper's training setting, one run of ``Hocc ~ U[min_len, max_len]`` consecutive
  frames occluded (10..40 for a 50-frame window), never the first ``context`` frames (hc = 10).
- :class:`LongGaps`: a test setting for long sequences, several gaps of 5-200 frames.

The Dynamic-Human3.6M view-window rule (visibility from a moving crop) is :mod:`glamr.scenes.visibility`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, Sequence

import numpy as np

__all__ = ["MaskTransform", "sample_rng", "DropFrames", "LongGaps", "Compose", "make_mask", "window_occlusion",
           "drop_frames", "long_gaps"]


class MaskTransform(Protocol):
    def __call__(self, mask: np.ndarray, rng: np.random.Generator) -> np.ndarray: ...


def sample_rng(seed: int, *keys: int) -> np.random.Generator:
    """The RNG of one sample: ``np.random.default_rng([seed, *keys])`` (independent streams per key)."""
    return np.random.default_rng([int(seed) & 0xFFFFFFFFFFFFFFFF, *(int(k) & 0xFFFFFFFFFFFFFFFF for k in keys)])


def _protected(T: int, context: int, valid: np.ndarray | None = None) -> int:
    """First frame that may be occluded."""
    return min(max(int(context), 0), T)


@dataclass
class DropFrames:
    """Occlude one run of ``U[min_len, max_len]`` frames after the first ``context`` frames.

    The run is clipped to the frames after the context; ``prob`` < 1 leaves some samples fully visible.
    """

    min_len: int = 10
    max_len: int = 40
    context: int = 10
    prob: float = 1.0

    def __call__(self, mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        mask = np.array(mask, dtype=bool, copy=True)
        T = mask.shape[0]
        lo_t = _protected(T, self.context, None)
        room = T - lo_t
        if room <= 0 or self.max_len <= 0 or (self.prob < 1.0 and rng.random() >= self.prob):
            return mask
        lo, hi = min(self.min_len, room), min(self.max_len, room)
        n = int(rng.integers(lo, hi + 1)) if hi > lo else int(hi)
        if n <= 0:
            return mask
        start = lo_t + int(rng.integers(0, room - n + 1))
        mask[start:start + n] = False
        return mask


@dataclass
class LongGaps:
    """Several occlusion gaps of ``U[min_len, max_len]`` frames (test setting for long sequences).

    About one gap every ``mean_spacing`` frames (at least one when it fits), separated by at least
    ``min_visible`` visible frames; the first ``context`` frames stay visible.
    """

    min_len: int = 5
    max_len: int = 200
    mean_spacing: int = 300
    min_visible: int = 5
    context: int = 0

    def __call__(self, mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        mask = np.array(mask, dtype=bool, copy=True)
        T = mask.shape[0]
        t = _protected(T, self.context, None)
        if T - t < self.min_len:
            return mask
        num = max(1, int(rng.poisson(max(T - t, 1) / self.mean_spacing)))
        for k in range(num):
            remaining = T - t
            if remaining < self.min_len:
                break
            n = int(rng.integers(self.min_len, min(self.max_len, remaining) + 1))
            slack = max(remaining - n, 0) // (num - k)  # spread the gaps over what is left
            start = t + int(rng.integers(0, slack + 1))
            mask[start:start + n] = False
            t = start + n + self.min_visible
        return mask


class Compose:
    """Apply transforms in order, all with the sample's RNG."""

    def __init__(self, transforms: Sequence[MaskTransform]) -> None:
        self.transforms = list(transforms)

    def __call__(self, mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        for t in self.transforms:
            mask = t(mask, rng)
        return mask


def make_mask(T: int, transform: MaskTransform, seed: int, *keys: int) -> np.ndarray:
    """A fresh all-visible mask of ``T`` frames through ``transform`` with ``sample_rng(seed, *keys)``."""
    return transform(np.ones(T, dtype=bool), sample_rng(seed, *keys))


def drop_frames(T: int, rng: np.random.Generator, min_len: int = 10, max_len: int = 40, context: int = 10) -> np.ndarray:
    """Functional form of :class:`DropFrames` on an all-visible ``(T,)`` mask."""
    return DropFrames(min_len, max_len, context)(np.ones(T, dtype=bool), rng)


def long_gaps(T: int, rng: np.random.Generator, min_len: int = 5, max_len: int = 200, **kw) -> np.ndarray:
    """Functional form of :class:`LongGaps` on an all-visible ``(T,)`` mask."""
    return LongGaps(min_len, max_len, **kw)(np.ones(T, dtype=bool), rng)


def window_occlusion(window: int, context: int | None = None, min_len: int | None = None,
                     max_len: int | None = None, prob: float = 1.0) -> DropFrames:
    """The training transform for a window of ``window`` frames, scaled from the paper's 50-frame setting.

    Defaults: ``context = ceil(0.2 window)`` (10 for 50), ``Hocc ~ U[0.2 window, 0.8 window]`` (10..40),
    clipped so that the run fits after the context.
    """
    context = math.ceil(0.2 * window) if context is None else int(context)
    lo = max(1, round(0.2 * window)) if min_len is None else int(min_len)
    hi = round(0.8 * window) if max_len is None else int(max_len)
    hi = max(min(hi, window - context), 0)
    return DropFrames(min(lo, hi), hi, context, prob)
