"""What the operators' ``poll`` checks, with the line Blender shows on a greyed button.

``poll_message_set`` (Blender 3.0+) gives a greyed button's tooltip the reason; every refusal here sets
one, so a user who cannot press a button reads why. These checks only look at settings being filled
in and at running jobs; whether a folder exists is left to the operator, which reports it.
"""

from __future__ import annotations

import bpy

from . import backend


def refuse(cls, message: str) -> bool:
    """Set ``message`` as the reason ``cls`` is greyed out; returns False (for ``return refuse(...)``)."""
    if hasattr(cls, "poll_message_set"):
        cls.poll_message_set(message)
    return False


def editable_scene(cls, context: bpy.types.Context) -> bool:
    """The scene exists and is not linked from a library (new objects can be added to it)."""
    scene = context.scene
    if scene is None:
        return refuse(cls, "No scene")
    if scene.library is not None:
        return refuse(cls, f"The scene is linked from {scene.library.filepath}; make it local first")
    return True


def job_idle(cls, kind: str) -> bool:
    """No job of ``kind`` ("track", "init", "shape_space") is running."""
    job = backend.JOBS.get(kind)
    if job is not None and job.poll() is None:
        return refuse(cls, f"A {kind} job is running: wait for it or cancel it")
    return True


def filled(cls, *settings: tuple[str, str]) -> bool:
    """Every ``(value, label)`` setting is non-empty, e.g. ``(st.session_dir, "session folder")``."""
    for value, label in settings:
        if not value:
            return refuse(cls, f"Choose the {label} first")
    return True
