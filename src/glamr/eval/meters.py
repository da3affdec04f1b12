"""torchmetrics accumulators of the metrics of :mod:`glamr.eval.metrics`, pooling as each protocol pools.

Every accumulator keeps ``total`` and ``count`` of the finite entries its function returns and ``skipped``,
the number of non-finite entries it left out, so a report can show what it did not score beside the value.
``compute`` gives the mean (NaN when nothing was accumulated). ``protocol`` is the metric function's
:class:`~glamr.eval.protocol.Protocol`.
"""
from __future__ import annotations

import torch
from torchmetrics import Metric

from . import metrics as F
from .protocol import Protocol

__all__ = [
    "MeanMetric", "MPJPE", "PAMPJPE", "AccelGLAMR", "AccelWHAM", "GMPJPE", "GPVE", "WMPJPE", "WAMPJPE", "RTE",
    "Jitter", "FootSliding", "RelativeTranslationError", "RelativeRotationError", "CameraATE",
    "CameraRotationError", "BestOfN",
]


class MeanMetric(Metric):
    """Sum / count / skipped accumulator; subclasses turn their inputs into entries via ``values``."""

    full_state_update = False
    higher_is_better = False
    fn = None  # the metric function whose protocol this accumulator follows

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.add_state("total", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("count", default=torch.tensor(0, dtype=torch.long), dist_reduce_fx="sum")
        self.add_state("skipped", default=torch.tensor(0, dtype=torch.long), dist_reduce_fx="sum")

    @property
    def protocol(self) -> Protocol:
        return type(self).fn.protocol

    def values(self, *args, **kwargs) -> torch.Tensor:  # pragma: no cover - interface
        raise NotImplementedError

    def update(self, *args, **kwargs) -> None:
        v = self.values(*args, **kwargs).reshape(-1)
        ok = torch.isfinite(v)
        self.total += v[ok].double().sum()
        self.count += int(ok.sum())
        self.skipped += int((~ok).sum())

    def compute(self) -> torch.Tensor:
        if self.count == 0:
            return torch.tensor(float("nan"), dtype=torch.float64)
        return self.total / self.count


def _joints(joints) -> tuple[int, ...] | None:
    return None if joints is None else tuple(joints)


class _FrameMetric(MeanMetric):
    """A per-frame metric over the frames of ``subset`` (``all`` / ``visible`` / ``occluded``)."""

    def __init__(self, subset: str = "all", joints: tuple[int, ...] | None = None, **kwargs) -> None:
        super().__init__(**kwargs)
        if subset not in ("all", "visible", "occluded"):
            raise ValueError(f"subset must be all, visible or occluded, got {subset!r}")
        self.subset, self.joints = subset, _joints(joints)

    def _frames(self, pred, gt, vis):
        m = F.subset_mask(vis, self.subset, tuple(pred.shape[:-2]), pred.device)
        return pred[m], gt[m]


class MPJPE(_FrameMetric):
    """``update(pred_c, gt_c, vis=None)``: camera-frame joints ``(T, J, 3)``."""

    fn = F.mpjpe

    def values(self, pred, gt, vis=None):
        return F.mpjpe(*self._frames(pred, gt, vis), idx=self.joints)


class PAMPJPE(_FrameMetric):
    """``update(pred, gt, vis=None)``: joints ``(T, J, 3)`` in any frame."""

    fn = F.pa_mpjpe

    def values(self, pred, gt, vis=None):
        p, g = self._frames(pred, gt, vis)
        return F.pa_mpjpe(p, g, idx=self.joints) if p.shape[0] else p.new_zeros(0)


class AccelGLAMR(MeanMetric):
    """``update(pred_w, gt_w)``: one track's world joints ``(T, J, 3)``, existing frames concatenated."""

    fn = F.accel_glamr

    def __init__(self, joints: tuple[int, ...] | None = None, **kwargs) -> None:
        super().__init__(**kwargs)
        self.joints = _joints(joints)

    def values(self, pred, gt):
        return F.accel_glamr(pred, gt, idx=self.joints)


class AccelWHAM(MeanMetric):
    """``update(pred_c, gt_c)``: one track's camera-frame joints ``(T, J, 3)``, existing frames concatenated."""

    fn = F.accel_wham

    def __init__(self, fps: float = 30.0, joints: tuple[int, ...] | None = None, **kwargs) -> None:
        super().__init__(**kwargs)
        self.fps, self.joints = float(fps), _joints(joints)

    def values(self, pred, gt):
        return F.accel_wham(pred, gt, self.fps, idx=self.joints)


class GMPJPE(MeanMetric):
    """``update(pred, gt, pred_R, gt_R)``: one track's world joints ``(T, J, 3)`` and root rotations."""

    fn = F.g_mpjpe

    def __init__(self, window: int = 250, joints: tuple[int, ...] | None = None, **kwargs) -> None:
        super().__init__(**kwargs)
        self.window, self.joints = int(window), _joints(joints)

    def values(self, pred, gt, pred_R, gt_R):
        return F.g_mpjpe(pred, gt, pred_R, gt_R, self.window, idx=self.joints)


class GPVE(MeanMetric):
    """``update(pred_verts, gt_verts, pred_root, gt_root, pred_R, gt_R)``: vertices ``(T, V, 3)``."""

    fn = F.g_pve

    def __init__(self, window: int = 250, **kwargs) -> None:
        super().__init__(**kwargs)
        self.window = int(window)

    def values(self, pred_verts, gt_verts, pred_root, gt_root, pred_R, gt_R):
        return F.g_pve(pred_verts, gt_verts, pred_root, gt_root, pred_R, gt_R, self.window)


class WMPJPE(MeanMetric):
    """``update(pred, gt)``: one track's world joints ``(T, J, 3)``, existing frames concatenated."""

    fn = F.w_mpjpe

    def __init__(self, chunk: int = 100, joints: tuple[int, ...] | None = None, **kwargs) -> None:
        super().__init__(**kwargs)
        self.chunk, self.joints = int(chunk), _joints(joints)

    def values(self, pred, gt):
        return F.w_mpjpe(F._sel(pred, self.joints), F._sel(gt, self.joints), self.chunk)


class WAMPJPE(WMPJPE):
    fn = F.wa_mpjpe

    def values(self, pred, gt):
        return F.wa_mpjpe(F._sel(pred, self.joints), F._sel(gt, self.joints), self.chunk)


class RTE(MeanMetric):
    """``update(pred_root (T, 3), gt_root (T, 3))``: one track; its per-frame errors join the pool."""

    fn = F.rte

    def values(self, pred_root, gt_root):
        return F.rte(pred_root, gt_root)


class Jitter(MeanMetric):
    """``update(pred (T, J, 3))``: one track's predicted world joints."""

    fn = F.jitter

    def __init__(self, fps: float = 30.0, **kwargs) -> None:
        super().__init__(**kwargs)
        self.fps = float(fps)

    def values(self, pred):
        return F.jitter(pred, self.fps)


class FootSliding(MeanMetric):
    """``update(pred, gt)``: one track's world joints ``(T, 24, 3)``."""

    fn = F.foot_sliding

    def __init__(self, contact_thresh: float = 0.01, **kwargs) -> None:
        super().__init__(**kwargs)
        self.contact_thresh = float(contact_thresh)

    def values(self, pred, gt):
        return F.foot_sliding(pred, gt, self.contact_thresh)


class RelativeTranslationError(MeanMetric):
    """``update(pred_p, pred_q, gt_p, gt_q)`` (see :func:`~glamr.eval.metrics.relative_errors`), metres."""

    fn = F.relative_errors

    def values(self, pred_p, pred_q, gt_p, gt_q):
        return F.relative_errors(pred_p, pred_q, gt_p, gt_q)[0]


class RelativeRotationError(RelativeTranslationError):
    """Degrees."""

    def values(self, pred_p, pred_q, gt_p, gt_q):
        return F.relative_errors(pred_p, pred_q, gt_p, gt_q)[1]


class CameraATE(MeanMetric):
    """``update(pred_T_w2c, gt_T_w2c)`` ``(F, 4, 4)``, metres."""

    fn = F.camera_errors

    def values(self, pred_T_w2c, gt_T_w2c):
        return F.camera_errors(pred_T_w2c, gt_T_w2c)[0]


class CameraRotationError(CameraATE):
    """Degrees."""

    def values(self, pred_T_w2c, gt_T_w2c):
        return F.camera_errors(pred_T_w2c, gt_T_w2c)[1]


class BestOfN(MeanMetric):
    """``update(samples (S, T, J, 3), gt (T, J, 3), vis (T,))``: per frame of ``subset`` the best sample."""

    fn = F.best_of_n

    def __init__(self, subset: str = "occluded", joints: tuple[int, ...] | None = None, **kwargs) -> None:
        super().__init__(**kwargs)
        self.subset, self.joints = subset, _joints(joints)

    def values(self, samples, gt, vis=None):
        m = F.subset_mask(vis, self.subset, tuple(samples.shape[1:2]), samples.device)
        if not m.any():
            return samples.new_zeros(0)
        s = samples[:, m]
        return F.best_of_n(F.pa_mpjpe(s, gt[m].expand_as(s), idx=self.joints))
