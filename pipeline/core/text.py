"""Reading text files for the parsers: one reader, the same errors everywhere.

:func:`read_text` serves the motion formats (BVH, ASF, AMC): bytes decoded as UTF-8 with undecodable
bytes replaced (old files are often Latin-1; only ASCII matters to the grammar), and old Mac line
ends (``\\r`` alone) turned into ``\\n``; CRLF is left to the parsers, which accept it.
:func:`read_toml` serves every TOML file (skeleton, joint limits, calibrations): strict UTF-8, and the
line of a syntax error in the message.
"""

from __future__ import annotations

import os
import re
import stat
import tomllib
from pathlib import Path
from typing import Any

from pipeline.core.errors import InputError, MissingInputError


def check_regular_file(path: str | os.PathLike) -> None:
    """Refuse anything but an existing regular file (a named pipe would block the reader forever).

    Raises
    ------
    MissingInputError if there is no such file; InputError if ``path`` is a folder, a pipe, a device...
    """
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise MissingInputError("no such file", path=path) from None
    except NotADirectoryError:
        raise MissingInputError("no such file (a parent is not a folder)", path=path) from None
    if stat.S_ISDIR(mode):
        raise InputError("is a folder, expected a file", path=path)
    if not stat.S_ISREG(mode):
        kind = "a named pipe (FIFO)" if stat.S_ISFIFO(mode) else "not a regular file"
        raise InputError(f"is {kind}, expected a regular file", path=path)


def decode_text(raw: bytes) -> str:
    """Bytes of a motion file as text: UTF-8 (a byte-order mark dropped), bad bytes replaced."""
    text = raw.decode("utf-8", errors="replace")
    return text[1:] if text.startswith("\ufeff") else text


def read_text(path: str | os.PathLike) -> str:
    """The whole text of ``path`` (a UTF-8 byte-order mark is dropped).

    Raises
    ------
    MissingInputError if there is no such file; InputError if ``path`` is a folder or not a regular file.
    """
    check_regular_file(path)
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
    except FileNotFoundError:
        raise MissingInputError("no such file", path=path) from None
    except IsADirectoryError:
        raise InputError("is a folder, expected a file", path=path) from None
    text = decode_text(raw)
    if "\n" not in text and "\r" in text:  # old Mac line ends
        text = text.replace("\r", "\n")
    return text


def read_toml(path: str | os.PathLike, missing: str = "no such file") -> dict[str, Any]:
    """The parsed TOML document at ``path``.

    Raises
    ------
    MissingInputError with the message ``missing`` if the file does not exist; InputError naming the
    file (and the line, for a syntax error) if it is not UTF-8 or not valid TOML.
    """
    path = Path(path)
    if not path.is_file():
        raise MissingInputError(missing, path=path)
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"not a text file ({exc.reason})", path=path) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        match = re.search(r"at line (\d+)", str(exc))  # Python 3.11 has no exc.lineno
        raise InputError(
            f"not valid TOML ({exc})", path=path, line=int(match.group(1)) if match else None
        ) from None
