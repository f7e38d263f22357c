"""The triangulation baseline of ``mocap bench track`` (issue 15): landmarks triangulated per frame,
no body model, the way FreeMoCap and Pose2Sim produce 3D joints before any body fitting.

What it does, exactly, for each frame of the range:

1. the session's 2D landmarks (``SESSION/keypoints/<cam>.npz``, ``mocap segment``) of every view
   are triangulated per landmark by RANSAC over views
   (:func:`pipeline.observe.landmark_model.triangulate_ransac`, the same function that seeds our
   init): a landmark is used in a view if its visibility is >= ``min_visibility``; every pair of
   views proposes a point (DLT); the proposal most views reproject onto within ``threshold`` x the
   image diagonal wins and is triangulated again from those views. Fewer than two agreeing views:
   the landmark is missing in that frame. A view on another person is outvoted, as in Pose2Sim's
   camera exclusion on reprojection error.
2. the 3D landmarks become our 16 evaluation joints by :data:`JOINT_DEFINITIONS`: each joint is the
   mean of the landmarks listed for it (FreeMoCap's "virtual markers": hips centre, trunk centre,
   neck centre, head centre), nothing else. No constant per-joint offsets are fitted, no bone
   lengths are imposed: neither tool does that before its body model, and fitting them here on the
   ground truth would make the baseline use the answer. A joint whose landmarks are not all
   triangulated is missing in that frame (counted).
3. gaps are filled per joint and axis by linear interpolation between the nearest frames that have
   it, held at the nearest value before the first and after the last (both tools interpolate gaps);
   a joint never triangulated in the range stays missing and the range gets no MPJPE.
4. optionally (``lowpass_hz``, the ``triangulate_filtered`` configuration) every joint track is
   low-passed with a zero-phase Butterworth (order 2 run forwards and backwards,
   :func:`pipeline.track.smoothing.lowpass`), as both tools do by default (Pose2Sim: 6 Hz).

The figures are MPJPE against ``SESSION/gt/joints.csv`` exactly as for tracking
(:func:`pipeline.evaluate.metrics.mpjpe`: 16 joints, absolute, no alignment).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.core.atomic import atomic_write
from pipeline.core.errors import InputError
from pipeline.evaluate.metrics import mpjpe
from pipeline.io.joints_csv import JointPositions, read_joints_csv, write_joints_csv
from pipeline.io.motion import parse_frame_range
from pipeline.observe.keypoints import (
    keypoints_folder,
    landmark_index,
    load_session_keypoints,
    read_camera_keypoints,
)
from pipeline.observe.landmark_model import triangulate_ransac
from pipeline.track.run import open_session
from pipeline.track.smoothing import lowpass

# evaluation joint -> (the landmarks whose mean is its centre, why). Our joints are the heads of the
# cmu_mb rig's bones (DESIGN.md 4); MediaPipe's landmarks are surface and bony points, so some of
# these are off by construction: that gap is part of what the baseline measures.
JOINT_DEFINITIONS: tuple[tuple[str, tuple[str, ...], str], ...] = (
    ("Hips", ("left_hip", "right_hip"), "hips centre: the mid-point of the two hip landmarks"),
    ("LeftUpLeg", ("left_hip",), "hip joint: the hip landmark"),
    ("LeftLeg", ("left_knee",), "knee: the knee landmark"),
    ("LeftFoot", ("left_ankle",), "ankle: the ankle landmark (not the heel or toe)"),
    ("RightUpLeg", ("right_hip",), "hip joint: the hip landmark"),
    ("RightLeg", ("right_knee",), "knee: the knee landmark"),
    ("RightFoot", ("right_ankle",), "ankle: the ankle landmark"),
    ("Spine1", ("left_hip", "right_hip", "left_shoulder", "right_shoulder"),
     "chest: the trunk centre, mean of the two hips and two shoulders (no landmark lies on the spine)"),
    ("Neck", ("left_shoulder", "right_shoulder"), "neck base: the mid-point of the shoulders"),
    ("Head", ("left_ear", "right_ear"), "head: the mid-point of the ears (nose and eyes lie in front)"),
    ("LeftArm", ("left_shoulder",), "shoulder joint: the shoulder landmark"),
    ("LeftForeArm", ("left_elbow",), "elbow: the elbow landmark"),
    ("LeftHand", ("left_wrist",), "wrist: the wrist landmark (not the hand's pinky/index/thumb)"),
    ("RightArm", ("right_shoulder",), "shoulder joint: the shoulder landmark"),
    ("RightForeArm", ("right_elbow",), "elbow: the elbow landmark"),
    ("RightHand", ("right_wrist",), "wrist: the wrist landmark"),
)  # fmt: skip
JOINT_NAMES: tuple[str, ...] = tuple(j for j, _, _ in JOINT_DEFINITIONS)  # = EVALUATION_JOINTS (tested)


@dataclass(frozen=True)
class TriangulationConfig:
    """Settings of the baseline (module docstring).

    Attributes
    ----------
    threshold : RANSAC inlier distance, share of each image's diagonal (0.03: 24 px at 640x480).
    min_visibility : landmarks less visible than this are not used in a view.
    lowpass_hz : cut-off of the zero-phase Butterworth on the joint tracks; None: no filtering.
    """

    threshold: float = 0.03
    min_visibility: float = 0.3
    lowpass_hz: float | None = None

    def __post_init__(self) -> None:
        if not 0 < self.threshold < 1:
            raise InputError(f"must be in (0, 1), got {self.threshold}", field="threshold")
        if not 0 <= self.min_visibility <= 1:
            raise InputError(f"must be in [0, 1], got {self.min_visibility}", field="min_visibility")
        if self.lowpass_hz is not None and not self.lowpass_hz > 0:
            raise InputError(f"must be positive, got {self.lowpass_hz}", field="lowpass_hz")


def landmark_joints(landmarks: np.ndarray) -> np.ndarray:
    """(F, 16, 3) joints in :data:`JOINT_NAMES` order from (F, 33, 3) landmarks, each the mean of its
    :data:`JOINT_DEFINITIONS` landmarks; NaN where any of them is NaN."""
    pts = np.asarray(landmarks, dtype=np.float64)
    out = [pts[:, [landmark_index(n) for n in names]].mean(axis=1) for _, names, _ in JOINT_DEFINITIONS]
    return np.stack(out, axis=1)


def fill_gaps(tracks: np.ndarray) -> np.ndarray:
    """(F, J, 3) tracks with NaN runs filled: linear interpolation between the frames either side,
    the nearest value at the ends; a joint with no value in any frame stays NaN."""
    out = np.array(tracks, dtype=np.float64)
    t = np.arange(out.shape[0])
    for j in range(out.shape[1]):
        ok = np.isfinite(out[:, j]).all(-1)
        if ok.any() and not ok.all():
            for k in range(3):
                out[:, j, k] = np.interp(t, t[ok], out[ok, j, k])  # holds the end values outside
    return out


def check_keypoints(session_root: str | os.PathLike, cameras, frames: range, why: str) -> None:
    """Refuse (one line naming the session) when ``SESSION/keypoints/`` lacks a camera or a frame of
    ``frames``; ``why`` says what needs them."""
    root = Path(session_root)
    folder = keypoints_folder(root)
    hint = (
        f"run `mocap segment {root}` first (it also writes SESSION/masks, which then become the "
        "silhouettes under --silhouettes auto: segment a copy of a shared session)"
    )
    for cam in cameras:
        path = folder / f"{cam.name}.npz"
        if not path.is_file():
            raise InputError(
                f"no 2D landmarks ({path.relative_to(root)}), which {why} need(s): {hint}", path=root
            )
        kp = read_camera_keypoints(path)
        lacking = sorted(set(frames) - set(kp.frames.tolist()))
        if lacking:
            raise InputError(
                f"{len(lacking)} frame(s) of {frames.start}:{frames.stop} have no landmarks (first "
                f"{lacking[0]}), which {why} need(s): run `mocap segment {root} --frames "
                f"{frames.start}:{frames.stop}`",
                path=path,
            )


@dataclass(frozen=True)
class Triangulated:
    """The baseline's joints for a frame range.

    Attributes
    ----------
    frames : (F,) session frame numbers.
    joints : (F, 16, 3) metres, :data:`JOINT_NAMES` order, gaps filled (NaN only for a joint never
        triangulated), filtered when configured.
    missing : (F, 16) bool, where a joint was not triangulated (before filling).
    """

    frames: np.ndarray
    joints: np.ndarray
    missing: np.ndarray


def triangulate_frames(session, frames: range, config: TriangulationConfig | None = None) -> Triangulated:
    """Steps 1-4 of the module docstring on an open :class:`pipeline.io.session.Session`."""
    config = config or TriangulationConfig()
    check_keypoints(session.root, session.cameras, frames, "the triangulation baseline")
    kp = load_session_keypoints(session.root, session.cameras, session.n_frames)
    landmarks = np.stack([
        triangulate_ransac(session.cameras, *kp.frame(f), threshold=config.threshold,
                           min_visibility=config.min_visibility)[0]
        for f in frames
    ])  # fmt: skip
    raw = landmark_joints(landmarks)
    missing = ~np.isfinite(raw).all(-1)
    joints = fill_gaps(raw)
    if config.lowpass_hz is not None and len(frames) > 1:
        fps = float(session.fps or 30.0)
        ok = np.isfinite(joints).all(axis=(0, 2))
        joints[:, ok] = lowpass(joints[:, ok], fps, min(config.lowpass_hz, 0.45 * fps))
    return Triangulated(np.asarray(list(frames), dtype=np.int64), joints, missing)


def run_baseline(
    session_path: str | os.PathLike,
    out: str | os.PathLike,
    config: TriangulationConfig | None = None,
    *,
    frames: str = ":",
) -> dict:
    """Triangulate a session's frame range, write ``out/joints.csv`` and ``out/report.json`` and
    return the report: missing joints (frames with any, per joint) and, with ground truth, the MPJPE
    summary under ``evaluation`` (as ``mocap track``'s report; None when a joint was never seen)."""
    config = config or TriangulationConfig()
    session = open_session(session_path)
    start, stop = parse_frame_range(frames, session.n_frames)
    res = triangulate_frames(session, range(start, stop), config)
    never = [j for j, seen in zip(JOINT_NAMES, (~res.missing).any(0), strict=True) if not seen]
    report: dict = {
        "session": str(session_path),
        "method": "triangulate",
        "settings": {k: getattr(config, k) for k in ("threshold", "min_visibility", "lowpass_hz")},
        "frames": int(len(res.frames)),
        "missing": {
            "frames_with_a_missing_joint": int(res.missing.any(1).sum()),
            "per_joint_frames": {
                j: int(n) for j, n in zip(JOINT_NAMES, res.missing.sum(0), strict=True) if n
            },
            "never_triangulated": never,
        },
        "evaluation": None,
    }
    if session.gt_path is not None and not never:
        gt = read_joints_csv(session.gt_path)
        ev = mpjpe(res.joints, res.frames, JOINT_NAMES, gt.positions, gt.frames, gt.names)
        report["evaluation"] = {k: v for k, v in ev.to_dict().items() if k != "per_frame"}
        report["evaluation"]["per_frame_mm"] = ev.per_frame_mm.tolist()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if not never:
        write_joints_csv(out / "joints.csv", JointPositions(JOINT_NAMES, res.joints, res.frames))
    elif (out / "joints.csv").is_file():  # an earlier run's joints are not this run's
        (out / "joints.csv").unlink()
    with atomic_write(out / "report.json") as fh:
        json.dump(report, fh, indent=1)
        fh.write("\n")
    return report


__all__ = [
    "JOINT_DEFINITIONS",
    "JOINT_NAMES",
    "TriangulationConfig",
    "Triangulated",
    "check_keypoints",
    "fill_gaps",
    "landmark_joints",
    "run_baseline",
    "triangulate_frames",
]
