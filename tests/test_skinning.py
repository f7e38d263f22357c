"""Linear blend skinning (eq. 4.3), BodyMesh and the capsule test body."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.body.kinematics import forward_kinematics, skinning_transforms
from pipeline.body.limits import load_joint_limits
from pipeline.body.mesh import BodyMesh
from pipeline.body.primitives import capsule_body, capsule_mesh
from pipeline.body.skeleton import load_skeleton
from pipeline.body.skinning import linear_blend_skinning, linear_blend_skinning_reference, skin_mesh
from pipeline.core.errors import InputError
from pipeline.core.rotations import axis_angle_to_matrix

SKEL = load_skeleton()
BODY = capsule_body(SKEL)
LIMITS = load_joint_limits(SKEL)


def _random_setup(rng, n=3, v=40, j=6, k=3):
    verts = rng.normal(size=(v, 3))
    idx = np.stack([rng.choice(j, k, replace=False) for _ in range(v)])
    w = rng.uniform(0.0, 1.0, (v, k))
    w[:, -1] = 0.0  # an unused slot
    w /= w.sum(axis=1, keepdims=True)
    t = np.zeros((n, j, 4, 4))
    t[..., :3, :3] = axis_angle_to_matrix(rng.normal(size=(n, j, 3)))
    t[..., :3, 3] = rng.normal(size=(n, j, 3))
    t[..., 3, 3] = 1.0
    dense = np.zeros((v, j))
    for c in range(k):
        dense[np.arange(v), idx[:, c]] += w[:, c]
    return verts, idx, w, dense, t


def test_all_implementations_agree():
    rng = np.random.default_rng(0)
    verts, idx, w, dense, t = _random_setup(rng)
    ref = linear_blend_skinning_reference(verts, t, w, idx)
    for method in ("numba", "numpy", "auto"):
        np.testing.assert_allclose(linear_blend_skinning(verts, t, w, idx, method=method), ref, atol=1e-12)
        np.testing.assert_allclose(linear_blend_skinning(verts, t, dense, method=method), ref, atol=1e-12)
    np.testing.assert_allclose(linear_blend_skinning_reference(verts, t, dense), ref, atol=1e-12)


def test_identity_transforms_give_rest_vertices():
    rng = np.random.default_rng(1)
    verts, idx, w, dense, _ = _random_setup(rng)
    eye = np.broadcast_to(np.eye(4), (2, 6, 4, 4))
    for method in ("numba", "numpy"):
        np.testing.assert_allclose(
            linear_blend_skinning(verts, eye, w, idx, method=method)[1], verts, atol=1e-15
        )
    rest = skin_mesh(BODY, SKEL.zero_pose(2), SKEL)
    np.testing.assert_allclose(rest, np.broadcast_to(BODY.vertices, rest.shape), atol=1e-14)


@settings(max_examples=20, deadline=None)
@given(
    st.tuples(*[st.floats(-4, 4, allow_nan=False)] * 3),
    st.tuples(*[st.floats(-10, 10, allow_nan=False)] * 3),
    st.integers(0, 2**31),
)
def test_invariant_under_rigid_motion_of_the_whole_body(rotvec, shift, seed):
    rng = np.random.default_rng(seed)
    verts, idx, w, _, t = _random_setup(rng)
    g = np.eye(4)
    g[:3, :3] = axis_angle_to_matrix(np.array(rotvec))
    g[:3, 3] = shift
    moved = linear_blend_skinning(verts, g @ t, w, idx)
    expected = linear_blend_skinning(verts, t, w, idx) @ g[:3, :3].T + g[:3, 3]
    np.testing.assert_allclose(moved, expected, atol=1e-10)


def test_root_motion_moves_the_body_rigidly():
    pose = SKEL.zero_pose(1)
    pose[0, 0:3] = [0.5, -1.0, 0.2]
    pose[0, 3] = 1.0  # yaw
    out = skin_mesh(BODY, pose, SKEL)[0]
    hips = SKEL.rest_positions[0]
    expected = (
        (BODY.vertices - hips) @ axis_angle_to_matrix(np.array([0, 0, 1.0])).T + hips + [0.5, -1.0, 0.2]
    )
    np.testing.assert_allclose(out, expected, atol=1e-12)


def test_each_part_moves_rigidly_with_its_joint():
    poses = LIMITS.sample(4, rng=5)
    posed = skin_mesh(BODY, poses, SKEL)
    world = forward_kinematics(poses, SKEL)
    st_ = skinning_transforms(world, SKEL)
    for k, name in enumerate(BODY.part_names):
        sel = BODY.vertex_parts == k
        j = BODY.skin_indices[sel, 0][0]
        assert np.all(BODY.skin_indices[sel, 0] == j), name
        expected = BODY.vertices[sel] @ np.swapaxes(st_[:, j, :3, :3], -1, -2) + st_[:, j, None, :3, 3]
        np.testing.assert_allclose(posed[:, sel], expected, atol=1e-12)
        # rigid: pairwise distances inside the part are kept
        a = BODY.vertices[sel][:20]
        d0 = np.linalg.norm(a[:, None] - a[None], axis=-1)
        d1 = np.linalg.norm(posed[2, sel][:20, None] - posed[2, sel][None, :20], axis=-1)
        np.testing.assert_allclose(d1, d0, atol=1e-12)


def test_bad_skinning_input():
    rng = np.random.default_rng(2)
    verts, idx, w, dense, t = _random_setup(rng)
    with pytest.raises(InputError, match="dense weights"):
        linear_blend_skinning(verts, t, dense[:, :-1])
    with pytest.raises(InputError, match="joint indices"):
        linear_blend_skinning(verts, t, w, idx + 10)
    with pytest.raises(InputError, match="method"):
        linear_blend_skinning(verts, t, w, idx, method="gpu")


# ---- the capsule body -----------------------------------------------------------------------------


def _edges(faces):
    return np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])


def test_capsule_body_is_closed_and_outward():
    m = BODY
    assert 2000 <= m.n_faces <= 3000
    assert m.faces.dtype == np.int32 and m.faces.shape[1] == 3
    directed = {tuple(e) for e in _edges(m.faces)}
    assert len(directed) == 3 * m.n_faces  # every directed edge once: consistently oriented
    assert all((b, a) in directed for a, b in directed)  # and each has its twin: closed
    # every part is a sphere topologically (V - E + F = 2) with positive volume
    for k in range(len(m.part_names)):
        fsel = m.face_parts == k
        faces = m.faces[fsel]
        nv = len(np.unique(faces))
        assert nv - 3 * len(faces) // 2 + len(faces) == 2
        sub = BodyMesh(
            m.vertices, faces, m.skin_indices, m.skin_weights, m.vertex_parts, m.part_names, m.joint_names
        )
        assert sub.volume() > 0
    assert m.volume() > 0.05  # overlapping capsules of a 1.75 m person: ~0.08 m^3


def test_capsule_normals_point_away_from_the_axis():
    v, f = capsule_mesh([0.1, 0.2, 0.3], [0.5, -0.2, 1.0], 0.1, 0.06, width=1.3, segments=10, body_rings=2)
    m = BodyMesh(v, f, np.zeros((len(v), 1)), np.ones((len(v), 1)), np.zeros(len(v)), ("c",), ("j",))
    centre = v[f].mean(axis=1)
    a, b = np.array([0.1, 0.2, 0.3]), np.array([0.5, -0.2, 1.0])
    u = (b - a) / np.linalg.norm(b - a)
    t = np.clip((centre - a) @ u, 0, np.linalg.norm(b - a))
    radial = centre - (a + t[:, None] * u)
    assert np.all(np.einsum("ij,ij->i", m.face_normals(), radial) > 0)
    assert len(v) == 10 * (2 * 3 + 2) + 2 and len(f) == 2 * 10 * (2 * 3 + 2)


def test_vertex_normals_point_outwards():
    v, f = capsule_mesh([0, 0, 0], [0, 0, 1], 0.2, 0.2, segments=16)
    m = BodyMesh(v, f, np.zeros((len(v), 1)), np.ones((len(v), 1)), np.zeros(len(v)), ("c",), ("j",))
    n = m.vertex_normals()
    # a straight capsule: at every vertex the normal is the direction from the nearest axis point
    axis_pt = np.stack([np.zeros(len(v)), np.zeros(len(v)), np.clip(v[:, 2], 0, 1)], axis=1)
    radial = (v - axis_pt) / np.linalg.norm(v - axis_pt, axis=1, keepdims=True)
    assert np.all(np.einsum("ij,ij->i", n, radial) > 0.9)
    posed = skin_mesh(BODY, LIMITS.sample(2, rng=1), SKEL)
    assert BODY.vertex_normals(posed).shape == posed.shape


def test_capsule_body_fits_the_skeleton():
    lo, hi = BODY.vertices.min(axis=0), BODY.vertices.max(axis=0)
    assert -0.01 < lo[2] < 0.02  # standing on the floor
    assert hi[2] == pytest.approx(1.75, abs=0.01)  # head top at the head end site
    assert hi[0] == pytest.approx(-lo[0], abs=1e-9)  # symmetric
    assert set(BODY.part_names) >= {"head", "chest", "l_forearm", "r_calf", "l_foot", "r_hand"}
    tall = capsule_body(SKEL.scaled(1.1))
    hips = SKEL.rest_positions[0] * [1, 1, 0]
    np.testing.assert_allclose(tall.vertices - hips, 1.1 * (BODY.vertices - hips), atol=1e-12)
    thin = capsule_body(SKEL, radii={"l_thigh": 0.05})
    assert thin.n_faces == BODY.n_faces
    with pytest.raises(InputError, match="unknown part"):
        capsule_body(SKEL, radii={"tail": 0.1})


def test_body_mesh_validation_and_weights():
    m = BODY
    dense = m.dense_weights()
    assert dense.shape == (m.n_vertices, SKEL.n_joints)
    np.testing.assert_allclose(dense.sum(axis=1), 1.0)
    with pytest.raises(InputError, match="sum to 1"):
        BodyMesh(
            m.vertices,
            m.faces,
            m.skin_indices,
            0.5 * m.skin_weights,
            m.vertex_parts,
            m.part_names,
            m.joint_names,
        )
    with pytest.raises(InputError, match="faces"):
        BodyMesh(
            m.vertices,
            m.faces + m.n_vertices,
            m.skin_indices,
            m.skin_weights,
            m.vertex_parts,
            m.part_names,
            m.joint_names,
        )
    with pytest.raises(InputError, match="lacks"):
        m.remap_joints(("Hips",))
    assert not m.vertices.flags.writeable


def test_closed_surface_detection():
    """The capsule body is closed (back-face culling is then exact); removing a face opens it, and a
    flipped face breaks the orientation."""
    mesh = capsule_body(load_skeleton())
    assert mesh.is_closed
    kw = {k: getattr(mesh, k) for k in ("vertices", "skin_indices", "skin_weights", "vertex_parts",
                                        "part_names", "joint_names")}  # fmt: skip
    assert not BodyMesh(faces=mesh.faces[1:], **kw).is_closed
    flipped = mesh.faces.copy()
    flipped[0] = flipped[0, ::-1]
    assert not BodyMesh(faces=flipped, **kw).is_closed


def test_culling_a_closed_body_keeps_its_silhouettes():
    """Front faces only: the same XOR and distance sums for the posed capsule body, in every view."""
    from pipeline.observe.synthetic import capsule_scene
    from pipeline.render.fused import fused_silhouette_scores

    scene, pose = capsule_scene((120, 90), n_views=3)
    rng = np.random.default_rng(3)
    poses = pose[None] + rng.normal(0.0, 0.3, (12, pose.size))
    screen = scene.screen(poses)
    obs = np.zeros((3, 90, 120), np.uint8)
    obs[:, 20:70, 40:80] = 1
    dist = rng.uniform(0, 5, (3, 90, 120))
    a = fused_silhouette_scores(screen, scene.faces, obs_masks=obs, dist_maps=dist)
    b = fused_silhouette_scores(screen, scene.faces, obs_masks=obs, dist_maps=dist, cull_backfaces=True)
    assert a["model_area"].min() > 0
    for key in ("model_area", "xor", "overlap"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    np.testing.assert_allclose(a["dist_sum"], b["dist_sum"], rtol=1e-12)
