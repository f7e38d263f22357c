"""User-facing errors: bad input named by file, line and field.

Every reader and validator raises one of these; the CLI prints ``str(error)`` as one line and exits
with status 2 (DESIGN.md section 2). They subclass the built-in ``ValueError`` and
``FileNotFoundError`` so that ordinary ``except ValueError`` code keeps working.
"""

from __future__ import annotations

import os


class MocapError(Exception):
    """Base class of the errors the command line reports as one clear line."""


def _location(path: str | os.PathLike | None, line: int | None, field: str | None) -> str:
    parts = []
    if path is not None:
        parts.append(os.fspath(path) + (f":{line}" if line is not None else ""))
    elif line is not None:
        parts.append(f"line {line}")
    if field:
        parts.append(field)
    return ": ".join(parts)


class InputError(MocapError, ValueError):
    """Malformed or inconsistent input.

    Parameters
    ----------
    message : what is wrong and, where it helps, what was expected.
    path : the offending file, if any.
    line : 1-based line number in ``path``, if known.
    field : the field, key, channel or argument at fault, if known.
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | os.PathLike | None = None,
        line: int | None = None,
        field: str | None = None,
    ) -> None:
        self.message = message
        self.path = None if path is None else os.fspath(path)
        self.line = line
        self.field = field
        where = _location(path, line, field)
        super().__init__(f"{where}: {message}" if where else message)


class MissingInputError(MocapError, FileNotFoundError):
    """A file or folder the command needs does not exist; the message says what to run."""

    def __init__(self, message: str, *, path: str | os.PathLike | None = None) -> None:
        self.message = message
        self.path = None if path is None else os.fspath(path)
        super().__init__(f"{self.path}: {message}" if path is not None else message)
