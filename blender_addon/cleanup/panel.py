"""Mocap side bar > Clean: pin the feet and smooth the active armature's clip."""

from __future__ import annotations

import bpy


class MOCAP_PT_clean(bpy.types.Panel):
    bl_label = "Clean"
    bl_idname = "MOCAP_PT_clean"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Mocap"
    bl_parent_id = "MOCAP_PT_main"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context: bpy.types.Context) -> None:
        col = self.layout.column(align=True)
        col.label(text="Foot contacts, low-pass (active armature)")
        col.operator("mocap.clean_motion", icon="MOD_SMOOTH")


classes = (MOCAP_PT_clean,)
