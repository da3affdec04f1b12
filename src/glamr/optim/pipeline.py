"""Stage 5 per scene: prepare -> initialise -> fit -> result record (docs/ARCHITECTURE.md, "Stage 5").

A *method* config (:class:`glamr.config.optim.MethodConfig`) picks each step, so the full method and every
baseline run through the same code:

    infill:     model | slerp            (the motion infiller, or slerp between visible frames)
    trajectory: predictor | camera       (the trajectory predictor, or the static-camera trajectory)
    camera:     eq1 | static             (Eq. 1 from the people, or one level camera that never moves)
    optimize:   true | false             (run the staged global optimization)

``glamr``: model / predictor / eq1 / true. ``no_opt``: the same without optimization. ``no_infiller``:
slerp. ``no_traj_pred``: camera trajectory + optimization. ``cam_only``: slerp / camera / static / false.
"""
from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
import torch

from ..body import BodyModel
from ..config.optim import MethodConfig, OptimConfig, method_config, optim_config
from ..eval.results import ResultRecord
from ..geometry import matrix_to_aa
from ..scenes.record import SceneRecord
from .fitter import FitResult, fit
from .initialise import camera_motion_mode, initialise
from .prepare import SceneBatch, prepare_scene

log = logging.getLogger(__name__)

__all__ = ["Networks", "optimize_scene", "optimize_from_config", "method_table"]


@dataclass(frozen=True)
class Networks:
    """The body model and the two trained networks a method needs (None where it uses neither)."""

    body: BodyModel
    infiller: Any = None
    traj_pred: Any = None


def optimize_scene(scene: SceneRecord, networks: Networks, method: MethodConfig, optim: OptimConfig, *,
                   name: str, min_visible: int, num_samples: int, seed: int, progress: bool
                   ) -> tuple[ResultRecord, dict[str, Any]]:
    """Run ``method`` (named ``name``) on one scene; returns the result record and an info dict (losses,
    timings, notes). People visible in fewer than ``min_visible`` frames are left out; ``num_samples`` infill
    samples per person are kept for the best-of-N metric (0: none); ``seed`` seeds the networks' sampling.
    :func:`optimize_from_config` reads all of these from a composed config."""
    t0 = time.perf_counter()
    F, P = int(scene.num_frames), len(scene.persons)
    info: dict[str, Any] = {"method": name, "excluded": [], "stopped": {}}
    keep = []
    for i, p in enumerate(scene.persons):
        nv = int(np.asarray(p.vis).sum())
        if nv < max(1, min_visible):
            info["excluded"].append({"person": i, "visible_frames": nv})
            log.warning("%s: person %d is visible in %d frame(s) (< %d): left out", scene.name, i, nv, min_visible)
        else:
            keep.append(i)
    batch = prepare_scene(scene, keep, networks, method, optim, num_samples, seed)
    t_nets = time.perf_counter() - t0
    res = None
    info["camera_motion"] = mode = camera_motion_mode(scene, method, optim)
    if mode["deg"] is not None or mode["mode"] == "static":
        measured = ("no measured camera motion" if mode["deg"] is None else
                    f"measured camera motion {mode['deg']:.2f} deg / {mode['m']:.3f} m over the clip")
        log.info("%s (%s): %s: %s camera (%s)", scene.name, name, measured, mode["mode"],
                 {"method": "method.camera=static", "forced": f"optim.camera_motion={optim.camera_motion}",
                  "measured": f"auto, thresholds {optim.static_max_deg} deg / {optim.static_max_m} m",
                  "no_optimization": "the method does not optimize"}.get(mode["by"], mode["by"]))
    if keep:
        res = fit(initialise(batch, scene, method, optim, mode), method, optim, progress)
        info["losses"], info["stopped"] = res.losses, res.stopped
    info["seconds"] = {"networks": round(t_nets, 3), "total": round(time.perf_counter() - t0, 3)}
    return _record(scene, batch, res, networks.body, name, method, info, num_samples, P, F), info


def _record(scene: SceneRecord, b: SceneBatch, res: FitResult | None, body: BodyModel, name: str,
            method: MethodConfig, info: dict[str, Any], num_samples: int, P: int, F: int) -> ResultRecord:
    """Stage 5, step 4: the fit's read-out on the scene's people and frames (NaN where a person is absent)."""
    nan = np.float32("nan")
    out_joints = np.full((P, F, 24, 3), nan, np.float32)
    out_ro = np.full((P, F, 3), nan, np.float32)
    out_tr = np.full((P, F, 3), nan, np.float32)
    out_bp = np.full((P, F, 23, 3), nan, np.float32)
    out_betas = np.zeros((P, max([len(p.est_betas) for p in scene.persons] + [1])), np.float32)
    samples = None
    T_w2c = torch.eye(4).expand(F, 4, 4).clone()
    if res is not None:
        T_w2c = res.T_w2c
        for k, i in enumerate(b.index):
            f = b.frames(k)
            out_joints[i, f] = res.joints[k, f].numpy()
            out_tr[i, f] = res.trans[k, f].numpy()
            out_ro[i, f] = matrix_to_aa(res.root_R[k, f]).numpy()
            out_bp[i, f] = b.body_pose[k, f].numpy()
            out_betas[i, : len(b.betas[k])] = b.betas[k]
        if num_samples > 0 and all(s is not None for s in b.samples_body_pose):
            samples = _sample_joints(b, res, body, P, F, num_samples)
    return ResultRecord(T_w2c=T_w2c.numpy().astype(np.float32), joints=out_joints, root_orient=out_ro,
                        trans=out_tr, body_pose=out_bp, betas=out_betas, samples_joints=samples,
                        K=np.asarray(scene.K, np.float32),
                        meta={"method": name, "spec": {"name": name, **dataclasses.asdict(method)},
                              "scene": scene.name, "excluded": info["excluded"], "stopped": info["stopped"],
                              "camera_motion": info["camera_motion"],
                              "seconds": info["seconds"]})


def _sample_joints(b: SceneBatch, res: FitResult, body: BodyModel, P: int, F: int, S: int) -> np.ndarray:
    """World joints of every infill sample on the optimized root trajectory ``(P, S, F, 24, 3)``."""
    out = np.full((P, S, F, 24, 3), np.float32("nan"), np.float32)
    with torch.no_grad():
        for k, i in enumerate(b.index):
            f = b.frames(k)
            R = res.root_R[k, f]
            pelvis = res.trans[k, f] + b.j0[k]
            betas = torch.as_tensor(b.betas[k])
            bj = body(torch.as_tensor(b.samples_body_pose[k]), betas=betas if betas.numel() else None).joints - b.j0[k]
            j = torch.einsum("tij,stkj->stki", R, bj) + pelvis[None, :, None, :]
            out[i][:, f] = j.numpy()
    return out


def method_table(methods_cfg: Mapping[str, Any]) -> dict[str, MethodConfig]:
    """``{name: MethodConfig}`` of a ``methods`` config node; ``ValueError`` names a bad value."""
    return {name: method_config(c, name) for name, c in methods_cfg.items()}


def optimize_from_config(scene: SceneRecord, networks: Networks, cfg: Any, method_name: str, *,
                         progress: bool | None = None) -> tuple[ResultRecord, dict[str, Any]]:
    """:func:`optimize_scene` with everything from a composed ``optimize`` (or ``video``) config, as the CLI
    runs it: ``cfg.methods[method_name]``, ``cfg.optim``, ``min_visible_frames``, ``num_samples`` (0 where
    the config has no such key), ``seed``, ``progress`` (``progress`` overrides it)."""
    method = method_config(cfg.methods[method_name], method_name)
    num_samples = int(cfg.num_samples) if "num_samples" in cfg else 0
    return optimize_scene(scene, networks, method, optim_config(cfg.optim), name=method_name,
                          min_visible=int(cfg.min_visible_frames), num_samples=num_samples, seed=int(cfg.seed),
                          progress=bool(cfg.progress) if progress is None else progress)
