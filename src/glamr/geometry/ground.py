"""Ground alignment of a world-frame result: the floor at ``z = 0`` under the people's feet.

The global optimization fixes the world's height only through the first camera, so the people can stand in or
above the ``z = 0`` plane. :func:`align_ground` measures where the feet touch the floor and moves the whole
world -- every person *and* every camera by the same vector -- so the floor lands at ``z = 0``; a camera and
the points it sees moving together leave every projection, hence the reprojection error, unchanged.

Measurement (world z up, metres, SMPL joint order):

- **foot height** of a person on a frame: the lowest of the four foot joints (ankles, toes) minus
  ``clearance`` (the joints' height above the sole: a toe joint sits ~3 cm above the floor);
- **contact frames**: frames where that lowest joint moves slower than ``contact_speed`` (m/s) horizontally
  (a planted foot), among the frames in ``mask`` (e.g. where the person is seen);
- **contact height** of a person: the median foot height over its contact frames (the ``fallback_pct``-th
  percentile of all its frames when fewer than ``min_contact`` are in contact, e.g. for a jumping person);
- **the scene's floor**: the median of the people's contact heights weighted by their contact frames (one
  floor for everyone; the per-person residuals are reported, not applied, since moving one person alone
  would change what the camera sees).

``drift_window_s > 0`` also removes a slow drift of the floor's height over time: each frame is shifted
by the running median (over that window) of the contact heights around it, people and camera of that frame
together, so each frame's projection stays unchanged; the world velocities change by the drift removed.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["FOOT_JOINTS", "foot_heights", "ground_offsets", "foot_height_stats", "align_ground",
           "align_scene_ground", "GroundAlignment"]

#: SMPL joints that can touch the floor: left/right ankle, left/right foot (toes)
FOOT_JOINTS = (7, 8, 10, 11)


def foot_heights(joints: np.ndarray, clearance: float = 0.0) -> np.ndarray:
    """Lowest foot joint's height above ``z = 0`` minus ``clearance``: ``joints (P, F, 24, 3)`` -> ``(P, F)``.

    NaN where a person has no joints on a frame.
    """
    z = np.asarray(joints, np.float64)[..., FOOT_JOINTS, 2]
    with np.errstate(invalid="ignore"):
        low = np.where(np.isfinite(z).all(-1), np.nanmin(np.where(np.isfinite(z), z, np.inf), -1), np.nan)
    return low - float(clearance)


def _contact_mask(joints: np.ndarray, fps: float, contact_speed: float) -> np.ndarray:
    """``(P, F)``: the lowest foot joint moves slower than ``contact_speed`` (m/s) on the ground plane."""
    J = np.asarray(joints, np.float64)[..., FOOT_JOINTS, :]  # (P, F, 4, 3)
    z = np.where(np.isfinite(J[..., 2]), J[..., 2], np.inf)
    k = np.argmin(z, -1)  # (P, F) which foot joint is lowest
    low = np.take_along_axis(J, k[..., None, None].repeat(3, -1), -2)[..., 0, :]  # (P, F, 3)
    # speed of the same joint between neighbouring frames (central where both neighbours exist)
    Jk_next = np.take_along_axis(np.roll(J, -1, 1), k[..., None, None].repeat(3, -1), -2)[..., 0, :]
    Jk_prev = np.take_along_axis(np.roll(J, 1, 1), k[..., None, None].repeat(3, -1), -2)[..., 0, :]
    fwd = np.linalg.norm((Jk_next - low)[..., :2], axis=-1)
    bwd = np.linalg.norm((low - Jk_prev)[..., :2], axis=-1)
    fwd[:, -1] = np.nan
    bwd[:, 0] = np.nan
    speed = np.fmin(fwd, bwd) * float(fps)  # NaN only where neither neighbour exists
    with np.errstate(invalid="ignore"):
            return np.isfinite(speed) & (speed < float(contact_speed))


@dataclass
class GroundAlignment:
    """What :func:`align_ground` measured and did.

    ``shift (F,)``: metres added to every world z on each frame (constant unless drift correction is on);
    ``contact_height (P,)``: each person's contact height before the shift (NaN: no frames);
    ``floor``: the scene's floor height before the shift; ``stats``: :func:`foot_height_stats` before/after.
    """

    shift: np.ndarray
    contact_height: np.ndarray
    floor: float
    stats: dict[str, Any]


def ground_offsets(joints: np.ndarray, mask: np.ndarray | None = None, fps: float = 30.0, clearance: float = 0.0,
                   contact_speed: float = 0.3, min_contact: int = 5, fallback_pct: float = 10.0
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-person contact heights ``(P,)``, their weights ``(P,)`` (contact frames used) and the contact
    mask ``(P, F)`` of a world result's ``joints (P, F, 24, 3)``; see the module docstring."""
    h = foot_heights(joints, clearance)
    P, F = h.shape
    m = np.isfinite(h) if mask is None else (np.asarray(mask, bool) & np.isfinite(h))
    contact = _contact_mask(joints, fps, contact_speed) & m
    heights = np.full(P, np.nan)
    weights = np.zeros(P)
    for i in range(P):
        if contact[i].sum() >= min_contact:
            heights[i], weights[i] = float(np.median(h[i, contact[i]])), float(contact[i].sum())
        elif m[i].any():
            heights[i], weights[i] = float(np.percentile(h[i, m[i]], fallback_pct)), 1.0
    return heights, weights, contact


def _weighted_median(x: np.ndarray, w: np.ndarray) -> float:
    ok = np.isfinite(x) & (w > 0)
    if not ok.any():
        return 0.0
    x, w = x[ok], w[ok]
    o = np.argsort(x)
    c = np.cumsum(w[o])
    return float(x[o][np.searchsorted(c, 0.5 * c[-1])])


def foot_height_stats(joints: np.ndarray, mask: np.ndarray | None = None, clearance: float = 0.0,
                      contact: np.ndarray | None = None) -> list[dict[str, Any] | None]:
    """Per person (``None``: no frames): frames with the feet below the floor (and with the lowest foot joint
    itself below ``z = 0``), median / min / 5th percentile foot height (m) over the frames in ``mask``, and the
    median over its ``contact`` frames."""
    h = foot_heights(joints, clearance)
    m = np.isfinite(h) if mask is None else (np.asarray(mask, bool) & np.isfinite(h))
    out: list[dict[str, Any] | None] = []
    for i in range(h.shape[0]):
        v = h[i, m[i]]
        if not v.size:
            out.append(None)
            continue
        c = h[i, m[i] & contact[i]] if contact is not None else np.zeros(0)
        out.append({"frames": int(v.size), "frames_below_ground": int((v < 0).sum()),
                    "frames_joint_below_z0": int((v + clearance < 0).sum()),
                    "median_m": round(float(np.median(v)), 4), "min_m": round(float(v.min()), 4),
                    "p5_m": round(float(np.percentile(v, 5)), 4),
                    "contact_frames": int(c.size),
                    "contact_median_m": round(float(np.median(c)), 4) if c.size else None})
    return out


def _running_median(t: np.ndarray, values: np.ndarray, at: np.ndarray, half: float) -> np.ndarray:
    out = np.full(len(at), np.nan)
    for k, a in enumerate(at):
        sel = np.abs(t - a) <= half
        if sel.any():
            out[k] = float(np.median(values[sel]))
    return out


def align_ground(result: Any, mask: np.ndarray | None = None, fps: float = 30.0, clearance: float = 0.0,
                 contact_speed: float = 0.3, min_contact: int = 5, fallback_pct: float = 10.0,
                 drift_window_s: float = 0.0) -> GroundAlignment:
    """Move a world result so the floor under the feet is ``z = 0``, in place.

    ``result``: a :class:`glamr.eval.results.ResultRecord` (``T_w2c (F, 4, 4)``, ``joints (P, F, 24, 3)``,
    ``trans (P, F, 3)``, optional ``vertices``, ``samples_joints``); every person and camera of a frame move up
    by the same ``shift[f]``, so every projection is unchanged. ``mask (P, F)``: frames to measure on
    (default: all finite). See the module docstring for the other settings.
    """
    J = np.asarray(result.joints, np.float64)
    P, F = J.shape[:2]
    heights, weights, contact = ground_offsets(J, mask, fps, clearance, contact_speed, min_contact, fallback_pct)
    floor = _weighted_median(heights, weights)
    before = foot_height_stats(J, mask, clearance, contact)
    shift = np.full(F, -floor)
    if drift_window_s > 0 and contact.any():
        h = foot_heights(J, clearance)
        pf, ff = np.nonzero(contact)
        # each contact sample relative to its own person's height: a drift common to everyone is left
        rel = h[pf, ff] - np.nan_to_num(heights[pf] - floor)
        drift = _running_median(ff.astype(np.float64), rel, np.arange(F, dtype=np.float64),
                                0.5 * drift_window_s * float(fps))
        if np.isfinite(drift).any():
            idx = np.arange(F)
            ok = np.isfinite(drift)
            drift = np.interp(idx, idx[ok], drift[ok])
            shift = -drift
    _shift_world(result, shift)
    J2 = np.asarray(result.joints, np.float64)
    after = foot_height_stats(J2, mask, clearance, contact)
    stats = {"floor_before_m": round(floor, 4), "shift_m": [round(float(shift.min()), 4), round(float(shift.max()), 4)],
             "clearance_m": float(clearance),
             "people": [{"before": b, "after": a} if b is not None else None for b, a in zip(before, after)]}
    return GroundAlignment(shift=shift, contact_height=heights, floor=floor, stats=stats)


def _shift_world(result: Any, shift: np.ndarray) -> None:
    """Add ``shift[f]`` to every world z of frame ``f`` (people and cameras)."""
    d = np.zeros((len(shift), 3))
    d[:, 2] = shift
    T = np.asarray(result.T_w2c, np.float64).copy()
    # x_c = R x_w + t = R (x_w + d) + (t - R d): the camera sees the moved world as before
    T[:, :3, 3] -= np.einsum("fij,fj->fi", T[:, :3, :3], d)
    dt = np.asarray(result.T_w2c).dtype
    result.T_w2c = T.astype(dt)
    for key, lead in (("joints", (None, slice(None), None)), ("trans", (None, slice(None))),
                      ("vertices", (None, slice(None), None)), ("samples_joints", (None, None, slice(None), None))):
        v = getattr(result, key, None)
        if v is None:
            continue
        v = np.asarray(v)
        setattr(result, key, (v.astype(np.float64) + d[lead]).astype(v.dtype))


def align_scene_ground(result: Any, scene: Any, clearance: float = 0.0, drift_window_s: float = 0.0
                       ) -> dict[str, Any]:
    """:func:`align_ground` of a result measured on the frames where each person of ``scene`` (a
    :class:`glamr.scenes.record.SceneRecord`: ``persons[i].frames``, ``.vis``, ``num_frames``, ``fps``) is seen;
    returns the statistics (for ``summary.json``)."""
    P, F = np.asarray(result.joints).shape[:2]
    mask = np.zeros((P, F), bool)
    for i, p in enumerate(scene.persons):
        mask[i, np.asarray(p.frames)[np.asarray(p.vis, bool)]] = True
    return align_ground(result, mask, fps=float(scene.fps), clearance=clearance,
                        drift_window_s=drift_window_s).stats
