"""The viser 3D scene of an optimized video scene: ground grid, people (coarse meshes and/or skeletons) per
frame, person ids, paths, camera frustums; saved as a ``.viser`` recording, optionally served on 127.0.0.1.

The initial view frames everyone's paths (:func:`framing_camera`); served scenes offer a frame slider and
"follow person k" (:mod:`glamr.video.view` serves an existing result folder). Conventions: :mod:`glamr.video.export`.
"""
from __future__ import annotations

import contextlib
import io
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from ..body import SMPL_PARENTS, BodyModel
from ..eval.results import ResultRecord
from ..scenes.record import SceneRecord
from ..utils.io import atomic_path
from .export import DRAW_MODES, PALETTE, _faces, camera_centers, posed_vertices, world_extent

__all__ = ["viser_scene", "framing_camera", "coarse_mesh"]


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
    lo, hi = world_extent(result)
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
