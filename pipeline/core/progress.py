"""Progress reporting through an injected callback (STYLE.md habit 15).

Long-running functions take ``progress: Progress | None`` and call ``progress(done, total, message)``.
The CLI passes a :class:`ProgressBar`; Blender passes a ``WindowManager.progress_*`` adapter; tests pass
a list's ``append`` or nothing.

How a :class:`ProgressBar` writes is set once by the entry point (``mocap --progress MODE``,
:func:`set_mode`):

- ``auto`` (default): ``bar`` on a terminal, ``lines`` otherwise (a log file, a pipe, CI);
- ``bar``: one line redrawn in place (``\\r``) with rate and ETA;
- ``lines``: a plain line every 10 % (and at the end), for logs;
- ``json``: one JSON object per update, for programs (the Blender add-on reads these):
  ``{"progress": LABEL, "done": N, "total": M, "unit": "frames", "eta_s": S, "message": "..."}``;
- ``none``: nothing (``mocap -q``).
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable
from typing import TextIO

Progress = Callable[[int, int, str], None]

MODES = ("auto", "bar", "lines", "json", "none")
_state = {"mode": "auto", "open_line": None}


def set_mode(mode: str) -> None:
    """How every :class:`ProgressBar` writes from now on (one of :data:`MODES`)."""
    if mode not in MODES:
        raise ValueError(f"progress mode must be one of {MODES}, got {mode!r}")
    _state["mode"] = mode


def end_line() -> None:
    """Finish a bar line left open, so that what is printed next starts on a fresh line."""
    stream = _state["open_line"]
    if stream is not None:
        stream.write("\n")
        stream.flush()
        _state["open_line"] = None


def report(progress: Progress | None, done: int, total: int, message: str = "") -> None:
    """Call ``progress`` if one was given."""
    if progress is not None:
        progress(done, total, message)


class ProgressBar:
    """Progress with rate and ETA on ``stream`` (stderr), in the mode :func:`set_mode` chose."""

    def __init__(self, label: str = "", stream: TextIO | None = None, unit: str = "it") -> None:
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.unit = unit
        self.start = time.perf_counter()
        self._last = 0.0
        self._last_tenth = -1

    @property
    def mode(self) -> str:
        mode = _state["mode"]
        if mode == "auto":
            isatty = getattr(self.stream, "isatty", None)
            return "bar" if isatty is not None and isatty() else "lines"
        return mode

    def __call__(self, done: int, total: int, message: str = "") -> None:
        mode = self.mode
        if mode == "none":
            return
        now = time.perf_counter()
        finished = done >= total
        if mode == "lines":
            tenth = int(10 * done / total) if total else 10
            if tenth == self._last_tenth and not finished:
                return
            self._last_tenth = tenth
        elif not finished and now - self._last < 0.2:
            return
        self._last = now
        elapsed = max(now - self.start, 1e-9)
        rate = done / elapsed
        eta = (total - done) / rate if rate > 0 else math.inf
        if mode == "json":
            record = {"progress": self.label, "done": done, "total": total, "unit": self.unit,
                      "eta_s": None if math.isinf(eta) else round(eta, 1), "message": message}  # fmt: skip
            self.stream.write(json.dumps(record) + "\n")
        elif mode == "lines":
            pct = 100.0 * done / total if total else 100.0
            eta_s = f"{eta:.0f}s" if not math.isinf(eta) else "?"
            self.stream.write(
                f"{self.label} {done}/{total} {self.unit} ({pct:.0f}%), {rate:.2f} {self.unit}/s, "
                f"ETA {eta_s} {message}".rstrip()
                + "\n"
            )
        else:
            width = 24
            fill = int(width * done / total) if total else width
            eta_s = f"{eta:5.0f}s" if not math.isinf(eta) else "    ?"
            self.stream.write(
                f"\r{self.label} [{'#' * fill}{'.' * (width - fill)}] {done}/{total} "
                f"{rate:6.2f} {self.unit}/s ETA {eta_s} {message[:40]:<40}"
            )
            _state["open_line"] = self.stream
            if finished:
                self.stream.write("\n")
                _state["open_line"] = None
        self.stream.flush()
