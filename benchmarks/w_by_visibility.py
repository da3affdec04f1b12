"""Where a method's W-MPJPE100 comes from: frames where the person is occluded, seen alone, or seen together
with someone else; how well the people seen together move relative to each other within a chunk; and how far
each body's facing is off its own path at the chunks' starts.

    python benchmarks/w_by_visibility.py [RESULTS_DIR]

RESULTS_DIR is an ``optimize.py`` results_dir (one folder of ``<sequence>.npz`` per method; default
``outputs/demo/results``, what ``make demo`` writes); its scenes are rebuilt from the dataset, body and data
config that ``optimize.py`` saved beside the results (``config.shard*.yaml``). For every method:

- W-MPJPE100 (:func:`glamr.eval.metrics.w_mpjpe`, the WHAM protocol: chunks of 100 existing frames, each aligned
  on its first two frames) pooled per frame over the frames where the person is occluded, visible with nobody
  else visible, and visible together with at least one other person (a frame's class is read from the GT
  visibility; the chunking and alignment are those of the whole track);
- the chunk relative-motion error (m): for every pair of people, their co-visible frames cut into 100-frame
  chunks; in each, the change of the pair's ground-plane offset (person a's pelvis minus person b's) since the
  chunk's first frame, compared with the truth's after the best yaw rotation; mean distance per frame,
  averaged over chunks. It reads what the shared view measures (people's motion relative to each other),
  free of the world's yaw;
- the chunk heading error (deg): for every person, every 100-frame chunk of its track in which the true pelvis
  moves more than 1 m, the angle between the chunk's ground-plane displacement and the body's facing (from the
  hips) at the chunk's first two frames, the method's minus the truth's; median over chunks. W-MPJPE100 aligns
  each chunk on its first two frames, so this angle turns the whole chunk's path;
- the unseen turns: for every stretch of at least 30 frames where a person is not seen, between two sightings,
  the body's net turn over it (facing unwrapped from the last frame seen before to the first seen after), the
  method's minus the truth's; the count of stretches off by more than half a turn (the method went round the
  other way, or round once more) and the median error. A sighting fixes the facing only up to whole turns.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from omegaconf import OmegaConf

from glamr.eval.metrics import w_mpjpe
from glamr.eval.results import list_methods, load_result
from glamr.scenes.datasets import load_dataset

CHUNK = 100
CLASSES = ("occluded", "alone", "together")


def _visible(scene) -> np.ndarray:
    """``(P, F)`` bool: person i is visible at scene frame t."""
    V = np.zeros((len(scene.persons), int(scene.num_frames)), bool)
    for i, p in enumerate(scene.persons):
        V[i, np.asarray(p.frames)[np.asarray(p.vis, bool)]] = True
    return V


def frame_classes(scene) -> list[np.ndarray]:
    """Per person, over its track's frames: 0 occluded, 1 visible with nobody else, 2 visible with someone."""
    V = _visible(scene)
    n = V.sum(0)
    out = []
    for i, p in enumerate(scene.persons):
        f = np.asarray(p.frames)
        v = V[i, f]
        out.append(np.where(~v, 0, np.where(n[f] >= 2, 2, 1)))
    return out


def chunk_relative_errors(scene, joints: np.ndarray) -> list[float]:
    """Per co-visible 100-frame chunk of every pair, the mean error (m) of the pair's relative motion since the
    chunk's start, after the best yaw (see the module docstring). ``joints (P, F, 24, 3)``: the result's."""
    V = _visible(scene)
    P = len(scene.persons)
    G = np.full((P, V.shape[1], 2), np.nan)
    for i, p in enumerate(scene.persons):
        if p.gt_joints is not None:
            G[i, np.asarray(p.frames)] = np.asarray(p.gt_joints)[:, 0, :2]
    errs = []
    for a in range(P):
        for b in range(a + 1, P):
            both = np.nonzero(V[a] & V[b])[0]
            for s in range(0, len(both) - 1, CHUNK):
                idx = both[s:s + CHUNK]
                if len(idx) < 2 or not (np.isfinite(G[[a, b]][:, idx]).all()
                                        and np.isfinite(joints[[a, b]][:, idx, 0, :2]).all()):
                    continue  # a one-frame tail, a person without GT, or one the method left out
                dg = (G[a, idx] - G[b, idx]) - (G[a, idx[0]] - G[b, idx[0]])
                q = joints[a, idx, 0, :2] - joints[b, idx, 0, :2]
                dq = q - q[0]
                th = np.arctan2((dq[:, 0] * dg[:, 1] - dq[:, 1] * dg[:, 0]).sum(), (dq * dg).sum())
                c, s_ = np.cos(th), np.sin(th)
                rq = np.stack([c * dq[:, 0] - s_ * dq[:, 1], s_ * dq[:, 0] + c * dq[:, 1]], -1)
                errs.append(float(np.linalg.norm(rq - dg, axis=-1).mean()))
    return errs


def _facing(j: np.ndarray) -> np.ndarray:
    """Ground-plane facing angle (rad) of world joints ``(T, 24, 3)``: forward = (left hip - right hip) x up."""
    left = j[:, 1, :2] - j[:, 2, :2]
    return np.arctan2(-left[:, 0], left[:, 1])


def chunk_heading_errors(scene, joints: np.ndarray, min_travel: float = 1.0) -> list[float]:
    """Per 100-frame chunk of every track where the true pelvis travels more than ``min_travel`` m, the error
    (deg) of the angle between the chunk's displacement and the facing at its first two frames (module
    docstring). ``joints (P, F, 24, 3)``: the result's."""
    errs = []
    for i, p in enumerate(scene.persons):
        if p.gt_joints is None:
            continue
        f = np.asarray(p.frames)
        gt, q = np.asarray(p.gt_joints), joints[i, f]
        for s in range(0, len(f) - 1, CHUNK):
            e = min(s + CHUNK, len(f))
            if e - s < 2 or not np.isfinite(q[s:e]).all():
                continue
            dg, dq = gt[e - 1, 0, :2] - gt[s, 0, :2], q[e - 1, 0, :2] - q[s, 0, :2]
            if np.linalg.norm(dg) <= min_travel:
                continue
            a = np.arctan2(dg[1], dg[0]) - np.angle(np.exp(1j * _facing(gt[s:s + 2])).mean())
            b = np.arctan2(dq[1], dq[0]) - np.angle(np.exp(1j * _facing(q[s:s + 2])).mean())
            errs.append(float(np.degrees(abs(np.angle(np.exp(1j * (a - b)))))))
    return errs


def unseen_turn_errors(scene, joints: np.ndarray, min_len: int = 30) -> list[float]:
    """Per stretch of at least ``min_len`` frames where a person is not seen, between two sightings, the
    method's net facing turn over it minus the truth's (deg; module docstring). ``joints (P, F, 24, 3)``."""
    V = _visible(scene)
    errs = []
    for i, p in enumerate(scene.persons):
        if p.gt_joints is None:
            continue
        f = np.asarray(p.frames)
        q = joints[i, f]
        if not np.isfinite(q).all():
            continue
        seen = np.nonzero(V[i, f])[0]
        gt_face, q_face = np.unwrap(_facing(np.asarray(p.gt_joints))), np.unwrap(_facing(q))
        for a, b in zip(seen[:-1], seen[1:]):
            if b - a - 1 >= min_len:
                errs.append(float(np.degrees((q_face[b] - q_face[a]) - (gt_face[b] - gt_face[a]))))
    return errs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("results_dir", nargs="?", default="outputs/demo/results")
    a = ap.parse_args()
    saved = sorted(Path(a.results_dir).glob("config.shard*.yaml"))
    methods = list_methods(a.results_dir) if Path(a.results_dir).is_dir() else []
    if not methods or not saved:
        print(f"{a.results_dir}: no optimize.py results with their config.shard*.yaml here; run `make demo` or "
              f"`python optimize.py ... results_dir={a.results_dir}` first", file=sys.stderr)
        sys.exit(2)
    cfg = OmegaConf.load(saved[0])
    scenes = load_dataset(cfg.dataset, cfg.body, cfg.get("data"))
    print(f"{'method':18s} " + " ".join(f"{c + ' W-MPJPE100':>22s}" for c in CLASSES)
          + f" {'all':>8s} {'chunk relative motion':>22s} {'chunk heading':>20s} {'unseen turns off > 180 deg':>28s}")
    for m in methods:
        per = {c: [] for c in CLASSES}
        rel: list[float] = []
        head: list[float] = []
        turns: list[float] = []
        for sc in scenes:
            path = Path(a.results_dir) / m / f"{sc.name}.npz"
            if not path.is_file():
                continue
            r = load_result(path, sc)
            for i, (p, cls) in enumerate(zip(sc.persons, frame_classes(sc))):
                f = np.asarray(p.frames)
                pj = torch.as_tensor(r.joints[i, f], dtype=torch.float64)
                if p.gt_joints is None or not bool(torch.isfinite(pj).all()):
                    continue
                e = w_mpjpe(pj, torch.as_tensor(p.gt_joints, dtype=torch.float64)).numpy()
                for k, c in enumerate(CLASSES):
                    per[c].append(e[cls == k])
            rel += chunk_relative_errors(sc, r.joints)
            head += chunk_heading_errors(sc, r.joints)
            turns += unseen_turn_errors(sc, r.joints)
        cells = []
        for c in CLASSES:
            x = np.concatenate(per[c]) if per[c] else np.zeros(0)
            cells.append(f"{x.mean():8.0f} mm ({len(x):6d} fr)" if len(x) else f"{'-':>22s}")
        scored = [x for v in per.values() for x in v]
        every = f"{np.concatenate(scored).mean():5.0f} mm" if scored else f"{'-':>8s}"
        relc = f"{np.mean(rel):.3f} m ({len(rel)} chunks)" if rel else "-"
        headc = f"{np.median(head):.1f} deg ({len(head)} chunks)" if head else "-"
        off = np.abs(np.asarray(turns)) > 180.0
        turnc = f"{int(off.sum())}/{len(turns)} (median {np.median(np.abs(turns)):.0f} deg)" if turns else "-"
        print(f"{m:18s} " + " ".join(cells) + f" {every} {relc:>22s} {headc:>20s} {turnc:>28s}", flush=True)


if __name__ == "__main__":
    main()
