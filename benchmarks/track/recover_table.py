#!/usr/bin/env python
# Usage: see benchmarks/track/README.md, "Recovering hard motion" (run with PYTHONPATH at the checkout).
"""MPJPE of `mocap track` outputs against a session's ground truth, as tracked (OUT/checkpoint.npz) and
as written (OUT/pose.npz, smoothed with --smooth rts): mean, max, frames over 60 and 100 mm.

    python benchmarks/track/recover_table.py SESSION OUT [OUT ...] [--json PATH]
"""

import argparse
import json

import numpy as np

from pipeline.body.kinematics import joint_positions
from pipeline.body.loader import load_body
from pipeline.evaluate.metrics import mpjpe
from pipeline.io.joints_csv import read_joints_csv

parser = argparse.ArgumentParser()
parser.add_argument("session")
parser.add_argument("outs", nargs="+")
parser.add_argument("--json")
args = parser.parse_args()
gt = read_joints_csv(f"{args.session}/gt/joints.csv")


def figures(frames, poses, skeleton):
    order = np.argsort(frames)
    pred = joint_positions(poses[order], skeleton)
    e = mpjpe(pred, frames[order], skeleton.joint_names, gt.positions, gt.frames, gt.names).per_frame_mm
    return {"mean_mm": float(e.mean()), "max_mm": float(e.max()), "over_60": int((e > 60).sum()),
            "over_100": int((e > 100).sum()), "per_frame_mm": [round(float(x), 1) for x in e]}  # fmt: skip


rows = []
print(
    f"{'run':<34} {'dir':<8} {'anchor':>6}  {'tracked: mean max >60 >100':<28} {'written: mean max >60 >100'}"
)
for out in args.outs:
    report = json.loads(open(f"{out}/report.json").read())
    sk = load_body(report["subject"]).skeleton
    ck, written = np.load(f"{out}/checkpoint.npz"), np.load(f"{out}/pose.npz")
    row = {"out": out, "direction": report["direction"], "anchor_frame": report["anchor_frame"],
           "smoothing": report["smoothing"], "tracked": figures(ck["frames"], ck["poses"], sk),
           "written": figures(written["frames"], written["poses"], sk)}  # fmt: skip
    rows.append(row)
    t, w = row["tracked"], row["written"]
    print(
        f"{out.rstrip('/').split('/')[-1]:<34} {row['direction']:<8} {str(row['anchor_frame']):>6}  "
        f"{t['mean_mm']:5.1f} {t['max_mm']:5.1f} {t['over_60']:3d} {t['over_100']:3d}             "
        f"{w['mean_mm']:5.1f} {w['max_mm']:5.1f} {w['over_60']:3d} {w['over_100']:3d}"
    )
if args.json:
    with open(args.json, "w") as fh:
        json.dump(rows, fh, indent=1)
