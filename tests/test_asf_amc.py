"""ASF/AMC reader and writer: CMU files, conventions, round trips, golden files, BVH agreement, bad input."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shared_folder import SHARED_DATA, needs_shared

from pipeline.core.errors import InputError, MissingInputError
from pipeline.io.asf_amc import (
    find_asf,
    format_amc,
    format_asf,
    parse_amc,
    parse_amc_reference,
    parse_asf,
    read_amc,
    read_asf,
    to_asf_motion,
    write_asf_amc,
)
from pipeline.io.bvh import format_bvh, parse_bvh
from pipeline.io.motion_fk import forward_kinematics, forward_kinematics_reference, motion_positions

REPO = Path(__file__).resolve().parents[1]
DATA = SHARED_DATA
CMU = DATA / "cmu"
GOLDEN = REPO / "tests" / "data" / "motion"

needs_data = needs_shared()


def _module(path: Path, name: str):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def cmu():
    return read_amc(CMU / "01_01.amc", CMU / "01.asf")


# ------------------------------------------------------------------------------------------- reading


@needs_data
def test_cmu_asf_reads_with_units_axes_dofs_limits():
    raw = (CMU / "01.asf").read_bytes()
    assert b"\r\n" in raw and b"# Copyright" in raw  # CRLF and an inserted comment line
    skel = read_asf(CMU / "01.asf")
    assert len(skel.joints) == 31 and skel.num_channels == 62
    assert skel.scale == pytest.approx(0.0254 / 0.45)
    root = skel.joints[0]
    assert root.name == "root" and root.channels[:3] == ("Xposition", "Yposition", "Zposition")
    femur = skel.joints[skel.index("lfemur")]
    assert femur.channels == ("Xrotation", "Yrotation", "Zrotation") and femur.extrinsic
    assert femur.axis.tolist() == [0.0, 0.0, 20.0] and femur.axis_order == "XYZ"
    assert femur.limits == ((-160.0, 20.0), (-70.0, 70.0), (-60.0, 70.0))
    np.testing.assert_allclose(
        femur.end_site, np.array([0.34202, -0.939693, 0]) / np.linalg.norm([0.34202, -0.939693, 0]) * 7.1578
    )
    assert skel.joints[skel.index("lclavicle")].channels == ("Yrotation", "Zrotation")  # dof subset
    assert skel.joints[skel.index("lhipjoint")].channels == ()
    tibia = skel.joints[skel.index("ltibia")]
    assert skel.joints[tibia.parent].name == "lfemur"
    np.testing.assert_allclose(tibia.offset, femur.end_site)  # a bone starts at its parent's end


@needs_data
def test_cmu_amc_reads_fast_and_equals_reference(cmu):
    assert cmu.values.shape == (2751, 62)
    assert cmu.fps == 120.0
    ref = parse_amc_reference((CMU / "01_01.amc").read_text(), cmu.skeleton)
    assert np.array_equal(ref.values, cmu.values)
    # first frame, by hand from the file
    np.testing.assert_array_equal(
        cmu.joint_values("root")[0], [9.37216, 17.8693, -17.3198, -2.01677, -7.59696, -3.23164]
    )
    np.testing.assert_array_equal(cmu.joint_values("lradius")[0], [136.231])


@needs_data
def test_default_asf_is_the_single_one_beside_the_amc(tmp_path):
    assert find_asf(CMU / "01_01.amc") == CMU / "01.asf"
    (tmp_path / "a.amc").write_text(":FULLY-SPECIFIED\n")
    with pytest.raises(MissingInputError, match="--asf"):
        find_asf(tmp_path / "a.amc")
    (tmp_path / "x.asf").write_text("")
    (tmp_path / "y.asf").write_text("")
    with pytest.raises(InputError, match="choose one with --asf"):
        find_asf(tmp_path / "a.amc")


@needs_data
def test_batched_fk_equals_reference_on_cmu(cmu):
    m = cmu.frames(100, 110)
    np.testing.assert_allclose(
        forward_kinematics(m.skeleton, m.values),
        forward_kinematics_reference(m.skeleton, m.values),
        atol=1e-12,
    )


SYNTHETIC_ASF = """# a hand-made ASF exercising the rarer features
:version 1.10
:name synth
:units
  mass 2.0
  length 1.0
  angle rad
:documentation
  two bones
:root
   order RZ RY RX TX TY TZ
   axis ZYX
   position 1 2 3
   orientation 0 0 0
:bonedata
  begin
     id 1
     name a
     direction 0 1 0
     length 10
     axis 0 0 1.5707963267948966 XYZ
     dof rx rz tx l
     limits (-1 1)
            (-inf inf)
            (-5 5) (0 2)
  end
  begin
     id 2
     name b
     direction 1, 0, 0
     length 4
     axis 0 0 0 ZYX
     dof ry
  end
:hierarchy
  begin
    root a
    a b
  end
"""


def test_rarer_features_radians_length_dof_translation_root_order():
    skel = parse_asf(SYNTHETIC_ASF.replace("\n", "\r\n"))
    assert skel.scale == pytest.approx(0.0254)  # length 1.0: inches
    root, a, b = skel.joints
    assert root.channels == ("Zrotation", "Yrotation", "Xrotation", "Xposition", "Yposition", "Zposition")
    assert a.channels == ("Xrotation", "Zrotation", "Xposition", "length")
    assert a.axis[2] == pytest.approx(90.0)  # radians converted to degrees
    assert a.limits[0] == pytest.approx((-180 / np.pi, 180 / np.pi)) and a.limits[1] == (-np.inf, np.inf)
    amc = (":FULLY-SPECIFIED\n:RADIANS\n1\nroot 0 0 0 0 0 0\na 0 0 0 0\nb 0\n"
           "2\nroot 0.5 0 0 1 1 1\na 0.1 0.2 3 2\nb 0.3\n")
    m = parse_amc(amc, skel)
    np.testing.assert_allclose(m.values[1, :3], np.degrees([0.5, 0, 0]))
    np.testing.assert_allclose(m.values[1, 6:10], [np.degrees(0.1), np.degrees(0.2), 3, 2])
    p = forward_kinematics(m.skeleton, m.values, world=False, end_sites=True)
    np.testing.assert_allclose(
        p[:, :3], forward_kinematics_reference(m.skeleton, m.values, world=False), atol=1e-12
    )
    # frame 0: root at position + t = (1, 2, 3); a starts there, b at a's end (0, 10, 0) further
    np.testing.assert_allclose(p[0, 0], [1, 2, 3])
    np.testing.assert_allclose(p[0, 2], [1, 12, 3])
    # frame 1: the root is turned, a slides by tx along its local x (= file y, axis rotated 90 about z)
    # and stretches by l = 2 (b moves 12 along the bone instead of 10)
    r = np.linalg.norm(p[1, 2] - p[1, 1])
    assert r == pytest.approx(12.0)
    # the same motion in degrees reads the same
    deg = amc.replace(":RADIANS", ":DEGREES")
    m2 = parse_amc(deg, skel)
    assert not np.allclose(m2.values, m.values)
    # writing it back keeps radians and the stretch
    back = parse_amc(format_amc(m), parse_asf(format_asf(m.skeleton)))
    np.testing.assert_allclose(back.values, m.values, atol=1e-4)
    np.testing.assert_allclose(motion_positions(back), motion_positions(m), atol=1e-6)


# ----------------------------------------------------------------------------------------- writing


def test_golden_files_match_the_writer():
    golden = _module(GOLDEN / "make_golden.py", "make_golden")
    m = to_asf_motion(golden.tiny_motion())
    assert format_asf(m.skeleton) == (GOLDEN / "tiny.asf").read_text()
    assert format_amc(m) == (GOLDEN / "tiny.amc").read_text()
    back = parse_amc(
        (GOLDEN / "tiny.amc").read_text(),
        parse_asf((GOLDEN / "tiny.asf").read_text()),
        frame_time=m.frame_time,
    )
    tiny = golden.tiny_motion()
    p = motion_positions(back)
    idx = [0] + [back.skeleton.index(n) for n in tiny.skeleton.names[1:]]
    np.testing.assert_allclose(p[:, idx], motion_positions(tiny), atol=1e-6)


@needs_data
def test_cmu_round_trip_channels_and_positions(cmu, tmp_path):
    m = cmu.frames(0, 400)
    write_asf_amc(tmp_path / "o.asf", tmp_path / "o.amc", m)
    back = read_amc(tmp_path / "o.amc", tmp_path / "o.asf")
    assert back.skeleton.names == m.skeleton.names
    np.testing.assert_allclose(back.values, m.values, atol=1e-6, rtol=0)
    np.testing.assert_allclose(motion_positions(back), motion_positions(m), atol=1e-6, rtol=0)
    asf = read_asf(tmp_path / "o.asf")
    for a, b in zip(asf.joints, m.skeleton.joints, strict=True):
        assert a.limits == b.limits and a.axis_order == b.axis_order
        np.testing.assert_allclose(a.axis, b.axis)
    text = (tmp_path / "o.asf").read_text()
    assert "direction 0.34202 -0.939693 0" in text and "length 0.45" in text  # the file's own numbers
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o.amc", "o.asf"]


@needs_data
def test_asf_to_bvh_and_back_keeps_positions(cmu):
    m = cmu.frames(0, 300)
    bvh = parse_bvh(format_bvh(m))  # centimetres, ZXY re-derived from C M C^-1
    np.testing.assert_allclose(motion_positions(bvh), motion_positions(m), atol=1e-6)
    again = to_asf_motion(bvh)
    idx = [0] + [again.skeleton.index(n) for n in bvh.skeleton.names[1:]]
    np.testing.assert_allclose(motion_positions(again)[:, idx], motion_positions(m), atol=1e-6)


@needs_data
def test_asf_amc_agrees_with_the_cmu_bvh_conversion():
    """Held figures of scripts/compare_asf_bvh.py (numbers in its docstring / the report)."""
    compare = _module(REPO / "scripts" / "compare_asf_bvh.py", "compare_asf_bvh").compare
    r = compare(CMU)
    assert r["frames"] == 2751 and r["joints"] == 31
    # as read (units matched, axes mapped, T-pose frame dropped): legs, pelvis and spine agree exactly
    for n in ("Hips", "LeftUpLeg", "LeftFoot", "RightToeBase", "Spine1"):
        assert r["per_joint"][n]["max_mm"] < 0.05, n
    # the BVH attaches neck and shoulders at the thorax head: everything above is off by its length
    for n in ("Neck", "Head", "LeftArm", "RightHand"):
        assert r["per_joint"][n]["mean_mm"] == pytest.approx(r["dropped_segments_mm"]["thorax"], abs=0.05), n
    assert r["mean_mm"] < 62.5
    assert r["similarity_fit_mean_mm"] < 46.5  # measured 45.4 mm
    # with the BVH's hierarchy given to the ASF skeleton, only the BVH's 4-decimal rounding remains
    assert r["same_hierarchy_max_mm"] < 0.01  # measured 0.0052 mm


# --------------------------------------------------------------------------------------- bad input

TINY_ASF = (GOLDEN / "tiny.asf").read_text()
TINY_AMC = (GOLDEN / "tiny.amc").read_text()


@pytest.mark.parametrize(
    ("kind", "line", "phrase"),
    [
        ("unknown_bone", 6, "bone 'Tail': the ASF"),
        ("count", 6, "expected 3 values (its dofs), found 2"),
        ("token", 5, "expected a number for value 2, found 'x'"),
        ("nan", 7, "expected a finite number"),
        ("missing_bone", 4, "has no values for bone 'LeftLeg'"),
        ("truncated", 14, "has no values for bone"),
    ],
)
def test_bad_amc_names_file_line_and_expectation(kind, line, phrase, tmp_path):
    lines = TINY_AMC.split("\n")
    if kind == "unknown_bone":
        lines[5] = "Tail 0 0 0"
    elif kind == "count":
        lines[5] = "Spine 0 0"
    elif kind == "token":
        lines[4] = "root 1 x 0 0 0 0"
    elif kind == "nan":
        lines[6] = "Head nan 0 0"
    elif kind == "missing_bone":
        del lines[7]
    elif kind == "truncated":
        lines = lines[:16]
    (tmp_path / "t.asf").write_text(TINY_ASF)
    path = tmp_path / "t.amc"
    path.write_text("\n".join(lines))
    with pytest.raises(InputError) as info:
        read_amc(path)
    err = info.value
    assert err.path == str(path) and err.line == line, str(err)
    assert phrase in str(err)
    if kind == "unknown_bone":
        assert str(tmp_path / "t.asf") in str(err)


@pytest.mark.parametrize(
    ("edit", "phrase"),
    [
        (lambda t: t[: t.index(":hierarchy")], "no :hierarchy section"),
        (lambda t: t.replace("length 10\n", "length ten\n", 1), "expected a number for length"),
        (lambda t: t.replace("    Spine Head\n", "    Spine Neck\n"), "names bone 'Neck'"),
        (lambda t: t.replace("angle deg", "angle grad"), "expected 'angle deg' or 'angle rad'"),
        (lambda t: t.replace("  end\n:hierarchy", ":hierarchy"), "has no 'end'"),
        (lambda t: t.replace("dof ry rx rz", "dof ry rx rq"), "expected dofs from"),
    ],
)
def test_bad_asf_names_file_line_and_expectation(edit, phrase, tmp_path):
    path = tmp_path / "bad.asf"
    path.write_text(edit(TINY_ASF))
    with pytest.raises(InputError) as info:
        read_asf(path)
    assert info.value.path == str(path) and info.value.line is not None
    assert phrase in str(info.value)


def test_write_failure_leaves_nothing_behind(tmp_path):
    golden = _module(GOLDEN / "make_golden.py", "make_golden")
    m = golden.tiny_motion()
    bad = type(m)(m.skeleton.replace(meta={"format": "x"}), m.values, m.frame_time)
    out = tmp_path / "sub"
    out.mkdir()
    (out / "o.amc").mkdir()  # the AMC cannot be written: a folder is in the way
    with pytest.raises(OSError):
        write_asf_amc(out / "o.asf", out / "o.amc", bad)
    assert sorted(p.name for p in out.iterdir()) == ["o.amc"]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_fuzz_readers_raise_only_input_errors(data):
    which = data.draw(st.sampled_from(["asf", "amc"]))
    text = TINY_ASF if which == "asf" else TINY_AMC
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, max(len(text) - 1, 0)))
        op = data.draw(st.sampled_from(["delete", "insert", "cut"]))
        if op == "delete":
            text = text[:i] + text[i + data.draw(st.integers(1, 15)) :]
        elif op == "insert":
            text = (
                text[:i]
                + data.draw(st.text(alphabet=" \n()#:-.0123456789naibegndroot", max_size=6))
                + text[i:]
            )
        else:
            text = text[:i]
    try:
        if which == "asf":
            skel = parse_asf(text)
            forward_kinematics(skel, np.zeros((1, skel.num_channels)))
        else:
            m = parse_amc(text, parse_asf(TINY_ASF))
            assert np.all(np.isfinite(m.values))
    except InputError:
        pass


def test_amc_states_its_rate_and_the_reader_reads_it(tmp_path):
    """Issue #17: our 30 fps AMC played at 120 fps. The writer states the rate (``# ... fps 30``, a comment
    every reader skips), the reader takes it; other tools' ``:SAMPLES-PER-SECOND`` too; CMU: 120."""
    from pipeline.io.asf_amc import stated_frame_time

    golden = _module(GOLDEN / "make_golden.py", "make_golden")
    m = to_asf_motion(golden.tiny_motion())
    m = type(m)(m.skeleton, m.values, 1.0 / 30.0)
    write_asf_amc(tmp_path / "t.asf", tmp_path / "t.amc", m)
    assert (tmp_path / "t.amc").read_text().splitlines()[0].endswith(", fps 30")
    assert read_amc(tmp_path / "t.amc", tmp_path / "t.asf").fps == pytest.approx(30.0)
    assert read_amc(tmp_path / "t.amc", tmp_path / "t.asf", frame_time=0.01).fps == pytest.approx(100.0)
    other = ":FULLY-SPECIFIED\n:SAMPLES-PER-SECOND 60\n:DEGREES\n1\n"
    assert stated_frame_time(other) == pytest.approx(1 / 60)
    assert stated_frame_time(":FULLY-SPECIFIED\n:DEGREES\n1\nroot 0 0 0\n# fps 30\n") is None  # header only
    body = (tmp_path / "t.amc").read_text().replace(", fps 30\n", "\n")
    assert parse_amc(body, m.skeleton).fps == pytest.approx(120.0)
