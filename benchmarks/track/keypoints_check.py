#!/usr/bin/env python
# Usage: PYTHONPATH=<checkout> python benchmarks/track/keypoints_check.py SESSION... [--json PATH]
"""``mocap segment``'s output on synthetic sessions against their ground truth (issue 15, item 2).

Per session and camera, over the frames the landmarks cover:

- ``inside``: share of the visible landmarks (visibility >= 0.5) that lie inside the ground-truth
  mask (``SESSION/gt/masks``), and ``inside_near`` within 1 % of the image diagonal of it;
- ``iou``: the segment mask (``SESSION/masks``) against the ground-truth mask;
- ``no_person``: frames where the detector found nobody (or the view was dropped);
- ``swapped``: frames where the limbs' landmarks lie nearer the other side's true joints
  (hips, knees, ankles, shoulders, elbows, wrists projected) than their own: a left/right swap.
"""

import argparse
import json
import sys

import cv2
import numpy as np

from pipeline.io.joints_csv import read_joints_csv
from pipeline.observe.keypoints import landmark_index, load_session_keypoints
from pipeline.observe.segment import mask_path
from pipeline.track.run import open_session

PAIRS = [("hip", "UpLeg"), ("knee", "Leg"), ("ankle", "Foot"), ("shoulder", "Arm"), ("elbow", "ForeArm"),
         ("wrist", "Hand")]  # fmt: skip


def check(path: str) -> dict:
    session = open_session(path)
    kp = load_session_keypoints(session.root, session.cameras, session.n_frames)
    if kp is None:
        sys.exit(f"{path}: no keypoints; run mocap segment first")
    gt = read_joints_csv(session.gt_path)
    frames = [int(f) for f in gt.frames if np.isfinite(kp.xy[:, int(f)]).any()]
    out = {}
    for c, cam in enumerate(session.cameras):
        w, h = cam.size
        near = max(1, round(0.01 * np.hypot(w, h)))
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * near + 1, 2 * near + 1))
        n_vis = n_in = n_near = 0
        ious, no_person, swapped = [], 0, 0
        for f in frames:
            truth = cv2.imread(str(session.root / "gt" / "masks" / cam.name / f"{f:06d}.png"), 0) > 127
            seg_path = mask_path(session.root, cam.name, f)
            if seg_path.is_file():
                seg = cv2.imread(str(seg_path), 0) > 127
                ious.append((seg & truth).sum() / max((seg | truth).sum(), 1))
            xy, vis = kp.xy[c, f], kp.visibility[c, f]
            if not np.isfinite(xy).any():
                no_person += 1
                continue
            ok = (vis >= 0.5) & np.isfinite(xy).all(-1)
            px = np.round(xy[ok]).astype(int)
            inside_img = (px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h)
            px = px[inside_img]
            dil = cv2.dilate(truth.astype(np.uint8), kernel) > 0
            n_vis += int(ok.sum())
            n_in += int(truth[px[:, 1], px[:, 0]].sum())
            n_near += int(dil[px[:, 1], px[:, 0]].sum())
            k = list(gt.frames).index(f)
            own = other = 0.0
            for lm, joint in PAIRS:
                for a, b in (("left", "right"), ("right", "left")):
                    p = xy[landmark_index(f"{a}_{lm}")]
                    same = gt.positions[k, gt.names.index(a.capitalize() + joint)]
                    opp = gt.positions[k, gt.names.index(b.capitalize() + joint)]
                    uv = cam.project(np.stack([same, opp]))
                    own += float(np.linalg.norm(p - uv[0]))
                    other += float(np.linalg.norm(p - uv[1]))
            swapped += bool(other < own)
        out[cam.name] = {
            "frames": len(frames),
            "inside": round(n_in / max(n_vis, 1), 4),
            "inside_near": round(n_near / max(n_vis, 1), 4),
            "iou": round(float(np.mean(ious)), 4) if ious else None,
            "no_person": no_person,
            "swapped": swapped,
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sessions", nargs="+")
    ap.add_argument("--json")
    args = ap.parse_args()
    res = {}
    print(f"{'session':<34} {'camera':<7} {'inside':>7} {'near':>7} {'IoU':>7} {'none':>5} {'swap':>5}")
    for s in args.sessions:
        res[s] = check(s)
        for cam, r in res[s].items():
            iou = "-" if r["iou"] is None else f"{r['iou']:.3f}"
            print(f"{s.rstrip('/').split('/')[-1]:<34} {cam:<7} {r['inside']:7.3f} {r['inside_near']:7.3f} "
                  f"{iou:>7} {r['no_person']:5d} {r['swapped']:5d}")  # fmt: skip
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=1)


if __name__ == "__main__":
    main()
