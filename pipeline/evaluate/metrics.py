"""Error metrics of the evaluation protocol (DESIGN.md section 9).

Mean per-joint position error (MPJPE) over the 16 named joints, in millimetres, absolute (no
alignment), per frame; summarised as mean +- std, median, max and the share of frames over 100 mm,
the way HumanEva results are reported ("mean +- std mm").

Conventions: positions are metres in the world frame of the calibration; frames are matched by their
frame numbers (the first column of ``joints.csv``), joints by name.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.core.errors import InputError

EVALUATION_JOINTS: tuple[str, ...] = (
    "Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "RightUpLeg", "RightLeg", "RightFoot",
    "Spine1", "Neck", "Head", "LeftArm", "LeftForeArm", "LeftHand", "RightArm", "RightForeArm",
    "RightHand",
)  # fmt: skip

OVER_THRESHOLD_MM = 100.0


@dataclass(frozen=True)
class MPJPEResult:
    """Summary of per-frame MPJPE.

    Attributes
    ----------
    frames : (F,) int, the frame numbers evaluated (present in both prediction and ground truth).
    per_frame_mm : (F,) float64, mean error over the joints of each frame, millimetres.
    per_joint_mm : joint name -> mean error of that joint over all frames, millimetres.
    joints : names of the joints evaluated.
    """

    frames: np.ndarray
    per_frame_mm: np.ndarray
    per_joint_mm: dict[str, float]
    joints: tuple[str, ...]

    @property
    def mean(self) -> float:
        return float(np.mean(self.per_frame_mm))

    @property
    def std(self) -> float:
        return float(np.std(self.per_frame_mm))

    @property
    def median(self) -> float:
        return float(np.median(self.per_frame_mm))

    @property
    def max(self) -> float:
        return float(np.max(self.per_frame_mm))

    @property
    def share_over_100mm(self) -> float:
        return float(np.mean(self.per_frame_mm > OVER_THRESHOLD_MM))

    def to_dict(self) -> dict:
        """A JSON-ready record: summary figures, per-joint means and the per-frame series."""
        return {
            "frames": int(len(self.frames)),
            "mpjpe_mean_mm": self.mean,
            "mpjpe_std_mm": self.std,
            "mpjpe_median_mm": self.median,
            "mpjpe_max_mm": self.max,
            "share_frames_over_100mm": self.share_over_100mm,
            "per_joint_mean_mm": dict(self.per_joint_mm),
            "per_frame": {"frame": [int(f) for f in self.frames], "mpjpe_mm": self.per_frame_mm.tolist()},
            "joints": list(self.joints),
        }


def mpjpe(
    pred: np.ndarray,
    pred_frames: np.ndarray,
    pred_joints: tuple[str, ...] | list[str],
    gt: np.ndarray,
    gt_frames: np.ndarray,
    gt_joints: tuple[str, ...] | list[str],
    joints: tuple[str, ...] = EVALUATION_JOINTS,
) -> MPJPEResult:
    """MPJPE of a prediction against ground truth, matched by frame number and joint name.

    Parameters
    ----------
    pred : (F1, J1, 3) float64, metres.
    pred_frames : (F1,) int frame numbers of ``pred``.
    pred_joints : J1 joint names of ``pred``.
    gt : (F2, J2, 3) float64, metres.
    gt_frames : (F2,) int frame numbers of ``gt``.
    gt_joints : J2 joint names of ``gt``.
    joints : the joints to evaluate (default: the 16 named joints of DESIGN.md section 4).

    Raises
    ------
    InputError if a joint is missing from either side, no frame is common, or a position is NaN.
    """
    for side, names in (("prediction", pred_joints), ("ground truth", gt_joints)):
        missing = [j for j in joints if j not in names]
        if missing:
            raise InputError(f"{side} lacks joint(s) {', '.join(missing)}", field="joint")
    common, ip, ig = np.intersect1d(np.asarray(pred_frames), np.asarray(gt_frames), return_indices=True)
    if len(common) == 0:
        raise InputError("prediction and ground truth have no frame in common", field="frame")
    pj = [list(pred_joints).index(j) for j in joints]
    gj = [list(gt_joints).index(j) for j in joints]
    p = np.asarray(pred, dtype=np.float64)[ip][:, pj]
    g = np.asarray(gt, dtype=np.float64)[ig][:, gj]
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(g))):
        raise InputError("non-finite joint position", field="x,y,z")
    err_mm = np.linalg.norm(p - g, axis=-1) * 1000.0  # (F, J)
    per_joint = {j: float(e) for j, e in zip(joints, err_mm.mean(axis=0), strict=True)}
    return MPJPEResult(common, err_mm.mean(axis=1), per_joint, tuple(joints))


def format_table(result: MPJPEResult, title: str = "MPJPE") -> str:
    """The summary as a plain-text table (what ``mocap evaluate`` prints)."""
    lines = [
        f"{title} over {len(result.frames)} frames, {len(result.joints)} joints (absolute, no alignment)",
        f"  mean +- std : {result.mean:8.1f} +- {result.std:.1f} mm",
        f"  median      : {result.median:8.1f} mm",
        f"  max         : {result.max:8.1f} mm",
        f"  frames > {OVER_THRESHOLD_MM:.0f} mm: {100 * result.share_over_100mm:6.1f} %",
        "  per joint (mean mm):",
    ]
    lines += [f"    {name:<13} {value:8.1f}" for name, value in result.per_joint_mm.items()]
    return "\n".join(lines)


__all__ = ["EVALUATION_JOINTS", "MPJPEResult", "mpjpe", "format_table"]
