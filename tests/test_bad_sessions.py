"""Bad sessions are refused before the first frame (issue #19): one line naming the file, exit 2, no
OUT/ left; OUT/ is locked; a run killed at a random frame and resumed equals an uninterrupted one."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from test_bad_input import assert_refused, run_cli

from pipeline.demo import DEMO_CLIP
from pipeline.io.bvh import read_bvh
from pipeline.synth.cameras import RingRig
from pipeline.synth.session import SynthConfig, make_session

REPO = Path(__file__).resolve().parents[1]
FRAMES = 5
TRACK = ["--particles", "12", "--layers", "2", "--popsize", "6", "--resolution", "100", "--seed", "3"]


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("bad") / "walk"
    config = SynthConfig(frames=FRAMES, start=20, rig=RingRig(count=2, size=(120, 90)), seed=2)
    return make_session(read_bvh(DEMO_CLIP), out, config=config)


def _copy(session: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(session, tmp_path / "S"))


def _write_toml_translations(calib: Path, change) -> None:
    """Rewrite every camera's rotation and translation with ``change(R, t) -> (R, t)``."""
    import dataclasses

    from pipeline.camera.calibration import Calibration, read_calibration, write_calibration

    cal = read_calibration(calib)
    cams = []
    for cam in cal.cameras:
        R, t = change(cam.R, cam.t)
        cams.append(dataclasses.replace(cam, R=R, t=t))
    write_calibration(calib, Calibration(tuple(cams), cal.metadata))


def _mm(R, t):
    return R, t * 1000.0


def _look_away(R, t):  # turn each camera 180 degrees about its own y axis: same place, facing away
    D = np.diag([-1.0, 1.0, -1.0])
    return D @ R, D @ t


def _nan_gt(path: Path) -> None:
    lines = path.read_text().split("\n")
    row = lines[1].split(",")
    row[2] = "nan"
    lines[1] = ",".join(row)
    path.write_text("\n".join(lines))


def _black(path: Path) -> None:
    """Replace an image by a black one of 60x40 pixels."""
    cv2.imwrite(str(path), np.zeros((40, 60, 3), np.uint8))


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


# (name, how to break SESSION, file the error line must name, words it must say)
BREAKS = [
    ("gap", lambda s: (s / "cam_1" / "000002.png").unlink(), "cam_1/000002.png", "frame missing"),
    ("uneven", lambda s: (s / "cam_1" / f"{FRAMES - 1:06d}.png").unlink(), f"cam_1/{FRAMES - 1:06d}.png",
     "frame missing"),
    ("truncated image", lambda s: _truncate(s / "cam_0" / "000003.png"), "cam_0/000003.png", "cannot read"),
    ("fake image", lambda s: (s / "cam_0" / "000002.png").write_text("not a png"), "cam_0/000002.png",
     "cannot read"),
    ("folder image", lambda s: ((s / "cam_0" / "000001.png").unlink(), (s / "cam_0" / "000001.png").mkdir()),
     "cam_0/000001.png", "not an image"),
    ("small frame", lambda s: _black(s / "cam_1" / "000001.png"), "cam_1/000001.png", "60x40"),
    ("plate size", lambda s: _black(s / "background" / "cam_0.png"), "background/cam_0.png",
     "background is 60x40"),
    ("gt truncated", lambda s: _truncate(s / "gt" / "joints.csv"), "gt/joints.csv", ""),
    ("gt nan", lambda s: _nan_gt(s / "gt" / "joints.csv"), "gt/joints.csv", "finite"),
    ("millimetres", lambda s: _write_toml_translations(s / "calibration.toml", _mm), "calibration.toml",
     "mm"),
    ("facing away", lambda s: _write_toml_translations(s / "calibration.toml", _look_away), "S",
     "outside every camera"),
]  # fmt: skip


@pytest.mark.parametrize("name,damage,names,says", BREAKS, ids=[b[0] for b in BREAKS])
def test_a_broken_session_is_refused_before_any_work(session, tmp_path, capsys, name, damage, names, says):
    broken = _copy(session, tmp_path)
    damage(broken)
    out = tmp_path / "OUT"
    subject = session / "gt" / "subject"
    assert_refused(
        capsys, "track", broken, "--subject", subject, "--out", out, *TRACK, names=names, says=says
    )
    assert not out.exists()


def test_outputs_below_a_file_and_a_truncated_checkpoint(session, tmp_path, capsys):
    subject = session / "gt" / "subject"
    (tmp_path / "plain").write_text("x")
    out = tmp_path / "plain" / "OUT"
    assert_refused(capsys, "track", session, "--subject", subject, "--out", out, *TRACK, names="plain")
    out = tmp_path / "OUT"
    out.mkdir()
    (out / "checkpoint.npz").write_bytes(b"PK\x03\x04 truncated")
    assert_refused(capsys, "track", session, "--subject", subject, "--out", out, "--resume", *TRACK,
                   names="checkpoint.npz", says="unreadable checkpoint")  # fmt: skip


def test_a_second_run_into_a_locked_out_is_refused(session, tmp_path, capsys):
    from pipeline.core.atomic import locked_folder

    out = tmp_path / "OUT"
    with locked_folder(out):  # another run holds OUT
        subject = session / "gt" / "subject"
        assert_refused(capsys, "track", session, "--subject", subject, "--out", out, *TRACK,
                       names=out, says="another run")  # fmt: skip
    assert sorted(p.name for p in out.iterdir()) == [".lock"]


def test_a_killed_writers_temporary_files_go_when_the_folder_is_taken_again(tmp_path):
    # kill -9 inside atomic_write leaves ".NAME.XXXXXXXX.tmp" (no except clause runs); the next run
    # that holds the folder removes those, and nothing else
    import tempfile

    from pipeline.core.atomic import locked_folder

    out = tmp_path / "OUT"
    (out / "overlay").mkdir(parents=True)
    stale = [Path(tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=out / sub)[1])
             for name, sub in (("timings.json", "."), ("000003.png", "overlay"))]  # fmt: skip
    keep = [out / "notes.tmp", out / ".hidden.tmp", out / "motion.bvh"]
    for path in keep:
        path.write_text("the user's")
    with locked_folder(out):
        assert not any(path.exists() for path in stale)
        assert all(path.read_text() == "the user's" for path in keep)


def _launch(session: Path, out: Path, *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "pipeline", "-q", "track", str(session), "--subject",
           str(session / "gt" / "subject"), "--out", str(out), *TRACK, *extra]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def _frames_done(out: Path) -> int:
    try:
        return len(np.load(out / "checkpoint.npz")["frames"])
    except (OSError, ValueError, KeyError, EOFError):
        return 0


def _stop_at(proc: subprocess.Popen, out: Path, frames: int, sig: int) -> None:
    deadline = time.monotonic() + 300
    while _frames_done(out) < frames and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert proc.poll() is None, "the run ended before it could be stopped"
    proc.send_signal(sig)
    proc.wait(timeout=60)


def test_sigterm_then_kill_9_then_resume_equals_the_uninterrupted_run(session, tmp_path, capsys):
    rng = np.random.default_rng()
    subject = session / "gt" / "subject"
    whole = tmp_path / "whole"
    assert run_cli(capsys, "-q", "track", session, "--subject", subject, "--out", whole, *TRACK)[0] == 0
    out = tmp_path / "cut"
    first = int(rng.integers(1, FRAMES - 2))
    proc = _launch(session, out)
    _stop_at(proc, out, first, signal.SIGTERM)
    assert proc.returncode == 143
    assert proc.stderr.read().splitlines() == ["mocap track: terminated (SIGTERM)"]
    assert _frames_done(out) >= first  # the checkpoint is kept
    second = int(rng.integers(_frames_done(out) + 1, FRAMES))
    proc = _launch(session, out, "--resume")
    _stop_at(proc, out, second, signal.SIGKILL)
    assert (
        run_cli(capsys, "-q", "track", session, "--subject", subject, "--out", out, "--resume", *TRACK)[0]
        == 0
    )
    names = sorted(p.name for p in whole.iterdir())
    assert names == sorted(p.name for p in out.iterdir())
    assert {"motion.bvh", "joints.csv", "pose.npz", "report.json", "checkpoint.npz"} <= set(names)
    for name in names:
        if name != "timings.json":  # wall-clock seconds live there alone
            assert (whole / name).read_bytes() == (out / name).read_bytes(), (name, first, second)


def test_init_refuses_a_broken_frame_and_leaves_no_subject(session, tmp_path, capsys):
    broken = _copy(session, tmp_path)
    _truncate(broken / "cam_1" / "000001.png")
    out = tmp_path / "SUBJECT"
    init = [
        "--body",
        "capsule",
        "--particles",
        "8",
        "--layers",
        "2",
        "--refine-evals",
        "0",
        "--resolution",
        "80",
    ]
    assert_refused(capsys, "init", broken, "--out", out, "--frame", "1", *init, names="cam_1/000001.png")
    assert not out.exists()


def _to_videos(session: Path, tmp_path: Path) -> Path:
    """The session with each camera's frames as an MJPEG video ``videos/<cam>.avi``."""
    s = _copy(session, tmp_path)
    (s / "videos").mkdir()
    for cam in ("cam_0", "cam_1"):
        files = sorted((s / cam).glob("*.png"))
        first = cv2.imread(str(files[0]))
        writer = cv2.VideoWriter(str(s / "videos" / f"{cam}.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 30.0,
                                 (first.shape[1], first.shape[0]))  # fmt: skip
        for f in files:
            writer.write(cv2.imread(str(f)))
        writer.release()
        shutil.rmtree(s / cam)
    return s


def test_a_video_broken_half_way_is_refused_before_tracking_in_one_line(session, tmp_path):
    s = _to_videos(session, tmp_path)
    video = s / "videos" / "cam_1.avi"
    data = video.read_bytes()
    video.write_bytes(data[: int(len(data) * 0.6)])  # frames after the cut are gone
    out = tmp_path / "OUT"
    cmd = [sys.executable, "-m", "pipeline", "track", str(s), "--subject", str(session / "gt" / "subject"),
           "--out", str(out), *TRACK]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    err = proc.stderr.splitlines()
    assert proc.returncode == 2, err
    assert len(err) == 1, err  # no FFmpeg / OpenCV noise, no INFO lines
    assert str(video) in err[0] and "frame" in err[0], err[0]
    assert not out.exists()
