"""The fit's read-out on visible frames: the world root orientation the optimized camera saw.

The trajectory's orientation comes through the predicted egocentric rotation, which the regulariser holds
tightly to the predictor and so cannot follow the per-frame pelvis orientation that the estimator measures;
on visible frames the read-out takes it from the optimized camera and the estimator's camera-frame root R~
(``optim.observed_root_fade``, ``optim.observed_root_sigma``).
"""
from __future__ import annotations

import roma
import torch

from ..config.optim import OptimConfig
from ..geometry import invert, nearest_visible_index, smooth_rotations

__all__ = ["observed_root", "apply_observed_root"]


def observed_root(root_R: torch.Tensor, T_c2w: torch.Tensor, c_R: torch.Tensor, vis: torch.Tensor,
                  fade_frames: float, sigma: float) -> torch.Tensor:
    """World root orientations ``(T, 3, 3)`` that agree with what the camera saw.

    On visible frames the trajectory's ``root_R`` is turned by the correction that makes it the camera's
    orientation applied to the estimator's camera-frame root (``T_c2w @ c_R``), the correction smoothed over
    the visible frames by a Gaussian of ``sigma`` frames (0: exactly ``T_c2w @ c_R``); elsewhere by the
    correction of the nearest visible frame, faded towards none with ``exp(-distance / fade_frames)`` (no jump
    where a person disappears).
    """
    vis = vis.bool()
    if not bool(vis.any()):
        return root_R
    seen = T_c2w[:, :3, :3] @ c_R
    delta = roma.rotmat_to_rotvec(seen @ root_R.transpose(-1, -2))  # (T, 3) correction where visible
    if sigma > 0:
        delta = smooth_rotations(delta[:, None], vis, float(sigma))[:, 0]
    nearest = nearest_visible_index(vis)
    t = torch.arange(root_R.shape[0], device=nearest.device)
    w = torch.exp(-(t - nearest).abs().to(root_R.dtype) / max(float(fade_frames), 1e-6))
    return roma.rotvec_to_rotmat(delta[nearest] * w[:, None]) @ root_R


@torch.no_grad()
def apply_observed_root(res, inputs, optim: OptimConfig) -> None:
    """``res`` (a :class:`~glamr.optim.fitter.FitResult`) with every person's root orientation and joints
    turned by :func:`observed_root` over its track (in place)."""
    T_c2w = invert(res.T_w2c)
    for k in range(inputs.num_people):
        f = torch.nonzero(inputs.exists[k]).squeeze(-1)
        R = observed_root(res.root_R[k, f], T_c2w[f], inputs.est_c_R[k, f], inputs.vis[k, f],
                          float(optim.observed_root_fade), float(optim.observed_root_sigma))
        pelvis = res.joints[k, f, 0]
        res.joints[k, f] = torch.einsum("fij,fkj->fki", R, inputs.body_joints[k, f]) + pelvis[:, None]
        res.root_R[k, f] = R
