"""Scene record round trip and validation; world <-> camera conversion of the SMPL root."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from glamr.body import SkeletonBodyModel
from glamr.geometry import aa_to_matrix, make_transform
from glamr.scenes.camera import camera_to_world, root_from_transform, root_transform, world_to_camera
from glamr.scenes.record import PersonTrack, SceneFormatError, SceneRecord, load_scene, save_scene


def _random_T(n, g):
    R = aa_to_matrix(torch.randn(n, 3, generator=g, dtype=torch.float64))
    return make_transform(R, torch.randn(n, 3, generator=g, dtype=torch.float64) * 3)


def test_world_camera_round_trip_and_body_equivalence():
    g = torch.Generator().manual_seed(0)
    body = SkeletonBodyModel().double()
    T = 7
    betas = torch.randn(4, generator=g, dtype=torch.float64) * 0.5
    pose = torch.randn(T, 23, 3, generator=g, dtype=torch.float64) * 0.3
    ro = torch.randn(T, 3, generator=g, dtype=torch.float64)
    tr = torch.randn(T, 3, generator=g, dtype=torch.float64)
    T_w2c = _random_T(T, g)
    j0 = body.rest_joints(betas)[0]
    ro_c, tr_c = world_to_camera(ro, tr, T_w2c, j0)
    # the body posed in the camera frame equals T_w2c applied to the world body
    jw = body(pose, global_orient=ro, betas=betas, transl=tr).joints
    jc = body(pose, global_orient=ro_c, betas=betas, transl=tr_c).joints
    jw_c = jw @ T_w2c[:, :3, :3].transpose(-1, -2) + T_w2c[:, None, :3, 3]
    assert torch.allclose(jc, jw_c, atol=1e-9)
    ro2, tr2 = camera_to_world(ro_c, tr_c, T_w2c, j0)
    assert torch.allclose(aa_to_matrix(ro2), aa_to_matrix(ro), atol=1e-9)
    assert torch.allclose(tr2, tr, atol=1e-9)
    # matrices in, matrices out; root transform relation P_w = T_c2w P_c
    R_c, _ = world_to_camera(aa_to_matrix(ro), tr, T_w2c, j0)
    assert R_c.shape == (T, 3, 3)
    P_w, P_c = root_transform(ro, tr, j0), root_transform(ro_c, tr_c, j0)
    assert torch.allclose(torch.linalg.inv(T_w2c) @ P_c, P_w, atol=1e-9)
    ro3, tr3 = root_from_transform(P_w, j0)
    assert torch.allclose(tr3, tr, atol=1e-9)


def _person(T=5, start=2, gt=True):
    rng = np.random.default_rng(0)
    f = lambda *s: rng.normal(size=s).astype(np.float32)  # noqa: E731
    p = PersonTrack(frames=np.arange(start, start + T), bbox=f(T, 4), vis=rng.random(T) > 0.5,
                    est_body_pose=f(T, 23, 3), est_root_orient=f(T, 3), est_trans=f(T, 3), est_betas=f(4),
                    kp2d=f(T, 24, 3), gender="female", id="a")
    p.est_trans[:, 2] = np.abs(p.est_trans[:, 2]) + 2.0  # in front of the camera
    p.kp2d[..., 2] = rng.random((T, 24))  # confidences in [0, 1]
    if gt:
        p.gt_body_pose, p.gt_root_orient, p.gt_trans, p.gt_betas, p.gt_joints = f(T, 23, 3), f(T, 3), f(T, 3), f(4), f(T, 24, 3)
    return p


def test_scene_round_trip(tmp_path):
    F = 10
    sc = SceneRecord(name="s0", fps=30.0, image_size=np.array([640, 480]), K=np.eye(3), num_frames=F,
                     persons=[_person(), _person(3, 0, gt=False)], gt_T_w2c=np.tile(np.eye(4), (F, 1, 1)),
                     source="test", meta={"camera": "pan"})
    path = save_scene(sc, tmp_path / "s0.npz")
    back = load_scene(path)
    assert back.name == "s0" and back.num_frames == F and back.meta == {"camera": "pan"}
    assert back.persons[0].gender == "female" and back.persons[0].id == "a"
    np.testing.assert_array_equal(back.persons[0].frames, sc.persons[0].frames)
    np.testing.assert_allclose(back.persons[0].gt_joints, sc.persons[0].gt_joints)
    assert back.persons[1].gt_joints is None and not back.has_gt
    assert back.gt_T_w2c.shape == (F, 4, 4)


def test_scene_validation_names_file_and_key(tmp_path):
    sc = SceneRecord(name="bad", fps=30.0, image_size=np.array([640, 480]), K=np.eye(3), num_frames=10,
                     persons=[_person()])
    path = save_scene(sc, tmp_path / "bad.npz")
    arrays = dict(np.load(path))
    arrays["p0_est_trans"] = np.zeros((5, 2), np.float32)
    np.savez(tmp_path / "bad2.npz", **arrays)
    with pytest.raises(SceneFormatError, match=r"bad2\.npz.*p0_est_trans.*\(5, 2\)"):
        load_scene(tmp_path / "bad2.npz")
    del arrays["p0_est_trans"], arrays["K"]
    np.savez(tmp_path / "bad3.npz", **arrays)
    with pytest.raises(SceneFormatError, match=r"bad3\.npz: missing key K"):
        load_scene(tmp_path / "bad3.npz")
    arrays["K"] = np.eye(3)
    np.savez(tmp_path / "bad4.npz", **arrays)
    with pytest.raises(SceneFormatError, match=r"bad4\.npz: missing key p0_est_trans"):
        load_scene(tmp_path / "bad4.npz")
