"""Exports of an optimized video scene: BVH per person, overlay video (world view and viser scene beside it).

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
- **World view**: :mod:`glamr.video.world_view` (top-down paths, png + mp4).
- **viser**: :mod:`glamr.video.scene3d` (3D scene recording, served on 127.0.0.1 on request).
"""
from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..body import SMPL_JOINT_NAMES, SMPL_PARENTS, BodyModel
from ..eval.results import ResultRecord
from ..geometry.camera import project_np
from ..scenes.record import SceneRecord
from ..utils.io import write_text_atomic

log = logging.getLogger(__name__)

__all__ = ["PALETTE", "write_bvh", "bvh_text", "project_result", "reprojection_errors", "render_overlay",
           "camera_centers", "world_extent", "mesh_body_for", "posed_vertices", "DRAW_MODES"]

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


def world_extent(result: ResultRecord) -> tuple[np.ndarray, np.ndarray]:
    """The square (x, y) window ``(lo, hi)`` around every pelvis path and the camera path, with a margin."""
    pel = np.asarray(result.joints)[:, :, 0, :2].reshape(-1, 2)
    C, _ = camera_centers(np.asarray(result.T_w2c, np.float64))
    pts = np.concatenate([pel[np.isfinite(pel).all(-1)], C[:, :2]], 0)
    lo, hi = pts.min(0), pts.max(0)
    c, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2 * 1.15, 1.5)
    return c - half, c + half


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
