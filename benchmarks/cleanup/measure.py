"""Foot sliding before / after ``mocap clean`` on tracked synthetic sessions (benchmarks/cleanup/README.md).

For each ``SESSION:OUT`` pair (a session from ``mocap synth`` and its ``mocap track`` output):

- true contacts: :func:`pipeline.track.contacts.detect_contacts` on the ground-truth ankles
  (``SESSION/gt/joints.csv``), so every variant is measured on the same frames;
- slide per contact (mm, horizontal path length of the ankle over the contact) of the ground truth,
  the raw tracked motion, and the tracked motion cleaned with each variant;
- MPJPE (mm, the 16 named joints, absolute) of each variant against the ground truth, so a clean-up
  that pins feet in the wrong place shows;
- contacts the clean-up detected on the tracked motion.

    PYTHONPATH=. python benchmarks/cleanup/measure.py SESSION:OUT [SESSION:OUT ...] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from pipeline.io.bvh import read_bvh
from pipeline.io.joints_csv import read_joints_csv
from pipeline.io.motion_fk import forward_kinematics
from pipeline.track.cleanup import CleanConfig, clean_motion
from pipeline.track.contacts import ContactConfig, detect_contacts, foot_slide

JOINTS16 = (
    "Hips LeftUpLeg LeftLeg LeftFoot RightUpLeg RightLeg RightFoot Spine1 Neck Head LeftArm "
    "LeftForeArm LeftHand RightArm RightForeArm RightHand"
).split()
VARIANTS = {
    "raw": None,
    "feet": CleanConfig(),
    "feet, speed 0.3 m/s": CleanConfig(contact=ContactConfig(speed=0.3)),
    "feet, blend 8": CleanConfig(contact=ContactConfig(blend=8)),
    "lowpass 6 Hz": CleanConfig(feet=False, lowpass=6.0),
    "lowpass 6 Hz + feet": CleanConfig(lowpass=6.0),
}


def _positions(motion, names):
    p = forward_kinematics(motion.skeleton, motion.values)
    return p[:, [motion.skeleton.names.index(n) for n in names]]


def measure(session: Path, out: Path) -> dict:
    gt = read_joints_csv(session / "gt" / "joints.csv")
    raw = read_bvh(out / "motion.bvh")
    frames = np.asarray(gt.frames)
    gidx = [list(gt.names).index(n) for n in JOINTS16]
    g = gt.positions[:, gidx]
    fps = raw.fps
    true = {s: detect_contacts(g[:, JOINTS16.index(s)], fps) for s in ("LeftFoot", "RightFoot")}
    rec = {
        "session": str(session),
        "out": str(out),
        "frames": int(raw.num_frames),
        "true_contacts": {k: v for k, v in true.items()},
        "gt_slide_mm": float(
            np.mean(np.concatenate([foot_slide(g[:, JOINTS16.index(s)], c) for s, c in true.items()]))
        ),
        "variants": {},
    }
    for name, cfg in VARIANTS.items():
        if cfg is None:
            m, detected = raw, None
        else:
            res = clean_motion(raw, cfg)
            m, detected = res.motion, sum(len(c) for c in res.contacts.values()) if cfg.feet else None
        p = _positions(m, JOINTS16)[: len(frames)]
        slides = np.concatenate([foot_slide(p[:, JOINTS16.index(s)], c) for s, c in true.items()])
        err = np.linalg.norm(p - g[: len(p)], axis=-1).mean(axis=1) * 1000
        rec["variants"][name] = {
            "slide_mean_mm": float(slides.mean()),
            "slide_median_mm": float(np.median(slides)),
            "slide_max_mm": float(slides.max()),
            "mpjpe_mm": float(err.mean()),
            "detected_contacts": detected,
        }
    return rec


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("pairs", nargs="+", metavar="SESSION:OUT")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    recs = []
    for pair in args.pairs:
        s, o = pair.split(":")
        recs.append(measure(Path(s), Path(o)))
    for r in recs:
        n = sum(len(c) for c in r["true_contacts"].values())
        print(
            f"\n{r['out']}: {r['frames']} frames, {n} true contacts, ground truth slides "
            f"{r['gt_slide_mm']:.1f} mm per contact"
        )
        print("| variant | slide mean (mm) | median | max | MPJPE (mm) | contacts detected |")
        print("|---|---|---|---|---|---|")
        for k, v in r["variants"].items():
            print(
                f"| {k} | {v['slide_mean_mm']:.1f} | {v['slide_median_mm']:.1f} | {v['slide_max_mm']:.1f} | "
                f"{v['mpjpe_mm']:.1f} | {'' if v['detected_contacts'] is None else v['detected_contacts']} |"
            )
    if args.json:
        args.json.write_text(json.dumps(recs, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
