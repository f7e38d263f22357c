"""Importers: real Qualisys (Pose2Sim demo) and caliscope files, EasyMocap files written by OpenCV."""

from __future__ import annotations

import csv
import dataclasses
import itertools
from collections import defaultdict

import cv2
import numpy as np
import pytest
import tomli_w
from calibration_helpers import write_easymocap
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shared_folder import SHARED_DATA, needs_shared

from pipeline.camera.calibration import Calibration, calibration_to_dict, read_calibration
from pipeline.camera.importers import (
    convert_calibration,
    detect_format,
    find_calibration_file,
    load_calibration,
    read_easymocap,
)
from pipeline.camera.model import Camera, triangulate
from pipeline.core.errors import InputError, MissingInputError

DATA = SHARED_DATA / "capture"
QCA = DATA / "pose2sim_demo" / "calibration" / "Calib.qca.txt"
CALISCOPE = DATA / "caliscope_4cam" / "camera_array.toml"

needs_data = needs_shared(
    "capture/pose2sim_demo/calibration/Calib.qca.txt", "capture/caliscope_4cam/camera_array.toml"
)


@needs_data
def test_pose2sim_demo_qualisys_cameras_look_at_the_capture_volume():
    calib = load_calibration(QCA)
    assert detect_format(QCA) == "qualisys"
    assert calib.names == ["cam01", "cam02", "cam03", "cam04"]
    for cam in calib:
        assert cam.size == (1088, 1920)  # portrait video window (fov_video 0..1087 x 0..1919)
        # the world origin (a force-plate corner) and a 1.8 m vertical above it are in view
        px, depth = cam.project_with_depth(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.8]]))
        assert np.all(depth > 1.5), f"{cam.name}: origin must be in front of the camera"
        assert np.all((px >= 0) & (px < cam.size)), f"{cam.name}: {px} outside {cam.size}"
        assert px[1, 1] < px[0, 1] - 300, f"{cam.name}: world up must point up in the image"
        # the principal point is near the image centre, focal length ~1680 px
        assert abs(cam.K[0, 2] - 544) < 40 and abs(cam.K[1, 2] - 960) < 40
        assert 1600 < cam.K[0, 0] < 1700
    centres = np.array([c.center for c in calib])
    np.testing.assert_allclose(centres[0], [1.4602323709212087, -1.9091590482454608, 1.8965058524092062])
    gaps = [np.linalg.norm(a - b) for a, b in itertools.combinations(centres, 2)]
    assert 2.0 < min(gaps) and max(gaps) < 10.0, gaps  # metres apart, not millimetres
    assert np.all((centres[:, 2] > 1.5) & (centres[:, 2] < 2.5))  # cameras about 2 m above the floor


@needs_data
def test_pose2sim_demo_floor_square_is_consistent_across_cameras():
    """Triangulate the projections of floor points back: a consistency check of all four cameras."""
    calib = load_calibration(QCA)
    floor = np.array([[x, y, 0.0] for x in (-1.0, 0.0, 1.0) for y in (-0.5, 0.0, 0.5)])
    px = np.stack([c.project(floor) for c in calib])
    np.testing.assert_allclose(triangulate(list(calib), px), floor, atol=1e-9)


@needs_data
def test_caliscope_real_file_and_reprojection_of_its_charuco_detections():
    calib = load_calibration(CALISCOPE)
    assert detect_format(CALISCOPE) == "caliscope"
    assert calib.names == ["cam_0", "cam_1", "cam_2", "cam_3"]
    assert all(c.size == (1280, 720) for c in calib)
    centres = np.array([c.center for c in calib])
    gaps = [np.linalg.norm(a - b) for a, b in itertools.combinations(centres, 2)]
    assert 0.3 < min(gaps) and max(gaps) < 5.0, gaps  # 0.49 to 1.66 m
    # caliscope's own detections: the same ChArUco corner seen by several cameras at once
    seen: dict[tuple[str, str], dict[int, tuple[float, float]]] = defaultdict(dict)
    board: dict[tuple[str, str], tuple[float, float]] = {}
    with open(DATA / "caliscope_4cam" / "charuco_videos" / "xy.csv", newline="") as handle:
        for row in csv.DictReader(handle):
            key = (row["sync_index"], row["keypoint_id"])
            seen[key][int(row["cam_id"])] = (float(row["img_loc_x"]), float(row["img_loc_y"]))
            board[key] = (float(row["obj_loc_x"]), float(row["obj_loc_y"]))
    keys = [k for k, v in seen.items() if len(v) >= 2]
    px = np.full((4, len(keys), 2), np.nan)
    for j, key in enumerate(keys):
        for cam_id, uv in seen[key].items():
            px[cam_id, j] = uv
    points = triangulate(list(calib), px)
    residual = np.stack([c.project(points) for c in calib]) - px
    rms = np.sqrt(np.nanmean(np.sum(residual**2, axis=-1)))
    assert len(keys) > 500
    assert rms < 1.0, rms  # reading rotation as camera -> world instead gives ~200 px
    # scale: corner-to-corner distances on the board (metres, 5.4 cm squares) are reproduced, in
    # every synchronised frame that sees ten corners or more (48 frames; frames in a fixed order,
    # not a set's, whose order changes with PYTHONHASHSEED). Measured: per-frame RMS 0.3-2.1 mm,
    # worst pair 0.8-6.6 mm, median worst pair 1.6 mm; a scale 2 % off fails both (3.6 and 4.8 mm).
    rms_mm, worst_mm = [], []
    for frame in sorted({k[0] for k in keys}, key=int):
        idx = [j for j, k in enumerate(keys) if k[0] == frame]
        if len(idx) < 10:
            continue
        obj = np.array([board[keys[j]] for j in idx])
        upper = np.triu_indices(len(idx), 1)
        d_board = np.linalg.norm(obj[:, None] - obj[None], axis=-1)[upper]
        d_tri = np.linalg.norm(points[idx][:, None] - points[idx][None], axis=-1)[upper]
        assert d_board.max() > 0.15
        rms_mm.append(1e3 * np.sqrt(np.mean((d_tri - d_board) ** 2)))
        worst_mm.append(1e3 * np.abs(d_tri - d_board).max())
    assert len(rms_mm) >= 40
    assert max(rms_mm) < 3.0, max(rms_mm)
    assert np.median(worst_mm) < 3.0 and max(worst_mm) < 10.0, (np.median(worst_mm), max(worst_mm))


def _easymocap_cameras() -> list[Camera]:
    cams = []
    for i, a in enumerate((0.0, 1.7, 3.5)):
        cam = Camera.look_at(
            eye=(3 * np.cos(a), 3 * np.sin(a), 1.4), target=(0, 0, 0.9), size=(1024, 768), name=f"{i + 1:02d}"
        )
        cams.append(dataclasses.replace(cam, dist=[-0.12, 0.03, 0.0004, -0.0007, 0.001]))
    return cams


def test_easymocap_written_by_cv2_filestorage(tmp_path):
    cams = _easymocap_cameras()
    write_easymocap(tmp_path, cams, rotations=True)
    assert detect_format(tmp_path / "intri.yml") == "easymocap"
    calib = load_calibration(tmp_path / "extri.yml")  # either file, or the folder
    assert calib.names == ["01", "02", "03"]
    for ours, ref in zip(calib, cams, strict=True):
        assert ours.allclose(ref, atol=1e-12)
    assert load_calibration(tmp_path).allclose(calib)


def test_easymocap_own_text_format_without_sizes(tmp_path):
    """The files as EasyMocap's FileStorage class writes them: CRLF, quoted names, %.8f data."""
    cams = _easymocap_cameras()

    def mat(key, value):
        value = np.atleast_2d(value)
        data = ", ".join(f"{v:.8f}" for v in value.reshape(-1))
        rows, cols = value.shape
        return [
            f"{key}: !!opencv-matrix",
            f"  rows: {rows}",
            f"  cols: {cols}",
            "  dt: d",
            f"  data: [{data}]",
        ]

    head = ["%YAML:1.0", "---", "names:"] + [f'  - "{c.name}"' for c in cams]
    intri, extri = list(head), list(head)
    for cam in cams:
        intri += mat(f"K_{cam.name}", cam.K) + mat(f"dist_{cam.name}", cam.dist[None])
        extri += mat(f"R_{cam.name}", cam.rodrigues[:, None]) + mat(f"Rot_{cam.name}", cam.R)
        extri += mat(f"T_{cam.name}", cam.t[:, None])
    (tmp_path / "intri.yml").write_bytes(("\r\n".join(intri) + "\r\n").encode())
    (tmp_path / "extri.yml").write_bytes(("\r\n".join(extri) + "\r\n").encode())
    with pytest.raises(InputError, match="sizes=") as info:
        read_easymocap(tmp_path / "intri.yml")
    assert info.value.field == "H_01"
    calib = read_easymocap(tmp_path / "intri.yml", sizes=(1024, 768))
    pts = np.array([[0.1, -0.2, 1.0], [0.3, 0.2, 1.5]])
    for ours, ref in zip(calib, cams, strict=True):
        np.testing.assert_allclose(ours.project(pts), ref.project(pts), atol=1e-5)  # 8 decimals in the file


def test_easymocap_missing_entry_is_named(tmp_path):
    fs = cv2.FileStorage(str(tmp_path / "intri.yml"), cv2.FILE_STORAGE_WRITE)
    fs.startWriteStruct("names", cv2.FileNode_SEQ)
    fs.write("", "A")
    fs.endWriteStruct()
    fs.write("K_A", np.eye(3))
    fs.release()
    (tmp_path / "extri.yml").write_text("%YAML:1.0\n---\nnames:\n  - A\n")
    with pytest.raises(InputError) as info:
        read_easymocap(tmp_path, sizes=(640, 480))
    assert info.value.field == "T_A" or info.value.field == "Rot_A"
    assert info.value.path.endswith("extri.yml")
    (tmp_path / "extri.yml").write_text("this: is: not yaml: [\n")
    with pytest.raises(InputError, match="OpenCV YAML"):
        read_easymocap(tmp_path, sizes=(640, 480))


@needs_data
def test_convert_qualisys_to_calibration_toml(tmp_path):
    out = tmp_path / "calibration.toml"
    calib = convert_calibration(QCA, out)
    back = read_calibration(out)
    assert back.allclose(calib, atol=1e-12)
    assert detect_format(out) == "anipose"
    assert find_calibration_file(tmp_path) == out
    # the Pose2Sim demo session folder finds its calibration in calibration/
    assert find_calibration_file(QCA.parent.parent) == QCA


def test_pose2sim_toml_is_detected(tmp_path):
    calib = Calibration(tuple(_easymocap_cameras()))
    path = tmp_path / "Calib_board.toml"
    tables = calibration_to_dict(calib)
    del tables["metadata"]["units"], tables["metadata"]["up_axis"]
    for key in ("cam_0", "cam_1", "cam_2"):
        tables[key]["distortions"] = tables[key]["distortions"][:4]  # Pose2Sim writes 4 coefficients
    path.write_text(tomli_w.dumps(tables))
    assert detect_format(path) == "pose2sim"
    back = load_calibration(path)
    assert back.metadata["source"] == "pose2sim"
    np.testing.assert_allclose(back[0].dist, [-0.12, 0.03, 0.0004, -0.0007, 0.0])


@needs_data
@pytest.mark.parametrize(
    ("edit", "message", "field"),
    [
        (
            lambda s: s.replace('focalLengthU="107599.671875" ', "", 1),
            "missing attribute",
            "camera cam01.intrinsic",
        ),
        (
            lambda s: s.replace('x="1460.2323709212087"', 'x="abc"', 1),
            "not a number",
            "camera cam01.transform.x",
        ),
        (lambda s: s.replace('r11="0.5536380477336265"', 'r11="0.9"', 1), "rotation", "camera cam01.R"),
        (lambda s: s.replace("</cameras>", "", 1), "not valid XML", None),
    ],
)
def test_bad_qualisys_file_names_camera_and_attribute(tmp_path, edit, message, field):
    path = tmp_path / "bad.qca.txt"
    path.write_text(edit(QCA.read_text()))
    with pytest.raises(InputError, match=message) as info:
        load_calibration(path)
    assert info.value.field == field
    assert info.value.path == str(path)


def test_unknown_and_missing_files(tmp_path):
    with pytest.raises(MissingInputError):
        load_calibration(tmp_path / "nothing.toml")
    with pytest.raises(MissingInputError):
        find_calibration_file(tmp_path)
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(InputError, match="unknown calibration format"):
        load_calibration(tmp_path / "notes.txt")
    (tmp_path / "camera_array.toml").write_text(
        "[cameras.0]\nsize = [1280, 720]\nmatrix = [[1,0,0],[0,1,0],[0,0,1]]\n"
    )
    with pytest.raises(InputError) as info:
        load_calibration(tmp_path / "camera_array.toml")
    assert info.value.field == "cameras.0.distortions"


@needs_data
@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    edits=st.lists(
        st.tuples(
            st.floats(0, 1), st.integers(0, 12), st.sampled_from(["", "<", ">", '"', "=", "nan", "x", "-"])
        ),
        min_size=1,
        max_size=4,
    )
)
def test_qualisys_reader_fuzz_raises_only_input_errors(tmp_path_factory, edits):
    text = QCA.read_text()
    for pos, cut, insert in edits:
        i = int(pos * len(text))
        text = text[:i] + insert + text[i + cut :]
    path = tmp_path_factory.mktemp("f") / "Calib.qca.txt"
    path.write_text(text)
    try:
        load_calibration(path)
    except InputError as exc:
        assert exc.path == str(path)
