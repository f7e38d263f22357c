"""Shared pytest fixtures."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def mocap_assets():
    """The MakeHuman body assets, fetched once (``mocap assets fetch``) into the cache (``$MOCAP_CACHE``)."""
    from pipeline.body.assets import fetch_assets

    return fetch_assets()


SMALL_GRID = 2  # 2 levels of the 8 properties = 256 bodies: a few tens of seconds on 2 cores


@pytest.fixture(scope="session")
def small_shape_space(mocap_assets):
    """A small shape space (``mocap shape-space build --grid 2``), built once by Blender and cached.

    Cached beside the assets as ``shape_space_grid2.npz``; rebuilt when missing or of an older format.
    """
    from pipeline.body import shape_space as ss
    from pipeline.core.blender_job import run_job

    path = mocap_assets.parent / f"shape_space_grid{SMALL_GRID}_v{ss.FORMAT_VERSION}.npz"
    try:
        space = ss.load(path)
        if space.proxy and space.info.get("levels") == SMALL_GRID:
            return space
    except (FileNotFoundError, ValueError):
        pass
    run_job(ss.build_job(path, SMALL_GRID, None, 0, 25, "--quiet", "--cache", str(mocap_assets.parent)))
    return ss.load(path)
