"""Colour likelihood with the blended texture vs a flat-coloured model (issue #8's check).

    .venv/bin/python scripts/compare_model_colours.py SESSION [--frames 0:8] [--particles 100] [--layers 6]

SESSION is a synthetic session with a MakeHuman performer (``mocap synth --subject ...``); its true
subject (``SESSION/gt/subject``) is copied, textured with ``mocap texture`` from frame 0, and tracked
with silhouettes + CIEDE2000 three times from the true first pose: model colours from the texture,
from the first-frame per-vertex blend, and flat (one mean colour per body segment, from the texture
colours). Prints the MPJPE of each.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from pipeline.body.kinematics import joint_positions  # noqa: E402
from pipeline.body.loader import load_body  # noqa: E402
from pipeline.cli import main as mocap  # noqa: E402
from pipeline.evaluate.metrics import mpjpe  # noqa: E402
from pipeline.io.joints_csv import read_joints_csv  # noqa: E402
from pipeline.io.motion import parse_frame_range  # noqa: E402
from pipeline.observe.observations import ObservationConfig, Observer  # noqa: E402
from pipeline.texture.model_colours import model_colours_lab  # noqa: E402
from pipeline.track.run import open_session  # noqa: E402
from pipeline.track.tracker import TrackConfig, Tracker  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("session", type=Path)
    ap.add_argument("--frames", default="0:8")
    ap.add_argument("--particles", type=int, default=100)
    ap.add_argument("--layers", type=int, default=6)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        subject = Path(tmp) / "subject"
        shutil.copytree(args.session / "gt" / "subject", subject)
        if mocap(["-q", "texture", str(args.session), "--subject", str(subject), "--no-preview"]) != 0:
            return 1
        body = load_body(subject)
        textured = model_colours_lab(subject)
        parts = body.mesh.vertex_parts
        flat = textured.copy()
        for p in np.unique(parts):
            flat[parts == p] = textured[parts == p].mean(axis=0)
        session = open_session(args.session)
        gt = read_joints_csv(args.session / "gt" / "joints.csv")
        start, stop = parse_frame_range(args.frames, session.n_frames)
        config = TrackConfig(
            particles=args.particles, layers=args.layers, likelihoods=("silhouette", "ciede2000")
        )
        for name, colours in (("texture", textured), ("vertex blend", None), ("flat per segment", flat)):
            tracker = Tracker(Observer(session, ObservationConfig(long_side=config.long_side)), body, config,
                              fps=session.fps, model_colours=colours)  # fmt: skip
            record = tracker.run(range(start, stop))
            arr = record.arrays(body.skeleton.n_dofs)
            pred = joint_positions(arr["poses"], body.skeleton)
            res = mpjpe(pred, arr["frames"], body.skeleton.joint_names, gt.positions, gt.frames, gt.names)
            print(f"{name:<18} MPJPE {res.mean:6.1f} +- {res.std:5.1f} mm (max {res.max:6.1f})", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
