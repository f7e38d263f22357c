"""A pose seeded from triangulated landmarks, and the volume the root may move in (issue #15, item 4).

- :func:`seed_pose`: root position from the hips, heading from the hip and shoulder lines (what
  silhouettes cannot tell: front from back, left from right), then every DOF by robust least squares
  (``scipy.optimize.least_squares``, soft-L1) of the model's landmark points
  (:func:`pipeline.observe.landmark_model.model_points`) against the triangulated landmarks, within
  the joint limits. The thesis' hierarchical search (4.4.2, fig. 4.18) then refines this seed on the
  images instead of starting from four headings in the rest pose.
- :func:`frame_landmarks`: a frame's landmarks triangulated by RANSAC over views.
- :func:`seen_volume`: the horizontal box of points at pelvis height that at least two cameras see;
  the tracker bounds the root translation to it, so a body whose evidence is lost cannot drift off.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np
from scipy.optimize import least_squares

from pipeline.body.skeleton import BodySkeleton
from pipeline.observe.keypoints import SessionKeypoints, landmark_index
from pipeline.observe.landmark_model import MODEL_INDICES, MODEL_LANDMARKS, model_points, triangulate_ransac
from pipeline.optimise import Bounds

log = logging.getLogger(__name__)

_TORSO = [k for k, (n, _, _) in enumerate(MODEL_LANDMARKS) if n.endswith(("_hip", "_shoulder"))]


def frame_landmarks(keypoints: SessionKeypoints, cameras: Sequence, frame: int) -> np.ndarray:
    """(33, 3) world landmarks of ``frame`` (NaN where fewer than two views agree)."""
    xy, vis = keypoints.frame(frame)
    return triangulate_ransac(cameras, xy, vis)[0]


def seed_pose(
    skeleton: BodySkeleton,
    landmarks: np.ndarray,
    offsets: np.ndarray,
    bounds: Bounds,
    start: np.ndarray | None = None,
    *,
    prior: float = 0.05,
) -> tuple[np.ndarray, float] | None:
    """A pose whose landmark points lie on ``landmarks`` (33, 3); None without both hips.

    ``start`` gives the DOFs the landmarks do not fix (default the rest pose); ``prior`` pulls every
    rotation DOF towards ``start`` (metres per radian: weak, so that e.g. the shoulder twist, which
    no landmark sees, stays put). Returns the pose and the RMS landmark distance in metres.
    """
    pts = np.asarray(landmarks, dtype=np.float64)[MODEL_INDICES]  # (L, 3)
    ok = np.isfinite(pts).all(-1)
    lh, rh = (list(MODEL_INDICES).index(landmark_index(n)) for n in ("left_hip", "right_hip"))
    if not (ok[lh] and ok[rh]):
        return None
    x0 = skeleton.zero_pose() if start is None else np.asarray(start, dtype=np.float64).copy()
    yaw = skeleton.dof_index("root_yaw")
    # heading: the yaw whose torso points (hips, shoulders) best match, each translated onto the hips
    cands = np.repeat(x0[None], 72, axis=0)
    cands[:, yaw] = np.radians(np.arange(-180.0, 180.0, 5.0))
    mp = model_points(cands, skeleton, offsets)  # (72, L, 3)
    mid_obs = 0.5 * (pts[lh] + pts[rh])
    mp += (mid_obs - 0.5 * (mp[:, lh] + mp[:, rh]))[:, None]
    torso = [k for k in _TORSO if ok[k]]
    cost = np.sum((mp[:, torso] - pts[torso]) ** 2, axis=(1, 2))
    x0 = cands[int(np.argmin(cost))].copy()
    shift = mid_obs - 0.5 * (mp[int(np.argmin(cost)), lh] + mp[int(np.argmin(cost)), rh])
    x0[0:3] += shift
    lo, hi = np.asarray(bounds.lower, dtype=np.float64), np.asarray(bounds.upper, dtype=np.float64)
    eps = 1e-4  # strictly inside: least_squares (trf) barely moves from a start on a bound
    x0 = np.clip(x0, lo + eps, hi - eps)
    rot = np.ones(skeleton.n_dofs, dtype=bool)
    rot[0:3] = False
    ref = x0.copy()

    def residual(x: np.ndarray) -> np.ndarray:
        d = model_points(x[None], skeleton, offsets)[0][ok] - pts[ok]
        return np.concatenate([d.ravel(), prior * (x[rot] - ref[rot])])

    res = least_squares(residual, x0, bounds=(lo, hi), loss="soft_l1", f_scale=0.05, max_nfev=60)
    d = model_points(res.x[None], skeleton, offsets)[0][ok] - pts[ok]
    return res.x, float(np.sqrt(np.mean(np.sum(d**2, axis=-1))))


def seen_volume(
    cameras: Sequence, height: float = 1.0, *, min_views: int = 2, step: float = 0.05, margin: float = 0.25
) -> tuple[np.ndarray, np.ndarray] | None:
    """``(lower (2,), upper (2,))`` world x, y box of the points at ``height`` metres that at least
    ``min_views`` cameras see (in front of the camera, inside the image), widened by ``margin``;
    None if there are none. Sampled on a ``step`` grid over the cameras' surroundings."""
    centres = np.array([-c.R.T @ c.t for c in cameras])
    span = max(float(np.ptp(centres[:, :2], axis=0).max()), 1.0)
    lo, hi = centres[:, :2].min(0) - span, centres[:, :2].max(0) + span
    n = np.ceil((hi - lo) / step).astype(int) + 1
    n = np.minimum(n, 400)
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], n[0]), np.linspace(lo[1], hi[1], n[1]))
    pts = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, float(height))], axis=-1)
    count = np.zeros(len(pts), dtype=int)
    for c in cameras:
        px, depth = c.project_with_depth(pts)
        w, h = c.size
        inside = (depth > 0) & (px[:, 0] >= 0) & (px[:, 0] <= w - 1) & (px[:, 1] >= 0) & (px[:, 1] <= h - 1)
        count += inside
    seen = pts[count >= min_views]
    if not len(seen):
        return None
    return seen[:, :2].min(0) - margin, seen[:, :2].max(0) + margin


def root_bounds(bounds: Bounds, skeleton: BodySkeleton, cameras: Sequence) -> Bounds:
    """``bounds`` with the root's x, y translation limited to :func:`seen_volume` (DOFs 0-1 are the
    Hips' displacement from its rest position, metres)."""
    vol = seen_volume(cameras, float(skeleton.rest_positions[0, 2]))
    if vol is None:
        log.warning("no point at pelvis height is seen by two cameras; the root is not bounded")
        return bounds
    lo, hi = np.array(bounds.lower, dtype=np.float64), np.array(bounds.upper, dtype=np.float64)
    rest = skeleton.rest_positions[0, :2]
    lo[0:2] = np.maximum(lo[0:2], vol[0] - rest)
    hi[0:2] = np.minimum(hi[0:2], vol[1] - rest)
    if np.any(lo > hi):
        return bounds
    return Bounds(lo, hi, bounds.rule)


__all__ = ["frame_landmarks", "root_bounds", "seed_pose", "seen_volume"]
