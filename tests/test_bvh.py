"""BVH reader and writer: every real file reads, FK, round trips, golden files, bad input, fuzzing, bvhio."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shared_folder import SHARED_DATA, needs_shared

from pipeline.core.errors import InputError, MissingInputError
from pipeline.io.bvh import format_bvh, parse_bvh, parse_bvh_reference, read_bvh, write_bvh
from pipeline.io.motion import Joint, Motion, Skeleton, make_euler_continuous
from pipeline.io.motion_fk import (
    file_to_world,
    forward_kinematics,
    forward_kinematics_reference,
    motion_positions,
    world_to_file,
)

REPO = Path(__file__).resolve().parents[1]
DATA = SHARED_DATA
GOLDEN = REPO / "tests" / "data" / "motion"

# file -> (frames, joints, channels, fps)
REAL_BVH = {
    "bvh/bvh_test1.bvh": (75, 24, 75, 30.0),
    "bvh/bvh_test2.bvh": (61, 23, 72, 120.0),
    "bvh/bvh_test3.bvh": (100, 60, 183, 120.0),
    "bvh/daz_naming_08_01.bvh": (268, 43, 132, 120.0),
    "bvh/full_precision_frame_time.bvh": (3, 2, 9, 23.976),
    "bvh/mixamo_colon_names.bvh": (600, 24, 75, 1.0),
    "bvh/mixed_6_and_3_channels_walking.bvh": (31, 65, 294, 30.0),
    "bvh/no_end_site.bvh": (120, 4, 15, 60.0),
    "bvh/rotation_first_root.bvh": (4, 4, 15, 25.0),
    "bvh/six_channels_crlf.bvh": (3089, 19, 111, 24.0),
    "bvh/sparse_keyframes.bvh": (21, 24, 75, 1.0),
    "bvh/standard_skeleton.bvh": (1, 24, 75, 120.0),
    "bvh/test_freebvh.bvh": (69, 55, 168, 30.0),
    "bvh/test_mocapbank.bvh": (455, 19, 60, 30.0),
    "cmu/01_01.bvh": (2752, 31, 96, 120.0),
    "cmu/12_01.bvh": (524, 31, 96, 120.0),
    "cmu/131_01_3dsmax_naming.bvh": (994, 31, 96, 120.0),
}

needs_data = needs_shared()


def _load_golden_module():
    spec = importlib.util.spec_from_file_location("make_golden", GOLDEN / "make_golden.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def tiny() -> Motion:
    return _load_golden_module().tiny_motion()


@pytest.fixture(scope="module")
def real() -> dict[str, Motion]:
    return {name: read_bvh(DATA / name) for name in REAL_BVH}


# ------------------------------------------------------------------------------------------- reading


@needs_data
@pytest.mark.parametrize("name", list(REAL_BVH))
def test_every_real_file_reads(real, name):
    frames, joints, channels, fps = REAL_BVH[name]
    m = real[name]
    assert m.num_frames == frames
    assert len(m.skeleton.joints) == joints
    assert m.skeleton.num_channels == channels
    assert m.fps == pytest.approx(fps, rel=1e-3)
    assert np.all(np.isfinite(m.values))


@needs_data
def test_fast_reader_equals_line_by_line_reference(real):
    for name in (
        "bvh/bvh_test3.bvh",
        "bvh/six_channels_crlf.bvh",
        "bvh/daz_naming_08_01.bvh",
        "cmu/12_01.bvh",
    ):
        text = (DATA / name).read_bytes().decode()
        ref = parse_bvh_reference(text)
        assert np.array_equal(ref.values, real[name].values), name


@needs_data
def test_features_of_the_real_files(real):
    # rotation-first root: the declared order is kept, values land in the right channels
    root = real["bvh/rotation_first_root.bvh"].skeleton.joints[0]
    assert root.channels == ("Zrotation", "Xrotation", "Yrotation", "Xposition", "Yposition", "Zposition")
    assert real["bvh/rotation_first_root.bvh"].values[0, 3:6].tolist() == [10.0, 50.0, -20.0]
    # per-joint rotation orders (3ds Max naming: ZYX and ZXY mixed)
    orders = {j.rotation_order for j in real["cmu/131_01_3dsmax_naming.bvh"].skeleton.joints}
    assert {"ZYX", "ZXY"} <= orders
    # colon and dotted names
    assert "mixamorig:Hips" in real["bvh/test_freebvh.bvh"].skeleton.names
    assert "spine.001" in real["bvh/six_channels_crlf.bvh"].skeleton.names
    # leaves without End Site
    skel = real["bvh/no_end_site.bvh"].skeleton
    leaves = [j for i, j in enumerate(skel.joints) if not skel.children(i)]
    assert leaves and all(j.end_site is None for j in leaves)
    # 6-channel joints among 3-channel ones
    counts = {len(j.channels) for j in real["bvh/mixed_6_and_3_channels_walking.bvh"].skeleton.joints}
    assert counts == {3, 6}
    # frame time kept at full precision
    assert real["bvh/full_precision_frame_time.bvh"].frame_time == 0.0417083750417
    # DAZ root order differs from the rest
    daz = real["bvh/daz_naming_08_01.bvh"].skeleton.joints
    assert daz[0].rotation_order == "ZYX" and daz[1].rotation_order == "ZXY"


@needs_data
def test_mixed_line_endings_read_like_lf(real):
    raw = (DATA / "cmu/12_01.bvh").read_bytes()
    assert b"\r\n" in raw and raw.count(b"\n") > raw.count(b"\r\n")  # really mixed
    lf = parse_bvh(raw.decode().replace("\r\n", "\n"))
    assert np.array_equal(lf.values, real["cmu/12_01.bvh"].values)


def test_units_scale_positions():
    text = (GOLDEN / "tiny.bvh").read_text()
    cm = motion_positions(parse_bvh(text))
    mm = motion_positions(parse_bvh(text, units="mm"))
    m = motion_positions(parse_bvh(text, units="m"))
    np.testing.assert_allclose(mm, cm / 10, atol=1e-12)
    np.testing.assert_allclose(m, cm * 100, atol=1e-9)
    with pytest.raises(InputError, match="unknown length unit"):
        parse_bvh(text, units="furlong")


# ------------------------------------------------------------------------------------------------ FK


def test_fk_known_answer_and_axis_convention():
    # root at (1, 2, 3) cm; child 10 cm up (file Y); root turned 90 degrees about file Z
    skel = Skeleton(
        (
            Joint("a", -1, [0, 0, 0], ("Xposition", "Yposition", "Zposition", "Zrotation")),
            Joint("b", 0, [0, 10, 0], ("Xrotation",), end_site=[0, 0, 5]),
        ),
        scale=0.01,
    )
    values = np.array([[1.0, 2.0, 3.0, 90.0, 90.0]])
    p = forward_kinematics(skel, values, world=False, end_sites=True)[0]
    np.testing.assert_allclose(p[0], [1, 2, 3], atol=1e-12)
    np.testing.assert_allclose(p[1], [1 - 10, 2, 3], atol=1e-12)  # Rz(90) (0,10,0) = (-10,0,0)
    # b: Rz(90) Rx(90) (0,0,5) = Rz(90) (0,-5,0) = (5,0,0)
    np.testing.assert_allclose(p[2], [-9 + 5, 2, 3], atol=1e-12)
    w = forward_kinematics(skel, values)[0]
    np.testing.assert_allclose(w[1], [-0.09, -0.03, 0.02], atol=1e-12)  # (x, -z, y) * 0.01
    np.testing.assert_allclose(world_to_file(file_to_world(p, 0.01), 0.01), p, atol=1e-12)


def test_intrinsic_order_matches_channel_order():
    # Zrotation Xrotation Yrotation == R = Rz Rx Ry (rotating axes): check against explicit matrices
    from pipeline.core.rotations import axis_rotation

    skel = Skeleton(
        (Joint("a", -1, [0, 0, 0], ("Zrotation", "Xrotation", "Yrotation")), Joint("b", 0, [1, 2, 3], ()))
    )
    ang = np.array([30.0, -50.0, 70.0])
    r = (
        axis_rotation("Z", np.radians(30))
        @ axis_rotation("X", np.radians(-50))
        @ axis_rotation("Y", np.radians(70))
    )
    p = forward_kinematics(skel, ang[None], world=False)[0, 1]
    np.testing.assert_allclose(p, r @ [1, 2, 3], atol=1e-12)


@needs_data
def test_batched_fk_equals_per_frame_reference(real):
    for name in (
        "bvh/rotation_first_root.bvh",
        "bvh/mixed_6_and_3_channels_walking.bvh",
        "cmu/131_01_3dsmax_naming.bvh",
        "bvh/daz_naming_08_01.bvh",
    ):
        m = real[name].frames(0, 12)
        np.testing.assert_allclose(
            forward_kinematics(m.skeleton, m.values),
            forward_kinematics_reference(m.skeleton, m.values),
            atol=1e-12,
            err_msg=name,
        )


@needs_data
def test_cmu_walk_is_a_person_on_the_floor(real):
    # cgspeed BVH units are the ASF's (1/0.45 inch): a person walking, Z up, feet near the floor
    m = read_bvh(DATA / "cmu/12_01.bvh", units=0.0254 / 0.45)
    p = motion_positions(m)[1:]
    names = m.skeleton.names
    head, foot = p[:, names.index("Head"), 2], p[:, names.index("LeftFoot"), 2]
    assert 1.2 < np.median(head) < 1.9  # the head joint (base of the skull; the BVH drops the thorax length)
    assert np.median(p[:, 0, 2]) > 0.8  # hips
    assert np.median(foot) < 0.2
    assert np.ptp(p[:, 0, :2], axis=0).max() > 1.0  # it walks more than a metre


# ----------------------------------------------------------------------------------------- writing


def test_golden_files_match_the_writer(tiny):
    assert format_bvh(tiny) == (GOLDEN / "tiny.bvh").read_text()
    assert format_bvh(tiny, order=None) == (GOLDEN / "tiny_keep.bvh").read_text()


def test_written_text_is_fixed_format(tiny, tmp_path):
    path = tmp_path / "t.bvh"
    write_bvh(path, tiny)
    raw = path.read_bytes()
    assert b"\r" not in raw
    lines = raw.decode().splitlines()
    frame = lines[lines.index("Frame Time: 0.03333333333") + 1].split()
    assert all(len(v.split(".")[1]) == 6 for v in frame)
    assert "CHANNELS 3 Zrotation Xrotation Yrotation" in raw.decode()
    assert list(tmp_path.iterdir()) == [path]  # no temporary file left


def test_round_trip_tiny_exact_channels_and_positions(tiny):
    keep = parse_bvh(format_bvh(tiny, order=None))
    np.testing.assert_allclose(keep.values, tiny.values, atol=1e-6)
    zxy = parse_bvh(format_bvh(tiny))
    np.testing.assert_allclose(motion_positions(zxy), motion_positions(tiny), atol=1e-6)
    # re-derived channels reproduce the same rotations: a second round trip is the identity
    again = parse_bvh(format_bvh(zxy))
    np.testing.assert_allclose(again.values, zxy.values, atol=1e-6)


@needs_data
@pytest.mark.parametrize("name", list(REAL_BVH))
def test_round_trip_every_real_file(real, name):
    m = real[name].frames(0, 60)
    keep = parse_bvh(format_bvh(m, order=None))
    assert keep.skeleton.names == m.skeleton.names
    np.testing.assert_allclose(keep.values, m.values, atol=1e-6, rtol=0)
    assert keep.frame_time == pytest.approx(m.frame_time, rel=1e-9)
    zxy = parse_bvh(format_bvh(m))
    assert all(j.rotation_order == "ZXY" for j in zxy.skeleton.joints)
    np.testing.assert_allclose(motion_positions(zxy), motion_positions(m), atol=1e-6, rtol=0)
    # other units: values scale, positions stay
    mm = parse_bvh(format_bvh(m, units="mm", order=None), units="mm")
    np.testing.assert_allclose(motion_positions(mm), motion_positions(m), atol=1e-6, rtol=0)


def test_euler_angles_stay_continuous_when_spinning():
    # a root spinning 2 turns about Y while tilted: the written Y angle must unwrap past 180
    n = 97
    spin = np.linspace(0.0, 720.0, n)
    skel = Skeleton(
        (
            Joint(
                "r",
                -1,
                [0, 0, 0],
                ("Xposition", "Yposition", "Zposition", "Yrotation", "Xrotation", "Zrotation"),
            ),
            Joint("c", 0, [0, 10, 0], (), end_site=[0, 5, 0]),
        )
    )
    vals = np.zeros((n, 6))
    vals[:, 3] = spin
    vals[:, 4] = 20.0
    m = Motion(skel, vals, 1 / 30)
    out = parse_bvh(format_bvh(m))  # re-expressed as ZXY
    rot = out.values[:, 3:6]
    assert np.abs(np.diff(rot, axis=0)).max() < 30.0
    assert np.ptp(rot[:, 2]) > 600.0  # Yrotation went round twice
    np.testing.assert_allclose(motion_positions(out), motion_positions(m), atol=1e-9)


def test_make_euler_continuous_keeps_rotations():
    from pipeline.core.rotations import euler_to_matrix

    rng = np.random.default_rng(3)
    ang = rng.uniform(-180, 180, size=(50, 2, 3))
    for order in ("ZXY", "XZX"):
        out = make_euler_continuous(ang, order)
        np.testing.assert_allclose(
            euler_to_matrix(np.radians(out), order), euler_to_matrix(np.radians(ang), order), atol=1e-12
        )


# ------------------------------------------------------------------------------------ bvhio oracle


@needs_data
def test_independent_reader_bvhio_reads_our_bvh(real, tmp_path):
    bvhio = pytest.importorskip("bvhio")
    m = real["cmu/131_01_3dsmax_naming.bvh"].frames(0, 6)
    path = tmp_path / "ours.bvh"
    write_bvh(path, m)  # ZXY channels, re-derived
    ours = forward_kinematics(m.skeleton, m.values, world=False)
    root = bvhio.readAsHierarchy(str(path))
    assert [j.Name for j, _, _ in root.layout()] == m.skeleton.names
    for f in range(m.num_frames):
        root.loadPose(f)
        theirs = np.array([tuple(j.PositionWorld) for j, _, _ in root.layout()])
        np.testing.assert_allclose(theirs, ours[f], atol=1e-3)  # bvhio computes in float32 (cm here)


# --------------------------------------------------------------------------------------- bad input

GOOD = (GOLDEN / "tiny.bvh").read_text()


def _break(kind: str) -> tuple[str, int, str]:
    """Broken text, the line the error must name, and a phrase it must contain."""
    lines = GOOD.split("\n")
    first = lines.index("MOTION") + 4  # 1-based line of frame 0
    if kind == "truncated":
        return GOOD[: GOOD.index(lines[first]) + 40], first + 1, "expected 15 values"
    if kind == "count":
        lines[first] += " 1.0"
        return "\n".join(lines), first + 1, "expected 15 values (one per channel), found 16"
    if kind == "token":
        lines[first - 1] = lines[first - 1].replace("90.000000", "9O.000000")
        return "\n".join(lines), first, "expected a number for value 2, found '9O.000000'"
    if kind == "nan":
        lines[first] = lines[first].replace("91.000000", "nan")
        return "\n".join(lines), first + 1, "expected a finite number"
    if kind == "no_motion":
        return GOOD[: GOOD.index("MOTION")], None, "no MOTION section"
    if kind == "no_hierarchy":
        return GOOD.replace("HIERARCHY", "HIERARCH", 1), 1, "expected 'HIERARCHY'"
    if kind == "frames":
        return GOOD.replace("Frames: 3", "Frames: 5"), None, "expected 5 frames"
    if kind == "offset":
        return (
            GOOD.replace("OFFSET 0.000000 10.000000 0.000000", "OFFSET 0.000000 10.000000"),
            8,
            "expected 3 numbers",
        )
    raise AssertionError(kind)


@pytest.mark.parametrize(
    "kind", ["truncated", "count", "token", "nan", "no_motion", "no_hierarchy", "frames", "offset"]
)
def test_bad_input_names_file_line_and_expectation(kind, tmp_path):
    text, line, phrase = _break(kind)
    path = tmp_path / f"{kind}.bvh"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        read_bvh(path)
    err = info.value
    assert err.path == str(path)
    assert phrase in str(err)
    if line is not None:
        assert err.line == line, str(err)
    assert str(err).startswith(f"{path}:{err.line}: ")
    assert "\n" not in str(err)


def test_missing_file_is_a_missing_input_error(tmp_path):
    with pytest.raises(MissingInputError):
        read_bvh(tmp_path / "nope.bvh")


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_fuzz_reader_raises_only_input_errors(data):
    text = GOOD
    for _ in range(data.draw(st.integers(1, 4))):
        op = data.draw(st.sampled_from(["delete", "insert", "replace", "cut", "swap_lines"]))
        i = data.draw(st.integers(0, max(len(text) - 1, 0)))
        if op == "delete":
            text = text[:i] + text[i + data.draw(st.integers(1, 20)) :]
        elif op == "insert":
            text = (
                text[:i]
                + data.draw(st.text(alphabet=" \t\r\n{}-.0123456789eEnaNJOINTEndSite:", max_size=8))
                + text[i:]
            )
        elif op == "replace":
            text = text[:i] + data.draw(st.characters()) + text[i + 1 :]
        elif op == "cut":
            text = text[:i]
        else:
            lines = text.split("\n")
            a, b = data.draw(st.integers(0, len(lines) - 1)), data.draw(st.integers(0, len(lines) - 1))
            lines[a], lines[b] = lines[b], lines[a]
            text = "\n".join(lines)
    try:
        m = parse_bvh(text)
    except InputError:
        return
    assert np.all(np.isfinite(m.values))
    forward_kinematics(m.skeleton, m.values)


@pytest.mark.parametrize("extrinsic", [False, True])
def test_fast_channel_rotation_equals_euler_to_matrix_all_orders(extrinsic):
    from pipeline.core.rotations import ALL_ORDERS, axis_rotation, euler_to_matrix
    from pipeline.io.motion_fk import channel_rotation

    rng = np.random.default_rng(7)
    deg = rng.uniform(-360, 360, size=(20, 3))
    for order in ALL_ORDERS:
        if len(set(order)) < 3:
            continue  # a joint has each rotation channel once; proper Euler orders cannot occur
        joint = Joint("j", -1, [0, 0, 0], tuple(f"{a}rotation" for a in order), extrinsic=extrinsic)
        np.testing.assert_allclose(
            channel_rotation(joint, deg),
            euler_to_matrix(np.radians(deg), order, extrinsic=extrinsic),
            atol=1e-12,
            err_msg=order,
        )
    two = Joint("j", -1, [0, 0, 0], ("Yrotation", "Zrotation"), extrinsic=extrinsic)
    ry, rz = axis_rotation("Y", np.radians(deg[:, 0])), axis_rotation("Z", np.radians(deg[:, 1]))
    np.testing.assert_allclose(
        channel_rotation(two, deg[:, :2]), rz @ ry if extrinsic else ry @ rz, atol=1e-12
    )
