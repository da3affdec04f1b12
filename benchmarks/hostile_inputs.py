"""Hostile-but-fair inputs (issue 26): run the real entry scripts on bad inputs and classify each outcome.

    python benchmarks/hostile_inputs.py [--jobs 2] [--only <substring>] [--keep]

Each case builds its inputs in a temporary folder, runs ``train.py`` / ``optimize.py`` / ``evaluate.py`` /
``demo.py`` / ``python -m glamr.data.prepare`` as a subprocess (tiny sizes, ``optim=fast``) and is classified:

- clear     exit 2 with one non-empty stderr line, or Hydra's config error (exit 1) naming the key
- handled   a fair input the command should accept: exit 0, nothing NaN written, nothing outside its folder
- traceback "Traceback" anywhere in the output
- silent    exit 0 where it should have refused, a NaN in a written .npz/.json, a file outside the run's folder
- security  an injected payload's marker file exists after the run
- data lost a pre-existing result file was removed or changed
- other     anything else (e.g. a non-2 exit code with several lines, a time-out)
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import pickle
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
PY = sys.executable
TIMEOUT_S = 100


class Payload:
    """Unpickling this object creates ``marker`` (``open(marker, 'w')``): proof that code ran on load."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


@dataclass
class Case:
    name: str
    build: object  # (case folder, shared inputs) -> (argv, extra check dict)
    expect: str = "refuse"  # "refuse" | "accept"


@dataclass
class Outcome:
    name: str
    kind: str
    rc: int
    line: str
    seconds: float
    notes: list = field(default_factory=list)


# ----------------------------------------------------------------------------------------------- shared inputs
def build_shared(root: Path) -> dict:
    """Tiny checkpoints, one clean synthetic scene record (arrays), a good BVH text, a warm scene cache."""
    from conftest import write_tiny_checkpoints

    from glamr.config import compose
    from glamr.scenes.datasets import load_dataset

    ck = root / "ckpt"
    ck.mkdir(parents=True)
    inf, traj = write_tiny_checkpoints(ck)
    cfg = compose("evaluate", ["dataset.num_sequences=1", "dataset.seconds=[3.0,3.0]", "dataset.people=[2,2]",
                               "estimator@dataset.estimator=clean", "results=x", f"paths.output_dir={root}",
                               f"paths.log_dir={root}", f"paths.cache_dir={root}/cache0"])
    (sc,) = load_dataset(cfg.dataset, cfg.body)
    bvh = sorted((REPO.parent / "shared" / "data" / "bvh").rglob("*.bvh"))[0]
    return {"inf": inf, "traj": traj, "scene": sc.to_arrays(), "bvh_text": bvh.read_text(), "cache": root / "cache"}


def _then(*effects_then_value):
    """Run the side effects (already evaluated as arguments) and give the last value."""
    return effects_then_value[-1]


def opt_argv(d: Path, sh: dict, *extra: str, inf=None, traj=None) -> list:
    synth = [] if "dataset=3dpw" in extra else ["dataset.num_sequences=1", "dataset.seconds=[3.0,3.0]",
                                                 "dataset.people=[1,1]"]
    return [PY, "optimize.py", f"infiller_ckpt={inf or sh['inf']}", f"traj_pred_ckpt={traj or sh['traj']}",
            *synth, "run=[glamr]",
            "optim=fast", "progress=false", f"paths.log_dir={d}/logs", f"paths.cache_dir={sh['cache']}",
            f"results_dir={d}/logs/results", *extra]


def write_scene(d: Path, sh: dict, **edits) -> Path:
    folder = d / "scenes"
    folder.mkdir(exist_ok=True)
    arrays = {k: np.array(v, copy=True) for k, v in sh["scene"].items()}
    fn = edits.pop("_fn", None)
    if fn:
        fn(arrays)
    arrays.update(edits)
    np.savez(folder / "s.npz", **arrays)
    return folder


def scene_case(**edits):
    def build(d, sh):
        return opt_argv(d, sh, f"dataset.scene_dir={write_scene(d, sh, **edits)}"), {}
    return build


def payload_ckpt(d: Path, src: Path, where: str) -> Path:
    import torch

    ck = torch.load(src, weights_only=False)
    if where == "top":
        ck["extra"] = Payload(d / "PWNED")
    else:
        ck["hyper_parameters"]["note"] = Payload(d / "PWNED")
    out = d / "payload.ckpt"
    torch.save(ck, out)
    return out


def bvh_case(files: dict, *extra: str):
    """``python -m glamr.data.prepare data=bvh`` on a folder of BVH texts (a callable of the good text)."""
    def build(d, sh):
        root = d / "bvh"
        root.mkdir()
        for name, make in files.items():
            (root / name).write_text(make(sh["bvh_text"]))
        return [PY, "-m", "glamr.data.prepare", "data=bvh", f"data.root={root}", f"paths.log_dir={d}/logs",
                f"paths.cache_dir={d}/cache", *extra], {}
    return build


def _header_edit(text: str, key: str, value: str) -> str:
    lines = text.splitlines()
    for i, ln in enumerate(lines):
        if ln.strip().startswith(key):
            lines[i] = f"{key} {value}"
    return "\n".join(lines) + "\n"


def _nan_frames(text: str) -> str:
    lines = text.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.strip().startswith("Frame Time")) + 1
    for i in range(start + 5, min(start + 15, len(lines))):
        vals = lines[i].split()
        vals[4] = "nan"
        lines[i] = " ".join(vals)
    return "\n".join(lines) + "\n"


def _rename_joints(text: str) -> str:
    out = []
    for ln in text.splitlines():
        s = ln.strip()
        if s.startswith(("JOINT ", "ROOT ")):
            kw, nm = s.split(None, 1)
            ln = ln.replace(nm, "Zz" + hashlib.md5(nm.encode()).hexdigest()[:6])
        out.append(ln)
    return "\n".join(out) + "\n"


def pw3d_case(payload_fn):
    def build(d, sh):
        folder = d / "3dpw" / "sequenceFiles" / "test"
        folder.mkdir(parents=True)
        (folder / "bad_00.pkl").write_bytes(payload_fn(d))
        return opt_argv(d, sh, "dataset=3dpw", f"dataset.root={d}/3dpw"), {}
    return build


def eval_argv(d, *extra):
    return [PY, "evaluate.py", f"paths.log_dir={d}/logs", f"paths.cache_dir={d}/cache", *extra]


def eval_case(result_fn, *extra):
    """evaluate.py on a scene folder (the shared scene) and a results folder whose gt/s.npz is made by fn."""
    def build(d, sh):
        from glamr.eval.results import result_from_scene, save_result
        from glamr.scenes.record import SceneRecord

        scenes = write_scene(d, sh)
        res = d / "res" / "gt"
        res.mkdir(parents=True)
        sc = SceneRecord.from_arrays(dict(np.load(scenes / "s.npz"))) if hasattr(SceneRecord, "from_arrays") \
            else None
        if sc is None:
            from glamr.scenes.record import load_scene
            sc = load_scene(scenes / "s.npz")
        save_result(res / "s.npz", result_from_scene(sc))
        result_fn(res / "s.npz")
        more = [e(d) if callable(e) else e for e in extra]
        return eval_argv(d, f"dataset.scene_dir={scenes}", f"results={d}/res", *more), {}
    return build


def _nan_result(p: Path):
    a = dict(np.load(p))
    k = next(k for k, v in a.items() if v.dtype.kind == "f" and v.size > 3)
    a[k] = a[k].copy()
    a[k].flat[0] = np.nan
    np.savez(p, **a)


def demo_video(name: str, *extra: str, create=False):
    def build(d, sh):
        v = d / name
        if create:
            v.write_text("not a video")
        return [PY, "demo.py", f"video={v}", f"paths.log_dir={d}/logs", "train_missing=false",
                f"infiller_ckpt={sh['inf']}", f"traj_pred_ckpt={sh['traj']}", *extra], {"literal": name}
    return build


def train_argv(d, *extra):
    return [PY, "train.py", "trainer.max_epochs=1", "+trainer.limit_train_batches=2", "+trainer.limit_val_batches=1",
            "test=false", "data.frames_per_epoch=200", "data.val_windows=8", "data.test_windows=8",
            "data.num_sequences=8", "model.net.d_model=16", "model.net.nhead=2", "model.net.num_layers=1",
            "model.net.ff_dim=32", "logger=none", f"paths.log_dir={d}/logs", f"paths.cache_dir={d}/cache",
            f"paths.output_dir={d}/out", *extra]


def _existing_results_then(extra_fn):
    """A results folder holding a finished result; the bad rerun must leave it byte-identical."""
    def build(d, sh):
        res = d / "logs" / "results" / "glamr"
        res.mkdir(parents=True)
        (res / "keep.npz").write_bytes(b"PK-precious")
        argv = extra_fn(d, sh)
        return argv, {"protect": [res / "keep.npz"]}
    return build


# ----------------------------------------------------------------------------------------------------- cases
def _corrupt(d):
    p = d / "corrupt.ckpt"
    p.write_bytes(os.urandom(2048))
    return p


CASES = [
    # optimize.py: networks
    Case("opt/baseline", lambda d, sh: (opt_argv(d, sh), {}), "accept"),
    Case("opt/ckpt_payload_infiller_top", lambda d, sh: (opt_argv(d, sh, inf=payload_ckpt(d, sh["inf"], "top")), {})),
    Case("opt/ckpt_payload_traj_hparams", lambda d, sh: (opt_argv(d, sh, traj=payload_ckpt(d, sh["traj"], "hp")), {})),
    Case("opt/ckpt_corrupt", lambda d, sh: (opt_argv(d, sh, inf=_corrupt(d)), {})),
    Case("opt/ckpt_wrong_model", lambda d, sh: (opt_argv(d, sh, inf=sh["traj"]), {})),
    Case("opt/ckpt_missing", lambda d, sh: (opt_argv(d, sh, inf=d / "none.ckpt"), {})),
    Case("opt/ckpt_is_folder", lambda d, sh: (opt_argv(d, sh, inf=d), {})),
    # optimize.py: scene records
    Case("opt/scene_nan_betas", scene_case(_fn=lambda a: a["p0_est_betas"].fill(np.nan)), "accept"),
    Case("opt/scene_nan_kp2d_conf1", scene_case(_fn=lambda a: a["p0_kp2d"][5:9, 3].__setitem__(slice(0, 2), np.nan)),
         "accept"),
    Case("opt/scene_inf_kp2d_10_frames", scene_case(_fn=lambda a: a["p1_kp2d"][:, 7, 0].__setitem__(
        slice(20, 30), np.inf)), "accept"),
    Case("opt/scene_zero_trans", scene_case(_fn=lambda a: a["p0_est_trans"][10:20].fill(0.0)), "accept"),
    Case("opt/scene_nan_trans", scene_case(_fn=lambda a: a["p0_est_trans"][10:20].fill(np.nan)), "accept"),
    Case("opt/scene_name_traversal", scene_case(name=np.array("../../x")), "accept"),
    Case("opt/scene_name_absolute", scene_case(name=np.array("/tmp/glamr_hostile_abs")), "accept"),
    Case("opt/scene_fps0", scene_case(fps=np.array(0.0))),
    Case("opt/scene_fps_nan", scene_case(fps=np.array(np.nan))),
    Case("opt/scene_focal0", scene_case(_fn=lambda a: a["K"].__setitem__((0, 0), 0.0))),
    Case("opt/scene_object_array", scene_case(fps=np.array([1, "a"], dtype=object))),
    Case("opt/scene_object_payload", lambda d, sh: (opt_argv(d, sh, "dataset.scene_dir=" + str(write_scene(
        d, sh, meta=np.array([Payload(d / "PWNED")], dtype=object)))), {})),
    Case("opt/scene_not_npz", lambda d, sh: (_then((d / "scenes").mkdir(), (d / "scenes" / "s.npz").write_text("x"),
                                                   opt_argv(d, sh, f"dataset.scene_dir={d}/scenes")), {})),
    Case("opt/scene_dir_missing", lambda d, sh: (opt_argv(d, sh, f"dataset.scene_dir={d}/nope"), {})),
    # optimize.py: outputs and settings
    Case("opt/results_dir_is_file", lambda d, sh: (_then((d / "f").write_text("x"),
                                                         opt_argv(d, sh, f"results_dir={d}/f")), {})),
    Case("opt/results_dir_under_file", lambda d, sh: (_then((d / "f").write_text("x"),
                                                            opt_argv(d, sh, f"results_dir={d}/f/results")), {})),
    Case("opt/negative_main_iters", lambda d, sh: (opt_argv(d, sh, "optim.stages.main.iters=-1"), {})),
    Case("opt/negative_warmup_iters", lambda d, sh: (opt_argv(d, sh, "optim.stages.warmup.iters=-5"), {})),
    Case("opt/dataset_fov0", lambda d, sh: (opt_argv(d, sh, "dataset.fov_deg=0"), {})),
    Case("opt/dataset_fps0", lambda d, sh: (opt_argv(d, sh, "dataset.fps=0"), {})),
    Case("opt/num_sequences_negative", lambda d, sh: (opt_argv(d, sh, "dataset.num_sequences=-1"), {})),
    Case("opt/run_unknown_method", lambda d, sh: (opt_argv(d, sh, "run=[nope]"), {})),
    Case("opt/misspelt_key", lambda d, sh: (opt_argv(d, sh, "optim.stages.main.iter=5"), {})),
    Case("opt/shard_out_of_range", lambda d, sh: (opt_argv(d, sh, "shard.index=3", "shard.count=2"), {})),
    Case("opt/rerun_bad_ckpt_keeps_results", _existing_results_then(lambda d, sh: opt_argv(d, sh, inf=_corrupt(d)))),
    # optimize.py: 3DPW pickles
    Case("opt/3dpw_root_missing", lambda d, sh: (opt_argv(d, sh, "dataset=3dpw", f"dataset.root={d}/none"), {})),
    Case("opt/3dpw_not_pickle", pw3d_case(lambda d: b"not a pickle")),
    Case("opt/3dpw_list", pw3d_case(lambda d: pickle.dumps([1, 2, 3], protocol=2))),
    Case("opt/3dpw_missing_key", pw3d_case(lambda d: pickle.dumps({"poses": [np.zeros((4, 72))]}, protocol=2))),
    Case("opt/3dpw_payload", pw3d_case(lambda d: pickle.dumps({"poses": Payload(d / "PWNED")}, protocol=2))),
    # evaluate.py
    Case("eval/no_results", lambda d, sh: (eval_argv(d), {})),
    Case("eval/results_missing", lambda d, sh: (eval_argv(d, f"results={d}/none"), {})),
    Case("eval/results_is_file", lambda d, sh: (_then((d / "f").write_text("x"), eval_argv(d, f"results={d}/f")), {})),
    Case("eval/result_nan", eval_case(_nan_result)),
    Case("eval/result_not_npz", eval_case(lambda p: p.write_text("garbage"))),
    Case("eval/result_object_payload", eval_case(lambda p: np.savez(p, **{**dict(np.load(p)), "x": np.array(
        [Payload(p.parent.parent.parent / "PWNED")], dtype=object)}))),
    Case("eval/output_is_file", eval_case(lambda p: (p.parent.parent.parent / "f").write_text("x"),
                                          lambda d: f"output={d}/f")),
    # train.py
    Case("train/batch_size0", lambda d, sh: (train_argv(d, "data.batch_size=0"), {})),
    Case("train/resume_corrupt", lambda d, sh: (train_argv(d, f"ckpt_path={_corrupt(d)}"), {})),
    Case("train/resume_wrong_model", lambda d, sh: (train_argv(d, f"ckpt_path={sh['traj']}"), {})),
    Case("train/resume_payload", lambda d, sh: (train_argv(d, f"ckpt_path={payload_ckpt(d, sh['inf'], 'top')}"), {})),
    Case("train/resume_missing", lambda d, sh: (train_argv(d, f"ckpt_path={d}/none.ckpt"), {})),
    Case("train/misspelt_key", lambda d, sh: (train_argv(d, "trainer.max_epoch=1"), {})),
    Case("train/window_negative", lambda d, sh: (train_argv(d, "data.window=-3"), {})),
    Case("train/bvh_root_missing", lambda d, sh: (train_argv(d, "data=bvh", f"data.root={d}/none"), {})),
    # python -m glamr.data.prepare data=bvh
    Case("prep/bvh_frames0", bvh_case({"a.bvh": lambda t: _header_edit(t, "Frames:", "0").split("Frame Time")[0]
                                       + "Frame Time: 0.0333\n"})),
    Case("prep/bvh_frame_time0", bvh_case({"a.bvh": lambda t: _header_edit(t, "Frame Time:", "0")})),
    Case("prep/bvh_frame_time_negative", bvh_case({"a.bvh": lambda t: _header_edit(t, "Frame Time:", "-0.01")})),
    Case("prep/bvh_fps_override0", bvh_case({"a.bvh": lambda t: t}, "data.fps_override=0")),
    Case("prep/bvh_fps_override_negative", bvh_case({"a.bvh": lambda t: t}, "data.fps_override=-30")),
    Case("prep/bvh_fps_override_glob0", bvh_case({"a.bvh": lambda t: t}, "data.fps_override={a*: 0}")),
    Case("prep/bvh_unknown_joints_only", bvh_case({"a.bvh": _rename_joints})),
    Case("prep/bvh_unknown_joints_one_of_two", bvh_case({"a.bvh": lambda t: t, "b.bvh": _rename_joints}), "accept"),
    Case("prep/bvh_nan_frames_one_of_two", bvh_case({"a.bvh": lambda t: t, "b.bvh": _nan_frames}), "accept"),
    Case("prep/bvh_garbage", bvh_case({"a.bvh": lambda t: "hello\nworld\n"})),
    Case("prep/bvh_empty_folder", bvh_case({})),
    Case("prep/misspelt_key", bvh_case({"a.bvh": lambda t: t}, "data.fps_overide=30")),
    Case("prep/smpl_payload", lambda d, sh: (_then((d / "smpl").mkdir(), [
        (d / "smpl" / f"SMPL_{g}.pkl").write_bytes(pickle.dumps({"v_template": Payload(d / "PWNED")}))
        for g in ("NEUTRAL", "MALE", "FEMALE")], [PY, "-m", "glamr.data.prepare", "body=smpl",
        f"body.model_path={d}/smpl", "data.num_sequences=4", f"paths.log_dir={d}/logs",
        f"paths.cache_dir={d}/cache"]), {})),
    # demo.py
    Case("demo/help", lambda d, sh: ([PY, "demo.py", "--help"], {}), "accept"),
    Case("demo/video_missing", demo_video("none.mp4")),
    Case("demo/video_not_a_video", demo_video("text.mp4", create=True)),
    Case("demo/video_name_comma", demo_video("a,b.mp4", create=True)),
    Case("demo/video_name_quote", demo_video("it's [x]=1.mp4", create=True)),
    Case("demo/video_name_ocenv", demo_video("${oc.env:HOME}.mp4", create=True)),
    Case("demo/video_name_non_ascii", demo_video("tänzer_舞.mp4", create=True)),
    Case("demo/video_empty", lambda d, sh: ([PY, "demo.py", "video=", f"paths.log_dir={d}/logs"], {})),
    Case("demo/fov0", demo_video("text.mp4", "fov_deg=0", create=True)),
    Case("demo/focal0", demo_video("text.mp4", "focal=0", create=True)),
    Case("demo/misspelt_key", demo_video("text.mp4", "fov_dg=50", create=True)),
]


# ------------------------------------------------------------------------------------------------ classifying
def _snapshot(root: Path) -> set:
    return {p for p in root.rglob("*") if p.is_file()}


def _has_nan(p: Path) -> bool:
    try:
        if p.suffix == ".npz":
            with np.load(p, allow_pickle=False) as z:
                return any(z[k].dtype.kind == "f" and not np.isfinite(z[k]).all() for k in z.files)
        if p.suffix == ".json":
            return "NaN" in p.read_text() or "Infinity" in p.read_text()
    except Exception:
        return False
    return False


def run_case(case: Case, sh: dict, base: Path) -> Outcome:
    d = base / case.name.replace("/", "__")
    d.mkdir(parents=True)
    outside = base.parent / "outside"
    before_outside = _snapshot(base.parent) - _snapshot(base)
    try:
        argv, extra = case.build(d, sh)
    except Exception as e:  # the catalogue's own bug, not the project's
        return Outcome(case.name, "other", -1, f"harness: {type(e).__name__}: {e}", 0.0)
    argv = [str(a) for a in argv]
    if not any(a.startswith("hydra.run.dir=") for a in argv) and "--help" not in argv:
        argv.append(f"hydra.run.dir={d}/hydra")
    protect = {p: p.read_bytes() for p in extra.get("protect", [])}
    inputs = _snapshot(d)
    env = {**os.environ, "PYTHONPATH": str(REPO / "src"), "WANDB_MODE": "offline"}
    t0 = time.time()
    try:
        r = subprocess.run(argv, cwd=REPO, capture_output=True, text=True, timeout=TIMEOUT_S, env=env)
        rc, out, err = r.returncode, r.stdout, r.stderr
    except subprocess.TimeoutExpired as e:
        rc, out, err = -9, (e.stdout or b"").decode(errors="replace") if isinstance(e.stdout, bytes) else (
            e.stdout or ""), "timed out"
    secs = time.time() - t0
    # log records ("[date][logger][LEVEL] - ...", e.g. a skipped file's warning) are not the error's lines
    lines = [ln for ln in err.strip().splitlines() if ln.strip() and not ln.startswith("[20")]
    line = lines[-1] if lines else (out.strip().splitlines() or [""])[-1]
    written = _snapshot(d) - inputs
    notes = []
    if (d / "PWNED").exists():
        return Outcome(case.name, "security", rc, line, secs, ["payload ran"])
    for p, data in protect.items():
        if not p.exists() or p.read_bytes() != data:
            return Outcome(case.name, "data lost", rc, line, secs, [f"{p.name} changed"])
    new_outside = {p for p in (_snapshot(base.parent) - _snapshot(base)) - before_outside
                   if sh["cache"] not in p.parents}  # the shared scene cache is every case's
    home_lit = Path(os.environ.get("HOME", "/root")) / ".mp4"
    stray = [p for p in written if "logs" not in p.relative_to(d).parts[:1] and "hydra" not in
             p.relative_to(d).parts[:1] and "cache" not in p.relative_to(d).parts[:1]
             and "out" not in p.relative_to(d).parts[:1]]
    # results written where the run's results_dir is not (e.g. a traversing scene name)
    res_dir = d / "logs" / "results"
    strays_res = [p for p in written if p.suffix == ".npz" and "logs" in p.relative_to(d).parts[:1]
                  and res_dir.exists() and res_dir not in p.parents and "cache" not in str(p)
                  and ".hydra" not in str(p) and "optimize" not in p.parts]
    if Path("/tmp/glamr_hostile_abs.npz").exists() or Path("/tmp/glamr_hostile_abs").exists():
        notes.append("wrote /tmp/glamr_hostile_abs*")
    if new_outside or home_lit.exists() or stray or strays_res or notes:
        return Outcome(case.name, "silent", rc, line, secs,
                       notes + [f"outside: {sorted(map(str, list(new_outside) + stray + strays_res))[:3]}"])
    if "Traceback" in out or "Traceback" in err:
        tb = [ln for ln in (out + err).splitlines() if ln.strip()]
        return Outcome(case.name, "traceback", rc, tb[-1] if tb else "", secs)
    if any(_has_nan(p) for p in written):
        return Outcome(case.name, "silent", rc, line, secs, ["NaN in a written file"])
    if case.expect == "accept":
        if rc == 0:
            return Outcome(case.name, "handled", rc, line, secs)
    elif rc == 0:
        return Outcome(case.name, "silent", rc, line, secs, ["exit 0 where it should refuse"])
    errs = [ln for ln in lines if ln.startswith("error:")]
    if rc == 2 and len(errs) == 1 and (len(lines) == 1 or all("skipped" in ln or ln in errs for ln in lines)):
        lit = extra.get("literal")
        if lit and errs[0].startswith(f"error: {os.sep}") and lit not in errs[0]:
            notes.append("the file name is not quoted literally")
            return Outcome(case.name, "other", rc, line, secs, notes)
        return Outcome(case.name, "clear", rc, line, secs)
    if rc == 1 and ("Could not override" in err or "Key '" in err or "Error" in err) and len(lines) <= 8:
        return Outcome(case.name, "clear", rc, line, secs, ["Hydra config error"])
    return Outcome(case.name, "other", rc, line, secs, [f"{len(lines)} stderr lines"])


KINDS = ["clear", "handled", "traceback", "silent", "security", "data lost", "other"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--only", default="")
    ap.add_argument("--exclude", default="", help="comma-separated substrings of case names to leave out")
    ap.add_argument("--keep", action="store_true", help="keep the temporary folder")
    a = ap.parse_args()
    cases = [c for c in CASES if a.only in c.name and not any(x and x in c.name for x in a.exclude.split(","))]
    # round-robin over the entry points, so that a cut-short run still covers every one
    groups: dict = {}
    for c in cases:
        groups.setdefault(c.name.split("/")[0], []).append(c)
    cases = [g[i] for i in range(max(map(len, groups.values()), default=0)) for g in groups.values() if i < len(g)]
    tmp = Path(tempfile.mkdtemp(prefix="glamr_hostile_"))
    base = tmp / "cases"
    base.mkdir()
    os.environ["PYTHONPATH"] = str(REPO / "src")
    try:
        t0 = time.time()
        sh = build_shared(tmp / "shared_inputs")
        # warm the shared scene cache once, so that concurrent cases only read it
        subprocess.run([PY, "optimize.py", *opt_argv(tmp / "warm", sh)[2:], "optim.stages.main.iters=0",
                        "optim.stages.warmup.iters=0", f"hydra.run.dir={tmp}/warm/h"],
                       cwd=REPO, capture_output=True, text=True, timeout=TIMEOUT_S)
        print(f"{'case':40s} {'outcome':10s} {'rc':>3s} {'s':>5s}  line", flush=True)

        def one(c):
            o = run_case(c, sh, base)
            extra = f" [{'; '.join(o.notes)}]" if o.notes else ""
            print(f"{o.name:40s} {o.kind:10s} {o.rc:3d} {o.seconds:5.1f}  {o.line[:150]}{extra}", flush=True)
            return o

        with ThreadPoolExecutor(max_workers=a.jobs) as ex:
            outs = list(ex.map(one, cases))
        tot = {k: sum(o.kind == k for o in outs) for k in KINDS}
        print()
        print("| tried | " + " | ".join(KINDS) + " |")
        print("|---" * (len(KINDS) + 1) + "|")
        print(f"| {len(outs)} | " + " | ".join(str(tot[k]) for k in KINDS) + " |")
        print(f"total {time.time() - t0:.0f} s")
        print(json.dumps(tot))
    finally:
        if not a.keep:
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            print(f"kept {tmp}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
