#!/usr/bin/env python
# Usage: see benchmarks/track/README.md, "Recovering hard motion" (run with PYTHONPATH at the checkout).
"""``mocap init --anchor auto`` on a session with ground truth, the cost of each phase in CPU seconds of
this process (the init's stages, then the anchor's candidates and refit), and every candidate's pose
against the truth (MPJPE, the true lowest foot).

    python benchmarks/track/anchor_init.py SESSION SUBJECT_OUT [--seed N] [--json PATH]
"""

import argparse
import json
import time

import numpy as np

from pipeline.body.kinematics import joint_positions
from pipeline.body.loader import load_body
from pipeline.evaluate.metrics import mpjpe
from pipeline.io.joints_csv import read_joints_csv
from pipeline.track.anchor import AnchorConfig, lowest_foot
from pipeline.track.init import InitConfig, run_init

parser = argparse.ArgumentParser()
parser.add_argument("session")
parser.add_argument("subject")
parser.add_argument("--json")
parser.add_argument("--seed", type=int, default=0)
args = parser.parse_args()

marks = {"start": time.process_time()}


def anchor_progress(done, total, message=""):
    if done == 0:
        marks["init"] = time.process_time()
    if done == total:
        marks["candidates"] = time.process_time()


summary = run_init(args.session, args.subject, config=InitConfig(seed=args.seed), anchor=AnchorConfig(),
                   anchor_progress=anchor_progress)  # fmt: skip
marks["end"] = time.process_time()
body = load_body(args.subject)
truth_body = load_body(f"{args.session}/gt/subject")
gt = read_joints_csv(f"{args.session}/gt/joints.csv")
truth = np.load(f"{args.session}/gt/poses.npz")
true_frames = [int(f) for f in truth["frames"]]


def error_mm(frame, pose):
    pred = joint_positions(np.asarray(pose)[None], body.skeleton)
    return float(
        mpjpe(
            pred, np.array([frame]), body.skeleton.joint_names, gt.positions, gt.frames, gt.names
        ).per_frame_mm[0]
    )


rows = []
for c in summary["anchor"]["candidates"]:
    true_foot = float(lowest_foot(truth_body, truth["poses"][true_frames.index(c["frame"])][None])[0])
    rows.append(
        {k: c[k] for k in ("frame", "energy", "lowest_foot_m", "on_ground")}
        | {"true_lowest_foot_m": true_foot, "mpjpe_mm": error_mm(c["frame"], c["pose"])}
    )
doc = json.loads(open(f"{args.subject}/subject.json").read())
result = {
    "session": args.session,
    "cpu_s": {
        "init": marks["init"] - marks["start"],
        "candidates": marks["candidates"] - marks["init"],
        "refit": marks["end"] - marks["candidates"],
    },
    "fitted": {"frame": doc["fitted_frame"], "mpjpe_mm": error_mm(doc["fitted_frame"], doc["fitted_pose"])},
    "anchor": {
        "frame": doc["anchor_frame"],
        "mpjpe_mm": error_mm(doc["anchor_frame"], doc["initial_pose"]),
        "refit": summary["anchor"]["refit"],
    },
    "candidates": rows,
}
cpu = result["cpu_s"]
print(
    f"CPU s: init {cpu['init']:.0f}, candidates {cpu['candidates']:.0f}, refit {cpu['refit']:.0f} "
    f"(anchor / init = {(cpu['candidates'] + cpu['refit']) / cpu['init']:.2f})"
)
print(
    f"fitted frame {result['fitted']['frame']}: {result['fitted']['mpjpe_mm']:.1f} mm; "
    f"anchor frame {result['anchor']['frame']}: {result['anchor']['mpjpe_mm']:.1f} mm"
)
print("frame  energy  foot(fit)  foot(true)  ground  MPJPE")
for r in rows:
    print(
        f"{r['frame']:5d}  {r['energy']:.3f}  {r['lowest_foot_m']:+.3f}     {r['true_lowest_foot_m']:+.3f}"
        f"      {'yes' if r['on_ground'] else 'no ':3s}   {r['mpjpe_mm']:.1f}"
    )
if args.json:
    with open(args.json, "w") as fh:
        json.dump(result, fh, indent=1)
