"""anipose calibration.toml: round trip, compatibility with aniposelib / Pose2Sim files, clear errors."""

from __future__ import annotations

import dataclasses
import tomllib

import numpy as np
import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.camera.calibration import Calibration, read_calibration, write_calibration
from pipeline.camera.model import Camera
from pipeline.core.errors import InputError, MissingInputError


def make_calibration(n=3, seed=0) -> Calibration:
    rng = np.random.default_rng(seed)
    cams = []
    for i in range(n):
        a = 2 * np.pi * i / n + 0.3
        cam = Camera.look_at(
            eye=(4 * np.cos(a), 4 * np.sin(a), 1.5 + 0.1 * i),
            target=(0, 0, 1),
            size=(640, 480),
            name=f"cam_{i}",
        )
        K = cam.K + np.array([[rng.normal(), 0.7, rng.normal()], [0, rng.normal(), rng.normal()], [0, 0, 0]])
        cams.append(dataclasses.replace(cam, K=K, dist=rng.normal(scale=[0.1, 0.05, 0.001, 0.001, 0.01])))
    cams[-1] = dataclasses.replace(cams[-1], dist=[0.01, -0.002, 0.0003, 0.0, 0.0], fisheye=True, name="wide")
    return Calibration(tuple(cams), {"fps": 30.0, "error": 0.25})


def test_round_trip_to_1e12(tmp_path):
    calib = make_calibration()
    path = tmp_path / "calibration.toml"
    write_calibration(path, calib)
    back = read_calibration(path)
    assert back.names == ["cam_0", "cam_1", "wide"]
    assert back.fps == 30.0 and back.metadata["error"] == 0.25
    assert back.metadata["units"] == "m" and back.metadata["up_axis"] == "z"
    for a, b in zip(calib, back, strict=True):
        assert a.size == b.size and a.fisheye == b.fisheye
        np.testing.assert_array_equal(a.K, b.K)
        np.testing.assert_array_equal(a.dist, b.dist)
        np.testing.assert_array_equal(a.t, b.t)
        np.testing.assert_allclose(a.R, b.R, rtol=0, atol=1e-12)
    assert back.allclose(calib, atol=1e-12)
    # the file is the documented anipose layout
    data = tomllib.loads(path.read_text())
    assert list(data) == ["cam_0", "cam_1", "cam_2", "metadata"]
    assert set(data["cam_0"]) == {"name", "size", "matrix", "distortions", "rotation", "translation"}
    assert data["cam_2"]["fisheye"] is True
    assert data["cam_0"]["size"] == [640, 480]


def test_calibration_indexing():
    calib = make_calibration()
    assert calib["cam_1"] is calib[1]
    assert calib.index("wide") == 2
    with pytest.raises(InputError, match="no camera named"):
        calib["nope"]
    with pytest.raises(InputError, match="duplicate"):
        Calibration((calib[0], calib[0]))


ANIPOSELIB_FILE = """\
[cam_0]
name = "A"
size = [ 1920, 1080,]
matrix = [ [ 1400.0, 0.0, 960.0,], [ 0.0, 1400.0, 540.0,], [ 0.0, 0.0, 1.0,],]
distortions = [ -0.2, 0.05, 0.0, 0.0, 0.0,]
rotation = [ 0.0, 0.0, 0.0,]
translation = [ 0.0, 0.0, 0.0,]

[cam_1]
name = "B"
size = [ 1920, 1080,]
matrix = [ [ 1400.0, 0.0, 960.0,], [ 0.0, 1400.0, 540.0,], [ 0.0, 0.0, 1.0,],]
distortions = [ -0.2, 0.05, 0.0, 0.0, 0.0,]
rotation = [ 0.0, 1.5707963267948966, 0.0,]
translation = [ -2000.0, 0.0, 2000.0,]

[metadata]
adjusted = false
error = 0.0
"""


def test_reads_aniposelib_file_and_refuses_millimetres_with_the_fix(tmp_path):
    path = tmp_path / "calibration.toml"
    path.write_text(ANIPOSELIB_FILE)
    with pytest.raises(InputError, match=r"look like mm; read it with --units mm") as info:
        read_calibration(path)
    assert str(path) in str(info.value) and "no metadata.units" in str(info.value)
    # a wrong label does not make millimetres metres
    labelled = tmp_path / "labelled.toml"
    labelled.write_text(ANIPOSELIB_FILE + 'units = "m"\n')
    with pytest.raises(InputError, match="labelled units = 'm'"):
        read_calibration(labelled)
    mm = read_calibration(path, units="mm")
    assert mm.names == ["A", "B"]
    np.testing.assert_allclose(mm["B"].t, [-2.0, 0.0, 2.0])
    np.testing.assert_allclose(mm["B"].center, [2.0, 0.0, 2.0], atol=1e-12)
    assert mm.metadata["adjusted"] is False


def test_reads_pose2sim_style_toml(tmp_path):
    # Pose2Sim writes float sizes, 4 distortion coefficients and camera names as table keys
    path = tmp_path / "Calib_board.toml"
    path.write_text(
        '[cam01]\nname = "cam01"\nsize = [ 1088.0, 1920.0]\n'
        "matrix = [ [ 1681.2, 0.0, 533.0], [ 0.0, 1681.0, 948.1], [ 0.0, 0.0, 1.0]]\n"
        "distortions = [ -0.046, 0.14, 0.0006, 0.0007]\nrotation = [ 1.2, -0.3, 0.4]\n"
        "translation = [ 0.5, 1.5, 3.5]\nfisheye = false\n\n[metadata]\nadjusted = false\nerror = 0.0\n"
    )
    cam = read_calibration(path)["cam01"]
    assert cam.size == (1088, 1920)
    np.testing.assert_allclose(cam.dist, [-0.046, 0.14, 0.0006, 0.0007, 0.0])


def test_units_and_y_up_are_converted(tmp_path):
    calib = make_calibration(2)
    path = tmp_path / "c.toml"
    write_calibration(path, calib)
    text = path.read_text().replace('units = "m"', 'units = "cm"')
    path.write_text(text)
    cm = read_calibration(path)
    np.testing.assert_allclose(cm[0].t, calib[0].t / 100)
    # a Y-up file describing the same rig: world points map (x, y, z)_yup -> (x, -z, y)_zup
    A = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    yup = Calibration(tuple(dataclasses.replace(c, R=c.R @ A) for c in calib))
    write_calibration(path, yup)
    path.write_text(path.read_text().replace('up_axis = "z"', 'up_axis = "y"'))
    back = read_calibration(path)
    pts_zup = np.array([[0.1, 0.2, 1.0], [-0.3, 0.4, 1.5]])
    np.testing.assert_allclose(back[0].project(pts_zup), calib[0].project(pts_zup), atol=1e-9)


def _set(key, value):
    def edit(tables):
        table, name = key.split(".")
        tables[table][name] = value
    return edit


def _drop(key):
    def edit(tables):
        table, name = key.split(".")
        del tables[table][name]
    return edit


@pytest.mark.parametrize(
    ("edit", "field", "message"),
    [
        (_drop("cam_0.matrix"), "cam_0.matrix", "missing camera matrix"),
        (_set("cam_0.matrix", [[[1.0, 0.0, 320.0]], [[0.0, 1.0, 240.0]], [[0.0, 0.0, 1.0]]]), "cam_0.matrix",
         "shape"),
        (_set("cam_0.translation", [float("nan"), 0.0, 0.0, 4.0]), "cam_0.translation", "shape"),
        (_set("cam_0.size", [float("nan"), 480]), "cam_0.size", "NaN"),
        (_set("cam_0.size", [640.5, 480]), "cam_0.size", "integers"),
        (_set("cam_0.rotation", [1.0, 0.0, 0.0, 0.0]), "cam_0.rotation", "shape"),
        (_set("cam_0.distortions", ["a", 0.0, 0.0, 0.0, 0.0]), "cam_0.distortions", "numbers"),
        (_set("metadata.units", "furlong"), "metadata.units", "unknown units"),
        (_drop("cam_0.rotation"), "cam_0.rotation", "missing"),
        (_set("cam_0.matrix", [[float("nan"), 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]]),
         "cam_0.matrix", "NaN"),
    ],
)  # fmt: skip
def test_bad_files_name_file_and_field(tmp_path, edit, field, message):
    path = tmp_path / "calibration.toml"
    write_calibration(path, make_calibration(2))
    tables = tomllib.loads(path.read_text())
    edit(tables)
    path.write_text(tomli_w.dumps(tables))
    with pytest.raises(InputError) as info:
        read_calibration(path)
    assert info.value.field == field
    assert info.value.path == str(path)
    assert message in str(info.value)


def test_bad_toml(tmp_path):
    path = tmp_path / "calibration.toml"
    path.write_text("[cam_0\nname = 1\n")
    with pytest.raises(InputError, match="not valid TOML") as info:
        read_calibration(path)
    assert info.value.line == 1
    with pytest.raises(MissingInputError):
        read_calibration(tmp_path / "absent.toml")


def test_write_is_atomic(tmp_path):
    path = tmp_path / "calibration.toml"
    write_calibration(path, make_calibration(2))
    before = path.read_text()
    bad = Calibration(make_calibration(2).cameras, {"thing": object()})
    with pytest.raises(InputError, match="metadata.thing"):
        write_calibration(path, bad)
    assert path.read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["calibration.toml"]


# ---------------------------------------------------------------------- fuzzing

_VALID = None


def _valid_text(tmp_path_factory) -> str:
    global _VALID
    if _VALID is None:
        path = tmp_path_factory.mktemp("fuzz") / "calibration.toml"
        write_calibration(path, make_calibration(2))
        _VALID = path.read_text()
    return _VALID


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    edits=st.lists(
        st.tuples(
            st.floats(0, 1),
            st.integers(0, 12),
            st.sampled_from(["", "[", "]", "=", ",", "nan", '"', "\n", "x", "-1"]),
        ),
        min_size=1,
        max_size=4,
    )
)
def test_reader_fuzz_raises_only_input_errors(tmp_path_factory, edits):
    text = _valid_text(tmp_path_factory)
    for pos, cut, insert in edits:
        i = int(pos * len(text))
        text = text[:i] + insert + text[i + cut :]
    path = tmp_path_factory.mktemp("f") / "calibration.toml"
    path.write_text(text)
    try:
        read_calibration(path)
    except InputError as exc:
        assert exc.path == str(path)


def test_nested_metadata_is_written_and_read_back(tmp_path):
    # the hand-written writer raised on nested metadata; tomli-w writes it as sub-tables
    meta = {"fps": 60.0, "source": "freemocap", "board": {"rows": 5, "square_m": 0.054, "dict": "4X4_1000"}}
    calib = Calibration(make_calibration(2).cameras, meta)
    path = tmp_path / "calibration.toml"
    write_calibration(path, calib)
    back = read_calibration(path)
    assert back.metadata["board"] == meta["board"]
    assert back.allclose(calib, atol=1e-12)
