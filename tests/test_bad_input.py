"""Bad input never costs work (issue #19): every case is refused before any work with one line on
stderr, exit status 2, and nothing left behind; outputs appear as a locked, reproducible set."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from shared_folder import shared_file

from pipeline.cli import main
from pipeline.demo import DEMO_CLIP
from pipeline.io.bvh import read_bvh

REPO = Path(__file__).resolve().parents[1]
TRACK = ["--particles", "16", "--layers", "2", "--popsize", "8", "--resolution", "120", "--seed", "3"]


def run_cli(capsys, *argv) -> tuple[int, list[str], str]:
    """Run ``mocap ARGV`` in-process: (status, stderr lines, stdout)."""
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse
        code = exc.code
    out, err = capsys.readouterr()
    return code, err.splitlines(), out


def assert_refused(capsys, *argv, names: str | Path, says: str = "", code: int = 2) -> str:
    """Exit ``code``, exactly one stderr line naming ``names`` (and saying ``says``), no traceback."""
    status, err, _ = run_cli(capsys, *argv)
    assert status == code, (status, err)
    assert len(err) == 1, err
    assert "Traceback" not in err[0]
    assert str(names) in err[0], err[0]
    assert says in err[0], err[0]
    return err[0]


def small_bvh(frames: int = 3, depth: int = 2, value: str = "0.0") -> str:
    lines = ["HIERARCHY", "ROOT Hips", "{", "OFFSET 0 0 0",
             "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"]  # fmt: skip
    for i in range(1, depth):
        lines += [f"JOINT j{i}", "{", "OFFSET 0 1 0", "CHANNELS 3 Zrotation Xrotation Yrotation"]
    lines += ["End Site", "{", "OFFSET 0 1 0", "}"] + ["}"] * depth
    lines += ["MOTION", f"Frames: {frames}", "Frame Time: 0.033333"]
    nchan = 6 + 3 * (depth - 1)
    lines += [" ".join([value] + ["0.0"] * (nchan - 1))] * frames
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------- crashes


def test_a_10000_deep_hierarchy_parses_without_recursion(tmp_path, capsys):
    deep = tmp_path / "deep.bvh"
    deep.write_text(small_bvh(frames=2, depth=10_000))
    status, err, out = run_cli(capsys, "convert", deep, tmp_path / "o.bvh", "--frames", "0:1")
    assert status == 0, err
    assert read_bvh(tmp_path / "o.bvh").skeleton.num_channels == 6 + 3 * 9999
    # synth reads it, then refuses a skeleton it cannot retarget: one line, no RecursionError
    assert_refused(capsys, "synth", deep, "--out", tmp_path / "S", "--frames", "1", names="joint", says="map")
    assert not (tmp_path / "S").exists()


def test_synth_refuses_a_clip_without_frames(tmp_path, capsys):
    empty = tmp_path / "none.bvh"
    empty.write_text(small_bvh(frames=0))
    assert_refused(capsys, "synth", empty, "--out", tmp_path / "S", names=empty, says="no frames")
    assert not (tmp_path / "S").exists()


def test_an_empty_amc_is_refused(tmp_path, capsys):
    shared_data = shared_file("cmu/01.asf").parents[1]
    asf = shutil.copy(shared_data / "cmu" / "01.asf", tmp_path / "01.asf")
    amc = tmp_path / "01.amc"
    amc.write_text(":FULLY-SPECIFIED\n:DEGREES\n")
    assert_refused(capsys, "convert", amc, tmp_path / "o.csv", "--asf", asf, names=amc, says="no frames")
    assert_refused(capsys, "synth", amc, "--out", tmp_path / "S", "--asf", asf, names=amc, says="no frames")
    assert not (tmp_path / "o.csv").exists() and not (tmp_path / "S").exists()


def test_an_output_below_a_plain_file_is_refused_first(tmp_path, capsys):
    src = tmp_path / "a.bvh"
    src.write_text(small_bvh())
    (tmp_path / "plain").write_text("x")
    assert_refused(capsys, "convert", src, tmp_path / "plain" / "o.bvh", names="plain", says="is a file")
    assert_refused(capsys, "synth", src, "--out", tmp_path / "plain" / "S", names="plain", says="is a file")


def test_a_full_disk_is_one_line(tmp_path, capsys, monkeypatch):
    src = tmp_path / "a.bvh"
    src.write_text(small_bvh())
    real = os.fdopen

    def full_disk(fd, mode="r", **kw):  # the temporary file is /dev/full: the kernel says ENOSPC
        os.close(fd)
        return real(os.open("/dev/full", os.O_WRONLY), mode, **kw)

    if not Path("/dev/full").exists():
        pytest.skip("no /dev/full")
    monkeypatch.setattr(os, "fdopen", full_disk)
    assert_refused(capsys, "convert", src, tmp_path / "o.bvh", names="", says="No space left", code=1)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.bvh"]  # the temporary file is gone


# ----------------------------------------------------------------------------------------------- hangs


@pytest.mark.parametrize("command", ["convert", "synth"])
def test_a_named_pipe_is_refused_not_read(tmp_path, command):
    fifo = tmp_path / "in.bvh"
    os.mkfifo(fifo)
    args = (
        [str(fifo), str(tmp_path / "o.bvh")]
        if command == "convert"
        else [str(fifo), "--out", str(tmp_path / "S")]
    )
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.run(
        [sys.executable, "-m", "pipeline", command, *args],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == [
        f"mocap {command}: error: {fifo}: is a named pipe (FIFO), expected a regular file"
    ]


# ---------------------------------------------------------------------------------- bad input accepted


def test_values_no_motion_can_have_are_refused(tmp_path, capsys):
    shared_data = shared_file("cmu/01_01.amc").parents[1]
    bvh = tmp_path / "huge.bvh"
    bvh.write_text(small_bvh(value="1e308"))
    line = assert_refused(capsys, "convert", bvh, tmp_path / "o.bvh", names=f"{bvh}:", says="Hips.Xposition")
    assert f"{bvh}:19: frame 0" in line  # the first frame line
    text = (shared_data / "cmu" / "01_01.amc").read_text().split("\n")[:200]
    k = next(i for i, s in enumerate(text) if s.startswith("lfemur "))
    text[k] = "lfemur 1e308 0 0"
    amc = tmp_path / "01_01.amc"
    amc.write_text("\n".join(text))
    asf = shutil.copy(shared_data / "cmu" / "01.asf", tmp_path / "01.asf")
    line = assert_refused(capsys, "convert", amc, tmp_path / "o.csv", "--asf", asf, names=f"{amc}:{k + 1}")
    assert "lfemur" in line and "beyond any motion" in line
    assert_refused(capsys, "synth", amc, "--asf", asf, "--out", tmp_path / "S", names=f"{amc}:{k + 1}")
    assert not (tmp_path / "o.csv").exists() and not (tmp_path / "S").exists()


def test_a_bvh_with_a_byte_order_mark_is_read(tmp_path, capsys):
    bom = tmp_path / "bom.bvh"
    bom.write_bytes(b"\xef\xbb\xbf" + small_bvh().encode())
    status, err, _ = run_cli(capsys, "convert", bom, tmp_path / "o.csv")
    assert status == 0, err
    assert read_bvh(bom).num_frames == 3


def test_a_bad_option_value_is_one_line(tmp_path, capsys):
    line = assert_refused(capsys, "convert", "a.bvh", "b.bvh", "--fps", "fast", names="--fps", says="invalid")
    assert line.startswith("mocap convert: error:")
    assert_refused(capsys, "--progress", "loud", "convert", names="--progress")


def test_streaming_keeps_only_the_frames_asked_for(tmp_path):
    path = tmp_path / "long.bvh"
    path.write_text(small_bvh(frames=10_000, depth=3))
    m = read_bvh(path, frames="5:15")
    assert m.num_frames == 10 and m.values.shape == (10, 12)
    # every frame is checked, even those not kept
    text = path.read_text().split("\n")
    text[-3] = text[-3].replace("0.0", "x", 1)
    path.write_text("\n".join(text))
    with pytest.raises(ValueError, match="found 'x'"):
        read_bvh(path, frames="0:10")


def test_stale_synth_folders_of_killed_runs_are_removed(tmp_path, capsys):
    import fcntl

    stale = tmp_path / ".S.k1ll3d.tmp"
    (stale / "cam_0").mkdir(parents=True)
    (stale / "cam_0" / "000000.png").write_bytes(b"half")
    busy = tmp_path / ".S.busy.tmp"  # another synth still writing: its lock is held
    busy.mkdir()
    with open(busy / ".lock", "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        code, err, _ = run_cli(capsys, "synth", DEMO_CLIP, "--out", tmp_path / "S", "--frames", "1",
                               "--cameras", "1", "--size", "64x48")  # fmt: skip
    assert code == 0, err
    assert not stale.exists()
    assert busy.is_dir()
    assert sorted(p.name for p in (tmp_path / "S").iterdir() if p.name.startswith(".")) == []
