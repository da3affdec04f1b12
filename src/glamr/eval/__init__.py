"""Evaluation: alignment, metrics of both protocols (torchmetrics), result files and the report."""
from . import alignment, metrics

__all__ = ["alignment", "metrics"]
