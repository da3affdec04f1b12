"""``make demo`` / ``python demo.py``: the whole method on the embedded default, or on your videos.

A Hydra app (``conf/demo.yaml``: the video pipeline's settings of ``conf/video.yaml`` plus what to run), so
``--help``, ``--cfg job`` and ``-m`` work as for the other entry points and a misspelt key fails naming it.

Without ``video``/``videos``: train the motion infiller and the trajectory predictor briefly on synthetic
motion, optimize a small synthetic dynamic-camera test split with the full method and every baseline, print
the metrics table and say where everything is. Each step is its own process (``python -m glamr.train`` /
``python -m glamr.optimize``) with the exact command printed, so any step can be rerun or changed by hand.
Trained networks already in ``ckpt_dir`` are reused (``retrain=true`` trains again).

With ``video=<file>``: the real-video pipeline (:mod:`glamr.video`) into ``<paths.log_dir>/video/<name>``.
The file name is taken literally (commas, quotes, ``=``, ``${...}``, any alphabet) except under ``-m``, where
``video=a.mp4,b.mp4`` is Hydra's sweep over two videos (one job each; a failed video does not stop the
others). ``videos=<folder>``: every video file of the folder, one after the other, each into its own folder.
"""
from __future__ import annotations

import logging
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig

from .config import config_dir, register_configs
from .utils.errors import UserError, report_user_errors

log = logging.getLogger(__name__)

register_configs()

#: the file types ``videos=<folder>`` picks up (case-insensitive)
VIDEO_SUFFIXES = (".mp4", ".mov", ".avi", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg", ".ts")
#: the command-line keys whose values are file names
LITERAL_KEYS = ("video", "videos")


def hydra_literal(value: str) -> str:
    """``value`` as a quoted Hydra override value that composes to exactly ``value`` (no sweep, no
    interpolation, no grammar): quotes and ``${`` escaped, backslashes doubled where they precede those."""

    def esc(m: re.Match[str]) -> str:
        bs, nxt = m.group(1) * 2, m.group(2)
        return bs + ("\\'" if nxt == "'" else "\\${" if nxt == "${" else "")

    return "'" + re.sub(r"(\\*)('|\$\{|$)", esc, value) + "'"


def literal_file_args(argv: list[str]) -> list[str]:
    """``video=<name>`` / ``videos=<name>`` rewritten so Hydra takes the name literally; under ``-m`` the
    value stays Hydra's (``video=a.mp4,b.mp4`` is a sweep there)."""
    if any(a in ("-m", "--multirun") for a in argv):
        return list(argv)
    out = []
    for a in argv:
        key, sep, value = a.partition("=")
        out.append(f"{key}={hydra_literal(value)}" if sep and key in LITERAL_KEYS else a)
    return out


def _run(cmd: list[str], what: str) -> None:
    print(f"\n==> {what}\n    {' '.join(shlex.quote(c) for c in cmd)}", flush=True)
    t0 = time.perf_counter()
    rc = subprocess.call(cmd)
    if rc != 0:
        raise UserError(f"{what} failed (exit {rc}); rerun the command above to see why")
    print(f"    done in {time.perf_counter() - t0:.0f} s", flush=True)


def synthetic_chain(cfg: DictConfig) -> None:
    py = sys.executable
    ckpt_dir = Path(str(cfg.ckpt_dir))
    quick = bool(cfg.quick)
    scenes = int(cfg.scenes) if cfg.scenes is not None else (2 if quick else 6)
    inf_ckpt, traj_ckpt = ckpt_dir / "infiller.ckpt", ckpt_dir / "traj_pred.ckpt"
    log_dir = str(cfg.paths.log_dir)
    paths = [] if log_dir in ("./outputs", "outputs") else [f"paths.log_dir={log_dir}"]
    common = ["logger=csv", *paths] + (["trainer.max_epochs=1", "data.frames_per_epoch=2000"] if quick else [])
    if cfg.retrain or not inf_ckpt.is_file():
        _run([py, "-m", "glamr.train", "model=infiller", "experiment=infiller_cpu", f"export_ckpt={inf_ckpt}",
              *common], "1/3 train the motion infiller on synthetic motion")
    else:
        print(f"\n==> 1/3 reuse {inf_ckpt} (retrain=true to train again)")
    if cfg.retrain or not traj_ckpt.is_file():
        _run([py, "-m", "glamr.train", "model=traj_pred", "experiment=traj_pred_cpu", f"export_ckpt={traj_ckpt}",
              *common], "2/3 train the trajectory predictor on synthetic motion")
    else:
        print(f"\n==> 2/3 reuse {traj_ckpt} (retrain=true to train again)")
    results = f"{log_dir.rstrip('/')}/demo/results".removeprefix("./")
    opt = [py, "-m", "glamr.optimize", f"infiller_ckpt={inf_ckpt}", f"traj_pred_ckpt={traj_ckpt}",
           f"dataset.num_sequences={scenes}", "dataset.seconds=[10.0,20.0]", f"results_dir={results}",
           "overwrite=true", *paths] + (["optim=fast"] if quick else [])
    _run(opt, f"3/3 optimize {scenes} synthetic moving-camera scenes (full method + baselines) and evaluate")
    print("\nOutputs:")
    print(f"  networks:      {inf_ckpt}, {traj_ckpt}")
    print(f"  results:       {results}/<method>/<scene>.npz (world people, cameras, loss curves)")
    print(f"  metrics table: {results}/metrics.md (and metrics.json)")
    print(f"  training runs: {log_dir}/train/runs/<time>/ (config.yaml, checkpoints/, csv/ logs)")


def video_files(folder: Path) -> list[Path]:
    """The video files of ``folder`` (not its subfolders, no hidden files), sorted by name."""
    if not folder.is_dir():
        raise UserError(f"videos={folder}: not a folder; set videos=<folder of videos> (or video=<file>)")
    files = sorted(p for p in folder.iterdir()
                   if p.is_file() and not p.name.startswith(".") and p.suffix.lower() in VIDEO_SUFFIXES)
    if not files:
        raise UserError(f"videos={folder}: no video files ({', '.join(VIDEO_SUFFIXES)}) in it")
    return files


def _one_video(video: Path, cfg: DictConfig, out_dir: Path | None = None) -> dict[str, Any]:
    from .video.demo import run_video_config

    return run_video_config(video, cfg, out_dir)  # a path, never parsed as a config value


def run_videos(cfg: DictConfig) -> dict[str, str]:
    """Every video of ``videos=<folder>``, each into its own folder; a failed one is reported and the
    next one runs. Returns ``{video: "ok" | error}``; a UserError at the end if any failed."""
    from .video.demo import video_out_dir

    files = video_files(Path(str(cfg.videos)).expanduser())
    outcome: dict[str, str] = {}
    used: set[Path] = set()
    for i, video in enumerate(files):
        out = video_out_dir(cfg, video)
        if cfg.get("out_dir"):  # out_dir=... is the parent of the videos' folders here
            out = Path(str(cfg.out_dir)).expanduser() / video.stem
        if out in used:  # a.mp4 and a.mov: the second keeps its extension
            out = out.with_name(video.name)
        used.add(out)
        print(f"\n=== video {i + 1}/{len(files)}: {video}", flush=True)
        try:
            _one_video(video, cfg, out)
            outcome[str(video)] = "ok"
        except UserError as e:
            print(f"error: {e}", file=sys.stderr, flush=True)
            outcome[str(video)] = str(e)
        except Exception as e:  # noqa: BLE001 - one broken video must not stop the others
            log.exception("%s failed", video)
            outcome[str(video)] = f"{type(e).__name__}: {e}"
    failed = [v for v, r in outcome.items() if r != "ok"]
    print(f"\n{len(files) - len(failed)} of {len(files)} videos done" + (f"; failed: {', '.join(failed)}"
                                                                          if failed else ""))
    if failed:
        raise UserError(f"videos={cfg.videos}: {len(failed)} of {len(files)} videos failed ({', '.join(failed)}); "
                        f"the messages above say why")
    return outcome


def _is_multirun() -> bool:
    from .train import is_multirun

    return is_multirun()


@report_user_errors
def run(cfg: DictConfig) -> Any:
    video, videos = cfg.get("video"), cfg.get("videos")
    for key, value in (("video", video), ("videos", videos)):
        if value is not None and not str(value).strip():
            raise UserError(f"{key}= is empty: set {key}=<{'file' if key == 'video' else 'folder'}>, or leave "
                            f"video and videos out for the synthetic demo")
    if video is not None and videos is not None:
        raise UserError("video=... and videos=... both set: give one video file or one folder")
    if videos is not None:
        return run_videos(cfg)
    if video is not None:
        if not _is_multirun():
            return _one_video(Path(str(video)), cfg)
        try:  # one job of `-m video=a.mp4,b.mp4`: a failure is reported and the sweep goes on
            return _one_video(Path(str(video)), cfg)
        except UserError as e:
            log.error("%s failed (the other videos go on): %s", video, e)
            print(f"error: {e}", file=sys.stderr, flush=True)
        except Exception:  # noqa: BLE001
            log.exception("%s failed; the other videos go on", video)
        return None
    synthetic_chain(cfg)
    return None


@hydra.main(version_base="1.3", config_path=config_dir(), config_name="demo")
def _hydra_main(cfg: DictConfig) -> Any:
    return run(cfg)


def main(argv: list[str] | None = None) -> Any:
    """``python demo.py [key=value ...]`` (``argv``: the arguments, for calling it from Python)."""
    saved = sys.argv
    args = list(sys.argv[1:] if argv is None else argv)
    sys.argv = [saved[0] if saved else "demo.py", *literal_file_args(args)]
    try:
        return _hydra_main()
    finally:
        sys.argv = saved


if __name__ == "__main__":
    main()
