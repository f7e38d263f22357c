"""Mocap side bar > Subject."""

from __future__ import annotations

import bpy

from .. import ui
from ..ui import draw_job


class MOCAP_PT_subject(ui.MocapSubPanel, bpy.types.Panel):
    bl_label = "Subject"
    bl_idname = "MOCAP_PT_subject"

    def draw(self, context: bpy.types.Context) -> None:
        st = context.scene.mocap.subject
        layout = self.layout
        row = layout.row(align=True)
        row.prop(st, "shape_space_path")
        row.operator("mocap.load_shape_space", text="", icon="FILE_TICK")
        row.operator("mocap.build_shape_space", text="", icon="FILE_REFRESH")
        layout.prop(st, "subject_dir")
        col = layout.column(align=True)
        for name in ("height", "weight", "gender", "muscle", "shape"):
            col.prop(st, name, slider=True)
        row = layout.row(align=True)
        row.prop(st, "live", toggle=True)
        row.operator("mocap.make_subject", icon="OUTLINER_OB_ARMATURE").from_folder = False
        op = layout.operator("mocap.make_subject", text="Load Subject Folder", icon="FILE_FOLDER")
        op.from_folder = True
        box = layout.box()
        row = box.row(align=True)
        row.prop(st, "fit_frame")
        row.prop(st, "body", text="")
        row = box.row(align=True)
        row.prop(st, "fit_particles")
        row.prop(st, "fit_layers")
        box.operator("mocap.fit_subject", icon="MOD_ARMATURE")  # its poll greys it and says why
        draw_job(box, st, "init")


classes = (MOCAP_PT_subject,)
