"""Is a lost arm a search failure or a likelihood failure? The tracked pose against the same pose
with the true arm's DOFs, scored by the tracker's energy at its final layer.

    python benchmarks/track/arm_energy.py SESSION SUBJECT RUN [FRAMES]

``RUN``: a ``mocap track`` output folder (its ``checkpoint.npz``: the unsmoothed poses) tracked with
silhouettes + CIEDE2000 from ``SUBJECT``; ``FRAMES``: comma-separated (default: the 8 worst frames
and every 10th). Needs ``SESSION/gt/poses.npz`` (synthetic sessions). For each frame prints the
MPJPE and energy of the tracked pose, of it with the true left arm, the true right arm, both, and of
the true pose. Where the pose with a true arm scores lower than the tracked pose, the tracker's
search missed a better basin (pipeline/track/limb_search.py; figures in
benchmarks/track/README.md, "Session 9").
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from pipeline.body.kinematics import joint_positions
from pipeline.body.loader import load_body
from pipeline.io.joints_csv import read_joints_csv
from pipeline.observe.observations import ObservationConfig, Observer
from pipeline.texture.model_colours import model_colours_lab
from pipeline.track.run import open_session
from pipeline.track.tracker import TrackConfig, Tracker


def main(argv: list[str]) -> int:
    session_path, subject, run = (Path(a) for a in argv[:3])
    session, body = open_session(session_path), load_body(subject)
    ck = np.load(run / "checkpoint.npz")
    order = np.argsort(ck["frames"])
    frames, poses = ck["frames"][order], ck["poses"][order]
    gt = read_joints_csv(session_path / "gt" / "joints.csv")
    truth = np.load(session_path / "gt" / "poses.npz")["poses"]
    sk = body.skeleton
    true_joints = gt.positions[frames][:, [list(gt.names).index(n) for n in sk.joint_names]]
    dofs = [d.name for d in sk.dofs]
    arm = {s: [k for k, d in enumerate(dofs) if d.startswith(f"{s}_shoulder") or d == f"{s}_elbow_flexion"]
           for s in "lr"}  # fmt: skip
    cfg = TrackConfig(likelihoods=("silhouette", "ciede2000"), silhouettes="background", limb_search=())
    observer = Observer(session, ObservationConfig(long_side=cfg.long_side, silhouettes=cfg.silhouettes))
    colours = model_colours_lab(subject) if (subject / "texture.png").is_file() else None
    tracker = Tracker(observer, body, cfg, fps=session.fps, model_colours=colours)
    tracker.likelihood(int(frames[0]))  # without a texture the colours come from the first frame, as tracked
    if len(argv) > 3:
        picked = [int(np.flatnonzero(frames == int(f))[0]) for f in argv[3].split(",")]
    else:
        err = np.linalg.norm(joint_positions(poses, sk) - true_joints, axis=-1).mean(-1)
        picked = sorted(set(np.argsort(err)[::-1][:8].tolist()) | set(range(0, len(frames), 10)))
    print("frame  tracked mm / E | true left arm | true right arm | both arms | true pose")
    for i in picked:
        f = int(frames[i])
        lik = tracker.likelihood(f)
        lik.set_layer(cfg.layers - 1)
        cands = [poses[i].copy() for _ in range(4)] + [truth[f]]
        for c, keys in zip(cands[1:4], (arm["l"], arm["r"], arm["l"] + arm["r"]), strict=True):
            c[keys] = truth[f][keys]
        cands = np.stack(cands)
        e = lik(cands)
        mm = 1e3 * np.linalg.norm(joint_positions(cands, sk) - true_joints[i], axis=-1).mean(-1)
        print(f"{f:5d}  " + " | ".join(f"{a:5.1f} / {b:.4f}" for a, b in zip(mm, e, strict=True)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
