#!/usr/bin/env python
# Usage: PYTHONPATH=<checkout> python benchmarks/track/anchor_check.py SESSION SUBJECT
"""The anchor candidates of a ``mocap init --anchor auto`` SUBJECT, and the shape frames' poses, against
the session's truth; and which frame the anchor rule picks when the shape frames' full-budget poses are
candidates as they are (``select_anchor(known=)``, session 7).

For every stored pose (``init/summary.json``: ``anchor.candidates`` and ``shape_fit.per_frame``) it
prints the init's energy (``pose_energy``: the whole-pose XOR at the sharpest layer), the lowest foot
and the MPJPE against ``SESSION/gt/poses.npz`` with its four worst joints (mm); then the anchor the
SUBJECT holds and the one the rule picks from all of them. It renders one energy evaluation per pose.
"""

import json
import sys

import numpy as np

from pipeline.body.kinematics import forward_kinematics
from pipeline.body.loader import load_body
from pipeline.observe.observations import ObservationConfig, Observer
from pipeline.track.anchor import choose_anchor, lowest_foot, pose_energy
from pipeline.track.init import InitConfig
from pipeline.track.run import open_session


def joints(body, pose: np.ndarray) -> np.ndarray:
    return forward_kinematics(np.asarray(pose, dtype=np.float64)[None], body.skeleton)[0][:, :3, 3]


def main(session: str, subject: str) -> None:
    summary = json.load(open(f"{subject}/init/summary.json", encoding="utf-8"))
    body, truth_body = load_body(subject), load_body(f"{session}/gt/subject")
    truth = np.load(f"{session}/gt/poses.npz")["poses"]
    names = list(body.skeleton.evaluation_joint_names)
    ours = [body.skeleton.joint_names.index(n) for n in names]
    theirs = [truth_body.skeleton.joint_names.index(n) for n in names]
    config = InitConfig()
    observer = Observer(open_session(session), ObservationConfig(long_side=config.long_side,
                                                                 silhouettes="background"))  # fmt: skip
    rows = [("candidate", c["frame"], np.asarray(c["pose"])) for c in summary["anchor"]["candidates"]]
    rows += [("shape frame", r["frame"], np.asarray(r["pose"])) for r in summary["shape_fit"]["per_frame"]]
    pick: dict[int, tuple[float, float]] = {}
    for kind, frame, pose in rows:
        e = float(pose_energy(observer, body, frame, pose, config)[0])
        h = float(lowest_foot(body, pose[None])[0])
        diff = joints(body, pose)[ours] - joints(truth_body, truth[frame])[theirs]
        err = np.linalg.norm(diff, axis=1) * 1000
        worst = " ".join(f"{names[j]} {err[j]:.0f}" for j in np.argsort(err)[::-1][:4])
        print(f"{kind:11s} {frame:4d}  E {e:.3f}  foot {h:+.3f} m  MPJPE {err.mean():6.1f}  ({worst})")
        if kind == "shape frame" or frame not in pick:
            pick[frame] = (e, h)
    frames = sorted(pick)
    new = frames[choose_anchor([pick[f][0] for f in frames], [pick[f][1] for f in frames])]
    print(f"anchor held: {summary['anchor']['anchor_frame']}; with the shape frames as candidates: {new}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
