"""Session operators: open a calibration/session as cameras with footage; look through a camera."""

from __future__ import annotations

import bpy

from .. import adapters, backend, polls

ERRORS = (ValueError, OSError, backend.BackendError)


class MOCAP_OT_open_session(bpy.types.Operator):
    """Create one Blender camera per calibrated camera (intrinsics, extrinsics) with its footage"""

    bl_idname = "mocap.open_session"
    bl_label = "Open Session"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        if not polls.editable_scene(cls, context):
            return False
        st = context.scene.mocap.session
        return polls.filled(cls, (st.session_dir or st.calibration_path, "session folder"))

    def execute(self, context: bpy.types.Context) -> set[str]:
        from . import work

        st = context.scene.mocap.session
        try:
            work.open_session(context, st.session_dir, st.calibration_path, st.load_footage,
                              st.background_alpha, st.set_resolution, report=self.report)
        except ERRORS as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        return {"FINISHED"}


class MOCAP_OT_look_through(bpy.types.Operator):
    """Make the active camera the scene camera and set the render size to its calibrated size"""

    bl_idname = "mocap.look_through"
    bl_label = "Look Through"
    bl_options = {"REGISTER", "UNDO"}

    camera: bpy.props.StringProperty(name="Camera", description="Camera object (empty: the active one)")

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        if context.scene is None or not any(o.type == "CAMERA" for o in context.scene.objects):
            return polls.refuse(cls, "No camera in the scene: Open Session first")
        return True

    def execute(self, context: bpy.types.Context) -> set[str]:
        ob = bpy.data.objects.get(self.camera) if self.camera else context.view_layer.objects.active
        if ob is None or ob.type != "CAMERA":
            self.report({"ERROR"}, "select a camera")
            return {"CANCELLED"}
        context.scene.camera = ob
        adapters.set_render_size(context.scene, ob)
        for area in context.screen.areas if context.screen else ():
            if area.type == "VIEW_3D":
                area.spaces.active.region_3d.view_perspective = "CAMERA"
        return {"FINISHED"}


classes = (MOCAP_OT_open_session, MOCAP_OT_look_through)
