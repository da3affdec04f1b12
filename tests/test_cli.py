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
