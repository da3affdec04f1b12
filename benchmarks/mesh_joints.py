"""How far the anny mesh's joint centres lie from the kinematic joints over real motion (BVH files).

    python benchmarks/mesh_joints.py [--bvh-dir ../shared/data/bvh] [--files 6] [--stride 10]
                                     [--source anny|base] [--cache-dir .cache/glamr]

The joints of ``body=anny`` are the skeleton's joints (identical by construction); the mesh's joint centres
(fixed vertex combinations around each joint, exact at rest) show how far skinning moves the surface away
from them in a pose. Prints mean / 95th percentile / max in cm, over all joints and per joint group, and the
lowest sole vertex against the lowest foot joint.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

GROUPS = {"legs": (1, 2, 4, 5, 7, 8, 10, 11), "torso": (0, 3, 6, 9, 12, 15), "arms": (13, 14, 16, 17, 18, 19),
          "hands": (20, 21, 22, 23)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--bvh-dir", default="../shared/data/bvh")
    ap.add_argument("--files", type=int, default=6, help="files per sub-folder")
    ap.add_argument("--stride", type=int, default=10, help="every n-th frame")
    ap.add_argument("--source", default="anny", choices=["anny", "base"])
    ap.add_argument("--cache-dir", default=".cache/glamr")
    args = ap.parse_args()

    from glamr.body.anny import AnnyBodyModel, load_template
    from glamr.data.bvh import load_bvh

    body = AnnyBodyModel(load_template(args.cache_dir, args.source))
    files = []
    for sub in sorted(Path(args.bvh_dir).iterdir()):
        if sub.is_dir():
            files += sorted(sub.glob("*.bvh"))[: args.files]
    if not files:
        raise SystemExit(f"no .bvh files under {args.bvh_dir}")
    d_all, soles = [], []
    frames = 0
    for f in files:
        seq = load_bvh(f, body.skeleton)
        s = slice(None, None, args.stride)
        bp, ro, tr = (torch.as_tensor(np.asarray(a)[s], dtype=torch.float32)
                      for a in (seq.body_pose, seq.root_orient, seq.trans))
        with torch.no_grad():
            for a in range(0, bp.shape[0], 64):
                out = body(bp[a:a + 64], ro[a:a + 64], None, tr[a:a + 64])
                d_all.append((body.joint_centres(out.vertices) - out.joints).norm(dim=-1).numpy())
                low_joint = out.joints[:, [7, 8, 10, 11], 2].min(-1).values
                low_sole = torch.cat([out.vertices[:, fv, 2] for fv in body.foot_vertices], -1).min(-1).values
                soles.append((low_joint - low_sole).numpy())
        frames += bp.shape[0]
    d = np.concatenate(d_all) * 100
    print(f"{len(files)} BVH files, {frames} poses (every {args.stride}th frame), template {args.source}")
    print(f"mesh joint centre - joint (cm): mean {d.mean():.2f}, p95 {np.percentile(d, 95):.2f}, max {d.max():.2f}")
    for name, idx in GROUPS.items():
        g = d[:, idx]
        print(f"  {name:6s} mean {g.mean():.2f}, p95 {np.percentile(g, 95):.2f}, max {g.max():.2f}")
    s = np.concatenate(soles) * 100
    print(f"lowest foot joint above the lowest sole vertex (cm): median {np.median(s):.2f}, "
          f"[p5, p95] [{np.percentile(s, 5):.2f}, {np.percentile(s, 95):.2f}]")


if __name__ == "__main__":
    main()
