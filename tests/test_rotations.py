"""Rotations: Euler angles in all 12 orders, both directions, the gimbal-lock branch (thesis A.4.2)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pipeline.core import rotations as rot

ORDERS = rot.ALL_ORDERS
angle = st.floats(-2 * np.pi, 2 * np.pi, allow_nan=False)
angles3 = st.tuples(angle, angle, angle).map(np.array)
unit4 = (
    st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 4)
    .map(np.array)
    .filter(lambda q: np.linalg.norm(q) > 1e-3)
    .map(lambda q: q / np.linalg.norm(q))
)


def _is_rotation(m: np.ndarray, tol: float = 1e-12) -> bool:
    return np.allclose(m @ np.swapaxes(m, -1, -2), np.eye(3), atol=tol) and np.allclose(
        np.linalg.det(m), 1.0, atol=tol
    )


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("extrinsic", [False, True])
def test_euler_to_matrix_agrees_with_scipy(order, extrinsic):
    rng = np.random.default_rng(1)
    ang = rng.uniform(-np.pi, np.pi, (50, 3))
    ours = rot.euler_to_matrix(ang, order, extrinsic=extrinsic)
    # scipy: upper case = intrinsic, lower case = extrinsic
    theirs = Rotation.from_euler(order.lower() if extrinsic else order, ang).as_matrix()
    assert _is_rotation(ours)
    np.testing.assert_allclose(ours, theirs, atol=1e-14)


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("extrinsic", [False, True])
def test_matrix_to_euler_recovers_canonical_angles(order, extrinsic):
    rng = np.random.default_rng(2)
    ang = rng.uniform(-np.pi, np.pi, (500, 3))
    if order[0] == order[2]:
        ang[:, 1] = rng.uniform(0.01, np.pi - 0.01, 500)
    else:
        ang[:, 1] = rng.uniform(-np.pi / 2 + 0.01, np.pi / 2 - 0.01, 500)
    back = rot.matrix_to_euler(
        rot.euler_to_matrix(ang, order, extrinsic=extrinsic), order, extrinsic=extrinsic
    )
    np.testing.assert_allclose(back, ang, atol=1e-12)
    # the same numbers as an independent implementation
    theirs = Rotation.from_euler(order.lower() if extrinsic else order, ang).as_euler(
        order.lower() if extrinsic else order
    )
    np.testing.assert_allclose(back, theirs, atol=1e-10)


@settings(max_examples=60, deadline=None)
@given(angles3, st.sampled_from(ORDERS), st.booleans())
def test_euler_round_trip_any_angles(ang, order, extrinsic):
    m = rot.euler_to_matrix(ang, order, extrinsic=extrinsic)
    back = rot.matrix_to_euler(m, order, extrinsic=extrinsic)
    np.testing.assert_allclose(rot.euler_to_matrix(back, order, extrinsic=extrinsic), m, atol=1e-12)
    assert np.all(np.abs(back[[0, 2]]) <= np.pi + 1e-12)
    if order[0] == order[2]:
        assert -1e-12 <= back[1] <= np.pi + 1e-12
    else:
        assert abs(back[1]) <= np.pi / 2 + 1e-12


@settings(max_examples=60, deadline=None)
@given(unit4, st.sampled_from(ORDERS), st.booleans())
def test_matrix_euler_matrix_round_trip(q, order, extrinsic):
    m = Rotation.from_quat(q).as_matrix()
    back = rot.euler_to_matrix(rot.matrix_to_euler(m, order, extrinsic=extrinsic), order, extrinsic=extrinsic)
    np.testing.assert_allclose(back, m, atol=1e-12)


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("extrinsic", [False, True])
def test_gimbal_lock_branch(order, extrinsic):
    rng = np.random.default_rng(3)
    ang = rng.uniform(-np.pi, np.pi, (200, 3))
    locks = [0.0, np.pi] if order[0] == order[2] else [np.pi / 2, -np.pi / 2]
    ang[:, 1] = rng.choice(locks, 200)
    m = rot.euler_to_matrix(ang, order, extrinsic=extrinsic)
    back = rot.matrix_to_euler(m, order, extrinsic=extrinsic)
    np.testing.assert_allclose(rot.euler_to_matrix(back, order, extrinsic=extrinsic), m, atol=1e-12)
    free = 0 if extrinsic else 2  # the angle set to zero: the last one applied about the moving axes
    np.testing.assert_allclose(back[:, free], 0.0, atol=1e-12)
    # with a reference the free angle is taken from it, and the result equals the input
    with_ref = rot.matrix_to_euler(m, order, extrinsic=extrinsic, reference=ang)
    np.testing.assert_allclose(with_ref, ang, atol=1e-9)


@pytest.mark.parametrize("order", ORDERS)
def test_near_gimbal_lock_is_accurate(order):
    rng = np.random.default_rng(4)
    ang = rng.uniform(-np.pi, np.pi, (500, 3))
    lock = 0.0 if order[0] == order[2] else np.pi / 2
    ang[:, 1] = lock + rng.choice([-1, 1], 500) * 10 ** rng.uniform(-17, -3, 500)
    m = rot.euler_to_matrix(ang, order)
    back = rot.matrix_to_euler(m, order)
    np.testing.assert_allclose(rot.euler_to_matrix(back, order), m, atol=1e-14)


def test_extrinsic_is_reversed_intrinsic():
    rng = np.random.default_rng(5)
    ang = rng.uniform(-np.pi, np.pi, (20, 3))
    for order in ORDERS:
        np.testing.assert_allclose(
            rot.euler_to_matrix(ang, order, extrinsic=True),
            rot.euler_to_matrix(ang[:, ::-1], order[::-1]),
            atol=1e-15,
        )


@pytest.mark.parametrize("order", ["ZXY", "XYZ", "ZYZ"])
def test_reference_keeps_a_sequence_continuous(order):
    """A slowly spinning rotation decomposed frame by frame with the previous frame as reference
    never jumps by 2 pi or to the other branch."""
    t = np.linspace(0, 4 * np.pi, 600)
    truth = np.stack([t, 0.4 * np.sin(t) + (1.0 if order[0] == order[2] else 0.0), 0.5 * t], axis=-1)
    mats = rot.euler_to_matrix(truth, order)
    prev = truth[0]
    out = []
    for m in mats:
        prev = rot.matrix_to_euler(m, order, reference=prev)
        out.append(prev)
    out = np.array(out)
    assert np.max(np.abs(np.diff(out, axis=0))) < 0.05
    np.testing.assert_allclose(out, truth, atol=1e-9)


def test_euler_closest_same_rotation():
    rng = np.random.default_rng(6)
    for order in ORDERS:
        ang = rng.uniform(-np.pi, np.pi, (100, 3))
        ref = rng.uniform(-10, 10, (100, 3))
        near = rot.euler_closest(ang, ref, order)
        np.testing.assert_allclose(
            rot.euler_to_matrix(near, order), rot.euler_to_matrix(ang, order), atol=1e-12
        )
        assert np.all(np.abs(near - ref).max(axis=-1) <= np.pi * 1.5 + 1e-9)


def test_bad_order_and_shape():
    with pytest.raises(ValueError, match="rotation order"):
        rot.matrix_to_euler(np.eye(3), "XXY")
    with pytest.raises(ValueError, match="shape"):
        rot.matrix_to_euler(np.eye(4))


# ---- axis-angle: exponential and log maps (A.4.3) --------------------------------------------------

rotvecs = (
    st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 3)
    .map(np.array)
    .filter(lambda v: np.linalg.norm(v) > 1e-6)
)


@settings(max_examples=80, deadline=None)
@given(rotvecs, st.floats(0.0, np.pi, allow_nan=False))
def test_axis_angle_round_trip(direction, theta):
    r = direction / np.linalg.norm(direction) * theta
    m = rot.axis_angle_to_matrix(r)
    assert _is_rotation(m)
    np.testing.assert_allclose(m, Rotation.from_rotvec(r).as_matrix(), atol=1e-14)
    back = rot.matrix_to_axis_angle(m)
    np.testing.assert_allclose(rot.axis_angle_to_matrix(back), m, atol=1e-13)
    if theta < np.pi - 1e-6:
        np.testing.assert_allclose(back, r, atol=1e-12)
    else:  # at pi, r and -r are the same rotation
        assert min(np.abs(back - r).max(), np.abs(back + r).max()) < 1e-6


@pytest.mark.parametrize("theta", [0.0, 1e-300, 1e-12, 1e-8, 1e-5, 1e-4, 1e-3, 1.0, 3.0])
def test_log_map_small_and_general_angles(theta):
    rng = np.random.default_rng(7)
    axes = rng.normal(size=(200, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    r = axes * theta
    back = rot.matrix_to_axis_angle(rot.axis_angle_to_matrix(r))
    np.testing.assert_allclose(back, r, atol=1e-15 + 1e-13 * theta)


@pytest.mark.parametrize("gap", [0.0, 1e-12, 1e-9, 1e-6, 1e-4, 1e-3, 5e-3, 2e-2])
def test_log_map_near_pi(gap):
    rng = np.random.default_rng(8)
    axes = rng.normal(size=(200, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    r = axes * (np.pi - gap)
    m = rot.axis_angle_to_matrix(r)
    back = rot.matrix_to_axis_angle(m)
    np.testing.assert_allclose(np.linalg.norm(back, axis=1), np.pi - gap, atol=1e-12)
    np.testing.assert_allclose(rot.axis_angle_to_matrix(back), m, atol=1e-13)
    if gap > 1e-6:  # the axis sign is determined away from exactly pi
        np.testing.assert_allclose(back, r, atol=1e-9)
    # exactly-pi matrices built without rounding in the angle: diag(1, -1, -1) etc.
    for i in range(3):
        d = -np.ones(3)
        d[i] = 1.0
        e = np.zeros(3)
        e[i] = np.pi
        assert min(np.abs(rot.matrix_to_axis_angle(np.diag(d)) - s * e).max() for s in (1, -1)) < 1e-15


def test_skew_is_the_cross_product():
    rng = np.random.default_rng(9)
    a, b = rng.normal(size=(2, 10, 3))
    np.testing.assert_allclose((rot.skew(a) @ b[..., None])[..., 0], np.cross(a, b), atol=1e-15)


# ---- quaternions ------------------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(unit4)
def test_quaternion_matrix_round_trip(q):
    m = rot.quaternion_to_matrix(q)
    np.testing.assert_allclose(m, Rotation.from_quat(np.roll(q, -1)).as_matrix(), atol=1e-14)
    back = rot.matrix_to_quaternion(m)
    assert back[0] >= 0
    assert min(np.abs(back - q).max(), np.abs(back + q).max()) < 1e-13
    if abs(q[0]) > 1e-6:
        np.testing.assert_allclose(back, rot.quaternion_canonical(q), atol=1e-13)


def test_quaternion_algebra():
    rng = np.random.default_rng(10)
    a, b = rng.normal(size=(2, 100, 4))
    a, b = rot.quaternion_normalize(a), rot.quaternion_normalize(b)
    np.testing.assert_allclose(
        rot.quaternion_to_matrix(rot.quaternion_multiply(a, b)),
        rot.quaternion_to_matrix(a) @ rot.quaternion_to_matrix(b),
        atol=1e-14,
    )
    ident = rot.quaternion_multiply(a, rot.quaternion_conjugate(a))
    np.testing.assert_allclose(ident, np.broadcast_to([1.0, 0, 0, 0], ident.shape), atol=1e-15)
    r = rng.normal(size=(100, 3))
    np.testing.assert_allclose(
        rot.quaternion_to_matrix(rot.axis_angle_to_quaternion(r)), rot.axis_angle_to_matrix(r), atol=1e-14
    )
    small = rng.normal(size=(10, 3)) * 1e-9
    np.testing.assert_allclose(
        rot.quaternion_to_axis_angle(rot.axis_angle_to_quaternion(small)), small, atol=1e-20
    )
    r = r / np.linalg.norm(r, axis=1, keepdims=True) * rng.uniform(0, np.pi, (100, 1))
    np.testing.assert_allclose(rot.quaternion_to_axis_angle(rot.axis_angle_to_quaternion(r)), r, atol=1e-13)


def test_slerp():
    from scipy.spatial.transform import Slerp

    rng = np.random.default_rng(11)
    q0, q1 = rot.quaternion_normalize(rng.normal(size=(2, 4)))
    t = np.linspace(0, 1, 11)
    out = rot.slerp(q0, q1, t)
    key = Rotation.from_quat(np.roll(np.stack([q0, q1]), -1, axis=1))
    theirs = Slerp([0, 1], key)(t).as_matrix()
    np.testing.assert_allclose(rot.quaternion_to_matrix(out), theirs, atol=1e-13)
    # constant angular speed along the shorter arc, end points exact
    m0 = rot.quaternion_to_matrix(q0)
    angles = rot.rotation_angle(m0, rot.quaternion_to_matrix(out))
    np.testing.assert_allclose(angles, t * angles[-1], atol=1e-12)
    assert angles[-1] <= np.pi
    np.testing.assert_allclose(
        rot.slerp(q0, -q1, 0.5), out[5] * np.sign(np.dot(out[5], rot.slerp(q0, -q1, 0.5))), atol=1e-14
    )
    np.testing.assert_allclose(rot.slerp(q0, q0, 0.3), q0, atol=1e-15)  # coincident ends


def test_quaternion_mean():
    rng = np.random.default_rng(12)
    q = rot.quaternion_normalize(rng.normal(size=(30, 4)) * [1, 0.2, 0.2, 0.2] + [1, 0, 0, 0])
    w = rng.uniform(0, 1, 30)
    ours = rot.quaternion_mean(q, w)
    theirs = Rotation.from_quat(np.roll(q, -1, axis=1)).mean(weights=w).as_quat()
    np.testing.assert_allclose(ours, rot.quaternion_canonical(np.roll(theirs, 1)), atol=1e-12)
    # independent of the sign of each sample (q and -q are the same rotation)
    flip = np.where(rng.uniform(size=(30, 1)) < 0.5, -1.0, 1.0)
    np.testing.assert_allclose(rot.quaternion_mean(q * flip, w), ours, atol=1e-12)
    # a cloud symmetric about a rotation has that rotation as its mean
    centre = rot.quaternion_normalize(np.array([0.3, -0.5, 0.7, 0.1]))
    d = rng.normal(size=(20, 3)) * 0.3
    cloud = rot.quaternion_multiply(centre, rot.axis_angle_to_quaternion(np.concatenate([d, -d])))
    np.testing.assert_allclose(rot.quaternion_mean(cloud), rot.quaternion_canonical(centre), atol=1e-12)
    m = rot.rotation_mean(rot.quaternion_to_matrix(cloud))
    np.testing.assert_allclose(m, rot.quaternion_to_matrix(centre), atol=1e-12)
    # batched: (B, M, 4) -> (B, 4)
    assert rot.quaternion_mean(np.stack([q, q * flip]), np.stack([w, w])).shape == (2, 4)
    with pytest.raises(ValueError, match="weights"):
        rot.quaternion_mean(q, -w)


# ---- tangent-space perturbation (A.4.4) -------------------------------------------------------------


def test_perturb_rotation_is_a_body_frame_step():
    rng = np.random.default_rng(13)
    base = Rotation.random(500, random_state=3).as_matrix()
    out = rot.perturb_rotation(base, 0.05, rng)
    assert _is_rotation(out)
    step = rot.matrix_to_axis_angle(np.swapaxes(base, -1, -2) @ out)  # log(R^T R') = d
    assert abs(np.std(step) - 0.05) < 0.005 and abs(np.mean(step)) < 0.005
    # the same seed, the same steps, whatever the base rotation: the step is isotropic in the tangent space
    again = rot.perturb_rotation(np.broadcast_to(np.eye(3), base.shape), 0.05, np.random.default_rng(13))
    np.testing.assert_allclose(rot.matrix_to_axis_angle(again), step, atol=1e-12)
    # explicit delta and per-axis scale
    d = np.array([0.1, -0.2, 0.3])
    np.testing.assert_allclose(
        rot.perturb_rotation(base[0], [1.0, 2.0, 0.0], delta=d),
        base[0] @ rot.axis_angle_to_matrix(d * [1, 2, 0]),
    )


@pytest.mark.parametrize("order", ["ZXY", "YXZ", "XYZ", "ZYZ"])
def test_perturb_euler_stays_continuous(order):
    rng = np.random.default_rng(14)
    ang = rng.uniform(-np.pi, np.pi, (2000, 3))
    if order[0] == order[2]:
        ang[:, 1] = rng.uniform(0.3, np.pi - 0.3, 2000)
    else:
        ang[:, 1] = rng.uniform(-np.pi / 2 + 0.3, np.pi / 2 - 0.3, 2000)
    ang[:10] = [np.pi - 1e-3, 0.5 if order[0] == order[2] else 0.0, -np.pi + 1e-3]  # next to the +-pi wrap
    out = rot.perturb_euler(ang, 0.01, order, rng)
    assert np.max(np.abs(out - ang)) < 0.3  # no 2 pi jumps or branch flips
    # and it is the tangent step of the matrix
    d = rng.normal(size=(2000, 3)) * 0.01
    out = rot.perturb_euler(ang, 1.0, order, delta=d)
    np.testing.assert_allclose(
        rot.euler_to_matrix(out, order),
        rot.euler_to_matrix(ang, order) @ rot.axis_angle_to_matrix(d),
        atol=1e-12,
    )


def test_perturb_euler_at_gimbal_lock():
    ang = np.array([[0.4, np.pi / 2, -0.3]] * 100)
    out = rot.perturb_euler(ang, 1e-3, "ZXY", rng=1)
    m = rot.euler_to_matrix(out, "ZXY")
    assert _is_rotation(m)
    assert np.all(rot.rotation_angle(rot.euler_to_matrix(ang, "ZXY"), m) < 0.01)
    assert np.all(np.abs(out[:, 1] - np.pi / 2) < 0.1)


def test_tangent_plane_step_matches_exp_to_first_order():
    rng = np.random.default_rng(15)
    q = rot.quaternion_normalize(rng.normal(size=(50, 4)))
    b = rot.tangent_basis(q)
    np.testing.assert_allclose(np.einsum("nki,nk->ni", b, q), 0.0, atol=1e-15)  # tangent to q
    np.testing.assert_allclose(
        np.einsum("nki,nkj->nij", b, b), np.broadcast_to(np.eye(3), (50, 3, 3)), atol=1e-15
    )
    for size in (1e-2, 1e-3):
        d = rng.normal(size=(50, 3)) * size
        exact = rot.perturb_rotation(rot.quaternion_to_matrix(q), 1.0, delta=d)
        err = rot.rotation_angle(rot.quaternion_to_matrix(rot.tangent_plane_step(q, d)), exact)
        assert np.all(err < 0.1 * size**2 * 10)  # second-order agreement
