"""Per-joint tracking error, signed in the performer's own frame: how far each joint stands to the
left, in front and above the truth, on average over the frames.

The frame of each frame is the true body's: left = the true hip line (right to left hip joint)
made horizontal, forward = left x up (the side the body faces), up = +Z. A constant offset of a
joint along one of them is a placement bias (the body's joints sit elsewhere in its flesh than the
truth's), not tracking noise. Usage::

    python benchmarks/track/joint_bias.py GT_JOINTS_CSV JOINTS_CSV [JOINTS_CSV ...]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from pipeline.body.skeleton import load_skeleton
from pipeline.io.joints_csv import read_joints_csv


def body_axes(joints: np.ndarray, names: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """(F, 3) unit ``left`` (the hip line, horizontal) and ``forward`` (left x up) of (F, J, 3) joints."""
    left = joints[:, names.index("LeftUpLeg")] - joints[:, names.index("RightUpLeg")]
    left[:, 2] = 0.0
    left /= np.linalg.norm(left, axis=1, keepdims=True)
    return left, np.cross(left, [0.0, 0.0, 1.0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("truth", type=Path, help="SESSION/gt/joints.csv")
    ap.add_argument("runs", nargs="+", type=Path, help="tracked joints.csv files")
    args = ap.parse_args()
    sk = load_skeleton()
    evaluated = [sk.joint_names[j] if not isinstance(j, str) else j for j in sk.evaluation_joints]
    gt = read_joints_csv(args.truth)
    gt_frames, gt_names = list(gt.frames), list(gt.names)
    for path in args.runs:
        run = read_joints_csv(path)
        names = list(run.names)
        frames = [f for f in run.frames if f in gt_frames]
        G = gt.positions[[gt_frames.index(f) for f in frames]]
        P = run.positions[[list(run.frames).index(f) for f in frames]]
        left, forward = body_axes(G, gt_names)
        print(f"{path}: {len(frames)} frames; mm: mean |error|, mean signed (left, forward, up)")
        errors = []
        for name in evaluated:
            d = P[:, names.index(name)] - G[:, gt_names.index(name)]
            errors.append(np.linalg.norm(d, axis=1).mean())
            s = 1000 * np.array([np.sum(d * left, 1).mean(), np.sum(d * forward, 1).mean(), d[:, 2].mean()])
            print(f"  {name:13s} {1000 * errors[-1]:6.1f}   ({s[0]:+6.1f} {s[1]:+6.1f} {s[2]:+6.1f})")
        print(f"  {f'mean ({len(evaluated)})':13s} {1000 * np.mean(errors):6.1f}")


if __name__ == "__main__":
    main()
