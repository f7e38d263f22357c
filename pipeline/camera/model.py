"""Calibrated camera model: intrinsics K (with skew), lens distortion, extrinsics R, t (thesis A.1).

Conventions (DESIGN.md section 3, OpenCV pinhole):

- World: metres, right-handed, Z up.
- Extrinsics map world to camera: ``x_cam = R @ x_world + t``; the camera looks along its +z axis,
  +x is image right and +y is image down.
- Normalised image coordinates are ``(x, y) = (X / Z, Y / Z)`` of the camera-frame point.
- Distortion ``dist = [k1, k2, p1, p2, k3]`` acts on normalised coordinates (Brown-Conrady, the
  OpenCV order)::

      r2 = x^2 + y^2
      radial = 1 + k1 r2 + k2 r2^2 + k3 r2^3
      x_d = x radial + 2 p1 x y + p2 (r2 + 2 x^2)
      y_d = y radial + p1 (r2 + 2 y^2) + 2 p2 x y

- Pixels: ``[u, v, 1] = K @ [x_d, y_d, 1]`` with ``K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]]``, so
  ``u = fx x_d + s y_d + cx`` (the skew ``s = fx * alpha_c`` of Bouguet's toolbox, thesis A.1).
  Pixel centres are at integer coordinates, the origin is the centre of the top-left pixel; a
  ``w x h`` image covers ``[-0.5, w - 0.5] x [-0.5, h - 0.5]``.
- ``fisheye=True`` selects OpenCV's fisheye (equidistant) model instead: ``theta = atan2(rho, Z)``,
  ``theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)`` with
  ``dist = [k1, k2, k3, k4, 0]``, and ``(x_d, y_d) = theta_d (X, Y) / rho``.

Note on OpenCV: ``cv2.projectPoints`` and ``cv2.undistortPoints`` ignore ``K[0, 1]`` (they read only
fx, fy, cx, cy); with zero skew they agree with this model, with skew they differ by ``s * y_d``
pixels. ``cv2.fisheye.projectPoints`` supports skew through ``alpha = s / fx``.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numba as nb
import numpy as np

from pipeline.core.errors import InputError
from pipeline.core.validate import as_array, check_trailing_shape

log = logging.getLogger(__name__)

_ORTHO_TOL = 1e-6
_UNDISTORT_ITERATIONS = 30
_UNDISTORT_TOL = 1e-12


def _frozen(arr: np.ndarray) -> np.ndarray:
    arr = np.array(arr, dtype=np.float64, copy=True)
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True, eq=False)
class Camera:
    """One calibrated camera.

    Parameters
    ----------
    name : camera name (the key used in calibration files and session folders).
    size : (width, height) of the image in pixels.
    K : (3, 3) float64, intrinsic matrix ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``, pixels.
    dist : (5,) float64, ``[k1, k2, p1, p2, k3]`` (pinhole) or ``[k1, k2, k3, k4, 0]`` (fisheye).
        Four values are accepted and padded with a zero.
    R : (3, 3) float64, rotation world -> camera (orthonormal, det +1).
    t : (3,) float64, translation world -> camera, metres.
    fisheye : use OpenCV's fisheye (equidistant) distortion model.

    Instances are immutable (their arrays are read-only); use :func:`dataclasses.replace` to
    derive a modified camera (it re-validates).
    """

    name: str
    size: tuple[int, int]
    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray
    fisheye: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise InputError(f"camera name must be a non-empty string, got {self.name!r}", field="name")
        where = f"camera {self.name!r}"
        try:
            size = tuple(self.size)
        except TypeError:
            raise InputError(
                f"{where}: size must be (width, height), got {self.size!r}", field="size"
            ) from None
        try:
            whole = len(size) == 2 and all(float(v) == int(v) and int(v) > 0 for v in size)
        except (TypeError, ValueError, OverflowError):
            whole = False
        if not whole:
            raise InputError(f"{where}: size must be two positive integers, got {self.size!r}", field="size")
        object.__setattr__(self, "size", (int(size[0]), int(size[1])))

        K = _checked(self.K, "K", (3, 3), where)
        if K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
            raise InputError(
                f"{where}: K must be upper triangular with K[2, 2] = 1, got {K.tolist()}", field="K"
            )
        if not (K[0, 0] > 0 and K[1, 1] > 0):
            raise InputError(f"{where}: focal lengths K[0,0], K[1,1] must be positive", field="K")
        object.__setattr__(self, "K", _frozen(K))

        dist = _checked(np.zeros(5) if self.dist is None else self.dist, "dist", None, where).reshape(-1)
        if dist.shape == (4,):
            dist = np.append(dist, 0.0)
        dist = _checked(dist, "dist", (5,), where)
        if self.fisheye and dist[4] != 0:
            raise InputError(
                f"{where}: a fisheye camera has 4 coefficients k1..k4; dist[4] must be 0", field="dist"
            )
        object.__setattr__(self, "dist", _frozen(dist))

        R = _checked(self.R, "R", (3, 3), where)
        if np.abs(R @ R.T - np.eye(3)).max() > _ORTHO_TOL or np.linalg.det(R) < 0:
            raise InputError(f"{where}: R is not a rotation matrix (orthonormal, det +1)", field="R")
        object.__setattr__(self, "R", _frozen(R))
        object.__setattr__(self, "t", _frozen(_checked(self.t, "t", (3,), where)))
        object.__setattr__(self, "fisheye", bool(self.fisheye))

    # ------------------------------------------------------------------ constructors

    @classmethod
    def from_rodrigues(
        cls,
        rvec: Sequence[float] | np.ndarray,
        tvec: Sequence[float] | np.ndarray,
        *,
        K: np.ndarray,
        size: tuple[int, int],
        dist: Sequence[float] | np.ndarray | None = None,
        name: str = "cam_0",
        fisheye: bool = False,
    ) -> Camera:
        """Camera from an OpenCV Rodrigues rotation vector ``rvec`` (3,) and ``tvec`` (3,), metres."""
        rvec = as_array(rvec, "rvec").reshape(-1)
        if rvec.shape != (3,):
            raise InputError(f"expected 3 values, got {rvec.shape}", field="rvec")
        return cls(
            name, size, K, np.zeros(5) if dist is None else dist, rodrigues_to_matrix(rvec), tvec, fisheye
        )

    @classmethod
    def look_at(
        cls,
        eye: Sequence[float] | np.ndarray,
        target: Sequence[float] | np.ndarray,
        up: Sequence[float] | np.ndarray = (0.0, 0.0, 1.0),
        *,
        fov: float = 60.0,
        size: tuple[int, int] = (640, 480),
        name: str = "cam_0",
        dist: Sequence[float] | np.ndarray | None = None,
    ) -> Camera:
        """A distortion-free camera at ``eye`` looking at ``target`` with world ``up`` appearing upwards.

        Parameters
        ----------
        eye, target : (3,) world positions, metres.
        up : (3,) world direction that appears as image "up" (-y); default +Z.
        fov : horizontal field of view, degrees (0, 180).
        size : (width, height), pixels. Square pixels, no skew, principal point at the image
            centre ``((w - 1) / 2, (h - 1) / 2)``.
        """
        eye = as_array(eye, "eye", shape=(3,))
        target = as_array(target, "target", shape=(3,))
        up = as_array(up, "up", shape=(3,))
        if not 0.0 < fov < 180.0:
            raise InputError(f"field of view must be in (0, 180) degrees, got {fov}", field="fov")
        forward = target - eye
        norm = np.linalg.norm(forward)
        if norm < 1e-12:
            raise InputError("eye and target coincide", field="target")
        z = forward / norm
        x = np.cross(z, up)
        if np.linalg.norm(x) < 1e-9 * max(np.linalg.norm(up), 1e-300):
            raise InputError("viewing direction is parallel to up; choose another up vector", field="up")
        x /= np.linalg.norm(x)
        y = np.cross(z, x)  # image down
        R = np.stack([x, y, z])
        w, h = size
        f = 0.5 * w / np.tan(np.radians(fov) / 2.0)
        K = np.array([[f, 0.0, (w - 1) / 2.0], [0.0, f, (h - 1) / 2.0], [0.0, 0.0, 1.0]])
        return cls(name, size, K, np.zeros(5) if dist is None else dist, R, -R @ eye)

    # ------------------------------------------------------------------ derived quantities

    @property
    def width(self) -> int:
        return self.size[0]

    @property
    def height(self) -> int:
        return self.size[1]

    @property
    def center(self) -> np.ndarray:
        """(3,) camera centre in world coordinates, metres: ``-R^T t``."""
        return -self.R.T @ self.t

    @property
    def rodrigues(self) -> np.ndarray:
        """(3,) Rodrigues rotation vector of ``R`` (axis * angle, radians), as ``cv2.Rodrigues``."""
        return matrix_to_rodrigues(self.R)

    @property
    def projection_matrix(self) -> np.ndarray:
        """(3, 4) ``K [R | t]`` (ignores distortion)."""
        return self.K @ np.hstack([self.R, self.t[:, None]])

    @property
    def is_distorted(self) -> bool:
        return self.fisheye or bool(np.any(self.dist != 0))

    def allclose(self, other: Camera, atol: float = 1e-12) -> bool:
        """True when every parameter of ``other`` matches this camera within ``atol``."""
        return (
            self.name == other.name
            and self.size == other.size
            and self.fisheye == other.fisheye
            and all(
                np.allclose(getattr(self, f), getattr(other, f), rtol=0, atol=atol)
                for f in ("K", "dist", "R", "t")
            )
        )

    def scaled(self, factor: float) -> Camera:
        """The camera of this image resized by ``factor`` (e.g. 0.25: 640x480 -> 160x120).

        ``width * factor`` and ``height * factor`` must be integers. See :meth:`resized`.
        """
        w, h = self.size[0] * factor, self.size[1] * factor
        if not (factor > 0 and abs(w - round(w)) < 1e-9 and abs(h - round(h)) < 1e-9):
            raise InputError(
                f"size {self.size} times {factor} is not a whole number of pixels", field="factor"
            )
        return self.resized((int(round(w)), int(round(h))))

    def resized(self, size: tuple[int, int]) -> Camera:
        """The camera of this image resampled to ``size = (width, height)``, as ``cv2.resize`` does.

        A pixel edge at continuous coordinate ``u + 0.5`` scales by ``s = new / old``; with pixel
        centres at integers, ``u' = s (u + 0.5) - 0.5``. Hence ``fx, s_xy -> sx * fx, sx * s_xy``,
        ``fy -> sy * fy``, ``cx -> sx (cx + 0.5) - 0.5``, ``cy -> sy (cy + 0.5) - 0.5``; distortion
        (on normalised coordinates) and extrinsics are unchanged.
        """
        new_w, new_h = int(size[0]), int(size[1])
        if new_w <= 0 or new_h <= 0:
            raise InputError(f"size must be positive, got {size}", field="size")
        sx, sy = new_w / self.size[0], new_h / self.size[1]
        K = self.K.copy()
        K[0, 0] *= sx
        K[0, 1] *= sx
        K[0, 2] = sx * (K[0, 2] + 0.5) - 0.5
        K[1, 1] *= sy
        K[1, 2] = sy * (K[1, 2] + 0.5) - 0.5
        return dataclasses.replace(self, size=(new_w, new_h), K=K)

    # ------------------------------------------------------------------ projection

    def world_to_camera(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) world points, metres -> (..., 3) camera-frame points ``R x + t``."""
        points = np.asarray(points, dtype=np.float64)
        check_trailing_shape(points, "points", (3,))
        flat = points.reshape(-1, 3)  # one BLAS matmul instead of a batched one
        return (flat @ self.R.T + self.t).reshape(points.shape)

    def camera_to_world(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) camera-frame points -> (..., 3) world points ``R^T (x - t)``."""
        points = np.asarray(points, dtype=np.float64)
        check_trailing_shape(points, "points", (3,))
        return (points - self.t) @ self.R

    def project(self, points: np.ndarray) -> np.ndarray:
        """Project world points to pixels (thesis A.1).

        Parameters
        ----------
        points : (..., 3) float, world coordinates, metres; typically (N, P, 3) for N poses.

        Returns
        -------
        (..., 2) float64 pixel coordinates ``(u, v)``. Points on the camera plane give inf;
        points behind the camera project through the centre (check the depth from
        :meth:`project_with_depth`).
        """
        return self.project_with_depth(points)[0]

    def project_with_depth(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Like :meth:`project`, also returning the camera-frame depth Z (..., ), metres (> 0 in front).

        Pinhole cameras (with or without distortion) go through :func:`project_points`, the one
        projection every renderer and likelihood uses; fisheye cameras through their own model.
        """
        if self.fisheye:
            cam = self.world_to_camera(points)
            return self.camera_points_to_pixels(cam), cam[..., 2]
        points = np.asarray(points, dtype=np.float64)
        check_trailing_shape(points, "points", (3,))
        # one point per row of the kernel's batch axis, so its parallel loop spreads over the points
        screen = project_points(points.reshape(-1, 1, 3), self.K[None], self.R[None], self.t[None],
                                self.dist[None])
        screen = screen.reshape(points.shape[:-1] + (3,))
        return np.ascontiguousarray(screen[..., :2]), np.ascontiguousarray(screen[..., 2])

    def camera_points_to_pixels(self, cam: np.ndarray) -> np.ndarray:
        """(..., 3) camera-frame points -> (..., 2) pixels (distortion and K applied)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            if self.fisheye:
                xy = _fisheye_distort_camera(cam, self.dist)
            else:
                xy = cam[..., :2] / cam[..., 2:3]
                if self.is_distorted:
                    xy = distort_normalised(xy, self.dist)
        return self.normalised_to_pixels(xy)

    def normalised_to_pixels(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) distorted normalised coordinates -> (..., 2) pixels: ``K @ [x, y, 1]``."""
        K = self.K
        x, y = xy[..., 0], xy[..., 1]
        return np.stack([K[0, 0] * x + K[0, 1] * y + K[0, 2], K[1, 1] * y + K[1, 2]], axis=-1)

    def pixels_to_normalised(self, pixels: np.ndarray) -> np.ndarray:
        """(..., 2) pixels -> (..., 2) distorted normalised coordinates: ``K^-1 @ [u, v, 1]``."""
        K = self.K
        y = (pixels[..., 1] - K[1, 2]) / K[1, 1]
        x = (pixels[..., 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
        return np.stack([x, y], axis=-1)

    # ------------------------------------------------------------------ inverse

    def undistort_points(self, pixels: np.ndarray) -> np.ndarray:
        """Pixels -> undistorted normalised coordinates ``(X / Z, Y / Z)``.

        Inverts the distortion by Newton's method on the 2x2 Jacobian (pinhole) or on theta
        (fisheye), to 1e-12 in normalised units. Pixels whose inversion does not converge (beyond
        the range where the distortion polynomial is monotonic) come back as NaN.

        Parameters
        ----------
        pixels : (..., 2) float, pixel coordinates.

        Returns
        -------
        (..., 2) float64 normalised coordinates.
        """
        pixels = np.asarray(pixels, dtype=np.float64)
        check_trailing_shape(pixels, "pixels", (2,))
        xd = self.pixels_to_normalised(pixels)
        if self.fisheye:
            return _fisheye_undistort(xd, self.dist, tan=True)
        if not self.is_distorted:
            return xd
        return undistort_normalised(xd, self.dist)

    def back_project_rays(self, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Viewing rays through pixels, in world coordinates.

        Parameters
        ----------
        pixels : (..., 2) float, pixel coordinates.

        Returns
        -------
        origins : (..., 3) float64, the camera centre (broadcast), metres.
        directions : (..., 3) float64, unit directions in world coordinates (pointing away from
            the camera, into the scene).
        """
        pixels = np.asarray(pixels, dtype=np.float64)
        check_trailing_shape(pixels, "pixels", (2,))
        if self.fisheye:
            d_cam = _fisheye_undistort(self.pixels_to_normalised(pixels), self.dist, tan=False)
        else:
            xy = self.undistort_points(pixels)
            d_cam = np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1)
            d_cam /= np.linalg.norm(d_cam, axis=-1, keepdims=True)
        directions = d_cam @ self.R  # R^T d for row vectors
        origins = np.broadcast_to(self.center, directions.shape).copy()
        return origins, directions

    def __repr__(self) -> str:
        fx, fy = self.K[0, 0], self.K[1, 1]
        c = self.center
        return (
            f"Camera({self.name!r}, size={self.size}, f=({fx:.1f}, {fy:.1f}), "
            f"center=({c[0]:.3f}, {c[1]:.3f}, {c[2]:.3f}) m{', fisheye' if self.fisheye else ''})"
        )


# ---------------------------------------------------------------------- helpers


def _checked(value: object, name: str, shape: tuple[int, ...] | None, where: str) -> np.ndarray:
    try:
        return as_array(value, name, shape=shape)
    except InputError as exc:
        raise InputError(f"{where}: {exc.message}", field=name) from None


def rodrigues_to_matrix(rvec: np.ndarray) -> np.ndarray:
    """(3,) Rodrigues vector (axis * angle, radians) -> (3, 3) rotation matrix (via cv2.Rodrigues)."""
    return cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))[0]


def matrix_to_rodrigues(R: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix -> (3,) Rodrigues vector, angle in [0, pi] (via cv2.Rodrigues)."""
    return cv2.Rodrigues(np.asarray(R, dtype=np.float64))[0].reshape(3)


def project_points(
    points: np.ndarray, K: np.ndarray, R: np.ndarray, t: np.ndarray, dist: np.ndarray
) -> np.ndarray:
    """Project world points into ``C`` pinhole cameras (the one projection of the pipeline, thesis A.1).

    Parameters
    ----------
    points : (N, V, 3) float, world coordinates, metres (e.g. N posed meshes of V vertices).
    K : (C, 3, 3) intrinsic matrices (skew allowed); R : (C, 3, 3) world -> camera rotations;
    t : (C, 3) translations, metres; dist : (C, 5) ``[k1, k2, p1, p2, k3]`` (all zero: none).

    Returns
    -------
    (N, C, V, 3) float64: pixel u, pixel v and the camera-frame depth Z, metres. Points on the
    camera plane give inf / nan; points behind keep their negative Z (the rasteriser culls them).

    The conventions of the module docstring, written out per coordinate in a compiled loop
    (``X = R00 x + R01 y + R02 z + t0``, ``x' = X / Z``, Brown-Conrady on ``(x', y')`` as
    :func:`distort_normalised`, then ``u = fx x_d + s y_d + cx``). Fisheye cameras are not handled
    here (:meth:`Camera.project_with_depth`). The readable reference is :func:`project_reference`.
    """
    pts = np.ascontiguousarray(points, dtype=np.float64)
    out = np.empty((pts.shape[0], R.shape[0], pts.shape[1], 3))
    R, t, K, dist = (np.ascontiguousarray(a, dtype=np.float64) for a in (R, t, K, dist))
    _project_kernel(pts, R, t, K, dist, out)
    return out


@nb.njit(cache=True, parallel=True, error_model="numpy")
def _project_kernel(points, R, t, K, dist, out):  # pragma: no cover - numba
    n, nv = points.shape[0], points.shape[1]
    for i in nb.prange(n):
        for c in range(R.shape[0]):
            k1, k2, p1, p2, k3 = dist[c, 0], dist[c, 1], dist[c, 2], dist[c, 3], dist[c, 4]
            distorted = k1 != 0.0 or k2 != 0.0 or p1 != 0.0 or p2 != 0.0 or k3 != 0.0
            for j in range(nv):
                x, y, z = points[i, j, 0], points[i, j, 1], points[i, j, 2]
                cx = R[c, 0, 0] * x + R[c, 0, 1] * y + R[c, 0, 2] * z + t[c, 0]
                cy = R[c, 1, 0] * x + R[c, 1, 1] * y + R[c, 1, 2] * z + t[c, 1]
                cz = R[c, 2, 0] * x + R[c, 2, 1] * y + R[c, 2, 2] * z + t[c, 2]
                u = cx / cz
                v = cy / cz
                if distorted:  # distort_normalised, term by term
                    r2 = u * u + v * v
                    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
                    uv2 = 2.0 * u * v
                    ud = u * radial + p1 * uv2 + p2 * (r2 + 2.0 * u * u)
                    v = v * radial + p1 * (r2 + 2.0 * v * v) + p2 * uv2
                    u = ud
                out[i, c, j, 0] = K[c, 0, 0] * u + K[c, 0, 1] * v + K[c, 0, 2]
                out[i, c, j, 1] = K[c, 1, 1] * v + K[c, 1, 2]
                out[i, c, j, 2] = cz


def distort_normalised(xy: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Apply Brown-Conrady distortion ``[k1, k2, p1, p2, k3]`` to (..., 2) normalised coordinates."""
    k1, k2, p1, p2, k3 = dist
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xy2 = 2.0 * x * y
    xd = x * radial + p1 * xy2 + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + p2 * xy2
    return np.stack([xd, yd], axis=-1)


def _distortion_residual_and_jacobian(x, y, u, v, dist):
    """Residual ``distort(x, y) - (u, v)`` and its 2x2 Jacobian ``[[a, b], [c, d]]``."""
    k1, k2, p1, p2, k3 = dist
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    dradial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)  # d radial / d r2
    fx = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x) - u
    fy = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y - v
    a = radial + 2.0 * x * x * dradial + 2.0 * p1 * y + 6.0 * p2 * x
    b = 2.0 * x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y
    d = radial + 2.0 * y * y * dradial + 6.0 * p1 * y + 2.0 * p2 * x
    return fx, fy, a, b, b, d


def undistort_normalised(xd: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Invert :func:`distort_normalised` by Newton's method.

    Returns NaN where it does not converge or converges onto the far side of a fold of the
    distortion polynomial (Jacobian determinant <= 0), where no physical ray maps.
    """
    u, v = xd[..., 0], xd[..., 1]
    x, y = u.copy(), v.copy()
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for _ in range(_UNDISTORT_ITERATIONS):
            fx, fy, a, b, c, d = _distortion_residual_and_jacobian(x, y, u, v, dist)
            det = a * d - b * c
            dx = (d * fx - b * fy) / det
            dy = (a * fy - c * fx) / det
            x = x - dx
            y = y - dy
            if np.all(np.abs(dx) + np.abs(dy) < _UNDISTORT_TOL):
                break
        fx, fy, a, b, c, d = _distortion_residual_and_jacobian(x, y, u, v, dist)
        bad = ~((np.abs(fx) + np.abs(fy) < 1e-9) & (a * d - b * c > 0))
    out = np.stack([x, y], axis=-1)
    if np.any(bad):
        log.debug("undistortion did not converge for %d points", int(bad.sum()))
        out[bad] = np.nan
    return out


def _fisheye_distort_camera(cam: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Camera-frame points (..., 3) -> distorted normalised fisheye coordinates (..., 2)."""
    k1, k2, k3, k4 = dist[:4]
    X, Y, Z = cam[..., 0], cam[..., 1], cam[..., 2]
    rho = np.hypot(X, Y)
    theta = np.arctan2(rho, Z)
    t2 = theta * theta
    theta_d = theta * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
    # theta_d / rho -> 1 / Z as rho -> 0 (on the optical axis)
    scale = np.where(rho > 1e-15 * np.abs(Z), theta_d / np.where(rho > 0, rho, 1.0), 1.0 / Z)
    return np.stack([X * scale, Y * scale], axis=-1)


def _fisheye_undistort(xd: np.ndarray, dist: np.ndarray, *, tan: bool) -> np.ndarray:
    """Invert the fisheye model: normalised (..., 2) -> (X/Z, Y/Z) if ``tan`` else unit rays (..., 3)."""
    k1, k2, k3, k4 = dist[:4]
    theta_d = np.hypot(xd[..., 0], xd[..., 1])
    theta = theta_d.copy()
    for _ in range(_UNDISTORT_ITERATIONS):
        t2 = theta * theta
        f = theta * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) - theta_d
        df = 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)))
        step = f / df
        theta = theta - step
        if np.all(np.abs(step) < _UNDISTORT_TOL):
            break
    safe = np.where(theta_d > 0, theta_d, 1.0)
    if tan:
        scale = np.where(theta_d > 0, np.tan(theta) / safe, 1.0)
        out = xd * scale[..., None]
        out[(theta >= np.pi / 2) | (theta < 0)] = np.nan
        return out
    s = np.where(theta_d > 0, np.sin(theta) / safe, 1.0)
    return np.concatenate([xd * s[..., None], np.cos(theta)[..., None]], axis=-1)


def project_reference(camera: Camera, point: Sequence[float]) -> tuple[float, float]:
    """Slow, readable projection of ONE world point (the reference for :meth:`Camera.project`)."""
    X, Y, Z = (sum(camera.R[i][j] * point[j] for j in range(3)) + camera.t[i] for i in range(3))
    if camera.fisheye:
        k1, k2, k3, k4 = camera.dist[:4]
        rho = (X * X + Y * Y) ** 0.5
        theta = float(np.arctan2(rho, Z))
        theta_d = theta * (1 + k1 * theta**2 + k2 * theta**4 + k3 * theta**6 + k4 * theta**8)
        xd, yd = (X * theta_d / rho, Y * theta_d / rho) if rho > 0 else (X / Z, Y / Z)
    else:
        k1, k2, p1, p2, k3 = camera.dist
        x, y = X / Z, Y / Z
        r2 = x * x + y * y
        radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    K = camera.K
    return (K[0][0] * xd + K[0][1] * yd + K[0][2], K[1][1] * yd + K[1][2])


def common_size(cameras: Sequence[Camera], field: str = "cameras") -> tuple[int, int]:
    """The image size ``(width, height)`` that all ``cameras`` share.

    Raises InputError naming ``field`` when they do not (renderers and likelihoods draw every view
    into one buffer shape).
    """
    sizes = {tuple(c.size) for c in cameras}
    if len(sizes) != 1:
        raise InputError(f"all cameras must share one image size, got {sorted(sizes)}", field=field)
    (size,) = sizes
    return size


def triangulate(cameras: Sequence[Camera], pixels: np.ndarray) -> np.ndarray:
    """Linear (DLT) triangulation of points seen by several cameras.

    Parameters
    ----------
    cameras : C cameras.
    pixels : (C, ..., 2) float pixel coordinates; NaN marks a camera that does not see the point.

    Returns
    -------
    (..., 3) float64 world points, metres (NaN where fewer than two cameras see a point).
    Uses undistorted normalised coordinates, so lens distortion is accounted for.
    """
    pixels = np.asarray(pixels, dtype=np.float64)
    if pixels.ndim < 2 or pixels.shape[0] != len(cameras) or pixels.shape[-1] != 2:
        raise InputError(f"expected shape ({len(cameras)}, ..., 2), got {pixels.shape}", field="pixels")
    batch = pixels.shape[1:-1]
    flat = pixels.reshape(len(cameras), -1, 2)
    rows = []
    for cam, px in zip(cameras, flat, strict=True):
        xy = cam.undistort_points(px)  # (M, 2)
        P = np.hstack([cam.R, cam.t[:, None]])  # normalised projection (3, 4)
        seen = np.all(np.isfinite(xy), axis=-1, keepdims=True)
        xy = np.where(seen, xy, 0.0)
        w = seen.astype(np.float64)
        rows.append(w * (xy[:, 0:1] * P[2] - P[0]))
        rows.append(w * (xy[:, 1:2] * P[2] - P[1]))
    A = np.stack(rows, axis=1)  # (M, 2C, 4)
    _, _, vt = np.linalg.svd(A)
    X = vt[:, -1, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        out = X[:, :3] / X[:, 3:4]
    n_seen = np.isfinite(flat).all(axis=-1).sum(axis=0)
    out[n_seen < 2] = np.nan
    return out.reshape(batch + (3,))
