"""Shared by the real-data loaders: a ``PersonTrack`` from world ground truth, cameras and estimates."""
from __future__ import annotations

from typing import Any

import numpy as np
import torch

from ..geometry import matrix_to_aa, project_np
from .camera import world_to_camera
from .estimates import person_estimates
from .estimator import simulate_estimates
from .record import PersonTrack
from .visibility import bbox_from_points, box_inside_fraction

__all__ = ["make_track", "project_points", "root_orient_from_joints", "rigid_world_change", "estimates_meta"]


def estimates_meta(cfg: Any, body: Any, dataset: str) -> dict[str, Any]:
    """What a real-data scene record says about its stage-2 estimates (``meta`` keys ``estimates``,
    ``estimator``, ``body``, and a ``notes`` line when they are simulated, which the metrics report prints)."""
    body_name = "smpl" if getattr(body, "has_vertices", False) else "skeleton"
    meta: dict[str, Any] = {"estimates": str(cfg.estimates), "body": body_name}
    if cfg.estimates == "file":
        meta["estimator"] = f"{cfg.estimates_format} files ({cfg.estimates_dir})"
        return meta
    meta["estimator"] = f"simulated ({cfg.estimator.name} noise on the ground truth)"
    meta["notes"] = [f"{dataset}: stage-2 estimates are SIMULATED from the ground truth ({cfg.estimator.name} noise, "
                     f"body={body_name}), not an image-based estimator: do not compare with published {dataset} "
                     "tables; the paper's setting is dataset.estimates=file (HybrIK outputs) with body=smpl"]
    return meta


def project_points(T_w2c: np.ndarray, K: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points ``(T, N, 3)`` and pixels ``(T, N, 2)`` of world points with per-frame ``T_w2c``."""
    pc = np.einsum("tij,tnj->tni", T_w2c[:, :3, :3], pts) + T_w2c[:, None, :3, 3]
    uv = project_np(pc, K)
    return pc, uv


def root_orient_from_joints(joints: np.ndarray) -> np.ndarray:
    """Root orientation ``(T, 3)`` aa from SMPL-order joints: body x = right hip -> left hip, y = pelvis -> spine3."""
    x = joints[:, 1] - joints[:, 2]
    x /= np.linalg.norm(x, axis=-1, keepdims=True).clip(1e-9)
    y = joints[:, 9] - joints[:, 0]
    y -= (y * x).sum(-1, keepdims=True) * x
    y /= np.linalg.norm(y, axis=-1, keepdims=True).clip(1e-9)
    z = np.cross(x, y)
    return matrix_to_aa(torch.as_tensor(np.stack([x, y, z], -1))).numpy()


def rigid_world_change(A: np.ndarray, b: np.ndarray, root_orient, trans, pelvis_rest):
    """Root ``(T, 3)``, trans ``(T, 3)`` of a body under the world change ``x' = A x + b``."""
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = A, b
    ro, tr = world_to_camera(torch.as_tensor(root_orient, dtype=torch.float64),
                             torch.as_tensor(trans, dtype=torch.float64),
                             torch.as_tensor(T).expand(len(trans), 4, 4), torch.as_tensor(pelvis_rest, dtype=torch.float64))
    return ro.numpy(), tr.numpy()


def make_track(
    frames: np.ndarray, gt_joints: np.ndarray, T_w2c: np.ndarray, K: np.ndarray, image_size, cfg: Any, body: Any,
    rng: np.random.Generator, fps: float, gt_smpl: dict[str, np.ndarray] | None = None,
    estimates: dict[str, np.ndarray] | None = None, occluded: np.ndarray | None = None,
    uv_override: np.ndarray | None = None, pid: str = "", gender: str = "neutral",
) -> PersonTrack:
    """One track on ``frames`` (global indices) with GT joints ``(T, 24, 3)`` world and GT cameras ``(T, 4, 4)``.

    Visible = every joint in front and ``cfg.min_box_inside`` of the box in the image, and not ``occluded``.
    ``gt_smpl`` (root_orient, trans, body_pose, betas; world) enables simulated estimates; ``estimates`` is
    a per-frame dict of :func:`glamr.scenes.estimates.load_estimates`. ``uv_override`` ``(T, 24, 2)`` gives the
    joints' pixels in another image of size ``image_size`` (the Dynamic-H36M window) for boxes and keypoints.
    """
    w, h = (int(v) for v in image_size)
    jc, uv = project_points(T_w2c, K, gt_joints)
    if uv_override is not None:
        uv = uv_override
    front = jc[..., 2] > 0.1
    bbox = bbox_from_points(uv, 0.1, valid=front)
    vis = front.all(-1) & (box_inside_fraction(bbox, np.array([0.0, 0.0, w, h])) >= float(cfg.min_box_inside))
    if occluded is not None:
        vis &= ~occluded
    kw: dict[str, Any] = {}
    if gt_smpl is not None:
        kw = {"gt_body_pose": gt_smpl["body_pose"], "gt_root_orient": gt_smpl["root_orient"],
              "gt_trans": gt_smpl["trans"], "gt_betas": gt_smpl["betas"]}
    if estimates is not None:
        est = person_estimates(estimates, frames, vis)
        vis = est.pop("vis")
    else:
        if gt_smpl is None:
            from ..utils.errors import UserError

            raise UserError("dataset.estimates=simulated needs SMPL ground truth; use dataset.estimates=file")
        j0 = body.rest_joints(torch.as_tensor(gt_smpl["betas"], dtype=torch.float32))[0].double()
        ro_c, tr_c = world_to_camera(torch.as_tensor(gt_smpl["root_orient"], dtype=torch.float64),
                                     torch.as_tensor(gt_smpl["trans"], dtype=torch.float64),
                                     torch.as_tensor(T_w2c, dtype=torch.float64), j0)
        est = simulate_estimates(ro_c.numpy(), tr_c.numpy(), gt_smpl["body_pose"], np.asarray(gt_smpl["betas"], np.float64),
                                 jc, vis, K, (w, h), fps, cfg.estimator, rng, body)
        if uv_override is not None:  # keypoints = the given pixels + the estimator's 2D noise
            e = cfg.estimator
            kp = uv + rng.normal(size=uv.shape) * float(e.kp_noise_px)
            conf = rng.uniform(float(e.kp_conf_min), 1.0, size=uv.shape[:2]) if e.kp_conf_min < 1 else np.ones(uv.shape[:2])
            conf[rng.random(size=conf.shape) < float(e.kp_drop_prob)] = 0.0
            on = (kp[..., 0] >= 0) & (kp[..., 0] < w) & (kp[..., 1] >= 0) & (kp[..., 1] < h) & front & vis[:, None]
            est["kp2d"] = np.where(vis[:, None, None], np.concatenate([kp, np.where(on, conf, 0.0)[..., None]], -1),
                                   0.0).astype(np.float32)
    return PersonTrack(frames=frames, bbox=bbox, vis=vis, **est, gt_joints=gt_joints, id=pid, gender=gender, **kw)
