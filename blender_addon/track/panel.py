"""Mocap side bar > Track."""

from __future__ import annotations

import bpy

from .. import ui
from ..ui import draw_job


class MOCAP_PT_track(ui.MocapSubPanel, bpy.types.Panel):
    bl_label = "Track"
    bl_idname = "MOCAP_PT_track"

    def draw(self, context: bpy.types.Context) -> None:
        t = context.scene.mocap.track
        layout = self.layout
        layout.prop(t, "out_dir")
        layout.prop(t, "optimiser")
        row = layout.row(align=True)
        row.prop(t, "particles")
        row.prop(t, "layers")
        if t.optimiser == "cmaes":
            layout.prop(t, "popsize")
        col = layout.column(heading="Likelihoods", align=True)
        col.prop(t, "likelihood")
        row = layout.row(align=True)
        row.label(text="Frames")
        row.prop(t, "frame_start", text="")
        row.prop(t, "frame_end", text="")
        layout.prop(t, "overlay")
        row = layout.row(align=True)  # greyed by the operator's poll, which says why
        row.operator("mocap.track", icon="PLAY").resume = False
        row.operator("mocap.track", text="Resume", icon="FF").resume = True
        draw_job(layout, t, "track")


classes = (MOCAP_PT_track,)
