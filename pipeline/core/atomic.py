"""Write files so that a crash or an error never leaves a half-written output behind.

Everything the pipeline writes goes to a temporary file in the destination folder and is renamed
over the target only when complete (``os.replace`` is atomic on POSIX and Windows).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
import tempfile
import zipfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np

from pipeline.core.errors import InputError

# The date written into .npz members: numpy's savez stamps the current time, so two runs with the same
# results would differ byte for byte. (1980-01-01 is the earliest date a zip file can hold.)
ZIP_DATE = (1980, 1, 1, 0, 0, 0)


def check_output_path(path: str | os.PathLike, field: str | None = None) -> None:
    """Refuse an output path that cannot be created: an existing folder above it is a plain file.

    Called before any work, so that such a path costs nothing (rather than a ``FileExistsError`` after).
    """
    target = Path(path)
    for parent in target.parents:
        if parent.exists() or parent.is_symlink():
            if not parent.is_dir():
                what = f"cannot write here: {parent} is a file, not a folder"
                raise InputError(what, path=target, field=field)
            return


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


def write_npz(handle: IO[bytes], arrays: Mapping[str, Any], *, compress: bool = False) -> None:
    """``np.savez`` / ``np.savez_compressed`` with a fixed member date (:data:`ZIP_DATE`): the same
    arrays always give the same bytes."""
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(handle, "w", compression=method) as zf:
        for name, value in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=ZIP_DATE)
            info.compress_type = method
            info.external_attr = 0o644 << 16
            with zf.open(info, "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=False)


def save_npz(path: str | os.PathLike, arrays: Mapping[str, Any], *, compress: bool = False) -> None:
    """Write ``arrays`` to the .npz file ``path`` atomically and reproducibly (:func:`write_npz`)."""
    with atomic_write(path, "wb") as handle:
        write_npz(handle, arrays, compress=compress)


LOCK_NAME = ".lock"
# atomic_write's temporary name: "." + the target's name + "." + mkstemp's 8 random characters + ".tmp"
_TEMP_NAME = re.compile(r"\..+\.[a-z0-9_]{8}\.tmp")


@contextlib.contextmanager
def locked_folder(path: str | os.PathLike) -> Iterator[Path]:
    """Create the folder ``path`` if needed and hold ``path/.lock`` (``flock``) while the block runs.

    A second process asking for the same folder is refused at once (InputError naming the folder),
    so two runs never write one output set. The lock goes with the process, however it ends.
    Once held, the temporary files that :func:`atomic_write` leaves when a run is killed mid-write
    (``kill -9``: no ``except`` runs) are removed from the folder and its subfolders: no writer of
    ours can be using them, and a resumed run's outputs are then the uninterrupted run's set.
    """
    folder = Path(path)
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / LOCK_NAME, "a") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise InputError(
                "another run is writing into this folder; wait for it or choose another --out", path=folder
            ) from None
        for stale in folder.rglob(".*.tmp"):
            if _TEMP_NAME.fullmatch(stale.name) and stale.is_file():
                with contextlib.suppress(FileNotFoundError):
                    stale.unlink()
        try:
            yield folder
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def replace_all(stage: str | os.PathLike, target: str | os.PathLike) -> list[Path]:
    """Move every file of the folder ``stage`` into ``target`` (each by an atomic rename) and remove
    ``stage``: written complete first, the set appears in one short step. Returns the new paths."""
    stage, target = Path(stage), Path(target)
    moved = []
    for src in sorted(stage.iterdir()):
        dst = target / src.name
        os.replace(src, dst)
        moved.append(dst)
    stage.rmdir()
    return moved
