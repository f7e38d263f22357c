"""Mocap side bar > Session."""

from __future__ import annotations

import bpy

from .. import ui


class MOCAP_PT_session(ui.MocapSubPanel, bpy.types.Panel):
    bl_label = "Session"
    bl_idname = "MOCAP_PT_session"

    def draw(self, context: bpy.types.Context) -> None:
        st = context.scene.mocap.session
        layout = self.layout
        layout.prop(st, "session_dir")
        layout.prop(st, "calibration_path")
        row = layout.row()
        row.prop(st, "load_footage")
        row.prop(st, "set_resolution")
        layout.prop(st, "background_alpha", slider=True)
        layout.operator("mocap.open_session", icon="CAMERA_DATA")
        coll = bpy.data.collections.get("Mocap Cameras")
        if coll is not None:
            col = layout.column(align=True)
            for ob in coll.objects:
                if ob.type == "CAMERA":
                    icon = "VIEW_CAMERA" if context.scene.camera == ob else "OUTLINER_OB_CAMERA"
                    col.operator("mocap.look_through", text=ob.name, icon=icon).camera = ob.name


classes = (MOCAP_PT_session,)
