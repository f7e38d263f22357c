"""Subject operators: build / load the shape space, make the subject, fit it automatically."""

from __future__ import annotations

import os

import bpy

from .. import backend, polls
from ..jobs import JobOperator

ERRORS = (ValueError, OSError, ImportError, backend.BackendError)


class MOCAP_OT_build_shape_space(JobOperator, bpy.types.Operator):
    """Build the PCA shape space from MakeHuman bodies in the background (mocap shape-space build)"""

    bl_idname = "mocap.build_shape_space"
    bl_label = "Build Shape Space"
    kind = "shape_space"

    grid: bpy.props.IntProperty(name="Levels", min=2, max=3, default=3,
                                description="Levels per property (3: 6561 bodies; 2: 256, quick)")
    subset: bpy.props.IntProperty(name="Subset", min=0, default=0,
                                  description="Random subset of that many grid bodies (0: all)")
    components: bpy.props.IntProperty(name="Components", min=1, max=100, default=25)

    def job_settings(self, context: bpy.types.Context):
        return context.scene.mocap.subject

    def job_argv(self, context: bpy.types.Context) -> list[str]:
        path = context.scene.mocap.subject.shape_space_path
        argv = ["shape-space", "build", "--grid", str(self.grid), "--components", str(self.components)]
        argv += ["--subset", str(self.subset)] if self.subset else []
        return argv + (["--out", bpy.path.abspath(path), "--force"] if path else [])

    def finish(self, context: bpy.types.Context) -> None:
        from . import work

        work.forget_space(context.scene.mocap.subject.shape_space_path)


class MOCAP_OT_load_shape_space(bpy.types.Operator):
    """Load the shape space (the file above, or the cache's) and report its feature ranges"""

    bl_idname = "mocap.load_shape_space"
    bl_label = "Load Shape Space"

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return context.scene is not None and polls.job_idle(cls, "shape_space")

    def execute(self, context: bpy.types.Context) -> set[str]:
        from . import work

        st = context.scene.mocap.subject
        try:
            text = work.describe(context, st.shape_space_path)
        except ERRORS as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, text)
        return {"FINISHED"}


class MOCAP_OT_make_subject(bpy.types.Operator):
    """Create the rigged subject from the shape space and the feature sliders (or a subject folder)"""

    bl_idname = "mocap.make_subject"
    bl_label = "Make Subject"
    bl_options = {"REGISTER", "UNDO"}

    from_folder: bpy.props.BoolProperty(name="From Subject Folder", default=False)

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        # the fit writes the subject folder, a shape-space build the shape space
        return polls.editable_scene(cls, context) and polls.job_idle(cls, "init") and polls.job_idle(
            cls, "shape_space")

    def execute(self, context: bpy.types.Context) -> set[str]:
        from . import work

        st = context.scene.mocap.subject
        try:
            if self.from_folder:
                feats = work.read_subject_features(st.subject_dir)
                live, st.live = st.live, False  # set the sliders without reshaping
                for key in ("height", "weight", "muscle", "gender", "shape"):
                    if key in feats:
                        setattr(st, key, feats[key])
                st.live = live
                work.remove_subject(context)
                work.load_subject_folder(context, st.subject_dir)
            else:
                mesh, arm = work.subject_objects(context)
                if mesh is None or not work.reshape(context, st.shape_space_path, work.features_of(st)):
                    work.build_subject(context, st.shape_space_path, work.features_of(st))
        except ERRORS as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        return {"FINISHED"}


class MOCAP_OT_fit_subject(JobOperator, bpy.types.Operator):
    """Fit the subject's shape and first pose to the session automatically (mocap init), in the background"""

    bl_idname = "mocap.fit_subject"
    bl_label = "Fit Automatically"
    kind = "init"

    @classmethod
    def ready(cls, context: bpy.types.Context) -> bool:
        m = context.scene.mocap
        return polls.filled(cls, (m.session.session_dir, "session folder (Session panel)"),
                            (m.subject.subject_dir, "subject folder the fit writes to"))

    def job_settings(self, context: bpy.types.Context):
        return context.scene.mocap.subject

    def job_argv(self, context: bpy.types.Context) -> list[str]:
        m = context.scene.mocap
        session = bpy.path.abspath(m.session.session_dir) if m.session.session_dir else ""
        if not session or not os.path.isdir(session):
            raise FileNotFoundError(f"{session or '(none)'}: choose an existing session folder")
        if not m.subject.subject_dir:
            raise ValueError("choose the subject folder the fit writes to")
        argv = ["init", session, "--out", bpy.path.abspath(m.subject.subject_dir),
                "--frame", str(m.subject.fit_frame), "--body", m.subject.body,
                "--particles", str(m.subject.fit_particles), "--layers", str(m.subject.fit_layers)]
        if m.subject.shape_space_path:
            argv += ["--shape-space", bpy.path.abspath(m.subject.shape_space_path)]
        if m.session.calibration_path:
            argv += ["--calibration", bpy.path.abspath(m.session.calibration_path)]
        return argv

    def finish(self, context: bpy.types.Context) -> None:
        if bpy.ops.mocap.make_subject(from_folder=True) != {"FINISHED"}:
            raise ValueError("the fitted subject could not be loaded")


classes = (MOCAP_OT_build_shape_space, MOCAP_OT_load_shape_space, MOCAP_OT_make_subject, MOCAP_OT_fit_subject)
