"""Exports of an optimized video scene: BVH per person, overlay video, world view (png/mp4), viser scene.

Inputs are the scene record (:mod:`glamr.scenes.record`) and the result (:mod:`glamr.eval.results`):
world z up, metres, SMPL 24-joint order; ``T_w2c (F, 4, 4)`` OpenCV cameras; person arrays ``(P, F, ...)``
NaN outside a person's track. Every file is written atomically (:mod:`glamr.utils.io`).

- **BVH** (:func:`write_bvh`): the SMPL tree with the body model's rest offsets (a T-pose, metres), the
  world converted to BVH's usual y-up axes (``x_bvh = Y_UP_TO_Z_UP^T x_world``), so Blender's importer
  (forward -Z, up Y, scale 1) shows the motion upright in metres. Channels ``Zrotation Xrotation
  Yrotation`` (``R = Rz Rx Ry``), root with positions; one frame per frame of the person's track.
- **Overlay** (:func:`render_overlay`): each frame with the result's body drawn through the optimized camera:
  the shaded mesh (``draw=mesh``, one colour per person, person id above the head; :mod:`.render`), the
  stick figure (``draw=skeleton``) or both, and the detected keypoints (white dots).
- **World view** (:func:`render_world_view`): top-down (x, y) plot of every person's pelvis path and the
  camera path with its viewing direction; png of the whole clip and an mp4 that follows time.
- **viser** (:func:`viser_scene`): ground grid, people meshes (a coarse copy of the body mesh) and/or
  skeletons per frame, person ids, paths, camera frustums; the initial view frames everyone's paths
  (:func:`framing_camera`); saved as a ``.viser`` recording and optionally served on ``127.0.0.1`` with a
  frame slider and "follow person k" (:mod:`glamr.video.view` serves an existing result folder).
"""
from __future__ import annotations

import contextlib
import io
import logging
import math
import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..body import SMPL_JOINT_NAMES, SMPL_PARENTS, BodyModel
from ..eval.results import ResultRecord
from ..geometry.camera import project_np
from ..scenes.record import SceneRecord
from ..utils.io import atomic_path, write_text_atomic

log = logging.getLogger(__name__)

__all__ = ["PALETTE", "write_bvh", "bvh_text", "project_result", "reprojection_errors", "render_overlay",
           "render_world_view", "viser_scene", "camera_centers", "mesh_body_for", "posed_vertices",
           "framing_camera", "coarse_mesh", "DRAW_MODES"]

#: what the overlay and the viser scene draw of a person
DRAW_MODES = ("mesh", "skeleton", "both")

#: person colours (RGB)
PALETTE = [(230, 80, 60), (60, 140, 230), (80, 190, 90), (240, 170, 40), (170, 90, 210), (40, 190, 190)]
_CAM_COLOR = (30, 30, 30)
#: y-up -> z-up world rotation (the convention of glamr.data.bvh)
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

_LEAF_TIP = {"head": (0.0, 0.10, 0.0), "left_hand": (0.05, 0.0, 0.0), "right_hand": (-0.05, 0.0, 0.0),
             "left_foot": (0.0, 0.0, 0.05), "right_foot": (0.0, 0.0, 0.05)}


def camera_centers(T_w2c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera centres ``(F, 3)`` and viewing directions ``(F, 3)`` in the world."""
    R, t = T_w2c[:, :3, :3], T_w2c[:, :3, 3]
    C = -np.einsum("fji,fj->fi", R, t)
    return C, R[:, 2, :]  # the third row of R_w2c is the optical axis in world coordinates


# ------------------------------------------------------------------------------------------------------ BVH
def bvh_text(rest_joints: np.ndarray, body_pose: np.ndarray, root_orient: np.ndarray, pelvis: np.ndarray,
             fps: float) -> str:
    """BVH file contents.

    Args:
        rest_joints: ``(24, 3)`` rest-pose joints of the body model (SMPL canonical frame, y up).
        body_pose: ``(T, 23, 3)`` axis-angle local rotations.
        root_orient: ``(T, 3)`` world (z-up) root orientation, axis-angle.
        pelvis: ``(T, 3)`` world pelvis positions.
        fps: frame rate.
    """
    from scipy.spatial.transform import Rotation

    rest = np.asarray(rest_joints, np.float64)
    T = body_pose.shape[0]
    offsets = rest - rest[[max(p, 0) for p in SMPL_PARENTS]]
    children: dict[int, list[int]] = {j: [] for j in range(24)}
    for j, p in enumerate(SMPL_PARENTS):
        if p >= 0:
            children[p].append(j)
    lines = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        ind = "  " * depth
        name = SMPL_JOINT_NAMES[j]
        if SMPL_PARENTS[j] < 0:
            lines.append(f"ROOT {name}")
            lines.append(f"{ind}{{")
            lines.append(f"{ind}  OFFSET 0.000000 0.000000 0.000000")
            lines.append(f"{ind}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
        else:
            o = offsets[j]
            lines.append(f"{ind}JOINT {name}")
            lines.append(f"{ind}{{")
            lines.append(f"{ind}  OFFSET {o[0]:.6f} {o[1]:.6f} {o[2]:.6f}")
            lines.append(f"{ind}  CHANNELS 3 Zrotation Xrotation Yrotation")
        for ch in children[j]:
            emit(ch, depth + 1)
        if not children[j]:
            tip = _LEAF_TIP.get(name, (0.0, 0.05, 0.0))
            lines.append(f"{ind}  End Site")
            lines.append(f"{ind}  {{")
            lines.append(f"{ind}    OFFSET {tip[0]:.6f} {tip[1]:.6f} {tip[2]:.6f}")
            lines.append(f"{ind}  }}")
        lines.append(f"{ind}}}")

    emit(0, 0)
    C = Y_UP_TO_Z_UP
    R_root = C.T @ Rotation.from_rotvec(np.asarray(root_orient, np.float64)).as_matrix()  # (T, 3, 3)
    pos = np.asarray(pelvis, np.float64) @ C  # rows: C^T p
    local = Rotation.from_rotvec(np.asarray(body_pose, np.float64).reshape(-1, 3)).as_matrix().reshape(T, 23, 3, 3)
    order = _dfs_order()
    eul_root = Rotation.from_matrix(R_root).as_euler("ZXY", degrees=True)
    eul = Rotation.from_matrix(local.reshape(-1, 3, 3)).as_euler("ZXY", degrees=True).reshape(T, 23, 3)
    lines += ["MOTION", f"Frames: {T}", f"Frame Time: {1.0 / float(fps):.8f}"]
    for t in range(T):
        vals = [*pos[t], *eul_root[t]]
        for j in order[1:]:
            vals.extend(eul[t, j - 1])
        lines.append(" ".join(f"{v:.5f}" for v in vals))
    return "\n".join(lines) + "\n"


def _dfs_order() -> list[int]:
    children: dict[int, list[int]] = {j: [] for j in range(24)}
    for j, p in enumerate(SMPL_PARENTS):
        if p >= 0:
            children[p].append(j)
    out: list[int] = []

    def walk(j: int) -> None:
        out.append(j)
        for c in children[j]:
            walk(c)

    walk(0)
    return out


def write_bvh(path: str | os.PathLike, body: BodyModel, result: ResultRecord, person: int, frames: np.ndarray,
              fps: float) -> Path:
    """One person's world motion over ``frames`` (its track) as a BVH file."""
    import torch

    f = np.asarray(frames)
    betas = None if result.betas is None else np.asarray(result.betas[person], np.float32)
    with torch.no_grad():
        b = torch.as_tensor(betas)[None] if betas is not None and betas.size and body.num_betas else None
        rest = body.rest_joints(b)
        rest = (rest[0] if rest.dim() == 3 else rest).double().numpy()
    trans = np.asarray(result.trans[person, f], np.float64)
    bp = np.asarray(result.body_pose[person, f] if result.body_pose is not None else np.zeros((len(f), 23, 3)))
    ro = np.asarray(result.root_orient[person, f], np.float64)
    bp, ro, trans = (np.nan_to_num(a) for a in (bp, ro, trans))
    return write_text_atomic(path, bvh_text(rest, bp, ro, trans + rest[0], fps))


# ------------------------------------------------------------------------------------------------ projection
def project_result(result: ResultRecord, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels ``(P, F, 24, 2)`` of the result's joints through its cameras, and depth ``(P, F, 24)``."""
    J = np.asarray(result.joints, np.float64)
    T = np.asarray(result.T_w2c, np.float64)
    cam = np.einsum("fij,pfkj->pfki", T[:, :3, :3], J) + T[None, :, None, :3, 3]
    z = cam[..., 2]
    return project_np(cam, np.asarray(K, np.float64)).astype(np.float32), z.astype(np.float32)


def reprojection_errors(scene: SceneRecord, result: ResultRecord) -> dict[str, Any]:
    """Pixel distance of the reprojected result joints to the detected keypoints (confidence > 0).

    Returns ``{"mean_px", "median_px", "per_person": [mean_px, ...], "count"}`` over visible frames.
    """
    uv, z = project_result(result, np.asarray(scene.K, np.float64))
    errs_all: list[np.ndarray] = []
    per: list[float | None] = []
    for i, p in enumerate(scene.persons):
        f = np.asarray(p.frames)
        kp = np.asarray(p.kp2d)
        m = (kp[..., 2] > 0) & np.asarray(p.vis)[:, None] & np.isfinite(uv[i, f]).all(-1) & (z[i, f] > 0)
        e = np.linalg.norm(uv[i, f] - kp[..., :2], axis=-1)[m]
        per.append(float(e.mean()) if e.size else None)
        errs_all.append(e)
    e = np.concatenate(errs_all) if errs_all else np.zeros(0)
    return {"mean_px": float(e.mean()) if e.size else None, "median_px": float(np.median(e)) if e.size else None,
            "per_person": per, "count": int(e.size)}


# -------------------------------------------------------------------------------------------------- overlay
def _draw_skeleton(img: np.ndarray, uv: np.ndarray, color: Sequence[int], thickness: int) -> None:
    import cv2

    for j, p in enumerate(SMPL_PARENTS):
        if p < 0 or not (np.isfinite(uv[j]).all() and np.isfinite(uv[p]).all()):
            continue
        a, b = tuple(int(round(v)) for v in uv[p]), tuple(int(round(v)) for v in uv[j])
        if max(abs(a[0]), abs(a[1]), abs(b[0]), abs(b[1])) > 100000:
            continue
        cv2.line(img, a, b, tuple(int(c) for c in color), thickness, cv2.LINE_AA)


def mesh_body_for(body: BodyModel, draw: str, cache_dir: str | os.PathLike = ".cache/glamr") -> BodyModel | None:
    """The body whose mesh the exports draw: ``body`` itself when it has one (``anny``, ``smpl``), else the anny
    mesh skinned on the skeleton's joints (same joints); ``None`` for ``draw=skeleton``."""
    if draw not in DRAW_MODES:
        from ..utils.errors import UserError

        raise UserError(f"export.draw={draw!r}: choose one of {list(DRAW_MODES)}")
    if draw == "skeleton":
        return None
    if getattr(body, "has_vertices", False):
        return body
    from ..body.anny import AnnyBodyModel, load_template
    from ..utils.errors import UserError

    try:
        tpl = load_template(cache_dir, "anny")
    except UserError as e:
        raise UserError(f"{e}; or draw stick figures: export.draw=skeleton") from None
    return AnnyBodyModel(tpl, height=float(getattr(body, "height", 1.70)))


def posed_vertices(mesh_body: BodyModel, result: ResultRecord, person: int, frames: np.ndarray) -> np.ndarray:
    """World vertices ``(len(frames), V, 3)`` float32 of one person of ``result``; NaN where it has no pose."""
    import torch

    f = np.asarray(frames)
    tr = np.asarray(result.trans[person, f], np.float64)
    ok = np.isfinite(tr).all(-1)
    bp = np.zeros((len(f), 23, 3)) if result.body_pose is None else np.asarray(result.body_pose[person, f])
    ro = np.asarray(result.root_orient[person, f])
    betas = None
    if result.betas is not None and np.size(result.betas[person]) and mesh_body.num_betas:
        betas = torch.as_tensor(np.nan_to_num(np.asarray(result.betas[person], np.float32)))
    with torch.no_grad():
        out = mesh_body(torch.as_tensor(np.nan_to_num(bp), dtype=torch.float32),
                        global_orient=torch.as_tensor(np.nan_to_num(ro), dtype=torch.float32), betas=betas,
                        transl=torch.as_tensor(np.nan_to_num(tr), dtype=torch.float32))
    v = out.vertices.float().numpy()
    v[~ok] = np.nan
    return v


def _faces(mesh_body: BodyModel) -> np.ndarray:
    return np.asarray(mesh_body.faces.detach().cpu().numpy() if hasattr(mesh_body.faces, "detach")
                      else mesh_body.faces, np.int64)


def _label(img: np.ndarray, text: str, xy: np.ndarray, color: Sequence[int], scale: float) -> None:
    import cv2

    if not np.isfinite(xy).all() or np.abs(xy).max() > 100000:
        return
    x, y = int(round(xy[0])), int(round(xy[1]))
    (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 2)
    x -= tw // 2
    cv2.rectangle(img, (x - 3, y - th - 5), (x + tw + 3, y + 4), tuple(int(c) for c in color), -1)
    cv2.putText(img, text, (x, y), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 2, cv2.LINE_AA)


def render_overlay(frames: Any, scene: SceneRecord, result: ResultRecord, path: str | os.PathLike,
                   fps: float | None = None, progress: bool = True, mesh_body: BodyModel | None = None,
                   draw: str = "mesh", chunk: int = 32) -> Path:
    """Overlay mp4: each person's mesh and/or skeleton (result) and the detected keypoints (scene record).

    ``frames`` is an iterable of ``(H, W, 3)`` uint8 RGB frames (e.g. :func:`glamr.video.frames.iter_frames`);
    ``fps``: the rate the mp4 plays at (the source video's; default the scene's). ``mesh_body``
    (:func:`mesh_body_for`) poses the meshes for ``draw=mesh|both``; without it only skeletons are drawn.
    """
    import cv2
    from tqdm.auto import tqdm

    from .frames import VideoWriter

    if draw not in DRAW_MODES:
        from ..utils.errors import UserError

        raise UserError(f"export.draw={draw!r}: choose one of {list(DRAW_MODES)}")
    K = np.asarray(scene.K, np.float64)
    T_w2c = np.asarray(result.T_w2c, np.float64)
    uv, z = project_result(result, K)
    F = int(scene.num_frames)
    P = uv.shape[0]
    meshes = mesh_body is not None and draw in ("mesh", "both")
    sticks = draw in ("skeleton", "both") or not meshes
    kp_by_frame: dict[int, list[tuple[int, np.ndarray]]] = {}
    for i, p in enumerate(scene.persons):
        for k, f in enumerate(np.asarray(p.frames)):
            if p.vis[k]:
                kp_by_frame.setdefault(int(f), []).append((i, p.kp2d[k]))
    renderer = None
    faces = None
    cache: dict[int, tuple[int, np.ndarray | None]] = {}
    if meshes:
        from .render import MeshRenderer

        W, H = (int(v) for v in scene.image_size)
        renderer = MeshRenderer(W, H, K)
        faces = _faces(mesh_body)
    # head-top label anchor: the head joint 0.25 m up (world z)
    top = np.asarray(result.joints, np.float64)[:, :, 15] + np.array([0.0, 0.0, 0.25])
    cam_top = np.einsum("fij,pfj->pfi", T_w2c[:, :3, :3], top) + T_w2c[None, :, :3, 3]
    uv_top = project_np(cam_top, np.asarray(K, np.float64))
    try:
        with VideoWriter(path, scene.fps if fps is None else fps) as w:
            for f, frame in enumerate(tqdm(frames, total=F, desc="overlay video", disable=not progress,
                                           dynamic_ncols=True, leave=False)):
                if f >= F:
                    break
                img = np.ascontiguousarray(frame).copy()
                th = max(2, round(img.shape[0] / 270))
                dot = max(1, round(img.shape[0] / 360))  # keypoint dots: small enough to show the body under them
                if meshes:
                    items = []
                    for i in range(P):
                        start, block = cache.get(i, (-1, None))
                        if block is None or not start <= f < start + len(block):
                            start, block = f, posed_vertices(mesh_body, result, i, np.arange(f, min(F, f + chunk)))
                            cache[i] = (start, block)
                        v = block[f - start]
                        if np.isfinite(v).all():
                            items.append((v, faces, np.array(PALETTE[i % len(PALETTE)]) / 255.0))
                    if items:
                        from .render import composite

                        rgba, _ = renderer.render(items, T_w2c[f])
                        img = composite(img, rgba, 0.85 if draw == "both" else 1.0)
                if sticks:
                    for i in range(P):
                        pts = uv[i, f].copy()
                        pts[~(z[i, f] > 0)] = np.nan
                        _draw_skeleton(img, pts, PALETTE[i % len(PALETTE)], th)
                for i, kp in kp_by_frame.get(f, []):
                    for j in np.nonzero(kp[:, 2] > 0)[0]:
                        cv2.circle(img, (int(round(kp[j, 0])), int(round(kp[j, 1]))), dot, (255, 255, 255), -1,
                                   cv2.LINE_AA)
                for i in range(P):
                    if cam_top[i, f, 2] > 0 and np.isfinite(uv[i, f]).all():
                        _label(img, str(i), uv_top[i, f], PALETTE[i % len(PALETTE)], max(0.4, img.shape[0] / 900))
                cv2.putText(img, f"{f}", (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2, cv2.LINE_AA)
                w.write(img)
    finally:
        if renderer is not None:
            renderer.close()
    return Path(path)


# ----------------------------------------------------------------------------------------------- world view
def _world_extent(result: ResultRecord) -> tuple[np.ndarray, np.ndarray]:
    pel = np.asarray(result.joints)[:, :, 0, :2].reshape(-1, 2)
    C, _ = camera_centers(np.asarray(result.T_w2c, np.float64))
    pts = np.concatenate([pel[np.isfinite(pel).all(-1)], C[:, :2]], 0)
    lo, hi = pts.min(0), pts.max(0)
    c, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2 * 1.15, 1.5)
    return c - half, c + half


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
    lo, hi = _world_extent(result)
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


# ---------------------------------------------------------------------------------------------------- viser
def _wxyz(R: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


def _bone_segments(j: np.ndarray) -> np.ndarray:
    par = [p for p in SMPL_PARENTS if p >= 0]
    ch = [k for k, p in enumerate(SMPL_PARENTS) if p >= 0]
    return np.stack([j[par], j[ch]], axis=1)  # (23, 2, 3)


def framing_camera(result: ResultRecord, fov_deg: float = 60.0) -> tuple[np.ndarray, np.ndarray]:
    """Initial viewer camera ``(position, look_at)`` framing every person's whole path (world z up).

    It looks at the centre of the people's pelvis paths from the side of the (median) video camera, 30 deg
    above the ground, far enough that a sphere holding every path and 1 m around it fills the view.
    """
    J = np.asarray(result.joints, np.float64)
    pts = J.reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(-1)]
    C, _ = camera_centers(np.asarray(result.T_w2c, np.float64))
    if not len(pts):
        pts = C
    lo, hi = pts.min(0), pts.max(0)
    centre = (lo + hi) / 2
    centre[2] = max(float(centre[2]), 0.9)
    radius = float(np.linalg.norm(hi - lo)) / 2 + 1.0
    d = np.median(C, axis=0) - centre
    d[2] = 0.0
    if np.linalg.norm(d) < 1e-6:
        d = np.array([0.0, -1.0, 0.0])
    d = d / np.linalg.norm(d)
    elev = math.radians(30.0)
    view = np.array([d[0] * math.cos(elev), d[1] * math.cos(elev), math.sin(elev)])
    dist = radius / math.sin(math.radians(fov_deg) / 2)
    return centre + dist * view, centre


def coarse_mesh(vertices: np.ndarray, faces: np.ndarray, cell: float = 0.03) -> tuple[np.ndarray, np.ndarray]:
    """A lighter copy of a mesh by vertex clustering: ``(kept vertex indices (V',), faces (F', 3))`` into them.

    Vertices of ``vertices (V, 3)`` (a rest pose) in one ``cell``-metre cube merge into the first of them;
    faces that collapse are dropped. The viewer poses the full mesh and sends only the kept vertices.
    """
    q = np.floor(np.asarray(vertices, np.float64) / cell).astype(np.int64)
    _, first, inv = np.unique(q, axis=0, return_index=True, return_inverse=True)
    inv = inv.reshape(-1)
    f = inv[np.asarray(faces)]
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    f = f[keep]
    used = np.unique(f)
    remap = np.full(len(first), -1)
    remap[used] = np.arange(len(used))
    return first[used], remap[f].astype(np.int32)


def viser_scene(scene: SceneRecord, result: ResultRecord, path: str | os.PathLike | None = None, serve: bool = False,
                port: int = 8080, max_frames: int = 600, mesh_body: BodyModel | None = None, draw: str = "mesh",
                follow: int | None = None, mesh_cell: float = 0.03, server: Any = None) -> Path | None:
    """Build the 3D scene in viser: ground, every person's mesh and/or skeleton over time, ids, paths, cameras.

    ``path``: save a ``.viser`` recording (play it back with viser's client, see the README). ``serve``:
    keep a server on ``127.0.0.1:port`` with a frame slider and a "follow" choice until interrupted (Ctrl-C);
    ``follow``: the person the view follows at start. ``mesh_body`` (:func:`mesh_body_for`) poses the meshes
    (``mesh_cell``: the coarse copy's cell, m). ``server``: build into this viser server (tests), left running.
    """
    import time

    import viser

    if draw not in DRAW_MODES:
        from ..utils.errors import UserError

        raise UserError(f"export.draw={draw!r}: choose one of {list(DRAW_MODES)}")
    T_w2c = np.asarray(result.T_w2c, np.float64)
    C, _ = camera_centers(T_w2c)
    R_c2w = np.transpose(T_w2c[:, :3, :3], (0, 2, 1))
    K = np.asarray(scene.K, np.float64)
    W, H = (float(v) for v in scene.image_size)
    vfov = 2 * math.atan(H / 2 / K[1, 1])
    joints = np.asarray(result.joints, np.float64)
    P, F = joints.shape[:2]
    step = max(1, math.ceil(F / max_frames))
    lo, hi = _world_extent(result)
    meshes = mesh_body is not None and draw in ("mesh", "both")
    sticks = draw in ("skeleton", "both") or not meshes
    own_server = server is None
    quiet = contextlib.nullcontext() if serve else contextlib.redirect_stdout(io.StringIO())
    if own_server:
        with quiet:  # viser prints its URL banner: only worth showing when serving
            server = viser.ViserServer(host="127.0.0.1", port=int(port) if serve else 0, verbose=False)
    try:
        server.scene.set_up_direction("+z")
        cam_pos, look_at = framing_camera(result)
        server.initial_camera.position = tuple(float(v) for v in cam_pos)
        server.initial_camera.look_at = tuple(float(v) for v in look_at)
        ctr = (lo + hi) / 2
        size = float((hi - lo).max()) + 4.0
        server.scene.add_grid("/ground", width=size, height=size, plane="xy", position=(ctr[0], ctr[1], 0.0),
                              cell_size=0.5, section_size=1.0)
        cam_path = np.stack([C[:-1], C[1:]], axis=1)
        if len(cam_path):
            server.scene.add_line_segments("/camera/path", cam_path.astype(np.float32), (30, 30, 30), thickness=0.02)
        for f in range(0, F, max(1, int(round(scene.fps)))):
            server.scene.add_camera_frustum(f"/camera/every_second/{f:05d}", fov=vfov, aspect=W / H, scale=0.15,
                                            color=(120, 120, 120), wxyz=_wxyz(R_c2w[f]), position=C[f])
        for i in range(P):
            pel = joints[i, :, 0]
            ok = np.isfinite(pel).all(-1)
            seg = np.stack([pel[:-1], pel[1:]], axis=1)[ok[:-1] & ok[1:]]
            if len(seg):
                server.scene.add_line_segments(f"/people/{i}/path", seg.astype(np.float32),
                                               PALETTE[i % len(PALETTE)], thickness=0.02)
        current = server.scene.add_camera_frustum("/camera/current", fov=vfov, aspect=W / H, scale=0.4,
                                                  color=(20, 20, 20), wxyz=_wxyz(R_c2w[0]), position=C[0])
        skel, mesh_h, labels = [], [], []
        verts: list[np.ndarray] = []
        if meshes:
            import torch

            with torch.no_grad():
                rest = mesh_body(torch.zeros(23, 3)).vertices.float().numpy()
            keep, cfaces = coarse_mesh(rest, _faces(mesh_body), mesh_cell)
            for i in range(P):
                verts.append(posed_vertices(mesh_body, result, i, np.arange(F))[:, keep])
                v0 = np.nan_to_num(verts[i][0])
                mesh_h.append(server.scene.add_mesh_simple(f"/people/{i}/mesh", v0.astype(np.float32), cfaces,
                                                           color=PALETTE[i % len(PALETTE)], flat_shading=False))
        for i in range(P):
            j0 = np.nan_to_num(joints[i, 0])
            if sticks:
                skel.append(server.scene.add_line_segments(f"/people/{i}/skeleton",
                                                           _bone_segments(j0).astype(np.float32),
                                                           PALETTE[i % len(PALETTE)], thickness=0.03))
            labels.append(server.scene.add_label(f"/people/{i}/id", f"person {i}",
                                                 position=tuple(j0[15] + np.array([0.0, 0.0, 0.35]))))
        state = {"follow": follow}

        def show(f: int) -> None:
            current.wxyz, current.position = _wxyz(R_c2w[f]), C[f]
            for i in range(P):
                jf = joints[i, f]
                vis = bool(np.isfinite(jf).all())
                labels[i].visible = vis
                if vis:
                    labels[i].position = tuple(jf[15] + np.array([0.0, 0.0, 0.35]))
                if sticks:
                    skel[i].visible = vis
                    if vis:
                        skel[i].points = _bone_segments(jf).astype(np.float32)
                if meshes:
                    mesh_h[i].visible = vis
                    if vis:
                        mesh_h[i].vertices = verts[i][f].astype(np.float32)
            k = state["follow"]
            if k is not None and 0 <= k < P and np.isfinite(joints[k, f, 0]).all():
                target = joints[k, f, 0]
                for client in server.get_clients().values():
                    off = np.asarray(client.camera.position) - np.asarray(client.camera.look_at)
                    if np.linalg.norm(off) < 1e-6:
                        off = np.array([0.0, -4.0, 2.0])
                    client.camera.look_at = tuple(target)
                    client.camera.position = tuple(target + off)

        out = None
        if path is not None:
            ser = server.get_scene_serializer()
            for f in range(0, F, step):
                show(f)
                ser.insert_sleep(step / float(scene.fps))
            data = ser.serialize()
            with atomic_path(path, suffix=".viser") as tmp:
                tmp.write_bytes(data)
            out = Path(path)
        show(0)
        if serve:
            slider = server.gui.add_slider("frame", min=0, max=F - 1, step=1, initial_value=0)
            playing = server.gui.add_checkbox("play", initial_value=True)
            options = ["nobody"] + [f"person {i}" for i in range(P)]
            pick = server.gui.add_dropdown("follow", options=options,
                                           initial_value=options[0] if follow is None else options[follow + 1])

            def on_pick(_) -> None:
                state["follow"] = None if pick.value == "nobody" else int(pick.value.split()[-1])

            pick.on_update(on_pick)
            slider.on_update(lambda _: show(int(slider.value)))
            print(f"viser: http://127.0.0.1:{server.get_port()} (Ctrl-C to stop)", flush=True)
            try:
                while True:
                    if playing.value:
                        slider.value = (int(slider.value) + 1) % F
                    time.sleep(1.0 / float(scene.fps))
            except KeyboardInterrupt:
                pass
        return out
    finally:
        if own_server:
            with contextlib.nullcontext() if serve else contextlib.redirect_stdout(io.StringIO()):
                server.stop()
