"""Open an existing video result in the 3D viewer without re-running or re-writing anything.

    python -m glamr.video.view <out_dir> [--port 8080] [--follow K] [--draw mesh|skeleton|both]
                                         [--cache-dir .cache/glamr]

``<out_dir>`` is a folder written by ``python demo.py video=...`` (it holds ``scene.npz`` and ``result.npz``).
The viewer starts framed on everyone's paths; the "follow" choice keeps a person in view. Nothing is
written to ``<out_dir>``.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any, Sequence

__all__ = ["load_output", "main"]


def load_output(out_dir: str | os.PathLike) -> tuple[Any, Any]:
    """``(scene, result)`` of a video output folder; ``MissingFileError`` names a missing file."""
    from ..eval.results import load_result
    from ..scenes.record import load_scene
    from ..utils.errors import MissingFileError

    out = Path(out_dir).expanduser()
    for name in ("scene.npz", "result.npz"):
        if not (out / name).is_file():
            raise MissingFileError(out / name, "<out_dir>", "a folder written by `python demo.py video=<file>`")
    scene = load_scene(out / "scene.npz")
    return scene, load_result(out / "result.npz", scene)


def main(argv: Sequence[str] | None = None) -> int:
    from ..utils.errors import UserError
    from . import export, scene3d

    ap = argparse.ArgumentParser(prog="python -m glamr.video.view", description=__doc__.split("\n")[0])
    ap.add_argument("out_dir")
    ap.add_argument("--port", type=int, default=8080)
    ap.add_argument("--follow", type=int, default=None, help="person id the view follows at start")
    ap.add_argument("--draw", default="mesh", choices=list(export.DRAW_MODES))
    ap.add_argument("--cache-dir", default=os.path.join(os.environ.get("GLAMR_ROOT", "."), ".cache", "glamr"),
                    help="the project's cache folder (the mesh template)")
    args = ap.parse_args(argv)
    try:
        scene, result = load_output(args.out_dir)
        from ..body import SkeletonBodyModel

        mesh_body = export.mesh_body_for(SkeletonBodyModel(), args.draw, args.cache_dir)
        if args.follow is not None and not 0 <= args.follow < len(scene.persons):
            raise UserError(f"--follow {args.follow}: the result has people 0..{len(scene.persons) - 1}")
        scene3d.viser_scene(scene, result, None, serve=True, port=args.port, mesh_body=mesh_body, draw=args.draw,
                            follow=args.follow)
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
