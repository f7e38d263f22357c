"""The needle body (thesis 4.3.1): mesh, disk contour generator (4.3.1.1), correspondences, fits."""

from __future__ import annotations

import json

import numpy as np
import pytest
from skimage.draw import line as skimage_line

from pipeline.body.loader import load_body
from pipeline.body.needle import (
    DEFAULT_SEGMENTS,
    NeedleSegment,
    bresenham_line,
    contour_correspondence,
    contour_generator_energy,
    disk_contour_points,
    disk_contour_points_numeric,
    needle_layout,
    save_needle_subject,
)
from pipeline.body.needle_fit import (
    NeedleFitConfig,
    PosedNeedles,
    _DiskContours,
    discrete_energy_reference,
    discrete_energy_terms,
    fit_needles,
    huber,
    segment_energy,
    xor_per_view,
)
from pipeline.body.primitives import capsule_body
from pipeline.body.skeleton import load_skeleton
from pipeline.body.skinning import skin_mesh
from pipeline.core.errors import InputError
from pipeline.render.raster import render_silhouette
from pipeline.render.scene import project_vertices
from pipeline.synth.cameras import RingRig


@pytest.fixture(scope="module")
def skeleton():
    return load_skeleton()


@pytest.fixture(scope="module")
def layout(skeleton):
    return needle_layout(skeleton)


# ---- mesh -----------------------------------------------------------------------------------------


def test_every_segment_is_a_closed_outward_surface(layout):
    mesh = layout.mesh(layout.initial_lengths())
    assert mesh.part_names == tuple(s.name for s in DEFAULT_SEGMENTS)
    assert mesh.n_vertices == layout.n_needles + 2 * len(DEFAULT_SEGMENTS)
    for k, seg in enumerate(layout.segments):
        faces = mesh.faces[mesh.face_parts == k]
        edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
        _, counts = np.unique(edges, axis=0, return_counts=True)
        assert np.all(counts == 2), f"{seg.name}: not a closed manifold"
        # directed edges appear once each way: consistent orientation
        directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
        assert len(np.unique(directed, axis=0)) == len(directed), seg.name
        a, b, c = (mesh.vertices[faces[:, i]] for i in range(3))
        assert np.sum(np.einsum("ij,ij->i", a, np.cross(b, c))) / 6 > 0, f"{seg.name}: inward faces"


def test_uniform_needles_give_a_prism_of_known_volume(skeleton):
    seg = NeedleSegment("f", ("LeftForeArm", "LeftHand"), n_disks=5, n_slices=16, cap=0.0)
    lay = needle_layout(skeleton, [seg])
    r = 0.04
    mesh = lay.mesh(np.full(lay.n_needles, r))
    length = np.linalg.norm(skeleton.rest_positions[skeleton.index("LeftHand")]
                            - skeleton.rest_positions[skeleton.index("LeftForeArm")])  # fmt: skip
    polygon_area = 0.5 * 16 * r * r * np.sin(2 * np.pi / 16)
    assert mesh.volume() == pytest.approx(polygon_area * length, rel=1e-9)
    # needle endpoints lie at distance r from the axis, on planes perpendicular to it
    axis = lay.disk_axes[0][0]
    off = mesh.vertices[:-2] - np.repeat(lay.disk_centres[0], 16, axis=0)
    assert np.allclose(np.linalg.norm(off, axis=1), r)
    assert np.allclose(off @ axis, 0.0, atol=1e-12)


def test_initial_lengths_follow_the_elliptic_profile(skeleton):
    seg = NeedleSegment("e", ("LeftUpLeg", "LeftLeg"), 3, 4, profile=((0.0, 0.08, 0.05), (1.0, 0.08, 0.05)))
    L = needle_layout(skeleton, [seg]).initial_lengths().reshape(3, 4)
    scale = skeleton.rest_positions[:, 2].max() / 1.75
    assert np.allclose(L / scale, [[0.08, 0.05, 0.08, 0.05]] * 3)


def test_smooth_weights_blend_across_joints(layout):
    mesh = layout.mesh(layout.initial_lengths(), weights="smooth")
    assert np.allclose(mesh.skin_weights.sum(axis=1), 1.0)
    assert 0 < np.mean(mesh.skin_weights[:, 0] < 1) < 0.6  # some vertices blended, most rigid
    with pytest.raises(InputError) as err:
        layout.mesh(layout.initial_lengths(), weights="soft")
    assert err.value.field == "weights"


def test_posed_vertices_are_affine_in_the_lengths(layout, skeleton):
    pose = skeleton.zero_pose()
    pose[skeleton.dof_index("l_elbow_flexion")] = 1.0
    pose[3:6] = [0.3, -0.2, 0.1]
    cams = RingRig(size=(64, 48)).cameras()
    posed = PosedNeedles(layout, pose, cams)
    L = layout.initial_lengths() * np.random.default_rng(0).uniform(0.8, 1.2, layout.n_needles)
    ref = skin_mesh(layout.mesh(L), pose[None], skeleton)[0]
    assert np.allclose(posed.vertices(L), ref, atol=1e-12)


# ---- contour generator (4.3.1.1) ------------------------------------------------------------------


def test_numeric_contour_generator_agrees_with_closed_form():
    rng = np.random.default_rng(1)
    n_two = 0
    for _ in range(24):
        c = rng.normal(size=3)
        n = rng.normal(size=3)
        r = rng.uniform(0.05, 0.5)
        o = c + rng.normal(size=3) * rng.choice([0.2, 3.0])
        closed, count = disk_contour_points(c, n, r, o)
        numeric = disk_contour_points_numeric(c, n, r, o)
        assert len(numeric) == count
        if count == 2:
            n_two += 1
            # same pair of points (order may differ)
            d = np.linalg.norm(closed[:, None] - numeric[None], axis=-1)
            assert d.min(axis=1).max() < 1e-6
            for p in closed:
                assert np.linalg.norm(p - c) == pytest.approx(r)  # on the circle
                assert abs(np.dot(p - c, n)) < 1e-9  # in the disk plane
                assert abs(np.dot(p - o, p - c)) < 1e-9  # eq. 4.3.6: the viewing ray is tangent
    assert n_two >= 10


def test_contour_generator_cases_and_derivative():
    c, n, r = np.zeros(3), np.array([0.0, 0.0, 1.0]), 1.0
    # optical centre above the disk's interior: no contour point
    pts, count = disk_contour_points(c, n, r, np.array([0.3, 0.2, 5.0]))
    assert count == 0 and np.all(np.isnan(pts))
    assert len(disk_contour_points_numeric(c, n, r, np.array([0.3, 0.2, 5.0]))) == 0
    # on the rim's cylinder: one point (where the projected centre touches the circle)
    pts, count = disk_contour_points(c, n, r, np.array([1.0, 0.0, 2.0]))
    assert count == 1 and np.allclose(pts[0], [1.0, 0.0, 0.0])
    # outside: the two tangent points from (2, 0): theta = +-60 degrees
    pts, count = disk_contour_points(c, n, r, np.array([2.0, 0.0, -3.0]))
    assert count == 2
    assert np.allclose(sorted(pts[:, 1]), [-np.sqrt(3) / 2, np.sqrt(3) / 2]) and np.allclose(pts[:, 0], 0.5)
    # eq. 4.3.8 is the derivative of eq. 4.3.7
    o = np.array([2.0, 0.7, 1.0])
    for t in np.linspace(0, 2 * np.pi, 7):
        e1, g = contour_generator_energy(t, c, n, r, o)
        h = 1e-6
        e_plus = contour_generator_energy(t + h, c, n, r, o)[0]
        num = e_plus - contour_generator_energy(t - h, c, n, r, o)[0]
        assert g == pytest.approx(num / (2 * h), rel=1e-5, abs=1e-8)


def test_cached_disk_contours_match_the_closed_form(layout, skeleton):
    cams = RingRig(size=(160, 120)).cameras()
    posed = PosedNeedles(layout, skeleton.zero_pose(), cams)
    disks = np.arange(len(posed.disk_centres))
    r = layout.disk_radii(layout.initial_lengths())
    px, _, count = _DiskContours(posed, disks)(r)
    for v, cam in enumerate(cams):
        pts, cnt = disk_contour_points(posed.disk_centres, posed.disk_normals, r, cam.center)
        assert np.array_equal(cnt, count[v])
        ok = cnt == 2
        assert np.allclose(px[v][ok], cam.project(pts[ok]), atol=1e-9)


# ---- correspondences (4.3.1) ----------------------------------------------------------------------


def test_bresenham_matches_scikit_image():
    rng = np.random.default_rng(2)
    for _ in range(50):
        x0, y0, x1, y1 = rng.integers(-20, 60, size=4)
        ours = bresenham_line(x0, y0, x1, y1)
        rr, cc = skimage_line(int(y0), int(x0), int(y1), int(x1))
        assert ours.shape[0] == max(abs(x1 - x0), abs(y1 - y0)) + 1
        assert set(map(tuple, ours)) == set(zip(cc.tolist(), rr.tolist(), strict=True))
        assert tuple(ours[0]) == (x0, y0) and tuple(ours[-1]) == (x1, y1)


def test_correspondence_on_a_disk_is_its_contour():
    yy, xx = np.mgrid[:120, :160]
    mask = ((xx - 80) ** 2 + (yy - 60) ** 2 <= 30**2).astype(np.uint8)  # pixel centres within 30 px
    centre = np.array([80.0, 60.0])
    for a in np.linspace(0, 2 * np.pi, 13)[:-1]:
        through = centre + 10 * np.array([np.cos(a), np.sin(a)])  # a short needle inside
        c = contour_correspondence(mask, centre, through, 60)
        assert c is not None and abs(np.linalg.norm(c - centre) - 30.0) < 1.0
        c2 = contour_correspondence(mask, centre, centre + 50 * np.array([np.cos(a), np.sin(a)]), 60)
        assert np.allclose(c, c2)  # a needle already outside finds the same contour point
    assert contour_correspondence(mask, np.array([5.0, 5.0]), np.array([9.0, 9.0]), 50) is None
    assert contour_correspondence(mask, centre, centre + [1.0, 0.0], 10) is None  # out of reach


def test_huber():
    e = np.array([-3.0, -1.0, 0.0, 0.5, 2.0])
    assert np.allclose(huber(e, 1.0), [2.5, 0.5, 0.0, 0.125, 1.5])


# ---- fits -----------------------------------------------------------------------------------------

TRUE_RADIUS = 0.045


@pytest.fixture(scope="module")
def forearm_scene(skeleton):
    """Silhouettes of a capsule body whose left forearm is a cylinder of radius TRUE_RADIUS."""
    body = capsule_body(skeleton, radii={"l_forearm": (TRUE_RADIUS, TRUE_RADIUS)}, segments=24)
    cams = RingRig(size=(160, 120), radius=2.5).cameras()
    pose = skeleton.zero_pose()
    verts = skin_mesh(body, pose[None], skeleton)
    masks = render_silhouette(project_vertices(verts, cams), body.faces, (160, 120))[0]
    arm = [s for s in DEFAULT_SEGMENTS if s.name in ("l_upper_arm", "l_forearm", "l_hand")]
    return needle_layout(skeleton, arm), pose, cams, masks


@pytest.mark.parametrize("with_prior", [False, True])
def test_roi_energy_matches_the_full_image_reference(forearm_scene, with_prior):
    lay, pose, cams, masks = forearm_scene
    posed = PosedNeedles(lay, pose, cams)
    L = lay.initial_lengths()
    k = lay.segment_index("l_forearm")
    sl = lay.segment_slices[k]
    cfg = NeedleFitConfig()
    rng = np.random.default_rng(4)
    prior = L * rng.uniform(0.6, 1.5, L.size) if with_prior else None
    energy, count = segment_energy(posed, L, k, masks.astype(np.float64), cfg, prior=prior)
    xs = [L[sl] * rng.uniform(0.7, 1.4, sl.stop - sl.start) for _ in range(4)]
    fast = np.array([energy(x) for x in xs])
    ref = []
    for x in xs:
        full = L.copy()
        full[sl] = x
        ref.append(discrete_energy_reference(posed, full, k, masks.astype(np.float64), cfg, prior))
    assert count[0] == 4
    np.testing.assert_allclose(fast - fast[0], np.array(ref) - ref[0], atol=1e-9)
    assert len(set(np.round(fast, 6))) > 1  # the energies do differ


def test_prior_terms_hold_the_departure_from_the_prior_shape(layout):
    cfg = NeedleFitConfig()
    k = layout.segment_index("torso")
    sl = layout.segment_slices[k]
    pairs = layout.disk_neighbours()
    pairs = pairs[(pairs[:, 0] >= sl.start) & (pairs[:, 0] < sl.stop)] - sl.start
    rng = np.random.default_rng(7)
    shape = layout.initial_lengths()[sl] * rng.uniform(0.4, 1.9, sl.stop - sl.start)  # far from round
    smooth, order = discrete_energy_terms(shape, pairs, cfg)
    assert smooth > 0 and order > 0  # eq. 4.3.1's own terms charge an irregular shape
    assert discrete_energy_terms(shape, pairs, cfg, prior=shape) == (0.0, 0.0)  # nothing, as the prior
    # the same departure costs the same from any prior; a constant prior is eq. 4.3.1's terms
    step = 0.01 * rng.standard_normal(shape.size)
    s1, _ = discrete_energy_terms(shape + step, pairs, cfg, prior=shape)
    s2, _ = discrete_energy_terms(np.full(shape.size, 0.1) + step, pairs, cfg)
    assert s1 == pytest.approx(s2)
    flat = np.full(shape.size, 0.1)
    assert discrete_energy_terms(shape, pairs, cfg, prior=flat) == pytest.approx(
        discrete_energy_terms(shape, pairs, cfg)
    )


def _sphere(centre: np.ndarray, radius: float, n_lat: int = 64, n_lon: int = 128):
    """A closed UV sphere: (V, 3) vertices and (F, 3) triangles."""
    th = np.linspace(0.0, np.pi, n_lat + 1)[1:-1]
    ph = 2 * np.pi * np.arange(n_lon) / n_lon
    ring = np.stack([np.sin(th)[:, None] * np.cos(ph), np.sin(th)[:, None] * np.sin(ph),
                     np.cos(th)[:, None] * np.ones_like(ph)], axis=-1).reshape(-1, 3)  # fmt: skip
    verts = centre + radius * np.concatenate([[[0, 0, 1.0]], ring, [[0, 0, -1.0]]])
    idx = 1 + np.arange((n_lat - 1) * n_lon).reshape(n_lat - 1, n_lon)
    nxt = np.roll(idx, -1, axis=1)
    tris = [np.stack([np.zeros(n_lon, int), idx[0], nxt[0]], 1)]
    for r in range(n_lat - 2):
        tris += [np.stack([idx[r], idx[r + 1], nxt[r + 1]], 1), np.stack([idx[r], nxt[r + 1], nxt[r]], 1)]
    tris.append(np.stack([np.full(n_lon, len(verts) - 1), nxt[-1], idx[-1]], 1))
    return verts, np.concatenate(tris)


def test_surface_lengths_are_where_the_needles_leave_a_sphere(layout, skeleton):
    centre = skeleton.rest_positions[skeleton.index("Spine1")]
    radius = 0.45
    verts, tris = _sphere(centre, radius)
    got = layout.surface_lengths(verts, tris)
    # analytic: |o + t d - c| = R along each needle's ray
    rows = np.flatnonzero(layout.gather.max(axis=1) == 1.0)
    needle = np.argmax(layout.gather[rows], axis=1)
    o, d = layout.vertex_origin[rows] - centre, layout.vertex_direction[rows]
    b = np.sum(o * d, axis=1)
    want = np.full(layout.n_needles, np.nan)
    inside = np.sum(o * o, axis=1) < radius**2
    want[needle[inside]] = (-b + np.sqrt(np.maximum(b**2 - np.sum(o * o, axis=1) + radius**2, 0)))[inside]
    assert 0 < inside.sum() < layout.n_needles  # the torso inside, the feet outside
    assert np.array_equal(np.isnan(got), np.isnan(want))  # outside the surface: NaN
    seen = ~np.isnan(want)
    # the triangulated sphere lies within 0.6 mm inside the true one; rays at a slant see more
    np.testing.assert_allclose(got[seen], want[seen], atol=2e-3)
    # prior lengths: the template's where unreadable, and held within the factor of it
    prior = layout.prior_lengths(verts, tris, max_factor=1.5)
    base = layout.initial_lengths()
    out = np.isnan(want)
    np.testing.assert_allclose(prior[out], base[out])
    assert np.all(prior <= 1.5 * base + 1e-12) and np.all(prior >= base / 1.5 - 1e-12)
    with pytest.raises(InputError):
        layout.surface_lengths(verts, tris[:, :2])


@pytest.mark.parametrize("method", ["powell", "lm"])
def test_fits_recover_a_cylinder_radius(forearm_scene, method):
    lay, pose, cams, masks = forearm_scene
    start = np.full(lay.n_needles, 0.03)
    L, infos = fit_needles(lay, pose, cams, masks, method=method, lengths=start, segments=["l_forearm"])
    sl = lay.segment_slices[lay.segment_index("l_forearm")]
    mid = L[sl].reshape(6, 8)[1:-1]  # disks away from the elbow and wrist
    assert abs(mid.mean() - TRUE_RADIUS) < 0.003, f"{method}: mean needle {mid.mean():.4f} m"
    info = infos[-1]
    assert len(info.xor_after) == len(cams)
    assert sum(info.xor_after) < sum(info.xor_before)
    assert info.evaluations > 0 and info.cpu_seconds > 0


def test_lm_variant_and_bad_settings(forearm_scene):
    lay, pose, cams, masks = forearm_scene
    cfg = NeedleFitConfig(lsq_method="lm")
    L, infos = fit_needles(lay, pose, cams, masks, method="lm", lengths=np.full(lay.n_needles, 0.03),
                           segments=["l_forearm"], config=cfg)  # fmt: skip
    sl = lay.segment_slices[lay.segment_index("l_forearm")]
    assert abs(L[sl].reshape(6, 8)[1:-1].mean() - TRUE_RADIUS) < 0.003
    assert infos[0].method == "continuous-lm"
    with pytest.raises(InputError) as err:
        NeedleFitConfig(c_min=0.1, c_max=0.05)
    assert err.value.field == "c_min"
    with pytest.raises(InputError):
        fit_needles(lay, pose, cams, masks[:2])
    with pytest.raises(InputError):
        fit_needles(lay, pose, cams, masks, method="newton")


def test_xor_per_view():
    a = np.zeros((2, 4, 4), np.uint8)
    b = a.copy()
    a[0, :2] = 1
    b[1, 0, 0] = 1
    assert xor_per_view(a, b) == [8, 1]


# ---- subject folders ------------------------------------------------------------------------------


def test_needle_subject_round_trip(tmp_path, layout, skeleton):
    L = layout.initial_lengths() * 1.1
    pose = skeleton.zero_pose()
    pose[0] = 0.25
    save_needle_subject(layout, L, tmp_path / "needle", pose, weights="smooth")
    body = load_body(tmp_path / "needle")
    assert body.kind == "needle"
    assert np.allclose(body.initial_pose, pose)
    ref = layout.mesh(L, weights="smooth")
    assert np.allclose(body.mesh.vertices, ref.vertices, atol=1e-6)
    assert np.array_equal(body.mesh.faces, ref.faces)
    assert np.allclose(body.mesh.skin_weights, ref.skin_weights)
    assert (tmp_path / "needle" / "mesh.obj").is_file()
    posed = body.pose_vertices(pose[None])
    assert posed.shape == (1, ref.n_vertices, 3)


def test_malformed_needle_subject_names_the_field(tmp_path, layout):
    folder = save_needle_subject(layout, layout.initial_lengths(), tmp_path / "n")
    doc = json.loads((folder / "subject.json").read_text())
    doc["needles"]["segments"][2]["lengths_m"][0][0] = -1.0
    (folder / "subject.json").write_text(json.dumps(doc))
    with pytest.raises(InputError) as err:
        load_body(folder)
    assert err.value.field == "needles.segments[2].lengths_m"
    del doc["needles"]
    (folder / "subject.json").write_text(json.dumps(doc))
    with pytest.raises(InputError) as err:
        load_body(folder)
    assert err.value.field == "needles"
