"""Point-set alignment for evaluation: :mod:`glamr.geometry.alignment` (one copy)."""
from ..geometry.alignment import align, apply_similarity, procrustes_align, rigid_align, similarity_transform  # noqa: F401

__all__ = ["similarity_transform", "apply_similarity", "align", "procrustes_align", "rigid_align"]
