"""Outputs: file modes, unwritable destinations (one line, exit 2, nothing half-written), safe result file
names from scene names, claims that split concurrent runs on one results folder, one metrics location."""
from __future__ import annotations

import dataclasses
import errno
import json
import os
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import REPO, compose


# ------------------------------------------------------------------------------------------------ modes
@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_written_files_get_the_umask_mode(tmp_path, umask, mode):
    from glamr.eval.results import ResultRecord, save_result
    from glamr.utils.io import write_json_atomic

    old = os.umask(umask)
    try:
        res = ResultRecord(T_w2c=np.tile(np.eye(4, dtype=np.float32), (3, 1, 1)),
                           joints=np.zeros((1, 3, 24, 3), np.float32), root_orient=np.zeros((1, 3, 3), np.float32),
                           trans=np.zeros((1, 3, 3), np.float32))
        p = save_result(tmp_path / "glamr" / "seq.npz", res)
        j = write_json_atomic(tmp_path / "summary.json", {"a": 1})
    finally:
        os.umask(old)
    assert (p.stat().st_mode & 0o777) == mode and (j.stat().st_mode & 0o777) == mode


# ------------------------------------------------------------------------------------------- safe names
def test_safe_name_keeps_plain_names_and_confines_the_rest(tmp_path):
    from glamr.utils.io import check_safe_name, safe_name

    for plain in ("syn_000", "downtown_walking_00", "S9_Walking.1", "a+b-c"):
        assert safe_name(plain) == plain
    seen = set()
    for bad in ("../../x", "..", ".", "", "a/b", "a\\b", "/etc/passwd", ".hidden", "-rf", "ü名前", "x" * 300,
                "a b", "../../x "):
        s = safe_name(bad)
        assert s not in seen
        seen.add(s)
        assert check_safe_name(tmp_path, s).parent == tmp_path
        assert "/" not in s and "\\" not in s and not s.startswith((".", "-")) and len(s) <= 120
    assert safe_name("../../x") != safe_name("x") and safe_name("../../x") == safe_name("../../x")
    with pytest.raises(ValueError):
        check_safe_name(tmp_path, "../x")


@pytest.fixture(scope="module")
def scenes_and_cfg(tmp_path_factory):
    from glamr.scenes.datasets import load_dataset

    tmp = tmp_path_factory.mktemp("scenes")
    cfg = compose("optimize", ["dataset.num_sequences=2", "dataset.seconds=[3.0,4.0]", "dataset.people=[1,1]",
                               "run=[cam_only]", "progress=false", "optim=fast"], output_dir=tmp)
    return load_dataset(cfg.dataset, cfg.body, None), tmp


def _optimize_cfg(tmp_path, cache, extra=()):
    return compose("optimize", ["dataset.num_sequences=2", "dataset.seconds=[3.0,4.0]", "dataset.people=[1,1]",
                                "run=[cam_only]", "progress=false", "optim=fast", f"paths.cache_dir={cache}/cache",
                                f"paths.log_dir={tmp_path}", f"paths.output_dir={tmp_path}", f"results_dir={tmp_path}/a/results",
                                *extra])


def test_scene_name_cannot_leave_the_results_folder(tmp_path, scenes_and_cfg, monkeypatch):
    import glamr.scenes.datasets as datasets
    from glamr.eval.results import load_result
    from glamr.optimize import optimize
    from glamr.utils.io import safe_name

    scenes, cache = scenes_and_cfg
    evil = [dataclasses.replace(scenes[0], name="../../x"), dataclasses.replace(scenes[1], name="../cam_only/y")]
    monkeypatch.setattr(datasets, "load_dataset", lambda *a, **k: list(evil))
    summary = optimize(_optimize_cfg(tmp_path, cache))
    results = tmp_path / "a" / "results"
    assert summary["optimized"] == 2
    written = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*.npz"))
    assert written == sorted((results / "cam_only" / f"{safe_name(n)}.npz").relative_to(tmp_path)
                             for n in ("../../x", "../cam_only/y"))
    assert not (tmp_path / "x.npz").exists() and not (results / "y.npz").exists()
    for path, sc in zip(written, sorted(evil, key=lambda s: safe_name(s.name))):
        assert load_result(tmp_path / path, sc).num_frames == sc.num_frames
    # the evaluation finds the results under the same safe names
    assert summary["report"]["methods"]["cam_only"]["summary"]["G-MPJPE"] is not None


def test_two_scenes_sharing_a_file_name_is_one_line(tmp_path, scenes_and_cfg, monkeypatch, capsys):
    import glamr.scenes.datasets as datasets
    from glamr.optimize import run

    scenes, cache = scenes_and_cfg
    twins = [dataclasses.replace(scenes[0], name="same"), dataclasses.replace(scenes[1], name="same")]
    monkeypatch.setattr(datasets, "load_dataset", lambda *a, **k: list(twins))
    with pytest.raises(SystemExit) as e:
        run(_optimize_cfg(tmp_path, cache))
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and len(err) == 1 and "'same'" in err[0] and "same.npz" in err[0]
    assert not list(tmp_path.rglob("*.npz"))


# -------------------------------------------------------------------------------- metrics: one location
def test_optimize_writes_metrics_into_its_results_folder(tmp_path, scenes_and_cfg):
    from glamr.optimize import optimize

    _, cache = scenes_and_cfg
    a = optimize(_optimize_cfg(tmp_path, cache))
    b = optimize(_optimize_cfg(tmp_path, cache, ["dataset.seed=7", f"results_dir={tmp_path}/a/other"]))
    assert a["report"] and b["report"]
    ma = json.loads((tmp_path / "a" / "results" / "metrics.json").read_text())
    mb = json.loads((tmp_path / "a" / "other" / "metrics.json").read_text())
    assert not (tmp_path / "a" / "metrics.md").exists()  # two runs sharing a parent keep their own metrics
    assert ma["methods"]["cam_only"]["summary"] != mb["methods"]["cam_only"]["summary"]


# ------------------------------------------------------------------------------------------------ claims
def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_claims_split_concurrent_runs_and_free_dead_ones(tmp_path, scenes_and_cfg):
    from glamr.optimize import optimize

    scenes, cache = scenes_and_cfg
    names = sorted(sc.name for sc in scenes)
    folder = tmp_path / "a" / "results" / "cam_only"
    folder.mkdir(parents=True)
    host = socket.gethostname()
    # a live run (this process, another run's token) holds the first sequence; a killed one held the second
    (folder / f".{names[0]}.claim").write_text(json.dumps({"host": host, "pid": os.getpid(), "token": "other"}))
    (folder / f".{names[1]}.claim").write_text(json.dumps({"host": host, "pid": _dead_pid(), "token": "dead"}))
    partial = folder / f".{names[1]}.npz.k1lled.npz"  # the killed run's unfinished atomic write
    partial.write_bytes(b"PK\x03\x04")
    others = folder / f".{names[0]}.npz.w0rking.npz"  # the live run's write in progress
    others.write_bytes(b"PK\x03\x04")
    s1 = optimize(_optimize_cfg(tmp_path, cache))
    assert (s1["optimized"], s1["claimed_by_other_runs"]) == (1, 1)
    assert not (folder / f"{names[0]}.npz").exists() and (folder / f"{names[1]}.npz").is_file()
    assert not (folder / f".{names[1]}.claim").exists()  # released once written
    assert not partial.exists() and others.exists()  # the taken-over claim's leftovers go, a live run's stay
    others.unlink()
    assert (folder / f".{names[0]}.claim").exists()  # another run's claim is left alone

    # a claim from another host is honoured until it is older than claim_stale_s
    (folder / f".{names[0]}.claim").write_text(json.dumps({"host": "elsewhere", "pid": 1, "token": "x"}))
    assert optimize(_optimize_cfg(tmp_path, cache))["claimed_by_other_runs"] == 1
    old = time.time() - 120
    os.utime(folder / f".{names[0]}.claim", (old, old))
    s3 = optimize(_optimize_cfg(tmp_path, cache, ["claim_stale_s=60"]))
    assert (s3["optimized"], s3["skipped"], s3["claimed_by_other_runs"]) == (1, 1, 0)
    assert sorted(p.name for p in folder.iterdir()) == sorted(f"{n}.npz" for n in names)

    # the shard summary keeps every run's pairs, not only the last writer's
    runs = json.loads((tmp_path / "a" / "results" / "run.shard0.json").read_text())["runs"]
    assert set(runs) == {f"cam_only/{n}" for n in names}


def test_killed_run_is_resumed_without_loss(tmp_path, scenes_and_cfg):
    """kill -9 in the middle of the second sequence: its claim stays behind, the rerun takes it over."""
    _, cache = scenes_and_cfg
    results = tmp_path / "a" / "results"
    cmd = [sys.executable, "optimize.py", "dataset.num_sequences=2", "dataset.seconds=[3.0,4.0]",
           "dataset.people=[1,1]", "run=[cam_only]", "progress=false", "optim=fast", "evaluate=false",
           f"paths.cache_dir={cache}/cache", f"paths.log_dir={tmp_path}", f"results_dir={results}"]
    p = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 150
    while time.time() < deadline and not list((results / "cam_only").glob(".*.claim")):
        time.sleep(0.05)
    p.kill()
    p.wait()
    r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr[-2000:]
    assert len(list((results / "cam_only").glob("*.npz"))) == 2
    assert not list((results / "cam_only").glob(".*"))


def test_terminated_run_releases_its_claim(tmp_path, scenes_and_cfg):
    """SIGTERM (a scheduler's time limit) releases the claim, so a rerun on another host need not wait."""
    import signal

    _, cache = scenes_and_cfg
    results = tmp_path / "a" / "results"
    cmd = [sys.executable, "optimize.py", "dataset.num_sequences=2", "dataset.seconds=[3.0,4.0]",
           "dataset.people=[1,1]", "run=[cam_only]", "progress=false", "optim=fast", "evaluate=false",
           f"paths.cache_dir={cache}/cache", f"paths.log_dir={tmp_path}", f"results_dir={results}"]
    p = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 150
    while time.time() < deadline and not list((results / "cam_only").glob(".*.claim")):
        time.sleep(0.05)
    assert list((results / "cam_only").glob(".*.claim"))
    p.send_signal(signal.SIGTERM)
    assert p.wait(timeout=60) != 0
    assert not list((results / "cam_only").glob(".*.claim"))


# -------------------------------------------------------------------------------- unwritable outputs
@pytest.fixture(scope="module")
def results_folder(tmp_path_factory):
    from glamr.eval.results import result_from_scene, save_result
    from glamr.scenes.datasets import load_dataset

    tmp = tmp_path_factory.mktemp("res")
    cfg = compose("evaluate", ["dataset.num_sequences=1", "dataset.seconds=[3.0,3.0]", "dataset.people=[1,1]",
                               f"results={tmp}/results"], output_dir=tmp)
    for sc in load_dataset(cfg.dataset, cfg.body, None):
        save_result(tmp / "results" / "perfect" / f"{sc.name}.npz", result_from_scene(sc))
    return tmp


def _evaluate(capsys, tmp, *extra):
    from glamr.evaluate import run

    cfg = compose("evaluate", ["dataset.num_sequences=1", "dataset.seconds=[3.0,3.0]", "dataset.people=[1,1]",
                               f"results={tmp}/results", *extra], output_dir=tmp)
    with pytest.raises(SystemExit) as e:
        run(cfg)
    return e.value.code, capsys.readouterr().err.strip().splitlines()


def test_evaluate_output_is_a_file(results_folder, capsys):
    (results_folder / "afile").write_text("x")
    code, err = _evaluate(capsys, results_folder, f"output={results_folder}/afile")
    assert code == 2 and len(err) == 1 and "afile" in err[0] and "output=" in err[0]
    code, err = _evaluate(capsys, results_folder, f"output={results_folder}/afile/sub")
    assert code == 2 and len(err) == 1 and "afile" in err[0] and "output=" in err[0]


@pytest.mark.parametrize("err_no, words", [(errno.EROFS, "read-only"), (errno.EACCES, "permission denied")])
def test_evaluate_read_only_output_folder(results_folder, capsys, monkeypatch, err_no, words):
    import tempfile

    import glamr.utils.io as gio

    def refuse(*a, **k):  # what a read-only folder answers (the tests run as root, who may write anyway)
        raise OSError(err_no, os.strerror(err_no))

    monkeypatch.setattr(gio.tempfile, "mkstemp", refuse)
    code, err = _evaluate(capsys, results_folder, f"output={results_folder}/ro")
    monkeypatch.setattr(gio.tempfile, "mkstemp", tempfile.mkstemp.__wrapped__ if hasattr(
        tempfile.mkstemp, "__wrapped__") else tempfile.mkstemp)
    assert code == 2 and len(err) == 1 and words in err[0] and "output=" in err[0] and "/ro" in err[0]


def test_evaluate_full_disk_leaves_nothing_half_written(results_folder, capsys, monkeypatch):
    import glamr.utils.io as gio

    out = results_folder / "full"
    out.mkdir()
    (out / "metrics.md").write_text("previous\n")
    real_fsync = os.fsync
    calls = []

    def full(fd):  # the first file's data does not fit on the disk
        calls.append(fd)
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(gio.os, "fsync", full)
    code, err = _evaluate(capsys, results_folder, f"output={out}")
    monkeypatch.setattr(gio.os, "fsync", real_fsync)
    assert calls and code == 2 and len(err) == 1 and "disk is full" in err[0] and "metrics.md" in err[0]
    assert sorted(p.name for p in out.iterdir()) == ["metrics.md"]  # no temporary file left
    assert (out / "metrics.md").read_text() == "previous\n"


def test_evaluate_without_results_is_one_line(tmp_path):
    r = subprocess.run([sys.executable, "evaluate.py", f"paths.log_dir={tmp_path}", f"hydra.run.dir={tmp_path}/h"],
                       cwd=REPO, capture_output=True, text=True, timeout=120)
    err = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(err) == 1 and "results=" in err[0] and "Traceback" not in r.stderr


def test_optimize_results_dir_that_is_a_file_is_one_line(tmp_path):
    (tmp_path / "taken").write_text("x")
    r = subprocess.run([sys.executable, "optimize.py", f"results_dir={tmp_path}/taken", "run=[cam_only]",
                        f"paths.log_dir={tmp_path}", f"hydra.run.dir={tmp_path}/h"],
                       cwd=REPO, capture_output=True, text=True, timeout=120)
    err = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(err) == 1 and "taken" in err[0] and "results_dir=" in err[0]
    assert (tmp_path / "taken").read_text() == "x"


def test_scene_cache_keeps_names_from_data_inside_its_folder(tmp_path, scenes_and_cfg, monkeypatch):
    import glamr.scenes.datasets as datasets
    from glamr.utils.io import safe_name

    scenes, _ = scenes_and_cfg
    evil = [dataclasses.replace(scenes[0], name="../../escaped")]
    monkeypatch.setattr(datasets, "_build", lambda *a, **k: list(evil))
    cfg = compose("optimize", ["dataset.num_sequences=1", f"paths.cache_dir={tmp_path}/cache"], output_dir=tmp_path)
    folder = datasets.prepare_scenes(cfg.dataset, cfg.body, None)
    assert sorted(p.name for p in folder.glob("*.npz")) == [f"{safe_name('../../escaped')}.npz"]
    assert not list(tmp_path.rglob("escaped.npz"))
    assert [sc.name for sc in datasets.load_dataset(cfg.dataset, cfg.body, None)] == ["../../escaped"]


@pytest.mark.parametrize("dataset", ["3dpw", "dynamic_h36m"])
def test_a_missing_dataset_folder_is_named_before_any_network_is_loaded(tmp_path, dataset):
    from glamr.optimize import optimize
    from glamr.utils.errors import MissingFileError

    cfg = compose("optimize", [f"dataset={dataset}", f"dataset.root={tmp_path}/nowhere",
                               f"infiller_ckpt={tmp_path}/none.ckpt", f"traj_pred_ckpt={tmp_path}/none.ckpt",
                               f"paths.cache_dir={tmp_path}/cache"], output_dir=tmp_path)
    with pytest.raises(MissingFileError) as e:
        optimize(cfg)
    assert e.value.key == "dataset.root" and "nowhere" in str(e.value)
