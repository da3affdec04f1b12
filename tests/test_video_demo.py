"""``python demo.py video=...`` end to end: two people on a composited video, reruns, bad input.

Tiny untrained networks stand in for the trained ones: these tests check the pipeline, not quality.
"""
import json

import numpy as np
import pytest


pytest.importorskip("mediapipe")
pytest.importorskip("cv2")

CLIP = "videos/pexels-walking-dynamic-5738706.mp4"


@pytest.fixture(scope="module")
def two_person_video(tmp_path_factory, shared_data):
    """56 frames, 960x540: the walker of the real clip twice, side by side, 60 frames apart in time."""
    from glamr.video.frames import VideoWriter, iter_frames

    path = tmp_path_factory.mktemp("video") / "two_walkers.mp4"
    frames = []
    for i, f in enumerate(iter_frames(shared_data / CLIP)):
        if i >= 116:
            break
        frames.append(f[:, 240:720])
    with VideoWriter(path, 23.976) as w:
        for t in range(56):
            w.write(np.concatenate([frames[t], frames[t + 60]], axis=1))
    return path


def _overrides(tmp_path, ckpts, *extra):
    return [f"infiller_ckpt={ckpts[0]}", f"traj_pred_ckpt={ckpts[1]}", "train_missing=false", "optim=fast",
            f"out_dir={tmp_path / 'out'}", "progress=false", "export.draw=skeleton", *extra]  # meshes: test_video_mesh


def test_two_people_tracked_fitted_optimized_and_exported(tmp_path, tiny_ckpts, two_person_video):
    from glamr.data.bvh import parse_bvh
    from glamr.eval.results import load_result
    from glamr.scenes.record import load_scene
    from glamr.video.demo import run_video
    from glamr.video.frames import probe_video
    from glamr.video.track import load_tracks

    summary = run_video(two_person_video, _overrides(tmp_path, tiny_ckpts))
    out = tmp_path / "out"
    ts = load_tracks(out / "tracks.npz")
    assert len(ts.tracks) == 2
    centres = sorted(float(np.median((t.bbox[:, 0] + t.bbox[:, 2]) / 2)) for t in ts.tracks)
    assert centres[0] < 480 < centres[1]  # one walker on each half
    for t in ts.tracks:
        assert t.vis.mean() > 0.8 and len(t.frames) >= 50
    scene = load_scene(out / "scene.npz")
    assert scene.num_frames == 56 and len(scene.persons) == 2 and scene.fps == pytest.approx(23.976, rel=1e-3)
    for p in scene.persons:
        assert np.isfinite(p.est_trans).all() and (p.est_trans[p.vis, 2] > 1.0).all()
        assert (p.kp2d[p.vis, :, 2] > 0).sum(-1).min() >= 10
    res = load_result(out / "result.npz", scene)
    assert np.isfinite(res.T_w2c).all()
    for name in ("overlay.mp4", "world_view.png", "world_view.mp4", "scene.viser", "summary.json",
                 "bvh/person0.bvh", "bvh/person1.bvh"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert probe_video(out / "overlay.mp4").num_frames == 56
    assert parse_bvh(out / "bvh/person1.bvh").num_frames == len(scene.persons[1].frames)
    s = json.loads((out / "summary.json").read_text())
    assert s["people"] == 2 and s["reprojection_px"]["mean_px"] is not None
    assert summary["reprojection_px"]["count"] > 0
    assert len(s["world"]["people"]) == 2

    # a rerun reuses every saved stage; a changed pose setting redoes stage 2 and after, not stage 1
    again = run_video(two_person_video, _overrides(tmp_path, tiny_ckpts, "export.world_view_video=false",
                                                   "export.viser=false", "export.overlay=false"))
    assert set(again["seconds"]) == {"export", "total"}
    changed = run_video(two_person_video, _overrides(tmp_path, tiny_ckpts, "pose.iters=20", "export.bvh=false",
                                                     "export.world_view=false", "export.viser=false",
                                                     "export.overlay=false"))
    assert "track" not in changed["seconds"] and {"pose", "optimize"} <= set(changed["seconds"])

    # slow-motion footage: capture_fps sets the time base of the motion (stage 2 on), the overlay keeps the
    # stream's rate
    slow = run_video(two_person_video, _overrides(tmp_path, tiny_ckpts, "pose.iters=20", "capture_fps=59.94",
                                                  "export.world_view=false", "export.viser=false"))
    assert "track" not in slow["seconds"] and {"pose", "optimize"} <= set(slow["seconds"])
    assert slow["capture_fps"] == pytest.approx(59.94) and slow["fps"] == pytest.approx(23.976, rel=1e-3)
    assert load_scene(out / "scene.npz").fps == pytest.approx(59.94)
    assert probe_video(out / "overlay.mp4").fps == pytest.approx(23.976, rel=1e-3)
    assert parse_bvh(out / "bvh/person0.bvh").fps == pytest.approx(59.94, rel=1e-4)

    # bring your own estimates: the scene record of any estimator skips stages 1-2
    own = run_video(two_person_video, _overrides(tmp_path, tiny_ckpts, f"scene={out / 'scene.npz'}",
                                                 f"out_dir={tmp_path / 'own'}", "export.world_view_video=false",
                                                 "export.viser=false", "export.overlay=false"))
    assert own["people"] == 2 and (tmp_path / "own" / "result.npz").is_file()


def _run_demo(capsys, argv, tmp_path=None):
    from glamr.demo import main

    where = [f"paths.log_dir={tmp_path}", f"hydra.run.dir={tmp_path}/run"] if tmp_path else []
    with pytest.raises(SystemExit) as e:
        main([*argv, *where])
    err = capsys.readouterr().err.strip().splitlines()
    return e.value.code, err


def test_unreadable_file_is_one_line(tmp_path, capsys, tiny_ckpts):
    bad = tmp_path / "broken.mp4"
    bad.write_bytes(b"this is not a video" * 100)
    code, err = _run_demo(capsys, [f"video={bad}", *_overrides(tmp_path, tiny_ckpts)], tmp_path)
    assert code == 2 and len(err) == 1 and "broken.mp4" in err[0] and "not a readable video" in err[0]
    code, err = _run_demo(capsys, [f"video={tmp_path / 'missing.mp4'}", *_overrides(tmp_path, tiny_ckpts)], tmp_path)
    assert code == 2 and len(err) == 1 and "no such video file" in err[0]


@pytest.mark.parametrize("setting, words", [("fov_deg=0", "fov_deg=0"), ("fov_deg=180", "fov_deg=180"),
                                            ("focal=0", "focal=0"), ("focal=-5", "focal=-5"),
                                            ("export.draw=meshes", "export.draw='meshes'")])
def test_impossible_camera_or_drawing_settings_are_one_line(tmp_path, capsys, tiny_ckpts, setting, words):
    bad = tmp_path / "never_read.mp4"
    bad.write_bytes(b"not read: the settings are checked first")
    code, err = _run_demo(capsys, [f"video={bad}", *_overrides(tmp_path, tiny_ckpts), setting], tmp_path)
    assert code == 2 and len(err) == 1 and err[0].count(words) == 1 and "not a readable video" not in err[0]


def test_video_without_people_is_one_line(tmp_path, capsys, tiny_ckpts):
    from glamr.video.frames import VideoWriter

    path = tmp_path / "empty_road.mp4"
    g = np.random.default_rng(0)
    base = (np.linspace(60, 200, 320)[None, :, None] * np.ones((180, 1, 3))).astype(np.uint8)
    with VideoWriter(path, 25) as w:
        for t in range(52):
            w.write(np.clip(base + g.integers(0, 20, base.shape), 0, 255).astype(np.uint8))
    code, err = _run_demo(capsys, [f"video={path}", *_overrides(tmp_path, tiny_ckpts)], tmp_path)
    assert code == 2 and len(err) == 1 and "no person found" in err[0]


def test_clip_shorter_than_a_window_is_one_line(tmp_path, capsys, tiny_ckpts, shared_data):
    from glamr.video.frames import VideoWriter, iter_frames

    path = tmp_path / "short.mp4"
    with VideoWriter(path, 23.976) as w:
        for i, f in enumerate(iter_frames(shared_data / CLIP)):
            if i == 20:
                break
            w.write(f)
    code, err = _run_demo(capsys, [f"video={path}", *_overrides(tmp_path, tiny_ckpts)], tmp_path)
    assert code == 2 and len(err) == 1 and "shorter than one window" in err[0] and "20 frames" in err[0]


def test_bad_setting_is_one_line(tmp_path, capsys, tiny_ckpts, shared_data):
    code, err = _run_demo(capsys, [f"video={shared_data / CLIP}", "track.detect_evry=2"], tmp_path)
    assert code != 0 and "detect_evry" in err[0]  # Hydra's message naming the key
    code, err = _run_demo(capsys, [f"video={shared_data / CLIP}", "redo=everything",
                                   *_overrides(tmp_path, tiny_ckpts)], tmp_path)
    assert code == 2 and len(err) == 1 and "redo=everything" in err[0]
    code, err = _run_demo(capsys, [f"video={shared_data / CLIP}", "capture_fps=0",
                                   *_overrides(tmp_path, tiny_ckpts)], tmp_path)
    assert code == 2 and len(err) == 1 and "capture_fps=0" in err[0] and "positive frame rate" in err[0]


# ------------------------------------------------------------------------- several videos, literal names
WEIRD = "it's, [a]=ü${oc.env:HOME}"


@pytest.fixture(scope="module")
def video_folder(tmp_path_factory, shared_data):
    """A folder with one walker clip under an awkward name (56 frames, 480x540) and a broken file."""
    from glamr.video.frames import VideoWriter, iter_frames

    folder = tmp_path_factory.mktemp("videos")
    with VideoWriter(folder / f"{WEIRD}.mp4", 23.976) as w:
        for i, f in enumerate(iter_frames(shared_data / CLIP)):
            if i == 56:
                break
            w.write(f[:, 240:720])
    (folder / "broken.mp4").write_bytes(b"not a video" * 50)
    (folder / "notes.txt").write_text("not a video file type: left out")
    return folder


def _demo_cmd(tmp_path, ckpts, *args):
    import sys

    quiet = ["export.overlay=false", "export.world_view=false", "export.viser=false"]
    own = [o for o in _overrides(tmp_path, ckpts) if not o.startswith("out_dir=")]  # each video its own folder
    return [sys.executable, "demo.py", *args, *own, *quiet,
            f"paths.log_dir={tmp_path}", f"hydra.run.dir={tmp_path}/run", f"hydra.sweep.dir={tmp_path}/sweep"]


@pytest.fixture(scope="module")
def folder_run(tmp_path_factory, tiny_ckpts, video_folder):
    import subprocess

    from conftest import REPO

    tmp_path = tmp_path_factory.mktemp("folder_run")
    cmd = _demo_cmd(tmp_path, tiny_ckpts, f"videos={video_folder}")
    return tmp_path, subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)


def test_videos_folder_each_into_its_own_folder_a_failure_does_not_stop_the_rest(folder_run):
    tmp_path, r = folder_run
    out = tmp_path / "video" / WEIRD  # the name taken literally, ${...} not expanded
    assert (out / "result.npz").is_file() and (out / "bvh" / "person0.bvh").is_file(), r.stderr[-3000:]
    assert json.loads((out / "summary.json").read_text())["people"] == 1
    assert not (tmp_path / "video" / "notes").exists() and not (tmp_path / "video" / "broken" / "result.npz").exists()
    # broken.mp4 comes first (sorted) and fails; the other still runs; the run ends with exit 2 saying so
    assert r.returncode == 2 and "broken.mp4" in r.stderr and "not a readable video" in r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith("error: videos=") and "1 of 2 videos failed" in r.stderr
    # MediaPipe's native log lines stay off the console
    assert "W0000" not in r.stderr + r.stdout and "absl::InitializeLog" not in r.stderr
    assert "Traceback" not in r.stderr


def test_multirun_over_videos(tmp_path, tiny_ckpts, video_folder, folder_run):
    import shutil
    import subprocess

    from conftest import REPO
    from glamr.demo import hydra_literal  # under -m, other file names are quoted for Hydra

    # stages 1-2 from the scene record of this clip, so only the optimization runs per job
    scene = folder_run[0] / "video" / WEIRD / "scene.npz"
    shutil.copy(video_folder / f"{WEIRD}.mp4", tmp_path / "walker.mp4")
    cmd = _demo_cmd(tmp_path, tiny_ckpts, "-m", f"video={video_folder / 'broken.mp4'},{tmp_path / 'walker.mp4'}",
                    f"scene={hydra_literal(str(scene))}", "export.bvh=false")
    r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "broken.mp4" in r.stderr and "not a readable video" in r.stderr  # job 0 failed, job 1 still ran
    assert (tmp_path / "video" / "walker" / "result.npz").is_file()
    assert sorted(p.name for p in (tmp_path / "sweep").iterdir() if p.name.isdigit()) == ["0", "1"]
