"""The license-free ``skeleton`` body model: SMPL's kinematic tree with rest joints from proportions.

The rest pose is a T-pose in SMPL's canonical frame (x to the body's left, y up, z forward). Joint
positions are defined by this project from anthropometric proportions of body height H (heights above the
floor and lateral offsets as fractions of H, in the spirit of Winter's segment tables, adjusted so that the
bone lengths and the pelvis placement agree with SMPL's neutral template to a few centimetres). The pelvis
sits at ``(0, -0.131 H, 0.016 H)`` in the model frame as in SMPL, so SMPL/AMASS translations place the body
at the same height in both backends.

Shape vector (``num_betas = 4``, zeros = the 1.70 m neutral body):
  0. height: ``H = 1.70 m * exp(0.06 * b0)``
  1. leg-to-torso ratio: leg bones scale by ``1 + 0.04 b1``, spine/neck/head bones by ``1 - 0.04 b1``
  2. arm length: arm bones scale by ``1 + 0.05 b2``
  3. width: lateral offsets of hips, collars and shoulders scale by ``1 + 0.08 b3``
"""
from __future__ import annotations

import torch

from .base import BodyModel, BodyOutput
from .joints import JOINT_INDEX, SMPL_JOINT_NAMES, SMPL_PARENTS

__all__ = ["SkeletonBodyModel", "NEUTRAL_HEIGHT", "NEUTRAL_PROPORTIONS"]

NEUTRAL_HEIGHT = 1.70

# (x, y, z) as fractions of body height: x lateral (+ left), y height above the floor, z forward.
NEUTRAL_PROPORTIONS: dict[str, tuple[float, float, float]] = {
    "pelvis": (0.000, 0.560, 0.016),
    "left_hip": (0.041, 0.506, 0.013),
    "right_hip": (-0.041, 0.506, 0.013),
    "spine1": (0.000, 0.627, 0.001),
    "left_knee": (0.061, 0.281, 0.009),
    "right_knee": (-0.061, 0.281, 0.009),
    "spine2": (0.000, 0.706, 0.015),
    "left_ankle": (0.053, 0.055, -0.017),
    "right_ankle": (-0.053, 0.055, -0.017),
    "spine3": (0.000, 0.738, 0.015),
    "left_foot": (0.068, 0.020, 0.056),
    "right_foot": (-0.068, 0.020, 0.056),
    "neck": (0.000, 0.858, -0.008),
    "left_collar": (0.045, 0.810, -0.001),
    "right_collar": (-0.045, 0.810, -0.001),
    "head": (0.000, 0.898, 0.022),
    "left_shoulder": (0.101, 0.825, -0.010),
    "right_shoulder": (-0.101, 0.825, -0.010),
    "left_elbow": (0.253, 0.820, -0.024),
    "right_elbow": (-0.253, 0.820, -0.024),
    "left_wrist": (0.404, 0.823, -0.025),
    "right_wrist": (-0.404, 0.823, -0.025),
    "left_hand": (0.454, 0.818, -0.032),
    "right_hand": (-0.454, 0.818, -0.032),
}

_PELVIS_IN_MODEL = (0.0, -0.1314, 0.0165)  # fractions of H: SMPL-neutral pelvis placement

_LEG = ("left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle", "left_foot", "right_foot")
_TORSO = ("spine1", "spine2", "spine3", "neck", "head", "left_collar", "right_collar")
_ARM = ("left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
        "left_hand", "right_hand")
_WIDTH = ("left_hip", "right_hip", "left_collar", "right_collar", "left_shoulder", "right_shoulder")


def _group_mask(names: tuple[str, ...]) -> torch.Tensor:
    m = torch.zeros(len(SMPL_JOINT_NAMES))
    for n in names:
        m[JOINT_INDEX[n]] = 1.0
    return m


class SkeletonBodyModel(BodyModel):
    """Joint-only body model on the SMPL tree, no files, differentiable, any batch shape."""

    num_betas = 4
    has_vertices = False

    def __init__(self, height: float = NEUTRAL_HEIGHT) -> None:
        super().__init__()
        self.height = float(height)
        frac = torch.tensor([NEUTRAL_PROPORTIONS[n] for n in SMPL_JOINT_NAMES], dtype=torch.float64)
        parents = list(SMPL_PARENTS)
        offsets = frac.clone()
        offsets[1:] = frac[1:] - frac[[max(p, 0) for p in parents[1:]]]
        offsets[0] = torch.tensor(_PELVIS_IN_MODEL, dtype=torch.float64)
        # Buffers (not parameters): constants of the model, follow .to(device), not saved in checkpoints.
        self.register_buffer("unit_offsets", offsets.float(), persistent=False)
        self.register_buffer("leg_mask", _group_mask(_LEG), persistent=False)
        self.register_buffer("torso_mask", _group_mask(_TORSO), persistent=False)
        self.register_buffer("arm_mask", _group_mask(_ARM), persistent=False)
        self.register_buffer("width_mask", _group_mask(_WIDTH), persistent=False)

    def rest_joints(self, betas: torch.Tensor | None = None) -> torch.Tensor:
        """Rest-pose joints ``(..., 24, 3)`` in metres for shape ``(..., 4)`` (``None``: neutral ``(24, 3)``)."""
        off = self.unit_offsets
        if betas is None:
            scaled = off * self.height
        else:
            b = self._fit_betas(betas)
            off = off.to(b.dtype)
            leg, torso, arm, width = (m.to(b.dtype) for m in (self.leg_mask, self.torso_mask, self.arm_mask,
                                                               self.width_mask))
            h = self.height * torch.exp(0.06 * b[..., 0])[..., None, None]
            bone = (1.0 + 0.04 * b[..., 1, None] * (leg - torso) + 0.05 * b[..., 2, None] * arm)[..., None]
            lateral = 1.0 + 0.08 * b[..., 3, None] * width
            scale_xyz = torch.stack([lateral, torch.ones_like(lateral), torch.ones_like(lateral)], dim=-1)
            scaled = off * bone * scale_xyz * h
        # accumulate bone offsets down the tree
        pos: list[torch.Tensor] = []
        for j, p in enumerate(SMPL_PARENTS):
            pos.append(scaled[..., j, :] if p < 0 else pos[p] + scaled[..., j, :])
        return torch.stack(pos, dim=-2)

    def forward(
        self,
        body_pose: torch.Tensor,
        global_orient: torch.Tensor | None = None,
        betas: torch.Tensor | None = None,
        transl: torch.Tensor | None = None,
    ) -> BodyOutput:
        joints, rots, *_ = self._pose_joints(body_pose, global_orient, betas, transl)
        return BodyOutput(joints=joints, vertices=None, global_rots=rots)
