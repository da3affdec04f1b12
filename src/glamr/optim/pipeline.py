"""Per-sequence pipeline: scene record -> infilled motion + predicted trajectories -> camera init -> fit.

A *method* config picks each stage, so the full method and every baseline run through the same code:

    infill:     model | slerp            (the motion infiller, or slerp between visible frames)
    trajectory: predictor | camera       (the trajectory predictor, or the static-camera trajectory)
    camera:     eq1 | static             (Eq. 1 from the people, or one level camera that never moves)
    optimize:   true | false             (run the staged global optimization)

``glamr``: model / predictor / eq1 / true. ``no_opt``: the same without optimization. ``no_infiller``:
slerp. ``no_traj_pred``: camera trajectory + optimization. ``cam_only``: slerp / camera / static / false.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
import roma
import torch

from ..body import BodyModel
from ..eval.results import ResultRecord
from ..geometry import (
    aa_to_matrix,
    compose,
    ego_to_global,
    global_to_ego,
    invert,
    make_transform,
    matrix_to_aa,
)
from ..models.baselines import slerp_infill
from ..scenes.record import PersonTrack, SceneRecord
from .camera_init import chain_cameras, implied_cameras, init_cameras, placement_to_reference, pose_matrix
from .fitter import FitInputs, GlobalFitter, Stage

log = logging.getLogger(__name__)

__all__ = ["MethodSpec", "PersonPrep", "prepare_person", "optimize_scene", "static_camera", "interpolate_track"]


@dataclass
class MethodSpec:
    name: str
    infill: str = "model"
    trajectory: str = "predictor"
    camera: str = "eq1"
    optimize: bool = True

    @classmethod
    def from_config(cls, name: str, c: Mapping[str, Any]) -> "MethodSpec":
        spec = cls(name=name, infill=str(c.get("infill", "model")), trajectory=str(c.get("trajectory", "predictor")),
                   camera=str(c.get("camera", "eq1")), optimize=bool(c.get("optimize", True)))
        for key, allowed in (("infill", ("model", "slerp")), ("trajectory", ("predictor", "camera")),
                             ("camera", ("eq1", "static"))):
            if getattr(spec, key) not in allowed:
                raise ValueError(f"methods.{name}.{key}={getattr(spec, key)!r}: choose one of {list(allowed)}")
        return spec


@dataclass
class PersonPrep:
    """One person's inputs over its track (T frames): numpy float32 unless noted."""

    index: int
    frames: np.ndarray  # (T,) global frame indices
    vis: np.ndarray  # (T,) bool
    body_pose: np.ndarray  # (T, 23, 3) complete (infilled) body pose
    betas: np.ndarray  # (K,)
    c_R: np.ndarray  # (T, 3, 3) estimated camera-frame root orientation (valid where vis)
    c_pelvis: np.ndarray  # (T, 3) estimated camera-frame pelvis
    kp2d: np.ndarray  # (T, 24, 3)
    j0: np.ndarray  # (3,) rest pelvis
    body_joints: np.ndarray  # (T, 24, 3) root-relative joints (identity root orientation)
    psi_hat: np.ndarray | None = None  # (T, 10) predicted egocentric trajectory (starts at the origin)
    samples_body_pose: np.ndarray | None = None  # (S, T, 23, 3)


def interpolate_track(x: torch.Tensor, vis: torch.Tensor) -> torch.Tensor:
    """Linear interpolation of ``x`` ``(T, D)`` over frames where ``vis`` is false (ends held)."""
    T = x.shape[0]
    idx = torch.arange(T, dtype=x.dtype)
    v = torch.nonzero(vis).squeeze(-1)
    if v.numel() == 0:
        return x.clone()
    out = x.clone()
    xs = idx[v]
    pos = torch.searchsorted(xs.contiguous(), idx.contiguous()).clamp(1, max(v.numel() - 1, 1))
    if v.numel() == 1:
        return x[v].expand(T, *x.shape[1:]).clone()
    lo, hi = pos - 1, pos
    w = ((idx - xs[lo]) / (xs[hi] - xs[lo]).clamp(min=1e-9)).clamp(0.0, 1.0)
    interp = x[v[lo]] * (1 - w)[:, None] + x[v[hi]] * w[:, None]
    out[~vis] = interp[~vis]
    return out


def smooth_pose(body_pose: torch.Tensor, vis: torch.Tensor, sigma: float) -> torch.Tensor:
    """Gaussian temporal smoothing (``sigma`` frames) of joint rotations ``(T, J, 3)`` over visible frames.

    Quaternions are sign-aligned from one visible frame to the next, averaged with a visibility-weighted
    Gaussian window (so invisible frames neither contribute nor change) and renormalised. Frame-wise estimator jitter otherwise
    reaches the trajectory predictor, which reads heading change from small joint motions (feet, hips).
    """
    if sigma <= 0 or body_pose.shape[0] < 2 or not bool(vis.any()):
        return body_pose
    q = roma.rotvec_to_unitquat(body_pose.double())  # (T, J, 4)
    iv = torch.nonzero(vis).squeeze(-1)  # signs chained over the visible frames (gaps hold no rotation)
    qv = q[iv]
    sign = torch.where((qv[1:] * qv[:-1]).sum(-1) < 0, -1.0, 1.0).to(q.dtype)
    q = q.clone()
    q[iv] = qv * torch.cat([torch.ones_like(sign[:1]), torch.cumprod(sign, 0)])[..., None]
    r = int(math.ceil(3 * sigma))
    k = torch.exp(-0.5 * (torch.arange(-r, r + 1, dtype=q.dtype) / sigma) ** 2)
    w = vis.to(q.dtype)
    T = q.shape[0]

    def conv(x: torch.Tensor) -> torch.Tensor:  # (T, C) along time, zero padding
        y = torch.nn.functional.conv1d(x.T[:, None], k[None, None], padding=r)[:, 0].T
        return y[:T]

    num = conv((q * w[:, None, None]).reshape(T, -1)).reshape(q.shape)
    den = conv(w[:, None])[:, :, None]
    out = num / den.clamp(min=1e-9)
    out = out / out.norm(dim=-1, keepdim=True).clamp(min=1e-12)
    out = torch.where(vis[:, None, None], roma.unitquat_to_rotvec(out).to(body_pose.dtype), body_pose)
    return out


def predict_at_fps(traj_pred: Any, body_pose: torch.Tensor, betas: torch.Tensor, fps: float,
                   generator: torch.Generator | None = None) -> torch.Tensor:
    """Mean egocentric trajectory ``(T, 10)`` of ``body_pose`` ``(T, 23, 3)`` filmed at ``fps``.

    The predictor works at the canonical 30 fps (its per-frame steps mean 1/30 s): other frame rates are
    resampled to 30 fps (slerp), predicted, and the global trajectory is resampled back to the frame times.
    """
    from ..data.record import MotionSequence
    from ..data.resample import CANONICAL_FPS, resample_sequence, resample_times, slerp_rotvec
    from ..models.traj_pred import predict_trajectory

    T = int(body_pose.shape[0])
    kw = dict(betas=betas, num_samples=1, mean=True, generator=generator)
    if T < 2 or abs(float(fps) - CANONICAL_FPS) < 0.01 * CANONICAL_FPS:
        return predict_trajectory(traj_pred, body_pose, **kw)["psi"][0]
    z = np.zeros((T, 3), np.float32)
    seq = resample_sequence(MotionSequence(name="", source="", fps=float(fps), root_orient=z,
                                           body_pose=body_pose.numpy(), trans=z, betas=betas.numpy()))
    psi30 = predict_trajectory(traj_pred, torch.as_tensor(seq.body_pose, dtype=body_pose.dtype), **kw)["psi"][0]
    trans30, R30 = ego_to_global(psi30.double())
    i0, alpha = resample_times(psi30.shape[0], CANONICAL_FPS, float(fps))
    keep = np.arange(T).clip(max=len(i0) - 1)  # the last frame(s) past the 30 fps samples: hold
    i0, alpha = i0[keep], torch.as_tensor(alpha[keep])
    i1 = np.minimum(i0 + 1, psi30.shape[0] - 1)
    trans = trans30[i0] * (1 - alpha)[:, None] + trans30[i1] * alpha[:, None]
    R = aa_to_matrix(slerp_rotvec(matrix_to_aa(R30[i0]), matrix_to_aa(R30[i1]), alpha))
    return global_to_ego(trans, R).to(psi30.dtype)


#: how :func:`observed_root` fills the frames between two sightings (``optim.observed_root_gaps``)
OBSERVED_ROOT_GAPS = ("fade", "interpolate")


def observed_root(root_R: torch.Tensor, T_c2w: torch.Tensor, c_R: torch.Tensor, vis: torch.Tensor,
                  fade_frames: float = 15.0, sigma: float = 0.0, gaps: str = "fade") -> torch.Tensor:
    """World root orientations ``(T, 3, 3)`` that agree with what the camera saw.

    On visible frames the trajectory's ``root_R`` is turned by the correction that makes it the camera's
    orientation applied to the estimator's camera-frame root (``T_c2w @ c_R``), the correction smoothed over
    the visible frames by a Gaussian of ``sigma`` frames (0: exactly ``T_c2w @ c_R``; smoothing keeps the
    estimator's frame-to-frame noise out); elsewhere by the correction of the nearest visible frame, faded
    towards none with ``exp(-distance / fade_frames)`` (no jump where a person disappears); with
    ``gaps="interpolate"``, frames between two visible ones take the geodesic interpolation of the two
    corrections instead (the error is known at both ends of the gap). The trajectory's
    orientation comes through the predicted egocentric rotation, which the regulariser holds tightly to the
    predictor and so cannot follow the per-frame pelvis orientation that the estimator measures.
    """
    if gaps not in OBSERVED_ROOT_GAPS:
        raise ValueError(f"observed_root gaps={gaps!r}: choose one of {list(OBSERVED_ROOT_GAPS)}")
    vis = vis.bool()
    if not bool(vis.any()):
        return root_R
    seen = T_c2w[:, :3, :3] @ c_R
    delta = roma.rotmat_to_rotvec(seen @ root_R.transpose(-1, -2))  # (T, 3) correction where visible
    if sigma > 0:
        delta = smooth_pose(delta[:, None], vis, float(sigma))[:, 0]
    T = root_R.shape[0]
    iv = torch.nonzero(vis).squeeze(-1)
    t = torch.arange(T, device=iv.device)
    nearest = iv[(t[:, None] - iv[None]).abs().argmin(-1)]
    w = torch.exp(-(t - nearest).abs().to(root_R.dtype) / max(float(fade_frames), 1e-6))
    corr = roma.rotvec_to_rotmat(delta[nearest] * w[:, None])
    if gaps == "interpolate" and iv.numel() > 1:
        pos = torch.searchsorted(iv, t, right=True)  # first visible frame after t
        inner = (pos > 0) & (pos < iv.numel()) & ~vis
        a, b = iv[(pos - 1).clamp(min=0)][inner], iv[pos.clamp(max=iv.numel() - 1)][inner]
        Ca, Cb = roma.rotvec_to_rotmat(delta[a]), roma.rotvec_to_rotmat(delta[b])
        u = ((t[inner] - a) / (b - a)).to(root_R.dtype)[:, None]
        corr = corr.clone()
        corr[inner] = Ca @ roma.rotvec_to_rotmat(u * roma.rotmat_to_rotvec(Ca.transpose(-1, -2) @ Cb))
    return corr @ root_R


def prepare_person(i: int, p: PersonTrack, body: BodyModel, spec: MethodSpec, infiller: Any = None,
                   traj_pred: Any = None, num_samples: int = 0, seed: int = 0,
                   pose_smooth_sigma: float = 0.0, fps: float = 30.0, root_smooth_sigma: float = 0.0) -> PersonPrep:
    """Infill and (optionally) predict one person's track (visible poses smoothed by ``pose_smooth_sigma``,
    the camera-frame root orientation R~ by ``root_smooth_sigma``; ``fps``: the track's frame rate, see
    :func:`predict_at_fps`)."""
    dt = torch.float32
    vis = torch.as_tensor(p.vis, dtype=torch.bool)
    pose = smooth_pose(torch.as_tensor(np.nan_to_num(p.est_body_pose), dtype=dt), vis, float(pose_smooth_sigma))
    betas = torch.as_tensor(p.est_betas, dtype=dt)
    samples = None
    if not bool(vis.any()):
        full = torch.zeros_like(pose)
    elif spec.infill == "model":
        from ..models.infiller import infill

        g = torch.Generator().manual_seed(seed)
        full = infill(infiller, pose, vis, 1, mean=True, generator=g)[0]
        if num_samples > 0:
            samples = infill(infiller, pose, vis, num_samples, mean=False, generator=g).numpy()
    else:
        full = slerp_infill(pose[None], vis[None])[0]
    with torch.no_grad():
        rest = body.rest_joints(betas[None])[0] if betas.numel() else body.rest_joints(None)
        j0 = rest[0].to(dt)
        body_joints = body(full, betas=betas if betas.numel() else None).joints - j0
    c_R = aa_to_matrix(smooth_pose(torch.as_tensor(np.nan_to_num(p.est_root_orient), dtype=dt)[:, None], vis,
                                   float(root_smooth_sigma))[:, 0])
    c_pelvis = torch.as_tensor(np.nan_to_num(p.est_trans), dtype=dt) + j0
    psi_hat = None
    if spec.trajectory == "predictor" and bool(vis.any()):
        g = torch.Generator().manual_seed(seed + 1)
        psi_hat = predict_at_fps(traj_pred, full, betas, fps, g).to(dt).numpy()
    return PersonPrep(index=i, frames=np.asarray(p.frames), vis=np.asarray(p.vis, bool), body_pose=full.numpy(),
                      betas=betas.numpy(), c_R=c_R.numpy(), c_pelvis=c_pelvis.numpy(),
                      kp2d=np.asarray(p.kp2d, np.float32), j0=j0.numpy(), body_joints=body_joints.numpy(),
                      psi_hat=psi_hat, samples_body_pose=samples)


def static_camera(preps: list[PersonPrep]) -> torch.Tensor:
    """One level camera-to-world ``(4, 4)``: gravity from the people's estimated up axes, ground under their feet.

    The camera's rotation brings the mean estimated body-up direction (camera frame) onto world z; its
    height puts the median lowest joint of the visible people on z = 0. Yaw and ground position are free
    (the evaluation protocols remove them).
    """
    ups, lows = [], []
    for pp in preps:
        if not pp.vis.any():
            continue
        R = torch.as_tensor(pp.c_R[pp.vis])
        ups.append(R[:, :, 1])  # body y axis in camera coordinates
    if not ups:
        return torch.eye(4)
    up = torch.cat(ups).mean(0)
    up = up / up.norm().clamp(min=1e-9)
    ez = torch.tensor([0.0, 0.0, 1.0])
    v = torch.cross(up, ez, dim=0)
    c = float(up @ ez)
    vx = torch.tensor([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    R = torch.eye(3) + vx + vx @ vx / max(1.0 + c, 1e-6)
    for pp in preps:
        if not pp.vis.any():
            continue
        Rc = torch.as_tensor(pp.c_R[pp.vis])
        joints_c = torch.einsum("tij,tkj->tki", Rc, torch.as_tensor(pp.body_joints[pp.vis])) + torch.as_tensor(
            pp.c_pelvis[pp.vis])[:, None]
        lows.append((joints_c @ R.T)[..., 2].amin(-1))
    h = -float(torch.cat(lows).median()) if lows else 0.0
    return make_transform(R, torch.tensor([0.0, 0.0, h]))


def _camera_trajectory(pp: PersonPrep, C: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """World root (trans (T, 3), R (T, 3, 3)) from the camera-frame estimate through the fixed camera C (c2w),
    interpolated over invisible frames."""
    vis = torch.as_tensor(pp.vis)
    R_w = C[:3, :3] @ torch.as_tensor(pp.c_R)
    pelvis_w = torch.as_tensor(pp.c_pelvis) @ C[:3, :3].T + C[:3, 3]
    aa = matrix_to_aa(R_w)
    aa = slerp_infill(aa[None, :, None, :], vis[None])[0, :, 0] if bool(vis.any()) else aa
    pelvis_w = interpolate_track(pelvis_w, vis)
    return pelvis_w - torch.as_tensor(pp.j0), aa_to_matrix(aa)


def _place(preps: list[PersonPrep], psi_list: list[torch.Tensor]) -> list[torch.Tensor]:
    """Put every person's egocentric trajectory in the world of the most visible person (yaw + xy)."""
    cams, vises, globs = [], [], []
    for pp, psi in zip(preps, psi_list):
        trans, R = ego_to_global(psi)
        P_g = pose_matrix(R, trans + torch.as_tensor(pp.j0))
        P_c = pose_matrix(torch.as_tensor(pp.c_R), torch.as_tensor(pp.c_pelvis))
        cams.append(implied_cameras(P_g, P_c))
        vises.append(torch.as_tensor(pp.vis))
        globs.append((trans, R))
    ref = int(np.argmax([v.sum().item() for v in vises]))
    out = []
    F_ref = preps[ref].frames
    for k, (pp, psi) in enumerate(zip(preps, psi_list)):
        if k == ref:
            out.append(psi)
            continue
        # compare on the global frame axis: pad both to the union of frames
        lo, hi = min(F_ref[0], pp.frames[0]), max(F_ref[-1], pp.frames[-1])
        n = hi - lo + 1
        eye = torch.eye(4).expand(n, 4, 4).clone()
        C_ref, C_p = eye.clone(), eye.clone()
        v_ref = torch.zeros(n, dtype=torch.bool)
        v_p = torch.zeros(n, dtype=torch.bool)
        C_ref[F_ref - lo], v_ref[F_ref - lo] = cams[ref], vises[ref]
        C_p[pp.frames - lo], v_p[pp.frames - lo] = cams[k], vises[k]
        A = placement_to_reference(C_p, v_p, C_ref, v_ref)
        trans, R = globs[k]
        pelvis = trans + torch.as_tensor(pp.j0)
        pelvis2 = pelvis @ A[:3, :3].T + A[:3, 3]
        out.append(global_to_ego(pelvis2 - torch.as_tensor(pp.j0), A[:3, :3] @ R))
    return out


def _pad(preps: list[PersonPrep], F: int, psi_list: list[torch.Tensor]) -> dict[str, torch.Tensor]:
    P = len(preps)
    z = lambda *s: torch.zeros(P, F, *s)  # noqa: E731
    exists, vis = torch.zeros(P, F, dtype=torch.bool), torch.zeros(P, F, dtype=torch.bool)
    psi = z(10)
    psi[..., 4], psi[..., 7] = 1.0, 1.0  # identity rotation in 6D where a person does not exist
    bj, kp, cpel = z(24, 3), z(24, 3), z(3)
    cR = torch.eye(3).expand(P, F, 3, 3).clone()
    j0 = torch.zeros(P, 3)
    for k, (pp, ps) in enumerate(zip(preps, psi_list)):
        f = torch.as_tensor(pp.frames)
        exists[k, f] = True
        vis[k, f] = torch.as_tensor(pp.vis)
        psi[k, f] = ps.to(psi.dtype)
        # a track starting at frame s: its first psi is relative to the world origin, and the zero padding
        # before it accumulates to exactly that origin
        bj[k, f] = torch.as_tensor(pp.body_joints)
        kp[k, f] = torch.nan_to_num(torch.as_tensor(pp.kp2d))
        cpel[k, f] = torch.as_tensor(pp.c_pelvis)
        cR[k, f] = torch.as_tensor(pp.c_R)
        j0[k] = torch.as_tensor(pp.j0)
    return dict(exists=exists, vis=vis, psi=psi, body_joints=bj, kp2d=kp, c_pelvis=cpel, c_R=cR, j0=j0)


def optimize_scene(
    scene: SceneRecord,
    body: BodyModel,
    spec: MethodSpec,
    stages: list[Stage],
    infiller: Any = None,
    traj_pred: Any = None,
    fit_kwargs: Mapping[str, Any] | None = None,
    min_visible: int = 1,
    num_samples: int = 0,
    seed: int = 0,
    progress: bool = True,
    camera_gaps: str = "interpolate",
    pose_smooth_sigma: float = 0.0,
    root_smooth_sigma: float = 0.0,
    observed_root_fade: float | None = None,
    observed_root_sigma: float = 0.0,
    observed_root_gaps: str = "fade",
) -> tuple[ResultRecord, dict[str, Any]]:
    """Run one method on one scene; returns the result record and an info dict (losses, timings, notes).

    ``camera_gaps``: how the optimization's starting cameras fill frames where nobody is visible
    (``interpolate`` or ``copy``); without optimization the seed's Eq. 1 rule (copy) is used as is.
    ``pose_smooth_sigma``: temporal smoothing (frames) of the estimated body pose before infilling
    (:func:`smooth_pose`); 0 uses the estimates as they are. ``root_smooth_sigma``: the same for the
    estimated camera-frame root orientation R~ (used by Eq. 1 and Ltraj). ``observed_root_fade``: after the
    optimization, visible frames take their world root orientation from the camera and R~
    (:func:`observed_root`, fading over this many frames into the gaps, the correction smoothed over
    ``observed_root_sigma`` frames; ``observed_root_gaps="interpolate"``: interpolated across gaps between
    visible frames instead); None keeps the trajectory's.
    """
    t0 = time.perf_counter()
    F = int(scene.num_frames)
    P = len(scene.persons)
    info: dict[str, Any] = {"method": spec.name, "excluded": [], "stopped": {}}
    keep = []
    for i, p in enumerate(scene.persons):
        nv = int(np.asarray(p.vis).sum())
        if nv < max(1, min_visible):
            info["excluded"].append({"person": i, "visible_frames": nv})
            log.warning("%s: person %d is visible in %d frame(s) (< %d): left out", scene.name, i, nv, min_visible)
        else:
            keep.append(i)
    preps = [prepare_person(i, scene.persons[i], body, spec, infiller, traj_pred, num_samples, seed + 100 * i,
                            pose_smooth_sigma=pose_smooth_sigma, fps=float(scene.fps),
                            root_smooth_sigma=root_smooth_sigma) for i in keep]
    t_nets = time.perf_counter() - t0

    nan = np.float32("nan")
    out_joints = np.full((P, F, 24, 3), nan, np.float32)
    out_ro = np.full((P, F, 3), nan, np.float32)
    out_tr = np.full((P, F, 3), nan, np.float32)
    out_bp = np.full((P, F, 23, 3), nan, np.float32)
    K_betas = max([len(p.est_betas) for p in scene.persons] + [1])
    out_betas = np.zeros((P, K_betas), np.float32)
    samples = None
    T_w2c = torch.eye(4).expand(F, 4, 4).clone()
    if preps:
        C_static = static_camera(preps)
        psi_list = []
        for pp in preps:
            if spec.trajectory == "predictor" and pp.psi_hat is not None:
                psi_list.append(torch.as_tensor(pp.psi_hat))
            else:
                trans, R = _camera_trajectory(pp, C_static)
                psi_list.append(global_to_ego(trans, R))
        if spec.trajectory == "predictor":
            psi_list = _place(preps, psi_list)
        pad = _pad(preps, F, psi_list)
        trans0, R0 = ego_to_global(pad["psi"])
        if spec.camera == "static":
            T_c2w = C_static.expand(F, 4, 4).clone()
        else:
            P_g = pose_matrix(R0, trans0 + pad["j0"][:, None])
            P_c = pose_matrix(pad["c_R"], pad["c_pelvis"])
            T_c2w = init_cameras(implied_cameras(P_g, P_c), pad["vis"], gaps=camera_gaps if spec.optimize else "copy")
        cam_rel = cam_rel_w = psi_init = None
        if scene.cam_rel is not None and spec.camera != "static" and float(np.max(scene.cam_rel_w, initial=0)) > 0:
            cam_rel = torch.as_tensor(scene.cam_rel, dtype=torch.float32)
            cam_rel_w = torch.as_tensor(scene.cam_rel_w, dtype=torch.float32)
            if spec.optimize:  # start from the measured motion, anchored where someone is first seen
                seen = pad["vis"].any(0).nonzero()
                anchor = int(seen[0]) if len(seen) else 0
                T_c2w = chain_cameras(T_c2w, cam_rel, cam_rel_w, anchor)
                psi_init = observed_psi(pad, T_c2w)
        K = torch.as_tensor(scene.K, dtype=torch.float32)
        inputs = FitInputs(K=K, exists=pad["exists"], vis=pad["vis"], psi_hat=pad["psi"],
                           body_joints=pad["body_joints"], j0=pad["j0"], kp2d=pad["kp2d"],
                           est_c_pelvis=pad["c_pelvis"], est_c_R=pad["c_R"], T_c2w_init=T_c2w,
                           cam_rel=cam_rel, cam_rel_w=cam_rel_w, psi_init=psi_init)
        fitter = GlobalFitter(inputs, progress=progress, **dict(fit_kwargs or {}))
        if spec.optimize:
            res = fitter.run(stages)
        else:
            res = fitter.result()
        info["losses"] = res.losses
        info["stopped"] = res.stopped
        T_w2c = res.T_w2c
        if spec.optimize and observed_root_fade is not None:
            T_c2w_fit = invert(T_w2c)
            with torch.no_grad():
                for k, pp in enumerate(preps):
                    f = torch.as_tensor(pp.frames)
                    R = observed_root(res.root_R[k, f], T_c2w_fit[f], pad["c_R"][k, f], pad["vis"][k, f],
                                      float(observed_root_fade), float(observed_root_sigma),
                                      gaps=observed_root_gaps)
                    pelvis = res.joints[k, f, 0]
                    res.joints[k, f] = torch.einsum("fij,fkj->fki", R, pad["body_joints"][k, f]) + pelvis[:, None]
                    res.root_R[k, f] = R
        for k, pp in enumerate(preps):
            i, f = pp.index, pp.frames
            out_joints[i, f] = res.joints[k, f].numpy()
            out_tr[i, f] = res.trans[k, f].numpy()
            out_ro[i, f] = matrix_to_aa(res.root_R[k, f]).numpy()
            out_bp[i, f] = pp.body_pose
            out_betas[i, : len(pp.betas)] = pp.betas
        if num_samples > 0 and all(pp.samples_body_pose is not None for pp in preps):
            samples = _sample_joints(preps, res, body, P, F, num_samples)
    info["seconds"] = {"networks": round(t_nets, 3), "total": round(time.perf_counter() - t0, 3)}
    result = ResultRecord(T_w2c=T_w2c.numpy().astype(np.float32), joints=out_joints, root_orient=out_ro,
                          trans=out_tr, body_pose=out_bp, betas=out_betas, samples_joints=samples,
                          K=np.asarray(scene.K, np.float32),
                          meta={"method": spec.name, "spec": spec.__dict__, "scene": scene.name,
                                "excluded": info["excluded"], "stopped": info["stopped"],
                                "seconds": info["seconds"]})
    return result, info


def observed_psi(pad: Mapping[str, torch.Tensor], T_c2w: torch.Tensor) -> torch.Tensor:
    """Egocentric trajectories ``(P, F, 10)`` that follow the people as the cameras ``T_c2w`` see them.

    On a visible frame whose previous frame is visible too, the step (and the height and tilt) is the one
    of the camera-frame estimate placed by that frame's camera; elsewhere (the first frame, gaps, the frame
    after a gap) it is the predictor's (``pad["psi"]``). The optimization's starting point when the cameras
    come from measured motion: the predictor's trajectory can be metres and tens of degrees off those cameras,
    further than the trajectory offsets move in a few hundred steps.
    """
    P_w = compose(T_c2w[None], pose_matrix(pad["c_R"], pad["c_pelvis"]))  # (P, F, 4, 4)
    trans = P_w[..., :3, 3] - pad["j0"][:, None]
    psi_obs = global_to_ego(trans, P_w[..., :3, :3])
    vis = pad["vis"]
    use = vis.clone()
    use[:, 1:] &= vis[:, :-1]
    use[:, 0] = False
    return torch.where(use[..., None], psi_obs, pad["psi"])


def _sample_joints(preps, res, body, P, F, S) -> np.ndarray:
    """World joints of every infill sample on the optimized root trajectory ``(P, S, F, 24, 3)``."""
    out = np.full((P, S, F, 24, 3), np.float32("nan"), np.float32)
    with torch.no_grad():
        for k, pp in enumerate(preps):
            f = pp.frames
            R = res.root_R[k, f]
            pelvis = res.trans[k, f] + torch.as_tensor(pp.j0)
            bp = torch.as_tensor(pp.samples_body_pose)
            bj = body(bp, betas=torch.as_tensor(pp.betas) if pp.betas.size else None).joints - torch.as_tensor(pp.j0)
            j = torch.einsum("tij,stkj->stki", R, bj) + pelvis[None, :, None, :]
            out[pp.index][:, f] = j.numpy()
    return out


def method_table(methods_cfg: Mapping[str, Any]) -> dict[str, MethodSpec]:
    return {name: MethodSpec.from_config(name, c) for name, c in methods_cfg.items()}


def fit_settings(optim_cfg: Mapping[str, Any]) -> tuple[list[Stage], dict[str, Any], dict[str, Any]]:
    """(stages, GlobalFitter keyword arguments, :func:`optimize_scene` keyword arguments) from an ``optim``
    config (the scene arguments: ``camera_gaps``, ``pose_smooth_sigma``, ``root_smooth_sigma``,
    ``observed_root_fade``, ``observed_root_sigma``, ``observed_root_gaps``).

    ``ValueError`` names a bad stage key.
    """
    from ..config import to_plain

    c = dict(to_plain(optim_cfg))
    stages = [Stage.from_config(s) for s in c.get("stages", [])]
    kwargs = dict(psi_weights=list(c["psi_weights"]), robust_sigma=float(c["robust_sigma"]),
                  cam_smooth_order=int(c["cam_smooth_order"]), traj_rot_weight=float(c["traj_rot_weight"]),
                  traj_depth_weight=float(c.get("traj_depth_weight", 1.0)),
                  traj_relative=bool(c.get("traj_relative", False)),
                  psi_step_scale=list(c["psi_step_scale"]),
                  place_step_scale=float(c.get("place_step_scale", 1.0)))
    for key in ("pose_smooth_sigma", "root_smooth_sigma", "observed_root_sigma"):
        if float(c.get(key) or 0.0) < 0:
            raise ValueError(f"optim.{key}={c[key]}: a smoothing width in frames must be >= 0 (0: off)")
    if c.get("observed_root_fade") is not None and float(c["observed_root_fade"]) <= 0:
        raise ValueError(f"optim.observed_root_fade={c['observed_root_fade']}: must be > 0 frames, or null (off)")
    scene_kwargs = dict(camera_gaps=str(c.get("camera_gaps", "interpolate")),
                        pose_smooth_sigma=float(c.get("pose_smooth_sigma", 0.0)),
                        root_smooth_sigma=float(c.get("root_smooth_sigma", 0.0)),
                        observed_root_fade=None if c.get("observed_root_fade") is None
                        else float(c["observed_root_fade"]),
                        observed_root_sigma=float(c.get("observed_root_sigma", 0.0)),
                        observed_root_gaps=str(c.get("observed_root_gaps", "fade")))
    if scene_kwargs["observed_root_gaps"] not in OBSERVED_ROOT_GAPS:
        raise ValueError(f"optim.observed_root_gaps={scene_kwargs['observed_root_gaps']}: "
                         f"choose one of {list(OBSERVED_ROOT_GAPS)}")
    return stages, kwargs, scene_kwargs
