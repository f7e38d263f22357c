"""The numba rasteriser against the numpy reference (pixel for pixel), analytic scenes and OpenCV."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from render_helpers import random_triangles, ring_cameras, signed_volume, uv_sphere

from pipeline.core.errors import InputError
from pipeline.render import (
    face_labels_from_vertex_labels,
    flatten_views,
    project_vertices,
    render,
    render_colour,
    render_depth,
    render_labels,
    render_silhouette,
    render_textured,
    render_visibility,
)
from pipeline.render.reference import render_reference, triangle_coverage_reference, visibility_reference

SIZE = (40, 32)


def _sphere_screen(n_poses=2, size=(64, 48)):
    v, f = uv_sphere(8, 12, 0.35)
    rng = np.random.default_rng(1)
    posed = v[None] + rng.normal(0, 0.08, (n_poses, 1, 3))
    screen = project_vertices(posed, ring_cameras(size))
    return screen, f, v


@pytest.mark.parametrize("cull", [False, True])
def test_random_triangles_match_reference_bit_for_bit(cull):
    rng = np.random.default_rng(0)
    screens, faces = [], None
    for _ in range(3):
        s, faces = random_triangles(rng, 25, SIZE)
        screens.append(s)
    screen = np.stack(screens)
    face_ids, depth = render_visibility(screen, faces, SIZE, cull_backfaces=cull)
    for b in range(3):
        ref_face, ref_invz = visibility_reference(screen[b], faces, SIZE, cull_backfaces=cull)
        np.testing.assert_array_equal(face_ids[b], ref_face)
        ref_depth = np.where(ref_face >= 0, 1.0 / np.where(ref_face >= 0, ref_invz, 1.0), np.inf)
        np.testing.assert_array_equal(depth[b], ref_depth.astype(np.float32))
    assert (face_ids >= 0).sum() > 500  # the scene is not trivially empty
    if cull:  # culling dropped roughly half the faces
        full, _ = render_visibility(screen, faces, SIZE)
        assert len(np.unique(face_ids)) < len(np.unique(full))


def test_every_mode_matches_reference_on_a_sphere():
    screen, f, v = _sphere_screen()
    size = (64, 48)
    rng = np.random.default_rng(2)
    colours = rng.uniform(0, 100, (len(v), 3))
    uvs = rng.uniform(0, 1, (len(f), 3, 2))
    tex = rng.uniform(0, 1, (9, 7, 3))
    labels = rng.integers(0, 5, len(f)).astype(np.int32)
    kw = dict(colours=colours, uvs=uvs, texture=tex, face_labels=labels, background=(1.0, 2.0, 3.0))
    for mode in ("silhouette", "depth", "colour", "textured", "label"):
        extra = {k: kw[k] for k in {"colour": ["colours", "background"], "textured": ["uvs", "texture"],
                                      "label": ["face_labels"]}.get(mode, [])}
        img = render(screen, f, size, mode, **extra)
        assert img.shape[:4] == (2, 3, 48, 64)
        for n in range(2):
            for c in range(3):
                ref = render_reference(screen[n, c], f, size, mode, **extra)
                np.testing.assert_array_equal(img[n, c], ref, err_msg=f"mode {mode}, pose {n}, view {c}")


def _grid(nx, ny, x0, y0, step, z=2.0):
    xs, ys = np.meshgrid(x0 + step * np.arange(nx + 1), y0 + step * np.arange(ny + 1))
    v = np.column_stack([xs.ravel(), ys.ravel(), np.full(xs.size, z)])
    faces = []
    for j in range(ny):
        for i in range(nx):
            a = j * (nx + 1) + i
            b, c, d = a + 1, a + nx + 2, a + nx + 1
            if (i + j) % 2:  # alternate the diagonal direction
                faces += [(a, b, c), (a, c, d)]
            else:
                faces += [(a, b, d), (b, c, d)]
    return v, np.array(faces, np.int32)


@pytest.mark.parametrize("step", [1.0, 1.5, 2.0, 0.5])
def test_shared_edges_draw_every_pixel_exactly_once(step):
    # vertices on pixel centres and half-pixels: many pixel centres lie exactly on shared edges
    v, f = _grid(12, 10, 3.0, 2.0, step)
    w, h = 40, 32
    count = np.zeros((h, w), int)
    for tri in f:
        count += triangle_coverage_reference(v[tri, :2], (w, h))
    x1, y1 = 3.0 + 12 * step, 2.0 + 10 * step
    ys, xs = np.mgrid[0:h, 0:w]
    # top-left rule on an axis-aligned rectangle: left and top borders in, right and bottom out
    expect = (xs >= 3) & (xs < x1) & (ys >= 2) & (ys < y1)
    np.testing.assert_array_equal(count, expect.astype(int))
    np.testing.assert_array_equal(render_silhouette(v, f, (w, h)), expect.astype(np.uint8))
    # each triangle alone: kernel coverage == reference coverage
    for t in range(0, len(f), 7):
        np.testing.assert_array_equal(render_silhouette(v, f[t : t + 1], (w, h)) > 0,
                                      triangle_coverage_reference(v[f[t], :2], (w, h)))


def test_fan_around_a_pixel_centre_draws_it_once():
    n = 9
    ang = 2 * np.pi * np.arange(n) / n
    rim = np.column_stack([10 + 6 * np.cos(ang), 10 + 6 * np.sin(ang), np.ones(n)])
    v = np.vstack([[10.0, 10.0, 1.0], rim])
    f = np.array([(0, 1 + i, 1 + (i + 1) % n) for i in range(n)], np.int32)
    count = sum(triangle_coverage_reference(v[t, :2], (21, 21)).astype(int) for t in f)
    assert count.max() == 1 and count[10, 10] == 1
    assert render_silhouette(v, f, (21, 21))[10, 10] == 1


def test_nearer_triangle_wins_whatever_the_order():
    tri_far = [[2, 2, 5.0], [30, 4, 5.0], [10, 28, 5.0]]
    tri_near = [[5, 3, 2.0], [35, 20, 2.0], [4, 25, 2.0]]
    for order in ([tri_far, tri_near], [tri_near, tri_far]):
        v = np.array(order[0] + order[1], float)
        f = np.array([[0, 1, 2], [3, 4, 5]], np.int32)
        face, depth = render_visibility(v, f, SIZE)
        near_idx = 1 if order[0] is tri_far else 0
        near_cov = triangle_coverage_reference(np.array(tri_near)[:, :2], SIZE)
        assert np.all(face[near_cov] == near_idx)
        assert np.all(depth[near_cov] == np.float32(2.0))
        assert np.all(depth[face < 0] == np.inf)


def test_interpenetrating_triangles_split_by_depth():
    # two triangles crossing each other in depth: the visible one flips along x
    v = np.array([[0, 0, 1.0], [39, 0, 3.0], [0, 31, 1.0], [0, 0, 3.0], [39, 0, 1.0], [39, 31, 1.0]])
    f = np.array([[0, 1, 2], [3, 4, 5]], np.int32)
    face, depth = render_visibility(v, f, SIZE)
    ref, _ = visibility_reference(v, f, SIZE)
    np.testing.assert_array_equal(face, ref)
    assert {0, 1} <= set(np.unique(face).tolist())


def _plane_scene():
    # a tilted square in front of a pinhole camera, K = [[f, 0, cx], [0, f, cy]]
    fpx, cx, cy = 40.0, 31.5, 23.5
    p0, e1, e2 = np.array([-0.6, -0.45, 1.2]), np.array([1.25, 0.0, 1.5]), np.array([0.05, 0.9, 0.1])
    corners = np.array([p0, p0 + e1, p0 + e1 + e2, p0 + e2])  # a planar parallelogram
    uv = corners[:, :2] / corners[:, 2:]
    screen = np.column_stack([fpx * uv[:, 0] + cx, fpx * uv[:, 1] + cy, corners[:, 2]])
    faces = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
    return fpx, cx, cy, corners, screen, faces


def test_perspective_correct_depth_and_attributes():
    fpx, cx, cy, corners, screen, faces = _plane_scene()
    size = (64, 48)
    # the square is planar: n . X = d
    n = np.cross(corners[1] - corners[0], corners[3] - corners[0])
    d = n @ corners[0]
    ys, xs = np.mgrid[0:48, 0:64]
    rays = np.stack([(xs - cx) / fpx, (ys - cy) / fpx, np.ones_like(xs, float)], -1)
    hit = rays * (d / (rays @ n))[..., None]  # the world point seen at each pixel centre
    depth = render_depth(screen, faces, size)
    attr = render_colour(screen, faces, size, corners)  # camera-frame position as a 3-channel colour
    cov = np.isfinite(depth)
    assert cov.sum() > 400
    # tolerances: vertices are snapped to 1/256 pixel
    np.testing.assert_allclose(depth[cov], hit[cov][:, 2], rtol=5e-4)
    np.testing.assert_allclose(attr[cov], hit[cov], atol=2e-3)
    # affine (screen-space) interpolation, i.e. all z equal, is off by centimetres here
    flat = screen.copy()
    flat[:, 2] = 1.0
    affine = render_colour(flat, faces, size, corners)
    assert np.abs(affine[cov] - hit[cov]).max() > 0.05


def test_textured_bilinear_reproduces_a_linear_texture():
    fpx, cx, cy, corners, screen, faces = _plane_scene()
    uvs = np.array([[0.1, 0.2], [0.9, 0.15], [0.85, 0.9], [0.12, 0.8]])
    ht, wt = 16, 20
    jj, ii = np.mgrid[0:ht, 0:wt]
    u_c = (ii + 0.5) / wt
    v_c = 1 - (jj + 0.5) / ht  # texel centres, v up
    tex = np.stack([3 * u_c + 1, 5 * v_c - 2], -1)  # linear in (u, v)
    img = render_textured(screen, faces, (64, 48), uvs, tex, background=-9)
    uvimg = render_colour(screen, faces, (64, 48), uvs, background=-9)
    cov = uvimg[..., 0] != -9
    expect = np.stack([3 * uvimg[..., 0] + 1, 5 * uvimg[..., 1] - 2], -1)
    np.testing.assert_allclose(img[cov], expect[cov], atol=1e-4)
    assert np.all(img[~cov] == -9)


def test_backface_culling_keeps_the_silhouette_of_closed_meshes():
    screen, f, v = _sphere_screen(3)
    assert signed_volume(v, f) > 0  # outward, counter-clockwise winding
    a = render_silhouette(screen, f, (64, 48))
    b = render_silhouette(screen, f, (64, 48), cull_backfaces=True)
    np.testing.assert_array_equal(a, b)
    assert a.sum() > 1000
    # and the visible surface is the same: culling only removes hidden faces
    fa, da = render_visibility(screen, f, (64, 48))
    fb, db = render_visibility(screen, f, (64, 48), cull_backfaces=True)
    np.testing.assert_array_equal(fa, fb)
    np.testing.assert_array_equal(da, db)
    # reversing the winding makes culling keep the far side instead: depth grows everywhere
    _, dr = render_visibility(screen, f[:, ::-1], (64, 48), cull_backfaces=True)
    cov = np.isfinite(da)
    assert np.all(dr[cov] >= da[cov]) and np.mean(dr[cov] > da[cov] + 0.2) > 0.5


def test_silhouette_agrees_with_cv2_fillconvexpoly_up_to_the_fill_rule():
    screen, f, _ = _sphere_screen(1, (96, 72))
    ours = render_silhouette(screen, f, (96, 72))[0]
    for c in range(3):
        img = np.zeros((72, 96), np.uint8)
        pts = np.round(screen[0, c, :, :2] * 256).astype(np.int32)
        for tri in f:
            cv2.fillConvexPoly(img, pts[tri], 1, lineType=cv2.LINE_8, shift=8)
        inter = (ours[c] & img).sum()
        union = (ours[c] | img).sum()
        assert inter / union > 0.93
        # every disagreement is on the boundary (cv2 also draws the outline pixels)
        diff = ours[c] != img
        edge = cv2.dilate(ours[c], np.ones((3, 3), np.uint8)) != cv2.erode(ours[c], np.ones((3, 3), np.uint8))
        assert np.all(edge[diff])


def test_culling_near_and_non_finite_vertices():
    v = np.array([[5, 5, 2.0], [30, 5, 2.0], [5, 25, 2.0], [10, 10, -1.0], [30, 20, 2.0], [np.nan, 1, 2.0]])
    f = np.array([[0, 1, 2], [3, 1, 4], [5, 1, 4]], np.int32)
    face, _ = render_visibility(v, f, SIZE)
    assert set(np.unique(face).tolist()) == {-1, 0}
    assert render_silhouette(v, f, SIZE, near=2.5).sum() == 0


def test_labels_and_vertex_label_conversion():
    screen, f, v = _sphere_screen(1)
    vl = (v[:, 2] > 0).astype(np.int32)  # upper / lower hemisphere
    fl = face_labels_from_vertex_labels(f, vl)
    lab = render_labels(screen, f, (64, 48), fl)
    face, _ = render_visibility(screen, f, (64, 48), depth=False)
    np.testing.assert_array_equal(lab[face >= 0], fl[face[face >= 0]])
    assert np.all(lab[face < 0] == -1) and set(np.unique(lab).tolist()) == {-1, 0, 1}
    np.testing.assert_array_equal(face_labels_from_vertex_labels(np.array([[0, 1, 2], [0, 1, 1]]),
                                                                 np.array([4, 7, 9])), [4, 7])


def test_project_vertices_matches_opencv_with_distortion():
    cams = ring_cameras((64, 48))
    from dataclasses import replace

    dist = np.array([-0.2, 0.05, 0.001, -0.002, 0.01])
    cams = [replace(c, dist=dist) for c in cams]
    pts = np.random.default_rng(3).normal(0, 0.3, (2, 50, 3))
    screen = project_vertices(pts, cams)
    assert screen.shape == (2, 3, 50, 3)
    for c, cam in enumerate(cams):
        rvec, _ = cv2.Rodrigues(cam.R)
        px, _ = cv2.projectPoints(pts.reshape(-1, 3), rvec, cam.t, cam.K, dist)
        np.testing.assert_allclose(screen[:, c, :, :2].reshape(-1, 2), px.reshape(-1, 2), atol=1e-6)
        px2, z = cam.project_with_depth(pts)
        np.testing.assert_allclose(screen[:, c, :, :2], px2, atol=1e-6)
        np.testing.assert_allclose(screen[:, c, :, 2], z, atol=1e-12)
    flat, view = flatten_views(screen)
    assert flat.shape == (6, 50, 3) and view.tolist() == [0, 1, 2, 0, 1, 2]


def test_bad_input_raises_input_error_naming_the_field():
    v = np.zeros((4, 3))
    with pytest.raises(InputError, match="faces"):
        render_silhouette(v, np.array([[0, 1, 4]]), SIZE)
    with pytest.raises(InputError, match="faces"):
        render_silhouette(v, np.array([[0.0, 1, 2]]), SIZE)
    with pytest.raises(InputError, match="screen"):
        render_silhouette(np.zeros((4, 2)), np.array([[0, 1, 2]]), SIZE)
    with pytest.raises(InputError, match="size"):
        render_silhouette(v, np.array([[0, 1, 2]]), (0, 10))
    with pytest.raises(InputError, match="colours"):
        render_colour(v, np.array([[0, 1, 2]]), SIZE, np.zeros((3, 3)))
    with pytest.raises(InputError, match="mode"):
        render(v, np.array([[0, 1, 2]]), SIZE, "wireframe")


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 48), st.integers(0, 40)), min_size=4, max_size=4, unique=True),
       st.sampled_from([1.0, 0.5, 0.25]))
def test_both_diagonals_of_a_convex_quad_cover_the_same_pixels_once(pts, scale):
    # half- and quarter-pixel vertex grids put many pixel centres exactly on the edges
    p = np.array(pts, float) * scale
    hull = cv2.convexHull(p.astype(np.float32)).reshape(-1, 2).astype(np.float64)
    if len(hull) < 4:
        return
    size = (26, 22)
    q = [hull[i] for i in range(4)]
    split_a = [(q[0], q[1], q[2]), (q[0], q[2], q[3])]
    split_b = [(q[1], q[2], q[3]), (q[1], q[3], q[0])]
    cover = []
    for split in (split_a, split_b):
        count = sum(triangle_coverage_reference(np.array(t), size).astype(int) for t in split)
        assert count.max() <= 1  # the shared diagonal is drawn once
        cover.append(count)
        v = np.column_stack([np.array(split).reshape(-1, 2), np.full(6, 2.0)])
        kern = render_silhouette(v, np.arange(6, dtype=np.int32).reshape(2, 3), size)
        np.testing.assert_array_equal(kern, count.astype(np.uint8))
    np.testing.assert_array_equal(cover[0], cover[1])


def test_capsule_body_renders_match_the_reference():
    from pipeline.body.primitives import capsule_body
    from pipeline.body.skeleton import load_skeleton

    mesh = capsule_body(load_skeleton())
    cam = ring_cameras((80, 60), n=1, distance=3.5, height=1.0, fov=45.0)[0]
    from dataclasses import replace

    cam = replace(cam, t=cam.t + cam.R @ np.array([0.0, 0.0, -0.9]))  # look at the chest
    screen = project_vertices(mesh.vertices, [cam])[0]
    labels = mesh.face_parts.astype(np.int32)
    got = render_labels(screen, mesh.faces, (80, 60), labels, cull_backfaces=True)
    ref = render_reference(screen, mesh.faces, (80, 60), "label", face_labels=labels, cull_backfaces=True)
    np.testing.assert_array_equal(got, ref)
    assert len(np.unique(got)) > 10  # most of the 19 parts are visible
    sil = render_silhouette(screen, mesh.faces, (80, 60))
    np.testing.assert_array_equal(sil, (got >= 0).astype(np.uint8))


@pytest.mark.parametrize("cull", [False, True])
def test_visible_faces_at_sample_pixels_match_the_whole_z_buffer(cull):
    """The sparse z-buffer gives the full render's visible face at every sampled pixel, for random
    overlapping triangles (depth ties and all) and for shuffled, uneven per-view sample sets."""
    from pipeline.render.raster import visible_faces_at

    rng = np.random.default_rng(4)
    screens, faces = [], None
    for _ in range(2 * 3):
        s, faces = random_triangles(rng, 30, SIZE)
        screens.append(s)
    screen = np.stack(screens).reshape(2, 3, -1, 3)  # 2 poses x 3 views
    full, _ = render_visibility(screen, faces, SIZE, cull_backfaces=cull)
    n_pix = SIZE[0] * SIZE[1]
    pixels = [rng.permutation(n_pix)[:k] for k in (n_pix, 97, 1)]
    got = visible_faces_at(screen, faces, SIZE, pixels, cull_backfaces=cull)
    for v, idx in enumerate(pixels):
        assert got[v].shape == (2, len(idx))
        np.testing.assert_array_equal(got[v], full[:, v].reshape(2, -1)[:, idx], err_msg=f"view {v}")
    assert (got[0] >= 0).sum() > 300
    with pytest.raises(InputError, match="pixels"):
        visible_faces_at(screen, faces, SIZE, [np.array([n_pix])] * 3)
    with pytest.raises(InputError, match="pixels"):
        visible_faces_at(screen, faces, SIZE, pixels[:2])
