"""Human3.6M / Dynamic Human3.6M on small generated data in the documented layout."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from glamr.body import SkeletonBodyModel
from glamr.geometry import matrix_to_quat, project
from glamr.scenes.datasets import load_dataset
from glamr.scenes.h36m import H36M32_TO_SMPL, REAL_JOINTS
from glamr.scenes.synthetic import look_at
from glamr.utils.errors import MissingFileError
from test_scenes_synthetic import walk_motion


def _write_h36m(root, T50=400, smpl=True):
    body = SkeletonBodyModel()
    m = walk_motion(T50, 5, speed=0.15)
    with torch.no_grad():
        j = body(torch.as_tensor(m.body_pose), global_orient=torch.as_tensor(m.root_orient),
                 betas=torch.as_tensor(m.betas), transl=torch.as_tensor(m.trans)).joints.double().numpy()
    p32 = np.zeros((T50, 32, 3))
    for h, s in H36M32_TO_SMPL.items():
        p32[:, h] = j[:, s]
    root.mkdir(parents=True)
    np.savez(root / "data_3d_h36m.npz", positions_3d={"S9": {"Walking 1": p32}})
    centre = j[0, 0] + np.array([0.0, -5.0, 0.5])
    T = look_at(centre[None], j[0, 0][None])[0]
    R_c2w = T[:3, :3].T
    q = matrix_to_quat(torch.as_tensor(R_c2w)).numpy()  # xyzw
    cam = {"id": "54138969", "orientation": [q[3], q[0], q[1], q[2]], "translation": (centre * 1000).tolist(),
           "center": [500.0, 500.0], "focal_length": [1145.0, 1145.0], "res_w": 1000, "res_h": 1002}
    (root / "cameras.json").write_text(json.dumps({"S9": [cam]}))
    if smpl:
        (root / "smpl" / "S9").mkdir(parents=True)
        np.savez(root / "smpl" / "S9" / "Walking 1.npz", poses=np.concatenate([m.root_orient, m.body_pose.reshape(T50, 69)], -1),
                 trans=m.trans, betas=m.betas)
    return j, T


def test_h36m_static(cfg_factory, tmp_path):
    j, T = _write_h36m(tmp_path / "h36m")
    cfg = cfg_factory("evaluate", ["dataset=h36m", f"dataset.root={tmp_path}/h36m", "dataset.subjects=[S9]",
                                   "results=x"])
    (sc,) = load_dataset(cfg.dataset, cfg.body)
    assert sc.name == "S9_Walking_1_54138969" and sc.num_frames == 240  # 400 frames at 50 fps -> 30 fps
    p = sc.persons[0]
    np.testing.assert_allclose(p.gt_joints[:, list(REAL_JOINTS)], j[::1][np.round(np.arange(240) * 5 / 3).astype(int)][:, list(REAL_JOINTS)], atol=1e-5)
    np.testing.assert_allclose(sc.gt_T_w2c[0], T, atol=1e-5)
    assert p.gt_body_pose is not None and p.vis.mean() > 0.9
    assert tuple(sc.image_size) == (1000, 1002)


def test_dynamic_h36m_window(cfg_factory, tmp_path):
    _write_h36m(tmp_path / "h36m", T50=1000, smpl=True)
    cfg = cfg_factory("evaluate", ["dataset=dynamic_h36m", f"dataset.root={tmp_path}/h36m", "dataset.subjects=[S9]",
                                   "results=x", "estimator@dataset.estimator=clean"])
    (sc,) = load_dataset(cfg.dataset, cfg.body)
    p = sc.persons[0]
    assert tuple(sc.image_size) == (300, 600)
    assert sc.K[0, 2] == 150 and sc.K[1, 2] == 300  # principal point at the window centre
    assert 0.3 < p.vis.mean() < 0.7  # about half occluded
    # keypoints are in window pixels: the exact per-frame crop intrinsics reproduce them
    jc = p.gt_joints @ sc.gt_T_w2c[:, :3, :3].transpose(0, 2, 1) + sc.gt_T_w2c[:, None, :3, 3]
    uv = project(torch.as_tensor(jc), torch.as_tensor(sc.gt_K, dtype=torch.float64)).numpy()
    ok = p.kp2d[..., 2] > 0
    assert ok.any() and not ok[~p.vis].any()
    np.testing.assert_allclose(p.kp2d[..., :2][ok], uv[ok], atol=1e-2)


def test_h36m_missing(cfg_factory, tmp_path):
    cfg = cfg_factory("evaluate", ["dataset=h36m", f"dataset.root={tmp_path}/nothing", "results=x"])
    with pytest.raises(MissingFileError, match=r"nothing not found: set dataset.root=.*data_3d_h36m.npz"):
        load_dataset(cfg.dataset, cfg.body)
    # without SMPL fits, simulated estimates cannot be made; file estimates are required
    _write_h36m(tmp_path / "h2", T50=100, smpl=False)
    cfg = cfg_factory("evaluate", ["dataset=h36m", f"dataset.root={tmp_path}/h2", "dataset.subjects=[S9]", "results=x"])
    with pytest.raises(Exception, match="estimates=file"):
        load_dataset(cfg.dataset, cfg.body)


def test_h36m_positions_with_code_are_refused_and_do_not_run(cfg_factory, tmp_path):
    from glamr.utils.errors import UserError

    marker = tmp_path / "ran"

    class Payload:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    root = tmp_path / "h36m"
    root.mkdir()
    np.savez(root / "data_3d_h36m.npz", positions_3d={"S9": {"Walking 1": Payload()}})
    (root / "cameras.json").write_text(json.dumps({"S9": []}))
    cfg = cfg_factory("evaluate", ["dataset=h36m", f"dataset.root={root}", "results=x", "dataset.subjects=[S9]"])
    with pytest.raises(UserError, match=r"data_3d_h36m.npz:positions_3d: refused to load: the pickle asks for "
                                        r"(io|builtins)\.open"):
        load_dataset(cfg.dataset, cfg.body)
    assert not marker.exists()
