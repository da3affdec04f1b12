"""3DPW loader on pickles written by the test in the 3DPW format (y-up world, latin-1 readable)."""
from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch

from glamr.body import SkeletonBodyModel
from glamr.scenes.builder import rigid_world_change
from glamr.scenes.datasets import load_dataset
from glamr.scenes.synthetic import generate_scene
from glamr.utils.errors import MissingFileError
from test_scenes_synthetic import walk_motion

# z-up -> y-up: (x, y, z) -> (x, z, -y)
B = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])


def _write_3dpw(root, cfg, name="downtown_test_00"):
    body = SkeletonBodyModel()
    sc = generate_scene([walk_motion(120, 1), walk_motion(120, 2)], name, cfg.dataset, body,
                        np.random.default_rng(0))
    F = sc.num_frames
    Bh = np.eye(4)
    Bh[:3, :3] = B
    Bh[1, 3] = 0.3  # and some ground offset
    poses, trans, betas, valid, p2d = [], [], [], [], []
    for p in sc.persons:
        j0 = body.rest_joints(torch.as_tensor(p.gt_betas))[0].double().numpy()
        ro, tr = rigid_world_change(B, Bh[:3, 3], p.gt_root_orient, p.gt_trans, j0)
        poses.append(np.concatenate([ro, p.gt_body_pose.reshape(F, 69)], -1))
        trans.append(tr)
        betas.append(np.concatenate([p.gt_betas, np.zeros(6)]))
        v = np.ones(F, bool)
        v[50:55] = False  # a gap in the valid camera poses
        valid.append(v)
        p2d.append(np.ones((F, 3, 18)))
    d = {"sequence": name, "poses": poses, "trans": trans, "betas": betas,
         "cam_poses": sc.gt_T_w2c.astype(np.float64) @ np.linalg.inv(Bh), "cam_intrinsics": sc.K.astype(np.float64),
         "poses2d": p2d, "campose_valid": valid, "img_frame_ids": np.arange(F), "genders": ["m", "f"]}
    folder = root / "sequenceFiles" / "test"
    folder.mkdir(parents=True)
    with open(folder / f"{name}.pkl", "wb") as f:
        pickle.dump(d, f, protocol=2)
    return sc


def test_3dpw_loader(cfg_factory, tmp_path):
    syn = cfg_factory("evaluate", ["estimator@dataset.estimator=clean", "results=x"])
    ref = _write_3dpw(tmp_path / "3dpw", syn)
    cfg = cfg_factory("evaluate", ["dataset=3dpw", f"dataset.root={tmp_path}/3dpw", "results=x",
                                   "estimator@dataset.estimator=clean", "dataset.image_size=[1280,720]"])
    (sc,) = load_dataset(cfg.dataset, cfg.body)
    assert sc.name == "downtown_test_00" and len(sc.persons) == 2 and sc.source == "3dpw"
    for p, q in zip(sc.persons, ref.persons):
        assert len(p.frames) == ref.num_frames - 5 and 52 not in p.frames
        # camera-frame joints are 3DPW's exactly; the world is z-up with feet on the ground
        f = p.frames
        jc = p.gt_joints @ sc.gt_T_w2c[f, :3, :3].transpose(0, 2, 1) + sc.gt_T_w2c[f, None, :3, 3]
        jq = q.gt_joints[f] @ ref.gt_T_w2c[f, :3, :3].transpose(0, 2, 1) + ref.gt_T_w2c[f, None, :3, 3]
        np.testing.assert_allclose(jc, jq, atol=1e-3)
        assert abs(min(pp.gt_joints[:, [7, 8, 10, 11], 2].min() for pp in sc.persons)) < 1e-4
        # clean estimates = GT camera-frame translation on visible frames
        v = p.vis
        np.testing.assert_allclose(p.est_trans[v], q.est_trans[f][v], atol=1e-3)
    assert sc.persons[0].gender == "male" and sc.persons[1].gender == "female"


def test_3dpw_missing_folder(cfg_factory, tmp_path):
    cfg = cfg_factory("evaluate", ["dataset=3dpw", f"dataset.root={tmp_path}/none", "results=x"])
    with pytest.raises(MissingFileError, match=r"sequenceFiles/test not found: set dataset.root=.*virtualhumans"):
        load_dataset(cfg.dataset, cfg.body)
