"""dataset=rendered: every render key's effect through the real config, dataset=rendered_large, data=bvh-driven
renders, the focal-length estimate against the render's K (tiny renders: 96x64, under a second)."""
import json

import numpy as np
import pytest

pytest.importorskip("anny")
pytest.importorskip("pyrender")
pytest.importorskip("av")

from conftest import compose  # noqa: E402

W, H = 96, 64
TINY = ["dataset.num_sequences=1", "dataset.seconds=[0.5,0.5]", "dataset.people=[1,1]",
        f"dataset.image_size=[{W},{H}]", "dataset.render.mesh_source=base", "dataset.render.texture_px=128",
        "dataset.front_end=simulated", "dataset.render.boxes=0", "dataset.render.pillars=0",
        "dataset.render.occluders=0"]


def _render(tmp_path, *extra, dataset="rendered", base=TINY):
    """One tiny rendered sequence: (scene, decoded frames (F, H, W, 3), video path, ground truth)."""
    from glamr.scenes.datasets import load_dataset
    from glamr.scenes.rendered import load_ground_truth
    from glamr.video.frames import read_frames

    cfg = compose("optimize", [f"dataset={dataset}", *base, *extra], output_dir=tmp_path)
    (sc,) = load_dataset(cfg.dataset, cfg.body, cfg.get("data"))
    (video,) = list((tmp_path / "cache" / "rendered").rglob("*.mp4"))
    frames, _ = read_frames(video)
    return sc, frames, video, load_ground_truth(video.with_name(video.name.replace(".mp4", ".gt.npz")))


def _ground_patch_std(frames):
    """Grey-level std of the image's bottom-left and bottom-right corners (ground near the camera, beside the
    person), averaged over the two corners and the frames."""
    grey = frames[:, -14:].astype(np.float64).mean(-1)
    return float(np.mean([c.reshape(len(frames), -1).std(-1).mean() for c in (grey[..., : W // 3],
                                                                              grey[..., -W // 3:])]))


def test_tile_m_and_texture_px_change_the_ground(tmp_path):
    # 0.5 m tiles: the checker's two tones alternate inside the patch; 50 m tiles and an 8-pixel texture (one
    # texel per tile): one flat tone; 50 m tiles and a 512-pixel texture: one tile with its grain noise
    small = _ground_patch_std(_render(tmp_path / "a", "dataset.render.tile_m=0.5", "dataset.render.texture_px=8")[1])
    flat = _ground_patch_std(_render(tmp_path / "b", "dataset.render.tile_m=50.0", "dataset.render.texture_px=8")[1])
    grain = _ground_patch_std(_render(tmp_path / "c", "dataset.render.tile_m=50.0",
                                      "dataset.render.texture_px=512")[1])
    assert flat < 2.0  # measured 0.8 (H.264 noise); 0.5 m tiles 7.7, the 512-pixel grain 5.5
    assert small > 3 * flat + 3.0
    assert grain > 3 * flat + 1.5


def test_crf_sets_the_video_quality(tmp_path):
    _, fine, video_fine, _ = _render(tmp_path / "a", "dataset.render.crf=5")
    _, coarse, video_coarse, _ = _render(tmp_path / "b", "dataset.render.crf=45")
    assert video_fine.stat().st_size > 2 * video_coarse.stat().st_size
    # the same scene: the coarse video differs from the fine one by compression only, more than a few levels
    err = np.abs(fine.astype(np.float64) - coarse.astype(np.float64)).mean()
    assert 1.0 < err < 30.0


def test_mesh_source_picks_the_template_and_timing_is_kept(tmp_path):
    sc, _, video, _ = _render(tmp_path)
    built = sorted(p.name for p in (tmp_path / "cache" / "body").glob("*.npz"))
    assert len(built) == 1 and built[0].startswith("anny-base-")  # mesh_source=base: the raw base mesh
    timing = json.loads(video.with_name(video.name.replace(".mp4", ".timing.json")).read_text())
    assert timing["frames"] == sc.num_frames and timing["render_s_per_frame"] > 0
    assert sc.meta["render"] == timing


def test_rendered_large_composes_with_every_camera_mode(tmp_path):
    from glamr.body import build_body_model
    from glamr.scenes.datasets import default_motion_fn
    from glamr.scenes.synthetic import generate_synthetic

    default = compose("optimize", ["dataset=rendered"]).dataset
    cfg = compose("optimize", ["dataset=rendered_large"]).dataset
    assert cfg.name == "rendered" and cfg.split == "large"
    assert cfg.num_sequences > default.num_sequences and cfg.seconds[1] > default.seconds[1]
    assert list(cfg.people) == [1, 3] and list(default.people) == [1, 2]
    assert set(cfg.camera.modes) == {"static", "pan", "dolly", "orbit"} and "static" not in default.camera.modes
    assert cfg.camera.jitter_prob > 0 and cfg.render.occluders > default.render.occluders
    # the generator draws from these settings (short scenes, no render): every mode, hand-held jitter, 3 people
    small = compose("optimize", ["dataset=rendered_large", "dataset.seconds=[0.3,0.3]",
                                 f"dataset.image_size=[{W},{H}]", "dataset.num_sequences=16"]).dataset
    body = build_body_model(compose("optimize", []).body)
    scenes = generate_synthetic(small, body, default_motion_fn(None, body, 30.0))
    assert {s.meta["camera_mode"] for s in scenes} == {"static", "pan", "dolly", "orbit"}
    assert any(s.meta["camera_jitter"] for s in scenes) and not all(s.meta["camera_jitter"] for s in scenes)
    assert max(len(s.persons) for s in scenes) == 3
    assert all(s.name.startswith("large_") for s in scenes)


def test_rendered_large_renders_its_own_split(tmp_path):
    base = [k for k in TINY if not k.startswith("dataset.render.occluders")]
    sc, _, video, gt = _render(tmp_path, dataset="rendered_large", base=base)
    assert sc.name == "large_000" and video.parent.name.startswith("large-")
    assert gt["props"].shape == (2, 6)  # boxes=0, pillars=0 (TINY): the two occluders of rendered_large


def _bvh_folder(tmp_path):
    from test_data_bvh_import import NAMINGS, make_bvh

    root = tmp_path / "bvh"
    root.mkdir()
    (root / "tiny_walk.bvh").write_text(make_bvh(NAMINGS["cmuconvert"], frames=45, speed_cm_s=120.0, seed=2))
    return root


def test_data_bvh_drives_the_rendered_people(tmp_path):
    import torch

    from glamr.data.sources import load_source

    root = _bvh_folder(tmp_path)
    extra = ["data=bvh", f"data.root={root}"]
    sc, _, _, gt = _render(tmp_path, *extra)
    cfg = compose("optimize", ["dataset=rendered", *TINY, *extra], output_dir=tmp_path)
    from glamr.body import build_body_model

    body = build_body_model(cfg.body)
    (clip,) = [m for v in load_source(cfg.data, body, progress=False).values() for m in v]
    assert sc.meta["motions"] == [clip.name]
    p = gt["people"][0]
    F = len(p["frames"])
    # the rendered person's pose is a window of the imported clip's, frame for frame
    offsets = [s for s in range(clip.num_frames - F + 1)
               if np.allclose(p["body_pose"], clip.body_pose[s:s + F], atol=1e-6)]
    assert len(offsets) == 1
    s = offsets[0]
    # the root moves as in the clip (placed: turned about z and moved on the ground, same speed and height)
    with torch.no_grad():
        jc = body(torch.as_tensor(clip.body_pose[s:s + F]), global_orient=torch.as_tensor(clip.root_orient[s:s + F]),
                  betas=torch.as_tensor(clip.betas),
                  transl=torch.as_tensor(clip.trans[s:s + F])).joints.double().numpy()
    speed = lambda j: np.linalg.norm(np.diff(j[:, 0, :2], axis=0), axis=-1) * 30.0  # noqa: E731
    np.testing.assert_allclose(speed(p["joints"]), speed(jc), atol=1e-3)
    assert 1.0 < speed(p["joints"]).mean() < 1.3  # the file walks at 1.2 m/s
    np.testing.assert_allclose(p["joints"][:, 0, 2], jc[:, 0, 2], atol=1e-4)
    # and the synthetic motion (no data=...) is another motion
    sc0, _, _, gt0 = _render(tmp_path / "synthetic")
    assert sc0.meta["motions"] != sc.meta["motions"] and not np.allclose(gt0["people"][0]["body_pose"], p["body_pose"])


def test_front_end_report_rows_focal_and_foot_height():
    from glamr.scenes.front_end import front_end_markdown

    fe = {"visible_frames": 10, "gt_people": 1, "people_found": 1, "tracks": 1, "false_tracks": 0,
          "identity_switches": 0, "detection_recall": 0.9, "frames_tracked": 0.8, "kp2d_error_px_median": 4.0,
          "depth_error_m_median": 0.3, "depth_ratio_median": 1.1, "camera_motion_path_ratio": 1.2,
          "focal": {"sequences_estimated": 2, "sequences": 3, "fov_deg_median": 52.0, "true_fov_deg_median": 60.0,
                    "focal_ratio_median": 1.17, "focal_ratio_range": [1.1, 1.25], "used": False},
          "scale": {"glamr": {"person_path_ratio": 1.5, "world_scale": 1.3, "camera_path_ratio": 1.2,
                              "foot_height_m": -0.04, "gt_foot_height_m": 0.03}}}
    md = front_end_markdown(fe)
    assert ("| focal estimate: fov (deg) est / true | 52.0 / 60.0 (median of 2 of 3 sequences; the render's K "
            "used) |") in md
    assert "| focal estimate: scale error est / true focal (depths and world scale) | 1.17 (1.10 - 1.25) |" in md
    assert "| glamr | 1.30 | 1.50 | 1.20 | -0.04 | 0.03 |" in md and "foot height (m)" in md


def test_world_scale_is_the_similarity_scale_and_ignores_jitter():
    from glamr.scenes.front_end import _path, _world_scale

    t = np.linspace(0.0, 1.0, 90)
    gt = np.stack([4.0 * t, 1.5 * np.sin(3.0 * t), np.full_like(t, 0.9)], -1)  # a 4 m curved walk
    c, s = np.cos(0.7), np.sin(0.7)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    est = 1.6 * gt @ R.T + np.array([3.0, -2.0, 0.1])  # the same walk in a world 1.6x too large, turned, moved
    assert abs(_world_scale(est, gt) - 1.6) < 1e-6
    # 0.3 m of per-frame noise (a monocular depth error): the path more than 3x longer, the scale unbiased
    jitter = np.random.default_rng(0).normal(0.0, 0.3, est.shape)
    assert abs(_world_scale(est + jitter, gt) - 1.6) < 0.1
    assert _path(est + jitter) / _path(gt) > 3.0 * 1.6
    est[:5] = np.nan  # frames without an estimate are left out
    assert abs(_world_scale(est, gt) - 1.6) < 1e-6


def test_front_end_report_gathers_the_focal_estimates(tmp_path):
    from types import SimpleNamespace

    from glamr.scenes.front_end import front_end_report

    def fe(ratio, fov):
        return {"gt_people": 1, "people_found": 1, "tracks": 1, "false_tracks": 0, "identity_switches": 0,
                "visible_frames": 10, "detection_recall": 1.0, "frames_tracked": 1.0, "kp2d_error_px_median": 3.0,
                "depth_error_m_median": 0.2, "depth_ratio_median": 1.0,
                "camera_motion": {"path_m": 2.0, "gt_path_m": 1.0},
                "focal": {"true_fov_deg": 60.0, "fov_deg": fov, "focal_ratio": ratio, "focal_px": None if ratio is None else 100.0 * ratio,
                          "used": False}}

    none = fe(None, None)  # nobody seen well enough: no estimate
    scenes = [SimpleNamespace(meta={"front_end": fe(0.8, 70.0)}), SimpleNamespace(meta={"front_end": fe(1.2, 52.0)}),
              SimpleNamespace(meta={"front_end": none})]
    rep = front_end_report(scenes, tmp_path, [])
    assert rep["focal"] == {"sequences_estimated": 2, "sequences": 3, "fov_deg_median": 61.0,
                            "true_fov_deg_median": 60.0, "focal_ratio_median": 1.0, "focal_ratio_range": [0.8, 1.2],
                            "used": False}
    assert rep["camera_motion_path_ratio"] == 2.0


@pytest.mark.parametrize("key,value", [("dataset.min_height_px", 100.0), ("dataset.border_margin_px", 16.0),
                                       ("dataset.camera.person_range", None), ("dataset.seed", 7)])
def test_the_video_cache_key_follows_the_scene_settings(tmp_path, key, value):
    # settings that change the generated people or camera paths must not reuse another split's videos
    from glamr.scenes.rendered import render_key

    def key_of(*extra):
        cfg = compose("optimize", ["dataset=rendered", *extra], output_dir=tmp_path)
        return render_key(cfg.dataset, cfg.body, cfg.get("data"))

    base = key_of()
    assert key_of() == base
    assert key_of(f"{key}={'null' if value is None else value}") != base


def test_the_video_cache_key_follows_the_generator_version(tmp_path, monkeypatch):
    import glamr.scenes.datasets as datasets
    from glamr.scenes.rendered import render_key

    cfg = compose("optimize", ["dataset=rendered"], output_dir=tmp_path)
    base = render_key(cfg.dataset, cfg.body, cfg.get("data"))
    monkeypatch.setattr(datasets, "GENERATOR_VERSION", datasets.GENERATOR_VERSION + 1)
    assert render_key(cfg.dataset, cfg.body, cfg.get("data")) != base
