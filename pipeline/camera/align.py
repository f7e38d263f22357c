"""Put a calibration's world the right way up: floor at z = 0, +Z up (DESIGN.md section 3).

Other tools' calibrations have their own world: caliscope's is often one camera's frame, anipose's the
board's first pose, a Qualisys lab's the force plates. Given world points on the floor (the performer's
feet) and above it (the top of the head), :func:`floor_frame` finds the floor plane and the up
direction, and :func:`transform_calibration` re-expresses the cameras in the new world
``x' = A x + b``; image projections do not change.

Conventions: ``A`` is a rotation (3, 3), ``b`` a translation (3,), metres. The rotation is the
smallest one taking the measured up direction to +Z, so the horizontal axes (the heading) stay
as close to the input's as they can; ``b`` moves the floor to z = 0 and nothing else.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.camera.calibration import Calibration
from pipeline.camera.model import Camera
from pipeline.core.errors import InputError
from pipeline.core.rotations import rotation_between

# Feet spread over less than this (m) across the floor cannot fix a plane's tilt: the head-over-feet
# direction is used for the up axis instead.
MIN_FLOOR_SPREAD_M = 0.5
# A head travelling this far (m) along a line is a walk, whose direction is level.
MIN_WALK_M = 0.3
# The floor height is this percentile of the feet heights: feet in the air (a step, a jump) lie above.
FLOOR_PERCENTILE = 20.0


@dataclass(frozen=True)
class FloorFrame:
    """A world re-alignment ``x' = A x + b`` and how it was found.

    Parameters
    ----------
    A : (3, 3) rotation taking the measured up direction to +Z.
    b : (3,) translation putting the floor at z = 0, metres.
    tilt_deg : angle between the input's +Z and the measured up direction, degrees.
    floor_offset_m : height of the floor in the input world, along the measured up direction, m.
    method : ``"floor plane"`` (fitted to spread-out feet), ``"head over feet, square to the walk"``
        or ``"head over feet"``.
    n_points : number of foot points used.
    length_std_m : standard deviation of the head-to-foot distance over those frames, m (a few cm
        for clean silhouettes; more when shadows or other people reach the extremes).
    """

    A: np.ndarray
    b: np.ndarray
    tilt_deg: float
    floor_offset_m: float
    method: str
    n_points: int
    length_std_m: float = 0.0


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(abs(np.dot(a, b)), 0.0, 1.0))))


def floor_frame(feet: np.ndarray, heads: np.ndarray) -> FloorFrame:
    """The re-alignment that puts ``feet`` on z = 0 with ``heads`` above them.

    Parameters
    ----------
    feet : (N, 3) world points on the floor (lowest points of the performer), NaN rows ignored.
    heads : (N, 3) world points above them (tops of the head), NaN rows ignored.

    The up direction is the mean head minus the mean foot; where the feet spread over the floor
    (at least :data:`MIN_FLOOR_SPREAD_M`), the normal of the plane fitted to them (SVD) replaces
    it, oriented the same way; where they follow a line (a walk), the up direction is made square to
    that line. Raises InputError with fewer than 3 usable points.
    """
    feet = np.asarray(feet, dtype=np.float64).reshape(-1, 3)
    heads = np.asarray(heads, dtype=np.float64).reshape(-1, 3)
    ok = np.isfinite(feet).all(axis=1) & np.isfinite(heads).all(axis=1)
    feet, heads = feet[ok], heads[ok]
    if len(feet) < 3:
        raise InputError(
            f"only {len(feet)} frames where the performer's feet and head were found in two or more views; "
            "need at least 3 (check the silhouettes, or give more frames)",
            field="frames",
        )
    # the mean head over the mean foot: in a single frame the lowest point is the front or the back
    # foot, but over a stride (and in every standing frame) the two means stand one above the other
    up = heads.mean(axis=0) - feet.mean(axis=0)
    up /= np.linalg.norm(up)
    centred = feet - feet.mean(axis=0)
    _, sv, vt = np.linalg.svd(centred, full_matrices=False)
    spread = 4.0 * sv / np.sqrt(len(feet))  # +-2 standard deviations along each principal axis
    method = "head over feet"
    if spread[1] >= MIN_FLOOR_SPREAD_M:  # footsteps over an area: the floor plane itself
        normal = vt[2] if np.dot(vt[2], up) > 0 else -vt[2]
        if _angle_deg(normal, up) < 30.0:
            up, method = normal, "floor plane"
    else:
        # a walk: the head travels level along a line, so the up axis is square to it. This removes
        # the lean of the head-over-feet direction along the walk (the trailing foot is more often
        # the lowest); a jump (the head's line near vertical) keeps the head-over-feet direction
        _, hs, ht = np.linalg.svd(heads - heads.mean(axis=0), full_matrices=False)
        if 4.0 * hs[0] / np.sqrt(len(heads)) >= MIN_WALK_M and _angle_deg(ht[0], up) > 60.0:
            up = up - np.dot(up, ht[0]) * ht[0]
            up /= np.linalg.norm(up)
            method = "head over feet, square to the walk"
    A = rotation_between(up, np.array([0.0, 0.0, 1.0]))
    heights = feet @ up
    floor = float(np.percentile(heights, FLOOR_PERCENTILE))
    tilt = float(np.degrees(np.arccos(np.clip(up[2], -1.0, 1.0))))
    length_std = float(np.linalg.norm(heads - feet, axis=1).std())
    return FloorFrame(A, np.array([0.0, 0.0, -floor]), tilt, floor, method, int(len(feet)), length_std)


# Evidence too weak to level a world: measured on a clean raster walk 12 of 12 frames usable and the
# head-to-foot distance steady to 1.2 cm; on the Pose2Sim capture's background-subtraction silhouettes
# (shadows, a treadmill, a second person) 17 of 60 frames and 12 cm, which read a level lab 10 deg tilted.
MIN_USABLE_SHARE = 0.5
MAX_LENGTH_STD_M = 0.05


def check_evidence(frame: FloorFrame, n_frames: int) -> None:
    """Refuse a floor frame found on too few frames, or on head-to-foot distances that wander."""
    if frame.n_points < MIN_USABLE_SHARE * n_frames or frame.length_std_m > MAX_LENGTH_STD_M:
        raise InputError(
            f"the silhouettes are not clean enough to level the world: {frame.n_points} of {n_frames} "
            f"frames usable, head-to-foot distance varies by {100 * frame.length_std_m:.0f} cm (it would "
            f"tilt the world by {frame.tilt_deg:.1f} deg); give person masks (mocap segment) or a clean "
            "plate, or --force",
            field="frames",
        )


def transform_calibration(calib: Calibration, A: np.ndarray, b: np.ndarray) -> Calibration:
    """The cameras of ``calib`` in the world ``x' = A x + b`` (same images; ``A`` a rotation).

    ``x_cam = R x + t = R A^T (x' - b) + t``, so ``R' = R A^T`` and ``t' = t - R A^T b``.
    """
    A = np.asarray(A, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if A.shape != (3, 3) or np.abs(A @ A.T - np.eye(3)).max() > 1e-9 or np.linalg.det(A) < 0:
        raise InputError("A must be a rotation matrix", field="A")
    cams = []
    for cam in calib:
        R = cam.R @ A.T
        cams.append(Camera(cam.name, cam.size, cam.K, cam.dist, R, cam.t - R @ b, cam.fisheye))
    return Calibration(tuple(cams), calib.metadata)
