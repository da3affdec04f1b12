"""Stage 5, step 2: the starting point of the fit from a :class:`~glamr.optim.prepare.SceneBatch`.

The trajectory prior psi_hat (the predictor's, every person placed in the world of the most visible one; or
the static-camera trajectory), the cameras (Eq. 1, or one static level camera), and the observed start where
the scene carries a measured camera motion (``cam_rel``). Where nothing is measured and people are seen together,
``optim.camera_init`` picks the start: ``drift`` (the predicted paths corrected by where those people stand
relative to each other, :func:`~glamr.optim.camera_init.drift_corrected`; prior and start), ``consensus`` (the
consensus cameras and the observed start) or ``eq1``.
"""
from __future__ import annotations

from typing import Mapping

import numpy as np
import torch

from ..config.optim import MethodConfig, OptimConfig
from ..geometry import (
    compose,
    heading_angle,
    rot_z,
    wrap_angle,
    ego_to_global,
    global_to_ego,
    interpolate_linear,
    invert as invert_rigid,
    make_transform,
    matrix_to_aa,
    aa_to_matrix,
    rotation_between,
    slerp_fill,
    smooth_visible,
)
from ..scenes.record import SceneRecord
from .camera_init import (chain_cameras, consensus_cameras, drift_corrected, implied_cameras, init_cameras,
                          placement_to_reference, pose_matrix)
from .fitter import FitInputs
from .losses import chain_prefix
from .prepare import SceneBatch

__all__ = ["initialise", "static_camera", "observed_psi", "unseen_winding", "measured_camera_motion",
           "camera_motion_mode"]


def static_camera(b: SceneBatch) -> torch.Tensor:
    """One level camera-to-world ``(4, 4)``: gravity from the people's estimated up axes, ground under their feet.

    The camera's rotation brings the mean estimated body-up direction (camera frame) onto world z; its
    height puts the median lowest joint of the visible people on z = 0. Yaw and ground position are free
    (the evaluation protocols remove them).
    """
    seen = [k for k in range(b.num_people) if bool(b.vis[k].any())]
    if not seen:
        return torch.eye(4)
    up = torch.cat([b.c_R[k][b.vis[k]][:, :, 1] for k in seen]).mean(0)  # body y axis in camera coordinates
    up = up / up.norm().clamp(min=1e-9)
    R = rotation_between(up, torch.tensor([0.0, 0.0, 1.0]))
    lows = []
    for k in seen:
        v = b.vis[k]
        joints_c = torch.einsum("tij,tkj->tki", b.c_R[k][v], b.body_joints[k][v]) + b.c_pelvis[k][v][:, None]
        lows.append((joints_c @ R.T)[..., 2].amin(-1))
    return make_transform(R, torch.tensor([0.0, 0.0, -float(torch.cat(lows).median())]))


def _camera_trajectory(b: SceneBatch, k: int, C: torch.Tensor) -> torch.Tensor:
    """Person ``k``'s egocentric trajectory ``(T_k, 10)`` from the camera-frame estimate through the fixed
    camera ``C`` (c2w), interpolated over frames where the person is not visible."""
    f = b.frames(k)
    vis = b.vis[k, f]
    R_w = C[:3, :3] @ b.c_R[k, f]
    pelvis_w = b.c_pelvis[k, f] @ C[:3, :3].T + C[:3, 3]
    aa = matrix_to_aa(R_w)
    aa = slerp_fill(aa[None, :, None, :], vis[None])[0, :, 0] if bool(vis.any()) else aa
    pelvis_w = interpolate_linear(pelvis_w, vis)
    return global_to_ego(pelvis_w - b.j0[k], aa_to_matrix(aa))


def _place(b: SceneBatch, psi_list: list[torch.Tensor]) -> list[torch.Tensor]:
    """Every person's egocentric trajectory ``(T_k, 10)`` in the world of the most visible person (yaw + xy)."""
    frames = [b.frames(k) for k in range(b.num_people)]
    cams, globs = [], []
    for k, psi in enumerate(psi_list):
        trans, R = ego_to_global(psi)
        f = frames[k]
        cams.append(implied_cameras(pose_matrix(R, trans + b.j0[k]), pose_matrix(b.c_R[k, f], b.c_pelvis[k, f])))
        globs.append((trans, R))
    ref = int(np.argmax([int(b.vis[k].sum()) for k in range(b.num_people)]))
    F_ref = frames[ref]
    out = []
    for k, psi in enumerate(psi_list):
        if k == ref:
            out.append(psi)
            continue
        # compare on the global frame axis, over the union of the two tracks' frames
        fk = frames[k]
        lo, hi = int(min(F_ref[0], fk[0])), int(max(F_ref[-1], fk[-1]))
        n = hi - lo + 1
        eye = torch.eye(4).expand(n, 4, 4).clone()
        C_ref, C_p = eye.clone(), eye.clone()
        v_ref = torch.zeros(n, dtype=torch.bool)
        v_p = torch.zeros(n, dtype=torch.bool)
        C_ref[F_ref - lo], v_ref[F_ref - lo] = cams[ref], b.vis[ref, F_ref]
        C_p[fk - lo], v_p[fk - lo] = cams[k], b.vis[k, fk]
        A = placement_to_reference(C_p, v_p, C_ref, v_ref)
        trans, R = globs[k]
        pelvis = trans + b.j0[k]
        out.append(global_to_ego(pelvis @ A[:3, :3].T + A[:3, 3] - b.j0[k], A[:3, :3] @ R))
    return out


def _padded_psi(b: SceneBatch, psi_list: list[torch.Tensor]) -> torch.Tensor:
    P, F = b.exists.shape
    psi = torch.zeros(P, F, 10)
    psi[..., 4], psi[..., 7] = 1.0, 1.0  # identity rotation in 6D where a person does not exist
    for k, ps in enumerate(psi_list):
        psi[k, b.frames(k)] = ps.to(psi.dtype)
    return psi


def observed_psi(x: Mapping[str, torch.Tensor], T_c2w: torch.Tensor, sigma: float = 0.0) -> torch.Tensor:
    """Egocentric trajectories ``(P, F, 10)`` that follow the people as the cameras ``T_c2w`` see them.

    ``x`` holds ``c_R``, ``c_pelvis``, ``j0``, ``vis``, ``exists`` (the track spans) and the prior ``psi``
    (``(P, F, ...)``, zero before a track as ``_padded_psi`` pads it). On a visible frame the
    root is the camera-frame estimate placed by that frame's camera, the track's first frame included (where
    the person is and faces in the world); between visible frames, and before the first / after the last, the
    prior's motion continues from the neighbouring observed frames (ground position and heading; its height
    and tilt kept), blended linearly across a gap so that the path joins both ends. The starting point when the
    cameras come from measured motion or are static: the predictor's trajectory can be metres and tens of
    degrees off those cameras, further than the trajectory offsets move in a few hundred steps, and a track
    placed off its observations would be pulled back frame by frame (a drift) instead of as a whole.
    ``sigma`` (frames): the observed root positions are first smoothed over each track's visible frames by a
    local-linear Gaussian (:func:`glamr.geometry.smooth_visible`; an estimate's per-frame depth error would
    otherwise zigzag the world path; 0: off).
    """
    P_w = compose(T_c2w[None], pose_matrix(x["c_R"], x["c_pelvis"]))  # (P, F, 4, 4)
    o_trans = P_w[..., :3, 3] - x["j0"][:, None]
    o_R = P_w[..., :3, :3]
    p_trans, p_R = ego_to_global(x["psi"])
    vis = x["vis"]
    exists = x["exists"] | vis
    out = x["psi"].clone()
    for k in range(vis.shape[0]):
        fr = torch.nonzero(exists[k]).squeeze(-1)
        seen = torch.nonzero(vis[k]).squeeze(-1)
        if len(fr) == 0 or len(seen) == 0:
            continue
        lo, hi = int(fr[0]), int(fr[-1]) + 1
        o_trans[k] = smooth_visible(o_trans[k], vis[k], sigma)
        trans, R = p_trans[k, lo:hi].clone(), p_R[k, lo:hi].clone()
        yaw_p = heading_angle(p_R[k, lo:hi])
        yaw_o = heading_angle(o_R[k, lo:hi])

        def carry(a: int, idx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            """The prior's motion over frames ``idx`` (track-relative) moved rigidly onto observed frame ``a``:
            ground positions (..., 2) and the yaw change to apply."""
            dyaw = wrap_angle(yaw_o[a] - yaw_p[a])
            xy = o_trans[k, lo + a, :2] + (trans[idx, :2] - trans[a, :2]) @ rot_z(dyaw)[:2, :2].T
            return xy, dyaw.expand(len(idx))

        sv = (seen - lo).tolist()  # visible frames lie inside the span (exists includes vis)
        new_xy, new_dyaw = trans[:, :2].clone(), torch.zeros(hi - lo)
        ar = torch.arange(hi - lo)
        head, tail = ar[: sv[0]], ar[sv[-1] + 1:]
        if len(head):
            new_xy[head], new_dyaw[head] = carry(sv[0], head)
        if len(tail):
            new_xy[tail], new_dyaw[tail] = carry(sv[-1], tail)
        for a, b in zip(sv[:-1], sv[1:]):
            if b - a > 1:
                idx = ar[a + 1: b]
                xa, ya = carry(a, idx)
                xb, yb = carry(b, idx)
                w = ((idx - a).to(trans.dtype) / (b - a))[:, None]
                new_xy[idx] = (1 - w) * xa + w * xb
                new_dyaw[idx] = ya + w[:, 0] * wrap_angle(yb - ya)
        R = rot_z(new_dyaw) @ R
        trans = torch.cat([new_xy, trans[:, 2:]], -1)
        s_idx = torch.as_tensor(sv)
        trans[s_idx], R[s_idx] = o_trans[k, lo + s_idx], o_R[k, lo + s_idx]
        # the padding before the track sums to the origin, so the first entry is the absolute placement; a hole
        # in the track keeps the padding's zero step, so each entry after it steps from the last existing frame
        ex = fr - lo
        out[k, fr] = global_to_ego(trans[ex], R[ex])
    return out


def unseen_winding(psi: torch.Tensor, exists: torch.Tensor, vis: torch.Tensor, T_c2w: torch.Tensor,
                   c_R: torch.Tensor, trust: float) -> torch.Tensor:
    """``psi`` ``(P, F, 10)`` with each unseen stretch between two sightings re-wound by whole turns.

    Over a stretch of frames where person k is not seen, between visible frames a and b, the cameras ``T_c2w``
    (c2w ``(F, 4, 4)``) and the camera-frame root ``c_R`` ``(P, F, 3, 3)`` give the heading change only up to
    whole turns: ``d + 2 pi m`` with ``d`` in (-pi, pi]. The stretch's turn is taken as the one nearest to
    ``trust`` times the prior's own net turn there (its unwrapped heading from a to b): the most likely turn
    when the prior's turn and no turn at all are two guesses with variances in the ratio
    ``(1 - trust) : trust`` (0: the short way round; 1: the prior's winding, psi unchanged). Where the prior's
    turn is more than half a turn from that one, the stretch is re-wound by whole turns, spread linearly over
    its frames (the global steps turned with it, and the end-point mismatch that makes spread linearly over
    the stretch), so every frame outside the stretch keeps its position and orientation; the fit corrects the
    rest within half a turn. A predictor that reads a slowly moving infilled body as turning on the spot
    winds such a person round several times while nobody sees them.
    """
    trans, R = ego_to_global(psi)
    out = psi.clone()
    obs = heading_angle(T_c2w[None, :, :3, :3] @ c_R)  # (P, F), meaningful on visible frames
    for k in range(psi.shape[0]):
        fr = torch.nonzero(exists[k]).squeeze(-1)
        seen = torch.nonzero(vis[k] & exists[k]).squeeze(-1).tolist()
        if len(seen) < 2:
            continue
        lo, hi = int(fr[0]), int(fr[-1]) + 1
        head = torch.cumsum(psi[k, :, 3], 0)[lo:hi]  # the prior's heading, unwrapped (ego_to_global's phi)
        tr, Rk = trans[k, lo:hi].clone(), R[k, lo:hi].clone()
        changed = False
        for a, b in zip(seen[:-1], seen[1:]):
            if b - a < 2:
                continue
            turn_prior = head[b - lo] - head[a - lo]
            seen_turn = wrap_angle(obs[k, b] - obs[k, a])  # in (-pi, pi]; the stretch's turn, up to whole turns
            turn = seen_turn + 2 * np.pi * torch.round((trust * turn_prior - seen_turn) / (2 * np.pi))
            turns = torch.round((turn_prior - turn) / (2 * np.pi))
            if turns == 0:
                continue
            idx = torch.arange(a + 1 - lo, b + 1 - lo)
            w = (idx - (a - lo)).to(psi.dtype) / (b - a)
            Rz = rot_z(-2 * np.pi * turns * w)
            steps = tr[idx] - tr[idx - 1]
            steps = torch.cat([(Rz[:, :2, :2] @ steps[:, :2, None])[..., 0], steps[:, 2:]], -1)
            path = tr[a - lo] + torch.cumsum(steps, 0)
            tr[idx] = path - w[:, None] * (path[-1] - tr[b - lo])
            Rk[idx] = Rz @ Rk[idx]
            changed = True
        if changed:
            ex = fr - lo
            out[k, fr] = global_to_ego(tr[ex], Rk[ex])
    return out


def measured_camera_motion(scene: SceneRecord) -> tuple[float, float] | None:
    """The scene's measured camera motion integrated over the clip: ``(degrees, metres)``, the largest rotation
    and the largest camera displacement of any frame from the first (unmeasured steps count as no motion);
    None where the scene carries no measured step (``cam_rel_w`` all 0 or absent)."""
    if scene.cam_rel is None or not bool((np.asarray(scene.cam_rel_w) > 0).any()):
        return None
    rel = torch.as_tensor(scene.cam_rel, dtype=torch.float64)
    rel = torch.where(torch.as_tensor(scene.cam_rel_w > 0)[:, None, None], rel, torch.eye(4, dtype=torch.float64))
    M = chain_prefix(rel)  # T_{c_t <- c_0}
    cos = ((M[:, 0, 0] + M[:, 1, 1] + M[:, 2, 2] - 1) / 2).clamp(-1.0, 1.0)
    deg = float(torch.rad2deg(torch.acos(cos)).max())
    metres = float(invert_rigid(M)[:, :3, 3].norm(dim=-1).max())  # camera t's centre in camera 0's frame
    return deg, metres


def camera_motion_mode(scene: SceneRecord, method: MethodConfig, optim: OptimConfig) -> dict:
    """Whether the fit takes one camera for the whole clip: ``{"mode": static|moving, "by": ..., "deg", "m"}``.

    ``by``: ``method`` (``method.camera=static``), ``forced`` (``optim.camera_motion`` static | moving),
    ``measured`` (auto: the measured motion, :func:`measured_camera_motion`, stays within
    ``optim.static_max_deg`` and ``optim.static_max_m``, or not), ``unmeasured`` (auto without a measurement:
    moving), ``no_optimization`` (a method that does not optimize keeps its own cameras: moving).
    """
    motion = measured_camera_motion(scene)
    deg, m = motion if motion is not None else (None, None)
    out = {"deg": deg, "m": m}
    if method.camera == "static":
        return {"mode": "static", "by": "method", **out}
    if not method.optimize:
        return {"mode": "moving", "by": "no_optimization", **out}
    if optim.camera_motion != "auto":
        return {"mode": optim.camera_motion, "by": "forced", **out}
    if motion is None:
        return {"mode": "moving", "by": "unmeasured", **out}
    still = deg <= float(optim.static_max_deg) and m <= float(optim.static_max_m)
    return {"mode": "static" if still else "moving", "by": "measured", **out}


def _level_camera_facing(C_level: torch.Tensor, C_ref: torch.Tensor) -> torch.Tensor:
    """``C_level`` (a level c2w camera) turned about world z to look the way ``C_ref`` looks, placed at
    ``C_ref``'s ground position (its height kept): one static camera in the world of the prior."""
    fl, fr = C_level[:3, 2], C_ref[:3, 2]  # optical axes in the world
    yaw = torch.atan2(fr[1], fr[0]) - torch.atan2(fl[1], fl[0])
    c, s = torch.cos(yaw), torch.sin(yaw)
    Rz = torch.stack([torch.stack([c, -s, c * 0]), torch.stack([s, c, c * 0]),
                      torch.tensor([0.0, 0.0, 1.0], dtype=C_level.dtype)])
    pos = torch.cat([C_ref[:2, 3], C_level[2:3, 3]])
    return make_transform(Rz @ C_level[:3, :3], pos)


def initialise(b: SceneBatch, scene: SceneRecord, method: MethodConfig, optim: OptimConfig,
               mode: dict | None = None) -> FitInputs:
    """The :class:`FitInputs` of ``b``: trajectory prior, starting cameras, and the observed start.

    ``mode``: :func:`camera_motion_mode` (computed here when None). A static clip fitted with ``method.camera
    = eq1`` starts from the level camera of :func:`static_camera` turned and placed like the Eq. 1 camera of
    the first frame where someone is seen, and the trajectories start where that camera sees the people.
    An optimizing method's prior then takes each unseen stretch round the way :func:`unseen_winding` picks from
    the starting cameras (``optim.unseen_turn_trust``), before the start is built from it.
    """
    F = b.exists.shape[1]
    mode = camera_motion_mode(scene, method, optim) if mode is None else mode
    static = mode["mode"] == "static"
    C_static = static_camera(b)
    if method.trajectory == "predictor":
        psi_list = _place(b, [b.psi_pred[k, b.frames(k)] for k in range(b.num_people)])
    else:
        psi_list = [_camera_trajectory(b, k, C_static) for k in range(b.num_people)]
    psi = _padded_psi(b, psi_list)
    if method.camera == "static":
        T_c2w = C_static.expand(F, 4, 4).clone()
    else:
        trans0, R0 = ego_to_global(psi)
        P_g = pose_matrix(R0, trans0 + b.j0[:, None])
        P_c = pose_matrix(b.c_R, b.c_pelvis)
        C_imp = implied_cameras(P_g, P_c)
        T_c2w = init_cameras(C_imp, b.vis, gaps=optim.camera_gaps if method.optimize else "copy")
    cam_rel = cam_rel_w = None
    start = None  # where the trajectories start: None (psi_hat), "prior" (psi) or "observed" (observed_psi)
    seen = b.vis.any(0).nonzero()
    anchor = int(seen[0]) if len(seen) else 0
    if scene.cam_rel is not None and method.camera != "static" and float(np.max(scene.cam_rel_w, initial=0)) > 0:
        cam_rel = torch.as_tensor(scene.cam_rel, dtype=torch.float32)
        cam_rel_w = torch.as_tensor(scene.cam_rel_w, dtype=torch.float32)
        if method.optimize and not static:  # start from the measured motion, anchored where someone is first seen
            T_c2w = chain_cameras(T_c2w, cam_rel, cam_rel_w, anchor)
            start = "observed"
    elif (method.optimize and not static and method.camera != "static" and optim.camera_init != "eq1"
          and bool((b.vis.sum(0) >= 2).any())):  # only people seen together show the camera apart from a drift
        if optim.camera_init == "drift":  # the prior and the start: the predicted paths, corrected
            P_g = drift_corrected(b.vis, P_g, P_c, T_c2w)
            psi = _padded_psi(b, [global_to_ego(P_g[k, b.frames(k), :3, 3] - b.j0[k], P_g[k, b.frames(k), :3, :3])
                                  for k in range(b.num_people)])
            C_imp = implied_cameras(P_g, P_c)
            T_c2w = consensus_cameras(C_imp, b.vis, P_g, P_c, init_cameras(C_imp, b.vis, gaps=optim.camera_gaps))
            start = "prior"
        else:
            T_c2w = consensus_cameras(C_imp, b.vis, P_g, P_c, T_c2w)
            start = "observed"
    if static and method.camera != "static":
        T_c2w = _level_camera_facing(C_static, T_c2w[anchor]).expand(F, 4, 4).clone()
        start = "observed"
    if method.optimize and optim.unseen_turn_trust < 1:
        psi = unseen_winding(psi, b.exists, b.vis, T_c2w, b.c_R, float(optim.unseen_turn_trust))
    psi_init = None
    if start is not None:
        psi_init = psi if start == "prior" else observed_psi(
            dict(c_R=b.c_R, c_pelvis=b.c_pelvis, j0=b.j0, vis=b.vis, exists=b.exists, psi=psi), T_c2w,
            optim.observed_smooth_sigma)
    return FitInputs(K=torch.as_tensor(scene.K, dtype=torch.float32), exists=b.exists, vis=b.vis, psi_hat=psi,
                     body_joints=b.body_joints, j0=b.j0, kp2d=b.kp2d, est_c_pelvis=b.c_pelvis, est_c_R=b.c_R,
                     T_c2w_init=T_c2w, cam_rel=cam_rel, cam_rel_w=cam_rel_w, psi_init=psi_init,
                     static_camera=static)
