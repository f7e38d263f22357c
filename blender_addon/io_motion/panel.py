"""Mocap side bar > Import / Export."""

from __future__ import annotations

import bpy

from .. import ui


class MOCAP_PT_io(ui.MocapSubPanel, bpy.types.Panel):
    bl_label = "Import / Export"
    bl_idname = "MOCAP_PT_io"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context: bpy.types.Context) -> None:
        layout = self.layout
        col = layout.column(align=True)
        col.label(text="Import (drives the selected mesh)")
        row = col.row(align=True)
        row.operator("mocap.import_bvh", text="BVH", icon="IMPORT")
        row.operator("mocap.import_amc", text="ASF/AMC", icon="IMPORT")
        col = layout.column(align=True)
        col.label(text="Export active armature")
        row = col.row(align=True)
        row.operator("mocap.export_bvh", text="BVH", icon="EXPORT")
        row.operator("mocap.export_amc", text="ASF/AMC", icon="EXPORT")
        col = layout.column(align=True)
        col.label(text="Export subject with its animation")
        row = col.row(align=True)
        row.operator("mocap.export_subject", text="FBX", icon="EXPORT").file_format = "fbx"
        row.operator("mocap.export_subject", text="glTF", icon="EXPORT").file_format = "glb"


classes = (MOCAP_PT_io,)
