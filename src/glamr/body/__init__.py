"""Body models on the SMPL kinematic tree: ``skeleton`` (default, no files), ``anny`` (license-free mesh on the
skeleton's joints, the [mesh] extra) and ``smpl`` (smplx).

Both take SMPL/AMASS pose parameters unchanged; see :mod:`glamr.body.base` for the interface.
"""
from __future__ import annotations

from typing import Any

from .base import BodyModel, BodyOutput, as_rotmat, forward_kinematics
from .joints import (
    EVAL_JOINTS_14,
    FOOT_JOINTS,
    JOINT_INDEX,
    JOINT_SUBSETS,
    NUM_BODY_JOINTS,
    NUM_JOINTS,
    SMPL_FLIP_PERM,
    SMPL_JOINT_NAMES,
    SMPL_PARENTS,
    joint_subset,
)
from .skeleton import SkeletonBodyModel
from .smpl import SMPLBodyModel, resolve_smpl_file

__all__ = [
    "BodyModel", "BodyOutput", "as_rotmat", "forward_kinematics", "build_body_model",
    "SkeletonBodyModel", "SMPLBodyModel", "resolve_smpl_file",
    "EVAL_JOINTS_14", "FOOT_JOINTS", "JOINT_INDEX", "JOINT_SUBSETS", "NUM_BODY_JOINTS", "NUM_JOINTS",
    "SMPL_FLIP_PERM", "SMPL_JOINT_NAMES", "SMPL_PARENTS", "joint_subset",
]


def build_body_model(cfg: Any = None) -> BodyModel:
    """Body model from a ``body`` config (``name: skeleton|smpl`` plus the backend's keys)."""
    if cfg is None:
        return SkeletonBodyModel()
    get = cfg.get if hasattr(cfg, "get") else (lambda k, d=None: getattr(cfg, k, d))
    name = get("name", "skeleton")
    if name == "skeleton":
        return SkeletonBodyModel(height=float(get("height", 1.70)))
    if name == "anny":
        from .anny import AnnyBodyModel, load_template

        tpl = load_template(get("cache_dir", ".cache/glamr"), str(get("source", "anny")))
        return AnnyBodyModel(tpl, height=float(get("height", 1.70)))
    if name == "smpl":
        return SMPLBodyModel(get("model_path"), gender=get("gender", "neutral"), num_betas=int(get("num_betas", 10)))
    from ..utils.errors import UserError

    raise UserError(f"body.name={name!r} is not a body model: choose skeleton, anny or smpl")
