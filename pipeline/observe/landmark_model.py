"""Landmarks in 3D: RANSAC triangulation over views, and the body model's points that match them.

Conventions: world metres (DESIGN.md 3); pixels at each camera's full resolution; landmark
indices are those of :data:`pipeline.observe.keypoints.LANDMARKS`.

- :func:`triangulate_ransac`: per landmark, every pair of views that sees it proposes a point (DLT,
  :func:`pipeline.camera.model.triangulate`); the proposal that most views reproject onto within a
  threshold wins and is re-triangulated from those views (RANSAC over views; with 4 views all 6
  pairs are tried, so it is exhaustive).
- :func:`inconsistent_views`: views most of whose landmarks are outliers of that triangulation: the
  detector followed another person there (cam01 of the Pose2Sim demo has a second one).
- :func:`relabel_mirrored`: views whose landmarks fit the others once the person's left and right
  are swapped (whole body, arms or legs): the detector saw the right person but mislabelled the
  sides (the demo's cam02, frames 41-61, when the performer turns his back to it); they are
  relabelled, not dropped.
- :data:`MODEL_LANDMARKS`: which landmark rides on which joint's frame, and where on it by default.
  MediaPipe's shoulders, hips and ankles are not our joint centres: :func:`fit_offsets` moves each
  point in its joint's frame to where the landmarks are seen at the initial pose, and
  :func:`model_points` places them for a batch of poses (forward kinematics, eq. 4.2).
- ``SUBJECT/keypoint_offsets.npz``: :func:`save_offsets` / :func:`load_offsets`.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from pipeline.body.kinematics import forward_kinematics
from pipeline.body.skeleton import BodySkeleton
from pipeline.camera.model import triangulate
from pipeline.core.atomic import atomic_save
from pipeline.core.errors import InputError
from pipeline.observe.keypoints import LANDMARKS, landmark_index

# landmark -> (joint whose frame carries it, default offset at the rest pose in world axes, metres).
# The person faces -Y at rest (assets/skeleton.toml), so the nose is at -Y of the head joint.
MODEL_LANDMARKS: tuple[tuple[str, str, tuple[float, float, float]], ...] = (
    ("nose", "Head", (0.0, -0.10, 0.04)),
    ("left_ear", "Head", (0.075, 0.0, 0.04)),
    ("right_ear", "Head", (-0.075, 0.0, 0.04)),
    ("left_shoulder", "LeftArm", (0.0, 0.0, 0.0)),
    ("right_shoulder", "RightArm", (0.0, 0.0, 0.0)),
    ("left_elbow", "LeftForeArm", (0.0, 0.0, 0.0)),
    ("right_elbow", "RightForeArm", (0.0, 0.0, 0.0)),
    ("left_wrist", "LeftHand", (0.0, 0.0, 0.0)),
    ("right_wrist", "RightHand", (0.0, 0.0, 0.0)),
    ("left_hip", "LeftUpLeg", (0.0, 0.0, 0.0)),
    ("right_hip", "RightUpLeg", (0.0, 0.0, 0.0)),
    ("left_knee", "LeftLeg", (0.0, 0.0, 0.0)),
    ("right_knee", "RightLeg", (0.0, 0.0, 0.0)),
    ("left_ankle", "LeftFoot", (0.0, 0.0, 0.0)),
    ("right_ankle", "RightFoot", (0.0, 0.0, 0.0)),
)
MODEL_INDICES = np.array([landmark_index(n) for n, _, _ in MODEL_LANDMARKS])
OFFSETS_FILE = "keypoint_offsets.npz"
MAX_OFFSET = 0.12  # metres: a fitted offset moves at most this far from its default (init errors)


def _diagonals(cameras: Sequence) -> np.ndarray:
    return np.array([float(np.hypot(*c.size)) for c in cameras])


def reproject(cameras: Sequence, points: np.ndarray) -> np.ndarray:
    """(C, L, 2) pixels of (L, 3) world points in every camera (NaN where a point is NaN)."""
    pts = np.asarray(points, dtype=np.float64)
    ok = np.all(np.isfinite(pts), axis=-1)
    safe = np.where(ok[:, None], pts, 0.0)
    # a few dozen points: the camera's numpy steps; the parallel kernel of project_points costs more
    # in thread start-up than in work here (35 of the 40 ms of a 4-view call on a loaded machine)
    out = np.stack([c.camera_points_to_pixels(c.world_to_camera(safe)) for c in cameras])
    out[:, ~ok] = np.nan
    return out


def triangulate_ransac(
    cameras: Sequence,
    xy: np.ndarray,
    visibility: np.ndarray,
    *,
    threshold: float = 0.03,
    min_visibility: float = 0.3,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RANSAC over views (module docstring).

    Parameters
    ----------
    cameras : C full-resolution cameras.
    xy : (C, L, 2) pixels, NaN where unseen; visibility : (C, L) in [0, 1].
    threshold : inlier distance as a share of each image's diagonal (0.03: 66 px at 1080x1920).
    min_visibility : landmarks less visible than this are not used.

    Returns
    -------
    points (L, 3) metres (NaN where fewer than two views agree), inliers (C, L) bool, error (C, L)
    reprojection distance of each view's landmark to the point, pixels (NaN where unseen).
    """
    xy = np.asarray(xy, dtype=np.float64)
    c, n = xy.shape[:2]
    seen = np.isfinite(xy).all(-1) & (np.asarray(visibility) >= min_visibility)
    tol = threshold * _diagonals(cameras)[:, None]
    best_count = np.zeros(n, dtype=int)
    best_cost = np.full(n, np.inf)
    best_inl = np.zeros((c, n), dtype=bool)
    # every pair's proposals in one triangulation (the undistortion of the pixels is most of its cost)
    pairs = list(itertools.combinations(range(c), 2))
    px = np.full((c, len(pairs), n, 2), np.nan)
    for k, pair in enumerate(pairs):
        for v in pair:
            px[v, k] = np.where(seen[v, :, None], xy[v], np.nan)
    cands = triangulate(list(cameras), px)  # (P, L, 3)
    errs = np.linalg.norm(reproject(cameras, cands.reshape(-1, 3)).reshape(c, len(pairs), n, 2)
                          - xy[:, None], axis=-1)  # fmt: skip
    for k in range(len(pairs)):
        err = errs[:, k]  # (C, L)
        inl = seen & (err < tol)
        count = inl.sum(0)
        cost = np.where(inl, err / tol, 1.0).sum(0, where=seen)
        better = (count > best_count) | ((count == best_count) & (cost < best_cost))
        better &= count >= 2
        best_count = np.where(better, count, best_count)
        best_cost = np.where(better, cost, best_cost)
        best_inl[:, better] = inl[:, better]
    px = np.where(best_inl[..., None], xy, np.nan)
    points = triangulate(list(cameras), px)
    points[best_count < 2] = np.nan
    err = np.linalg.norm(reproject(cameras, points) - xy, axis=-1)
    err[~seen] = np.nan
    return points, best_inl & np.isfinite(points).all(-1)[None], err


def inconsistent_views(
    inliers: np.ndarray,
    visibility: np.ndarray,
    *,
    min_visibility: float = 0.3,
    max_outliers: float = 0.5,
    min_landmarks: int = 6,
) -> np.ndarray:
    """(C,) bool: views whose visible landmarks are mostly (> ``max_outliers``) RANSAC outliers.

    A view with fewer than ``min_landmarks`` visible landmarks is never called inconsistent (too
    little evidence), nor is anything when fewer than three views see the person (two views always
    agree with the point they triangulate).
    """
    seen = np.asarray(visibility) >= min_visibility
    n_seen = seen.sum(1)
    bad = (seen & ~inliers).sum(1) > max_outliers * np.maximum(n_seen, 1)
    bad &= n_seen >= min_landmarks
    if int((n_seen >= min_landmarks).sum()) < 3:
        bad[:] = False
    return bad


def _other_side(name: str) -> str:
    swap = {"left": "right", "right": "left"}
    return "_".join(swap.get(part, part) for part in name.split("_"))


def _mirror(names: Sequence[str]) -> np.ndarray:
    """(33,) index permutation that swaps the left and right landmarks among ``names`` (others stay)."""
    perm = np.arange(len(LANDMARKS))
    for k, n in enumerate(LANDMARKS):
        if n in names:
            perm[k] = LANDMARKS.index(_other_side(n))
    return perm


_SIDED = [n for n in LANDMARKS if _other_side(n) != n]
_ARMS = ("shoulder", "elbow", "wrist", "pinky", "index", "thumb")
_LEGS = ("hip", "knee", "ankle", "heel", "foot")
# the relabellings tried: the whole body (a person seen from behind taken as facing the camera),
# the arms only, the legs only (crossed legs, a side view)
MIRRORS: dict[str, np.ndarray] = {
    "body": _mirror(_SIDED),
    "arms": _mirror([n for n in _SIDED if n.split("_")[1] in _ARMS]),
    "legs": _mirror([n for n in _SIDED if n.split("_")[1] in _LEGS]),
}


def relabel_mirrored(
    cameras: Sequence,
    xy: np.ndarray,
    visibility: np.ndarray,
    *,
    min_gain: float = 0.15,
    min_visibility: float = 0.3,
    min_landmarks: int = 6,
) -> tuple[np.ndarray, np.ndarray, list[str | None]]:
    """Swap left and right in the views where that makes them agree with the other views.

    Per view (the one with the most RANSAC outliers first), each relabelling of :data:`MIRRORS` is
    tried with the other views as they are; the one with the most inliers of
    :func:`triangulate_ransac` is kept when it adds at least ``min_gain`` of the view's visible
    landmarks (and at least 2) to the inliers. A view on another person does not improve by
    swapping and is left for :func:`inconsistent_views`.

    Returns
    -------
    xy (C, 33, 2), visibility (C, 33) relabelled (copies), and per view the relabelling applied
    (a key of :data:`MIRRORS`) or None.
    """
    xy = np.array(xy, dtype=np.float64)
    vis = np.array(visibility, dtype=np.float64)
    seen = np.isfinite(xy).all(-1) & (vis >= min_visibility)
    applied: list[str | None] = [None] * len(xy)
    if int((seen.sum(1) >= min_landmarks).sum()) < 3:  # two views always agree with each other
        return xy, vis, applied
    _, inliers, _ = triangulate_ransac(cameras, xy, vis, min_visibility=min_visibility)
    outliers = (seen & ~inliers).sum(1)
    for c in np.argsort(-outliers, kind="stable"):
        n_seen = int(seen[c].sum())
        gain = max(2, int(np.ceil(min_gain * n_seen)))
        if n_seen < min_landmarks or outliers[c] < gain:  # a relabelling cannot gain enough
            continue
        best, best_count = None, int(inliers[c].sum())
        need = best_count + gain
        for name, perm in MIRRORS.items():
            trial_xy, trial_vis = xy.copy(), vis.copy()
            trial_xy[c], trial_vis[c] = xy[c, perm], vis[c, perm]
            _, inl, _ = triangulate_ransac(cameras, trial_xy, trial_vis, min_visibility=min_visibility)
            count = int(inl[c].sum())
            if count >= need and count > best_count:
                best, best_count = name, count
        if best is not None:
            xy[c], vis[c] = xy[c, MIRRORS[best]], vis[c, MIRRORS[best]]
            applied[c] = best
            _, inliers, _ = triangulate_ransac(cameras, xy, vis, min_visibility=min_visibility)
    return xy, vis, applied


# ---------------------------------------------------------------------------------- model points


def joint_indices(skeleton: BodySkeleton) -> np.ndarray:
    """(L,) the skeleton joint carrying each of :data:`MODEL_LANDMARKS`."""
    return np.array([skeleton.index(j) for _, j, _ in MODEL_LANDMARKS])


def default_offsets(skeleton: BodySkeleton) -> np.ndarray:
    """(L, 3) the default offsets of :data:`MODEL_LANDMARKS` in their joints' rest frames."""
    rot = skeleton.rest_rotations[joint_indices(skeleton)]  # world-from-joint
    world = np.array([o for _, _, o in MODEL_LANDMARKS])
    return np.einsum("lji,lj->li", rot, world)  # R^T o


def model_points(poses: np.ndarray, skeleton: BodySkeleton, offsets: np.ndarray) -> np.ndarray:
    """(N, L, 3) world positions of the model's landmark points for (N, D) poses (eq. 4.2:
    ``wP = W_j(theta) bP`` with ``bP`` the offset in joint ``j``'s frame)."""
    w = forward_kinematics(poses, skeleton)[:, joint_indices(skeleton)]  # (N, L, 4, 4)
    return np.einsum("nlij,lj->nli", w[..., :3, :3], offsets) + w[..., :3, 3]


def fit_offsets(
    poses: np.ndarray, skeleton: BodySkeleton, points: np.ndarray, *, max_offset: float = MAX_OFFSET
) -> np.ndarray:
    """Offsets (L, 3) in the joints' frames that put the model points on triangulated landmarks.

    Parameters
    ----------
    poses : (F, D) the fitted poses of the init frames.
    points : (F, 33, 3) triangulated landmarks of those frames (all 33, NaN where unknown).

    Per landmark the median over frames of ``W_j(theta_f)^-1 X_f`` (the landmark in the joint's
    frame), moved at most ``max_offset`` from the default (a wrong init pose must not teach a
    wrong body); the default where no frame sees it.
    """
    poses = np.atleast_2d(np.asarray(poses, dtype=np.float64))
    pts = np.asarray(points, dtype=np.float64).reshape(len(poses), -1, 3)[:, MODEL_INDICES]
    w = forward_kinematics(poses, skeleton)[:, joint_indices(skeleton)]
    local = np.einsum("flji,flj->fli", w[..., :3, :3], pts - w[..., :3, 3])  # R^T (X - t)
    base = default_offsets(skeleton)
    ok = np.isfinite(local).all(-1)
    out = base.copy()
    for k in range(len(base)):
        if ok[:, k].any():
            d = np.median(local[ok[:, k], k], axis=0) - base[k]
            norm = float(np.linalg.norm(d))
            out[k] = base[k] + (d * min(1.0, max_offset / norm) if norm > 0 else d)
    return out


def save_offsets(folder: str | os.PathLike, offsets: np.ndarray) -> Path:
    """Write ``SUBJECT/keypoint_offsets.npz`` (atomically)."""
    path = Path(folder) / OFFSETS_FILE
    atomic_save(path, lambda fh: np.savez(
        fh, offsets=np.asarray(offsets, dtype=np.float64),
        landmarks=np.asarray([n for n, _, _ in MODEL_LANDMARKS]),
        joints=np.asarray([j for _, j, _ in MODEL_LANDMARKS]),
    ))  # fmt: skip
    return path


def load_offsets(folder: str | os.PathLike | None, skeleton: BodySkeleton) -> np.ndarray:
    """The subject's fitted offsets, or :func:`default_offsets` when it has none."""
    path = None if folder is None else Path(folder) / OFFSETS_FILE
    if path is None or not path.is_file():
        return default_offsets(skeleton)
    try:
        with np.load(path, allow_pickle=False) as z:
            off, names = np.asarray(z["offsets"]), [str(n) for n in z["landmarks"]]
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(f"unreadable keypoint offsets ({exc})", path=path) from None
    if names != [n for n, _, _ in MODEL_LANDMARKS] or off.shape != (len(MODEL_LANDMARKS), 3):
        raise InputError(
            "offsets are for another landmark set; rerun mocap init", path=path, field="landmarks"
        )
    if not np.all(np.isfinite(off)):
        raise InputError("offsets must be finite", path=path, field="offsets")
    return off
