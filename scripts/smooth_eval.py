"""Smooth tracked outputs offline (pipeline.track.rts_smoother.rts_smooth) and compare MPJPE before / after.

    python scripts/smooth_eval.py OUT_DIR [OUT_DIR ...]

Each OUT_DIR is a ``mocap track`` output (``pose.npz``, ``report.json`` naming its session and
subject); the session needs ground truth (``SESSION/gt/joints.csv``). Prints one line per output.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from pipeline.body.kinematics import joint_positions
from pipeline.body.loader import load_body
from pipeline.evaluate.metrics import mpjpe
from pipeline.io.joints_csv import read_joints_csv
from pipeline.track.rts_smoother import rts_smooth


def evaluate(out: Path, spread_scale: float = 1.0) -> tuple[float, float, float, float]:
    rep = json.loads((out / "report.json").read_text())
    z = np.load(out / "pose.npz")
    sk = load_body(rep["subject"]).skeleton
    gt = read_joints_csv(Path(rep["session"]) / "gt" / "joints.csv")
    periodic = np.array([d.kind == "rotation" for d in sk.dofs])
    res = []
    for poses in (
        z["poses"],
        rts_smooth(z["poses"], z["spread"], spread_scale=spread_scale, periodic=periodic),
    ):
        r = mpjpe(joint_positions(poses, sk), z["frames"], sk.joint_names, gt.positions, gt.frames, gt.names)
        res += [float(r.per_frame_mm.mean()), float(r.per_frame_mm.max())]
    return tuple(res)


if __name__ == "__main__":
    print(f"{'output':<50} {'raw mean':>9} {'raw max':>8} {'smoothed':>9} {'max':>8}")
    for arg in sys.argv[1:]:
        m0, x0, m1, x1 = evaluate(Path(arg))
        print(f"{arg:<50} {m0:9.1f} {x0:8.1f} {m1:9.1f} {x1:8.1f}")
