"""Track forwards and backwards from an anchor frame, then smooth (issue 16, item 4).

A track that starts at frame 0 inherits frame 0's initialisation, and one that loses the performer in a
turn or a jump carries the loss to the end. Starting instead from the frame whose initialisation is
most trustworthy (``anchor``: e.g. the one with the lowest init energy, on the ground), the tracker runs
forwards to the last frame and backwards to the first, both from the body's ``initial_pose`` (which
must be the anchor's pose), each with its own carried particles and covariance; the two halves meet
at the anchor, tracked once (by the forward pass). :func:`smooth_record` then runs the two-pass
smoother of :mod:`pipeline.track.rts_smoother` over the stitched trajectory, weighted by each frame's
particle spread.

Choosing the anchor (running the initialisation on several frames) is the caller's part.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from pipeline.body.skeleton import BodySkeleton
from pipeline.core.errors import InputError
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
    order = sorted({int(f) for f in frames})
    if int(anchor) not in order:
        raise InputError(f"anchor frame {anchor} is not among the frames to track", field="anchor")
    forward = tracker.run([f for f in order if f >= anchor], progress=progress)
    before = [f for f in reversed(order) if f < anchor]
    if not before:
        return forward
    backward = tracker.run([anchor, *before], progress=progress)  # from the anchor, back in time
    out = TrackRecord()
    rows = [(backward, i) for i in range(len(backward.frames) - 1, 0, -1)]  # drop its anchor frame
    rows += [(forward, i) for i in range(len(forward.frames))]
    for rec, i in rows:
        out.frames.append(rec.frames[i])
        out.poses.append(rec.poses[i])
        out.best.append(rec.best[i])
        out.spread.append(rec.spread[i])
        out.energy.append(rec.energy[i])
        out.evals.append(rec.evals[i])
        out.seconds.append(rec.seconds[i])
    # the backward pass tracked the anchor a second time; its cost is part of the run
    out.evals[len(before)] += backward.evals[0]
    out.seconds[len(before)] += backward.seconds[0]
    return out


def smooth_record(record: TrackRecord, skeleton: BodySkeleton, **options: object) -> TrackRecord:
    """The record with its poses smoothed by :func:`pipeline.track.rts_smoother.rts_smooth` (rotation DOFs
    unwrapped), the per-frame spread as the measurement noise; ``options`` go to ``rts_smooth``."""
    arr = record.arrays(skeleton.n_dofs)
    periodic = np.array([d.kind == "rotation" for d in skeleton.dofs])
    poses = rts_smooth(arr["poses"], arr["spread"], periodic=periodic, **options)
    return replace(record, poses=list(poses))
