"""Evaluation metrics of both protocols (SPEC section 7), as plain functions and torchmetrics ``Metric``s.

Conventions
-----------
- Joints ``(..., T, J, 3)`` in metres (SMPL order, joint 0 the pelvis); joint errors come out in **mm**.
- Every function returns *per-frame* (or per-item) errors so that callers can mask and average; every
  ``Metric`` accumulates a sum and a count over ``update`` calls and ``compute`` gives the mean (NaN when
  nothing was accumulated).
- ``vis`` ``(..., T)`` bool: True where the person was visible to the estimator; the ``subset`` of a
  camera-frame metric picks ``all`` / ``visible`` / ``occluded`` frames.

Metrics
-------
- MPJPE: mean joint distance after root (pelvis) centring; PA-MPJPE: after a per-frame similarity
  Procrustes of the root-centred joints. Acceleration error: difference of second finite differences
  (mm / frame^2) of the root-centred joints.
- G-MPJPE (GLAMR): prediction and GT are each re-expressed every ``window`` (250) frames in the heading
  coordinate (:func:`glamr.geometry.world_to_heading_transform`) of the window's first frame, from their
  own pelvis and root orientation: yaw and planar translation removed, height kept, no scale.
- W-MPJPE100 / WA-MPJPE100 (WHAM): per chunk of ``chunk`` (100) frames, a similarity fitted on the joints
  of the chunk's first two frames / of the whole chunk is applied to the prediction.
- RTE (%): rigid (no scale) alignment of the pelvis trajectory over the whole sequence; mean position error
  divided by the GT path length (sum of per-frame displacements), times 100.
- Jitter: mean norm of the third finite difference of the predicted joints times fps^3 (m / s^3).
- Foot sliding: mean per-frame displacement (mm) of the predicted foot joints on the frames where the GT
  foot moves under ``contact_thresh`` metres between consecutive frames.
- Relative person errors (pairs i < j on common frames): the other person's pelvis in this person's root
  frame, ``R_i^T (p_j - p_i)``, error in metres; the relative rotation ``R_i^T R_j`` geodesic error in degrees.
  Both are invariant to the world frame, so no alignment is needed.
- Camera: ATE = camera-centre error (m) after a similarity fitted on the centres (translation only when
  the GT camera does not move); rotation error = geodesic error (degrees) of camera-to-world rotations after
  the best global rotation (chordal mean).
- Best-of-N: the minimum over samples of a sample's mean error (e.g. occluded-frame PA-MPJPE).
"""
from __future__ import annotations


import roma
import torch
from torchmetrics import Metric

from ..body.joints import FOOT_JOINTS
from ..geometry import apply, world_to_heading_transform
from .alignment import align, procrustes_align, similarity_transform

__all__ = [
    "root_centre", "subset_mask", "mpjpe", "pa_mpjpe", "accel_error", "g_mpjpe", "w_mpjpe", "wa_mpjpe", "rte",
    "jitter", "foot_sliding", "relative_errors", "camera_errors", "geodesic_deg", "best_of_n",
    "MeanMetric", "MPJPE", "PAMPJPE", "AccelError", "GMPJPE", "GPVE", "g_points_error", "WMPJPE", "WAMPJPE", "RTE", "Jitter",
    "FootSliding", "RelativeTranslationError", "RelativeRotationError", "CameraATE", "CameraRotationError",
    "BestOfN",
]

M2MM = 1000.0


# ----------------------------------------------------------------------------------------- functions
def root_centre(j: torch.Tensor) -> torch.Tensor:
    """Subtract the pelvis (joint 0): ``(..., J, 3)``."""
    return j - j[..., :1, :]


def _joint_err(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return (a - b).norm(dim=-1).mean(-1) * M2MM


def subset_mask(vis: torch.Tensor | None, subset: str, shape: tuple[int, ...], device=None) -> torch.Tensor:
    """Frame mask for ``all`` / ``visible`` / ``occluded``."""
    if subset == "all":
        return torch.ones(shape, dtype=torch.bool, device=device)
    if vis is None:
        raise ValueError(f"subset={subset!r} needs vis")
    vis = vis.bool()
    if subset == "visible":
        return vis
    if subset == "occluded":
        return ~vis
    raise ValueError(f"subset must be all, visible or occluded, got {subset!r}")


def _sel(j: torch.Tensor, idx) -> torch.Tensor:
    return j if idx is None else j[..., list(idx), :]


def mpjpe(pred: torch.Tensor, gt: torch.Tensor, root_centred: bool = True, idx=None) -> torch.Tensor:
    """Per-frame MPJPE ``(...)`` mm of joints ``(..., J, 3)``; ``idx`` picks the evaluated joints after centring."""
    if root_centred:
        pred, gt = root_centre(pred), root_centre(gt)
    return _joint_err(_sel(pred, idx), _sel(gt, idx))


def pa_mpjpe(pred: torch.Tensor, gt: torch.Tensor, idx=None) -> torch.Tensor:
    """Per-frame PA-MPJPE ``(...)`` mm: similarity Procrustes of root-centred joints, each frame alone."""
    p, g = _sel(root_centre(pred), idx), _sel(root_centre(gt), idx)
    return _joint_err(procrustes_align(p, g), g)


def accel_error(pred: torch.Tensor, gt: torch.Tensor, idx=None) -> torch.Tensor:
    """Acceleration error ``(..., T-2)`` mm/frame^2 of root-centred joints ``(..., T, J, 3)``.

    Entry ``k`` belongs to frame ``k + 1`` (the centre of the second difference).
    """
    p, g = _sel(root_centre(pred), idx), _sel(root_centre(gt), idx)
    ap = p[..., 2:, :, :] - 2 * p[..., 1:-1, :, :] + p[..., :-2, :, :]
    ag = g[..., 2:, :, :] - 2 * g[..., 1:-1, :, :] + g[..., :-2, :, :]
    return _joint_err(ap, ag)


def _to_heading(j: torch.Tensor, R: torch.Tensor, window: int) -> torch.Tensor:
    T = j.shape[-3]
    out = torch.empty_like(j)
    for s in range(0, T, window):
        T_w2h = world_to_heading_transform(j[..., s, 0, :], R[..., s, :, :])
        out[..., s:s + window, :, :] = apply(T_w2h[..., None, :, :], j[..., s:s + window, :, :])
    return out


def g_mpjpe(
    pred: torch.Tensor, gt: torch.Tensor, pred_R: torch.Tensor, gt_R: torch.Tensor, window: int = 250, idx=None
) -> torch.Tensor:
    """GLAMR's G-MPJPE per frame ``(..., T)`` mm (also G-PVE when given vertices instead of joints).

    ``pred``/``gt`` ``(..., T, N, 3)`` world points whose point 0 is the root position (the pelvis; for
    vertices pass ``torch.cat([pelvis[..., None, :], verts], -2)`` and drop the first error — or use
    :func:`g_points_error`). ``pred_R``/``gt_R`` ``(..., T, 3, 3)`` root orientations (body -> world).
    """
    return _joint_err(_sel(_to_heading(pred, pred_R, window), idx), _sel(_to_heading(gt, gt_R, window), idx))


def g_points_error(
    pred_pts: torch.Tensor, gt_pts: torch.Tensor, pred_root: torch.Tensor, gt_root: torch.Tensor,
    pred_R: torch.Tensor, gt_R: torch.Tensor, window: int = 250,
) -> torch.Tensor:
    """G-MPJPE-style error ``(..., T)`` mm of any points (e.g. vertices for G-PVE) with explicit roots ``(..., T, 3)``."""
    p = torch.cat([pred_root[..., None, :], pred_pts], dim=-2)
    g = torch.cat([gt_root[..., None, :], gt_pts], dim=-2)
    hp, hg = _to_heading(p, pred_R, window), _to_heading(g, gt_R, window)
    return _joint_err(hp[..., 1:, :], hg[..., 1:, :])


def _chunks(T: int, chunk: int) -> list[tuple[int, int]]:
    return [(s, min(s + chunk, T)) for s in range(0, T, chunk)]


def w_mpjpe(pred: torch.Tensor, gt: torch.Tensor, chunk: int = 100, align_frames: int = 2) -> torch.Tensor:
    """W-MPJPE per frame ``(T,)`` mm of world joints ``(T, J, 3)``: similarity on each chunk's first frames."""
    out = []
    for s, e in _chunks(pred.shape[-3], chunk):
        n = min(align_frames, e - s)
        x = pred[s:s + n].reshape(-1, 3)
        y = gt[s:s + n].reshape(-1, 3)
        R, t, sc = similarity_transform(x, y)
        p = sc * (pred[s:e] @ R.T) + t
        out.append(_joint_err(p, gt[s:e]))
    return torch.cat(out)


def wa_mpjpe(pred: torch.Tensor, gt: torch.Tensor, chunk: int = 100) -> torch.Tensor:
    """WA-MPJPE per frame ``(T,)`` mm: similarity fitted over each whole chunk."""
    out = []
    for s, e in _chunks(pred.shape[-3], chunk):
        J = pred.shape[-2]
        p = align(pred[s:e].reshape(-1, 3), gt[s:e].reshape(-1, 3)).reshape(e - s, J, 3)
        out.append(_joint_err(p, gt[s:e]))
    return torch.cat(out)


def rte(pred_root: torch.Tensor, gt_root: torch.Tensor) -> torch.Tensor:
    """Root translation error (%) of root trajectories ``(T, 3)`` after rigid alignment over the sequence."""
    p = align(pred_root, gt_root, scale=False)
    length = (gt_root[1:] - gt_root[:-1]).norm(dim=-1).sum().clamp(min=1e-6)
    return (p - gt_root).norm(dim=-1).mean() / length * 100.0


def jitter(joints: torch.Tensor, fps: float) -> torch.Tensor:
    """Jitter ``(..., T-3)`` m/s^3: norm of the third difference of ``(..., T, J, 3)`` times fps^3, joint mean."""
    d3 = joints[..., 3:, :, :] - 3 * joints[..., 2:-1, :, :] + 3 * joints[..., 1:-2, :, :] - joints[..., :-3, :, :]
    return d3.norm(dim=-1).mean(-1) * fps**3


def foot_sliding(
    pred: torch.Tensor, gt: torch.Tensor, contact_thresh: float = 0.01, feet: tuple[int, ...] = FOOT_JOINTS
) -> torch.Tensor:
    """Foot sliding ``(N,)`` mm: predicted foot displacement on GT-contact frame pairs of ``(T, J, 3)``."""
    dp = (pred[1:, list(feet)] - pred[:-1, list(feet)]).norm(dim=-1)
    dg = (gt[1:, list(feet)] - gt[:-1, list(feet)]).norm(dim=-1)
    return dp[dg < contact_thresh] * M2MM


def geodesic_deg(Ra: torch.Tensor, Rb: torch.Tensor) -> torch.Tensor:
    """Geodesic angle ``(...)`` in degrees between rotation matrices ``(..., 3, 3)``."""
    return torch.rad2deg(roma.rotmat_geodesic_distance(Ra.double(), Rb.double())).to(Ra.dtype)


def relative_errors(
    pred_p: tuple[torch.Tensor, torch.Tensor], pred_q: tuple[torch.Tensor, torch.Tensor],
    gt_p: tuple[torch.Tensor, torch.Tensor], gt_q: tuple[torch.Tensor, torch.Tensor],
) -> tuple[torch.Tensor, torch.Tensor]:
    """Relative translation (m) and rotation (degrees) errors per frame between two people.

    Each argument is ``(pelvis (T, 3), R (T, 3, 3))`` of one person on the frames both share.
    """
    def rel(a, b):
        Ra_T = a[1].transpose(-1, -2)
        return (Ra_T @ (b[0] - a[0])[..., None]).squeeze(-1), Ra_T @ b[1]

    tp, Rp = rel(pred_p, pred_q)
    tg, Rg = rel(gt_p, gt_q)
    return (tp - tg).norm(dim=-1), geodesic_deg(Rp, Rg)


def camera_errors(pred_T_w2c: torch.Tensor, gt_T_w2c: torch.Tensor, scale: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
    """Camera trajectory error per frame (m) and rotation error per frame (degrees), ``(F, 4, 4)`` inputs."""
    def centre_rot(T):
        R = T[..., :3, :3]
        Rc = R.transpose(-1, -2)
        return -(Rc @ T[..., :3, 3:]).squeeze(-1), Rc

    cp, Rp = centre_rot(pred_T_w2c.double())
    cg, Rg = centre_rot(gt_T_w2c.double())
    if (cg - cg.mean(0)).norm(dim=-1).max() < 1e-6 or cp.shape[0] < 3:
        ap = cp - cp.mean(0) + cg.mean(0)
    else:
        ap = align(cp, cg, scale=scale)
    ate = (ap - cg).norm(dim=-1)
    # best global rotation A with Rp ~ A Rg: maximise sum tr(A^T Rp Rg^T)
    A = roma.special_procrustes((Rp @ Rg.transpose(-1, -2)).sum(0))
    rot = geodesic_deg(Rp, A @ Rg)
    return ate.to(pred_T_w2c.dtype), rot.to(pred_T_w2c.dtype)


def best_of_n(errors: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """``min_s mean_t errors[s, t]`` over samples ``(S, T)`` (frames restricted to ``mask`` ``(T,)``)."""
    if mask is not None:
        errors = errors[:, mask.bool()]
    if errors.numel() == 0:
        return errors.new_tensor(float("nan"))
    return errors.mean(-1).min()


# ------------------------------------------------------------------------------------------ metrics
class MeanMetric(Metric):
    """Sum / count accumulator; subclasses turn their inputs into a 1-D tensor of values via ``values``."""

    full_state_update = False
    higher_is_better = False

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.add_state("total", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("count", default=torch.tensor(0, dtype=torch.long), dist_reduce_fx="sum")

    def values(self, *args, **kwargs) -> torch.Tensor:  # pragma: no cover - interface
        raise NotImplementedError

    def update(self, *args, **kwargs) -> None:
        v = self.values(*args, **kwargs).reshape(-1)
        v = v[torch.isfinite(v)]
        self.total += v.double().sum()
        self.count += v.numel()

    def compute(self) -> torch.Tensor:
        if self.count == 0:
            return torch.tensor(float("nan"), dtype=torch.float64)
        return self.total / self.count


class _FrameMetric(MeanMetric):
    def __init__(self, subset: str = "all", joints: tuple[int, ...] | None = None, **kwargs) -> None:
        super().__init__(**kwargs)
        self.joints = None if joints is None else tuple(joints)
        if subset not in ("all", "visible", "occluded"):
            raise ValueError(f"subset must be all, visible or occluded, got {subset!r}")
        self.subset = subset

    def _masked(self, err: torch.Tensor, vis: torch.Tensor | None, valid: torch.Tensor | None) -> torch.Tensor:
        m = subset_mask(vis, self.subset, tuple(err.shape), err.device)
        if valid is not None:
            m = m & valid.bool()
        return err[m]


    def _frames(self, pred, gt, vis, valid):
        """Select the frames first (cheaper than computing every frame and masking)."""
        m = subset_mask(vis, self.subset, tuple(pred.shape[:-2]), pred.device)
        if valid is not None:
            m = m & valid.bool()
        return pred[m], gt[m]


class MPJPE(_FrameMetric):
    """MPJPE (mm) over ``subset`` frames; ``update(pred, gt, vis=None, valid=None)`` with ``(..., T, J, 3)``."""

    def values(self, pred, gt, vis=None, valid=None):
        return mpjpe(*self._frames(pred, gt, vis, valid), idx=self.joints)


class PAMPJPE(_FrameMetric):
    """PA-MPJPE (mm) over ``subset`` frames."""

    def values(self, pred, gt, vis=None, valid=None):
        p, g = self._frames(pred, gt, vis, valid)
        return pa_mpjpe(p, g, idx=self.joints) if p.shape[0] else p.new_zeros(0)


class AccelError(_FrameMetric):
    """Acceleration error (mm/frame^2); ``update(pred, gt, vis=None, valid=None)`` with ``(T, J, 3)``."""

    def values(self, pred, gt, vis=None, valid=None):
        err = accel_error(pred, gt, idx=self.joints)
        m = torch.ones_like(err, dtype=torch.bool)
        if valid is not None:  # all three frames of a second difference must be valid
            v = valid.bool()
            m = v[..., 2:] & v[..., 1:-1] & v[..., :-2]
        sub = subset_mask(None if vis is None else vis[..., 1:-1], self.subset, tuple(err.shape), err.device)
        return err[m & sub]


class GMPJPE(_FrameMetric):
    """GLAMR G-MPJPE (mm); ``update(pred, gt, pred_R, gt_R, vis=None)`` with world joints ``(T, J, 3)``."""

    def __init__(self, window: int = 250, subset: str = "all", joints: tuple[int, ...] | None = None, **kwargs) -> None:
        super().__init__(subset=subset, joints=joints, **kwargs)
        self.window = int(window)

    def values(self, pred, gt, pred_R, gt_R, vis=None, valid=None):
        return self._masked(g_mpjpe(pred, gt, pred_R, gt_R, self.window, idx=self.joints), vis, valid)


class GPVE(MeanMetric):
    """GLAMR G-PVE (mm); ``update(pred_verts, gt_verts, pred_root, gt_root, pred_R, gt_R)`` (see :func:`g_points_error`)."""

    def __init__(self, window: int = 250, **kwargs) -> None:
        super().__init__(**kwargs)
        self.window = int(window)

    def values(self, pred_verts, gt_verts, pred_root, gt_root, pred_R, gt_R):
        return g_points_error(pred_verts, gt_verts, pred_root, gt_root, pred_R, gt_R, self.window)


class WMPJPE(MeanMetric):
    """WHAM W-MPJPE100 (mm); ``update(pred, gt)`` with world joints ``(T, J, 3)``."""

    def __init__(self, chunk: int = 100, joints: tuple[int, ...] | None = None, **kwargs) -> None:
        super().__init__(**kwargs)
        self.chunk = int(chunk)
        self.joints = None if joints is None else tuple(joints)

    def values(self, pred, gt):
        return w_mpjpe(_sel(pred, self.joints), _sel(gt, self.joints), self.chunk)


class WAMPJPE(WMPJPE):
    """WHAM WA-MPJPE100 (mm)."""

    def values(self, pred, gt):
        return wa_mpjpe(_sel(pred, self.joints), _sel(gt, self.joints), self.chunk)


class RTE(MeanMetric):
    """Root translation error (%), one value per ``update(pred_root (T, 3), gt_root (T, 3))``."""

    def values(self, pred_root, gt_root):
        return rte(pred_root, gt_root).reshape(1)


class Jitter(MeanMetric):
    """Jitter (m/s^3) of the prediction; ``update(pred (T, J, 3))``."""

    def __init__(self, fps: float = 30.0, **kwargs) -> None:
        super().__init__(**kwargs)
        self.fps = float(fps)

    def values(self, pred):
        return jitter(pred, self.fps)


class FootSliding(MeanMetric):
    """Foot sliding (mm); ``update(pred, gt)`` world joints ``(T, 24, 3)``."""

    def __init__(self, contact_thresh: float = 0.01, **kwargs) -> None:
        super().__init__(**kwargs)
        self.contact_thresh = float(contact_thresh)

    def values(self, pred, gt):
        return foot_sliding(pred, gt, self.contact_thresh)


class RelativeTranslationError(MeanMetric):
    """Relative translation error (m); ``update(pred_p, pred_q, gt_p, gt_q)`` (see :func:`relative_errors`)."""

    def values(self, pred_p, pred_q, gt_p, gt_q):
        return relative_errors(pred_p, pred_q, gt_p, gt_q)[0]


class RelativeRotationError(MeanMetric):
    """Relative rotation error (degrees)."""

    def values(self, pred_p, pred_q, gt_p, gt_q):
        return relative_errors(pred_p, pred_q, gt_p, gt_q)[1]


class CameraATE(MeanMetric):
    """Camera trajectory error (m) after similarity alignment; ``update(pred_T_w2c, gt_T_w2c)`` ``(F, 4, 4)``."""

    def values(self, pred_T_w2c, gt_T_w2c):
        return camera_errors(pred_T_w2c, gt_T_w2c)[0]


class CameraRotationError(MeanMetric):
    """Camera rotation error (degrees) after the best global rotation."""

    def values(self, pred_T_w2c, gt_T_w2c):
        return camera_errors(pred_T_w2c, gt_T_w2c)[1]


class BestOfN(MeanMetric):
    """Best-of-N occluded-frame PA-MPJPE (mm), one value per person-sequence.

    ``update(samples (S, T, J, 3), gt (T, J, 3), vis (T,))``: each sample's PA-MPJPE averaged over the
    frames of ``subset`` (default occluded), minimum over samples.
    """

    def __init__(self, subset: str = "occluded", joints: tuple[int, ...] | None = None, **kwargs) -> None:
        super().__init__(**kwargs)
        self.subset = subset
        self.joints = None if joints is None else tuple(joints)

    def values(self, samples, gt, vis=None):
        err = pa_mpjpe(samples, gt.expand_as(samples), idx=self.joints)
        m = subset_mask(vis, self.subset, tuple(err.shape[-1:]), err.device)
        v = best_of_n(err, m)
        return v.reshape(1)


