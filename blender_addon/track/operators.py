"""Track operator: ``mocap track`` in the background (modal, timer-polled), then import the motion."""

from __future__ import annotations

import os

import bpy

from .. import polls
from ..jobs import JobOperator


def _folder(path: str, what: str, must_exist: bool = True) -> str:
    if not path:
        raise ValueError(f"choose the {what} folder")
    path = bpy.path.abspath(path)
    if must_exist and not os.path.isdir(path):
        raise FileNotFoundError(f"{path}: no such {what} folder")
    return path


class MOCAP_OT_track(JobOperator, bpy.types.Operator):
    """Track the session's frames in the background (mocap track) and import the animation"""

    bl_idname = "mocap.track"
    bl_label = "Track"
    bl_options = {"REGISTER"}
    kind = "track"

    resume: bpy.props.BoolProperty(name="Resume", default=False,
                                   description="Continue a cancelled or killed run from its checkpoint")

    @classmethod
    def ready(cls, context: bpy.types.Context) -> bool:
        m = context.scene.mocap  # the subject and output folders are checked (and named) by job_argv
        t = m.track
        if t.optimiser == "cmaes" and t.popsize > t.particles * t.layers:
            return polls.refuse(cls, f"Population {t.popsize} is more than particles x layers "
                                f"({t.particles * t.layers}), the evaluations per frame")
        return polls.filled(cls, (m.session.session_dir, "session folder (Session panel)")) and (
            bool(t.likelihood) or polls.refuse(cls, "Choose at least one likelihood"))

    def job_settings(self, context: bpy.types.Context):
        return context.scene.mocap.track

    def job_argv(self, context: bpy.types.Context) -> list[str]:
        m = context.scene.mocap
        t = m.track
        session = _folder(m.session.session_dir, "session")
        subject = _folder(m.subject.subject_dir, "subject")
        out = _folder(t.out_dir, "output", must_exist=False)
        if not t.likelihoods():
            raise ValueError("choose at least one likelihood")
        argv = ["track", session, "--subject", subject, "--out", out, "--particles", str(t.particles),
                "--layers", str(t.layers), "--likelihood", "+".join(t.likelihoods()),
                "--optimiser", t.optimiser]
        if t.optimiser == "cmaes":
            argv += ["--popsize", str(t.popsize)]
        if m.session.calibration_path:
            argv += ["--calibration", bpy.path.abspath(m.session.calibration_path)]
        if t.frame_start or t.frame_end:
            argv += ["--frames", f"{t.frame_start}:{t.frame_end or ''}"]
        return argv + (["--overlay"] if t.overlay else []) + (["--resume"] if self.resume else [])

    def finish(self, context: bpy.types.Context) -> None:
        from ..io_motion import work
        from ..subject import work as subject_work

        out = bpy.path.abspath(context.scene.mocap.track.out_dir)
        subject_work.select_subject_mesh(context)
        work.load(context, os.path.join(out, "motion.bvh"), report=self.report,
                  frame_start=context.scene.frame_start + context.scene.mocap.track.frame_start,
                  update_scene_fps=True, use_selected_mesh=True)


classes = (MOCAP_OT_track,)
