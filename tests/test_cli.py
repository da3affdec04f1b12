"""Entry points from the command line: composed config, misspelt keys, missing files (one line, exit 2)."""
import subprocess
import sys

from conftest import REPO


def run(*args, tmp_path):
    return subprocess.run([sys.executable, *args, f"paths.log_dir={tmp_path}", f"paths.cache_dir={tmp_path}/c"],
                          cwd=REPO, capture_output=True, text=True, timeout=180)


def test_train_prints_composed_config(tmp_path):
    r = subprocess.run([sys.executable, "train.py", "--cfg", "job"], cwd=REPO, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0
    assert "_target_: glamr.models.infiller.InfillerModule" in r.stdout and "d_model: 256" in r.stdout


def test_misspelt_override_names_the_key(tmp_path):
    r = run("train.py", "model.net.d_modle=64", tmp_path=tmp_path)
    assert r.returncode != 0 and "d_modle" in r.stderr and "InfillerNetConfig" in r.stderr
    r = run("train.py", "model.net.d_model=abc", tmp_path=tmp_path)
    assert r.returncode != 0 and "model.net.d_model" in r.stderr


def test_missing_smpl_files_one_line_exit_2(tmp_path):
    r = run("train.py", "body=smpl", f"body.model_path={tmp_path}/smpl", tmp_path=tmp_path)
    assert r.returncode == 2
    err = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(err) == 1 and "body.model_path" in err[0] and "smpl.is.tue.mpg.de" in err[0]
    assert "Traceback" not in r.stderr


# ------------------------------------------------------------------------------------------------ demo.py
def test_demo_is_a_hydra_app_help_and_cfg_do_not_train(tmp_path):
    r = run("demo.py", "--help", tmp_path=tmp_path)
    assert r.returncode == 0 and "== Config ==" in r.stdout and "videos: null" in r.stdout
    assert "==> 1/3" not in r.stdout and not (tmp_path / "train").exists()
    r = run("demo.py", "--cfg", "job", "quick=true", "fov_deg=45", tmp_path=tmp_path)
    assert r.returncode == 0 and "quick: true" in r.stdout and "fov_deg: 45" in r.stdout and "==> 1/3" not in r.stdout
    r = run("demo.py", "vidoe=clip.mp4", tmp_path=tmp_path)
    assert r.returncode != 0 and "vidoe" in r.stderr and "==> 1/3" not in r.stdout


def test_help_does_not_offer_schema_nodes(tmp_path):
    r = run("optimize.py", "--help", tmp_path=tmp_path)
    assert r.returncode == 0
    listing = r.stdout.split("== Configuration groups ==", 1)[1].split("== Config ==", 1)[0]
    groups = dict(ln.split(": ", 1) for ln in listing.splitlines() if ": " in ln)
    # every config file of the group is offered, the schema nodes registered beside them are not
    for group in ("body", "dataset"):
        files = sorted(p.stem for p in (REPO / "conf" / group).glob("*.yaml"))
        assert groups[group].split(", ") == files, (group, groups[group])
    assert "_schema" not in r.stdout


def test_demo_empty_video_is_one_line_and_runs_nothing(tmp_path):
    r = run("demo.py", "video=", tmp_path=tmp_path)
    err = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(err) == 1 and "video= is empty" in err[0]
    assert "==> 1/3" not in r.stdout and not (tmp_path / "demo" / "results").exists()


def test_demo_takes_video_names_literally(tmp_path, monkeypatch):
    from pathlib import Path

    from glamr.config import compose
    from glamr.demo import literal_file_args
    from glamr.video.demo import video_out_dir

    monkeypatch.setenv("GLAMR_TEST_SECRET", "expanded")
    for name in ("it's, [a]=ü.mp4", "x${oc.env:GLAMR_TEST_SECRET}.mp4", "back\\slash\\${y}.mp4", "名前 (1).mov",
                 "a,b.mp4", "end\\"):
        cfg = compose("demo", literal_file_args([f"video={tmp_path}/{name}", f"paths.log_dir={tmp_path}"]))
        assert cfg.video == f"{tmp_path}/{name}"
        assert video_out_dir(cfg, Path(cfg.video)) == tmp_path / "video" / Path(name).stem
    # under -m the comma is Hydra's sweep separator, as documented
    assert literal_file_args(["-m", "video=a.mp4,b.mp4"]) == ["-m", "video=a.mp4,b.mp4"]


def test_demo_multirun_one_failed_video_does_not_stop_the_others(tmp_path):
    r = run("demo.py", "-m", f"video={tmp_path}/first.mp4,{tmp_path}/second.mp4", f"hydra.sweep.dir={tmp_path}/sw",
            tmp_path=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "first.mp4: no such video file" in r.stderr and "second.mp4: no such video file" in r.stderr


def test_readme_http_server_listens_on_localhost_only():
    text = (REPO / "README.md").read_text()
    uses = [ln for ln in text.splitlines() if "http.server" in ln]
    assert uses and all("--bind 127.0.0.1" in ln for ln in uses)


def test_demo_synthetic_chain_commands_follow_the_config(tmp_path, monkeypatch, capsys):
    """What `make demo` runs, step by step, from conf/demo.yaml's synthetic-chain keys (the steps are
    recorded here instead of run: each is a full training / optimization)."""
    import glamr.demo as demo
    from glamr.config import compose

    cmds = []
    monkeypatch.setattr(demo, "_run", lambda cmd, what: cmds.append(cmd[1:]))
    ckpt = tmp_path / "ck"
    demo.synthetic_chain(compose("demo", [f"ckpt_dir={ckpt}", "quick=true", "scenes=3"]))
    assert [c[:3] for c in cmds] == [["-m", "glamr.train", "model=infiller"], ["-m", "glamr.train", "model=traj_pred"],
                                     ["-m", "glamr.optimize", f"infiller_ckpt={ckpt}/infiller.ckpt"]]
    assert "trainer.max_epochs=1" in cmds[0] and f"export_ckpt={ckpt}/traj_pred.ckpt" in cmds[1]
    assert {"dataset.num_sequences=3", "optim=fast", "results_dir=outputs/demo/results", "overwrite=true"} <= set(
        cmds[2])
    assert "outputs/demo/results/metrics.md" in capsys.readouterr().out
    # make demo's defaults: 6 scenes, full schedule; trained networks in ckpt_dir are reused unless retrain
    ckpt.mkdir()
    (ckpt / "infiller.ckpt").write_bytes(b"x")
    (ckpt / "traj_pred.ckpt").write_bytes(b"x")
    cmds.clear()
    demo.synthetic_chain(compose("demo", [f"ckpt_dir={ckpt}", f"paths.log_dir={tmp_path}/logs"]))
    assert len(cmds) == 1 and "dataset.num_sequences=6" in cmds[0] and "optim=fast" not in cmds[0]
    assert f"results_dir={tmp_path}/logs/demo/results" in cmds[0] and f"paths.log_dir={tmp_path}/logs" in cmds[0]
    cmds.clear()
    demo.synthetic_chain(compose("demo", [f"ckpt_dir={ckpt}", "retrain=true"]))
    assert len(cmds) == 3
