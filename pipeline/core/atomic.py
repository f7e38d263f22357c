"""Write files so that a crash or an error never leaves a half-written output behind.

Everything the pipeline writes goes to a temporary file in the destination folder and is renamed
over the target only when complete (``os.replace`` is atomic on POSIX and Windows).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "w", **open_kwargs: Any) -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path``; on success rename it to ``path``, on error delete it.

    ``mode`` is ``"w"`` (text, ``newline="\\n"`` unless given) or ``"wb"``.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_write mode must be 'w' or 'wb', not {mode!r}")
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    umask = os.umask(0)  # mkstemp makes 0600 files; give outputs the usual permissions
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    if mode == "w":
        open_kwargs.setdefault("newline", "\n")
        open_kwargs.setdefault("encoding", "utf-8")
    try:
        with os.fdopen(fd, mode, **open_kwargs) as handle:
            yield handle
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_save(path: str | os.PathLike, writer: Any, mode: str = "wb") -> None:
    """Call ``writer(handle)`` on a temporary file and rename it to ``path`` (for np.savez, PIL...)."""
    with atomic_write(path, mode) as handle:
        writer(handle)
