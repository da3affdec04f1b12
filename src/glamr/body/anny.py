"""The ``anny`` body model: a license-free mesh (anny, MakeHuman CC0 assets) skinned to the SMPL 24-joint tree.

Posing uses glamr's own motion representation unchanged: SMPL-tree local rotations, root orientation,
translation and the ``skeleton`` body's 4-dim shape vector. The joints are exactly the ``skeleton`` body's
joints for the same parameters (same rest joints, same forward kinematics); the mesh is linear-blend
skinned on those joints, so joints, stick figure and surface agree.

The template (built once from anny, then a ~2 MB ``.npz`` under ``<cache_dir>/body/``) is made as follows:

1. **Mesh and weights.** anny's ``cmu_mb`` rig at its default phenotype (every phenotype value 0.5), z up,
   turned into SMPL's canonical frame (x left, y up, z forward) and scaled to the skeleton's 1.70 m.
2. **Retargeting to the 24-joint tree** (fixed table :data:`BONE_TO_JOINT`): every one of anny's 31 bones
   hands its skinning weights to the SMPL joint whose rotation moves that part of the body (the thigh bone
   ``LeftUpLeg`` to ``left_hip``, the shin ``LeftLeg`` to ``left_knee`` ...). The 24 joints on anny's rest
   mesh are bone heads (:data:`JOINT_FROM_BONE`).
3. **Rest pose.** anny's rest pose (arms down ~45 deg) is turned into the skeleton's T-pose: each joint with a
   child (:data:`DIRECTION_CHILD`) gets the smallest rotation that points its bone along the skeleton's
   rest bone; skinning applies them.
4. **Proportions.** Each joint is moved onto the skeleton's rest joint; a vertex moves by the skinning-weighted
   sum of its joints' moves, so bone lengths follow the skeleton (a few cm) and the joints sit where the
   skeleton's are. For a shape vector ``b``: ``V(b) = s(b) U + W (J(b) - s(b) P)`` with ``s(b)`` the height
   factor ``exp(0.06 b0)``, ``U``/``P`` the T-posed template vertices/joints, ``W (V, 24)`` the weights and
   ``J(b)`` the skeleton's rest joints.

The *mesh's joint centres* (:meth:`AnnyBodyModel.joint_centres`) are fixed vertex combinations around each
joint (24 nearest vertices of the joint's own limb, weights that reproduce the joint exactly at rest): they show
how far skinning moves the surface away from the kinematic joints in a pose (measured in docs/RESULTS.md).

``source="base"`` builds the same template from anny's raw MakeHuman base mesh in the wheel (no phenotype
blending, a few seconds instead of anny's 1.5-4 min model build): for tests and quick looks.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..utils.errors import UserError
from .base import BodyModel, BodyOutput
from .joints import JOINT_INDEX, NUM_JOINTS, SMPL_JOINT_NAMES, SMPL_PARENTS
from .skeleton import NEUTRAL_HEIGHT, SkeletonBodyModel

__all__ = ["AnnyBodyModel", "AnnyTemplate", "BONE_TO_JOINT", "JOINT_FROM_BONE", "DIRECTION_CHILD",
           "template_file", "load_template", "build_template", "MESH_EXTRA_HINT"]

TEMPLATE_VERSION = 1
ANNY_RIG = "cmu_mb"
MESH_EXTRA_HINT = "install the mesh extra: pip install -e '.[mesh]' (anny, pyrender, PyOpenGL)"

#: anny ``cmu_mb`` bone -> the SMPL joint whose rotation moves the vertices that bone moves.
BONE_TO_JOINT: dict[str, str] = {
    "Hips": "pelvis", "LHipJoint": "pelvis", "RHipJoint": "pelvis",
    "LeftUpLeg": "left_hip", "RightUpLeg": "right_hip",
    "LeftLeg": "left_knee", "RightLeg": "right_knee",
    "LeftFoot": "left_ankle", "RightFoot": "right_ankle",
    "LeftToeBase": "left_foot", "RightToeBase": "right_foot",
    "LowerBack": "spine1", "Spine": "spine2", "Spine1": "spine3",
    "Neck": "neck", "Neck1": "neck", "Head": "head",
    "LeftShoulder": "left_collar", "RightShoulder": "right_collar",
    "LeftArm": "left_shoulder", "RightArm": "right_shoulder",
    "LeftForeArm": "left_elbow", "RightForeArm": "right_elbow",
    "LeftHand": "left_wrist", "RightHand": "right_wrist", "LThumb": "left_wrist", "RThumb": "right_wrist",
    "LeftFingerBase": "left_wrist", "RightFingerBase": "right_wrist",
    "LeftHandFinger1": "left_hand", "RightHandFinger1": "right_hand",
}

#: SMPL joint -> the anny bone whose head is that joint on anny's rest mesh.
JOINT_FROM_BONE: dict[str, str] = {
    "pelvis": "Hips", "left_hip": "LeftUpLeg", "right_hip": "RightUpLeg", "spine1": "LowerBack",
    "left_knee": "LeftLeg", "right_knee": "RightLeg", "spine2": "Spine", "left_ankle": "LeftFoot",
    "right_ankle": "RightFoot", "spine3": "Spine1", "left_foot": "LeftToeBase", "right_foot": "RightToeBase",
    "neck": "Neck", "left_collar": "LeftShoulder", "right_collar": "RightShoulder", "head": "Head",
    "left_shoulder": "LeftArm", "right_shoulder": "RightArm", "left_elbow": "LeftForeArm",
    "right_elbow": "RightForeArm", "left_wrist": "LeftHand", "right_wrist": "RightHand",
    "left_hand": "LeftHandFinger1", "right_hand": "RightHandFinger1",
}

#: joint -> the child whose direction its rest rotation aligns (joints not listed keep their parent's).
DIRECTION_CHILD: dict[str, str] = {
    "left_hip": "left_knee", "right_hip": "right_knee", "left_knee": "left_ankle", "right_knee": "right_ankle",
    "left_ankle": "left_foot", "right_ankle": "right_foot", "spine1": "spine2", "spine2": "spine3",
    "spine3": "neck", "neck": "head", "left_collar": "left_shoulder", "right_collar": "right_shoulder",
    "left_shoulder": "left_elbow", "right_shoulder": "right_elbow", "left_elbow": "left_wrist",
    "right_elbow": "right_wrist", "left_wrist": "left_hand", "right_wrist": "right_hand",
}

#: z-up anny frame (x left, -y forward) -> SMPL canonical frame (x left, y up, z forward)
_ANNY_TO_SMPL = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
_REGRESSOR_K = 24  # vertices per joint centre
_SOLE_HEIGHT = 0.02  # m above the lowest foot vertex: the sole vertices


@dataclass
class AnnyTemplate:
    """The skinned template (see the module docstring); float32 except the index arrays."""

    vertices: np.ndarray  # (V, 3) T-posed template U, SMPL canonical frame, 1.70 m body
    joints: np.ndarray  # (24, 3) T-posed template joints P
    weights: np.ndarray  # (V, 24) skinning weights on the SMPL joints (rows sum to 1)
    faces: np.ndarray  # (F, 3) int32 triangles
    regressor_index: np.ndarray  # (24, K) int32 vertices of each joint centre
    regressor_weight: np.ndarray  # (24, K) their weights (sum 1; reproduce the rest joints)
    foot_vertices: np.ndarray  # (2, S) int32 sole vertices (left, right); -1 pads
    source: str = "anny"

    def save(self, path: str | os.PathLike) -> Path:
        from ..utils.io import atomic_path

        with atomic_path(path, suffix=".npz") as tmp:
            np.savez_compressed(tmp, vertices=self.vertices, joints=self.joints, weights=self.weights,
                                faces=self.faces, regressor_index=self.regressor_index,
                                regressor_weight=self.regressor_weight, foot_vertices=self.foot_vertices,
                                source=np.array(self.source), version=np.array(TEMPLATE_VERSION))
        return Path(path)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "AnnyTemplate":
        with np.load(path) as z:
            return cls(**{k: z[k] for k in ("vertices", "joints", "weights", "faces", "regressor_index",
                                              "regressor_weight", "foot_vertices")}, source=str(z["source"]))


# ------------------------------------------------------------------------------------------------ building
def _swing(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation taking direction ``a`` to direction ``b``."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    v, c = np.cross(a, b), float(a @ b)
    if np.linalg.norm(v) < 1e-9:
        return np.eye(3) if c > 0 else -np.eye(3)  # opposite directions do not occur in the rig tables
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


def template_from_rig(vertices_zup: np.ndarray, faces: np.ndarray, bone_labels: list[str], bone_heads_zup: np.ndarray,
                      bone_index: np.ndarray, bone_weight: np.ndarray, source: str) -> AnnyTemplate:
    """The template from anny's rigged mesh (z-up metres; per-vertex bone indices and weights)."""
    V = vertices_zup.shape[0]
    v = np.asarray(vertices_zup, np.float64) @ _ANNY_TO_SMPL.T
    heads = np.asarray(bone_heads_zup, np.float64) @ _ANNY_TO_SMPL.T
    missing = sorted(set(BONE_TO_JOINT) - set(bone_labels))
    if missing:
        raise ValueError(f"anny rig {ANNY_RIG!r} lacks bones {missing}: the retargeting table needs anny==0.6.2")
    label_joint = np.array([JOINT_INDEX[BONE_TO_JOINT[b]] if b in BONE_TO_JOINT else -1 for b in bone_labels])
    W = np.zeros((V, NUM_JOINTS))
    for k in range(bone_index.shape[1]):
        j = label_joint[bone_index[:, k]]
        ok = (j >= 0) & (bone_weight[:, k] > 0)
        np.add.at(W, (np.nonzero(ok)[0], j[ok]), bone_weight[ok, k])
    s = W.sum(1, keepdims=True)
    W = np.where(s > 0, W / np.maximum(s, 1e-12), np.eye(NUM_JOINTS)[0])  # unweighted vertices follow the pelvis
    A = np.stack([heads[bone_labels.index(JOINT_FROM_BONE[n])] for n in SMPL_JOINT_NAMES])
    scale = NEUTRAL_HEIGHT / float(v[:, 1].max() - v[:, 1].min())
    v, A = v * scale, A * scale

    skel = SkeletonBodyModel(NEUTRAL_HEIGHT).rest_joints(None).double().numpy()
    # 3. rest pose -> the skeleton's T-pose: world rotation of every joint, then linear blend skinning
    R = np.zeros((NUM_JOINTS, 3, 3))
    newA = np.zeros_like(A)
    for j, p in enumerate(SMPL_PARENTS):
        name = SMPL_JOINT_NAMES[j]
        if name in DIRECTION_CHILD:
            c = JOINT_INDEX[DIRECTION_CHILD[name]]
            R[j] = _swing(A[c] - A[j], skel[c] - skel[j])
        else:
            R[j] = np.eye(3) if p < 0 else R[p]
        newA[j] = A[j] if p < 0 else newA[p] + R[p] @ (A[j] - A[p])
    t = newA - np.einsum("jab,jb->ja", R, A)
    Wv = np.einsum("vj,jab->vab", W, R)
    U = np.einsum("vab,vb->va", Wv, v) + W @ t
    # joint centres: nearest vertices of the joint's own limb at the neutral rest pose
    rest = U + W @ (skel - newA)
    reg_i = np.zeros((NUM_JOINTS, _REGRESSOR_K), np.int32)
    reg_w = np.zeros((NUM_JOINTS, _REGRESSOR_K))
    for j, p in enumerate(SMPL_PARENTS):
        near = [j] + ([p] if p >= 0 else []) + [c for c, q in enumerate(SMPL_PARENTS) if q == j]
        cand = np.nonzero(W[:, near].sum(1) > 0.5)[0]
        idx = cand[np.argsort(np.linalg.norm(rest[cand] - skel[j], axis=1))[:_REGRESSOR_K]]
        M = np.concatenate([rest[idx].T, np.ones((1, len(idx)))], 0)  # (4, K)
        u = np.full(len(idx), 1.0 / len(idx))
        w = u + M.T @ np.linalg.solve(M @ M.T, np.append(skel[j], 1.0) - M @ u)
        reg_i[j], reg_w[j] = idx, w
    feet = []
    for side in ("left", "right"):
        fw = W[:, [JOINT_INDEX[f"{side}_ankle"], JOINT_INDEX[f"{side}_foot"]]].sum(1)
        cand = np.nonzero(fw > 0.5)[0]
        low = rest[cand, 1].min()
        feet.append(cand[rest[cand, 1] < low + _SOLE_HEIGHT])
    n = max(len(f) for f in feet)
    foot = np.full((2, n), -1, np.int32)
    for i, f in enumerate(feet):
        foot[i, : len(f)] = f
    return AnnyTemplate(vertices=U.astype(np.float32), joints=newA.astype(np.float32), weights=W.astype(np.float32),
                        faces=np.asarray(faces, np.int32), regressor_index=reg_i,
                        regressor_weight=reg_w.astype(np.float32), foot_vertices=foot, source=source)


def _import_anny():
    try:
        import anny  # noqa: F401
    except ImportError:
        raise UserError(f"body=anny / mesh drawing: the anny package is missing; {MESH_EXTRA_HINT}") from None
    return anny


def _build_from_anny(work_dir: Path) -> AnnyTemplate:
    """anny's phenotype model at its default phenotype (anny builds from the assets inside its wheel)."""
    anny = _import_anny()
    from anny.paths import get_anny_cache_path, set_anny_cache_path

    old = get_anny_cache_path()
    set_anny_cache_path(work_dir)  # anny's ~0.8 GB intermediate cache: removed once the template is saved
    try:
        model = anny.Anny(rig=ANNY_RIG, topology="anny")
        with torch.no_grad():
            rest = model.get_rest_model(model.get_phenotype_blendshape_coefficients())
            return template_from_rig(rest["rest_vertices"][0].numpy(), model.get_triangular_faces().numpy(),
                                     list(model.bone_labels), rest["rest_bone_heads"][0].numpy(),
                                     model.vertex_bone_indices.numpy(), model.vertex_bone_weights.numpy(), "anny")
    finally:
        set_anny_cache_path(old)


def _build_from_base_mesh() -> AnnyTemplate:
    """anny's raw MakeHuman base mesh and ``cmu_mb`` weights (no phenotype blending; seconds)."""
    _import_anny()
    import json

    from anny.models.full_model import _get_coordinates_regressor
    from anny.paths import get_anny_root_dir
    from anny.utils.obj_utils import load_obj_file

    root = get_anny_root_dir() / "data" / "mpfb2"
    v, _, groups = load_obj_file(str(root / "3dobjs" / "base.obj"), dtype=torch.float64)
    for g in groups.values():
        g["vertex_unique_indices"] = torch.unique(g["face_vertex_indices"].flatten())
    rig = json.loads((root / "rigs" / "standard" / f"rig.{ANNY_RIG}.json").read_text())
    rig = rig.get("bones", rig)
    wdata = json.loads((root / "rigs" / "standard" / f"weights.{ANNY_RIG}.json").read_text())["weights"]
    labels = sorted(rig)
    vz = v.numpy() * 0.1 @ np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]]).T  # anny's world transform
    heads = np.stack([vz[np.asarray(_get_coordinates_regressor(groups, rig[b]["head"]))].mean(0) for b in labels])
    fv = groups["body"]["face_vertex_indices"].numpy()
    tris = fv if fv.shape[1] == 3 else np.concatenate([fv[:, [0, 1, 2]], fv[:, [0, 2, 3]]], 0)
    used = np.unique(tris)
    remap = np.full(v.shape[0], -1)
    remap[used] = np.arange(len(used))
    per_vertex: list[list[tuple[int, float]]] = [[] for _ in range(v.shape[0])]
    for bi, b in enumerate(labels):
        for vi, w in wdata.get(b, []):
            per_vertex[vi].append((bi, w))
    k = max(len(x) for x in per_vertex)
    idx = np.zeros((v.shape[0], k), np.int64)
    wt = np.zeros((v.shape[0], k))
    for vi, x in enumerate(per_vertex):
        for n, (bi, w) in enumerate(x):
            idx[vi, n], wt[vi, n] = bi, w
    return template_from_rig(vz[used], remap[tris], labels, heads, idx[used], wt[used], "base")


def template_file(cache_dir: str | os.PathLike, source: str = "anny") -> Path:
    """Where the template for ``source`` lives under the project's cache folder."""
    try:
        import importlib.metadata as md

        ver = md.version("anny")
    except Exception:  # noqa: BLE001 - anny not installed: the name still identifies the format
        ver = "none"
    key = hashlib.sha256(f"{source}|{ANNY_RIG}|{ver}|{TEMPLATE_VERSION}".encode()).hexdigest()[:10]
    return Path(str(cache_dir)).expanduser() / "body" / f"anny-{source}-{key}.npz"


def build_template(cache_dir: str | os.PathLike, source: str = "anny") -> Path:
    """Build the template once into ``<cache_dir>/body/`` (reused afterwards); returns its path."""
    if source not in ("anny", "base"):
        raise UserError(f"body.source={source!r}: choose anny (the phenotype model) or base (the raw base mesh)")
    path = template_file(cache_dir, source)
    if path.is_file():
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    print(f"building the anny body template once (anny: 1.5-4 min on a CPU) -> {path}", flush=True)
    if source == "anny":
        work = Path(tempfile.mkdtemp(prefix="anny-build-", dir=path.parent))
        try:
            tpl = _build_from_anny(work)
        finally:
            shutil.rmtree(work, ignore_errors=True)
    else:
        tpl = _build_from_base_mesh()
    return tpl.save(path)


def load_template(cache_dir: str | os.PathLike, source: str = "anny") -> AnnyTemplate:
    return AnnyTemplate.load(build_template(cache_dir, source))


# -------------------------------------------------------------------------------------------------- model
class _SkinnedOutput(BodyOutput):
    """A :class:`BodyOutput` whose vertices are skinned on first access: joint-only callers (the
    optimization, the networks' losses) pay for forward kinematics alone, as with ``body=skeleton``."""

    def __init__(self, joints: torch.Tensor, global_rots: torch.Tensor, skin) -> None:  # noqa: D107
        self.joints, self.global_rots, self._skin, self._vertices = joints, global_rots, skin, None

    @property  # type: ignore[override]
    def vertices(self) -> torch.Tensor:
        if self._vertices is None:
            self._vertices = self._skin()
        return self._vertices

    @vertices.setter
    def vertices(self, value: torch.Tensor) -> None:
        self._vertices = value


class AnnyBodyModel(BodyModel):
    """anny's mesh skinned on the ``skeleton`` body's joints (13.7k vertices; any batch shape, differentiable)."""

    num_betas = SkeletonBodyModel.num_betas
    has_vertices = True

    def __init__(self, template: AnnyTemplate, height: float = NEUTRAL_HEIGHT) -> None:
        super().__init__()
        self.skeleton = SkeletonBodyModel(height=height)
        self.height = float(height)
        self.source = template.source
        f = torch.float32
        self.register_buffer("template_vertices", torch.as_tensor(template.vertices, dtype=f), persistent=False)
        self.register_buffer("template_joints", torch.as_tensor(template.joints, dtype=f), persistent=False)
        self.register_buffer("weights", torch.as_tensor(template.weights, dtype=f), persistent=False)
        self.register_buffer("faces_tensor", torch.as_tensor(template.faces.astype(np.int64)), persistent=False)
        self.register_buffer("regressor_index", torch.as_tensor(template.regressor_index.astype(np.int64)),
                             persistent=False)
        self.register_buffer("regressor_weight", torch.as_tensor(template.regressor_weight, dtype=f),
                             persistent=False)
        self.foot_vertices = [fv[fv >= 0].astype(np.int64) for fv in template.foot_vertices]

    @property
    def faces(self) -> torch.Tensor:
        return self.faces_tensor

    @property
    def num_vertices(self) -> int:
        return int(self.template_vertices.shape[0])

    def rest_joints(self, betas: torch.Tensor | None = None) -> torch.Tensor:
        return self.skeleton.rest_joints(betas)

    def _scale(self, betas: torch.Tensor | None) -> torch.Tensor | float:
        s = self.height / NEUTRAL_HEIGHT
        if betas is None:
            return s
        return s * torch.exp(0.06 * self._fit_betas(betas)[..., 0])[..., None, None]

    def rest_vertices(self, betas: torch.Tensor | None = None) -> torch.Tensor:
        """Rest (T-pose) vertices ``(..., V, 3)`` for shape ``betas`` (``None``: neutral ``(V, 3)``)."""
        s = self._scale(betas)
        J = self.rest_joints(betas)
        U, P = self.template_vertices.to(J.dtype), self.template_joints.to(J.dtype)
        return s * U + self.weights.to(J.dtype) @ (J - s * P)

    def forward(
        self,
        body_pose: torch.Tensor,
        global_orient: torch.Tensor | None = None,
        betas: torch.Tensor | None = None,
        transl: torch.Tensor | None = None,
    ) -> BodyOutput:
        joints, rots, rest, local, betas, batch = self._pose_joints(body_pose, global_orient, betas, transl)

        def skin() -> torch.Tensor:  # blended transforms: x = sum_j w_j (R_j (v - J_j) + G_j)
            trans = joints - (rots @ rest.expand(*batch, NUM_JOINTS, 3)[..., None]).squeeze(-1)
            T = torch.cat([rots, trans[..., None]], dim=-1).reshape(*batch, NUM_JOINTS, 12)  # (..., 24, 3x4)
            Tv = (self.weights.to(local.dtype) @ T).reshape(*batch, -1, 3, 4)  # one GEMM: (..., V, 3, 4)
            Vr = self.rest_vertices(betas).to(local.dtype)
            return (Tv[..., :3] * Vr[..., None, :]).sum(-1) + Tv[..., 3]

        return _SkinnedOutput(joints, rots, skin)

    def joint_centres(self, vertices: torch.Tensor) -> torch.Tensor:
        """The mesh's joint centres ``(..., 24, 3)`` from vertices ``(..., V, 3)`` (see the module docstring)."""
        v = vertices[..., self.regressor_index, :]  # (..., 24, K, 3)
        return (v * self.regressor_weight.to(v.dtype)[..., None]).sum(-2)
