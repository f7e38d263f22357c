"""The command line: dispatch, one-line errors, exit codes."""

import subprocess
import sys

from pipeline.cli import main


def test_help_lists_every_command(capsys):
    try:
        main(["--help"])
    except SystemExit as exc:
        assert exc.code == 0
    out = capsys.readouterr().out
    for name in ("convert", "track", "synth", "bench", "demo"):
        assert name in out


def test_python_dash_m_pipeline_runs():
    proc = subprocess.run(
        [sys.executable, "-m", "pipeline", "--version"], capture_output=True, text=True, check=False
    )
    assert proc.returncode == 0
    assert proc.stdout.startswith("mocap ")


def _bar_output(mode: str, isatty: bool) -> str:
    import io

    from pipeline.core import progress

    class Stream(io.StringIO):
        def isatty(self) -> bool:
            return isatty

    stream = Stream()
    progress.set_mode(mode)
    try:
        bar = progress.ProgressBar("track", stream=stream, unit="frames")
        for done in range(0, 21):
            bar._last = -1.0
            bar(done, 20, f"frame {done}")
    finally:
        progress.set_mode("auto")
    return stream.getvalue()


def test_progress_knows_whether_it_writes_to_a_terminal():
    import json

    assert "\r" in _bar_output("auto", isatty=True)
    lines = _bar_output("auto", isatty=False)
    assert "\r" not in lines and len(lines.splitlines()) == 11  # every 10 %, plain lines for a log
    assert lines.splitlines()[-1].startswith("track 20/20 frames (100%)")
    records = [json.loads(x) for x in _bar_output("json", isatty=True).splitlines()]
    assert records[-1]["done"] == 20 and records[-1]["total"] == 20 and records[-1]["unit"] == "frames"
    assert _bar_output("none", isatty=True) == ""


def test_quiet_prints_no_progress_and_errors_start_a_fresh_line(tmp_path):
    bvh = tmp_path / "bad.bvh"
    bvh.write_text("HIERARCHY\nROOT Hips\n{\n")
    for flags in (["-q"], ["--progress", "bar"]):
        proc = subprocess.run(
            [sys.executable, "-m", "pipeline", *flags, "convert", str(bvh), str(tmp_path / "o.csv")],
            capture_output=True, text=True, check=False,
        )  # fmt: skip
        assert proc.returncode == 2
        assert proc.stderr.count("\n") == 1 and proc.stderr.startswith("mocap convert: error:"), proc.stderr
