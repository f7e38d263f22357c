"""The bridge to Blender (pipeline.core.blender_job): real jobs in a child process with bpy, no mocks.

A probe module written to ``tmp_path`` (put on the child's ``PYTHONPATH``) adds a cube in Blender,
reports progress, logs a line, and exits with the status it is asked for; the add-on's own Cycles job
is run on a job file that does not exist.
"""

from __future__ import annotations

import logging
import os
import sys
import textwrap
from pathlib import Path

import pytest

from pipeline.core.blender_job import BlenderJob, BlenderJobError, bpy_available, run_job
from pipeline.core.errors import MocapError
from pipeline.synth.cycles_render import SCRIPT_MODULE

pytestmark = [
    pytest.mark.blender,
    pytest.mark.skipif(not bpy_available(), reason="bpy is not installed"),
]

PROBE = '''
import logging
import sys
import time

import bpy

logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
status, sleep_s = int(sys.argv[1]), float(sys.argv[2])
print("MOCAP_PROGRESS 1 2", flush=True)
bpy.ops.mesh.primitive_cube_add(size=2.0)
cube = bpy.context.active_object
cube.name = "probe_cube"
logging.getLogger("probe_job").info("made %s with %d vertices", cube.name, len(cube.data.vertices))
print("MOCAP_PROGRESS 2 2", flush=True)
print(f"vertices {len(cube.data.vertices)} argv {sys.argv[1:]}")
time.sleep(sleep_s)
if status:
    print("probe: error: asked to fail", file=sys.stderr)
sys.exit(status)
'''


@pytest.fixture
def probe(tmp_path, monkeypatch):
    """A job module ``probe_job`` importable by the child (its folder on ``PYTHONPATH``)."""
    (tmp_path / "probe_job.py").write_text(textwrap.dedent(PROBE), encoding="utf-8")
    # not this process's sys.path: once bpy is imported it holds Blender's script folders, whose ``bpy``
    # package would shadow the module in the child
    paths = [str(tmp_path), os.environ.get("PYTHONPATH", "")]
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in paths if p))
    return lambda *args: BlenderJob("probe", "probe_job", tuple(args))


def test_a_job_that_succeeds_reports_progress_relays_logging_and_returns_its_output(probe, caplog):
    calls = []
    with caplog.at_level(logging.INFO):
        result = run_job(probe("0", "0"), progress=lambda *a: calls.append(a), progress_message="probing")
    assert calls == [(1, 2, "probing"), (2, 2, "probing")]
    assert result.stdout[-1] == "vertices 8 argv ['0', '0']"
    assert not any(line.startswith("MOCAP_PROGRESS") for line in result.stdout)
    relayed = [r for r in caplog.records if r.name == "probe_job"]
    assert [(r.levelno, r.getMessage()) for r in relayed] == [
        (logging.INFO, "made probe_cube with 8 vertices")
    ]
    assert result.wall_s > 0


def test_a_job_that_fails_names_the_job_and_its_last_error_line(probe):
    with pytest.raises(BlenderJobError) as info:
        run_job(probe("3", "0"))
    err = info.value
    assert isinstance(err, MocapError) and isinstance(err, RuntimeError)
    assert str(err) == "Blender job 'probe' (probe_job) failed: exit status 3: probe: error: asked to fail"
    assert err.returncode == 3 and err.stderr.splitlines()[-1] == "probe: error: asked to fail"


def test_a_job_past_its_time_limit_is_stopped(probe):
    with pytest.raises(BlenderJobError, match=r"'probe' \(probe_job\) failed: took over 1 s and was stopped"):
        run_job(probe("0", "60"), timeout_s=1.0)


def test_the_cycles_job_on_a_missing_job_file_fails_with_one_line(tmp_path):
    job = BlenderJob("Cycles rendering", SCRIPT_MODULE, (str(tmp_path / "no_job.npz"), str(tmp_path)))
    with pytest.raises(BlenderJobError) as info:
        run_job(job)
    message = str(info.value)
    expected = "Blender job 'Cycles rendering' (blender_addon.synth_cycles) failed: exit status 1:"
    assert message.startswith(expected)
    assert "no_job.npz" in message.splitlines()[-1] and len(message.splitlines()) == 1


def test_a_job_that_cannot_start_says_so(tmp_path):
    with pytest.raises(BlenderJobError, match=r"could not start .*no_blender"):
        run_job(BlenderJob("probe", "probe_job"), blender=tmp_path / "no_blender")


def test_the_blender_binary_launcher_runs_the_module_with_the_same_arguments(probe, tmp_path):
    """The launcher given to ``blender --python-expr`` is plain Python: run it here with ``python -c``."""
    cmd = probe("0", "0").command(blender="blender")
    assert cmd[:5] == ["blender", "-b", "--python-exit-code", "1", "--python-expr"]
    assert cmd[6:] == ["--", "0", "0"]
    launcher = Path(tmp_path / "python_as_blender")
    launcher.write_text(f'#!/bin/sh\nshift 4\nexec {sys.executable} -c "$@"\n', encoding="utf-8")
    launcher.chmod(0o755)
    result = run_job(probe("0", "0"), blender=launcher)
    assert result.stdout[-1] == "vertices 8 argv ['0', '0']"
