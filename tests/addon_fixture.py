"""The ``addon`` fixture of the add-on's feature tests: the Mocap add-on registered for the module
(and unregistered after, if this module registered it). Import it into a test module to use it."""

from __future__ import annotations

import pytest

bpy = pytest.importorskip("bpy")

import blender_addon  # noqa: E402


@pytest.fixture(scope="module")
def addon():
    registered = hasattr(bpy.types.Scene, "mocap")
    if not registered:
        blender_addon.register()
    yield blender_addon
    if not registered and hasattr(bpy.types.Scene, "mocap"):
        blender_addon.unregister()
