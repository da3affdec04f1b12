"""dataset=rendered: renders agree with their ground truth; visibility from the segmentation pass; the chain."""
import numpy as np
import pytest
import torch

pytest.importorskip("anny")
pytest.importorskip("pyrender")
pytest.importorskip("av")

from conftest import compose  # noqa: E402
from glamr.body.anny import AnnyBodyModel, load_template  # noqa: E402
from glamr.geometry import intrinsics_from_image_size  # noqa: E402
from glamr.scenes.render_scene import PART_NAMES, Prop, WorldRenderer, part_labels  # noqa: E402
from glamr.scenes.synthetic import look_at  # noqa: E402

W, H = 160, 120
TINY = ["dataset=rendered", "dataset.num_sequences=1", "dataset.seconds=[1.07,1.07]", "dataset.people=[1,1]",
        f"dataset.image_size=[{W},{H}]", "dataset.render.mesh_source=base", "dataset.render.texture_px=128"]


@pytest.fixture(scope="module")
def mesh(tmp_path_factory):
    return AnnyBodyModel(load_template(tmp_path_factory.mktemp("cache"), "base"))


def _posed(mesh, xy=(0.0, 0.0)):
    """The mesh standing at ``xy`` facing -y (towards a camera on the -y axis), T-pose; (verts, joints)."""
    ro = torch.tensor([[np.pi / 2, 0.0, 0.0]])  # SMPL's y-up canonical frame -> world z up, facing -y
    from scipy.spatial.transform import Rotation

    ro = torch.tensor((Rotation.from_euler("z", np.pi) * Rotation.from_rotvec(ro[0].numpy())).as_rotvec()[None],
                      dtype=torch.float32)
    out = mesh(torch.zeros(1, 23, 3), global_orient=ro, betas=torch.zeros(1, 4), transl=torch.zeros(1, 3))
    v, j = out.vertices[0].numpy(), out.joints[0].numpy()
    lift = -v[:, 2].min()
    off = np.array([xy[0] - j[0, 0], xy[1] - j[0, 1], lift])
    return v + off, j + off


def _camera(K):
    return look_at(np.array([0.0, -4.0, 1.0]), np.array([0.0, 0.0, 1.0]))


def test_ground_truth_reprojects_onto_the_rendered_silhouette(mesh):
    K = intrinsics_from_image_size(W, H, 60.0, dtype=torch.float64).numpy()
    T = _camera(K)
    v, j = _posed(mesh)
    parts = part_labels(mesh.weights.numpy(), mesh.faces.numpy())
    assert set(np.unique(parts)) == set(range(len(PART_NAMES)))
    colors = np.full((5, 3), 0.5)
    with WorldRenderer(W, H, K, [], (0, 0), 40.0, 4.0, 128, [0.6, 0.7, 0.9], 0) as wr:
        wr.set_people([(v, mesh.faces.numpy(), parts, colors)])
        rgb = wr.render(T)
        labels, sil = wr.segment(T)
    assert rgb.shape == (H, W, 3) and rgb.std() > 5  # ground texture and a person, not a blank image
    jc = j @ T[:3, :3].T + T[:3, 3]
    uv = jc[:, :2] / jc[:, 2:] * K[[0, 1], [0, 1]] + K[:2, 2]
    torso = [0, 3, 6, 9, 12, 15, 1, 2]  # pelvis, spine1-3, neck, head, hips: inside the body
    px = np.round(uv[torso]).astype(int)
    assert (sil[0][px[:, 1], px[:, 0]]).all()
    assert (labels[px[:, 1], px[:, 0]] == 1).all()
    ys, xs = np.nonzero(sil[0])  # the silhouette spans the projected joints (within a few pixels)
    assert xs.min() <= uv[:, 0].min() + 1 and xs.max() >= uv[:, 0].max() - 1
    assert ys.min() <= uv[:, 1].min() and ys.max() >= uv[:, 1].max() - 1


def test_visibility_matches_an_occluder_placed_by_hand(mesh):
    K = intrinsics_from_image_size(W, H, 60.0, dtype=torch.float64).numpy()
    T = _camera(K)
    v, _ = _posed(mesh)
    parts = part_labels(mesh.weights.numpy(), mesh.faces.numpy())
    # a tall thin wall 1.5 m in front of the person covering world x in [0, 0.6] at its near face y = -1.55
    wall = Prop(center=(0.3, -1.5), size=(0.6, 0.1, 3.0), yaw=0.0, color=(0.5, 0.5, 0.5))
    with WorldRenderer(W, H, K, [wall], (0, 0), 40.0, 4.0, 128, [0.6, 0.7, 0.9], 0) as wr:
        wr.set_people([(v, mesh.faces.numpy(), parts, np.full((5, 3), 0.5))])
        labels, sil = wr.segment(T)
    visible = (labels == 1).sum() / sil[0].sum()
    # by hand: the wall hides image columns u in [cx, cx + f * 0.6 / depth of its near face]
    z_near = 4.0 - 1.55
    u0, u1 = K[0, 2], K[0, 2] + K[0, 0] * 0.6 / z_near
    cols = np.arange(W) + 0.5
    hidden = (cols >= u0) & (cols <= u1)
    expected = (sil[0] & ~hidden[None, :]).sum() / sil[0].sum()
    assert 0.2 < expected < 0.8  # the wall hides a real part of the person
    assert visible == pytest.approx(expected, abs=0.03)


def test_a_tiny_rendered_sequence_through_the_front_end(tmp_path):
    from glamr.scenes.datasets import load_dataset
    from glamr.scenes.rendered import load_ground_truth

    cfg = compose("optimize", [*TINY, "dataset.image_size=[320,240]", "dataset.camera.distance=[3.0,3.5]",
                               "dataset.camera.modes=[dolly]", "dataset.render.occluders=0",
                               "dataset.render.boxes=1", "dataset.render.pillars=0"], output_dir=tmp_path)
    (sc,) = load_dataset(cfg.dataset, cfg.body, cfg.get("data"))
    videos = list((tmp_path / "cache" / "rendered").rglob("*.mp4"))
    assert len(videos) == 1
    gt = load_ground_truth(videos[0].with_name(videos[0].name.replace(".mp4", ".gt.npz")))
    assert gt["T_w2c"].shape == (sc.num_frames, 4, 4) and len(gt["people"]) == 1
    p = gt["people"][0]
    assert p["joints"].shape == (sc.num_frames, 24, 3) and p["joints2d"].shape == (sc.num_frames, 24, 2)
    assert (p["visibility"] > 0.95).all()  # nothing stands between the camera and the person
    fe = sc.meta["front_end"]
    assert fe["people_found"] == 1 and fe["identity_switches"] == 0
    assert fe["detection_recall"] > 0.8
    assert fe["kp2d_error_px_median"] < 8.0
    assert 0.7 < fe["depth_ratio_median"] < 1.3
    (tr,) = sc.persons
    assert tr.gt_joints is not None and np.allclose(tr.gt_joints, p["joints"][tr.frames], atol=1e-5)
    assert sc.cam_rel is not None and (sc.cam_rel_w > 0).any()  # the camera's motion measured on the ground
    foc = fe["focal"]  # the people's focal estimate against the render's K (60 deg along the 320 px side)
    assert foc["true_fov_deg"] == pytest.approx(60.0) and foc["used"] is False
    assert np.allclose(sc.K, gt["K"]) and foc["samples"] > 0
    assert foc["focal_ratio"] == pytest.approx(foc["focal_px"] / gt["K"][0, 0]) and 20.0 <= foc["fov_deg"] <= 120.0


def test_focal_estimate_and_camera_motion_keys_through_the_config(tmp_path):
    from glamr.scenes.datasets import load_dataset
    from glamr.scenes.rendered import load_ground_truth

    cfg = compose("optimize", [*TINY, "dataset.image_size=[320,240]", "dataset.camera.distance=[3.0,3.5]",
                               "dataset.camera.modes=[dolly]", "dataset.render.occluders=0",
                               "dataset.render.boxes=1", "dataset.render.pillars=0", "dataset.focal_estimate=true",
                               "dataset.camera_motion.enabled=false"], output_dir=tmp_path)
    (sc,) = load_dataset(cfg.dataset, cfg.body, cfg.get("data"))
    gt = load_ground_truth(next((tmp_path / "cache" / "rendered").rglob("*.gt.npz")))
    foc = sc.meta["front_end"]["focal"]
    # a person 3 m away: the estimate lands within 0.1% of the render's focal (277.34 vs 277.13 px), and the
    # record's K is the estimate's, not the render's
    assert foc["used"] is True and foc["focal_px"] == pytest.approx(gt["K"][0, 0], rel=0.05)
    assert sc.K[0, 0] == pytest.approx(foc["focal_px"], rel=1e-6) and sc.K[1, 1] == pytest.approx(foc["focal_px"],
                                                                                                 rel=1e-6)
    assert sc.K[0, 0] != pytest.approx(gt["K"][0, 0], rel=1e-5)
    assert sc.cam_rel is None and sc.meta["front_end"]["camera_motion"]["measured_steps"] == 0


def test_front_end_simulated_keeps_the_synthetic_estimates_on_the_same_scene(tmp_path):
    from glamr.scenes.datasets import load_dataset

    cfg = compose("optimize", [*TINY, "dataset.front_end=simulated", "dataset.render.boxes=0",
                               "dataset.render.pillars=0", "dataset.render.occluders=1",
                               "dataset.min_visibility=0.3"], output_dir=tmp_path)
    (sc,) = load_dataset(cfg.dataset, cfg.body, cfg.get("data"))
    assert sc.meta["estimator"] == "simulated" and "front_end" not in sc.meta
    assert sc.meta["render"]["render_s_per_frame"] > 0
    from glamr.scenes.rendered import load_ground_truth

    gt_file = next((tmp_path / "cache" / "rendered").rglob("*.gt.npz"))
    gt = load_ground_truth(gt_file)
    assert gt["props"].shape == (1, 6)  # boxes=0, pillars=0: only the occluder
    (tr,), seen = sc.persons, gt["people"][0]["visibility"]
    assert 0.0 < seen.min() < 0.9  # the occluder hides part of the person
    # visible where the render shows at least min_visibility of the person's pixels
    assert not tr.vis[seen[tr.frames] < 0.3].any() and tr.vis.any()


def test_bad_front_end_is_one_line(tmp_path):
    from glamr.scenes.datasets import load_dataset
    from glamr.utils.errors import UserError

    cfg = compose("optimize", [*TINY, "dataset.front_end=magic"], output_dir=tmp_path)
    with pytest.raises(UserError, match="dataset.front_end='magic'"):
        load_dataset(cfg.dataset, cfg.body, cfg.get("data"))


def test_association_by_box_overlap_counts_identity_switches():
    from types import SimpleNamespace

    from glamr.scenes.front_end import associate

    F = 6
    a = np.array([[0, 0, 10, 20]] * F, np.float32)  # person 0 stands left, person 1 right
    b = np.array([[30, 0, 40, 20]] * F, np.float32)
    gt = {"people": [{"frames": np.arange(F), "bbox": a}, {"frames": np.arange(F), "bbox": b}]}
    steady = SimpleNamespace(frames=np.arange(F), bbox=a + 1)
    swapper = SimpleNamespace(frames=np.arange(F), bbox=np.concatenate([b[:4], a[:2]]))  # locks onto person 0
    ghost = SimpleNamespace(frames=np.arange(3), bbox=np.array([[100, 100, 110, 120]] * 3, np.float32))
    out = associate([steady, swapper, ghost], gt, F, min_iou=0.3)
    assert out["person"].tolist() == [0, 1, -1]
    assert out["switches"] == 1 and out["fragments"] == [1, 1]
    strict = associate([steady], gt, F, min_iou=0.99)  # a box 1 px off overlaps ~0.74: no match at 0.99
    assert strict["person"].tolist() == [-1]


def test_props_ring_and_occluders_follow_the_settings():
    from types import SimpleNamespace

    from glamr.scenes.rendered import place_props

    people = np.zeros((1, 10, 2))
    rc = SimpleNamespace(boxes=3, pillars=2, occluders=1, prop_ring=[20.0, 21.0])
    props = place_props(people, np.array([0.0, -6.0]), rc, np.random.default_rng(0))
    assert len(props) == 6
    r = np.array([np.hypot(*p.center) for p in props])
    assert ((r[:5] >= 20.0) & (r[:5] <= 21.0)).all()
    occ = np.array(props[5].center)  # between the camera and the person, near the person
    assert 1.0 <= np.hypot(*occ) <= 1.9 and occ[1] < 0


def test_sky_and_ground_colours(tmp_path):
    K = intrinsics_from_image_size(W, H, 60.0, dtype=torch.float64).numpy()
    sky = [0.2, 0.9, 0.1]
    with WorldRenderer(W, H, K, [], (0, 0), 40.0, 4.0, 64, sky, 0) as wr:
        wr.set_people([])
        rgb = wr.render(_camera(K))
    assert np.abs(rgb[2, W // 2].astype(float) - 255 * np.array(sky)).max() <= 2  # above the horizon
    assert rgb[H - 3].std() > 3  # textured ground below it


def test_optimize_on_rendered_writes_the_front_end_report(tmp_path, tiny_ckpts):
    import json

    from glamr.optimize import optimize

    cfg = compose("optimize", [*TINY, "dataset.front_end=simulated", "dataset.render.occluders=0", "run=[cam_only]",
                               "optim=fast",
                               "progress=false", f"infiller_ckpt={tiny_ckpts[0]}", f"traj_pred_ckpt={tiny_ckpts[1]}",
                               f"results_dir={tmp_path}/results"], output_dir=tmp_path)
    summary = optimize(cfg)
    fe = json.loads((tmp_path / "results" / "front_end.json").read_text())
    assert fe == summary["front_end"] and fe["sequences"] == 1
    ratio = fe["scale"]["cam_only"]["person_path_ratio"]
    assert ratio is None or 0.0 < ratio < 10.0
    scale = fe["scale"]["cam_only"]["world_scale"]
    assert (scale is None) == (ratio is None) and (scale is None or 0.0 < scale < 10.0)
    assert "| cam_only |" in (tmp_path / "results" / "front_end.md").read_text()
    assert 0.0 < fe["scale"]["cam_only"]["gt_foot_height_m"] < 0.2  # the truth's toes are on the ground
    assert np.isfinite(fe["scale"]["cam_only"]["foot_height_m"])
    assert summary["report"]["methods"]["cam_only"]["summary"]["G-MPJPE"] is not None
    # evaluate.py on the same results writes the same front-end report where it writes the metrics
    from glamr.evaluate import evaluate

    ev = compose("evaluate", [*TINY, "dataset.front_end=simulated", "dataset.render.occluders=0",
                              f"results={tmp_path}/results", f"output={tmp_path}/again"], output_dir=tmp_path)
    report = evaluate(ev)
    assert json.loads((tmp_path / "again" / "front_end.json").read_text()) == fe == report["front_end"]
    assert (tmp_path / "again" / "front_end.md").read_text() == (tmp_path / "results" / "front_end.md").read_text()


def test_render_settings_through_the_config(tmp_path):
    from glamr.scenes.datasets import load_dataset
    from glamr.scenes.rendered import load_ground_truth
    from glamr.video.frames import read_frames

    cfg = compose("optimize", [*TINY, "dataset.front_end=simulated", "dataset.render.sky=[0.1,0.8,0.2]",
                               "dataset.render.prop_ring=[30.0,31.0]", "dataset.render.boxes=1",
                               "dataset.render.pillars=0", "dataset.render.occluders=0", "dataset.render.crf=30",
                               "dataset.render.ground_size=2.0", "dataset.render.tile_m=0.5"], output_dir=tmp_path)
    (sc,) = load_dataset(cfg.dataset, cfg.body, cfg.get("data"))
    video = next((tmp_path / "cache" / "rendered").rglob("*.mp4"))
    gt = load_ground_truth(video.with_name(video.name.replace(".mp4", ".gt.npz")))
    centre = gt["people"][0]["joints"][:, 0, :2].mean(0)
    d = np.hypot(*(gt["props"][0, :2] - centre))
    assert 28.0 < d < 33.0  # on the ring (the ring is centred on the people's mean position)
    frames, info = read_frames(video)
    assert info.num_frames == sc.num_frames
    # a 2 m ground: almost everything around the person is sky, below the horizon too
    sky = np.array([0.1, 0.8, 0.2]) * 255
    corner = frames[:, -4:, :4].reshape(-1, 3).astype(float)
    assert np.abs(corner.mean(0) - sky).max() < 12


def test_association_threshold_through_the_config(tmp_path):
    from glamr.scenes.datasets import load_dataset
    from glamr.utils.errors import UserError

    cfg = compose("optimize", [*TINY, "dataset.image_size=[320,240]", "dataset.camera.distance=[3.0,3.5]",
                               "dataset.camera.modes=[dolly]", "dataset.render.occluders=0", "dataset.render.boxes=0",
                               "dataset.render.pillars=0", "dataset.associate_iou=1.01",
                               "dataset.track.min_visible_frames=5"], output_dir=tmp_path)
    with pytest.raises(UserError, match="found nobody"):  # no box overlaps 101 %: nobody is associated
        load_dataset(cfg.dataset, cfg.body, cfg.get("data"))


def test_a_larger_split_reuses_the_rendered_videos(tmp_path):
    from glamr.scenes.datasets import load_dataset

    base = [*TINY, "dataset.front_end=simulated", "dataset.render.boxes=0", "dataset.render.pillars=0",
            "dataset.render.occluders=0"]
    small = compose("optimize", base, output_dir=tmp_path)
    load_dataset(small.dataset, small.body, small.get("data"))
    (first,) = list((tmp_path / "cache" / "rendered").rglob("*.mp4"))
    stamp = first.stat().st_mtime_ns
    cfg = compose("optimize", [*base, "dataset.num_sequences=2"], output_dir=tmp_path)
    scenes = load_dataset(cfg.dataset, cfg.body, cfg.get("data"))
    videos = sorted((tmp_path / "cache" / "rendered").rglob("*.mp4"))
    assert len(scenes) == 2 and [v.name for v in videos] == ["test_000.mp4", "test_001.mp4"]
    assert first.stat().st_mtime_ns == stamp  # not rendered again
