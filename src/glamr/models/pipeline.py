"""Joint use of the two networks: infill a person's body-pose track, then predict its global trajectory.

This is the input the global optimization (stage 5) needs: a complete body motion and an egocentric /
global trajectory per person, optionally several samples.
"""
from __future__ import annotations

from typing import Any

import torch

from .infiller import InfillerModule, infill
from .traj_pred import TrajPredModule, predict_trajectory

__all__ = ["infill_and_predict"]


@torch.no_grad()
def infill_and_predict(infiller: InfillerModule, traj_pred: TrajPredModule, body_pose: Any, vis_mask: Any,
                       betas: Any = None, num_samples: int = 1, *, mean: bool = False,
                       seed: int | None = None, **infill_kwargs: Any) -> dict[str, torch.Tensor]:
    """Infill ``body_pose (T, 23, 3)`` (axis-angle) where ``vis_mask (T,)`` is False, then predict trajectories.

    Each of the ``num_samples`` infilled motions gets one trajectory sample (``mean=True``: prior means for
    both networks, deterministic). ``infill_kwargs`` go to :func:`glamr.models.infiller.infill`
    (``window``, ``context``, ``lookahead``).

    Returns a dict of tensors with a leading sample dimension ``S``: ``body_pose (S, T, 23, 3)``,
    ``psi (S, T, 10)``, ``trans (S, T, 3)``, ``root_orient (S, T, 3)`` axis-angle, ``R (S, T, 3, 3)``;
    the trajectory starts at the origin with heading 0 (the optimization places it in the world).
    """
    gen = torch.Generator(device="cpu").manual_seed(seed) if seed is not None else None
    S = 1 if mean else int(num_samples)
    poses = infill(infiller, body_pose, vis_mask, S, mean=mean, generator=gen, **infill_kwargs)
    traj = predict_trajectory(traj_pred, poses.to(next(traj_pred.parameters()).device), betas=betas,
                              num_samples=1, mean=mean, generator=gen)
    return {"body_pose": poses, **{k: v[0] for k, v in traj.items()}}
