"""Progress reporting through an injected callback (STYLE.md habit 15).

Long-running functions take ``progress: Progress | None`` and call ``progress(done, total, message)``.
The CLI passes a :class:`ProgressBar`; Blender passes a ``WindowManager.progress_*`` adapter; tests pass
a list's ``append`` or nothing.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO

Progress = Callable[[int, int, str], None]


def report(progress: Progress | None, done: int, total: int, message: str = "") -> None:
    """Call ``progress`` if one was given."""
    if progress is not None:
        progress(done, total, message)


class ProgressBar:
    """A one-line terminal progress bar with rate and ETA, written to ``stream`` (stderr)."""

    def __init__(self, label: str = "", stream: TextIO | None = None, unit: str = "it") -> None:
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.unit = unit
        self.start = time.perf_counter()
        self._last = 0.0

    def __call__(self, done: int, total: int, message: str = "") -> None:
        now = time.perf_counter()
        if done < total and now - self._last < 0.2:
            return
        self._last = now
        elapsed = max(now - self.start, 1e-9)
        rate = done / elapsed
        eta = (total - done) / rate if rate > 0 else float("inf")
        width = 24
        fill = int(width * done / total) if total else width
        eta_s = f"{eta:5.0f}s" if eta != float("inf") else "    ?"
        line = (
            f"\r{self.label} [{'#' * fill}{'.' * (width - fill)}] {done}/{total} "
            f"{rate:6.2f} {self.unit}/s ETA {eta_s} {message[:40]:<40}"
        )
        self.stream.write(line)
        if done >= total:
            self.stream.write("\n")
        self.stream.flush()
