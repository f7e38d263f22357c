"""Texture blending (issue #8, thesis 6.2) on a small case with an analytic answer: a textured sphere.

The sphere's UVs are longitude / latitude over the whole atlas; it is rendered with a known texture
by the project's rasteriser (``render_textured``, flat: no shading) from four cameras over a plain
background, then blended back. Texels some camera saw must match the known texture.
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.camera.model import Camera
from pipeline.core.errors import InputError
from pipeline.observe.colour import delta_e_ciede2000, rgb_to_lab
from pipeline.render.raster import render_textured
from pipeline.render.scene import project_vertices
from pipeline.texture.binding import BindingConfig, bind_vertices, weld_vertices
from pipeline.texture.blend import CASE_COMMON, CASE_NONE, blend_texture, rasterise_atlas, uv_to_screen
from pipeline.texture.fill import fill_gutter, inpaint_texels, one_ring_fill, one_ring_fill_reference
from pipeline.texture.model_colours import texture_vertex_colours

CENTRE = np.array([0.0, 0.0, 1.0])
RADIUS = 0.5
SIZE = (240, 180)
ATLAS = (128, 64)


def uv_sphere(n_lon: int = 48, n_lat: int = 24, radius: float = RADIUS, centre=CENTRE):
    """Vertices (V, 3), faces (F, 3) counter-clockwise from outside, uvs (V, 2); seam and poles duplicated."""
    u, v = np.meshgrid(np.arange(n_lon + 1) / n_lon, np.arange(n_lat + 1) / n_lat, indexing="ij")
    lon, lat = 2 * np.pi * u, np.pi * (v - 0.5)
    pts = np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], -1) * radius + centre
    idx = np.arange((n_lon + 1) * (n_lat + 1)).reshape(n_lon + 1, n_lat + 1)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    verts = pts.reshape(-1, 3)
    tri = verts[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    keep = np.linalg.norm(n, axis=1) > 1e-12  # drop the degenerate triangles at the poles
    faces, n, tri = faces[keep], n[keep], tri[keep]
    out = np.einsum("ij,ij->i", n, tri.mean(axis=1) - centre) < 0
    faces[out] = faces[out][:, ::-1]
    return verts, faces, np.stack([u.ravel(), v.ravel()], axis=1)


def known_texture(size=ATLAS) -> np.ndarray:
    """Eight hue bands along u, lighter stripes along v: (H, W, 3) float sRGB."""
    w, h = size
    hues = np.array([[0.8, 0.2, 0.2], [0.2, 0.7, 0.2], [0.2, 0.3, 0.8], [0.8, 0.7, 0.1],
                     [0.6, 0.2, 0.7], [0.1, 0.7, 0.7], [0.9, 0.5, 0.2], [0.4, 0.4, 0.4]])  # fmt: skip
    cols = hues[(np.arange(w) * 8) // w]
    tex = np.repeat(cols[None], h, axis=0)
    stripe = ((np.arange(h) * 6) // h) % 2 == 0
    tex[stripe] = 0.6 * tex[stripe] + 0.4
    return tex


def ring_cameras(n: int = 4, size=SIZE) -> list[Camera]:
    cams = []
    for i in range(n):
        a = 2 * np.pi * i / n + 0.3
        eye = CENTRE + np.array([3.0 * np.cos(a), 3.0 * np.sin(a), 0.6 + 0.3 * (i % 2)])
        cams.append(Camera.look_at(eye, CENTRE, fov=35.0, size=size, name=f"cam_{i}"))
    return cams


@pytest.fixture(scope="module")
def scene():
    verts, faces, uvs = uv_sphere()
    cams = ring_cameras()
    tex = known_texture()
    backdrop = np.array([0.55, 0.5, 0.45])
    images, plates = [], []
    for cam in cams:
        sv = project_vertices(verts, [cam])[0]
        img = render_textured(sv, faces, cam.size, uvs, tex, background=backdrop)
        images.append(np.clip(np.rint(img * 255), 0, 255).astype(np.uint8))
        plates.append(np.broadcast_to((backdrop * 255).round().astype(np.uint8), img.shape).copy())
    return verts, faces, uvs, cams, tex, images, plates


def test_atlas_raster_gives_texel_centres(scene):
    verts, faces, uvs, *_ = scene
    atlas = rasterise_atlas(uvs, faces, ATLAS)
    w, h = ATLAS
    assert atlas.covered.mean() > 0.95  # the lat-long atlas fills the square bar the pole rows
    ty, tx = np.nonzero(atlas.covered)
    uv = np.einsum("kj,kjc->kc", atlas.bary[ty, tx], uvs[faces[atlas.face[ty, tx]]])
    # the rasteriser snaps vertices to 1/256 pixel
    np.testing.assert_allclose(uv[:, 0], (tx + 0.5) / w, atol=1 / 256 / w)
    np.testing.assert_allclose(uv[:, 1], 1 - (ty + 0.5) / h, atol=1 / 256 / h)
    np.testing.assert_allclose(uv_to_screen(np.array([[0.5 / w, 1 - 0.5 / h]]), ATLAS)[0], [0, 0, 1])


def test_weld_merges_seam_and_pole_copies(scene):
    verts, faces, *_ = scene
    weld = weld_vertices(verts, faces)
    assert weld.n_groups == 48 * 23 + 2
    i = np.arange(weld.n_groups)
    src = np.repeat(i, np.diff(weld.indptr))
    pairs = set(zip(src.tolist(), weld.indices.tolist(), strict=True))
    assert all((b, a) in pairs for a, b in pairs)  # symmetric one-rings
    assert np.diff(weld.indptr).min() >= 3


def test_binding_conditions(scene):
    verts, faces, uvs, cams, tex, images, plates = scene
    b = bind_vertices(verts, faces, cams[:1], images=images[:1], backgrounds=plates[:1])
    cam = cams[0]
    normal = (verts - CENTRE) / RADIUS
    to_cam = cam.center - verts
    cos = np.einsum("ij,ij->i", normal, to_cam / np.linalg.norm(to_cam, axis=1, keepdims=True))
    assert not b.valid[0][cos < 0.1].any()  # back-facing and grazing vertices are never bound
    assert b.valid[0][cos > 0.4].all()  # the front is
    # weights are <N, V> with the mesh's (area-weighted) vertex normals, close to the sphere's
    np.testing.assert_allclose(b.weight[0][b.valid[0]], cos[b.valid[0]], atol=0.03)
    # silhouette vertices: switching the test off binds strictly more
    loose = bind_vertices(verts, faces, cams[:1], config=BindingConfig(silhouette_vertices=False))
    assert loose.valid.sum() > b.valid.sum() and not (b.valid & ~loose.valid).any()
    # occlusion: a second sphere in front hides the first's centre
    front = verts + 0.9 * (cam.center - CENTRE) / np.linalg.norm(cam.center - CENTRE)
    both = np.concatenate([verts, 0.4 * (front - front.mean(0)) + front.mean(0)])
    ff = np.concatenate([faces, faces + len(verts)])
    occ = bind_vertices(both, ff, cams[:1])
    near_axis = (cos > 0.95)
    assert not occ.valid[0, : len(verts)][near_axis].any()
    # registration check: an image that is all background unbinds everything
    blank = bind_vertices(verts, faces, cams[:1], images=plates[:1], backgrounds=plates[:1])
    assert not blank.valid.any()


def test_blend_matches_the_known_texture(scene):
    verts, faces, uvs, cams, tex, images, plates = scene
    weld = weld_vertices(verts, faces)
    posed = np.broadcast_to(verts, (len(cams),) + verts.shape)
    b = bind_vertices(posed, faces, cams, images=images, backgrounds=plates, weld=weld)
    atlas = rasterise_atlas(uvs, faces, ATLAS)
    res = blend_texture(posed, faces, uvs, cams, images, b, atlas, weld=weld)
    seen = res.case == CASE_COMMON
    assert 0.5 < seen.sum() / atlas.covered.sum() < 0.98
    de = delta_e_ciede2000(rgb_to_lab(res.texture, np.float64), rgb_to_lab(tex, np.float64))
    share = seen.sum() / atlas.covered.sum()
    print(f"sphere: {100 * share:.1f} % seen, median CIEDE2000 {np.median(de[seen]):.2f}")
    assert np.median(de[seen]) < 3.0, np.median(de[seen])
    assert np.percentile(de[seen], 75) < 6.0
    # every chart texel is coloured (unseen ones filled), the poles' slivers by the gutter fill
    assert (res.case[atlas.covered] != CASE_NONE).all()
    assert np.isfinite(res.texture).all() and res.texture.min() >= 0 and res.texture.max() <= 1
    assert res.stats["texels_common_image"] == pytest.approx(seen.sum() / atlas.covered.sum())


def test_one_camera_leaves_the_back_to_the_filling(scene):
    verts, faces, uvs, cams, tex, images, plates = scene
    weld = weld_vertices(verts, faces)
    b = bind_vertices(verts[None], faces, cams[:1], images=images[:1], weld=weld)
    atlas = rasterise_atlas(uvs, faces, ATLAS)
    res = blend_texture(verts[None], faces, uvs, cams[:1], images[:1], b, atlas, weld=weld)
    assert res.stats["texels_filled"] > 0.4
    assert (res.fill_stage >= 0).any() and (res.fill_stage == -1).any()
    inp = blend_texture(verts[None], faces, uvs, cams[:1], images[:1], b, atlas, weld=weld, inpaint=True)
    assert np.isfinite(inp.texture).all()
    assert not np.allclose(inp.texture, res.texture)


def _random_mesh_graph(rng):
    verts, faces, _ = uv_sphere(16, 8)
    weld = weld_vertices(verts, faces)
    known = rng.random(weld.n_groups) < 0.3
    colours = rng.random((weld.n_groups, 3))
    return weld, known, colours


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_one_ring_fill_matches_reference(seed):
    rng = np.random.default_rng(seed)
    weld, known, colours = _random_mesh_graph(rng)
    pos = rng.random((weld.n_groups, 3))
    fast, st = one_ring_fill(colours, known, weld.indptr, weld.indices, positions=pos)
    ref, st_ref = one_ring_fill_reference(colours, known, weld.indptr, weld.indices, positions=pos)
    np.testing.assert_allclose(fast, ref, atol=1e-12)
    np.testing.assert_array_equal(st, st_ref)
    np.testing.assert_allclose(fast[known], colours[known])
    assert (st[~known] >= 0).all()


def test_one_ring_fill_thresholds_and_last_resort():
    # a path 0-1-2 and a star: centre 3 with leaves 4..8, plus an isolated vertex 9
    edges = [(0, 1), (1, 2), (3, 4), (3, 5), (3, 6), (3, 7), (3, 8)]
    n = 10
    nb = [[] for _ in range(n)]
    for a, b in edges:
        nb[a].append(b)
        nb[b].append(a)
    indptr = np.cumsum([0] + [len(x) for x in nb])
    indices = np.array([j for x in nb for j in sorted(x)])
    colours = np.zeros((n, 1))
    colours[[0, 2, 4, 5, 6, 7]] = [[1.0], [3.0], [2.0], [2.0], [2.0], [6.0]]
    known = np.zeros(n, bool)
    known[[0, 2, 4, 5, 6, 7]] = True
    out, stage = one_ring_fill(colours, known, indptr, indices)
    assert stage[1] == 0 and out[1, 0] == pytest.approx(2.0)  # 2 of 2 neighbours: the 80 % pass
    assert stage[3] == 0 and out[3, 0] == pytest.approx(3.0)  # 4 of 5 = 80 %
    assert stage[8] == 0 and out[8, 0] == pytest.approx(3.0)  # then its only neighbour, same pass
    assert stage[9] == 5 and out[9, 0] == pytest.approx(colours[known, 0].mean())  # the rest
    known2 = np.zeros(n, bool)
    known2[4] = True
    _, stage2 = one_ring_fill(colours, known2, indptr, indices)
    assert stage2[3] == 3  # 1 of 5 neighbours = 20 %: the fourth pass


def test_gutter_and_inpaint():
    tex = np.zeros((8, 8, 3))
    cov = np.zeros((8, 8), bool)
    cov[2:5, 2:5] = True
    tex[cov] = [0.2, 0.4, 0.6]
    out = fill_gutter(tex, cov)
    np.testing.assert_allclose(out.reshape(-1, 3), np.tile([0.2, 0.4, 0.6], (64, 1)))
    holes = np.zeros((8, 8), bool)
    holes[3, 3] = True
    tex2 = np.full((8, 8, 3), 0.5)
    tex2[3, 3] = 0.0
    np.testing.assert_allclose(inpaint_texels(tex2, holes)[3, 3], 0.5, atol=2 / 255)
    with pytest.raises(InputError):
        fill_gutter(tex, cov[:4])


def test_vertex_colours_from_texture(scene):
    verts, faces, uvs, cams, tex, images, plates = scene
    smooth = np.dstack([np.tile(np.linspace(0, 1, ATLAS[0]), (ATLAS[1], 1))] * 2
                       + [np.tile(np.linspace(0, 1, ATLAS[1])[:, None], (1, ATLAS[0]))])
    fit = texture_vertex_colours(smooth, uvs, faces)
    sample = texture_vertex_colours(smooth, uvs, faces, method="sample")
    # a texture linear in u and v is reproduced exactly by per-vertex values: both agree with the UVs
    np.testing.assert_allclose(sample[:, 0], np.clip((uvs[:, 0] * ATLAS[0] - 0.5) / (ATLAS[0] - 1), 0, 1),
                               atol=2e-3)  # cv2.remap: weights in 1/32 pixel steps
    inner = (uvs[:, 0] > 0.05) & (uvs[:, 0] < 0.95) & (uvs[:, 1] > 0.1) & (uvs[:, 1] < 0.9)
    np.testing.assert_allclose(fit[inner], sample[inner], atol=0.01)
    const = texture_vertex_colours(np.full((ATLAS[1], ATLAS[0], 3), 0.3), uvs, faces)
    np.testing.assert_allclose(const, 0.3, atol=1e-4)
    with pytest.raises(InputError):
        texture_vertex_colours(smooth, uvs, faces, method="nearest")


def test_bad_inputs_name_the_field(scene):
    verts, faces, uvs, cams, *_ = scene
    with pytest.raises(InputError, match="min_cos"):
        BindingConfig(min_cos=2.0)
    with pytest.raises(InputError) as err:
        bind_vertices(np.zeros((3, len(verts), 3)), faces, cams)
    assert err.value.field == "posed"
    with pytest.raises(InputError) as err:
        bind_vertices(verts, faces, cams[:1], images=[np.zeros((5, 5, 3), np.uint8)])
    assert err.value.field == "images"


def test_vertex_colours_recover_rendered_vertex_colours(scene):
    from pipeline.render.raster import render_colour
    from pipeline.texture.vertex_colours import fill_unseen, vertex_colours

    verts, faces, uvs, cams, *_ = scene
    weld = weld_vertices(verts, faces)
    rng = np.random.default_rng(4)
    truth = rng.uniform(0.1, 0.9, size=(weld.n_groups, 3))[weld.group]  # one colour per welded vertex
    images = np.stack([render_colour(project_vertices(verts, [c])[0], faces, c.size, truth) for c in cams])
    masks = images.sum(axis=-1) > 0
    colours, seen = vertex_colours(verts, faces, cams, images, masks)
    assert 0.5 < seen.mean() < 1.0
    # Gouraud colours are smooth across a vertex's fan: its own pixel is its colour to within a bit
    assert np.median(np.abs(colours[seen] - truth[seen])) < 0.03
    assert np.isfinite(colours).all()
    # unseen ones are filled from their neighbours (not left black)
    assert (colours[~seen].sum(axis=1) > 0).all()
    refill = fill_unseen(np.where(seen[:, None], colours, 0.0), seen, faces)
    np.testing.assert_allclose(refill[seen], colours[seen])
    assert (refill[~seen].sum(axis=1) > 0).all()


def test_frame_and_pose_selection(tmp_path):
    from pipeline.texture.session import parse_frames, resolve_poses

    assert parse_frames(None, 10) is None
    assert parse_frames("0:10:3", 10) == [0, 3, 6, 9]
    assert parse_frames("4, 2,2", 10) == [2, 4]
    assert parse_frames("8:", 10) == [8, 9]
    for bad in ("a:b", "12", "5:2", "1:2:3:4"):
        with pytest.raises(InputError) as err:
            parse_frames(bad, 10)
        assert err.value.field == "frames"
    init = np.arange(25) * 0.01
    frames, poses, source = resolve_poses(tmp_path, init, 10, None, None)
    assert frames == [0] and np.array_equal(poses[0], init) and "initial_pose" in source
    with pytest.raises(InputError, match="--poses"):
        resolve_poses(tmp_path, init, 10, [0, 5], None)
    # a subject whose pose is of frame 4 (mocap init --frame 4): that frame, not frame 0
    frames, poses, _ = resolve_poses(tmp_path, init, 10, None, None, pose_frame=4)
    assert frames == [4] and np.array_equal(poses[0], init)
    with pytest.raises(InputError, match="other than 4"):
        resolve_poses(tmp_path, init, 10, [0], None, pose_frame=4)
    track = tmp_path / "pose.npz"  # a tracking result covers frames 3..6
    np.savez(track, poses=np.arange(4)[:, None] + np.zeros((4, 25)), frames=np.arange(3, 7))
    frames, poses, _ = resolve_poses(tmp_path, init, 10, None, track)
    assert frames == [3] and poses[0, 0] == 0
    frames, poses, _ = resolve_poses(tmp_path, init, 10, [4, 6], track)
    np.testing.assert_array_equal(poses[:, 0], [1, 3])
    with pytest.raises(InputError, match="no pose for frames"):
        resolve_poses(tmp_path, init, 10, [0, 4], track)
    (tmp_path / "gt").mkdir()
    np.savez(tmp_path / "gt" / "poses.npz", poses=np.ones((10, 25)))
    frames, poses, source = resolve_poses(tmp_path, init, 10, [2, 7], None)
    assert frames == [2, 7] and np.all(poses == 1) and source.endswith("poses.npz")


def test_blend_agrees_with_the_texel_by_texel_reference(scene):
    from pipeline.texture.blend import blend_texels_reference

    verts, faces, uvs, cams, tex, images, plates = scene
    weld = weld_vertices(verts, faces)
    posed = np.broadcast_to(verts, (3,) + verts.shape)
    b = bind_vertices(posed, faces, cams[:3], images=images[:3], backgrounds=plates[:3], weld=weld)
    atlas = rasterise_atlas(uvs, faces, ATLAS)
    res = blend_texture(posed, faces, uvs, cams[:3], images[:3], b, atlas, weld=weld)
    ty, tx = np.nonzero(atlas.covered)
    pick = np.random.default_rng(3).choice(len(ty), 400, replace=False)
    texels = np.stack([ty[pick], tx[pick]], axis=1)
    ref, case = blend_texels_reference(
        texels, posed, faces, cams[:3], images[:3], b, atlas, res.vertex_colours
    )
    np.testing.assert_array_equal(res.case[ty[pick], tx[pick]], case)
    assert len(set(case.tolist())) >= 2
    np.testing.assert_allclose(res.texture[ty[pick], tx[pick]], ref, atol=1e-5)


def test_capsule_subject_is_refused_in_one_line(tmp_path, capsys):
    from pipeline.body.loader import capsule_subject, save_capsule_subject
    from pipeline.cli import main

    save_capsule_subject(capsule_subject(), tmp_path / "capsule")
    assert main(["texture", str(tmp_path), "--subject", str(tmp_path / "capsule")]) == 2
    err = capsys.readouterr().err.strip()
    assert "capsule" in err and "UV atlas" in err and len(err.splitlines()) == 1
