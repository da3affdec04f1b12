"""A static world for the rendered benchmark (:mod:`glamr.scenes.rendered`), drawn with pyrender headless.

:class:`WorldRenderer` holds one pyrender scene: a textured ground (checkerboard + noise, so a camera-motion
estimator finds features on it), a sky colour, box and pillar props and the people's meshes (one flat colour
per body part). Per frame it renders the colour image and a segmentation pass; a solo segmentation pass per
person gives that person's unoccluded silhouette, so ``visible pixels / silhouette pixels`` is the person's
visibility. Every prop is in the segmentation map (pyrender leaves objects out of the map undrawn there, so
an occluder left out would not occlude).

Conventions: world z up, metres; OpenCV cameras ``T_w2c (4, 4)`` with intrinsics ``K (3, 3)``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..video.render import offscreen_scene

__all__ = ["Prop", "WorldRenderer", "ground_texture", "part_labels", "PART_NAMES"]

#: OpenCV camera (x right, y down, z forward) -> OpenGL camera (x right, y up, z backward)
_CV_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])

#: body parts coloured separately: skin (head, hands), shirt, sleeves (forearms), trousers, shoes
PART_NAMES = ("skin", "shirt", "sleeve", "trousers", "shoes")
_JOINT_PART = {
    "pelvis": "trousers", "left_hip": "trousers", "right_hip": "trousers", "left_knee": "trousers",
    "right_knee": "trousers", "left_ankle": "shoes", "right_ankle": "shoes", "left_foot": "shoes",
    "right_foot": "shoes", "spine1": "shirt", "spine2": "shirt", "spine3": "shirt", "neck": "skin",
    "head": "skin", "left_collar": "shirt", "right_collar": "shirt", "left_shoulder": "shirt",
    "right_shoulder": "shirt", "left_elbow": "sleeve", "right_elbow": "sleeve", "left_wrist": "skin",
    "right_wrist": "skin", "left_hand": "skin", "right_hand": "skin",
}


def part_labels(weights: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Part index (into :data:`PART_NAMES`) of every face, from its first vertex's dominant skinning joint."""
    from ..body.joints import SMPL_JOINT_NAMES

    joint_part = np.array([PART_NAMES.index(_JOINT_PART[n]) for n in SMPL_JOINT_NAMES])
    return joint_part[np.asarray(weights).argmax(1)][np.asarray(faces)[:, 0]]


@dataclass
class Prop:
    """A box on the ground: centre ``(x, y)``, size ``(sx, sy, sz)`` metres, yaw (rad) and rgb in [0, 1]."""

    center: Sequence[float]
    size: Sequence[float]
    yaw: float
    color: Sequence[float]

    def pose(self) -> np.ndarray:
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        T = np.eye(4)
        T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
        T[:3, 3] = [self.center[0], self.center[1], self.size[2] / 2.0]
        return T


def ground_texture(size: int, tiles: int, rng: np.random.Generator) -> np.ndarray:
    """RGB ``(size, size, 3)`` uint8: a ``tiles x tiles`` checkerboard of two stone tones with grain noise."""
    idx = (np.arange(size) * tiles // size)
    check = (idx[:, None] + idx[None, :]) % 2
    base = np.where(check[..., None] == 1, np.array([150, 140, 120]), np.array([95, 100, 90])).astype(np.float32)
    noise = rng.normal(0, 18, (size // 8, size // 8, 1)).astype(np.float32)
    noise = np.kron(noise, np.ones((8, 8, 1), np.float32))[:size, :size]
    fine = rng.normal(0, 10, (size, size, 1)).astype(np.float32)
    return np.clip(base + noise + fine, 0, 255).astype(np.uint8)


class WorldRenderer:
    """Offscreen ``width x height`` renders through ``K`` of a ground, props and people (see module doc)."""

    def __init__(self, width: int, height: int, K: np.ndarray, props: Sequence[Prop], ground_center: Sequence[float],
                 ground_size: float, tile_m: float, texture_px: int, sky: Sequence[float], seed: int) -> None:
        import trimesh

        self.width, self.height = int(width), int(height)
        pr, self.renderer, self.scene, self.cam_node = offscreen_scene(width, height, K, [*sky[:3], 1.0], 0.45,
                                                                       0.05, 300.0)
        self._pr = pr
        sun = np.eye(4)  # light travelling down and sideways (pyrender lights shine along their -z)
        a, b = 0.9, 0.5
        Rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
        Rz = np.array([[np.cos(b), -np.sin(b), 0], [np.sin(b), np.cos(b), 0], [0, 0, 1]])
        sun[:3, :3] = Rz @ Rx
        self.scene.add(pr.DirectionalLight(color=np.ones(3), intensity=2.5), pose=sun)
        # ground: one quad with a repeating texture (tile_m metres per checker tile)
        rng = np.random.default_rng(seed)
        h = ground_size / 2.0
        cx, cy = float(ground_center[0]), float(ground_center[1])
        pos = np.array([[cx - h, cy - h, 0], [cx + h, cy - h, 0], [cx + h, cy + h, 0], [cx - h, cy + h, 0]], np.float32)
        tiles_per_tex = 8
        rep = ground_size / (tile_m * tiles_per_tex)
        uv = np.array([[0, 0], [rep, 0], [rep, rep], [0, rep]], np.float32)
        tex = pr.Texture(source=ground_texture(int(texture_px), tiles_per_tex, rng), source_channels="RGB",
                         sampler=pr.Sampler(wrapS=10497, wrapT=10497))  # GL_REPEAT
        mat = pr.MetallicRoughnessMaterial(baseColorTexture=tex, metallicFactor=0.0, roughnessFactor=1.0)
        prim = pr.Primitive(positions=pos, normals=np.tile([[0, 0, 1.0]], (4, 1)).astype(np.float32),
                            texcoord_0=uv, indices=np.array([[0, 1, 2], [0, 2, 3]], np.uint32), material=mat)
        self.ground_node = self.scene.add(pr.Mesh([prim]))
        self.prop_nodes = []
        for p in props:
            tm = trimesh.creation.box(extents=np.asarray(p.size, np.float64))
            m = pr.MetallicRoughnessMaterial(baseColorFactor=[*p.color[:3], 1.0], metallicFactor=0.0,
                                             roughnessFactor=0.8)
            self.prop_nodes.append(self.scene.add(pr.Mesh.from_trimesh(tm, material=m, smooth=False), pose=p.pose()))
        self._people: list = []
        self._materials: dict[tuple, object] = {}

    def _material(self, color: Sequence[float]):
        key = tuple(round(float(c), 4) for c in color[:3])
        if key not in self._materials:
            self._materials[key] = self._pr.MetallicRoughnessMaterial(
                baseColorFactor=[*key, 1.0], metallicFactor=0.0, roughnessFactor=0.7)
        return self._materials[key]

    def set_people(self, people: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray, Sequence[Sequence[float]]]]
                   ) -> None:
        """The people of the next render: ``(vertices (V, 3), faces (F, 3), face part (F,), part colours)``."""
        pr = self._pr
        for n in self._people:
            self.scene.remove_node(n)
        self._people = []
        for verts, faces, parts, colors in people:
            prims = []
            for k, col in enumerate(colors):
                sel = faces[parts == k]
                if len(sel) == 0:
                    continue
                used, inv = np.unique(sel, return_inverse=True)
                v = np.asarray(verts, np.float32)[used]
                f = inv.reshape(-1, 3)
                n = _vertex_normals(v, f)
                prims.append(pr.Primitive(positions=v, normals=n, indices=f.astype(np.uint32),
                                          material=self._material(col)))
            self._people.append(self.scene.add(pr.Mesh(prims)))

    def _set_camera(self, T_w2c: np.ndarray) -> None:
        self.scene.set_pose(self.cam_node, np.linalg.inv(np.asarray(T_w2c, np.float64)) @ _CV_TO_GL)

    def render(self, T_w2c: np.ndarray) -> np.ndarray:
        """RGB ``(H, W, 3)`` uint8 of the world and the people set last, seen by ``T_w2c``."""
        self._set_camera(T_w2c)
        rgb, _ = self.renderer.render(self.scene)
        return rgb

    def segment(self, T_w2c: np.ndarray, solo: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """``labels (H, W)`` int (person k -> k + 1, props and ground -> 255, sky 0) with everything drawn, and
        ``silhouettes (P, H, W)`` bool: each person drawn alone (``solo=False``: empty ``(0, H, W)``)."""
        pr = self._pr
        self._set_camera(T_w2c)
        smap = {n: np.full(3, 255, np.uint8) for n in [self.ground_node, *self.prop_nodes]}
        for k, n in enumerate(self._people):
            smap[n] = np.full(3, k + 1, np.uint8)
        seg, _ = self.renderer.render(self.scene, flags=pr.RenderFlags.SEG, seg_node_map=smap)
        labels = seg[..., 0].astype(np.int64)
        sil = np.zeros((len(self._people) if solo else 0, self.height, self.width), bool)
        if solo:
            for k, n in enumerate(self._people):
                s, _ = self.renderer.render(self.scene, flags=pr.RenderFlags.SEG,
                                            seg_node_map={n: np.full(3, 1, np.uint8)})
                sil[k] = s[..., 0] > 0
        return labels, sil

    def close(self) -> None:
        self.renderer.delete()

    def __enter__(self) -> "WorldRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _vertex_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n = np.zeros_like(v)
    for i in range(3):
        np.add.at(n, f[:, i], fn)
    return (n / np.linalg.norm(n, axis=1, keepdims=True).clip(1e-12)).astype(np.float32)
