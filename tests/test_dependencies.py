"""Every third-party module that the video path imports is declared in the extras that path is installed with,
and version floors name the first release with what glamr uses."""
from __future__ import annotations

import ast
import importlib.metadata as md
import re
import sys
import tomllib
from pathlib import Path

from packaging.requirements import Requirement

from conftest import REPO


def _requirements(names: list[str]) -> dict[str, Requirement]:
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    reqs = list(project["dependencies"])
    for extra in names:
        reqs += project["optional-dependencies"][extra]
    return {re.sub(r"[-_.]+", "-", Requirement(r).name).lower(): Requirement(r) for r in reqs}


def _imported_top_modules(folder: Path) -> set[str]:
    mods: set[str] = set()
    for path in folder.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                mods |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                mods.add(node.module.split(".")[0])
    return mods - set(sys.stdlib_module_names) - {"glamr"}


def test_video_imports_are_declared_in_the_video_extras():
    declared = _requirements(["video", "mesh"])
    dists = md.packages_distributions()
    missing = []
    for mod in sorted(_imported_top_modules(REPO / "src" / "glamr" / "video")):
        names = {re.sub(r"[-_.]+", "-", d).lower() for d in dists.get(mod, [mod])}
        if not names & set(declared):
            missing.append(f"{mod} ({', '.join(sorted(names))})")
    assert not missing, f"imported by glamr.video but not in core/video/mesh dependencies: {missing}"


def test_viser_floor_has_the_scene_serializer():
    spec = _requirements(["video"])["viser"].specifier
    assert "0.2.20" in spec and "0.2.19" not in spec and "0.2.7" not in spec
