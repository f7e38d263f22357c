"""Capture sessions: synthetic frame folders and mp4 videos, the real Pose2Sim and caliscope videos."""

from __future__ import annotations

import logging
from pathlib import Path

import cv2
import numpy as np
import pytest
from shared_folder import SHARED_DATA, needs_shared

from pipeline.camera.calibration import Calibration, write_calibration
from pipeline.camera.model import Camera
from pipeline.core.errors import InputError, MissingInputError
from pipeline.io.session import Session, estimate_background

DATA = SHARED_DATA / "capture"
POSE2SIM = DATA / "pose2sim_demo"
CALISCOPE = DATA / "caliscope_4cam"
needs_data = needs_shared("capture/pose2sim_demo", "capture/caliscope_4cam")

W, H = 64, 48


def rig(n=3, size=(W, H)) -> Calibration:
    cams = [
        Camera.look_at(eye=(3 * np.cos(a), 3 * np.sin(a), 1.5), target=(0, 0, 1), size=size, name=f"cam_{i}")
        for i, a in enumerate(np.linspace(0, 2 * np.pi, n, endpoint=False))
    ]
    return Calibration(tuple(cams), {"fps": 25.0})


def synthetic_frame(cam: int, index: int, size=(W, H)) -> np.ndarray:
    """RGB frame: a grey background with a red block whose position encodes the frame, green = camera."""
    w, h = size
    img = np.full((h, w, 3), 90, np.uint8)
    x = 4 + 3 * index
    img[10:26, x : x + 12] = (230, 30, 20)
    img[:4, :4] = (0, 40 * (cam + 1), 0)
    return img


def write_png_session(root: Path, n_frames=6, calib=None, sizes=None) -> Calibration:
    calib = calib or rig()
    write_calibration(root / "calibration.toml", calib)
    for c, cam in enumerate(calib):
        folder = root / cam.name
        folder.mkdir(parents=True)
        for i in range(n_frames):
            img = synthetic_frame(c, i, sizes[c] if sizes else cam.size)
            cv2.imwrite(str(folder / f"{i:06d}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    return calib


def write_mp4(path: Path, cam: int, n_frames: int, size=(W, H), fps=25.0) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
    assert writer.isOpened()
    for i in range(n_frames):
        writer.write(cv2.cvtColor(synthetic_frame(cam, i, size), cv2.COLOR_RGB2BGR))
    writer.release()


def test_png_folders(tmp_path):
    write_png_session(tmp_path)
    with Session.open(tmp_path) as s:
        assert s.names == ["cam_0", "cam_1", "cam_2"] and s.n_cameras == 3
        assert s.n_frames == len(s) == 6 and s.fps == 25.0
        assert [src.kind for src in s.sources] == ["images"] * 3
        frame = s.frame(1, 4)
        assert frame.shape == (H, W, 3) and frame.dtype == np.uint8
        np.testing.assert_array_equal(frame, synthetic_frame(1, 4))  # PNG is lossless: exact, and RGB order
        assert s.frame("cam_1", 4) is frame  # cached
        assert not frame.flags.writeable
        frames = s.frames(2)
        assert len(frames) == 3
        for c, f in enumerate(frames):
            np.testing.assert_array_equal(f, synthetic_frame(c, 2))
        assert s.background(0) is None and s.gt_path is None
        with pytest.raises(InputError, match="out of range"):
            s.frame(0, 6)
        with pytest.raises(InputError, match="no camera named"):
            s.frame("cam_9", 0)


def test_lru_cache_is_bounded(tmp_path):
    write_png_session(tmp_path, n_frames=6)
    s = Session.open(tmp_path, cache_frames=4)
    for i in range(6):
        s.frames(i)
    assert len(s._cache) == 4
    assert (2, 5) in s._cache and (0, 0) not in s._cache


def test_mp4_videos_random_access_matches_sequential(tmp_path):
    calib = rig(2)
    write_calibration(tmp_path / "calibration.toml", calib)
    for c, cam in enumerate(calib):
        write_mp4(tmp_path / "videos" / f"{cam.name}.mp4", c, 12)
    s = Session.open(tmp_path, cache_frames=0)
    assert [src.kind for src in s.sources] == ["video", "video"] and s.n_frames == 12
    sequential = [s.frame(1, i).copy() for i in range(12)]
    for i in (9, 3, 3, 11, 0, 7, 8):  # backwards, repeated, forwards
        np.testing.assert_array_equal(s.frame(1, i), sequential[i])
    # lossy, but the content is the synthetic frame
    for i in (0, 5, 11):
        err = np.abs(sequential[i].astype(int) - synthetic_frame(1, i)).mean()
        assert err < 6, err
        red = sequential[i][..., 0] > 160
        assert abs(np.argwhere(red)[:, 1].mean() - (4 + 3 * i + 5.5)) < 1.0
    s.close()


def test_videos_mapping_and_loose_names(tmp_path):
    calib = rig(2)
    write_calibration(tmp_path / "calibration.toml", calib)
    write_mp4(tmp_path / "takes" / "front.mp4", 0, 5)
    write_mp4(tmp_path / "videos" / "cam_1_take2.mp4", 1, 5)  # Pose2Sim-style name
    s = Session.open(tmp_path, videos={"cam_0": "takes/front.mp4"})
    assert s.sources[0].path == tmp_path / "takes" / "front.mp4"
    assert s.sources[1].path.name == "cam_1_take2.mp4"
    with pytest.raises(InputError, match="not in the calibration"):
        Session.open(tmp_path, videos={"side": "takes/front.mp4"})


def test_missing_camera_is_named(tmp_path):
    write_png_session(tmp_path, calib=rig(2))
    write_calibration(tmp_path / "calibration.toml", rig(3))
    with pytest.raises(InputError, match="camera cam_2: no frames") as info:
        Session.open(tmp_path)
    assert info.value.field == "cam_2"


def test_extra_frame_folders_are_reported(tmp_path, caplog):
    write_png_session(tmp_path, calib=rig(3))
    write_calibration(tmp_path / "calibration.toml", rig(2))
    with caplog.at_level(logging.WARNING):
        s = Session.open(tmp_path)
    assert s.n_cameras == 2
    assert "match no calibrated camera (cam_2)" in caplog.text


def test_mismatched_size_names_camera_and_both_sizes(tmp_path):
    write_png_session(tmp_path, sizes=[(W, H), (W - 4, H), (W, H)])
    with pytest.raises(InputError) as info:
        Session.open(tmp_path)
    assert "camera cam_1: frames are 60x48 but the calibration says 64x48" in str(info.value)
    assert info.value.path == str(tmp_path / "cam_1")
    s = Session.open(tmp_path, allow_crop=4)  # codec-padding tolerance
    assert s.cameras[1].size == (W - 4, H) and s.frame(1, 0).shape == (H, W - 4, 3)
    np.testing.assert_array_equal(s.cameras[1].K, s.file_calibration[1].K)
    assert s.calibration[1] is s.cameras[1] and s.file_calibration[1].size == (W, H)


def test_half_resolution_frames_with_allow_rescale(tmp_path):
    calib = rig(2, size=(2 * W, 2 * H))
    write_png_session(tmp_path, calib=calib, sizes=[(W, H), (W, H)])
    with pytest.raises(InputError, match="frames are 64x48 but the calibration says 128x96"):
        Session.open(tmp_path)
    s = Session.open(tmp_path, allow_rescale=True)
    assert s.cameras[0].allclose(calib[0].scaled(0.5))


def test_frame_counts_differ_is_refused_naming_the_missing_frame(tmp_path):
    # issue #19: uneven image folders would shift one camera's frames against the others
    write_png_session(tmp_path, n_frames=6)
    (tmp_path / "cam_2" / "000005.png").unlink()
    (tmp_path / "cam_2" / "000004.png").unlink()
    with pytest.raises(InputError, match="camera cam_2 has 4 frames") as info:
        Session.open(tmp_path)
    assert info.value.path == str(tmp_path / "cam_2" / "000004.png")


def test_corrupt_video_and_image_name_the_file(tmp_path):
    calib = rig(1)
    write_calibration(tmp_path / "calibration.toml", calib)
    bad = tmp_path / "videos" / "cam_0.mp4"
    bad.parent.mkdir()
    bad.write_bytes(b"\x00\x00\x00\x18ftypmp42" + bytes(range(256)) * 40)
    with pytest.raises(InputError) as info:
        Session.open(tmp_path)
    assert info.value.path == str(bad)
    bad.unlink()
    write_png_session(tmp_path / "s2", n_frames=3, calib=calib)
    (tmp_path / "s2" / "cam_0" / "000001.png").write_bytes(b"not a png")
    s = Session.open(tmp_path / "s2")
    with pytest.raises(InputError, match="cannot read image") as info:
        s.frame(0, 1)
    assert info.value.path.endswith("000001.png")


def test_missing_session_and_calibration(tmp_path):
    with pytest.raises(MissingInputError):
        Session.open(tmp_path / "absent")
    with pytest.raises(MissingInputError, match="no calibration file"):
        Session.open(tmp_path)


def test_background_plates_and_ground_truth(tmp_path):
    calib = write_png_session(tmp_path, n_frames=9)
    (tmp_path / "background").mkdir()
    plate = np.full((H, W, 3), 90, np.uint8)
    cv2.imwrite(str(tmp_path / "background" / "cam_0.png"), plate)
    (tmp_path / "gt").mkdir()
    (tmp_path / "gt" / "joints.csv").write_text("frame,joint,x,y,z\n0,Hips,0,0,1\n")
    s = Session.open(tmp_path)
    np.testing.assert_array_equal(s.background("cam_0"), plate)
    assert s.background(1) is None
    assert s.gt_path == tmp_path / "gt" / "joints.csv"
    # temporal median: the moving block vanishes, the static corner mark stays
    est = estimate_background(s, 1, n_samples=9)
    expected = synthetic_frame(1, 0)
    expected[10:26] = 90
    np.testing.assert_array_equal(est, expected)
    calls = []
    estimate_background(s, 0, n_samples=5, progress=lambda d, t, m: calls.append((d, t)))
    assert calls[-1] == (5, 5)
    cv2.imwrite(str(tmp_path / "background" / "cam_2.png"), np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(InputError, match="background is 10x10"):
        Session.open(tmp_path).background(2)
    assert len(calib) == 3


@needs_data
def test_pose2sim_demo_session(caplog):
    """The real capture: Qualisys calibration found in calibration/, H.264 and VP9 (cam02) mp4 files."""
    with pytest.raises(
        InputError, match="camera cam01: frames are 1080x1920 but the calibration says 1088x1920"
    ):
        Session.open(POSE2SIM)
    with caplog.at_level(logging.WARNING):
        s = Session.open(POSE2SIM, allow_crop=8, cache_frames=2)
    assert "cropped" in caplog.text
    assert s.names == ["cam01", "cam02", "cam03", "cam04"]
    assert [c.size for c in s.cameras] == [(1080, 1920), (1080, 1920), (1088, 1920), (1088, 1920)]
    assert s.n_frames == 100 and s.fps == 60.0
    frames = s.frames(3)
    assert [f.shape for f in frames] == [(1920, 1080, 3), (1920, 1080, 3), (1920, 1088, 3), (1920, 1088, 3)]
    assert all(f.std() > 20 for f in frames)  # real images, not blank
    # VP9 (cam02): random access (forwards, then a backward seek) gives the frames decoded in order
    sequential = [s.frame("cam02", i).copy() for i in range(13)]
    s.close()
    s = Session.open(POSE2SIM, allow_crop=8, cache_frames=0)
    np.testing.assert_array_equal(s.frame("cam02", 12), sequential[12])
    np.testing.assert_array_equal(s.frame("cam02", 4), sequential[4])
    assert not np.array_equal(sequential[4], sequential[12])
    s.close()


@needs_data
def test_caliscope_videos_through_a_mapping(tmp_path):
    videos = {f"cam_{i}": CALISCOPE / "charuco_videos" / f"cam_{i}.mp4" for i in range(4)}
    s = Session.open(tmp_path, calibration=CALISCOPE / "camera_array.toml", videos=videos)
    assert s.names == ["cam_0", "cam_1", "cam_2", "cam_3"]
    assert s.n_frames == 48 and s.fps == 6.0
    assert s.frame(3, 47).shape == (720, 1280, 3)
