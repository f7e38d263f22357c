"""Live reshaping: the feature sliders' update callback."""

from __future__ import annotations

import logging

import bpy

log = logging.getLogger(__name__)


def on_feature_changed(settings, context: bpy.types.Context) -> None:
    """Reshape the scene's subject when a slider moves (silently nothing without a subject or space)."""
    if not settings.live:
        return
    from . import work

    mesh, _ = work.subject_objects(context)
    if mesh is None:
        return
    from .. import backend

    try:
        work.reshape(context, settings.shape_space_path, work.features_of(settings))
    except (ValueError, OSError, ImportError, backend.BackendError) as exc:  # a callback cannot report
        log.warning("cannot reshape the subject: %s", exc)
