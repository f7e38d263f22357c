"""Evidence for ``mocap calibration align``: the performer's feet and head in the world, per frame.

In each view the performer is the largest region of the silhouette that tracking observes
(:class:`pipeline.observe.observations.Observer`: clean plate or temporal median). Its lowest pixels
are the soles on the floor and its highest the top of the head. Triangulated over the views
(:func:`pipeline.camera.model.triangulate`), frame by frame, they give the points
:func:`pipeline.camera.align.floor_frame` needs. Frames whose views disagree (reprojection error over
:data:`MAX_REPROJECTION` of the silhouette's height) are left out.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import cv2
import numpy as np

from pipeline.camera.model import triangulate
from pipeline.core.progress import Progress, report
from pipeline.io.session import Session
from pipeline.observe.observations import ObservationConfig, Observer

log = logging.getLogger(__name__)

# share of the silhouette height a triangulated foot / head may miss a view by (the lowest pixel is
# not the same point of the foot in every view: ~0.1 is usual; another person or a shadow is more)
MAX_REPROJECTION = 0.2
# the rows of the silhouette's lowest / highest band whose mean column is the foot / head pixel
BAND = 0.02


def silhouette_extremes(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Lowest and highest point of the largest region of ``mask`` (H, W) bool, and its height in px.

    Returns ``(foot (2,), head (2,), height)`` in pixels ``(x, y)``; NaNs when the mask is empty.
    """
    count, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    if count < 2:
        nan = np.full(2, np.nan)
        return nan, nan, float("nan")
    biggest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    ys, xs = np.nonzero(labels == biggest)
    top, bottom = ys.min(), ys.max()
    band = max(1, round(BAND * (bottom - top + 1)))
    foot = np.array([xs[ys > bottom - band].mean(), float(bottom)])
    head = np.array([xs[ys < top + band].mean(), float(top)])
    return foot, head, float(bottom - top + 1)


def feet_and_heads(
    session: Session, frames: Sequence[int], *, long_side: int = 640, progress: Progress | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """World points (F, 3) of the performer's soles and head tops in ``frames`` (NaN rows: not found).

    Silhouettes are tracking's (:class:`~pipeline.observe.observations.Observer`) at ``long_side``
    pixels, without the fast-marching smoothing.
    """
    observer = Observer(session, ObservationConfig(long_side=long_side, smooth_radius=0.0))
    cams = observer.cameras
    feet_px = np.full((len(cams), len(frames), 2), np.nan)
    head_px = np.full_like(feet_px, np.nan)
    heights = np.full((len(cams), len(frames)), np.nan)
    for j, f in enumerate(frames):
        for c, mask in enumerate(observer.observe(int(f), colour=False).masks):
            feet_px[c, j], head_px[c, j], heights[c, j] = silhouette_extremes(mask)
        report(progress, j + 1, len(frames), f"frame {f}")
    feet = triangulate(cams, feet_px)
    heads = triangulate(cams, head_px)
    for points, px in ((feet, feet_px), (heads, head_px)):
        miss = np.stack([cam.project(points) for cam in cams]) - px  # (C, F, 2)
        error = np.nanmax(np.linalg.norm(miss, axis=-1) / heights, axis=0)
        bad = ~(error <= MAX_REPROJECTION)
        points[bad] = np.nan
    kept = int(np.isfinite(feet).all(axis=1).sum())
    log.info("feet found in %d of %d frames", kept, len(frames))
    return feet, heads
