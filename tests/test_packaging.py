"""A non-editable install: a wheel built from the checkout carries the configs and the entry points, and
runs from a folder outside the checkout."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile

import pytest

from conftest import REPO


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"  # a copy, so the build leaves nothing in the checkout
    src.mkdir()
    for name in ("pyproject.toml", "setup.py", "README.md"):
        shutil.copy(REPO / name, src / name)
    shutil.copytree(REPO / "conf", src / "conf")
    shutil.copytree(REPO / "src", src / "src", ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    r = subprocess.run([*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", str(tmp / "dist"), str(src)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    wheel = next((tmp / "dist").glob("glamr-*.whl"))
    target = tmp / "target"
    r = subprocess.run([*pip, "install", "--no-deps", "--target", str(target), str(wheel)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    return wheel, target


def _env(target):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "GLAMR_CONFIG_DIR")}
    env["PYTHONPATH"] = str(target)
    return env


def test_wheel_carries_every_config(installed):
    wheel, _ = installed
    names = set(zipfile.ZipFile(wheel).namelist())
    wanted = {f"glamr/_conf/{p.relative_to(REPO / 'conf').as_posix()}" for p in (REPO / "conf").rglob("*.yaml")}
    assert wanted and wanted <= names
    scripts = zipfile.ZipFile(wheel).read(next(n for n in names if n.endswith("entry_points.txt"))).decode()
    for s in ("glamr-train", "glamr-optimize", "glamr-evaluate", "glamr-demo"):
        assert f"{s} = " in scripts


def test_installed_package_runs_outside_the_checkout(installed, tmp_path):
    _, target = installed
    env = _env(target)
    r = subprocess.run([sys.executable, "-c", "import glamr, glamr.config as c; print(glamr.__file__); "
                        "print(c.config_dir())"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
    here, conf = r.stdout.split()
    assert here.startswith(str(target)) and conf == str(target / "glamr" / "_conf")
    r = subprocess.run([str(target / "bin" / "glamr-train"), "--cfg", "job"], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "_target_: glamr.models.infiller.InfillerModule" in r.stdout
    for module, key in (("glamr.evaluate", "task_name: evaluate"), ("glamr.demo", "task_name: demo")):
        r = subprocess.run([sys.executable, "-m", module, "--cfg", "job"], cwd=tmp_path, env=env,
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 0 and key in r.stdout, r.stderr[-2000:]
    assert not (tmp_path / "outputs").exists()


def test_editable_build_maps_the_configs_to_the_checkout_folder(tmp_path):
    """``pip install -e .`` keeps working: its wheel maps ``glamr._conf`` onto conf/ (edits are live)."""
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "setup.py", "README.md"):
        shutil.copy(REPO / name, src / name)
    shutil.copytree(REPO / "conf", src / "conf")
    shutil.copytree(REPO / "src", src / "src", ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    code = ("import sys; from setuptools import build_meta as b; "
            f"print(b.build_editable({str(tmp_path / 'ed')!r}))")
    (tmp_path / "ed").mkdir()
    r = subprocess.run([sys.executable, "-c", code], cwd=src, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    wheel = tmp_path / "ed" / r.stdout.strip().splitlines()[-1]
    z = zipfile.ZipFile(wheel)
    finder = next(n for n in z.namelist() if n.endswith("_finder.py"))
    text = z.read(finder).decode()
    assert f"'glamr._conf': '{src / 'conf'}'" in text and f"'glamr': '{src / 'src' / 'glamr'}'" in text
