"""3DPW loader on pickles written by the test in the 3DPW format (y-up world, latin-1 readable)."""
from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch

from glamr.body import SkeletonBodyModel
from glamr.geometry import aa_to_matrix
from glamr.scenes.builder import rigid_world_change
from glamr.scenes.datasets import load_dataset
from glamr.scenes.estimates import HYBRIK_FOCAL
from glamr.scenes.synthetic import generate_scene
from glamr.utils.errors import MissingFileError
from test_scenes_synthetic import walk_motion

# z-up -> y-up: (x, y, z) -> (x, z, -y)
B = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])


# the reference scene: clean estimates over the whole motion, visible by 3DPW's rule (in the image; no size or
# border margin, which the 3DPW loader does not apply)
SYN = ["estimator@dataset.estimator=clean", "dataset.track_span=scene", "results=x", "dataset.min_height_px=0",
       "dataset.border_margin_px=0"]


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
    syn = cfg_factory("evaluate", SYN)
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


def _write_hybrik_res(path, ref, person, K, first, camsys=True):
    """HybrIK's demo_video.py --save-pk output (res.pk) for one person, from the reference's GT in the camera.

    The person is first seen at frame ``first`` (HybrIK's demo skips frames until its first detection).
    """
    from glamr.geometry import aa_to_matrix, matrix_to_quat
    from glamr.scenes.camera import world_to_camera

    body = SkeletonBodyModel()
    p = ref.persons[person]
    f = p.frames[p.frames >= first]
    sel = np.isin(p.frames, f)
    j0 = body.rest_joints(torch.as_tensor(p.gt_betas))[0].double()
    ro_c, tr_c = world_to_camera(torch.as_tensor(p.gt_root_orient[sel], dtype=torch.float64),
                                 torch.as_tensor(p.gt_trans[sel], dtype=torch.float64),
                                 torch.as_tensor(ref.gt_T_w2c[f], dtype=torch.float64), j0)
    aa = torch.cat([ro_c[:, None], torch.as_tensor(p.gt_body_pose[sel], dtype=torch.float64)], 1)
    q = matrix_to_quat(aa_to_matrix(aa)).numpy()[..., [3, 0, 1, 2]]  # HybrIK: w, x, y, z
    pelvis = tr_c.numpy() + j0.numpy()
    jc = p.gt_joints[sel] @ ref.gt_T_w2c[f, :3, :3].transpose(0, 2, 1) + ref.gt_T_w2c[f, None, :3, 3]
    pix = jc[..., :2] / jc[..., 2:] * K[[0, 1], [0, 1]] + K[:2, 2]
    lo, hi = pix.min(1) - 20, pix.max(1) + 20
    side = (hi - lo).max(1)
    c = 0.5 * (lo + hi)
    bbox = np.concatenate([c - side[:, None] / 2, c + side[:, None] / 2], 1)
    uvd = np.concatenate([(pix - c[:, None]) / side[:, None, None], np.zeros((len(f), 24, 1))], -1)
    n = len(f)
    res = {"pred_uvd": np.concatenate([uvd, np.zeros((n, 5, 3))], 1).astype(np.float32),
           "pred_xyz_17": np.zeros((n, 17, 3), np.float32), "pred_xyz_29": np.zeros((n, 29, 3), np.float32),
           "pred_xyz_24_struct": np.zeros((n, 24, 3), np.float32),
           "pred_scores": np.full((n, 29), 0.9, np.float32), "pred_camera": np.ones((n, 1), np.float32),
           "pred_betas": np.tile(p.gt_betas, (n, 1)).astype(np.float32),
           "pred_thetas": q.reshape(n, 96).astype(np.float32), "pred_phi": np.zeros((n, 23, 2), np.float32),
           "pred_cam_root": pelvis.astype(np.float32),
           "transl": (pelvis * HYBRIK_FOCAL / K[0, 0] * side[:, None] / 256.0).astype(np.float32),
           "transl_camsys": (pelvis * HYBRIK_FOCAL / K[0, 0]).astype(np.float32),
           "bbox": bbox.astype(np.float32), "height": np.full(n, 720), "width": np.full(n, 1280),
           "img_path": np.stack([f"out/raw_images/downtown_test_00-{k + 1:06d}.png" for k in f])}
    if not camsys:
        del res["transl_camsys"]
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as fh:
        pickle.dump(res, fh)  # as HybrIK does (protocol of the Python that ran it)
    return f


@pytest.mark.parametrize("camsys", [True, False])
def test_3dpw_with_hybrik_res_pk_files(cfg_factory, tmp_path, camsys):
    syn = cfg_factory("evaluate", SYN)
    ref = _write_3dpw(tmp_path / "3dpw", syn)
    K = ref.K.astype(np.float64)
    seen = [_write_hybrik_res(tmp_path / "est" / "downtown_test_00" / f"person{i}" / "res.pk", ref, i, K,
                              first=3 + 4 * i, camsys=camsys) for i in range(2)]
    cfg = cfg_factory("evaluate", ["dataset=3dpw", f"dataset.root={tmp_path}/3dpw", "results=x",
                                   "dataset.image_size=[1280,720]", "dataset.estimates=file",
                                   "dataset.estimates_format=hybrik", f"dataset.estimates_dir={tmp_path}/est"])
    (sc,) = load_dataset(cfg.dataset, cfg.body)
    assert sc.meta["estimates"] == "file" and "hybrik" in sc.meta["estimator"] and "notes" not in sc.meta
    for i, (p, q) in enumerate(zip(sc.persons, ref.persons)):
        f = p.frames
        # frames before HybrIK's first detection carry no estimate
        assert not p.vis[f < 3 + 4 * i].any() and p.vis[np.isin(f, seen[i])].sum() >= 0.8 * len(seen[i])
        v = p.vis
        np.testing.assert_allclose(p.est_trans[v], q.est_trans[f][v], atol=2e-3)
        np.testing.assert_allclose(p.est_body_pose[v], q.est_body_pose[f][v], atol=2e-3)
        R = aa_to_matrix(torch.as_tensor(p.est_root_orient[v]))
        Rq = aa_to_matrix(torch.as_tensor(q.est_root_orient[f][v]))
        assert torch.allclose(R, Rq, atol=2e-3)
        # HybrIK's 2D joints in pixels with its scores as confidences
        np.testing.assert_allclose(p.kp2d[v][..., :2], q.kp2d[f][v][..., :2], atol=0.05)
        assert np.allclose(p.kp2d[v][..., 2], 0.9)


def test_3dpw_simulated_estimates_are_flagged(cfg_factory, tmp_path, caplog):
    from glamr.eval.report import evaluate_results, write_report
    from glamr.eval.results import result_from_scene, save_result

    syn = cfg_factory("evaluate", SYN)
    _write_3dpw(tmp_path / "3dpw", syn)
    cfg = cfg_factory("evaluate", ["dataset=3dpw", f"dataset.root={tmp_path}/3dpw", "results=x",
                                   "dataset.image_size=[1280,720]"])
    (sc,) = load_dataset(cfg.dataset, cfg.body)
    assert sc.meta["estimates"] == "simulated" and sc.meta["body"] == "skeleton"
    assert "SIMULATED" in caplog.text and "published 3DPW" in caplog.text  # on the console
    save_result(tmp_path / "res" / "gt" / f"{sc.name}.npz", result_from_scene(sc))
    md, _ = write_report(evaluate_results([sc], tmp_path / "res", groups=["camera"]), tmp_path)
    head = md.read_text().splitlines()[:5]
    assert any(ln.startswith("> **Note:** 3DPW: stage-2 estimates are SIMULATED") for ln in head), head


def test_3dpw_pickle_with_code_is_refused_and_does_not_run(cfg_factory, tmp_path):
    from glamr.utils.errors import UserError

    marker = tmp_path / "ran"

    class Payload:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    folder = tmp_path / "3dpw" / "sequenceFiles" / "test"
    folder.mkdir(parents=True)
    with open(folder / "evil_00.pkl", "wb") as f:
        pickle.dump({"poses": [Payload()]}, f, protocol=2)
    cfg = cfg_factory("evaluate", ["dataset=3dpw", f"dataset.root={tmp_path}/3dpw", "results=x"])
    with pytest.raises(UserError, match=r"evil_00.pkl: refused to load: the pickle asks for (io|builtins)\.open") as e:
        load_dataset(cfg.dataset, cfg.body)
    assert "\n" not in str(e.value) and not marker.exists()
