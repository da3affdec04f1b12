"""Stage 2: an initial pose estimator from MediaPipe landmarks, fitted on the SMPL 24-joint tree.

Per track (``T`` frames), in the camera frame (OpenCV: x right, y down, z forward):

1. **Landmarks to the camera frame.** MediaPipe's world landmarks ``lmw (T, 33, 3)`` are metric and
   hip-centred with axes aligned to the *crop* it looked at; the crop's viewing ray ``K^-1 (u, v, 1)`` through
   the hip centre rotates them into the camera frame (``R_ray`` takes the optical axis onto that ray).
2. **Body pose and root orientation** ``(R~, theta)``: every joint rotation (6D, batched over frames with
   torch) is solved so that the directions between corresponding points -- hips, shoulders, elbows, wrists,
   hands, knees, ankles, toes, head (:data:`DIRECTION_PAIRS`) -- of the body model's joints match those of
   the landmarks, with a small pose prior for what the landmarks do not fix (bone twist, the spine split),
   the head's facing from nose and ears, and a temporal smoothness term. The root is initialised
   analytically from the hip and shoulder lines.
3. **Root translation** ``T~``: with the body posed, the translation that best reprojects the joints onto
   the 2D keypoints through ``K`` is linear in ``T~`` (``f (X + t_x) = (u - c_x)(Z + t_z)`` per joint and
   axis), solved per frame by weighted least squares, then smoothed over time (second-difference penalty,
   stronger for depth) -- which also bridges frames where the person is not visible.
4. **Joint refinement** of ``(R~, theta, T~)`` under 2D reprojection + the direction terms + smoothness.

2D keypoints in SMPL order (:func:`landmarks_to_kp2d`): joints with a MediaPipe counterpart take its pixel
position and visibility as confidence; the others (pelvis, spine, neck, collars, head) take a position
interpolated from neighbouring landmarks for drawing, with confidence 0.

Output: the per-person fields of :class:`glamr.scenes.record.PersonTrack` -- the rest of the pipeline cannot
tell this estimator from any other (HybrIK, 4D-Humans, ... can write the same scene record instead).
"""
from __future__ import annotations

import logging
from dataclasses import asdict
from typing import Any, Mapping, Sequence

import numpy as np
import torch

from ..body import JOINT_INDEX as J
from ..body import BodyModel
from ..geometry import fill_nearest, matrix_to_aa, matrix_to_rot6d, project, rot6d_to_matrix
from ..scenes.record import PersonTrack, SceneRecord
from .config import PoseConfig
from .pose_solve import lowpass_rotations, ray_rotation, smooth_series, solve_translation
from .detect import MP_INDEX as M
from .track import Track, TrackSet

log = logging.getLogger(__name__)

__all__ = ["KP_FROM_LANDMARKS", "DIRECTION_PAIRS", "landmarks_to_kp2d", "ray_rotation", "solve_translation",
           "smooth_series", "lowpass_rotations", "fit_track", "fit_scene", "DEFAULT_POSE_CFG"]

#: the defaults of ``pose.*`` in conf/video.yaml
DEFAULT_POSE_CFG: dict[str, Any] = asdict(PoseConfig())

# --- SMPL joint <- MediaPipe landmark(s): (smpl joint, landmarks averaged, confident?) --------------------
KP_FROM_LANDMARKS: tuple[tuple[str, tuple[str, ...], bool], ...] = (
    ("pelvis", ("left_hip", "right_hip"), False),
    ("left_hip", ("left_hip",), True),
    ("right_hip", ("right_hip",), True),
    ("spine1", ("left_hip", "right_hip", "left_hip", "right_hip", "left_shoulder", "right_shoulder"), False),
    ("left_knee", ("left_knee",), True),
    ("right_knee", ("right_knee",), True),
    ("spine2", ("left_hip", "right_hip", "left_shoulder", "right_shoulder"), False),
    ("left_ankle", ("left_ankle",), True),
    ("right_ankle", ("right_ankle",), True),
    ("spine3", ("left_hip", "right_hip", "left_shoulder", "right_shoulder", "left_shoulder", "right_shoulder"),
     False),
    ("left_foot", ("left_foot_index",), True),
    ("right_foot", ("right_foot_index",), True),
    ("neck", ("left_shoulder", "right_shoulder"), False),
    ("left_collar", ("left_shoulder", "left_shoulder", "right_shoulder"), False),
    ("right_collar", ("right_shoulder", "right_shoulder", "left_shoulder"), False),
    ("head", ("left_ear", "right_ear"), False),
    ("left_shoulder", ("left_shoulder",), True),
    ("right_shoulder", ("right_shoulder",), True),
    ("left_elbow", ("left_elbow",), True),
    ("right_elbow", ("right_elbow",), True),
    ("left_wrist", ("left_wrist",), True),
    ("right_wrist", ("right_wrist",), True),
    ("left_hand", ("left_index", "left_pinky"), True),
    ("right_hand", ("right_index", "right_pinky"), True),
)

# --- direction pairs: (SMPL joints a, SMPL joints b, landmarks a, landmarks b); direction = mean(b) - mean(a)
DIRECTION_PAIRS: tuple[tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...], tuple[str, ...]], ...] = (
    (("right_hip",), ("left_hip",), ("right_hip",), ("left_hip",)),
    (("left_hip", "right_hip"), ("left_shoulder", "right_shoulder"), ("left_hip", "right_hip"),
     ("left_shoulder", "right_shoulder")),
    (("right_shoulder",), ("left_shoulder",), ("right_shoulder",), ("left_shoulder",)),
    (("left_shoulder", "right_shoulder"), ("head",), ("left_shoulder", "right_shoulder"), ("left_ear", "right_ear")),
    *[((f"{s}_shoulder",), (f"{s}_elbow",), (f"{s}_shoulder",), (f"{s}_elbow",)) for s in ("left", "right")],
    *[((f"{s}_elbow",), (f"{s}_wrist",), (f"{s}_elbow",), (f"{s}_wrist",)) for s in ("left", "right")],
    *[((f"{s}_wrist",), (f"{s}_hand",), (f"{s}_wrist",), (f"{s}_index", f"{s}_pinky")) for s in ("left", "right")],
    *[((f"{s}_hip",), (f"{s}_knee",), (f"{s}_hip",), (f"{s}_knee",)) for s in ("left", "right")],
    *[((f"{s}_knee",), (f"{s}_ankle",), (f"{s}_knee",), (f"{s}_ankle",)) for s in ("left", "right")],
    *[((f"{s}_ankle",), (f"{s}_foot",), (f"{s}_ankle",), (f"{s}_foot_index",)) for s in ("left", "right")],
)

#: joints whose rotation the direction pairs do not pin down: they get the stronger prior
_FREE_JOINTS = ("spine1", "spine2", "spine3", "neck", "left_collar", "right_collar", "left_foot", "right_foot",
                "left_hand", "right_hand", "head")


def _avg_matrix(groups: Sequence[Sequence[int]], n: int) -> torch.Tensor:
    """``(G, n)`` averaging matrix: row g averages the indices of ``groups[g]`` (repeats weigh more)."""
    A = torch.zeros(len(groups), n)
    for g, idx in enumerate(groups):
        for i in idx:
            A[g, i] += 1.0 / len(idx)
    return A


_KP_A = _avg_matrix([[M[n] for n in lms] for _, lms, _ in KP_FROM_LANDMARKS], 33).numpy()  # (24, 33)
_KP_CONF = np.array([c for _, _, c in KP_FROM_LANDMARKS], bool)
_KP_MINVIS = [[M[n] for n in lms] for _, lms, _ in KP_FROM_LANDMARKS]


def landmarks_to_kp2d(lm2d: np.ndarray, vis: np.ndarray | None = None) -> np.ndarray:
    """SMPL-order 2D keypoints ``(T, 24, 3)`` (pixels, confidence) from MediaPipe ``lm2d (T, 33, 3)``.

    Confidence = the lowest visibility of the landmarks a joint is made of, 0 for joints with no
    MediaPipe counterpart and on frames where ``vis`` is false.
    """
    lm2d = np.asarray(lm2d, np.float32)
    xy = np.einsum("jl,tlc->tjc", _KP_A, lm2d[..., :2])
    conf = np.stack([lm2d[:, idx, 2].min(-1) for idx in _KP_MINVIS], axis=-1) * _KP_CONF[None]
    if vis is not None:
        conf = conf * np.asarray(vis, bool)[:, None]
    return np.concatenate([xy, conf[..., None]], axis=-1).astype(np.float32)


def _root_from_landmarks(P: torch.Tensor) -> torch.Tensor:
    """Analytic root orientation ``(T, 3, 3)`` (body x left, y up, z forward) from camera-frame landmarks."""
    lhip, rhip = P[:, M["left_hip"]], P[:, M["right_hip"]]
    lsh, rsh = P[:, M["left_shoulder"]], P[:, M["right_shoulder"]]
    x = (lhip - rhip) + 0.5 * (lsh - rsh)
    x = x / x.norm(dim=-1, keepdim=True).clamp(min=1e-9)
    up = (lsh + rsh - lhip - rhip) / 2
    z = torch.cross(x, up, dim=-1)
    z = z / z.norm(dim=-1, keepdim=True).clamp(min=1e-9)
    y = torch.cross(z, x, dim=-1)
    return torch.stack([x, y, z], dim=-1)


class _Terms:
    """Index tables of the direction / keypoint terms, built once."""

    def __init__(self) -> None:
        self.sa = _avg_matrix([[J[n] for n in a] for a, _, _, _ in DIRECTION_PAIRS], 24)
        self.sb = _avg_matrix([[J[n] for n in b] for _, b, _, _ in DIRECTION_PAIRS], 24)
        self.la = _avg_matrix([[M[n] for n in a] for _, _, a, _ in DIRECTION_PAIRS], 33)
        self.lb = _avg_matrix([[M[n] for n in b] for _, _, _, b in DIRECTION_PAIRS], 33)
        self.lm_a = [[M[n] for n in a] for _, _, a, _ in DIRECTION_PAIRS]
        self.lm_b = [[M[n] for n in b] for _, _, _, b in DIRECTION_PAIRS]
        self.free = torch.zeros(24, dtype=torch.bool)
        for n in _FREE_JOINTS:
            self.free[J[n]] = True


_TERMS: _Terms | None = None


def _terms() -> _Terms:
    global _TERMS
    if _TERMS is None:
        _TERMS = _Terms()
    return _TERMS


class _threads:
    """Run small batched torch ops on one thread (many tiny kernels: threads only add contention)."""

    def __init__(self, n: int = 1) -> None:
        self.n = n

    def __enter__(self) -> None:
        self.prev = torch.get_num_threads()
        torch.set_num_threads(self.n)

    def __exit__(self, *exc: Any) -> None:
        torch.set_num_threads(self.prev)


def fit_track(track: Track, K: np.ndarray, body: BodyModel, fps: float = 30.0,
              cfg: Mapping[str, Any] | None = None, betas: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Fit one track; returns the :class:`PersonTrack` estimate fields (zeros where not visible).

    Keys: ``est_body_pose (T, 23, 3)``, ``est_root_orient (T, 3)`` (R~, camera frame), ``est_trans (T, 3)``
    (T~), ``est_betas (K,)``, ``kp2d (T, 24, 3)``, and ``vis (T,)`` (the track's visibility, less frames
    where no translation could be solved).
    """
    c = {**DEFAULT_POSE_CFG, **dict(cfg or {})}
    dt = torch.float32
    terms = _terms()
    vis = torch.as_tensor(np.asarray(track.vis, bool))
    T = vis.shape[0]
    Kt = torch.as_tensor(np.asarray(K), dtype=dt)
    lm2d_np, lmw_np = np.array(track.lm2d, np.float32), np.array(track.lmw, np.float32)
    bad = ~(np.isfinite(lm2d_np).all(-1) & np.isfinite(lmw_np).all(-1))  # (T, 33) a landmark with a NaN
    lm2d_np[bad], lmw_np[bad] = 0.0, 0.0
    lm2d = torch.as_tensor(lm2d_np)
    lmw = torch.as_tensor(lmw_np)
    kp2d_np = landmarks_to_kp2d(lm2d_np, track.vis)
    kp2d_np[..., 2] = np.where(kp2d_np[..., 2] >= float(c["min_conf"]), kp2d_np[..., 2], 0.0)
    kp2d = torch.as_tensor(kp2d_np)
    n_betas = int(getattr(body, "num_betas", 0) or 0)
    betas_t = torch.zeros(n_betas, dtype=dt) if betas is None else torch.as_tensor(betas, dtype=dt)
    rate = 30.0 / max(float(fps), 1e-3)  # smoothness weights are per 30-fps frame

    # 1. landmarks into the camera frame (rotation of the crop's viewing ray through the hip centre)
    hip_uv = lm2d[:, [M["left_hip"], M["right_hip"]], :2].mean(1)
    R_ray = ray_rotation(hip_uv, Kt)
    P = torch.einsum("tij,tlj->tli", R_ray, lmw)  # (T, 33, 3) camera axes, hip-centred
    lv = lm2d[..., 2].clamp(0, 1)
    # landmark pair weights: visibility of the endpoints (occluded landmarks are guesses, still informative)
    wa = torch.stack([lv[:, i].min(-1).values for i in terms.lm_a], -1)
    wb = torch.stack([lv[:, i].min(-1).values for i in terms.lm_b], -1)
    w_pair = (torch.minimum(wa, wb).clamp(min=0.1) * vis[:, None]).to(dt)  # (T, G)
    tgt = torch.einsum("gl,tlc->tgc", terms.lb, P) - torch.einsum("gl,tlc->tgc", terms.la, P)
    tgt = tgt / tgt.norm(dim=-1, keepdim=True).clamp(min=1e-6)
    nose = P[:, M["nose"]]
    ears = P[:, [M["left_ear"], M["right_ear"]]].mean(1)
    head_fwd = nose - ears
    head_fwd = head_fwd / head_fwd.norm(dim=-1, keepdim=True).clamp(min=1e-6)
    head_w = (torch.minimum(lv[:, M["nose"]], lv[:, [M["left_ear"], M["right_ear"]]].max(-1).values)
              * vis).to(dt)

    # 2. rotations
    R0 = _root_from_landmarks(P)
    R0 = torch.where(vis[:, None, None], R0, fill_nearest(R0, vis) if bool(vis.any())
                     else torch.eye(3, dtype=dt).expand_as(R0))
    x_root = matrix_to_rot6d(R0).clone().requires_grad_(True)
    x_body = matrix_to_rot6d(torch.eye(3, dtype=dt).expand(T, 23, 3, 3)).clone().requires_grad_(True)
    ident6 = matrix_to_rot6d(torch.eye(3, dtype=dt))
    prior_w = torch.where(terms.free[1:], float(c["free_prior_weight"]), float(c["prior_weight"]))
    nvis = vis.sum().clamp(min=1).to(dt)

    def pose_terms(x_root: torch.Tensor, x_body: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        out = body(rot6d_to_matrix(x_body), global_orient=rot6d_to_matrix(x_root),
                   betas=betas_t.expand(T, n_betas) if n_betas else None)
        joints = out.joints  # (T, 24, 3), pelvis at j0
        d = torch.einsum("gj,tjc->tgc", terms.sb, joints) - torch.einsum("gj,tjc->tgc", terms.sa, joints)
        d = d / d.norm(dim=-1, keepdim=True).clamp(min=1e-6)
        l_dir = ((1.0 - (d * tgt).sum(-1)) * w_pair).sum() / nvis
        hf = out.global_rots[:, J["head"], :, 2]
        l_head = ((1.0 - (hf * head_fwd).sum(-1)) * head_w).sum() / nvis
        l_prior = (((x_body - ident6) ** 2).sum(-1) * prior_w).sum() / T
        l_smooth = torch.zeros((), dtype=dt)
        if T > 1:
            l_smooth = (((x_body[1:] - x_body[:-1]) ** 2).sum() + ((x_root[1:] - x_root[:-1]) ** 2).sum()) / T
        loss = l_dir + float(c["head_weight"]) * l_head + l_prior + float(c["smooth_weight"]) * rate ** 2 * l_smooth
        return loss, joints, out.global_rots

    def fit(params: list[torch.Tensor], iters: int, lr: float) -> None:
        opt = torch.optim.Adam(params, lr=lr)
        for _ in range(iters):
            opt.zero_grad()
            loss, _, _ = pose_terms(x_root, x_body)
            loss.backward()
            opt.step()

    fit([x_root, x_body], int(c["iters"]), float(c["lr"]))
    root_params = [x_root]
    if float(c["root_lowpass_s"]) > 0 and T > 2:
        # the root orientation low-passed over time (frames far off it -- MediaPipe's front/back flips -- are
        # dropped from the visible frames); the body pose re-fitted under it keeps the landmark directions
        with torch.no_grad():
            R_s, inlier = lowpass_rotations(rot6d_to_matrix(x_root), vis, float(c["root_lowpass_s"]) * fps,
                                            float(c["flip_outlier_deg"]))
        vis = vis & inlier
        x_root = matrix_to_rot6d(R_s).detach()
        root_params = []
        fit([x_body], max(1, int(c["iters"]) // 2), float(c["lr"]) * 0.5)

    # 3. root translation from the 2D keypoints
    with torch.no_grad():
        _, joints, _ = pose_terms(x_root, x_body)
        t_raw, ok = solve_translation(joints, kp2d, Kt)
    ok = ok & vis
    lam = np.asarray(c["trans_smooth"], np.float64) * rate ** 2
    trans = torch.as_tensor(smooth_series(t_raw.numpy(), ok.numpy().astype(np.float64), lam), dtype=dt)

    # 4. joint refinement under reprojection
    if int(c["refine_iters"]) > 0 and bool(ok.any()):
        trans = trans.clone().requires_grad_(True)
        f = Kt[0, 0]
        w2d = kp2d[..., 2] * ok[:, None]
        opt = torch.optim.Adam([{"params": root_params + [x_body], "lr": float(c["lr"]) * 0.2},
                                {"params": [trans], "lr": 0.01}])
        lam_t = torch.as_tensor(lam, dtype=dt)
        for _ in range(int(c["refine_iters"])):
            opt.zero_grad()
            loss, joints, _ = pose_terms(x_root, x_body)
            x = joints + trans[:, None]
            uv = project(x, Kt, min_depth=0.1)
            # pixels over the focal length: an angle, so the weight does not depend on the resolution
            r2 = (((uv - kp2d[..., :2]) / f * 100.0) ** 2).sum(-1)
            l2d = (w2d * r2 / (r2 + 1.0)).sum() / nvis  # Geman-McClure at ~1/100 rad
            l_tr = torch.zeros((), dtype=dt)
            if T > 2:
                l_tr = (((trans[2:] - 2 * trans[1:-1] + trans[:-2]) ** 2) * lam_t).sum() / nvis
            total = loss + float(c["reproj_weight"]) * l2d + l_tr
            total.backward()
            opt.step()
        trans = trans.detach()

    with torch.no_grad():
        R_root = rot6d_to_matrix(x_root)
        R_body = rot6d_to_matrix(x_body)
        okf = ok.numpy()
        z = ~okf
        body_pose = matrix_to_aa(R_body).numpy()
        root = matrix_to_aa(R_root).numpy()
        tr = trans.numpy().copy()
        body_pose[z], root[z], tr[z] = 0.0, 0.0, 0.0
        kp = kp2d_np.copy()
        kp[z, :, 2] = 0.0
    return dict(est_body_pose=body_pose.astype(np.float32), est_root_orient=root.astype(np.float32),
                est_trans=tr.astype(np.float32), est_betas=betas_t.numpy().astype(np.float32),
                kp2d=kp.astype(np.float32), vis=okf)


def fit_scene(tracks: TrackSet, body: BodyModel, K: np.ndarray, name: str, cfg: Mapping[str, Any] | None = None,
              progress: bool = True) -> SceneRecord:
    """Stage 2 over every track: a validated :class:`SceneRecord` (no ground truth), one person per track."""
    from tqdm.auto import tqdm

    persons = []
    for tr in tqdm(tracks.tracks, desc="2/4 fit initial poses", disable=not progress, dynamic_ncols=True,
                   unit="person"):
        with _threads(1):
            est = fit_track(tr, K, body, fps=tracks.fps, cfg=cfg)
        vis = est.pop("vis")
        persons.append(PersonTrack(frames=np.asarray(tr.frames, np.int64), bbox=np.asarray(tr.bbox, np.float32),
                                   vis=vis, gender="neutral", id=f"track{tr.id}", **est))
    scene = SceneRecord(name=name, fps=float(tracks.fps), image_size=np.asarray(tracks.image_size, np.int64),
                        K=np.asarray(K, np.float32), num_frames=int(tracks.num_frames), persons=persons,
                        source="video", meta={"video": tracks.video, "estimator": "mediapipe-pose-fit"})
    return scene.validate()
