"""Blender jobs: the one way ``pipeline`` runs something in Blender.

``pipeline`` never imports bpy (STYLE.md habit 1). Work that needs Blender (the MakeHuman shape set,
a subject's ``.blend``, Cycles renders) is a module of :mod:`blender_addon` with a command line, run
in a child process as a *job*:

- by default with this interpreter and bpy as a module: ``python -m MODULE ARGS...``;
- or with a Blender binary (``blender=`` a path): ``blender -b --python-exit-code 1 --python-expr
  LAUNCHER -- ARGS...``, where the launcher puts this checkout (or site-packages) on ``sys.path`` and
  runs ``MODULE`` as ``__main__`` with ``sys.argv = [MODULE, *ARGS]``, so the module sees the same
  arguments either way. The module may then import only what Blender's own Python provides.

What a job says is relayed, never printed here:

- stdout lines ``MOCAP_PROGRESS done total`` go to the injected ``progress`` callback;
- stderr lines in the entry points' logging format (``LEVEL logger: message``, as the CLI and the
  builders configure it) are re-emitted through that logger at that level, so they look and filter
  as if the job ran in this process; every other line goes to this module's logger at DEBUG.

A job that exits non-zero, cannot start, or runs past its time limit raises :class:`BlenderJobError`,
one line naming the job and Blender's last error line.
"""

from __future__ import annotations

import importlib.util
import logging
import os
import subprocess
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

from pipeline.core.errors import MocapError
from pipeline.core.progress import Progress, report

log = logging.getLogger(__name__)

PROGRESS_PREFIX = "MOCAP_PROGRESS"
TAIL_LINES = 40  # stderr lines kept for the error
_LEVELS = {"DEBUG": logging.DEBUG, "INFO": logging.INFO, "WARNING": logging.WARNING,
           "ERROR": logging.ERROR, "CRITICAL": logging.CRITICAL}  # fmt: skip
# the checkout's root, or site-packages: where ``pipeline`` and ``blender_addon`` are importable from
PACKAGE_ROOT = Path(__file__).resolve().parents[1]


class BlenderJobError(MocapError, RuntimeError):
    """A Blender job failed; ``str()`` names the job and gives Blender's last error line.

    Attributes
    ----------
    job : the :class:`BlenderJob` that failed.
    returncode : its exit status (``None`` when it did not start or was stopped at the time limit).
    stderr : the last lines of its error output, joined by newlines.
    """

    def __init__(
        self, job: BlenderJob, reason: str, *, returncode: int | None = None, stderr: str = ""
    ) -> None:
        self.job = job
        self.returncode = returncode
        self.stderr = stderr
        super().__init__(f"Blender job {job.name!r} ({job.module}) failed: {reason}")


@dataclass(frozen=True)
class BlenderJob:
    """One run of an add-on module's command line in Blender.

    Attributes
    ----------
    name : what the job does, for messages and progress (e.g. ``"Cycles rendering"``).
    module : the module to run as ``__main__`` (e.g. ``"blender_addon.synth_cycles"``).
    args : its command-line arguments.
    """

    name: str
    module: str
    args: tuple[str, ...] = ()

    def command(self, blender: str | os.PathLike | None = None) -> list[str]:
        """The child's argv: ``python -m MODULE ARGS`` (``blender=None``) or the Blender binary's."""
        if blender is None:
            return [sys.executable, "-m", self.module, *self.args]
        launcher = (
            "import runpy, sys; "
            f"sys.path.insert(0, {str(PACKAGE_ROOT)!r}); "
            f"sys.argv = [{self.module!r}] + sys.argv[sys.argv.index('--') + 1:]; "
            f"runpy.run_module({self.module!r}, run_name='__main__', alter_sys=True)"
        )
        return [os.fspath(blender), "-b", "--python-exit-code", "1", "--python-expr", launcher, "--",
                *self.args]  # fmt: skip


def bpy_available() -> bool:
    """Whether this interpreter can run jobs itself (bpy importable as a module)."""
    return importlib.util.find_spec("bpy") is not None


def _relay(line: str) -> None:
    """Re-emit one stderr line of the job through logging (see the module docstring)."""
    level_name, _, rest = line.partition(" ")
    name, sep, message = rest.partition(": ")
    if level_name in _LEVELS and sep and name and " " not in name:
        logging.getLogger(name).log(_LEVELS[level_name], "%s", message)
    else:
        log.debug("%s", line)


def _read_stderr(stream, tail: deque[str]) -> None:
    for raw in stream:
        line = raw.rstrip("\n")
        if line.strip():
            tail.append(line)
        _relay(line)


@dataclass(frozen=True)
class JobResult:
    """What a finished job left: its stdout lines other than progress, and its wall time in seconds."""

    stdout: tuple[str, ...]
    wall_s: float


def run_job(
    job: BlenderJob,
    *,
    blender: str | os.PathLike | None = None,
    progress: Progress | None = None,
    progress_message: str | None = None,
    timeout_s: float | None = None,
) -> JobResult:
    """Run ``job`` to the end in a child process (see the module docstring).

    Parameters
    ----------
    job : the module and its arguments.
    blender : a Blender binary to run it with; ``None`` runs this interpreter with bpy as a module.
    progress : called with ``(done, total, message)`` for each ``MOCAP_PROGRESS`` line.
    progress_message : the message passed to ``progress``; ``None`` for ``job.name``.
    timeout_s : stop the job after that many seconds (``None`` = never).

    Raises
    ------
    BlenderJobError : the job could not start, exited non-zero, or ran past ``timeout_s``.
    """
    cmd = job.command(blender)
    message = job.name if progress_message is None else progress_message
    log.info("running %s", " ".join(cmd))
    t0 = time.perf_counter()
    try:
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1)
    except OSError as exc:
        raise BlenderJobError(job, f"could not start {cmd[0]} ({exc})") from None
    tail: deque[str] = deque(maxlen=TAIL_LINES)
    reader = threading.Thread(target=_read_stderr, args=(proc.stderr, tail), daemon=True)
    reader.start()
    stopped = threading.Event()

    def stop() -> None:
        stopped.set()
        proc.kill()

    timer = None if timeout_s is None else threading.Timer(timeout_s, stop)
    if timer is not None:
        timer.start()
    out: list[str] = []
    try:
        assert proc.stdout is not None
        for raw in proc.stdout:
            line = raw.rstrip("\n")
            if line.startswith(PROGRESS_PREFIX):
                _, done, total = line.split()
                report(progress, int(done), int(total), message)
            else:
                out.append(line)
                log.debug("%s", line)
        proc.wait()
    except BaseException:
        proc.kill()
        proc.wait()
        raise
    finally:
        if timer is not None:
            timer.cancel()
        reader.join()
    stderr = "\n".join(tail)
    if stopped.is_set() and proc.returncode != 0:
        raise BlenderJobError(job, f"took over {timeout_s:g} s and was stopped", stderr=stderr)
    if proc.returncode != 0:
        last = tail[-1] if tail else (out[-1] if out else "no error output")
        raise BlenderJobError(job, f"exit status {proc.returncode}: {last}", returncode=proc.returncode,
                              stderr=stderr)  # fmt: skip
    return JobResult(tuple(out), time.perf_counter() - t0)
