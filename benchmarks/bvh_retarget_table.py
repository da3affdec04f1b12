"""Issue 23's retargeting table: joints mapped, bone-direction error, twist error and root speed for three
real skeletons, through the project's own importer (auto joint maps, no rewriting).

    python benchmarks/bvh_retarget_table.py [--shared ../shared/data/bvh]

Skeletons: CMU Poser-style (cmu_dance), the same clips renamed to the cmuconvert / 3ds Max naming
(``Hips/LeftHip/LeftKnee/...``, written to a temporary folder), Maya/MotionBuilder six-channel (Bandai).
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from benchmarks_bvh_rename import rename_to_cmuconvert  # noqa: E402


def main() -> None:
    from glamr.body import SkeletonBodyModel
    from glamr.data.inspect import inspect_file

    ap = argparse.ArgumentParser()
    ap.add_argument("--shared", default=str(Path(__file__).resolve().parents[2] / "shared" / "data" / "bvh"))
    ap.add_argument("--only", choices=("poser", "cmuconvert", "bandai"), nargs="*", default=None)
    args = ap.parse_args()
    shared = Path(args.shared)
    cmu = sorted((shared / "cmu_dance").glob("*.bvh"))
    bandai = sorted((shared / "bandai_locomotion").glob("*.bvh"))
    body = SkeletonBodyModel()
    with tempfile.TemporaryDirectory() as tmp:
        renamed = [rename_to_cmuconvert(f, Path(tmp) / f"{f.stem}_cmuconvert.bvh") for f in cmu] \
            if not args.only or "cmuconvert" in args.only else []
        groups = {"CMU Poser-style, auto": cmu, "cmuconvert / 3ds Max naming, auto": renamed,
                  "Maya/MotionBuilder six-channel (Bandai), auto": bandai}
        keys = dict(zip(("poser", "cmuconvert", "bandai"), groups))
        groups = {keys[k]: groups[keys[k]] for k in (args.only or keys)}
        print("| source, settings | files | joints mapped | bone-direction error | hinge twist error | "
              "frame twist error | root speed (imported / raw) | walk speed (m/s) |")
        print("|---|---:|---|---:|---:|---:|---:|---:|")
        for label, files in groups.items():
            infos = [inspect_file(f, body) for f in files]
            ok = [i for i in infos if "check" in i]
            mapped = sorted({i["map_coverage"][0] for i in ok})
            walk = [i["speed"] for i in ok if "_walk" in Path(i["file"]).name]
            speed = (f"{np.min(walk):.2f}-{np.max(walk):.2f} (median {np.median(walk):.2f})" if walk else "-")
            print(f"| {label} | {len(ok)}/{len(infos)} | {'/'.join(map(str, mapped))}/24 | "
                  f"{np.mean([i['check']['bone_deg'] for i in ok]):.2f} deg (max "
                  f"{np.max([i['check']['bone_max_deg'] for i in ok]):.1f}) | "
                  f"{np.nanmean([i['check']['hinge_twist_deg'] for i in ok]):.2f} deg | "
                  f"{np.nanmean([i['check']['frame_twist_deg'] for i in ok]):.2f} deg | "
                  f"{np.min([i['leg_ratio'] for i in ok]):.3f}-{np.max([i['leg_ratio'] for i in ok]):.3f} | {speed} |")


if __name__ == "__main__":
    main()
