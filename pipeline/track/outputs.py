"""Tracking outputs (DESIGN.md section 7): BVH, ASF/AMC, joints.csv, pose.npz, report.json, overlays.

Every file is written atomically (temporary file + rename), so an interrupted run leaves either the
previous version or the complete new one.
"""

from __future__ import annotations

import json
import platform
from pathlib import Path

import numpy as np

from pipeline import __version__
from pipeline.body.kinematics import joint_positions
from pipeline.body.loader import Body
from pipeline.core.atomic import atomic_save, atomic_write
from pipeline.io.asf_amc import write_asf_amc
from pipeline.io.bvh import write_bvh
from pipeline.io.joints_csv import JointPositions, write_joints_csv
from pipeline.track.export import poses_to_motion
from pipeline.track.tracker import TrackConfig, TrackRecord


def write_outputs(
    out: Path, record: TrackRecord, body: Body, config: TrackConfig, fps: float, extra: dict | None = None
) -> dict:
    """Write the motion files, joints, poses and the report; return the report."""
    out.mkdir(parents=True, exist_ok=True)
    sk = body.skeleton
    arr = record.arrays(sk.n_dofs)
    poses = arr["poses"]
    motion = poses_to_motion(poses, sk, fps)
    write_bvh(out / "motion.bvh", motion)
    write_asf_amc(out / "motion.asf", out / "motion.amc", motion)
    joints = joint_positions(poses, sk)
    write_joints_csv(out / "joints.csv", JointPositions(sk.joint_names, joints, arr["frames"]))
    atomic_save(
        out / "pose.npz",
        lambda fh: np.savez_compressed(fh, **arr, dof_names=np.asarray([d.name for d in sk.dofs])),
    )
    seconds = arr["seconds"]
    report = {
        "version": __version__,
        "python": platform.python_version(),
        "settings": {
            "particles": config.particles,
            "layers": config.layers,
            "likelihoods": list(config.likelihoods),
            "optimiser": config.optimiser,
            "popsize": config.cmaes_popsize if config.optimiser == "cmaes" else None,
            "temporal": config.temporal,
            "noise_scale": config.noise_scale,
            "beta": config.beta,
            "estimate": config.estimate,
            "long_side": config.long_side,
            "silhouettes": config.silhouettes,
            "seed": config.seed,
        },
        "body": body.kind,
        "fps": fps,
        "frames": [int(f) for f in arr["frames"]],
        "per_frame": {
            "seconds": seconds.tolist(),
            "evaluations": arr["evals"].tolist(),
            "energy": arr["energy"].tolist(),
            "spread_mean": arr["spread"].mean(axis=1).tolist() if len(poses) else [],
        },
        "totals": {
            "frames": int(len(poses)),
            "seconds": float(seconds.sum()),
            "seconds_per_frame": float(seconds.mean()) if len(seconds) else 0.0,
            "evaluations": int(arr["evals"].sum()),
        },
        **(extra or {}),
    }
    with atomic_write(out / "report.json") as fh:
        json.dump(report, fh, indent=1)
    return report
