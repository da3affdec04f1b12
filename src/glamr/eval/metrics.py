"""Evaluation metrics (SPEC section 7) as plain functions, each with the protocol it follows beside it.

Conventions
-----------
- Joints ``(..., T, J, 3)`` in metres, SMPL order; joint errors come out in **mm** unless the protocol names
  another unit. A track's frames are its *existing* frames concatenated (``PersonTrack.frames``): differences
  and chunks run straight across holes, as the peers' code does.
- Every function returns *per-entry* values (per frame, per difference, per contact pair) so that the
  accumulators of :mod:`glamr.eval.meters` pool them the way the protocol pools; a non-finite entry is never
  dropped silently (the accumulators count it).
- ``idx`` picks the evaluated joints *after* centring (the centre always comes from the full skeleton).
- The torchmetrics accumulators (``MPJPE``, ``RTE``, ...) live in :mod:`glamr.eval.meters`; their names are
  also reachable here.
"""
from __future__ import annotations

from dataclasses import replace

import roma
import torch

from ..body.joints import FOOT_JOINTS, JOINT_INDEX
from ..geometry import apply, world_to_heading_transform
from .alignment import align, procrustes_align, similarity_transform
from .protocol import Protocol, follows

__all__ = [
    "HIP_JOINTS", "hip_centre", "subset_mask", "mpjpe", "pa_mpjpe", "accel_glamr", "accel_wham", "g_windows",
    "g_mpjpe", "g_pve", "g_points_error", "w_mpjpe", "wa_mpjpe", "rte", "jitter", "foot_sliding",
    "relative_errors", "camera_errors", "geodesic_deg", "best_of_n",
]

M2MM = 1000.0
#: The two hip joints whose mean is the centre of every body-centred metric (GLAMR, WHAM, GVHMR).
HIP_JOINTS: tuple[int, int] = (JOINT_INDEX["left_hip"], JOINT_INDEX["right_hip"])

_HIPS = "the mean of the two hip joints, per frame, of prediction and GT each"
_EVAL = "dataset.eval_joints (default all 24 SMPL joints)"
_FRAMES = "every per-frame value of every person and sequence in one mean (frame-weighted)"


def hip_centre(j: torch.Tensor) -> torch.Tensor:
    """Subtract the mid-hip point from joints ``(..., J, 3)`` (SMPL order, ``J >= 3``)."""
    return j - j[..., list(HIP_JOINTS), :].mean(-2, keepdim=True)


def _joint_err(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return (a - b).norm(dim=-1).mean(-1) * M2MM


def _sel(j: torch.Tensor, idx) -> torch.Tensor:
    return j if idx is None else j[..., list(idx), :]


def subset_mask(vis: torch.Tensor | None, subset: str, shape: tuple[int, ...], device=None) -> torch.Tensor:
    """Frame mask for ``all`` / ``visible`` / ``occluded``."""
    if subset == "all":
        return torch.ones(shape, dtype=torch.bool, device=device)
    if vis is None:
        raise ValueError(f"subset={subset!r} needs vis")
    if subset == "visible":
        return vis.bool()
    if subset == "occluded":
        return ~vis.bool()
    raise ValueError(f"subset must be all, visible or occluded, got {subset!r}")


# ------------------------------------------------------------------------------ body-centred pose
@follows(Protocol(
    source="WHAM / GVHMR (camera-frame MPJPE)",
    definition="mean joint distance per frame between camera-frame prediction and GT",
    unit="mm", joints=_EVAL, centre=_HIPS, alignment="none", pooling=_FRAMES))
def mpjpe(pred: torch.Tensor, gt: torch.Tensor, idx=None) -> torch.Tensor:
    """Per-frame MPJPE ``(...)`` mm of camera-frame joints ``(..., J, 3)``."""
    return _joint_err(_sel(hip_centre(pred), idx), _sel(hip_centre(gt), idx))


@follows(Protocol(
    source="GLAMR (PA-MPJPE all / vis / invis) = WHAM / GVHMR",
    definition="mean joint distance per frame after the prediction's best similarity transform onto the GT",
    unit="mm", joints=_EVAL, centre=_HIPS + " (the fitted translation makes it immaterial)",
    alignment="similarity Procrustes (rotation, translation, scale), each frame alone", pooling=_FRAMES))
def pa_mpjpe(pred: torch.Tensor, gt: torch.Tensor, idx=None) -> torch.Tensor:
    """Per-frame PA-MPJPE ``(...)`` mm of joints ``(..., J, 3)`` (any frame: the similarity removes it).

    The one PA-MPJPE of the project: the training modules log it too (``glamr.models.metrics``).
    """
    p, g = _sel(hip_centre(pred), idx), _sel(hip_centre(gt), idx)
    return _joint_err(procrustes_align(p, g), g)


def _d2(x: torch.Tensor) -> torch.Tensor:
    return x[..., 2:, :, :] - 2 * x[..., 1:-1, :, :] + x[..., :-2, :, :]


@follows(Protocol(
    source="GLAMR (ACCEL)",
    definition="distance of the second finite differences of prediction and GT, joint mean, per frame triple; "
               "on WORLD-frame joints, so the world motion's jerk counts and a camera error does not",
    unit="mm/frame²", joints=_EVAL, centre=_HIPS, alignment="none",
    pooling="every difference of every track (existing frames concatenated) in one mean"))
def accel_glamr(pred_w: torch.Tensor, gt_w: torch.Tensor, idx=None) -> torch.Tensor:
    """GLAMR's acceleration error ``(..., T-2)`` mm/frame² of world joints ``(..., T, J, 3)``."""
    return _joint_err(_d2(_sel(hip_centre(pred_w), idx)), _d2(_sel(hip_centre(gt_w), idx)))


@follows(Protocol(
    source="WHAM (evaluate_emdb: compute_error_accel(...)[1:-1] × 30²)",
    definition="distance of the second finite differences × fps² of prediction and GT, joint mean, on "
               "CAMERA-frame joints; the first and last entry of each track dropped",
    unit="m/s²", joints=_EVAL, centre=_HIPS, alignment="none",
    pooling="every kept difference of every track (existing frames concatenated) in one mean"))
def accel_wham(pred_c: torch.Tensor, gt_c: torch.Tensor, fps: float, idx=None) -> torch.Tensor:
    """WHAM's acceleration error ``(..., T-4)`` m/s² of camera-frame joints ``(..., T, J, 3)``."""
    e = _joint_err(_d2(_sel(hip_centre(pred_c), idx)), _d2(_sel(hip_centre(gt_c), idx))) / M2MM * fps**2
    return e[..., 1:-1]


# ------------------------------------------------------------------------------------- GLAMR global
def g_windows(T: int, window: int = 250) -> list[tuple[int, int, int]]:
    """``(anchor, start, stop)`` of GLAMR's windows: frames ``[i w, (i+1) w)`` use anchor 0 (i = 0) or
    ``i w - 1`` (i >= 1), the last frame of the window before."""
    return [(max(s - 1, 0), s, min(s + window, T)) for s in range(0, T, window)]


def _to_heading(pts: torch.Tensor, root: torch.Tensor, R: torch.Tensor, window: int) -> torch.Tensor:
    out = torch.empty_like(pts)
    for a, s, e in g_windows(pts.shape[-3], window):
        T_w2h = world_to_heading_transform(root[..., a, :], R[..., a, :, :])
        out[..., s:e, :, :] = apply(T_w2h[..., None, :, :], pts[..., s:e, :, :])
    return out


_G = Protocol(
    source="GLAMR (G-MPJPE)",
    definition="mean joint distance per frame after prediction and GT are each re-expressed in their own "
               "heading coordinate (root position and orientation) of the window's anchor frame: frame 0 for "
               "frames 0..249, then frame 250·i − 1 for frames 250·i .. 250·(i+1) − 1 (track frames)",
    unit="mm", joints=_EVAL, centre="none (yaw and planar position of the anchor removed, height kept)",
    alignment="none (no scale, no fitted transform)", pooling=_FRAMES)


@follows(_G)
def g_mpjpe(pred: torch.Tensor, gt: torch.Tensor, pred_R: torch.Tensor, gt_R: torch.Tensor, window: int = 250,
            idx=None) -> torch.Tensor:
    """G-MPJPE per frame ``(..., T)`` mm of world joints ``(..., T, J, 3)`` (joint 0 = the pelvis = the root).

    ``pred_R`` / ``gt_R`` ``(..., T, 3, 3)``: root orientations (body -> world).
    """
    hp = _to_heading(pred, pred[..., 0, :], pred_R, window)
    hg = _to_heading(gt, gt[..., 0, :], gt_R, window)
    return _joint_err(_sel(hp, idx), _sel(hg, idx))


@follows(replace(_G, source="GLAMR (G-MPVE)", joints="every mesh vertex",
                 definition=_G.definition.replace("joint", "vertex")))
def g_pve(pred_verts: torch.Tensor, gt_verts: torch.Tensor, pred_root: torch.Tensor, gt_root: torch.Tensor,
          pred_R: torch.Tensor, gt_R: torch.Tensor, window: int = 250) -> torch.Tensor:
    """G-PVE per frame ``(..., T)`` mm of vertices ``(..., T, V, 3)`` with roots ``(..., T, 3)`` (the pelvis)."""
    return _joint_err(_to_heading(pred_verts, pred_root, pred_R, window), _to_heading(gt_verts, gt_root, gt_R, window))


g_points_error = g_pve  # the name G-PVE's callers used before it was g_pve


# -------------------------------------------------------------------------------------- WHAM global
def _chunks(T: int, chunk: int) -> list[tuple[int, int]]:
    return [(s, min(s + chunk, T)) for s in range(0, T, chunk)]


_WJ = "the evaluated joints (dataset.eval_joints), world frame"
_CHUNK_POOL = "every frame of every chunk of every track in one mean (frame-weighted)"


@follows(Protocol(
    source="WHAM / GVHMR (W-MPJPE100, GVHMR's WA2-MPJPE)",
    definition="the track's existing frames concatenated and cut into 100-frame chunks; mean joint distance "
               "per frame after the similarity fitted on the chunk's first two frames",
    unit="mm", joints=_WJ, centre="none", alignment="similarity (Umeyama) on the chunk's first two frames",
    pooling=_CHUNK_POOL))
def w_mpjpe(pred: torch.Tensor, gt: torch.Tensor, chunk: int = 100, align_frames: int = 2) -> torch.Tensor:
    """W-MPJPE per frame ``(T,)`` mm of world joints ``(T, J, 3)``."""
    out = []
    for s, e in _chunks(pred.shape[-3], chunk):
        n = min(align_frames, e - s)
        R, t, sc = similarity_transform(pred[s:s + n].reshape(-1, 3), gt[s:s + n].reshape(-1, 3))
        out.append(_joint_err(sc * (pred[s:e] @ R.T) + t, gt[s:e]))
    return torch.cat(out) if out else pred.new_zeros(0)


@follows(Protocol(
    source="WHAM / GVHMR (WA-MPJPE100)",
    definition="as W-MPJPE100 but with the similarity fitted over the whole chunk",
    unit="mm", joints=_WJ, centre="none", alignment="similarity (Umeyama) over every joint of the chunk",
    pooling=_CHUNK_POOL))
def wa_mpjpe(pred: torch.Tensor, gt: torch.Tensor, chunk: int = 100) -> torch.Tensor:
    """WA-MPJPE per frame ``(T,)`` mm of world joints ``(T, J, 3)``."""
    out = []
    J = pred.shape[-2]
    for s, e in _chunks(pred.shape[-3], chunk):
        p = align(pred[s:e].reshape(-1, 3), gt[s:e].reshape(-1, 3)).reshape(e - s, J, 3)
        out.append(_joint_err(p, gt[s:e]))
    return torch.cat(out) if out else pred.new_zeros(0)


@follows(Protocol(
    source="WHAM / GVHMR (RTE)",
    definition="root (pelvis) position error per frame after the rigid transform fitted on the whole track's "
               "root trajectory, divided by the GT path length (sum of per-frame displacements), × 100",
    unit="%", joints="the root (pelvis)", centre="none", alignment="rigid (no scale) over the whole track",
    pooling="every frame of every track in one mean (frame-weighted: long tracks weigh more); a track whose "
            "GT does not move gives non-finite values, counted as skipped"))
def rte(pred_root: torch.Tensor, gt_root: torch.Tensor) -> torch.Tensor:
    """Per-frame root translation error ``(T,)`` % of root trajectories ``(T, 3)``."""
    p = align(pred_root, gt_root, scale=False)
    length = (gt_root[1:] - gt_root[:-1]).norm(dim=-1).sum()
    return (p - gt_root).norm(dim=-1) / length * 100.0


@follows(Protocol(
    source="WHAM / GVHMR (Jitter, their tables' unit)",
    definition="norm of the third finite difference × fps³ of the predicted joints, joint mean, per frame "
               "quadruple; divided by 10 (the tables' unit is 10 m/s³)",
    unit="10 m/s³", joints="all 24 SMPL joints, world frame", centre="none", alignment="none",
    pooling="every difference of every track (existing frames concatenated) in one mean"))
def jitter(joints: torch.Tensor, fps: float) -> torch.Tensor:
    """Jitter ``(..., T-3)`` in 10 m/s³ of ``(..., T, J, 3)``."""
    d3 = joints[..., 3:, :, :] - 3 * joints[..., 2:-1, :, :] + 3 * joints[..., 1:-2, :, :] - joints[..., :-3, :, :]
    return d3.norm(dim=-1).mean(-1) * fps**3 / 10.0


@follows(Protocol(
    source="WHAM / GVHMR (FS), on foot joints",
    definition="predicted foot displacement between consecutive frames where the GT foot moves less than "
               "contact_thresh (1 cm/frame); the peers use four foot vertices of the mesh, glamr the ankle and "
               "foot joints",
    unit="mm", joints="left/right ankle and foot (SMPL 7, 8, 10, 11), world frame", centre="none",
    alignment="none", pooling="every contact (foot, frame pair) of every track (frames concatenated) in one mean"))
def foot_sliding(pred: torch.Tensor, gt: torch.Tensor, contact_thresh: float = 0.01,
                 feet: tuple[int, ...] = FOOT_JOINTS) -> torch.Tensor:
    """Foot sliding ``(N,)`` mm: predicted foot displacement on the GT-contact pairs of ``(T, J, 3)``."""
    dp = (pred[1:, list(feet)] - pred[:-1, list(feet)]).norm(dim=-1)
    dg = (gt[1:, list(feet)] - gt[:-1, list(feet)]).norm(dim=-1)
    return dp[dg < contact_thresh] * M2MM


# ----------------------------------------------------------------------------- people and cameras
def geodesic_deg(Ra: torch.Tensor, Rb: torch.Tensor) -> torch.Tensor:
    """Geodesic angle ``(...)`` in degrees between rotation matrices ``(..., 3, 3)``."""
    return torch.rad2deg(roma.rotmat_geodesic_distance(Ra.double(), Rb.double())).to(Ra.dtype)


@follows(Protocol(
    source="glamr (GLAMR supplementary Table 1 names them; no released peer code)",
    definition="per common frame of a pair i < j: error of the other person's pelvis in this person's root "
               "frame, R_i^T (p_j − p_i) (m), and geodesic error of R_i^T R_j (degrees)",
    unit="m / deg", joints="the pelvis and root orientation", centre="person i's root",
    alignment="none (invariant to the world frame)", pooling="every frame of every pair in one mean"))
def relative_errors(pred_p: tuple[torch.Tensor, torch.Tensor], pred_q: tuple[torch.Tensor, torch.Tensor],
                    gt_p: tuple[torch.Tensor, torch.Tensor], gt_q: tuple[torch.Tensor, torch.Tensor],
                    ) -> tuple[torch.Tensor, torch.Tensor]:
    """Relative translation (m) and rotation (degrees) errors per frame; each argument ``(pelvis (T, 3), R)``."""
    def rel(a, b):
        Ra_T = a[1].transpose(-1, -2)
        return (Ra_T @ (b[0] - a[0])[..., None]).squeeze(-1), Ra_T @ b[1]

    tp, Rp = rel(pred_p, pred_q)
    tg, Rg = rel(gt_p, gt_q)
    return (tp - tg).norm(dim=-1), geodesic_deg(Rp, Rg)


@follows(Protocol(
    source="glamr (camera trajectory error; no released peer code)",
    definition="camera-centre error per frame (m) after the similarity fitted on the centres (translation "
               "only when the GT camera does not move), and the geodesic error (deg) of camera-to-world "
               "rotations after the best global rotation",
    unit="m / deg", joints="camera centres", centre="none", alignment="similarity over the sequence",
    pooling="every frame of every sequence in one mean"))
def camera_errors(pred_T_w2c: torch.Tensor, gt_T_w2c: torch.Tensor, scale: bool = True
                  ) -> tuple[torch.Tensor, torch.Tensor]:
    """Camera trajectory error (m) and rotation error (degrees) per frame of ``(F, 4, 4)`` extrinsics."""
    def centre_rot(T):
        Rc = T[..., :3, :3].transpose(-1, -2)
        return -(Rc @ T[..., :3, 3:]).squeeze(-1), Rc

    cp, Rp = centre_rot(pred_T_w2c.double())
    cg, Rg = centre_rot(gt_T_w2c.double())
    if (cg - cg.mean(0)).norm(dim=-1).max() < 1e-6 or cp.shape[0] < 3:
        ap = cp - cp.mean(0) + cg.mean(0)
    else:
        ap = align(cp, cg, scale=scale)
    ate = (ap - cg).norm(dim=-1)
    A = roma.special_procrustes((Rp @ Rg.transpose(-1, -2)).sum(0))  # best A with Rp ~ A Rg
    rot = geodesic_deg(Rp, A @ Rg)
    return ate.to(pred_T_w2c.dtype), rot.to(pred_T_w2c.dtype)


@follows(Protocol(
    source="GLAMR (sample_PA-MPJPE-invis)",
    definition="for each frame the smallest error over the N samples (the best sample may differ per frame); "
               "not the larger 'best sample's mean'",
    unit="mm", joints=_EVAL, centre=_HIPS, alignment="similarity Procrustes per frame (as PA-MPJPE)",
    pooling="every occluded frame of every person and sequence in one mean (frame-weighted)"))
def best_of_n(errors: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Per-frame minimum over samples ``(T',)`` of errors ``(S, T)`` on the frames of ``mask`` ``(T,)``."""
    if mask is not None:
        errors = errors[:, mask.bool()]
    if errors.shape[0] == 0:
        return errors.new_zeros(errors.shape[1:])
    return errors.min(0).values


def __getattr__(name: str):
    """The accumulators (``MPJPE``, ``RTE``, ...) are defined in :mod:`glamr.eval.meters`."""
    from . import meters

    if name in meters.__all__:
        return getattr(meters, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
