"""Other tools' captures in (issue #17): FreeMoCap recordings, caliscope fisheye cameras, EasyMocap
without sizes, Qualisys marker cameras, explicit units. Fixtures are written here as those tools write
them; the real files of ``../shared/data/capture`` are edited where a tool's own file exists."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import tomli_w
from calibration_helpers import write_easymocap

from pipeline.camera.calibration import read_calibration
from pipeline.camera.importers import (
    detect_format,
    freemocap_videos,
    load_calibration,
    read_caliscope,
    read_qualisys,
)
from pipeline.camera.model import Camera
from pipeline.core.errors import InputError

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "capture"
QCA = DATA / "pose2sim_demo" / "calibration" / "Calib.qca.txt"
CALISCOPE = DATA / "caliscope_4cam" / "camera_array.toml"
needs_data = pytest.mark.skipif(not QCA.exists() or not CALISCOPE.exists(), reason="shared data not present")


def _ring(n: int = 3, size=(640, 480)) -> list[Camera]:
    cams = []
    for i in range(n):
        a = 2 * np.pi * i / n
        cam = Camera.look_at(
            eye=(3 * np.cos(a), 3 * np.sin(a), 1.5), target=(0, 0, 1), size=size, name=f"cam_{i}"
        )
        cams.append(dataclasses.replace(cam, dist=[-0.1, 0.02, 0.0, 0.0, 0.0]))
    return cams


def _anipose_toml_in_mm(cams: list[Camera]) -> str:
    """A calibration as anipose's ``CameraGroup.dump`` writes it (the ``toml`` package's layout, trailing
    commas), with the board's unit, millimetres, in the translations: what FreeMoCap records."""

    def arr(values) -> str:
        return "[ " + " ".join(f"{v!r}," for v in values) + "]"

    lines = []
    for cam in cams:
        lines += [
            f"[{cam.name}]",
            f'name = "{cam.name}"',
            f"size = {arr(list(cam.size))}",
            "matrix = [ " + " ".join(arr(row.tolist()) + "," for row in cam.K) + "]",
            f"distortions = {arr(cam.dist.tolist())}",
            f"rotation = {arr(cam.rodrigues.tolist())}",
            f"translation = {arr((cam.t * 1000.0).tolist())}",
            "",
        ]
    lines += ["[metadata]", "adjusted = false", "error = 0.41", ""]
    return "\n".join(lines)


def _write_video(path: Path, size, frames: int = 3) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, size)
    for i in range(frames):
        writer.write(np.full((size[1], size[0], 3), 40 * i, np.uint8))
    writer.release()


@pytest.fixture
def freemocap_recording(tmp_path):
    cams = _ring(3)
    rec = tmp_path / "recording_15_30_00_gmt-5"
    (rec / "synchronized_videos").mkdir(parents=True)
    (rec / "recording_15_30_00_gmt-5_camera_calibration.toml").write_text(_anipose_toml_in_mm(cams))
    for i in (2, 0, 1):  # written out of order: matched by number, not by listing order
        _write_video(rec / "synchronized_videos" / f"Camera_{i:03d}_synchronized.mp4", (640, 480))
    return rec, cams


def test_freemocap_recording_folder_reads_in_metres(freemocap_recording):
    rec, cams = freemocap_recording
    assert detect_format(rec) == "freemocap"
    calib = load_calibration(rec)
    assert calib.names == [c.name for c in cams]
    assert calib.metadata["source"] == "freemocap"
    for ours, ref in zip(calib, cams, strict=True):
        np.testing.assert_allclose(ours.t, ref.t, atol=1e-12)  # mm -> m
        np.testing.assert_allclose(ours.center, ref.center, atol=1e-9)
    videos = freemocap_videos(rec, calib)
    assert {k: v.name for k, v in videos.items()} == {
        f"cam_{i}": f"Camera_{i:03d}_synchronized.mp4" for i in range(3)
    }


def test_freemocap_video_count_mismatch_is_refused(freemocap_recording):
    rec, _ = freemocap_recording
    (rec / "synchronized_videos" / "Camera_002_synchronized.mp4").unlink()
    with pytest.raises(InputError, match="2 videos for 3 calibrated cameras"):
        freemocap_videos(rec, load_calibration(rec))


def test_calibration_convert_freemocap_into_a_session(freemocap_recording, tmp_path):
    rec, cams = freemocap_recording
    session = tmp_path / "session"
    run = subprocess.run(
        [sys.executable, "-m", "pipeline", "-q", "calibration", "convert", str(rec), str(session)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    calib = read_calibration(session / "calibration.toml")
    assert calib.allclose(load_calibration(rec), atol=1e-9)
    linked = sorted(p.name for p in (session / "videos").iterdir())
    assert linked == ["cam_0.mp4", "cam_1.mp4", "cam_2.mp4"]
    from pipeline.io.session import Session

    opened = Session.open(session)
    assert opened.names == ["cam_0", "cam_1", "cam_2"] and opened.n_frames == 3


def test_explicit_units_override_and_millimetres_refused_for_every_format(tmp_path):
    cams = _ring(2)
    path = tmp_path / "calibration.toml"
    path.write_text(_anipose_toml_in_mm(cams))
    with pytest.raises(InputError, match="--units mm"):
        load_calibration(path)
    calib = load_calibration(path, units="mm")
    np.testing.assert_allclose(calib[1].t, cams[1].t, atol=1e-12)
    with pytest.raises(InputError, match="unknown units"):
        load_calibration(path, units="furlong")
    # caliscope in millimetres: the same check
    tables = {"cameras": {}}
    for i, cam in enumerate(cams):
        tables["cameras"][str(i)] = {
            "cam_id": i, "size": list(cam.size), "matrix": cam.K.tolist(), "distortions": cam.dist.tolist(),
            "rotation": cam.R.tolist(), "translation": (cam.t * 1000).tolist(),
        }  # fmt: skip
    cs = tmp_path / "camera_array.toml"
    cs.write_text(tomli_w.dumps(tables))
    with pytest.raises(InputError, match="look like mm"):
        load_calibration(cs)
    np.testing.assert_allclose(load_calibration(cs, units="mm")[1].t, cams[1].t, atol=1e-12)


def test_caliscope_fisheye_coefficients_are_k1_to_k4(tmp_path):
    cam = _ring(1)[0]
    k = [0.05, -0.01, 0.002, -0.0005]
    table = {
        "cam_id": 0, "rotation_count": 0, "error": 0.3, "exposure": -6, "grid_count": 20, "ignore": False,
        "size": [640, 480], "matrix": cam.K.tolist(), "distortions": k, "fisheye": True,
        "translation": cam.t.tolist(), "rotation": cam.R.tolist(), "verified_resolutions": [[640, 480]],
    }  # fmt: skip
    path = tmp_path / "camera_array.toml"
    path.write_text(tomli_w.dumps({"cameras": {"0": table}}))
    ours = read_caliscope(path)[0]
    assert ours.fisheye
    np.testing.assert_allclose(ours.dist, k + [0.0])
    # the projection is OpenCV's fisheye model with those coefficients
    pts = np.array([[0.3, -0.2, 1.2], [-0.5, 0.4, 0.8], [0.0, 0.1, 1.6]])
    rvec, _ = cv2.Rodrigues(cam.R)
    ref, _ = cv2.fisheye.projectPoints(pts.reshape(-1, 1, 3), rvec, cam.t, cam.K, np.array(k))
    np.testing.assert_allclose(ours.project(pts), ref.reshape(-1, 2), atol=1e-6)
    table["distortions"] = k + [0.0]  # 5 coefficients on a fisheye camera: not k1..k4
    path.write_text(tomli_w.dumps({"cameras": {"0": table}}))
    with pytest.raises(InputError, match=r"cameras\.0\.distortions"):
        read_caliscope(path)


def test_easymocap_sizes_come_from_the_frames_beside_the_files(tmp_path):
    cams = [dataclasses.replace(c, name=f"{i + 1:02d}") for i, c in enumerate(_ring(2, size=(320, 240)))]
    write_easymocap(tmp_path, cams, sizes=False)
    with pytest.raises(InputError, match=r"no image size for camera '01'"):
        load_calibration(tmp_path)
    _write_video(tmp_path / "videos" / "01.mp4", (320, 240))
    (tmp_path / "images" / "02").mkdir(parents=True)
    cv2.imwrite(str(tmp_path / "images" / "02" / "000000.jpg"), np.zeros((240, 320, 3), np.uint8))
    calib = load_calibration(tmp_path)
    assert [c.size for c in calib] == [(320, 240), (320, 240)]
    for ours, ref in zip(calib, cams, strict=True):
        assert ours.allclose(ref, atol=1e-12)


@needs_data
def test_qualisys_marker_only_cameras_are_left_out(tmp_path):
    text = QCA.read_text()
    # cam02 and cam04 as QTM writes marker cameras; cam01 as a Miqus Video
    text = text.replace('model="none" point-count="999999999" serial="cam02"',
                        'model="Miqus M3" point-count="999999999" serial="cam02"')  # fmt: skip
    text = text.replace('model="none" point-count="999999999" serial="cam04"',
                        'model="Arqus A12" point-count="999999999" serial="cam04"')  # fmt: skip
    text = text.replace('model="none" point-count="999999999" serial="cam01"',
                        'model="Miqus Video" point-count="999999999" serial="cam01"')  # fmt: skip
    path = tmp_path / "Calib.qca.txt"
    path.write_text(text)
    assert read_qualisys(path).names == ["cam01", "cam03"]
    assert read_qualisys(path, include_marker_cameras=True).names == ["cam01", "cam02", "cam03", "cam04"]
    path.write_text(
        text.replace('model="none"', 'model="Miqus M5"').replace('model="Miqus Video"', 'model="Oqus 7+"')
    )
    with pytest.raises(InputError, match="no video cameras: 4 marker-only cameras"):
        read_qualisys(path)


# ---------------------------------------------------------------------- world alignment


@pytest.fixture(scope="module")
def walk_session(tmp_path_factory):
    """A 12-frame raster session of the demo walk (capsule body), world Z up with the floor at 0."""
    from pipeline.demo import DEMO_CLIP
    from pipeline.io.bvh import read_bvh
    from pipeline.synth.cameras import RingRig
    from pipeline.synth.session import SynthConfig, make_session

    out = tmp_path_factory.mktemp("walk") / "session"
    make_session(
        read_bvh(DEMO_CLIP), out, config=SynthConfig(frames=12, rig=RingRig(size=(240, 180)), seed=2)
    )
    return out


def test_floor_frame_recovers_a_known_tilt():
    from pipeline.camera.align import floor_frame
    from pipeline.core.rotations import rotation_between

    rng = np.random.default_rng(0)
    feet = np.column_stack([rng.uniform(-1.5, 1.5, 40), rng.uniform(-1.5, 1.5, 40), rng.normal(0, 0.01, 40)])
    heads = feet + [0.0, 0.0, 1.75] + rng.normal(0, 0.03, (40, 3))
    tilt = rotation_between(np.array([0.0, 0.0, 1.0]), np.array([0.0, np.sin(0.2), np.cos(0.2)]))
    offset = np.array([0.3, -0.2, 0.9])
    frame = floor_frame(feet @ tilt.T + offset, heads @ tilt.T + offset)
    assert frame.method == "floor plane" and frame.n_points == 40
    assert abs(frame.tilt_deg - np.degrees(0.2)) < 1.0
    back = (feet @ tilt.T + offset) @ frame.A.T + frame.b
    assert np.abs(np.median(back[:, 2])) < 0.02
    with pytest.raises(InputError, match="only 2 frames"):
        floor_frame(feet[:2], heads[:2])
    from pipeline.camera.align import check_evidence

    check_evidence(frame, 40)  # clean: 40 of 40 frames, head-to-foot steady to ~3 cm
    with pytest.raises(InputError, match="12 of 40 frames usable"):
        check_evidence(floor_frame(feet[:12], heads[:12]), 40)
    wandering = heads + [0.0, 0.0, 0.0] + rng.normal(0, 0.15, (40, 3))  # shadows, another person
    with pytest.raises(InputError, match="not clean enough"):
        check_evidence(floor_frame(feet, wandering), 40)


def test_calibration_align_puts_a_tilted_world_back_on_its_floor(walk_session, tmp_path):
    import shutil

    from pipeline.camera.align import transform_calibration
    from pipeline.camera.calibration import write_calibration
    from pipeline.core.rotations import rotation_between

    session = tmp_path / "session"
    shutil.copytree(walk_session, session)
    true = read_calibration(session / "calibration.toml")
    # the same cameras in a world tilted by 12 degrees with the floor 0.8 m down: what another tool writes
    A = rotation_between(np.array([0.0, 0.0, 1.0]), np.array([np.sin(0.21), 0.0, np.cos(0.21)]))
    tilted = transform_calibration(true, A, np.array([0.1, 0.2, 0.8]))
    write_calibration(session / "calibration.toml", tilted)
    run = subprocess.run(
        [sys.executable, "-m", "pipeline", "-q", "calibration", "align", str(session)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    tilt = float(run.stdout.split("tilt ")[1].split(" deg")[0])
    assert 8.5 < tilt < 15.5, run.stdout  # 12 degrees put in
    aligned = read_calibration(session / "calibration.toml")
    assert read_calibration(session / "calibration.unaligned.toml").allclose(tilted, atol=1e-9)
    # silhouette extremes are not one point of the body in every view: measured here 1.3 deg of tilt
    # and 6 cm of floor left over (camera heights ~3 m from the performer: ~13 cm)
    for a, t in zip(aligned, true, strict=True):
        up_a, up_t = a.R @ [0.0, 0.0, 1.0], t.R @ [0.0, 0.0, 1.0]  # world up seen from the camera
        assert np.degrees(np.arccos(np.clip(up_a @ up_t, -1, 1))) < 3.0
        assert abs(a.center[2] - t.center[2]) < 0.2  # camera heights above the floor
    # the tilted world read as it was is 12 degrees and 0.8 m off
    assert max(abs(c.center[2] - t.center[2]) for c, t in zip(tilted, true, strict=True)) > 0.5
