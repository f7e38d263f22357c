"""How the add-on reaches the headless pipeline: in-process, or as a subprocess of another Python.

STYLE.md's Blender extension rules: heavy stages run in the headless pipeline, called in-process
when ``import pipeline`` works inside Blender, else as a subprocess of the interpreter named in the
preferences (``python_path``). This module holds no bpy state; operators pass it plain values.

Background jobs (``mocap init``, ``mocap track``) are always subprocesses so that Blender's UI stays
responsive and a job can be cancelled: :class:`PipelineJob` starts ``python -m pipeline --progress json
...``, reads its stderr on a thread, takes the progress records of :class:`pipeline.core.progress.ProgressBar`
(one JSON object a line: ``{"progress": ..., "done": 12, "total": 40, ...}``) and keeps the last
error line for the report.
"""

from __future__ import annotations

import importlib.util
import json
import logging
import os
import re
import subprocess
import sys
import threading
from collections.abc import Sequence

log = logging.getLogger(__name__)

def parse_progress(text: str) -> tuple[int, int] | None:
    """``(done, total)`` from one ``--progress json`` record of the pipeline, else None."""
    text = text.strip()
    if not text.startswith("{"):
        return None
    try:
        record = json.loads(text)
    except ValueError:
        return None
    if not isinstance(record, dict) or "progress" not in record:
        return None
    done, total = record.get("done"), record.get("total")
    if not (isinstance(done, int) and isinstance(total, int)):
        return None
    return done, total


class BackendError(RuntimeError):
    """The pipeline cannot be reached (not importable and no interpreter configured), or it failed."""


def pipeline_in_process() -> bool:
    """True when ``import pipeline`` works in this interpreter (Blender's Python or the bpy module)."""
    try:
        return importlib.util.find_spec("pipeline") is not None
    except (ImportError, ValueError):
        return False


def pipeline_python(configured: str = "") -> str:
    """The interpreter that runs pipeline subprocesses.

    Parameters
    ----------
    configured : the preference ``python_path`` ("" when unset).

    Raises
    ------
    BackendError : when neither the configured interpreter exists nor the pipeline is importable here.
    """
    if configured:
        path = os.path.abspath(os.path.expanduser(configured))
        if not os.path.isfile(path):
            raise BackendError(f"Pipeline Python {path!r} does not exist (Preferences > Add-ons > Mocap)")
        return path
    if pipeline_in_process():
        return sys.executable
    raise BackendError(
        "the mocap pipeline is not importable inside Blender: set 'Pipeline Python' in the add-on "
        "preferences to an interpreter where it is installed"
    )


WORKER_TIMEOUT_S = 300.0  # conversions and a texture take seconds; a hung worker must not hang Blender


def run_worker(python: str, argv: Sequence[str], timeout: float | None = WORKER_TIMEOUT_S) -> str:
    """Run this add-on's :mod:`rigdata` worker (file conversions) in ``python``; its stdout.

    The worker is ``rigdata.py`` run as a script by path, so it needs only numpy and the pipeline in
    that interpreter; its one-line error (if any) becomes the :class:`BackendError` message, and so
    does running past ``timeout`` seconds (the worker is then killed).
    """
    script = os.path.join(os.path.dirname(os.path.abspath(__file__)), "rigdata.py")
    try:
        proc = subprocess.run(
            [python, script, *argv], capture_output=True, text=True, timeout=timeout, check=False
        )
    except subprocess.TimeoutExpired:
        raise BackendError(f"pipeline worker {argv[0] if argv else ''} took over {timeout:g} s and was "
                           f"stopped ({python})") from None
    except OSError as exc:
        raise BackendError(f"cannot run the Pipeline Python {python!r}: {exc}") from None
    if proc.returncode != 0:
        lines = [ln for ln in (proc.stderr or "").strip().splitlines() if ln.strip()]
        raise BackendError(lines[-1] if lines else f"pipeline worker failed with status {proc.returncode}")
    return proc.stdout


class PipelineJob:
    """A ``python -m pipeline COMMAND ...`` subprocess with progress, cancellation and a log file.

    Parameters
    ----------
    python : interpreter with the pipeline installed (:func:`pipeline_python`).
    argv : the command and its arguments, e.g. ``["track", SESSION, "--subject", S, "--out", OUT]``.
    log_path : file that receives the job's stdout and stderr, for the user to read.
    """

    def __init__(self, python: str, argv: Sequence[str], log_path: str) -> None:
        self.argv = [python, "-m", "pipeline", "--progress", "json", *argv]
        self.log_path = log_path
        self.done = 0
        self.total = 0
        self.message = ""
        self.last_line = ""
        self.cancelled = False
        self._lock = threading.Lock()
        os.makedirs(os.path.dirname(os.path.abspath(log_path)), exist_ok=True)
        self._log = open(log_path, "w", encoding="utf-8")  # noqa: SIM115 - closed in _reader
        self._log.write(" ".join(self.argv) + "\n")
        self._log.flush()
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            self.argv,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            env=env,
        )
        self._thread = threading.Thread(target=self._reader, daemon=True)
        self._thread.start()

    def _reader(self) -> None:
        buf = b""
        stream = self.proc.stdout
        assert stream is not None
        while True:
            chunk = stream.read1(4096) if hasattr(stream, "read1") else stream.read(1)
            if not chunk:
                break
            buf += chunk
            parts = re.split(rb"[\r\n]", buf)
            buf = parts.pop()
            for part in parts:
                self._line(part.decode("utf-8", "replace"))
        if buf:
            self._line(buf.decode("utf-8", "replace"))
        self._log.close()

    def _line(self, text: str) -> None:
        if not text.strip():
            return
        progress = parse_progress(text)
        with self._lock:
            if progress is not None:
                self.done, self.total = progress
                self.message = text.strip()
            else:
                self.last_line = text.strip()
                self._log.write(text + "\n")
                self._log.flush()

    @property
    def fraction(self) -> float:
        """Progress in [0, 1] (0 until the first progress line)."""
        with self._lock:
            return min(1.0, self.done / self.total) if self.total else 0.0

    def poll(self) -> int | None:
        """The exit status, or None while running."""
        return self.proc.poll()

    def wait(self, timeout: float | None = None) -> int:
        """Block until the job ends; returns its exit status."""
        code = self.proc.wait(timeout)
        self._thread.join(5.0)
        return code

    def cancel(self) -> None:
        """Stop the job (terminate, then kill after 5 s); checkpoints it wrote stay for Resume."""
        self.cancelled = True
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._thread.join(5.0)

    def error(self) -> str:
        """One line saying why the job failed ('' when it succeeded)."""
        code = self.proc.poll()
        if code in (None, 0):
            return ""
        if self.cancelled:
            return "cancelled"
        return self.last_line or f"{' '.join(self.argv[4:6])} failed with status {code}"


# Jobs started from the UI, by kind ("init", "track"): one of each at a time.
JOBS: dict[str, PipelineJob] = {}


def cancel_all() -> int:
    """Cancel every job and empty :data:`JOBS` (a file is being loaded, or the add-on unregistered:
    the operators that would import their results are gone); returns how many were running."""
    running = [job for job in JOBS.values() if job.poll() is None]
    for job in list(JOBS.values()):
        job.cancel()
    JOBS.clear()
    return len(running)
