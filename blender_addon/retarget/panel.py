"""Mocap side bar > Retarget: apply the tracked motion to a character rig."""

from __future__ import annotations

import bpy


class MOCAP_PT_retarget(bpy.types.Panel):
    bl_label = "Retarget"
    bl_idname = "MOCAP_PT_retarget"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Mocap"
    bl_parent_id = "MOCAP_PT_main"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context: bpy.types.Context) -> None:
        col = self.layout.column(align=True)
        col.label(text="Rigify, Mixamo, MPFB2 or a mapped rig")
        col.operator("mocap.apply_motion_to_rig", icon="ARMATURE_DATA")


classes = (MOCAP_PT_retarget,)
