"""Import / export operators (File > Import / Export and the Mocap side bar): thin, as STYLE.md says."""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ExportHelper, ImportHelper

from .. import backend, polls

ERRORS = (ValueError, OSError, backend.BackendError)


class _ImportMotion(ImportHelper):
    scale: FloatProperty(name="Scale", description="Extra scale (files are read in metres)",
                         min=1e-4, max=1e4, default=1.0)
    file_frame_start: IntProperty(name="First File Frame", min=0, default=0,
                                  description="First frame of the file to import (0-based)")
    file_frame_end: IntProperty(name="End File Frame", min=0, default=0,
                                description="File frame to stop before (0 = to the end)")
    frame_start: IntProperty(name="Start Frame", default=1, description="Scene frame of the first frame")
    update_scene_fps: BoolProperty(name="Scene Frame Rate", default=True,
                                   description="Set the scene's frame rate to the file's")
    use_selected_mesh: BoolProperty(name="Drive Selected Mesh", default=True,
                                    description="The armature deforms the selected (skinned) mesh")
    rotation_mode: EnumProperty(name="Rotation", default="QUATERNION", items=[
        ("QUATERNION", "Quaternion", "Quaternion keys (no gimbal lock)"),
        ("XYZ", "Euler XYZ", ""), ("XZY", "Euler XZY", ""), ("YXZ", "Euler YXZ", ""),
        ("YZX", "Euler YZX", ""), ("ZXY", "Euler ZXY", ""), ("ZYX", "Euler ZYX", "")])

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return polls.editable_scene(cls, context)

    def execute(self, context: bpy.types.Context) -> set[str]:
        from . import work

        kw = self.as_keywords(ignore=("filter_glob", "check_existing"))
        try:
            work.load(context, report=self.report, **kw)
        except ERRORS as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        return {"FINISHED"}


class MOCAP_OT_import_bvh(_ImportMotion, bpy.types.Operator):
    """Import a BVH file as an animated armature (frame rate and scale handled)"""

    bl_idname = "mocap.import_bvh"
    bl_label = "Import BVH (Mocap)"
    bl_options = {"REGISTER", "UNDO", "PRESET"}
    filename_ext = ".bvh"
    filter_glob: StringProperty(default="*.bvh", options={"HIDDEN"})
    units: EnumProperty(name="File Units", default="cm", items=[
        ("cm", "Centimetres", "offsets in cm (MotionBuilder, CMU conversions)"),
        ("m", "Metres", ""), ("mm", "Millimetres", "")])


class MOCAP_OT_import_amc(_ImportMotion, bpy.types.Operator):
    """Import an ASF/AMC motion (CMU format) as an animated armature"""

    bl_idname = "mocap.import_amc"
    bl_label = "Import ASF/AMC (Mocap)"
    bl_options = {"REGISTER", "UNDO", "PRESET"}
    filename_ext = ".amc"
    filter_glob: StringProperty(default="*.amc", options={"HIDDEN"})
    asf: StringProperty(name="ASF", subtype="FILE_PATH", description="Skeleton (empty: the .asf beside it)")
    fps: FloatProperty(name="Frame Rate", min=0.0, max=1000.0, default=0.0,
                       description="Frames per second of the AMC. 0: the rate the file states (our AMC "
                       "files: a '# fps' line), else the scene's (CMU clips are 120)")


class _ExportMotion(ExportHelper):
    frame_start: IntProperty(name="Start", default=0, min=0,
                             description="First frame (0: the action's, else the scene's)")
    frame_end: IntProperty(name="End", default=0, min=0,
                           description="Last frame (0: the action's, else the scene's)")
    fmt = ""

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        ob = context.view_layer.objects.active
        return (ob is not None and ob.type == "ARMATURE") or polls.refuse(cls, "Select an armature to export")

    def execute(self, context: bpy.types.Context) -> set[str]:
        from . import work

        try:
            work.save(context, self.filepath, report=self.report, fmt=self.fmt,
                      frame_start=self.frame_start, frame_end=self.frame_end)
        except ERRORS as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        return {"FINISHED"}


class MOCAP_OT_export_bvh(_ExportMotion, bpy.types.Operator):
    """Export the active armature's animation to BVH"""

    bl_idname = "mocap.export_bvh"
    bl_label = "Export BVH (Mocap)"
    filename_ext = ".bvh"
    filter_glob: StringProperty(default="*.bvh", options={"HIDDEN"})
    fmt = "bvh"


class MOCAP_OT_export_amc(_ExportMotion, bpy.types.Operator):
    """Export the active armature's animation to ASF/AMC (the .asf is written beside the .amc)"""

    bl_idname = "mocap.export_amc"
    bl_label = "Export ASF/AMC (Mocap)"
    filename_ext = ".amc"
    filter_glob: StringProperty(default="*.amc", options={"HIDDEN"})
    fmt = "amc"


def _subject_to_export(context: bpy.types.Context):
    """(mesh, armature): the active mesh if an armature deforms it, else the scene's Mocap subject."""
    from ..subject import work as subject_work
    from . import scene_export

    ob = context.view_layer.objects.active
    mesh = ob if ob is not None and ob.type == "MESH" else subject_work.subject_objects(context)[0]
    arm = scene_export.driving_armature(mesh) if mesh is not None else None
    return mesh, arm


class MOCAP_OT_export_subject(ExportHelper, bpy.types.Operator):
    """Export the subject (skinned, textured) with its animation as FBX or glTF (Blender's exporters)"""

    bl_idname = "mocap.export_subject"
    bl_label = "Export Subject (FBX / glTF)"
    filename_ext = ".fbx"
    filter_glob: StringProperty(default="*.fbx;*.glb;*.gltf", options={"HIDDEN"})
    file_format: EnumProperty(name="Format", default="fbx", items=[
        ("fbx", "FBX", "Autodesk FBX (MotionBuilder, Maya, Unreal, Unity)"),
        ("glb", "glTF Binary (.glb)", "one file with the texture inside"),
        ("gltf", "glTF Separate (.gltf)", "JSON, binary buffer and texture files")])

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        mesh, arm = _subject_to_export(context)
        if arm is None:
            cls.poll_message_set("Select a mesh driven by an armature (e.g. the tracked subject)")
        return arm is not None

    def check(self, context: bpy.types.Context) -> bool:
        import os

        self.filename_ext = "." + self.file_format
        base, ext = os.path.splitext(self.filepath)
        if ext.lower() != self.filename_ext:
            self.filepath = base + self.filename_ext
            return True
        return False

    def execute(self, context: bpy.types.Context) -> set[str]:
        from . import scene_export

        mesh, arm = _subject_to_export(context)
        try:
            scene_export.export_subject(context, mesh, arm, self.filepath, self.file_format)
        except ERRORS as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, f"wrote {self.filepath} ({mesh.name} driven by {arm.name})")
        return {"FINISHED"}


def menu_import(self, context: bpy.types.Context) -> None:
    self.layout.operator(MOCAP_OT_import_bvh.bl_idname, text="Motion Capture BVH (.bvh)")
    self.layout.operator(MOCAP_OT_import_amc.bl_idname, text="Motion Capture ASF/AMC (.asf/.amc)")


def menu_export(self, context: bpy.types.Context) -> None:
    self.layout.operator(MOCAP_OT_export_bvh.bl_idname, text="Motion Capture BVH (.bvh)")
    self.layout.operator(MOCAP_OT_export_amc.bl_idname, text="Motion Capture ASF/AMC (.asf/.amc)")
    self.layout.operator(MOCAP_OT_export_subject.bl_idname, text="Motion Capture Subject (.fbx/.glb)")


classes = (MOCAP_OT_import_bvh, MOCAP_OT_import_amc, MOCAP_OT_export_bvh, MOCAP_OT_export_amc,
           MOCAP_OT_export_subject)
