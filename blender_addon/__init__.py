"""Mocap: markerless multi-view motion capture in Blender (a Blender 4.2+ extension).

A thin adapter over the headless ``pipeline`` package (DESIGN.md section 2): the side bar's Mocap
tab (3D view > N) has the sub-panels Session (calibrated cameras with their footage), Subject
(shape space, feature sliders, automatic fit), Track (run the tracker in the background),
Import / Export (BVH and ASF/AMC, also in File > Import / Export), Retarget (apply the motion to a
character rig) and Clean (foot contacts, low-pass). Settings live in ``scene.mocap``.
"""

from __future__ import annotations

import bpy

from . import cleanup, io_motion, jobs, preferences, properties, retarget, session, subject, track, ui

_MODULES = (preferences, properties, ui, jobs, session, subject, track, io_motion, retarget, cleanup)


def _classes() -> list[type]:
    return [cls for mod in _MODULES for cls in mod.classes]


def register() -> None:
    for cls in _classes():
        bpy.utils.register_class(cls)
    properties.register()
    bpy.types.TOPBAR_MT_file_import.append(io_motion.menu_import)
    bpy.types.TOPBAR_MT_file_export.append(io_motion.menu_export)


def unregister() -> None:
    from . import backend

    for job in list(backend.JOBS.values()):
        job.cancel()
    backend.JOBS.clear()
    bpy.types.TOPBAR_MT_file_export.remove(io_motion.menu_export)
    bpy.types.TOPBAR_MT_file_import.remove(io_motion.menu_import)
    properties.unregister()
    for cls in reversed(_classes()):
        bpy.utils.unregister_class(cls)
