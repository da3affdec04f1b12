# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.7
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# %% [markdown]
# # glamr walkthrough: from a synthetic moving-camera scene to world-frame motion
#
# The five stages of GLAMR on one scene, on a CPU, with nothing to download:
#
# 1. build a synthetic dynamic-camera scene (people walking, a camera that pans, dollies and orbits, a
#    simulated stage-2 pose estimator with occlusions),
# 2. train a motion infiller and a trajectory predictor for a few steps,
# 3. infill one person's occluded frames,
# 4. run the global optimization (the full method and two baselines),
# 5. look at the world from above (ground truth vs estimate, people and camera) and at the metrics.
#
# This file is the [jupytext](https://jupytext.readthedocs.io) "percent" twin of a notebook: open it in
# Jupyter (with jupytext installed) or make the `.ipynb` with `jupytext --to ipynb notebooks/walkthrough.py`.
# The test suite runs it with the tiny settings below (`tests/test_notebook.py`). With `TINY = False` the
# networks are the `experiment=*_cpu` ones, trained for a few CPU minutes, and the scene is longer.

# %% tags=["parameters"]
TINY = True  # a few training steps and a short scene (about a minute on a laptop CPU)
OUT = "outputs/notebook"  # everything this notebook writes goes here
SEED = 0

# %%
import os
import sys
from pathlib import Path

os.environ.setdefault("WANDB_MODE", "offline")
import matplotlib

if "ipykernel" not in sys.modules:
    matplotlib.use("Agg")  # run as a script: figures are only saved (in Jupyter they are also shown inline)
import matplotlib.pyplot as plt
import numpy as np
import roma
import torch
from IPython.display import Markdown, display

from glamr.config import compose, register_configs

OUT = Path(OUT).resolve()
OUT.mkdir(parents=True, exist_ok=True)
torch.manual_seed(SEED)
torch.set_num_threads(min(4, os.cpu_count() or 1))
register_configs()
PATHS = [f"paths.log_dir={OUT}", f"paths.cache_dir={OUT}/cache", f"paths.root_dir={OUT}"]


def make_config(name: str, overrides: list[str]):
    """Compose ``conf/<name>.yaml`` with command-line style overrides, as the entry points do."""
    return compose(name, [*PATHS, *overrides])


# %% [markdown]
# ## 1. A synthetic moving-camera scene
#
# `dataset=synthetic` generates scene records: for every person the (noisy, occluded) camera-frame
# estimates that stages 1–2 would give from a video, and the ground truth in the world frame.

# %%
scene_overrides = ["dataset.num_sequences=1", "dataset.seconds=[4.0,4.0]", "dataset.people=[2,2]",
                   "optim=fast", "optim.stages.warmup.iters=10", "optim.stages.main.iters=25"] if TINY else \
                  ["dataset.num_sequences=1", "dataset.seconds=[20.0,20.0]", "dataset.people=[3,3]", "optim=default"]
ocfg = make_config("optimize", scene_overrides)

from glamr.body import build_body_model
from glamr.scenes.datasets import load_dataset

body = build_body_model(ocfg.body)
scene = load_dataset(ocfg.dataset, ocfg.body)[0]
print(f"{scene.name}: {scene.num_frames} frames at {scene.fps:g} fps, {len(scene.persons)} people, "
      f"image {tuple(int(v) for v in scene.image_size)}")
for i, p in enumerate(scene.persons):
    print(f"  person {i}: track of {p.num_frames} frames, visible in {int(p.vis.sum())}")

# %% [markdown]
# ## 2. Train tiny networks
#
# `glamr.train.train` is what `python train.py` runs: the same configs, composed here with overrides.
# Each run writes its folder (config, checkpoints, CSV log) and exports the best checkpoint.

# %%
from glamr.train import train

TRAIN_COMMON = ["trainer=cpu", "logger=csv", "test=false", "trainer.enable_progress_bar=false",
                f"seed={SEED}"]
if TINY:
    steps, batch = 20, 16
    data = ["data.num_sequences=24", "data.num_frames=150", f"data.batch_size={batch}", "data.val_windows=8",
            f"+trainer.max_steps={steps}", "trainer.max_epochs=1"]
    nets = {"infiller": ["model.net.d_model=32", "model.net.nhead=2", "model.net.num_layers=1",
                         "model.net.ff_dim=64", "model.net.mlp_hidden=[32]", "model.net.latent_dim=16",
                         "model.num_samples=2", f"data.frames_per_epoch={steps * batch * 50}"],
            "traj_pred": ["model.net.lstm_hidden=32", "model.net.lstm_layers=1", "model.net.mlp_hidden=[32]",
                          "model.net.latent_dim=16", "model.num_samples=2", f"data.frames_per_epoch={steps * batch * 100}"]}
else:
    data = []
    nets = {"infiller": ["experiment=infiller_cpu"], "traj_pred": ["experiment=traj_pred_cpu"]}

ckpts = {}
for name, extra in nets.items():
    ckpts[name] = OUT / "checkpoints" / f"{name}.ckpt"
    cfg = make_config("train", [f"model={name}", *TRAIN_COMMON, *data, *extra,
                                f"paths.output_dir={OUT}/train/{name}", f"export_ckpt={ckpts[name]}"])
    metrics = train(cfg)
    print(name, {k: round(v, 4) for k, v in metrics.items() if k.startswith("val/")})

# %%
from glamr.models.infiller import InfillerModule
from glamr.models.traj_pred import TrajPredModule

infiller = InfillerModule.load_from_checkpoint(str(ckpts["infiller"]), map_location="cpu", weights_only=False).eval()
traj_pred = TrajPredModule.load_from_checkpoint(str(ckpts["traj_pred"]), map_location="cpu", weights_only=False).eval()

# %% [markdown]
# ## 3. Infill one person's track
#
# The infiller fills the body pose of the frames where the person is occluded or out of view (sliding
# windows of `h` frames with `hc` context and `hl` look-ahead); visible frames are kept. Below: the mean
# joint-rotation error against the ground truth on the occluded frames, for the infiller and for slerp
# between the visible frames (the `no_infiller` baseline). With `TINY = True` the infiller has seen a few
# hundred windows and does not yet beat slerp; trained properly (`TINY = False`, or `make demo`) it does on
# long gaps.

# %%
from glamr.models.baselines import slerp_infill
from glamr.models.infiller import infill

person = max(scene.persons, key=lambda p: int((~p.vis).sum()))  # the most occluded one
vis = torch.as_tensor(person.vis)
est = torch.as_tensor(person.est_body_pose, dtype=torch.float32)
gt = torch.as_tensor(person.gt_body_pose, dtype=torch.float32)
filled = infill(infiller, est, vis, num_samples=3, seed=SEED)  # (3, T, 23, 3)
slerped = slerp_infill(est[None], vis[None])[0]  # the baseline takes batches (B, T, ...)


def joint_angle_deg(a, b):
    """Mean geodesic angle over the 23 body joints, per frame, in degrees."""
    return torch.rad2deg(roma.rotmat_geodesic_distance(roma.rotvec_to_rotmat(a), roma.rotvec_to_rotmat(b))).mean(-1)


t = person.frames / scene.fps
fig, ax = plt.subplots(figsize=(9, 3))
for s in range(filled.shape[0]):
    ax.plot(t, joint_angle_deg(filled[s], gt), lw=1, label="infiller samples" if s == 0 else None, color="C0")
ax.plot(t, joint_angle_deg(slerped, gt), lw=1.5, color="C1", label="slerp")
ax.fill_between(t, 0, 1, where=~person.vis, transform=ax.get_xaxis_transform(), color="0.85", label="occluded")
ax.set(xlabel="time (s)", ylabel="joint rotation error (deg)", title="infilling one occluded track")
ax.legend(loc="upper right")
fig.tight_layout()
fig.savefig(OUT / "infill.png", dpi=100)
plt.show()
occ = ~vis
if occ.any():
    print(f"occluded frames: {int(occ.sum())}; mean error there: infiller "
          f"{joint_angle_deg(filled[0], gt)[occ].mean():.1f} deg, slerp {joint_angle_deg(slerped, gt)[occ].mean():.1f} deg")

# %% [markdown]
# ## 4. Global optimization
#
# `optimize_scene` runs one *method* on one scene: infill, predict each person's trajectory, place the
# people, initialise the camera (Eq. 1) and fit the named stages of `optim`. The same call runs the
# baselines, which are configs too (`conf/method/`). `python optimize.py` does this for every sequence.

# %%
from glamr.eval.results import save_result
from glamr.optim.pipeline import Networks, optimize_from_config

run = ["glamr", "no_opt", "cam_only"]
networks = Networks(body=body, infiller=infiller, traj_pred=traj_pred)
results_dir = OUT / "results"
results, infos = {}, {}
for name in run:
    res, info = optimize_from_config(scene, networks, ocfg, name, progress=False)
    save_result(results_dir / name / f"{scene.name}.npz", res)
    results[name], infos[name] = res, info
    print(f"{name:9s} {info['seconds']['total']:6.1f} s")

# %%
losses = infos["glamr"]["losses"]  # per stage: {"total": [...], <term>: [...]}
fig, ax = plt.subplots(figsize=(6, 3))
offset = 0
for stage, curves in losses.items():
    total = np.asarray(curves["total"])
    ax.semilogy(np.arange(offset, offset + len(total)), total, label=stage)
    offset += len(total)
ax.set(xlabel="iteration", ylabel="total loss", title="glamr: optimization stages")
ax.legend()
fig.tight_layout()
plt.show()

# %% [markdown]
# ## 5. The world from above, and the metrics
#
# The optimization finds the world only up to a rigid motion in the ground plane (its frame starts from the
# people's first estimates), so for the picture the estimate is aligned to the ground truth by one rotation
# about the vertical and one translation (fitted on the people's visible root positions). The metrics
# below do their own alignment, as the papers define them. With `TINY = True` the networks have trained
# for seconds, so the predicted trajectories are short and the full method does not yet beat the
# baselines: this run shows the machinery, `TINY = False` (or `make demo`) shows the method.

# %%
def ground_plane_alignment(src, dst):
    """Yaw + translation (2D Kabsch) taking ``src (N, 2)`` onto ``dst (N, 2)``; returns (R (2, 2), t (2,))."""
    ms, md = src.mean(0), dst.mean(0)
    U, _, Vt = np.linalg.svd((src - ms).T @ (dst - md))
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1.0, d]) @ U.T
    return R, md - R @ ms


def camera_centres(T_w2c):
    T = np.asarray(T_w2c, np.float64)
    return -np.einsum("fji,fj->fi", T[:, :3, :3], T[:, :3, 3])  # C = -R^T t


fig, axes = plt.subplots(1, len(run), figsize=(5 * len(run), 5), sharex=True, sharey=True)
for ax, name in zip(np.atleast_1d(axes), run):
    res = results[name]
    src = np.concatenate([res.trans[i, p.frames[p.vis], :2] for i, p in enumerate(scene.persons)])
    dst = np.concatenate([p.gt_trans[p.vis, :2] for p in scene.persons])
    ok = np.isfinite(src).all(1)
    R, t_ = ground_plane_alignment(src[ok], dst[ok])
    for i, p in enumerate(scene.persons):
        ax.plot(*p.gt_trans[:, :2].T, color=f"C{i}", lw=2, alpha=0.4, label=f"person {i} GT")
        ax.plot(*(res.trans[i, p.frames, :2] @ R.T + t_).T, color=f"C{i}", lw=1, ls="--", label=f"person {i} est.")
    if scene.gt_T_w2c is not None:
        ax.plot(*camera_centres(scene.gt_T_w2c)[:, :2].T, color="k", lw=2, alpha=0.4, label="camera GT")
    ax.plot(*(camera_centres(res.T_w2c)[:, :2] @ R.T + t_).T, color="k", lw=1, ls="--", label="camera est.")
    ax.set(title=name, xlabel="x (m)", ylabel="y (m)", aspect="equal")
np.atleast_1d(axes)[0].legend(fontsize=7, loc="best")
fig.suptitle(f"{scene.name}: top-down world view (z up)")
fig.tight_layout()
fig.savefig(OUT / "world_view.png", dpi=100)
plt.show()

# %%
from glamr.eval.report import evaluate_results, write_report

report = evaluate_results([scene], results_dir, groups=list(ocfg.dataset.metrics), eval_cfg=ocfg.eval,
                          joints=str(ocfg.dataset.eval_joints), body=body, methods=run)
md, js = write_report(report, OUT, title=f"glamr walkthrough on {scene.name}")
display(Markdown(md.read_text().split("\n## ")[0]))
print(f"metrics: {md}")
