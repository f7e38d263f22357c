#!/usr/bin/env python
# Usage: see benchmarks/track/README.md, "The widened set" (run with PYTHONPATH at the checkout).
"""Is a failure the likelihood's or the search's? Per frame, the final-layer energy of the tracked pose
against the energy of the true pose put on the fitted body (the true joint angles, the root translation
moved by the difference of the two bodies' rest pelvis positions), with the MPJPE of the tracked pose.

A frame where the tracked pose has the lower energy while its error is large is the likelihood's fault
(the search found a better minimum of the wrong energy); one where the true pose is lower is the
search's (the optimiser did not reach it).

    python benchmarks/track/energy_check.py SESSION SUBJECT OUT [--likelihood silhouette+ciede2000]
        [--frames 0:30] [--json PATH]

``OUT`` is a ``mocap track`` output (its ``checkpoint.npz``: the poses as tracked, before smoothing).
"""

import argparse
import json

import numpy as np

from pipeline.body.kinematics import joint_positions
from pipeline.body.loader import load_body
from pipeline.evaluate.metrics import mpjpe
from pipeline.io.joints_csv import read_joints_csv
from pipeline.observe.observations import ObservationConfig, Observer
from pipeline.track.run import open_session
from pipeline.track.tracker import TrackConfig, Tracker

parser = argparse.ArgumentParser()
parser.add_argument("session")
parser.add_argument("subject")
parser.add_argument("out")
parser.add_argument("--likelihood", default="silhouette+ciede2000")
parser.add_argument("--silhouettes", default="background")
parser.add_argument("--frames", default=None, help="A:B (default: the tracked frames)")
parser.add_argument("--json")
args = parser.parse_args()

session = open_session(args.session)
body = load_body(args.subject)
sk = body.skeleton
truth_body = load_body(f"{args.session}/gt/subject")
gt_poses = np.load(f"{args.session}/gt/poses.npz")
ck = np.load(f"{args.out}/checkpoint.npz")
order = np.argsort(ck["frames"])
frames, tracked = ck["frames"][order], ck["poses"][order]
if args.frames:
    a, b = (int(v) for v in args.frames.split(":"))
    keep = (frames >= a) & (frames < b)
    frames, tracked = frames[keep], tracked[keep]
true = gt_poses["poses"][[list(gt_poses["frames"]).index(int(f)) for f in frames]].copy()
# the true joint angles on the fitted body; its pelvis where the true pelvis is
true[:, 0:3] += truth_body.skeleton.rest_positions[0] - sk.rest_positions[0]

cfg = TrackConfig(likelihoods=args.likelihood, silhouettes=args.silhouettes)
observer = Observer(session, ObservationConfig(long_side=cfg.long_side, silhouettes=cfg.silhouettes))
# the colours the run tracked with (blended from its first frame, or the subject's texture)
model_colours = ck["model_colours"] if cfg.needs_colour and "model_colours" in ck else None
tracker = Tracker(observer, body, cfg, fps=session.fps, model_colours=model_colours)
gt = read_joints_csv(f"{args.session}/gt/joints.csv")


def error_mm(poses):
    pred = joint_positions(poses, sk)
    return mpjpe(pred, frames, sk.joint_names, gt.positions, gt.frames, gt.names).per_frame_mm


err_tracked, err_true = error_mm(tracked), error_mm(true)
rows = []
print(f"{'frame':>5} {'E tracked':>10} {'E true':>8} {'mm tracked':>10} {'mm true-on-fit':>14}  lower")
for k, f in enumerate(frames):
    lik = tracker.likelihood(int(f))
    lik.set_layer(cfg.layers - 1)
    e_tr, e_true = (float(v) for v in lik(np.stack([tracked[k], true[k]])))
    who = "tracked" if e_tr < e_true else "true"
    rows.append({"frame": int(f), "energy_tracked": e_tr, "energy_true": e_true,
                 "mm_tracked": float(err_tracked[k]), "mm_true_on_fit": float(err_true[k])})  # fmt: skip
    print(f"{int(f):5d} {e_tr:10.4f} {e_true:8.4f} {err_tracked[k]:10.1f} {err_true[k]:14.1f}  {who}")
bad = [r for r in rows if r["mm_tracked"] > 60]
if bad:
    n = sum(r["energy_tracked"] < r["energy_true"] for r in bad)
    print(f"frames over 60 mm: {len(bad)}; the tracked pose has the lower energy in {n} (likelihood), "
          f"the true pose in {len(bad) - n} (search)")  # fmt: skip
if args.json:
    with open(args.json, "w") as fh:
        json.dump({"session": args.session, "subject": args.subject, "out": args.out,
                   "likelihood": args.likelihood, "frames": rows}, fh, indent=1)  # fmt: skip
