"""Files shipped with the package: the skeleton, the joint limits and the demo clip.

They live in the repository's top-level ``assets/`` folder; the wheel carries the same folder as
``pipeline/_assets`` (``setup.py`` maps it, ``pyproject.toml`` lists its files), so an installed
``mocap`` finds them without the source tree. :func:`asset_path` is the one place that knows both.
"""

from __future__ import annotations

from pathlib import Path

_PACKAGE = Path(__file__).resolve().parents[1]  # pipeline/
PACKAGED_ASSETS = _PACKAGE / "_assets"  # in an installed wheel
REPO_ASSETS = _PACKAGE.parent / "assets"  # in a checkout (also an editable install)


def assets_root() -> Path:
    """The assets folder: ``pipeline/_assets`` in an installed wheel, else the checkout's ``assets/``."""
    return PACKAGED_ASSETS if PACKAGED_ASSETS.is_dir() else REPO_ASSETS


def asset_path(*parts: str) -> Path:
    """A shipped file, e.g. ``asset_path("demo", "walk_12_01.bvh")`` (not checked to exist)."""
    return assets_root().joinpath(*parts)
