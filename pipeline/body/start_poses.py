"""The frames a subject's poses belong to (``SUBJECT/subject.json``, written by ``mocap init``).

``initial_pose`` is the pose at ``anchor_frame``, the frame tracking starts from
(:mod:`pipeline.track.anchor`); ``fitted_frame`` / ``fitted_pose`` are the frame the shape was fitted
on and its pose; ``anchor_session`` is the session (resolved path) those 0-based frame numbers belong
to. A subject made before anchors, or by ``mocap subject make``, has none of them: its
``initial_pose`` is of no known frame.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.core.atomic import atomic_write
from pipeline.core.errors import InputError


@dataclass(frozen=True)
class StartPoses:
    """The poses a subject knows at frames of its session.

    Attributes
    ----------
    anchor_frame : the frame of ``initial_pose`` (``None``: not recorded).
    fitted_frame : the frame the shape was fitted on (``None``: not recorded).
    poses : {frame: (D,) pose}: the anchor's and the fitted frame's.
    session : the session those frames belong to (``None``: not recorded).
    """

    anchor_frame: int | None = None
    fitted_frame: int | None = None
    poses: dict = field(default_factory=dict)
    session: str | None = None

    def of_session(self, session: str | os.PathLike) -> bool:
        """Whether the frame numbers are frames of ``session``."""
        return self.session is not None and Path(self.session) == Path(session).resolve()


def read_start_poses(subject: str | os.PathLike, initial_pose: np.ndarray) -> StartPoses:
    """The anchor and fitted frames of ``SUBJECT/subject.json`` with their poses (``initial_pose``: the
    subject's, as :func:`pipeline.body.loader.load_body` read it); InputError naming a malformed field."""
    path = Path(subject) / "subject.json"
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"unreadable subject.json ({exc})", path=path) from None

    def frame_of(key: str) -> int | None:
        value = doc.get(key)
        if value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise InputError(f"must be a frame number >= 0, got {value!r}", path=path, field=key)
        return value

    anchor, fitted = frame_of("anchor_frame"), frame_of("fitted_frame")
    poses = {} if anchor is None else {anchor: np.asarray(initial_pose, dtype=np.float64)}
    if fitted is not None and fitted not in poses:
        try:
            pose = np.asarray(doc.get("fitted_pose", []), dtype=np.float64)
        except (TypeError, ValueError):
            pose = np.zeros(0)
        if pose.shape != (len(initial_pose),) or not np.all(np.isfinite(pose)):
            raise InputError(f"expected {len(initial_pose)} finite numbers", path=path, field="fitted_pose")
        poses[fitted] = pose
    session = doc.get("anchor_session")
    return StartPoses(anchor, fitted, poses, str(session) if session is not None else None)


def write_start_poses(subject: str | os.PathLike, known: StartPoses, anchor_pose: np.ndarray) -> None:
    """Record ``known`` in ``SUBJECT/subject.json``: ``initial_pose`` = ``anchor_pose``, and the fitted
    frame's pose from ``known.poses``."""
    path = Path(subject) / "subject.json"
    doc = json.loads(path.read_text(encoding="utf-8"))
    doc.update(initial_pose=[float(x) for x in anchor_pose], anchor_frame=known.anchor_frame,
               fitted_frame=known.fitted_frame, anchor_session=known.session)  # fmt: skip
    if known.fitted_frame is not None:
        doc["fitted_pose"] = [float(x) for x in known.poses[known.fitted_frame]]
    with atomic_write(path) as fh:
        json.dump(doc, fh, indent=1)
