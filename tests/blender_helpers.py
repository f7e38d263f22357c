"""Shared by the tests that run the add-on in bpy: registration fixtures and a ``mocap subject make``."""

from __future__ import annotations

from pathlib import Path

import pytest

bpy = pytest.importorskip("bpy")

import blender_addon  # noqa: E402


def registered() -> bool:
    return hasattr(bpy.types.Scene, "mocap")


@pytest.fixture(scope="module")
def addon():
    """The add-on registered for the module's tests (and unregistered after them)."""
    if not registered():
        blender_addon.register()
    yield blender_addon
    if registered():
        blender_addon.unregister()


@pytest.fixture
def scene(addon):
    """An empty scene (factory settings) with the add-on registered."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return bpy.context.scene


def make_subject_folder(folder: Path, mocap_assets: Path, height: float = 1.75) -> Path:
    """``mocap subject make`` on the small (grid 2) shape space: mesh, proxy and its xatlas atlas."""
    from pipeline import cli
    from pipeline.body import shape_space as ss

    space = mocap_assets.parent / f"shape_space_grid2_v{ss.FORMAT_VERSION}.npz"
    argv = ["-q", "subject", "make", "--features", f"height={height}", "--out", str(folder)]
    assert cli.main([*argv, "--shape-space", str(space)]) == 0
    return folder
