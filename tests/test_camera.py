"""Camera model (thesis A.1) against OpenCV and against itself (round trips)."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from pipeline.camera.model import (
    Camera,
    distort_normalised,
    matrix_to_rodrigues,
    project_reference,
    triangulate,
    undistort_normalised,
)
from pipeline.core.errors import InputError


def random_camera(rng: np.random.Generator, *, skew: bool = True, distortion: bool = True, fisheye=False):
    w, h = int(rng.integers(320, 1920)), int(rng.integers(240, 1080))
    f = rng.uniform(0.6, 1.6) * w
    K = np.array(
        [
            [f, rng.uniform(-0.02, 0.02) * f if skew else 0.0, rng.uniform(0.4, 0.6) * w],
            [0.0, f * rng.uniform(0.95, 1.05), rng.uniform(0.4, 0.6) * h],
            [0.0, 0.0, 1.0],
        ]
    )
    if fisheye:
        dist = np.append(rng.uniform(-0.05, 0.05, 4), 0.0)
    elif distortion:
        dist = np.array(
            [
                rng.uniform(-0.3, 0.3),
                rng.uniform(-0.1, 0.1),
                *rng.uniform(-0.003, 0.003, 2),
                rng.uniform(-0.02, 0.02),
            ]
        )
    else:
        dist = np.zeros(5)
    rvec = rng.normal(size=3)
    rvec *= rng.uniform(0, np.pi) / np.linalg.norm(rvec)
    return Camera.from_rodrigues(rvec, rng.normal(size=3), K=K, size=(w, h), dist=dist, fisheye=fisheye)


def points_in_view(rng: np.random.Generator, cam: Camera, shape, spread=0.45) -> np.ndarray:
    """World points inside the camera's field of view (normalised |x|, |y| < spread), 1-8 m away."""
    xy = rng.uniform(-spread, spread, size=shape + (2,))
    z = rng.uniform(1.0, 8.0, size=shape + (1,))
    return cam.camera_to_world(np.concatenate([xy * z, z], axis=-1))


@pytest.mark.parametrize("seed", range(20))
def test_project_agrees_with_cv2_projectPoints(seed):
    rng = np.random.default_rng(seed)
    cam = random_camera(rng, skew=False)
    pts = points_in_view(rng, cam, (3, 50))  # (N, P, 3)
    ours = cam.project(pts)
    assert ours.shape == (3, 50, 2)
    ref, _ = cv2.projectPoints(pts.reshape(-1, 3), cam.rodrigues, cam.t, cam.K, cam.dist)
    np.testing.assert_allclose(ours.reshape(-1, 2), ref.reshape(-1, 2), rtol=0, atol=1e-6)


@pytest.mark.parametrize("seed", range(10))
def test_project_with_skew_matches_cv2_distortion_then_full_K(seed):
    # cv2.projectPoints ignores K[0, 1]; the thesis / Bouguet model applies the full K to the
    # distorted normalised point. Take cv2's distorted point (K = I) and apply K ourselves.
    rng = np.random.default_rng(100 + seed)
    cam = random_camera(rng, skew=True)
    assert cam.K[0, 1] != 0
    pts = points_in_view(rng, cam, (40,))
    xd, _ = cv2.projectPoints(pts, cam.rodrigues, cam.t, np.eye(3), cam.dist)
    xd = xd.reshape(-1, 2)
    expected = (cam.K @ np.hstack([xd, np.ones((len(xd), 1))]).T).T[:, :2]
    np.testing.assert_allclose(cam.project(pts), expected, rtol=0, atol=1e-6)
    # ... and document what OpenCV itself does with the skew term: it ignores it.
    cv_px, _ = cv2.projectPoints(pts, cam.rodrigues, cam.t, cam.K, cam.dist)
    no_skew = dataclasses.replace(cam, K=cam.K * np.array([[1, 0, 1], [1, 1, 1], [1, 1, 1]]))
    np.testing.assert_allclose(cv_px.reshape(-1, 2), no_skew.project(pts), atol=1e-6)


@pytest.mark.parametrize("seed", range(8))
def test_fisheye_agrees_with_cv2_fisheye(seed):
    rng = np.random.default_rng(200 + seed)
    cam = random_camera(rng, fisheye=True)
    pts = points_in_view(rng, cam, (60,), spread=1.2)
    ref, _ = cv2.fisheye.projectPoints(
        pts[None],
        cam.rodrigues,
        cam.t,
        cam.K * np.array([[1, 0, 1], [1, 1, 1], [1, 1, 1]]),
        cam.dist[:4],
        alpha=cam.K[0, 1] / cam.K[0, 0],
    )
    np.testing.assert_allclose(cam.project(pts), ref.reshape(-1, 2), rtol=0, atol=1e-6)
    rays_o, rays_d = cam.back_project_rays(cam.project(pts))
    _assert_rays_hit(rays_o, rays_d, pts)


def test_batched_projection_matches_slow_reference():
    rng = np.random.default_rng(7)
    for fisheye, distortion in ((False, False), (False, True), (True, True)):
        cam = random_camera(rng, fisheye=fisheye, distortion=distortion)
        assert cam.is_distorted == distortion
        pts = points_in_view(rng, cam, (4, 5))
        fast = cam.project(pts)
        for idx in np.ndindex(4, 5):
            np.testing.assert_allclose(fast[idx], project_reference(cam, pts[idx].tolist()), atol=1e-9)


def test_fast_path_without_distortion_and_depth():
    rng = np.random.default_rng(3)
    cam = random_camera(rng, distortion=False)
    assert not cam.is_distorted
    pts = points_in_view(rng, cam, (2, 30))
    px, depth = cam.project_with_depth(pts)
    ref, _ = cv2.projectPoints(pts.reshape(-1, 3), cam.rodrigues, cam.t, cam.K, None)
    # cv2 ignores skew: compare with the skew-free camera plus the skew term s * y
    cam_xy = cam.world_to_camera(pts)
    expected = ref.reshape(2, 30, 2).copy()
    expected[..., 0] += cam.K[0, 1] * cam_xy[..., 1] / cam_xy[..., 2]
    np.testing.assert_allclose(px, expected, atol=1e-6)
    np.testing.assert_allclose(depth, (pts @ cam.R.T + cam.t)[..., 2])
    assert np.all(depth > 0)


@pytest.mark.parametrize("seed", range(10))
def test_back_projected_ray_passes_through_point(seed):
    rng = np.random.default_rng(300 + seed)
    cam = random_camera(rng)
    pts = points_in_view(rng, cam, (5, 20))
    origins, dirs = cam.back_project_rays(cam.project(pts))
    _assert_rays_hit(origins, dirs, pts)


def _assert_rays_hit(origins, dirs, pts, tol=1e-8):
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=-1), 1.0, atol=1e-12)
    v = pts - origins
    along = np.sum(v * dirs, axis=-1)
    assert np.all(along > 0), "rays must point into the scene"
    perp = np.linalg.norm(v - along[..., None] * dirs, axis=-1)
    assert perp.max() < tol


@pytest.mark.parametrize("seed", range(10))
def test_undistort_inverts_distort_and_matches_cv2(seed):
    rng = np.random.default_rng(400 + seed)
    cam = random_camera(rng, skew=False)
    xy = rng.uniform(-0.45, 0.45, size=(200, 2))
    back = undistort_normalised(distort_normalised(xy, cam.dist), cam.dist)
    np.testing.assert_allclose(back, xy, atol=1e-12)
    px = cam.normalised_to_pixels(distort_normalised(xy, cam.dist))
    np.testing.assert_allclose(cam.undistort_points(px), xy, atol=1e-10)
    # OpenCV's undistortPoints (iterative) with a tight stopping criterion agrees
    ref = cv2.undistortPointsIter(
        px[:, None],
        cam.K,
        cam.dist,
        None,
        None,
        (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14),
    )
    np.testing.assert_allclose(cam.undistort_points(px), ref.reshape(-1, 2), atol=1e-7)


def test_undistort_marks_points_beyond_the_fold_as_nan():
    # strong barrel distortion folds back: r_d = r (1 - 0.5 r^2) peaks at r = 0.816, r_d = 0.544
    dist = np.array([-0.5, 0.0, 0.0, 0.0, 0.0])
    out = undistort_normalised(np.array([[0.3, 0.0], [0.6, 0.0]]), dist)
    assert np.isfinite(out[0]).all() and np.isnan(out[1]).all()
    np.testing.assert_allclose(distort_normalised(out[:1], dist), [[0.3, 0.0]], atol=1e-12)


def test_center_and_rodrigues_round_trip():
    rng = np.random.default_rng(11)
    cam = random_camera(rng)
    np.testing.assert_allclose(cam.world_to_camera(cam.center), 0.0, atol=1e-12)
    again = Camera.from_rodrigues(cam.rodrigues, cam.t, K=cam.K, size=cam.size, dist=cam.dist)
    np.testing.assert_allclose(again.R, cam.R, atol=1e-12)
    np.testing.assert_allclose(cv2.Rodrigues(cam.R)[0].ravel(), matrix_to_rodrigues(cam.R), atol=1e-15)


def test_look_at_places_target_at_image_centre_and_up_is_up():
    cam = Camera.look_at(eye=(4.0, -3.0, 1.5), target=(0.0, 0.0, 1.0), fov=50.0, size=(640, 480))
    np.testing.assert_allclose(cam.center, [4.0, -3.0, 1.5], atol=1e-12)
    px, depth = cam.project_with_depth(np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 2.0], [0.0, 0.0, 0.0]]))
    np.testing.assert_allclose(px[0], [319.5, 239.5], atol=1e-9)
    assert depth[0] == pytest.approx(np.linalg.norm([4.0, -3.0, 0.5]))
    assert px[1, 1] < px[0, 1] < px[2, 1]  # higher in the world = higher in the image (smaller v)
    assert abs(px[1, 0] - px[2, 0]) < 1e-6  # vertical stays vertical
    # horizontal field of view: a point at the fov edge lands on the image edge u = -0.5
    edge = cam.camera_to_world(np.array([-np.tan(np.radians(25.0)), 0.0, 1.0]))
    assert cam.project(edge)[0] == pytest.approx(-0.5)
    with pytest.raises(InputError, match="parallel"):
        Camera.look_at(eye=(0, 0, 5), target=(0, 0, 0))


def test_scaled_camera_matches_cv2_resize():
    """Render a blob at a projected point, downscale with cv2.resize, find it with the scaled camera."""
    cam = Camera.look_at(eye=(3.0, -4.0, 1.6), target=(0.2, 0.1, 1.0), fov=55.0, size=(640, 480))
    cam = dataclasses.replace(cam, K=cam.K + np.array([[0, 4.0, 11.3], [0, 0, -7.9], [0, 0, 0]]))
    point = np.array([0.5, 0.3, 1.2])
    u, v = cam.project(point)
    yy, xx = np.mgrid[0:480, 0:640].astype(np.float64)
    img = np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * 6.0**2))
    for factor, size in ((0.25, (160, 120)), (0.5, (320, 240))):
        small_cam = cam.scaled(factor)
        assert small_cam.size == size
        small = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
        sy, sx = np.mgrid[0 : size[1], 0 : size[0]].astype(np.float64)
        centroid = np.array([(small * sx).sum(), (small * sy).sum()]) / small.sum()
        np.testing.assert_allclose(small_cam.project(point), centroid, atol=2e-3)
        # wrong convention (K simply multiplied) would be off by 0.5 * (1 - factor) pixels
        naive_K = cam.K * np.array([[factor], [factor], [1.0]])
        naive_px = dataclasses.replace(small_cam, K=naive_K).project(point)
        assert np.abs(naive_px - centroid).min() > 0.5 * (1 - factor) - 0.01
    assert cam.resized((320, 240)).allclose(cam.scaled(0.5))
    with pytest.raises(InputError, match="whole number"):
        cam.scaled(0.33)


def test_triangulate_recovers_points():
    rng = np.random.default_rng(21)
    cams = [
        dataclasses.replace(
            Camera.look_at(eye=(4 * np.cos(a), 4 * np.sin(a), 1.8), target=(0, 0, 1), name=f"c{i}"),
            dist=np.array([-0.1, 0.02, 0.001, -0.001, 0.0]),
        )
        for i, a in enumerate(np.linspace(0, 2 * np.pi, 4, endpoint=False))
    ]
    pts = rng.uniform(-0.5, 0.5, size=(7, 3)) + [0, 0, 1]
    px = np.stack([c.project(pts) for c in cams])
    np.testing.assert_allclose(triangulate(cams, px), pts, atol=1e-9)
    px[0, 0] = np.nan  # camera 0 does not see point 0: still 3 views
    px[1:, 1] = np.nan  # point 1 is seen by one camera only
    out = triangulate(cams, px)
    np.testing.assert_allclose(out[0], pts[0], atol=1e-9)
    assert np.isnan(out[1]).all()


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"K": np.eye(2)}, "K"),
        ({"K": np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 2.0]])}, "K"),
        ({"K": np.array([[-1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])}, "K"),
        ({"dist": np.zeros(3)}, "dist"),
        ({"dist": [np.nan, 0, 0, 0, 0]}, "dist"),
        ({"R": np.diag([1.0, 1.0, -1.0])}, "R"),
        ({"R": np.ones((3, 3))}, "R"),
        ({"t": [0.0, 0.0]}, "t"),
        ({"t": [0.0, np.inf, 0.0]}, "t"),
        ({"size": (640,)}, "size"),
        ({"size": (640, -1)}, "size"),
        ({"size": (640, float("nan"))}, "size"),
        ({"size": ("wide", 480)}, "size"),
        ({"dist": ["a", 0, 0, 0, 0]}, "dist"),
        ({"dist": [0.1, 0, 0, 0, 0.2], "fisheye": True}, "dist"),
        ({"name": ""}, "name"),
    ],
)
def test_invalid_cameras_name_the_field(change, field):
    cam = Camera.look_at(eye=(3, 0, 1), target=(0, 0, 1), name="front")
    with pytest.raises(InputError) as info:
        dataclasses.replace(cam, **change)
    assert info.value.field == field


def test_camera_is_immutable():
    cam = Camera.look_at(eye=(3, 0, 1), target=(0, 0, 1))
    with pytest.raises(dataclasses.FrozenInstanceError):
        cam.name = "other"  # type: ignore[misc]
    with pytest.raises(ValueError):
        cam.K[0, 0] = 1.0
    four = dataclasses.replace(cam, dist=[0.1, 0.0, 0.0, 0.0])
    assert four.dist.shape == (5,) and four.dist[0] == 0.1
