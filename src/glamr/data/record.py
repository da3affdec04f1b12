"""The motion-sequence record every motion source yields (AMASS, BVH, synthetic).

Conventions: world z up, metres, 30 fps after resampling, SMPL's 24-joint tree; rotations in axis-angle.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

__all__ = ["MotionSequence", "sequence_joints"]


@dataclass
class MotionSequence:
    name: str
    source: str  # "amass" | "bvh" | "synthetic" | ...
    fps: float
    root_orient: np.ndarray  # (T, 3) axis-angle, body -> world
    body_pose: np.ndarray  # (T, 23, 3) axis-angle
    trans: np.ndarray  # (T, 3) SMPL translation, metres
    betas: np.ndarray  # (K,) shape vector of the source (SMPL betas or skeleton shape)
    gender: str = "neutral"
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        T = self.root_orient.shape[0]
        want = {"root_orient": (T, 3), "body_pose": (T, 23, 3), "trans": (T, 3)}
        for key, shape in want.items():
            got = getattr(self, key).shape
            if tuple(got) != shape:
                raise ValueError(f"{self.name}: {key} has shape {tuple(got)}, expected {shape}")
        if self.betas.ndim != 1:
            raise ValueError(f"{self.name}: betas must be (K,), got {tuple(self.betas.shape)}")

    @property
    def num_frames(self) -> int:
        return int(self.root_orient.shape[0])

    def slice(self, start: int, stop: int) -> "MotionSequence":
        meta = dict(self.meta)
        if start != 0:  # a procedural motion can be made again (glamr.data.synthetic) as a prefix only
            meta.pop("procedural", None)
        return MotionSequence(
            name=self.name, source=self.source, fps=self.fps,
            root_orient=self.root_orient[start:stop], body_pose=self.body_pose[start:stop],
            trans=self.trans[start:stop], betas=self.betas, gender=self.gender, meta=meta,
        )


def sequence_joints(body: torch.nn.Module, seq: MotionSequence, world: bool = True) -> np.ndarray:
    """Joint positions ``(T, 24, 3)`` of a sequence through ``body``; ``world=False`` drops root R and T."""
    with torch.no_grad():
        pose = torch.as_tensor(seq.body_pose, dtype=torch.float32)
        betas = torch.as_tensor(seq.betas, dtype=torch.float32)
        if world:
            out = body(pose, global_orient=torch.as_tensor(seq.root_orient, dtype=torch.float32), betas=betas,
                       transl=torch.as_tensor(seq.trans, dtype=torch.float32))
        else:
            out = body(pose, betas=betas)
    return out.joints.numpy()
