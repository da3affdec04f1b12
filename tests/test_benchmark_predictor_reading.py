"""benchmarks/predictor_reading.py: the visible runs, the walking angle to the optical axis, and a run on a tiny
synthetic split."""
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from predictor_reading import _longest_run, _walk_angle, main  # noqa: E402


def test_longest_run_is_the_longest_stretch_of_visible_frames():
    vis = np.array([1, 1, 0, 1, 1, 1, 0, 0, 1], bool)
    assert _longest_run(vis) == (3, 6)
    assert _longest_run(np.ones(5, bool)) == (0, 5)
    assert _longest_run(np.zeros(4, bool)) == (0, 0)


def test_walk_angle_is_zero_along_the_optical_axis_and_ninety_across():
    F = 30
    T_c2w = np.tile(np.eye(4), (F, 1, 1))
    T_c2w[:, :3, :3] = [[1, 0, 0], [0, 0, 1], [0, -1, 0]]  # camera z (optical axis) along world +y, level
    T_w2c = np.linalg.inv(T_c2w)
    t = np.arange(F) * 0.04
    along = np.stack([np.zeros(F), t, np.zeros(F)], -1)
    across = np.stack([t, np.zeros(F), np.zeros(F)], -1)
    frames = np.arange(F)
    assert _walk_angle(along, frames, T_w2c) == pytest.approx(0.0, abs=1e-3)
    assert _walk_angle(-along, frames, T_w2c) == pytest.approx(0.0, abs=1e-3)  # towards the camera
    assert _walk_angle(across, frames, T_w2c) == pytest.approx(90.0, abs=1e-3)


def test_a_tiny_split_reads_every_walker_and_a_bad_checkpoint_is_one_line(tiny_ckpts, tmp_path, capsys):
    _, traj = tiny_ckpts
    out = main([f"--traj-pred=tiny={traj}", "--min-frames=30", "dataset.num_sequences=1", "dataset.seconds=[4.0,4.0]",
                f"paths.cache_dir={tmp_path}"])
    text = capsys.readouterr().out
    assert out["people"] >= 1 and "| test_000 |" in text
    assert 0.5 < out["hip_swing_mean"] < 1.5  # the simulated estimator's poses swing about as the true ones
    assert np.isfinite(out["tiny"]["est_over_true"]) and np.isfinite(out["tiny"]["gt_over_true"])
    wider = main([f"--traj-pred=tiny={traj}", "--min-frames=30", "--undamp=0.45", "dataset.num_sequences=1",
                  "dataset.seconds=[4.0,4.0]", f"paths.cache_dir={tmp_path}"])
    assert wider["people"] == out["people"] and wider["hip_swing_mean"] > out["hip_swing_mean"]  # swing given back
    from glamr.utils.errors import UserError

    with pytest.raises(UserError, match="no such checkpoint"):
        main([f"--traj-pred=x={tmp_path / 'missing.ckpt'}"])
    with pytest.raises(UserError, match="LABEL=CKPT"):
        main([f"--traj-pred={traj}"])
