"""Tracking outputs (DESIGN.md section 7): BVH, ASF/AMC, joints.csv, pose.npz, report.json, overlays.

The files are written complete into a hidden staging folder inside OUT and then renamed into OUT
together, so an interrupted run leaves the previous set or the complete new one (and the caller holds
OUT's lock, so no other run mixes its files in). Every result file is reproducible byte for byte (a
resumed run equals an uninterrupted one; ``.npz`` members carry a fixed date); wall-clock seconds go
to ``timings.json`` alone.
"""

from __future__ import annotations

import json
import platform
import shutil
import tempfile
from pathlib import Path

import numpy as np

from pipeline import __version__
from pipeline.body.kinematics import joint_positions
from pipeline.body.loader import Body
from pipeline.core.atomic import atomic_write, replace_all, save_npz
from pipeline.io.asf_amc import write_asf_amc
from pipeline.io.bvh import write_bvh
from pipeline.io.joints_csv import JointPositions, write_joints_csv
from pipeline.optimise import METHODS
from pipeline.track.export import poses_to_motion
from pipeline.track.tracker import TrackConfig, TrackRecord


def write_outputs(
    out: Path, record: TrackRecord, body: Body, config: TrackConfig, fps: float, extra: dict | None = None
) -> dict:
    """Write the motion files, joints, poses, the report and the timings; return the report with the
    timings added to its ``totals`` and ``per_frame`` (the file report.json holds no seconds)."""
    out.mkdir(parents=True, exist_ok=True)
    for stale in out.glob(".outputs.*.tmp"):  # a killed run's (the caller holds OUT's lock)
        shutil.rmtree(stale, ignore_errors=True)
    stage = Path(tempfile.mkdtemp(prefix=".outputs.", suffix=".tmp", dir=out))
    try:
        report, timings = _write_set(stage, record, body, config, fps, extra)
        replace_all(stage, out)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    report["per_frame"]["seconds"] = timings["per_frame_seconds"]
    report["totals"].update(seconds=timings["seconds"], seconds_per_frame=timings["seconds_per_frame"])
    return report


def timings_doc(seconds: list[float] | np.ndarray) -> dict:
    """The content of ``timings.json``: wall-clock seconds per frame and in all."""
    seconds = np.asarray(seconds, dtype=np.float64)
    return {
        "per_frame_seconds": [s if np.isfinite(s) else None for s in seconds.tolist()],
        "seconds": float(np.nansum(seconds)),
        "seconds_per_frame": float(np.nanmean(seconds)) if np.isfinite(seconds).any() else 0.0,
    }


def _write_set(
    out: Path, record: TrackRecord, body: Body, config: TrackConfig, fps: float, extra: dict | None
) -> tuple[dict, dict]:
    sk = body.skeleton
    arr = record.arrays(sk.n_dofs)
    poses = arr["poses"]
    motion = poses_to_motion(poses, sk, fps)
    write_bvh(out / "motion.bvh", motion)
    write_asf_amc(out / "motion.asf", out / "motion.amc", motion)
    joints = joint_positions(poses, sk)
    write_joints_csv(out / "joints.csv", JointPositions(sk.joint_names, joints, arr["frames"]))
    seconds = arr.pop("seconds")
    save_npz(out / "pose.npz", {**arr, "dof_names": np.asarray([d.name for d in sk.dofs])}, compress=True)
    report = {
        "version": __version__,
        "python": platform.python_version(),
        "settings": {
            "particles": config.particles,
            "layers": config.layers,
            "likelihoods": list(config.likelihoods),
            "optimiser": config.optimiser,
            # a generation's size where the method draws one (CMA-ES), else none
            "popsize": config.cmaes_popsize if METHODS[config.optimiser].population == "popsize" else None,
            "temporal": config.temporal,
            "noise_scale": config.noise_scale,
            "beta": config.beta,
            "estimate": config.estimate,
            "long_side": config.long_side,
            "silhouettes": config.silhouettes,
            "seed": config.seed,
            "recover": config.recover,
            "limb_search": list(config.limb_search),
            "limb_every": config.limb_every,
        },
        "body": body.kind,
        "fps": fps,
        "frames": [int(f) for f in arr["frames"]],
        "per_frame": {
            "evaluations": arr["evals"].tolist(),
            "recovered": arr["recovered"].tolist(),
            "energy": arr["energy"].tolist(),
            "spread_mean": arr["spread"].mean(axis=1).tolist() if len(poses) else [],
        },
        "totals": {
            "frames": int(len(poses)),
            "evaluations": int(arr["evals"].sum()),
        },
        **(extra or {}),
    }
    with atomic_write(out / "report.json") as fh:
        json.dump(report, fh, indent=1)
    timings = timings_doc(seconds)
    with atomic_write(out / "timings.json") as fh:
        json.dump(timings, fh, indent=1)
    return report, timings
