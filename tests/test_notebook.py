"""The walkthrough notebook executes end to end with its tiny settings (jupytext -> nbclient, a kernel of
this Python), so it cannot rot."""
from __future__ import annotations

import json
import sys

import jupytext
import nbformat
from nbclient import NotebookClient

from conftest import REPO

NOTEBOOK = REPO / "notebooks" / "walkthrough.py"


def test_walkthrough_notebook_executes(tmp_path):
    nb = jupytext.read(NOTEBOOK)
    params = [k for k, c in enumerate(nb.cells) if "parameters" in c.metadata.get("tags", [])]
    assert len(params) == 1, "one cell tagged 'parameters' holds the settings"
    out = tmp_path / "out"
    # papermill-style: a cell after the parameters points the outputs at tmp_path, with the tiny settings
    nb.cells.insert(params[0] + 1, nbformat.v4.new_code_cell(
        f"TINY = True\nOUT = {str(out)!r}\nimport sys\nprint('kernel python:', sys.executable)"))
    client = NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(REPO)}})
    client.execute()
    nbformat.write(nb, tmp_path / "walkthrough.ipynb")  # the executed notebook, for a look when it fails

    texts = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    assert f"kernel python: {sys.executable}" in texts  # the kernel ran in this environment
    images = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if "image/png" in o.get("data", {})]
    assert len(images) >= 3, "infill errors, loss curves and the world view are shown inline"
    for name in ("infill.png", "world_view.png", "metrics.md", "checkpoints/infiller.ckpt", "checkpoints/traj_pred.ckpt"):
        assert (out / name).is_file(), name
    report = json.loads((out / "metrics.json").read_text())
    assert set(report["methods"]) == {"glamr", "no_opt", "cam_only"}
    assert all(report["methods"][m]["summary"]["G-MPJPE"] is not None for m in report["methods"])
    assert "| Metric |" in texts or any("text/markdown" in o.get("data", {}) for c in nb.cells
                                         if c.cell_type == "code" for o in c.outputs)
