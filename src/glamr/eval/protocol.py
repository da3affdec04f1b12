"""The protocol a metric follows, written beside its function and printed in ``metrics.md``.

A metric that carries a peer's name is computed the way that peer's released evaluation code computes it
(SPEC section 7: NVlabs/GLAMR ``global_recon/utils/evaluator.py``, yohanshin/WHAM ``lib/eval``, zju3dv/GVHMR
``hmr4d/utils/eval/eval_utils.py``). :func:`follows` attaches a :class:`Protocol` to a metric function as
``fn.protocol`` and appends it to the function's docstring, so the text a reader sees in the code and the
header of the report come from the same place.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, TypeVar

__all__ = ["Protocol", "follows", "protocol_of"]

F = TypeVar("F", bound=Callable)


@dataclass(frozen=True)
class Protocol:
    """One metric's protocol: whose definition it is and every choice that changes its value."""

    source: str      # whose evaluation code defines it, e.g. "WHAM / GVHMR"
    definition: str  # the quantity in words
    unit: str        # the unit of the reported value
    joints: str      # the point set evaluated
    centre: str      # what is subtracted before comparing ("none" for world-frame metrics)
    alignment: str   # the transform fitted to the prediction before measuring ("none" when none)
    pooling: str     # how per-entry values become the reported mean

    def lines(self) -> list[str]:
        """The protocol as ``key: value`` lines (docstrings and ``metrics.md``)."""
        return [f"protocol: {self.source}", f"definition: {self.definition}", f"unit: {self.unit}",
                f"joints: {self.joints}", f"centre: {self.centre}", f"alignment: {self.alignment}",
                f"pooling: {self.pooling}"]


def follows(protocol: Protocol) -> Callable[[F], F]:
    """Decorator: attach ``protocol`` to a metric function (``fn.protocol``) and to its docstring."""

    def wrap(fn: F) -> F:
        fn.protocol = protocol  # type: ignore[attr-defined]
        fn.__doc__ = (fn.__doc__ or "").rstrip() + "\n\n    Protocol\n    --------\n" + "".join(
            f"    {line}\n" for line in protocol.lines())
        return fn

    return wrap


def protocol_of(fn: Callable) -> Protocol:
    """The protocol attached to a metric function by :func:`follows`."""
    p = getattr(fn, "protocol", None)
    if not isinstance(p, Protocol):
        raise TypeError(f"{getattr(fn, '__name__', fn)!r} has no protocol attached")
    return p
