"""Mocap side bar > Clean: pin the feet and smooth the active armature's clip."""

from __future__ import annotations

import bpy

from .. import ui


class MOCAP_PT_clean(ui.MocapSubPanel, bpy.types.Panel):
    bl_label = "Clean"
    bl_idname = "MOCAP_PT_clean"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context: bpy.types.Context) -> None:
        col = self.layout.column(align=True)
        col.label(text="Foot contacts, low-pass (active armature)")
        col.operator("mocap.clean_motion", icon="MOD_SMOOTH")


classes = (MOCAP_PT_clean,)
