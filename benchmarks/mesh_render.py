"""Mesh body costs on the CPU: posing (skinning) per frame and headless rendering per frame.

    python benchmarks/mesh_render.py [--source anny|base] [--cache-dir .cache/glamr] [--frames 60]
                                     [--result-dir outputs/video/<clip> --video <clip.mp4>]

Posing: ``AnnyBodyModel`` on a 300-frame walk, ms per frame and person (batched, as the exports do).
Rendering: pyrender (EGL, Mesa llvmpipe) of one and two people at 640x480 and 960x540, ms per frame,
mesh upload included; "overlay" adds the compositing over a video frame. The template is built first when
the cache folder has none (once; 1.5-4 min for source=anny). With ``--result-dir`` (a ``demo.py video=...``
output folder) and ``--video``: the wall time the mesh adds to that clip's overlay and viser exports.
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np
import torch


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--source", default="anny", choices=["anny", "base"])
    ap.add_argument("--cache-dir", default=".cache/glamr")
    ap.add_argument("--frames", type=int, default=60, help="rendered frames per setting")
    ap.add_argument("--result-dir", default=None, help="a demo.py video=... output folder")
    ap.add_argument("--video", default=None, help="the clip of --result-dir")
    args = ap.parse_args()
    if args.result_dir:
        return export_costs(args)

    from glamr.body.anny import AnnyBodyModel, load_template
    from glamr.geometry import intrinsics_from_image_size
    from glamr.video.render import MeshRenderer, composite

    t0 = time.perf_counter()
    body = AnnyBodyModel(load_template(args.cache_dir, args.source))
    print(f"template load ({args.source}): {time.perf_counter() - t0:.2f} s, {body.num_vertices} vertices, "
          f"{body.faces.shape[0]} faces")
    T = 300
    t = torch.arange(T) / 30.0
    bp = torch.zeros(T, 23, 3)
    bp[:, 0, 0] = 0.5 * torch.sin(2 * math.pi * t)  # hips swing
    bp[:, 1, 0] = -0.5 * torch.sin(2 * math.pi * t)
    bp[:, 3, 0] = 0.6 * (1 + torch.sin(2 * math.pi * t)) / 2  # knees
    bp[:, 4, 0] = 0.6 * (1 - torch.sin(2 * math.pi * t)) / 2
    go = torch.tensor([math.pi / 2, 0.0, 0.0]).expand(T, 3)  # upright, world z up
    tr = torch.stack([1.2 * t, torch.zeros(T), torch.zeros(T)], -1)
    with torch.no_grad():
        body(bp[:32], go[:32], None, tr[:32])
        best = float("inf")
        for _ in range(3):
            t0 = time.perf_counter()
            for a in range(0, T, 32):
                out = body(bp[a:a + 32], go[a:a + 32], None, tr[a:a + 32])
            best = min(best, time.perf_counter() - t0)
        verts = torch.cat([body(bp[a:a + 32], go[a:a + 32], None, tr[a:a + 32]).vertices
                           for a in range(0, T, 32)]).numpy()
    print(f"posing + skinning: {best / T * 1e3:.2f} ms per frame per person (torch threads {torch.get_num_threads()})")
    faces = body.faces.numpy()
    for W, H in ((640, 480), (960, 540)):
        K = intrinsics_from_image_size(W, H, 60.0).numpy()
        C = np.array([4.0, -6.0, 1.5])
        for people in (1, 2):
            with MeshRenderer(W, H, K) as r:
                frame = np.full((H, W, 3), 90, np.uint8)
                times, comp = [], []
                for f in range(args.frames + 3):
                    k = f % T
                    target = np.array([verts[k, :, 0].mean(), 0.0, 1.0])
                    z = target - C
                    z /= np.linalg.norm(z)
                    x = np.cross(z, [0.0, 0.0, 1.0])
                    x /= np.linalg.norm(x)
                    y = np.cross(z, x)
                    Tw = np.eye(4)
                    Tw[:3, :3] = np.stack([x, y, z])
                    Tw[:3, 3] = -Tw[:3, :3] @ C
                    items = [(verts[k] + np.array([0.0, 1.0 * i, 0.0]), faces, (0.9, 0.35, 0.25))
                             for i in range(people)]
                    t0 = time.perf_counter()
                    rgba, _ = r.render(items, Tw)
                    t1 = time.perf_counter()
                    composite(frame, rgba)
                    t2 = time.perf_counter()
                    if f >= 3:  # warm-up frames left out
                        times.append(t1 - t0)
                        comp.append(t2 - t0)
            print(f"render {W}x{H}, {people} person(s): {np.median(times) * 1e3:.1f} ms per frame "
                  f"(overlay incl. compositing {np.median(comp) * 1e3:.1f} ms)")


def export_costs(args) -> None:
    import tempfile
    from pathlib import Path

    from glamr.body import SkeletonBodyModel
    from glamr.video import export, scene3d
    from glamr.video.frames import iter_frames
    from glamr.video.view import load_output

    if not args.video:
        raise SystemExit("--result-dir needs --video (the clip it was made from)")
    scene, result = load_output(args.result_dir)
    mesh = export.mesh_body_for(SkeletonBodyModel(), "mesh", args.cache_dir)
    with tempfile.TemporaryDirectory() as tmp:
        for draw in ("skeleton", "mesh"):
            t0 = time.perf_counter()
            export.render_overlay(iter_frames(args.video), scene, result, Path(tmp) / f"{draw}.mp4", progress=False,
                                  mesh_body=mesh, draw=draw)
            t1 = time.perf_counter()
            scene3d.viser_scene(scene, result, Path(tmp) / f"{draw}.viser", mesh_body=mesh, draw=draw)
            t2 = time.perf_counter()
            size = (Path(tmp) / f"{draw}.viser").stat().st_size / 1e6
            print(f"draw={draw}: overlay {t1 - t0:.1f} s, viser {t2 - t1:.1f} s ({size:.2f} MB), "
                  f"{scene.num_frames} frames at {scene.image_size[0]}x{scene.image_size[1]}")


if __name__ == "__main__":
    main()
