"""Shaded body meshes drawn with pyrender, headless on the CPU (EGL on Mesa llvmpipe; no display, no GPU).

:class:`MeshRenderer` renders the meshes of several people through an OpenCV pinhole camera (``K``,
``T_w2c``, world z up) into an RGBA image; :func:`composite` lays it over a video frame. One flat colour per
person, lit by an ambient term, one light along the view and a key light from above.
"""
from __future__ import annotations

import os
from typing import Sequence

import numpy as np

from ..utils.errors import UserError

__all__ = ["MeshRenderer", "composite", "import_pyrender", "offscreen_scene"]

#: OpenCV camera (x right, y down, z forward) -> OpenGL camera (x right, y up, z backward)
_CV_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])


def import_pyrender():
    """pyrender with the headless EGL platform; one clear line when the [mesh] extra is missing."""
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    try:
        import pyrender
    except ImportError:
        from ..body.anny import MESH_EXTRA_HINT

        raise UserError(f"drawing meshes needs pyrender; {MESH_EXTRA_HINT}, or export.draw=skeleton") from None
    return pyrender


def offscreen_scene(width: int, height: int, K: np.ndarray, background: Sequence[float], ambient: float,
                    znear: float, zfar: float):
    """``(pyrender, renderer, scene, camera node)``: a headless ``width x height`` renderer and a scene with an
    intrinsics camera ``K (3, 3)`` (the camera node's pose is set per frame); one line when EGL is missing."""
    pr = import_pyrender()
    K = np.asarray(K, np.float64)
    try:
        renderer = pr.OffscreenRenderer(int(width), int(height))
    except Exception as e:  # noqa: BLE001 - EGL/Mesa missing: say which libraries
        raise UserError(f"headless rendering failed ({type(e).__name__}: {e}); install Mesa's EGL "
                        "(Debian: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri) and keep "
                        "PYOPENGL_PLATFORM=egl") from None
    scene = pr.Scene(bg_color=list(background), ambient_light=[ambient] * 3)
    cam = pr.IntrinsicsCamera(fx=K[0, 0], fy=K[1, 1], cx=K[0, 2], cy=K[1, 2], znear=znear, zfar=zfar)
    return pr, renderer, scene, scene.add(cam, pose=np.eye(4))


class MeshRenderer:
    """Offscreen renderer of ``width x height`` images through intrinsics ``K (3, 3)``."""

    def __init__(self, width: int, height: int, K: np.ndarray, znear: float = 0.05, zfar: float = 200.0) -> None:
        self.width, self.height = int(width), int(height)
        pr, self.renderer, self.scene, self.cam_node = offscreen_scene(width, height, K, [0.0, 0.0, 0.0, 0.0], 0.35,
                                                                       znear, zfar)
        self._pr = pr
        self.head_light = self.scene.add(pr.DirectionalLight(color=np.ones(3), intensity=1.6), pose=np.eye(4))
        key = np.eye(4)
        key[:3, :3] = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]) @ np.array(
            [[1.0, 0.0, 0.0], [0.0, np.cos(0.6), -np.sin(0.6)], [0.0, np.sin(0.6), np.cos(0.6)]])
        self.scene.add(pr.DirectionalLight(color=np.ones(3), intensity=1.0), pose=key)  # from above, world z up
        self._nodes: list = []
        self._materials: dict[tuple, object] = {}

    def _material(self, color: Sequence[float]):
        key = tuple(round(float(c), 4) for c in color)
        if key not in self._materials:
            self._materials[key] = self._pr.MetallicRoughnessMaterial(
                baseColorFactor=[*key[:3], 1.0], metallicFactor=0.0, roughnessFactor=0.7, alphaMode="OPAQUE")
        return self._materials[key]

    def render(self, meshes: Sequence[tuple[np.ndarray, np.ndarray, Sequence[float]]], T_w2c: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
        """RGBA ``(H, W, 4)`` uint8 and depth ``(H, W)`` (0 where empty) of ``(vertices (V, 3), faces (F, 3),
        rgb in [0, 1])`` meshes seen by the OpenCV camera ``T_w2c (4, 4)``."""
        import trimesh

        pr = self._pr
        for n in self._nodes:
            self.scene.remove_node(n)
        self._nodes = []
        for verts, faces, color in meshes:
            tm = trimesh.Trimesh(np.asarray(verts, np.float32), np.asarray(faces), process=False)
            mesh = pr.Mesh.from_trimesh(tm, material=self._material(color), smooth=True)
            self._nodes.append(self.scene.add(mesh))
        pose = np.linalg.inv(np.asarray(T_w2c, np.float64)) @ _CV_TO_GL
        self.scene.set_pose(self.cam_node, pose)
        self.scene.set_pose(self.head_light, pose)
        rgba, depth = self.renderer.render(self.scene, flags=pr.RenderFlags.RGBA)
        return rgba, depth

    def close(self) -> None:
        self.renderer.delete()

    def __enter__(self) -> "MeshRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def composite(frame: np.ndarray, rgba: np.ndarray, opacity: float = 1.0) -> np.ndarray:
    """``frame (H, W, 3)`` uint8 with the rendered ``rgba`` laid over it."""
    a = rgba[..., 3:4].astype(np.float32) / 255.0 * float(opacity)
    out = frame.astype(np.float32) * (1.0 - a) + rgba[..., :3].astype(np.float32) * a
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)
