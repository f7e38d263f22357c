"""The Apply Motion to Rig operator: thin, as STYLE.md says (poll, properties, one call, errors reported)."""

from __future__ import annotations

import bpy
from bpy.props import EnumProperty, IntProperty, StringProperty

from .. import backend

ERRORS = (ValueError, OSError, backend.BackendError)


def _map_items(self, context):
    from . import work

    items = work.map_items()
    _map_items.cache = items  # Blender needs the strings kept alive while the enum is shown
    return items


def _armatures(context: bpy.types.Context) -> list[bpy.types.Object]:
    return [ob for ob in context.scene.objects if ob.type == "ARMATURE"]


class MOCAP_OT_apply_motion_to_rig(bpy.types.Operator):
    """Bake an armature's motion (the tracked or imported one) onto a character rig: Rigify metarig,
    Mixamo, MPFB2 or any rig with a name map; the rest-pose difference (A-pose / T-pose) is handled"""

    bl_idname = "mocap.apply_motion_to_rig"
    bl_label = "Apply Motion to Rig"
    bl_options = {"REGISTER", "UNDO"}

    source: StringProperty(name="Motion", description="Armature whose animation is applied (the tracked one)")
    target: StringProperty(name="Rig", description="The character rig that receives the motion")
    name_map: EnumProperty(
        name="Name Map",
        items=_map_items,
        description="Which rig bone follows which tracked joint (assets/rig_maps)",
    )
    frame_start: IntProperty(
        name="Start", default=0, min=0, description="First frame (0: the source action's)"
    )
    frame_end: IntProperty(name="End", default=0, min=0, description="Last frame (0: the source action's)")

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        if len(_armatures(context)) < 2:
            cls.poll_message_set("needs two armatures: the tracked motion and a rig to apply it to")
            return False
        return True

    def invoke(self, context: bpy.types.Context, event) -> set[str]:
        arms = _armatures(context)
        active = context.view_layer.objects.active
        target = active if active in arms and "mocap_source" not in active else None
        sources = [ob for ob in arms if "mocap_source" in ob and ob is not target]
        others = [ob for ob in arms if ob is not target]
        if not self.source and (sources or others):
            self.source = (sources or others)[0].name
        if not self.target:
            rest = [ob for ob in arms if ob.name != self.source]
            self.target = (target or (rest[0] if rest else arms[0])).name
        return context.window_manager.invoke_props_dialog(self)

    def draw(self, context: bpy.types.Context) -> None:
        layout = self.layout
        layout.prop_search(self, "source", context.scene, "objects", icon="ARMATURE_DATA")
        layout.prop_search(self, "target", context.scene, "objects", icon="OUTLINER_OB_ARMATURE")
        layout.prop(self, "name_map")
        row = layout.row(align=True)
        row.prop(self, "frame_start")
        row.prop(self, "frame_end")

    def execute(self, context: bpy.types.Context) -> set[str]:
        from . import work

        source, target = context.scene.objects.get(self.source), context.scene.objects.get(self.target)
        try:
            work.apply_motion(context, source, target, name_map=self.name_map, frame_start=self.frame_start,
                              frame_end=self.frame_end, report=self.report)  # fmt: skip
        except ERRORS as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        return {"FINISHED"}


classes = (MOCAP_OT_apply_motion_to_rig,)
