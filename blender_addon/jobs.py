"""Background pipeline jobs driven from Blender: a modal operator polling a subprocess on a timer.

:class:`JobOperator` is the shared base of the operators that run ``mocap init``, ``mocap track``
and ``mocap shape-space build``. In the UI (``invoke``) it starts the job, returns
``{'RUNNING_MODAL'}`` and polls it every :data:`POLL_SECONDS` from a window-manager timer, so Blender
stays responsive; progress goes to the status bar (``workspace.status_text_set``), the window
manager's progress indicator and the sub-panel's progress bar; Esc or the Cancel button
(``mocap.cancel_job``) stops it. Headless (``blender -b``, the bpy module, or ``execute`` from a
script) it runs the same job to the end, blocking. When the job succeeds, ``finish`` imports the
result.
"""

from __future__ import annotations

import os
import time

import bpy

from . import backend, polls, preferences

POLL_SECONDS = 0.25


class JobOperator:
    """Mixin for ``bpy.types.Operator`` subclasses; subclasses set :attr:`kind` and implement
    :meth:`job_argv`, :meth:`job_settings` and :meth:`finish`."""

    kind = "job"
    _timer = None

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return polls.editable_scene(cls, context) and polls.job_idle(cls, cls.kind) and cls.ready(context)

    # ---- to implement
    @classmethod
    def ready(cls, context: bpy.types.Context) -> bool:
        """Whether the settings the job needs are filled in (``polls.refuse`` with a reason if not)."""
        return True

    def job_argv(self, context: bpy.types.Context) -> list[str]:
        """The ``mocap`` command line (without ``mocap``); raise ``ValueError`` on bad settings."""
        raise NotImplementedError

    def job_settings(self, context: bpy.types.Context):
        """The PropertyGroup with ``running``, ``progress``, ``status``."""
        raise NotImplementedError

    def finish(self, context: bpy.types.Context) -> None:
        """Import what the finished job wrote (may raise ``ValueError`` / ``OSError``)."""

    # ---- machinery
    def _start(self, context: bpy.types.Context) -> backend.PipelineJob:
        running = backend.JOBS.get(self.kind)
        if running is not None and running.poll() is None:
            raise ValueError(f"a {self.kind} job is already running; cancel it first")
        argv = self.job_argv(context)
        prefs = preferences.get_preferences(context)
        python = backend.pipeline_python(prefs.python_path if prefs else "")
        logs = preferences.cache_folder(context, "logs")
        log_path = os.path.join(logs, f"{self.kind}-{int(time.time())}.log")
        job = backend.PipelineJob(python, argv, log_path)
        backend.JOBS[self.kind] = job
        st = self.job_settings(context)
        st.running, st.progress, st.status = True, 0.0, f"{self.kind}: started"
        return job

    def _end(self, context: bpy.types.Context, job: backend.PipelineJob) -> set[str]:
        st = self.job_settings(context)
        st.running = False
        backend.JOBS.pop(self.kind, None)
        if context.workspace is not None:
            context.workspace.status_text_set(None)
        context.window_manager.progress_end()
        if job.cancelled:
            st.status = f"{self.kind}: cancelled (Resume continues from the last checkpoint)"
            self.report({"WARNING"}, st.status)
            return {"CANCELLED"}
        error = job.error()
        if error:
            st.status = f"{self.kind} failed: {error}"
            self.report({"ERROR"}, f"{st.status} (log: {job.log_path})")
            return {"CANCELLED"}
        try:
            self.finish(context)
        except (ValueError, OSError, backend.BackendError) as exc:
            st.status = f"{self.kind}: finished, but its result could not be loaded: {exc}"
            self.report({"ERROR"}, st.status)
            return {"CANCELLED"}
        st.progress, st.status = 1.0, f"{self.kind}: done"
        self.report({"INFO"}, st.status)
        return {"FINISHED"}

    def _update(self, context: bpy.types.Context, job: backend.PipelineJob) -> None:
        st = self.job_settings(context)
        st.progress = job.fraction
        text = f"{self.kind}: {job.done}/{job.total}" if job.total else f"{self.kind}: starting..."
        st.status = text
        context.window_manager.progress_update(int(1000 * job.fraction))
        if context.workspace is not None:
            context.workspace.status_text_set(f"Mocap {text}  (Esc or Cancel to stop)")
        for area in context.screen.areas if context.screen else ():
            if area.type == "VIEW_3D":
                area.tag_redraw()

    def execute(self, context: bpy.types.Context) -> set[str]:
        """Run the job to the end (headless, scripts); progress through the window manager."""
        try:
            job = self._start(context)
        except (ValueError, OSError, backend.BackendError) as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        context.window_manager.progress_begin(0, 1000)
        while job.poll() is None:
            time.sleep(POLL_SECONDS)
            self._update(context, job)
        job.wait()
        return self._end(context, job)

    def invoke(self, context: bpy.types.Context, event) -> set[str]:
        if bpy.app.background or context.window is None:
            return self.execute(context)
        try:
            self._job = self._start(context)
        except (ValueError, OSError, backend.BackendError) as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        context.window_manager.progress_begin(0, 1000)
        self._timer = context.window_manager.event_timer_add(POLL_SECONDS, window=context.window)
        context.window_manager.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context: bpy.types.Context, event) -> set[str]:
        job = self._job
        if event.type == "ESC" and event.value == "PRESS":
            job.cancel()
        if event.type != "TIMER" and not job.cancelled:
            return {"PASS_THROUGH"}
        self._update(context, job)
        if job.poll() is None:
            return {"PASS_THROUGH"}
        context.window_manager.event_timer_remove(self._timer)
        job.wait()
        return self._end(context, job)


class MOCAP_OT_cancel_job(bpy.types.Operator):
    """Stop a running Mocap job (its checkpoints stay, so Resume continues it)"""

    bl_idname = "mocap.cancel_job"
    bl_label = "Cancel"
    bl_options = {"INTERNAL"}

    kind: bpy.props.StringProperty(name="Job", default="track")

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return bool(backend.JOBS) or polls.refuse(cls, "No Mocap job is running")

    def execute(self, context: bpy.types.Context) -> set[str]:
        job = backend.JOBS.get(self.kind)
        if job is None:
            self.report({"WARNING"}, f"no {self.kind} job is running")
            return {"CANCELLED"}
        job.cancel()
        return {"FINISHED"}


classes = (MOCAP_OT_cancel_job,)
