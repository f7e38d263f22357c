"""What a batch task does on its node before the work: threads, compiled kernels, the asset cache.

- **Threads.** A task declares its CPUs to Ray (``num_cpus``); :func:`limit_threads` gives numba's
  ``parallel=True`` kernels and OpenCV exactly that many, so two tasks on a node do not each take
  every core.
- **Compiled kernels.** numba caches compiled kernels (``cache=True``) in ``NUMBA_CACHE_DIR``;
  :func:`use_node_cache` points it at a node-local folder (``$MOCAP_NUMBA_CACHE``, default
  ``<tmp>/mocap-numba-<uid>``) unless the user set one, so a shared or read-only install is never
  written by many nodes at once. :func:`warm_once` runs a warm-up under a node-wide file lock, once
  per node and key: the first task compiles, the others wait and then load the cached kernels.
- **Assets.** :func:`ensure_assets` fetches the MakeHuman assets into ``$MOCAP_CACHE`` (a shared
  path, or per node) under a file lock, so two workers never unpack them at once.

Locks are ``fcntl.flock`` on a file (POSIX; released by the kernel when a killed worker's process
ends, so a ``kill -9`` never leaves a stale lock).
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import logging
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

log = logging.getLogger(__name__)


@contextlib.contextmanager
def file_lock(path: str | os.PathLike) -> Iterator[None]:
    """Hold an exclusive ``flock`` on ``path`` (created if needed) for the ``with`` block."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


def node_dir() -> Path:
    """The node-local folder of the batch: numba's cache, warm-up markers and locks."""
    env = os.environ.get("MOCAP_NUMBA_CACHE")
    return Path(env) if env else Path(tempfile.gettempdir()) / f"mocap-numba-{os.getuid()}"


def use_node_cache() -> Path:
    """Set ``NUMBA_CACHE_DIR`` to :func:`node_dir` (unless set); call before numba is imported."""
    os.environ.setdefault("NUMBA_CACHE_DIR", str(node_dir()))
    return Path(os.environ["NUMBA_CACHE_DIR"])


def limit_threads(cpus: int) -> None:
    """numba's and OpenCV's thread pools to ``cpus`` threads (the task's share of the node)."""
    import cv2
    import numba

    cv2.setNumThreads(int(cpus))
    numba.set_num_threads(max(1, min(int(cpus), numba.config.NUMBA_NUM_THREADS)))


def source_stamp() -> str:
    """A short hash of the names and times of the pipeline's modules that use numba: numba recompiles a
    kernel when its file changes, so a warm-up marker is valid only for the same stamp."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        if path.parent.name != "batch" and "numba" in path.read_text(encoding="utf-8"):
            h.update(f"{path.relative_to(root)}:{path.stat().st_mtime_ns}".encode())
    return h.hexdigest()[:12]


def warm_once(key: str, warm_up: Callable[[], None]) -> bool:
    """Run ``warm_up`` once per node for ``key``; returns whether this call ran it.

    Callers that find the marker return at once; callers that come while another process warms up
    wait on the lock and then find the marker. A warm-up that raises leaves no marker.
    """
    folder = node_dir()
    marker = folder / f"warm-{key}.done"
    if marker.is_file():
        return False
    with file_lock(folder / "warm.lock"):
        if marker.is_file():
            return False
        warm_up()
        marker.write_text("ok\n", encoding="utf-8")
    return True


def ensure_assets() -> Path:
    """The MakeHuman assets in ``$MOCAP_CACHE``, fetched under a lock if missing; returns their folder."""
    from pipeline.body import assets

    cache = assets.cache_dir()
    with file_lock(cache / "assets.lock"):
        return assets.fetch_assets(cache)
