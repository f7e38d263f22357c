"""Track forwards and backwards from an anchor frame, then smooth (issue 16, item 4).

A track that starts at frame 0 inherits frame 0's initialisation, and one that loses the performer in a
turn or a jump carries the loss to the end. Starting instead from the frame whose initialisation is
most trustworthy (``anchor``: the one with the lowest init energy, on the ground,
:mod:`pipeline.track.anchor`), the tracker runs forwards to the last frame and backwards to the first,
both from the body's ``initial_pose`` (which must be the anchor's pose); the backward pass starts from
the tracking state the anchor frame left, so the anchor is tracked once
(:meth:`pipeline.track.tracker.Tracker.run` with ``anchor``, which also checkpoints and resumes the
two passes). :func:`smooth_record` then runs the two-pass smoother of
:mod:`pipeline.track.rts_smoother` over the stitched trajectory, weighted by each frame's particle
spread (``mocap track --smooth rts``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from pipeline.body.skeleton import BodySkeleton
from pipeline.core.progress import Progress
from pipeline.track.rts_smoother import rts_smooth
from pipeline.track.tracker import Tracker, TrackRecord


def track_both_ways(
    tracker: Tracker, frames: Sequence[int], anchor: int, *, progress: Progress | None = None
) -> TrackRecord:
    """Track ``frames`` from ``anchor`` forwards and backwards; the record in increasing frame order.

    Parameters
    ----------
    tracker : a :class:`Tracker` whose body's ``initial_pose`` is the pose at ``anchor``.
    frames : the frames to track (any order; sorted here, no duplicates).
    anchor : one of ``frames``.
    """
    return tracker.run(sorted({int(f) for f in frames}), anchor=anchor, progress=progress)


def smooth_record(record: TrackRecord, skeleton: BodySkeleton, **options: object) -> TrackRecord:
    """The record with its poses smoothed by :func:`pipeline.track.rts_smoother.rts_smooth` (rotation DOFs
    unwrapped), the per-frame spread as the measurement noise; ``options`` go to ``rts_smooth``."""
    arr = record.arrays(skeleton.n_dofs)
    periodic = np.array([d.kind == "rotation" for d in skeleton.dofs])
    poses = rts_smooth(arr["poses"], arr["spread"], periodic=periodic, **options)
    return replace(record, poses=list(poses))
