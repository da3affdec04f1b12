"""AMASS source on generated AMASS-format files: splits, resampling, bad files, cache freshness."""
from __future__ import annotations

import os

import numpy as np
import pytest

from glamr.body import SkeletonBodyModel
from glamr.data.sources import LoadReport, load_source
from glamr.utils.errors import UserError


def write_amass(path, T=240, fps=120.0, seed=0, dims=156, fps_key="mocap_framerate", drop=None, nan_frames=()):
    """An AMASS-style SMPL-H file: smooth poses, a walk along x, z up."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) / fps
    poses = np.zeros((T, dims))
    poses[:, :3] = [np.pi / 2, 0, 0]  # stood up in the z-up world
    poses[:, 3:66] = 0.2 * np.sin(2 * np.pi * 1.0 * t[:, None] + rng.uniform(0, 6, 63))
    trans = np.stack([1.2 * t, np.zeros(T), np.full(T, 0.95)], 1)
    for f in nan_frames:
        poses[f, 5] = np.nan
    d = {"poses": poses, "trans": trans, "betas": rng.normal(0, 1, 16), fps_key: np.array(fps),
         "gender": np.array("female"), "dmpls": np.zeros((T, 8))}
    if drop:
        d.pop(drop)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, **d)
    return path


def make_root(root):
    write_amass(root / "CMU" / "01" / "01_01_poses.npz", seed=1)
    write_amass(root / "CMU" / "01" / "01_02_poses.npz", seed=2, fps_key="mocap_frame_rate", fps=60.0, T=120)
    write_amass(root / "KIT" / "3" / "walk_poses.npz", seed=3, dims=165, nan_frames=(100, 101))
    write_amass(root / "BMLrub" / "s1" / "a_poses.npz", seed=4, dims=72)
    write_amass(root / "Transitions_mocap" / "s" / "t_poses.npz", seed=5)
    write_amass(root / "SSM_synced" / "s" / "m_poses.npz", seed=6)
    write_amass(root / "HumanEva" / "S1" / "h_poses.npz", seed=7)
    np.savez(root / "CMU" / "01" / "shape.npz", betas=np.zeros(16), gender="male")  # AMASS's per-subject file
    (root / "CMU" / "01" / "corrupt_poses.npz").write_bytes(b"PK\x03\x04 this is not a zip archive")
    write_amass(root / "CMU" / "01" / "nofps_poses.npz", seed=8, drop="mocap_framerate")
    write_amass(root / "CMU" / "01" / "notrans_poses.npz", seed=9, drop="trans")
    return root


@pytest.fixture
def amass_root(tmp_path):
    return make_root(tmp_path / "amass")


def test_amass_splits_resampling_and_bad_files(amass_root, caplog):
    body = SkeletonBodyModel()
    report = LoadReport()
    with caplog.at_level("WARNING"):
        splits = load_source({"source": "amass", "root": str(amass_root), "val_fraction": 0.0}, body, report,
                             progress=False)
    msgs = [r.getMessage() for r in caplog.records if r.getMessage().endswith("; skipped")]
    assert len(msgs) == 3
    # one warning per bad file, naming file and key
    assert len(report.skipped) == 3 and report.files == 10
    assert any("corrupt_poses.npz" in m and "not a readable" in m for m in msgs)
    assert any("nofps_poses.npz" in m and "'mocap_framerate'" in m for m in msgs)
    assert any("notrans_poses.npz" in m and "'trans'" in m for m in msgs)
    assert not any("shape.npz" in m for m in msgs)
    test_names = sorted(s.name.split("/")[0] for s in splits["test"])
    assert test_names == ["HumanEva", "SSM_synced", "Transitions_mocap"]
    train = {s.name: s for s in splits["train"]}
    assert {n.split("/")[0] for n in train} == {"CMU", "KIT", "BMLrub"}
    # NaN frames split a sequence into clean pieces; nothing non-finite remains
    assert sum(n.startswith("KIT") for n in train) == 2
    for s in splits["train"] + splits["test"]:
        assert s.fps == 30.0 and s.source == "amass"
        assert np.isfinite(s.body_pose).all() and np.isfinite(s.trans).all()
        assert s.body_pose.shape[1:] == (23, 3) and (s.body_pose[:, 21:] == 0).all() or s.meta["pose_dims"] == 72
    s = train["CMU/01/01_01_poses"]
    assert s.num_frames == 60 and s.gender == "female" and s.betas.shape == (16,)  # 2 s at 120 fps -> 30 fps
    assert train["CMU/01/01_02_poses"].num_frames == 60  # 60 fps via mocap_frame_rate
    np.testing.assert_allclose(np.diff(s.trans[:, 0]) * 30, 1.2, atol=1e-4)  # linear translation


def test_slerp_resampling_matches_rotation_midpoints(tmp_path):
    from glamr.data.amass import read_amass_npz

    p = write_amass(tmp_path / "A" / "x_poses.npz", T=61, fps=60.0)
    seq = read_amass_npz(p, "x", 30.0)[0]
    raw = np.load(p)["poses"]
    assert seq.num_frames == 31
    np.testing.assert_allclose(seq.body_pose[5].reshape(-1)[:63], raw[10, 3:66], atol=1e-5)  # 30 fps frame 5 = 60 fps frame 10


def test_no_valid_sequence_is_a_clear_error(tmp_path, caplog):
    root = tmp_path / "bad"
    (root / "X").mkdir(parents=True)
    (root / "X" / "a_poses.npz").write_bytes(b"garbage")
    with caplog.at_level("WARNING"), pytest.raises(UserError, match=r"no usable motion sequence .*1 skipped; "
                                                                     r"first: .*a_poses.npz: not a readable"):
        load_source({"source": "amass", "root": str(root)}, SkeletonBodyModel(), progress=False)
    assert [r.getMessage() for r in caplog.records].count(f"{root / 'X' / 'a_poses.npz'}: not a readable "
                                                           f"AMASS .npz") <= 1 and "a_poses.npz" in caplog.text
    with pytest.raises(UserError, match=r"data.root=.*https://amass.is.tue.mpg.de/"):
        load_source({"source": "amass", "root": str(tmp_path / "missing")}, SkeletonBodyModel(), progress=False)


def test_prepare_cli_amass_cache_skip_and_rebuild(amass_root, cfg_factory, capsys, caplog):
    from glamr.data.cache import load_split
    from glamr.data.prepare import run

    cfg = cfg_factory("prepare", ["data=amass", f"data.root={amass_root}"])
    with caplog.at_level("WARNING"):
        folder = run(cfg)
    assert caplog.text.count("skipped") >= 3
    out = capsys.readouterr().out
    assert "3 file(s) skipped" in out
    test = load_split(f"{folder}/test.npz")
    assert test.num_sequences == 3 and test.joints.shape == (test.num_frames, 24, 3)
    mtime = os.stat(f"{folder}/train.npz").st_mtime_ns
    run(cfg)  # up to date: nothing rewritten
    assert os.stat(f"{folder}/train.npz").st_mtime_ns == mtime
    # a source file changes -> rebuilt
    write_amass(amass_root / "CMU" / "01" / "01_01_poses.npz", seed=11, T=360)
    run(cfg)
    assert os.stat(f"{folder}/train.npz").st_mtime_ns != mtime
    train = load_split(f"{folder}/train.npz")
    assert 90 in train.lengths.tolist()
