"""The Clean Clip operator: thin, as STYLE.md says (poll, properties, one call, errors reported)."""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, FloatProperty, IntProperty

from .. import backend

ERRORS = (ValueError, OSError, backend.BackendError)


class MOCAP_OT_clean_motion(bpy.types.Operator):
    """Clean the active armature's motion into a new armature: feet pinned while in contact
    (detected from height and speed, legs adjusted by IK), optional low-pass filter"""

    bl_idname = "mocap.clean_motion"
    bl_label = "Clean Clip"
    bl_options = {"REGISTER", "UNDO"}

    feet: BoolProperty(name="Pin Feet", default=True, description="Keep feet still while in contact")
    lowpass: FloatProperty(
        name="Low-pass (Hz)",
        default=0.0,
        min=0.0,
        max=60.0,
        description="Butterworth low-pass cutoff, forward and backward; 0 = off",
    )
    contact_height: FloatProperty(
        name="Contact Height",
        default=0.05,
        min=0.001,
        max=0.5,
        unit="LENGTH",
        description="Ankle height above its floor level that counts as contact",
    )
    contact_speed: FloatProperty(
        name="Contact Speed",
        default=0.5,
        min=0.01,
        max=5.0,
        description="Ankle speed (m/s) below which a low foot is planted",
    )
    blend: IntProperty(
        name="Blend Frames",
        default=4,
        min=0,
        max=30,
        description="Frames over which the pin fades in and out",
    )

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        ob = context.view_layer.objects.active
        if ob is None or ob.type != "ARMATURE":
            cls.poll_message_set("select the animated armature to clean")
            return False
        if ob.animation_data is None or ob.animation_data.action is None:
            cls.poll_message_set("the active armature has no animation")
            return False
        return True

    def invoke(self, context: bpy.types.Context, event) -> set[str]:
        return context.window_manager.invoke_props_dialog(self)

    def execute(self, context: bpy.types.Context) -> set[str]:
        from . import work

        try:
            work.clean_armature(
                context,
                context.view_layer.objects.active,
                feet=self.feet,
                lowpass=self.lowpass,
                contact_height=self.contact_height,
                contact_speed=self.contact_speed,
                blend=self.blend,
                report=self.report,
            )
        except ERRORS as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        return {"FINISHED"}


classes = (MOCAP_OT_clean_motion,)
