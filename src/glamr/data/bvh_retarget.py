"""Retargeting a BVH clip onto the SMPL tree, twist-free, and the checks that measure it.

Every mapped SMPL joint ``j`` gets a world rotation ``G_j(t)``:

- two or more mapped child bones (pelvis, chest): the rotation that best carries SMPL's rest bones onto
  the clip's bones (Wahba / Procrustes); positions fix it completely.
- otherwise ``G_j(t) = S(t) R_s(t) C_j``: ``R_s`` is the world rotation of the BVH joint that drives ``j``
  (it carries the capture's twist), ``C_j`` a constant *rest correspondence* between SMPL's joint frame and
  the BVH joint's, and ``S(t)`` the smallest rotation that puts the SMPL bone exactly on the BVH bone.

``C_j`` absorbs every rest-frame difference, so none of it becomes twist. T-pose files (the BVH rest bones
within 30 degrees of SMPL's) take it from the rest pose. Files whose rest is not a T-pose (bones along the
parent's x axis, MotionBuilder / Maya rigs) take it from the clip: the bone direction in the BVH joint's
frame, and the twist from a second direction fixed in that frame: the knee hinge (hips, knees), the elbow
hinge (shoulders, elbows), the ankle hinge (ankles; each hinge from the cross product of its two bones on
frames bent by more than 10 degrees), or, for the spine, neck, collars, wrists and leaves, the SMPL parent's
frame (the clip's mean twist about the bone relative to the parent is taken as zero).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np
import roma
import torch

from ..body import SMPL_JOINT_NAMES, SMPL_PARENTS
from ..utils.errors import UserError
from .bvh_parse import BVHMotion, bvh_fk
from .bvh_presets import resolve_joint_map

__all__ = ["retarget", "bone_pairs", "Y_UP_TO_Z_UP", "HINGES", "twist_about", "world_rotations", "check_retarget"]

#: y-up -> z-up world rotation (rot_x(+90 deg)): y -> z, z -> -y.
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
_J = {n: i for i, n in enumerate(SMPL_JOINT_NAMES)}
#: SMPL joint -> (a, b, c, axis): the hinge of bones a->b, b->c (their cross product) is ``axis`` in the
#: joint's SMPL rest frame (knees flex about +x, elbows forward about -y / +y); ``None``: from the rest pose
HINGES: dict[int, tuple[int, int, int, Any]] = {}
for _s, _sign in (("left", -1.0), ("right", 1.0)):
    _hip, _knee, _ankle, _foot = (_J[f"{_s}_{k}"] for k in ("hip", "knee", "ankle", "foot"))
    _sh, _el, _wr = (_J[f"{_s}_{k}"] for k in ("shoulder", "elbow", "wrist"))
    HINGES[_hip] = HINGES[_knee] = (_hip, _knee, _ankle, (1.0, 0.0, 0.0))
    HINGES[_ankle] = (_knee, _ankle, _foot, None)
    HINGES[_sh] = HINGES[_el] = (_sh, _el, _wr, (0.0, _sign, 0.0))
_MIN_BEND = math.sin(math.radians(10.0))
_TPOSE_DEG = 30.0


def _unit(v: torch.Tensor) -> torch.Tensor:
    return v / v.norm(dim=-1, keepdim=True).clamp(min=1e-12)


def _min_rotation(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Smallest rotation ``(..., 3, 3)`` taking unit ``a`` onto unit ``b`` (``(..., 3)``)."""
    a, b = torch.broadcast_tensors(a, b)
    axis = torch.cross(a, b, dim=-1)
    s = axis.norm(dim=-1, keepdim=True)
    c = (a * b).sum(-1, keepdim=True)
    angle = torch.atan2(s, c)
    perp = torch.cross(a, torch.tensor([1.0, 0.0, 0.0], dtype=a.dtype).expand_as(a), dim=-1)
    perp = torch.where(perp.norm(dim=-1, keepdim=True) < 1e-6,
                       torch.cross(a, torch.tensor([0.0, 1.0, 0.0], dtype=a.dtype).expand_as(a), dim=-1), perp)
    axis = torch.where(s < 1e-9, _unit(perp) * (c < 0), axis / s.clamp(min=1e-12))
    return roma.rotvec_to_rotmat(axis * angle)


def twist_about(R: torch.Tensor, axis: torch.Tensor) -> torch.Tensor:
    """Signed twist angle (radians) of rotations ``R`` ``(..., 3, 3)`` about unit ``axis`` ``(..., 3)``."""
    q = roma.rotmat_to_unitquat(R)  # xyzw
    proj = (q[..., :3] * axis).sum(-1)
    return torch.remainder(2.0 * torch.atan2(proj, q[..., 3]) + math.pi, 2.0 * math.pi) - math.pi


def bone_pairs(mapped: Any) -> list[tuple[int, int]]:
    """(SMPL joint, nearest mapped ancestor's child) for every mapped joint: the bones the retargeting controls."""
    mapped = set(int(m) for m in mapped)
    pairs = []
    for c in range(1, len(SMPL_PARENTS)):
        if c not in mapped:
            continue
        p = SMPL_PARENTS[c]
        while p >= 0 and p not in mapped:
            p = SMPL_PARENTS[p]
        if p >= 0:
            pairs.append((p, c))
    return pairs


def _hinge(P: dict[int, torch.Tensor], j: int) -> tuple[torch.Tensor, torch.Tensor] | None:
    """World hinge axis ``(T, 3)`` of joint ``j`` from the clip's bones and its weight ``(T,)``, or None."""
    if j not in HINGES or not all(k in P for k in HINGES[j][:3]):
        return None
    a, b, c, _ = HINGES[j]
    n = torch.cross(_unit(P[b] - P[a]), _unit(P[c] - P[b]), dim=-1)
    return _unit(n), (n.norm(dim=-1) - _MIN_BEND).clamp(min=0.0)


def _hinge_axis(j: int, rest: torch.Tensor) -> torch.Tensor:
    a, b, c, axis = HINGES[j]
    if axis is not None:
        return torch.tensor(axis, dtype=torch.float64)
    return _unit(torch.cross(rest[b] - rest[a], rest[c] - rest[b], dim=-1))


def _twist_fit(C0: torch.Tensor, e: torch.Tensor, a: torch.Tensor, h: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """``Tw(phi, e) @ C0`` with ``phi`` the weighted circular mean putting ``C0 a`` on the local refs ``h`` (T, 3)."""
    x = C0 @ a
    x = _unit(x - (x @ e) * e)
    y = h - (h @ e)[:, None] * e
    sin = (torch.cross(x.expand_as(y), y, dim=-1) @ e) * w
    cos = (y @ x) * w
    phi = torch.atan2(sin.sum(), cos.sum())
    return roma.rotvec_to_rotmat(e * phi) @ C0


def _place(P: dict[int, torch.Tensor], rest: torch.Tensor, j: int, kids: list[int], a: torch.Tensor,
           b: torch.Tensor, lateral: torch.Tensor) -> torch.Tensor:
    """Position ``(T, 3)`` near the segment ``a -> b`` (``a + alpha (b - a) + beta |b - a| forward``) where a
    Procrustes joint's child bones best match SMPL's rest geometry (smallest mean angle after the best
    rotation, on up to 64 frames)."""
    frames = torch.linspace(0, a.shape[0] - 1, min(64, a.shape[0])).long()
    r = torch.stack([_unit(rest[c] - rest[j]) for c in kids])  # (K, 3)
    seg = b - a
    fwd = _unit(torch.cross(lateral, seg, dim=-1)) * seg.norm(dim=-1, keepdim=True)
    al, be = torch.meshgrid(torch.linspace(0.0, 0.9, 19, dtype=torch.float64),
                            torch.linspace(-0.6, 0.6, 25, dtype=torch.float64), indexing="ij")
    al, be = al.reshape(-1, 1, 1), be.reshape(-1, 1, 1)
    x = a[frames] + al * seg[frames] + be * fwd[frames]  # (N, F, 3)
    d = torch.stack([_unit(P[c][frames] - x) for c in kids], 2)  # (N, F, K, 3)
    R = roma.special_procrustes((d[..., :, None] * r[:, None, :]).sum(2))  # (N, F, 3, 3)
    cos = ((R[:, :, None] @ r[None, None, :, :, None])[..., 0] * d).sum(-1).clamp(-1, 1)
    k = int(torch.arccos(cos).mean((1, 2)).argmin())
    return a + al[k, 0] * seg + be[k, 0] * fwd


def _place_branch_joints(P: dict[int, torch.Tensor], rest: torch.Tensor, children: dict[int, list[int]]) -> None:
    """Put SMPL's pelvis (between the hip line and the first spine joint) and the joint that carries the
    collars (between its parent and the neck) where their child bones best match SMPL's rest directions:
    skeletons place these branch points differently (a Poser hip sits below the thighs, a Maya chest low)."""
    hips = [_J["left_hip"], _J["right_hip"]]
    spine = [c for c in children.get(0, []) if c not in hips]
    if all(h in P for h in hips) and len(spine) == 1 and len(children[0]) == 3:
        P[0] = _place(P, rest, 0, children[0], 0.5 * (P[hips[0]] + P[hips[1]]), P[spine[0]],
                      _unit(P[hips[0]] - P[hips[1]]))
    neck = _J["neck"]
    chest = next((p for p, kids in children.items() if _J["left_collar"] in kids or _J["left_shoulder"] in kids), None)
    if chest is not None and chest != 0 and neck in children[chest] and len(children[chest]) >= 3:
        parent = next((p for p, kids in children.items() if chest in kids), None)
        if parent is not None and parent != 0:
            side = [_J[f"{s}_collar"] if _J[f"{s}_collar"] in P else _J[f"{s}_shoulder"] for s in ("left", "right")]
            if all(k in P for k in side):
                P[chest] = _place(P, rest, chest, children[chest], P[parent], P[neck], _unit(P[side[0]] - P[side[1]]))


def world_rotations(root_orient: Any, body_pose: Any) -> torch.Tensor:
    """SMPL world joint rotations ``(T, 24, 3, 3)`` from axis-angle root / body pose (float64)."""
    aa = torch.cat([torch.as_tensor(np.asarray(root_orient), dtype=torch.float64)[:, None],
                    torch.as_tensor(np.asarray(body_pose), dtype=torch.float64)], 1)
    local = roma.rotvec_to_rotmat(aa)
    G: list[torch.Tensor] = []
    for j, p in enumerate(SMPL_PARENTS):
        G.append(local[:, j] if p < 0 else G[p] @ local[:, j])
    return torch.stack(G, 1)


def retarget(bvh: BVHMotion, rest_joints: Any, joint_map: Any = "auto", unit_scale: float = 0.01,
             up_axis: str = "y", rest_frames: str = "auto") -> dict[str, Any]:
    """Retarget a BVH clip onto the SMPL tree whose rest pose is ``rest_joints`` ``(24, 3)`` (model frame).

    ``rest_frames``: where the rest correspondence of non-hinge joints comes from: ``rest`` (the BVH rest
    pose), ``clip`` (the clip: invariant to how the exporter oriented the joint frames) or ``auto`` (``rest``
    for T-pose files, else ``clip``).

    Returns arrays at the file's frame rate, world z-up, metres: ``root_orient (T, 3)``, ``body_pose (T, 23, 3)``,
    ``trans (T, 3)`` (pelvis at the mapped BVH pelvis), ``mapped`` (SMPL indices with a BVH joint, K),
    ``mapped_positions (T, K, 3)``, ``bvh_positions (T, J, 3)``, ``source_rot (T, K, 3, 3)`` (the driving BVH
    joint's world rotation), ``correspondence (K, 3, 3)`` (``C_j``; identity for Procrustes joints),
    ``procrustes (K,)`` bool, and ``tpose`` (whether the rest pose was used).
    """
    rest = torch.as_tensor(np.asarray(rest_joints), dtype=torch.float64)
    jmap = resolve_joint_map(joint_map, bvh)
    pos, grot = bvh_fk(bvh)
    rest_pos, _ = bvh_fk(bvh, rest=True)
    if up_axis == "z":  # to the SMPL-canonical y-up frame
        to_y = torch.as_tensor(Y_UP_TO_Z_UP.T, dtype=torch.float64)
        pos, grot, rest_pos = pos @ to_y.T, to_y @ grot @ to_y.T, rest_pos @ to_y.T
    elif up_axis != "y":
        raise UserError(f"data.up_axis={up_axis!r}: choose y or z")
    pos, rest_pos = pos * unit_scale, rest_pos * unit_scale
    P = {j: sum(w * pos[:, b] for b, w in e.items()) for j, e in jmap.items()}
    P0 = {j: sum(w * rest_pos[0, b] for b, w in e.items()) for j, e in jmap.items()}
    src = {j: max(e, key=e.get) for j, e in jmap.items()}  # the BVH joint whose rotation drives j
    T, mapped = pos.shape[0], sorted(jmap)
    pairs = bone_pairs(mapped)
    children: dict[int, list[int]] = {j: [] for j in mapped}
    for p, c in pairs:
        children[p].append(c)
    rest_dev = [float(torch.rad2deg(torch.arccos((_unit(rest[c] - rest[p]) * _unit(P0[c] - P0[p])).sum().clamp(-1, 1))))
                for p, c in pairs if (P0[c] - P0[p]).norm() > 1e-9]
    tpose = bool(rest_dev) and float(np.median(rest_dev)) < _TPOSE_DEG
    if rest_frames not in ("auto", "rest", "clip"):
        raise ValueError(f"rest_frames={rest_frames!r}: choose auto, rest or clip")
    tpose = tpose if rest_frames == "auto" else rest_frames == "rest"
    _place_branch_joints(P, rest, children)
    eye = torch.eye(3, dtype=torch.float64)
    G: dict[int, torch.Tensor] = {}
    Cs: dict[int, torch.Tensor] = {}
    for j in range(len(SMPL_PARENTS)):
        parent = SMPL_PARENTS[j]
        if j not in jmap:
            G[j] = G[parent] if parent >= 0 else eye.expand(T, 3, 3)
            continue
        kids = children[j]
        if len(kids) >= 2:
            r = torch.stack([_unit(rest[c] - rest[j]) for c in kids])  # (K, 3)
            d = torch.stack([_unit(P[c] - P[j]) for c in kids], 1)  # (T, K, 3)
            G[j] = roma.special_procrustes((d[..., :, None] * r[None, :, None, :]).sum(1))
            Cs[j] = eye
            continue
        Rs = grot[:, src[j]]
        Gp = G[parent] if parent >= 0 else eye.expand(T, 3, 3)
        hinge = _hinge(P, j) if kids else None
        if kids and hinge is not None and float(hinge[1].sum()) > 1.0:  # twist from the anatomical hinge
            r = _unit(rest[kids[0]] - rest[j])
            e = _unit((Rs.transpose(-1, -2) @ _unit(P[kids[0]] - P[j])[..., None])[..., 0].mean(0))
            n, w = hinge
            C = _twist_fit(_min_rotation(r, e), e, _hinge_axis(j, rest), (Rs.transpose(-1, -2) @ n[..., None])[..., 0], w)
        elif tpose:
            C = _min_rotation(_unit(rest[kids[0]] - rest[j]), _unit(P0[kids[0]] - P0[j])) if kids else eye
        elif kids:
            r = _unit(rest[kids[0]] - rest[j])
            e = _unit((Rs.transpose(-1, -2) @ _unit(P[kids[0]] - P[j])[..., None])[..., 0].mean(0))
            # zero mean twist relative to the SMPL parent
            a = _unit(torch.cross(r, torch.tensor([0.0, 0.0, 1.0] if abs(r[2]) < 0.9 else [1.0, 0.0, 0.0],
                                                  dtype=r.dtype), dim=-1))
            C = _twist_fit(_min_rotation(r, e), e, a, Rs.transpose(-1, -2) @ Gp @ a, torch.ones(T, dtype=r.dtype))
        else:  # a leaf: its mean rotation relative to the SMPL parent is the identity
            C = roma.special_procrustes((Rs.transpose(-1, -2) @ Gp).sum(0))
        base = Rs @ C
        if kids:
            c = kids[0]
            now = (base @ _unit(rest[c] - rest[j])[:, None])[..., 0]
            base = _min_rotation(_unit(now), _unit(P[c] - P[j])) @ base
        G[j], Cs[j] = base, C
    Gs = torch.stack([G[j] for j in range(len(SMPL_PARENTS))], 1)  # (T, 24, 3, 3)
    par = torch.tensor([max(p, 0) for p in SMPL_PARENTS])
    local = Gs[:, par].transpose(-1, -2) @ Gs
    Q = torch.as_tensor(Y_UP_TO_Z_UP, dtype=torch.float64)
    local[:, 0] = Q @ Gs[:, 0]
    aa = roma.rotmat_to_rotvec(local)
    return {"root_orient": aa[:, 0].numpy(), "body_pose": aa[:, 1:].numpy(),
            "trans": (P[0] @ Q.T - rest[0]).numpy(), "bvh_positions": (pos @ Q.T).numpy(),
            "mapped_positions": torch.stack([P[j] for j in mapped], 1).matmul(Q.T).numpy(),
            "mapped": np.asarray(mapped), "source_rot": torch.stack([Q @ grot[:, src[j]] for j in mapped], 1).numpy(),
            "correspondence": torch.stack([Cs[j] for j in mapped]).numpy(),
            "procrustes": np.asarray([len(children[j]) >= 2 for j in mapped]), "tpose": tpose}


def check_retarget(out: dict[str, Any], body_joints: np.ndarray, rest_joints: Any) -> dict[str, float]:
    """Accuracy of a retargeting against its source (degrees): bone directions, hinge and frame twist.

    ``body_joints (T, 24, 3)``: the body model's joints under ``out``'s pose. ``bone_deg``: mean angle between
    every controlled SMPL bone and its BVH bone. ``hinge_twist_deg``: mean angle, about the bone, between the
    SMPL frame's hinge axis and the clip's hinge (cross product of the two bones; hips, knees, shoulders,
    ankles; frames bent > 20 degrees): the source's geometry, blind to rig conventions. ``frame_twist_deg``:
    mean twist about the bone between ``G_j`` and the driving BVH joint's rotation times ``C_j``
    (non-Procrustes joints): whether the capture's twist comes through per frame.
    """
    rest = torch.as_tensor(np.asarray(rest_joints), dtype=torch.float64)
    mapped = [int(m) for m in out["mapped"]]
    mp = {j: torch.as_tensor(out["mapped_positions"][:, k], dtype=torch.float64) for k, j in enumerate(mapped)}
    bj = torch.as_tensor(body_joints, dtype=torch.float64)
    errs = []
    for p, c in bone_pairs(mapped):
        cos = (_unit(bj[:, c] - bj[:, p]) * _unit(mp[c] - mp[p])).sum(-1).clamp(-1, 1)
        errs.append(torch.rad2deg(torch.arccos(cos)))
    G = world_rotations(out["root_orient"], out["body_pose"])  # model frame -> z-up world
    kids = {p: c for p, c in bone_pairs(mapped)}
    hinge_err, frame_err = [], []
    for k, j in enumerate(mapped):
        if j not in kids:
            continue
        bone = _unit(rest[kids[j]] - rest[j])
        h = _hinge(mp, j)
        if h is not None and j not in (_J["left_elbow"], _J["right_elbow"]):
            n, _ = h
            bend = torch.cross(_unit(mp[HINGES[j][1]] - mp[HINGES[j][0]]), _unit(mp[HINGES[j][2]] - mp[HINGES[j][1]]),
                               dim=-1).norm(dim=-1)
            ok = bend > math.sin(math.radians(20.0))
            if ok.any():
                a = G[ok, j] @ _hinge_axis(j, rest)
                b = G[ok, j] @ bone
                a, nn = _unit(a - (a * b).sum(-1, keepdim=True) * b), n[ok]
                nn = _unit(nn - (nn * b).sum(-1, keepdim=True) * b)
                hinge_err.append(torch.rad2deg(torch.arccos((a * nn).sum(-1).clamp(-1, 1))))
        if not out["procrustes"][k]:
            ref = torch.as_tensor(out["source_rot"][:, k]) @ torch.as_tensor(out["correspondence"][k])
            rel = ref.transpose(-1, -2) @ G[:, j]  # in the SMPL joint's rest frame
            frame_err.append(torch.rad2deg(twist_about(rel, bone).abs()))
    mean = lambda xs: float(torch.cat(xs).mean()) if xs else float("nan")  # noqa: E731
    return {"bone_deg": mean(errs), "bone_max_deg": float(torch.stack(errs).max()) if errs else float("nan"),
            "hinge_twist_deg": mean(hinge_err), "frame_twist_deg": mean(frame_err),
            "frame_twist_max_deg": float(torch.cat(frame_err).max()) if frame_err else float("nan")}
