"""Per-limb error of a ``mocap init`` SUBJECT's first pose (the anchor frame's) against the session's truth.

    PYTHONPATH=TREE python benchmarks/init/init_error.py SESSION SUBJECT [SUBJECT ...]

The pose is the SUBJECT's ``initial_pose`` on its own fitted body (``init/summary.json``'s anchor frame;
the fitted frame without ``--anchor``); the truth ``SESSION/gt/poses.npz``
on the true body. Prints the fitted height, the mean over the joints and the segments' end joints
(benchmarks/init/limb_starts.py's LIMBS), in mm.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    from limb_starts import LIMBS

    from pipeline.body.kinematics import joint_positions
    from pipeline.body.loader import load_body

    session = Path(argv[0])
    true_body = load_body(session / "gt" / "subject")
    gt = np.load(session / "gt" / "poses.npz")
    for subject in map(Path, argv[1:]):
        body = load_body(subject)
        summary = json.loads((subject / "init" / "summary.json").read_text())
        frame = int((summary.get("anchor") or {}).get("anchor_frame", summary["frame"]))
        true = gt["poses"][list(gt["frames"]).index(frame)]
        names = list(body.skeleton.joint_names)
        err = 1000 * np.linalg.norm(joint_positions(body.initial_pose[None], body.skeleton)[0]
                                    - joint_positions(true[None], true_body.skeleton)[0], axis=1)  # fmt: skip
        limbs = {k: round(float(err[names.index(j)])) for k, j in LIMBS.items()}
        height = round(summary["standing_height_m"], 3)
        print(json.dumps({"subject": str(subject), "frame": frame, "height_m": height,
                          "mean": round(float(err.mean())), **limbs}))  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
