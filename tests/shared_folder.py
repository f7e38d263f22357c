"""The project's shared data folder (``../shared/data`` beside the checkout), which a user's clone lacks.

Every test that reads it takes its paths from here, and skips with a reason when they are missing:

- ``needs_shared("cmu/12_01.bvh", ...)``: a ``skipif`` mark for a test (or ``pytestmark``);
- ``shared_file("cmu/12_01.bvh")``: the path inside a test or fixture, ``pytest.skip`` if missing;
- the ``shared_data`` fixture (tests/conftest.py): the folder itself, or a skip.

``$MOCAP_SHARED_DATA`` points at another folder (an empty one checks that everything skips cleanly).
Tests of what the product itself needs use files inside the repository (``assets/``, ``tests/data``).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("MOCAP_SHARED_DATA") or REPO.parent / "shared" / "data")


def _reason(path: str) -> str:
    where = "../shared/data" + (f"/{path}" if path else "")
    return f"needs {where} (not part of a clone; see tests/shared_folder.py)"


def needs_shared(*paths: str) -> pytest.MarkDecorator:
    """Skip the marked test unless every ``SHARED_DATA/path`` exists (paths relative, ``/``-separated)."""
    missing = [p for p in paths or ("",) if not (SHARED_DATA / p).exists()]
    return pytest.mark.skipif(bool(missing), reason=_reason(missing[0] if missing else ""))


def shared_file(path: str = "") -> Path:
    """``SHARED_DATA/path``; skips the calling test (or fixture) when it does not exist."""
    full = SHARED_DATA / path
    if not full.exists():
        pytest.skip(_reason(path))
    return full
