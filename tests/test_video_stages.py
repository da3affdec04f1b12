"""Video stages without MediaPipe: pose fit on synthetic landmarks, translation solve, smoothing, BVH, frames."""
import numpy as np
import pytest
import torch

from glamr.body import JOINT_INDEX, SkeletonBodyModel
from glamr.geometry import aa_to_matrix, intrinsics_from_image_size
from glamr.video.detect import MP_INDEX, box_iou, nms
from glamr.video.pose_fit import fit_track, landmarks_to_kp2d, ray_rotation, smooth_series, solve_translation
from glamr.video.track import Track

# MediaPipe landmark <- SMPL joint, to synthesise landmarks from a posed skeleton
_LM_FROM_SMPL = {
    "left_shoulder": "left_shoulder", "right_shoulder": "right_shoulder", "left_elbow": "left_elbow",
    "right_elbow": "right_elbow", "left_wrist": "left_wrist", "right_wrist": "right_wrist",
    "left_index": "left_hand", "right_index": "right_hand", "left_pinky": "left_hand", "right_pinky": "right_hand",
    "left_hip": "left_hip", "right_hip": "right_hip", "left_knee": "left_knee", "right_knee": "right_knee",
    "left_ankle": "left_ankle", "right_ankle": "right_ankle", "left_foot_index": "left_foot",
    "right_foot_index": "right_foot", "left_heel": "left_ankle", "right_heel": "right_ankle",
    "left_thumb": "left_hand", "right_thumb": "right_hand",
}


def _walk(T=40, seed=0):
    """A smooth camera-frame motion: axis-angle body pose (T, 23, 3), root R~ (T, 3), T~ (T, 3)."""
    g = torch.Generator().manual_seed(seed)
    t = torch.arange(T, dtype=torch.float32) / 30.0
    pose = torch.zeros(T, 23, 3)
    swing = 0.5 * torch.sin(2 * np.pi * t)
    for name, sign in (("left_hip", 1), ("right_hip", -1)):
        pose[:, JOINT_INDEX[name] - 1, 0] = sign * swing
    for name in ("left_knee", "right_knee"):
        pose[:, JOINT_INDEX[name] - 1, 0] = 0.3 + 0.3 * torch.sin(2 * np.pi * t) ** 2
    pose[:, JOINT_INDEX["left_shoulder"] - 1, 2] = -1.2
    pose[:, JOINT_INDEX["right_shoulder"] - 1, 2] = 1.2
    pose[:, JOINT_INDEX["left_elbow"] - 1, 1] = 0.4
    pose += 0.02 * torch.randn(T, 23, 3, generator=g)
    # upright in the camera (body y -> -y camera), walking away (body z -> +z camera), slowly turning
    R_up = torch.tensor([[-1.0, 0, 0], [0, -1, 0], [0, 0, 1]])
    yaw = 0.3 * t
    Ry = torch.stack([torch.stack([torch.cos(yaw), torch.zeros_like(yaw), torch.sin(yaw)], -1),
                      torch.tensor([0.0, 1, 0]).expand(T, 3),
                      torch.stack([-torch.sin(yaw), torch.zeros_like(yaw), torch.cos(yaw)], -1)], -2)
    R = R_up @ Ry
    from glamr.geometry import matrix_to_aa

    trans = torch.stack([0.3 + 0.2 * t, 0.2 + 0 * t, 6.0 + 0.5 * t], -1)
    return pose, matrix_to_aa(R), trans


def _landmarks(body, pose, root, trans, K):
    """Synthetic MediaPipe output of a posed skeleton: lm2d (T, 33, 3) pixels + visibility, lmw (T, 33, 3)."""
    with torch.no_grad():
        out = body(pose, global_orient=root, transl=trans)
    J = out.joints  # camera frame
    T = J.shape[0]
    P = torch.zeros(T, 33, 3)
    for lm, j in _LM_FROM_SMPL.items():
        P[:, MP_INDEX[lm]] = J[:, JOINT_INDEX[j]]
    head_R = out.global_rots[:, JOINT_INDEX["head"]]
    head = J[:, JOINT_INDEX["head"]]
    P[:, MP_INDEX["left_ear"]] = head + head_R @ torch.tensor([0.07, 0.0, 0.0])
    P[:, MP_INDEX["right_ear"]] = head + head_R @ torch.tensor([-0.07, 0.0, 0.0])
    P[:, MP_INDEX["nose"]] = head + head_R @ torch.tensor([0.0, 0.0, 0.10])
    for k in range(11):
        if P[:, k].abs().sum() == 0:
            P[:, k] = P[:, MP_INDEX["nose"]]
    uv = P[..., :2] / P[..., 2:3] * K[0, 0] + K[:2, 2]
    lm2d = torch.cat([uv, torch.ones(T, 33, 1)], -1)
    hip_c = P[:, [MP_INDEX["left_hip"], MP_INDEX["right_hip"]]].mean(1, keepdim=True)
    # MediaPipe's world landmarks are in the frame of the crop's viewing ray: undo the ray rotation
    R_ray = ray_rotation(lm2d[:, [MP_INDEX["left_hip"], MP_INDEX["right_hip"]], :2].mean(1), K)
    lmw = torch.einsum("tji,tlj->tli", R_ray, P - hip_c)
    return lm2d.numpy(), lmw.numpy(), J


def test_pose_fit_recovers_a_synthetic_motion():
    body = SkeletonBodyModel()
    K = intrinsics_from_image_size(960, 540, 60.0)
    pose, root, trans = _walk()
    lm2d, lmw, J_true = _landmarks(body, pose, root, trans, K)
    T = lm2d.shape[0]
    vis = np.ones(T, bool)
    vis[15:18] = False  # a short gap the smoother bridges
    lm2d[~vis] = 0
    lmw[~vis] = 0
    tr = Track(id=0, frames=np.arange(T), bbox=np.zeros((T, 4), np.float32), vis=vis, lm2d=lm2d, lmw=lmw)
    est = fit_track(tr, K.numpy(), body, fps=30.0)
    assert est["vis"].tolist() == vis.tolist()
    assert est["est_body_pose"].shape == (T, 23, 3) and est["kp2d"].shape == (T, 24, 3)
    assert (est["est_body_pose"][~vis] == 0).all() and (est["kp2d"][~vis, :, 2] == 0).all()
    with torch.no_grad():
        J = body(torch.as_tensor(est["est_body_pose"]), global_orient=torch.as_tensor(est["est_root_orient"]),
                 transl=torch.as_tensor(est["est_trans"])).joints
    err = (J - J_true).norm(dim=-1)[torch.as_tensor(vis)]
    assert err.mean() < 0.05, err.mean()  # same body model: joints within a few cm
    R_est = aa_to_matrix(torch.as_tensor(est["est_root_orient"][vis]))
    R_true = aa_to_matrix(root[vis])
    cos = ((R_est * R_true).sum((-1, -2)) - 1) / 2
    assert torch.rad2deg(torch.arccos(cos.clamp(-1, 1))).max() < 10
    uv = J[..., :2] / J[..., 2:3] * K[0, 0] + K[:2, 2]
    kp = torch.as_tensor(est["kp2d"])
    m = kp[..., 2] > 0
    assert (uv - kp[..., :2]).norm(dim=-1)[m].mean() < 2.0


def test_kp2d_mapping_confidences():
    lm = np.random.default_rng(0).uniform(0, 100, (3, 33, 3)).astype(np.float32)
    lm[..., 2] = 0.9
    lm[1, MP_INDEX["left_knee"], 2] = 0.2
    kp = landmarks_to_kp2d(lm, vis=np.array([True, True, False]))
    assert kp.shape == (3, 24, 3)
    assert kp[0, JOINT_INDEX["left_knee"], 2] == pytest.approx(0.9)
    assert kp[1, JOINT_INDEX["left_knee"], 2] == pytest.approx(0.2)
    assert (kp[2, :, 2] == 0).all()
    for name in ("pelvis", "spine1", "neck", "head", "left_collar"):
        assert kp[0, JOINT_INDEX[name], 2] == 0  # no MediaPipe counterpart
    np.testing.assert_allclose(kp[0, JOINT_INDEX["left_hand"], :2],
                               lm[0, [MP_INDEX["left_index"], MP_INDEX["left_pinky"]], :2].mean(0), rtol=1e-5)


def test_solve_translation_is_exact_without_noise():
    K = intrinsics_from_image_size(640, 480, 55.0).double()
    g = torch.Generator().manual_seed(1)
    joints = torch.randn(5, 24, 3, generator=g, dtype=torch.float64) * 0.4
    t = torch.tensor([[0.5, -0.2, 4.0]], dtype=torch.float64) + torch.randn(5, 3, generator=g, dtype=torch.float64)
    x = joints + t[:, None]
    uv = x[..., :2] / x[..., 2:3] * K[0, 0] + K[:2, 2]
    kp = torch.cat([uv, torch.ones(5, 24, 1, dtype=torch.float64)], -1)
    kp[0, 3:, 2] = 0  # only three keypoints: still determined
    t_hat, ok = solve_translation(joints, kp, K)
    assert ok.all()
    torch.testing.assert_close(t_hat, t, atol=1e-5, rtol=0)


def test_ray_rotation_maps_axis_onto_ray():
    K = intrinsics_from_image_size(960, 540, 60.0)
    uv = torch.tensor([[480.0, 270.0], [0.0, 0.0], [900.0, 500.0]])
    R = ray_rotation(uv, K)
    d = torch.stack([(uv[:, 0] - K[0, 2]) / K[0, 0], (uv[:, 1] - K[1, 2]) / K[1, 1], torch.ones(3)], -1)
    d = d / d.norm(dim=-1, keepdim=True)
    torch.testing.assert_close(R[:, :, 2], d, atol=1e-6, rtol=0)
    torch.testing.assert_close(R[0], torch.eye(3))
    torch.testing.assert_close(R @ R.transpose(1, 2), torch.eye(3).expand(3, 3, 3), atol=1e-6, rtol=0)


def test_smoother_bridges_gaps_and_keeps_lines():
    t = np.arange(30, dtype=np.float64)
    x = np.stack([2 * t + 1, -t], -1)
    w = np.ones(30)
    w[10:20] = 0
    y = smooth_series(x, w, [10.0, 1000.0])
    np.testing.assert_allclose(y, x, atol=1e-6)  # straight lines have no second difference


def test_box_utilities():
    a = np.array([[0, 0, 10, 10], [5, 5, 15, 15]], np.float32)
    iou = box_iou(a, a)
    assert iou[0, 0] == pytest.approx(1) and iou[0, 1] == pytest.approx(25 / 175)
    boxes = np.array([[0, 0, 10, 20], [1, 1, 11, 21], [50, 0, 60, 20], [2, 2, 8, 10]], np.float32)
    keep = nms(boxes, np.array([0.9, 0.8, 0.7, 0.95]))
    assert sorted(keep.tolist()) == [0, 2, 3] or sorted(keep.tolist()) == [2, 3]


def test_bvh_round_trip_reproduces_world_joints(tmp_path):
    from glamr.data.bvh import Y_UP_TO_Z_UP, bvh_fk, parse_bvh
    from glamr.eval.results import ResultRecord
    from glamr.video.export import write_bvh

    body = SkeletonBodyModel()
    g = torch.Generator().manual_seed(0)
    T, F = 12, 15
    frames = np.arange(2, 2 + T)
    pose = 0.4 * torch.randn(T, 23, 3, generator=g)
    root = torch.randn(T, 3, generator=g)
    trans = torch.randn(T, 3, generator=g)
    betas = torch.tensor([0.5, -0.3, 0.2, 0.1])
    with torch.no_grad():
        J = body(pose, global_orient=root, betas=betas.expand(T, 4), transl=trans).joints
    nan = lambda *s: np.full((1, F, *s), np.nan, np.float32)  # noqa: E731
    res = ResultRecord(T_w2c=np.tile(np.eye(4, dtype=np.float32), (F, 1, 1)), joints=nan(24, 3), root_orient=nan(3),
                       trans=nan(3), body_pose=nan(23, 3), betas=betas.numpy()[None])
    res.joints[0, frames], res.root_orient[0, frames] = J.numpy(), root.numpy()
    res.trans[0, frames], res.body_pose[0, frames] = trans.numpy(), pose.numpy()
    path = write_bvh(tmp_path / "p.bvh", body, res, 0, frames, fps=24.0)
    bvh = parse_bvh(path)
    assert bvh.num_frames == T and bvh.fps == pytest.approx(24.0)
    pos, _ = bvh_fk(bvh)
    from glamr.body import SMPL_JOINT_NAMES

    idx = [bvh.index(n) for n in SMPL_JOINT_NAMES]
    world = pos[:, idx].numpy() @ Y_UP_TO_Z_UP.T
    np.testing.assert_allclose(world, J.numpy(), atol=2e-4)


def test_video_writer_and_reader_round_trip(tmp_path):
    pytest.importorskip("av")
    from glamr.utils.errors import UserError
    from glamr.video.frames import VideoWriter, probe_video, read_frames

    frames = np.zeros((6, 61, 81, 3), np.uint8)
    frames[:, 20:40, 30:50] = 200
    with VideoWriter(tmp_path / "a.mp4", 12.5) as w:
        for f in frames:
            w.write(f)
    info = probe_video(tmp_path / "a.mp4")
    assert (info.num_frames, info.width, info.height) == (6, 82, 62)  # padded to even sizes
    assert info.fps == pytest.approx(12.5)
    back, _ = read_frames(tmp_path / "a.mp4")
    assert abs(back[:, 30, 40].astype(int) - 200).max() < 30
    with pytest.raises(UserError, match="no frames"):
        with VideoWriter(tmp_path / "b.mp4", 10):
            pass
    assert not (tmp_path / "b.mp4").exists() and not list(tmp_path.glob(".b.mp4*"))


def test_forward_distance_is_signed_by_the_facing():
    from scipy.spatial.transform import Rotation

    from glamr.video.world_view import _forward_distance

    # body axes in the z-up world: left = +y, up = +z, forward (body z) = +x
    R = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    ro = np.tile(Rotation.from_matrix(R).as_rotvec(), (11, 1))
    xy = np.stack([np.linspace(0.0, 2.0, 11), np.zeros(11)], -1)
    assert _forward_distance(xy, ro) == pytest.approx(2.0)
    assert _forward_distance(xy[::-1], ro) == pytest.approx(-2.0)  # walking backwards
    assert _forward_distance(xy[:, ::-1], ro) == pytest.approx(0.0, abs=1e-9)  # sideways
