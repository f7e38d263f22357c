"""The Mocap tab of the 3D view side bar: the parent panel of Session, Subject, Track, Import / Export."""

from __future__ import annotations

import bpy

from . import backend, preferences


class MocapTab:
    """Where the Mocap panels live: the 3D view's side bar, tab "Mocap"."""

    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Mocap"


class MocapSubPanel(MocapTab):
    """A sub-panel of the Mocap tab's main panel (mix in before ``bpy.types.Panel``)."""

    bl_parent_id = "MOCAP_PT_main"


class MOCAP_PT_main(MocapTab, bpy.types.Panel):
    bl_label = "Mocap"
    bl_idname = "MOCAP_PT_main"

    def draw(self, context: bpy.types.Context) -> None:
        layout = self.layout
        prefs = preferences.get_preferences(context)
        if backend.pipeline_in_process():
            layout.label(text="Pipeline: in Blender", icon="CHECKMARK")
        elif prefs is not None and prefs.python_path:
            layout.label(text="Pipeline: external Python", icon="CONSOLE")
        else:
            layout.label(text="Pipeline not found: see Preferences", icon="ERROR")
        for kind, job in backend.JOBS.items():
            row = layout.row(align=True)
            row.label(text=f"{kind}: {job.done}/{job.total}" if job.total else f"{kind}: running")
            row.operator("mocap.cancel_job", text="", icon="CANCEL").kind = kind


def draw_job(layout: bpy.types.UILayout, settings, kind: str) -> None:
    """Progress bar (or last status) and a Cancel button for a job's sub-panel."""
    if settings.running:
        row = layout.row(align=True)
        if hasattr(row, "progress"):
            row.progress(factor=settings.progress, type="BAR", text=settings.status)
        else:
            row.label(text=settings.status)
        row.operator("mocap.cancel_job", text="Cancel", icon="CANCEL").kind = kind
    elif settings.status:
        layout.label(text=settings.status)


classes = (MOCAP_PT_main,)
