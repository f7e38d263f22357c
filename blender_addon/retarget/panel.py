"""Mocap side bar > Retarget: apply the tracked motion to a character rig."""

from __future__ import annotations

import bpy

from .. import ui


class MOCAP_PT_retarget(ui.MocapSubPanel, bpy.types.Panel):
    bl_label = "Retarget"
    bl_idname = "MOCAP_PT_retarget"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context: bpy.types.Context) -> None:
        col = self.layout.column(align=True)
        col.label(text="Rigify, Mixamo, MPFB2 or a mapped rig")
        col.operator("mocap.apply_motion_to_rig", icon="ARMATURE_DATA")


classes = (MOCAP_PT_retarget,)
