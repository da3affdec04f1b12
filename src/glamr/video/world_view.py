"""Top-down world view of an optimized video scene (png of the whole clip, mp4 that follows time).

Every person's pelvis path and the camera path with its viewing direction in the world's (x, y) plane (z up,
metres), from the scene record and the result (:mod:`glamr.video.export` for the shared conventions). The
video draws the axes once and updates the changing artists in place each frame. Files are written atomically.
"""
from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from ..body import SMPL_PARENTS
from ..eval.results import ResultRecord
from ..scenes.record import SceneRecord
from ..utils.io import atomic_path
from .export import PALETTE, camera_centers, world_extent

__all__ = ["render_world_view"]


def _frustum_xy(C: np.ndarray, fwd: np.ndarray, hfov: float, length: float) -> np.ndarray | None:
    d = fwd[:2]
    n = np.linalg.norm(d)
    if n < 1e-6:
        return None
    d = d / n
    a = hfov / 2
    rot = lambda v, s: np.array([v[0] * math.cos(s) - v[1] * math.sin(s), v[0] * math.sin(s) + v[1] * math.cos(s)])  # noqa: E731
    return np.stack([C[:2], C[:2] + length * rot(d, a), C[:2] + length * rot(d, -a), C[:2]])


def _world_view_figure(scene: SceneRecord, result: ResultRecord, size_px: int = 720) -> tuple[Any, Any, dict]:
    """The png's figure (the whole clip's paths, legend, title) and what the frames of the video need."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    T_w2c = np.asarray(result.T_w2c, np.float64)
    C, fwd = camera_centers(T_w2c)
    K = np.asarray(scene.K, np.float64)
    hfov = 2 * math.atan(float(scene.image_size[0]) / 2 / K[0, 0])
    lo, hi = world_extent(result)
    ctx = {"C": C, "fwd": fwd, "hfov": hfov, "lo": lo, "hi": hi, "span": float((hi - lo).max()),
           "F": int(scene.num_frames), "fps": float(scene.fps), "joints": np.asarray(result.joints, np.float64)}
    dpi = 100
    fig, ax = plt.subplots(figsize=(size_px / dpi, size_px / dpi), dpi=dpi)
    _world_view_axes(ax, ctx)
    pel = ctx["joints"][:, :, 0, :2]
    F, step = ctx["F"], max(1, int(round(ctx["fps"])))
    ax.plot(C[:, 0], C[:, 1], "-", color="k", lw=1.5, label="camera")
    for f in range(0, F, step):
        tri = _frustum_xy(C[f], fwd[f], hfov, 0.08 * ctx["span"])
        if tri is not None:
            ax.plot(tri[:, 0], tri[:, 1], "-", color="0.45", lw=0.8)
    for i in range(pel.shape[0]):
        col = np.array(PALETTE[i % len(PALETTE)]) / 255
        ok = np.isfinite(pel[i]).all(-1)
        if not ok.any():
            continue
        ax.plot(pel[i, ok, 0], pel[i, ok, 1], "-", color=col, lw=2, label=f"person {i}")
        idx = np.nonzero(ok)[0]
        ax.plot(*pel[i, idx[0]], "o", color=col, ms=6)
        ax.plot(*pel[i, idx[-1]], ">", color=col, ms=7)
    ax.set_title(f"{scene.name}: top-down world view ({F / ctx['fps']:.1f} s)")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    return fig, ax, ctx


def _world_view_axes(ax: Any, ctx: dict) -> None:
    ax.set_xlim(ctx["lo"][0], ctx["hi"][0])
    ax.set_ylim(ctx["lo"][1], ctx["hi"][1])
    ax.set_aspect("equal")
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("world x (m)")
    ax.set_ylabel("world y (m)")


def _world_view_frames(fig: Any, ax: Any, ctx: dict) -> Any:
    """RGB frames ``(H, W, 3)`` uint8 of the world-view video, one per scene frame, drawn on ``fig``.

    The axes, grid and labels are drawn once and restored on every frame (blitting); the artists that change
    -- paths so far, field-of-view marks of the past seconds, the current field of view, skeletons, title --
    are updated in place and drawn over it in z-order.
    """
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Polygon

    C, fwd, hfov, span, F, fps = (ctx[k] for k in ("C", "fwd", "hfov", "span", "F", "fps"))
    joints = ctx["joints"]
    pel = joints[:, :, 0, :2]
    ax.clear()
    _world_view_axes(ax, ctx)
    title = ax.set_title(" ")
    fig.canvas.draw()
    background = fig.canvas.copy_from_bbox(fig.bbox)

    def line(*args: Any, **kw: Any) -> Any:
        (a,) = ax.plot([], [], *args, animated=True, **kw)
        return a

    cam = line("-", color="k", lw=1.5)
    # field-of-view marks every second, one polyline with NaN breaks: the first k marks are cut out of it
    step = max(1, int(round(fps)))
    marks = [(f, _frustum_xy(C[f], fwd[f], hfov, 0.08 * span)) for f in range(0, F, step)]
    mark_xy = np.concatenate([np.vstack([tri, [np.nan, np.nan]]) for _, tri in marks if tri is not None] or
                             [np.zeros((0, 2))])
    mark_end = np.cumsum([0] + [5 if tri is not None else 0 for _, tri in marks])  # rows after each mark
    mark_frames = np.array([f for f, _ in marks])
    frust = line("-", color="0.45", lw=0.8)
    people = []
    for i in range(pel.shape[0]):
        col = np.array(PALETTE[i % len(PALETTE)]) / 255
        ok = np.isfinite(pel[i]).all(-1)
        bones = LineCollection([], colors=[col], linewidths=1.5, animated=True)
        ax.add_collection(bones, autolim=False)
        people.append({"ok": np.cumsum(ok), "xy": pel[i, ok], "path": line("-", color=col, lw=2),
                       "start": line("o", color=col, ms=6), "bones": bones})
    fov = Polygon(np.zeros((4, 2)), closed=True, color="k", alpha=0.25, animated=True)
    ax.add_patch(fov)
    par = np.array([p for p in SMPL_PARENTS if p >= 0])
    chi = np.array([j for j, p in enumerate(SMPL_PARENTS) if p >= 0])
    artists = [cam, frust] + [a for p in people for a in (p["path"], p["start"])] + [fov] + \
        [p["bones"] for p in people] + [title]
    order = sorted(range(len(artists)), key=lambda k: artists[k].get_zorder())  # stable: insertion order kept
    for f in range(F):
        fig.canvas.restore_region(background)
        cam.set_data(C[: f + 1, 0], C[: f + 1, 1])
        rows = mark_end[int(np.searchsorted(mark_frames, f, side="right"))]
        frust.set_data(mark_xy[:rows, 0], mark_xy[:rows, 1])
        for i, p in enumerate(people):
            n = int(p["ok"][f])
            p["path"].set_data(p["xy"][:n, 0], p["xy"][:n, 1])
            p["start"].set_data(p["xy"][:1, 0], p["xy"][:1, 1])
            p["start"].set_visible(n > 0)
            p["path"].set_visible(n > 0)
            jf = joints[i, f]
            p["bones"].set_segments(np.stack([jf[par, :2], jf[chi, :2]], 1) if np.isfinite(jf).all() else [])
        tri = _frustum_xy(C[f], fwd[f], hfov, 0.15 * span)
        fov.set_visible(tri is not None)
        if tri is not None:
            fov.set_xy(tri)
        title.set_text(f"t = {f / fps:5.2f} s")
        for k in order:
            if artists[k].get_visible():
                fig.draw_artist(artists[k])
        yield np.asarray(fig.canvas.buffer_rgba())[..., :3]


def render_world_view(scene: SceneRecord, result: ResultRecord, png_path: str | os.PathLike,
                      mp4_path: str | os.PathLike | None = None, progress: bool = True, size_px: int = 720
                      ) -> dict[str, Any]:
    """Top-down world view (x right, y up on the page; world z up) as png and, optionally, mp4.

    Shows every person's pelvis path (colour per person, o = start, > = end) and the camera path (black)
    with its field of view every second. Returns a summary (path lengths, distances) for reports.
    """
    import matplotlib.pyplot as plt

    fig, ax, ctx = _world_view_figure(scene, result, size_px)
    C, F = ctx["C"], ctx["F"]
    pel = ctx["joints"][:, :, 0, :]  # (P, F, 3)
    try:
        with atomic_path(png_path, suffix=".png") as tmp:
            fig.savefig(tmp, format="png")
        if mp4_path is not None:
            from tqdm.auto import tqdm

            from .frames import VideoWriter

            with VideoWriter(mp4_path, ctx["fps"]) as w:
                for img in tqdm(_world_view_frames(fig, ax, ctx), total=F, desc="world-view video",
                                disable=not progress, dynamic_ncols=True, leave=False):
                    w.write(img)
    finally:
        plt.close(fig)
    summary: dict[str, Any] = {"camera_path_m": float(np.linalg.norm(np.diff(C[:, :2], axis=0), axis=-1).sum()),
                               "camera_height_m": [float(C[:, 2].min()), float(C[:, 2].max())], "people": []}
    for i in range(pel.shape[0]):
        xy = pel[i, :, :2]
        ok = np.isfinite(xy).all(-1)
        if ok.sum() < 2:
            summary["people"].append(None)
            continue
        d = np.linalg.norm(pel[i, ok, :2] - C[ok, :2], axis=-1)
        summary["people"].append({"path_m": float(np.linalg.norm(np.diff(xy[ok], axis=0), axis=-1).sum()),
                                  "net_displacement_m": float(np.linalg.norm(xy[ok][-1] - xy[ok][0])),
                                  "forward_m": _forward_distance(xy[ok], np.asarray(result.root_orient[i])[ok]),
                                  "camera_distance_m": [float(d.min()), float(np.median(d)), float(d.max())]})
    return summary


def _forward_distance(xy: np.ndarray, root_orient: np.ndarray) -> float:
    """Path length along the way the body faces (m): negative when a person moves backwards.

    ``xy (F, 2)`` pelvis positions, ``root_orient (F, 3)`` world root orientations (axis-angle); the facing is
    the body's forward (z) axis on the ground.
    """
    from scipy.spatial.transform import Rotation

    face = Rotation.from_rotvec(np.asarray(root_orient, np.float64)).as_matrix()[:-1, :2, 2]
    face = face / np.maximum(np.linalg.norm(face, axis=-1, keepdims=True), 1e-9)
    return float((np.diff(xy, axis=0) * face).sum())
