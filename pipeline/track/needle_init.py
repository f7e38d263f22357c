"""A needle body fitted to one observed frame with the pose known (thesis 4.3.1 / 4.4.1).

``mocap init --body needle`` no longer stops here: :func:`pipeline.track.init.fit_needle_body` fits
the needles over the shape frames and refits the poses on the needle body (issue 16). This is the
one-frame fit as the thesis runs it, with the pose given (``mocap bench needle``, the tests). The
frame is observed at tracking resolution by background subtraction
(:class:`pipeline.observe.observations.Observer`) and the needle lengths are fitted to its silhouettes
by :func:`pipeline.body.needle_fit.fit_needles` (discrete energy eq. 4.3.1 and / or continuous energy
eq. 4.3.2). The result can be written as a needle SUBJECT folder
(:func:`pipeline.body.needle.save_needle_subject`).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.body.loader import Body
from pipeline.body.needle import (
    DEFAULT_SEGMENTS,
    NeedleLayout,
    NeedleSegment,
    needle_layout,
    save_needle_subject,
)
from pipeline.body.needle_fit import FitInfo, NeedleFitConfig, fit_needles
from pipeline.body.skeleton import BodySkeleton, load_skeleton
from pipeline.camera.model import Camera
from pipeline.core.progress import Progress
from pipeline.observe.observations import ObservationConfig, Observer
from pipeline.track.run import open_session

log = logging.getLogger(__name__)


@dataclass
class NeedleFitResult:
    """The fitted needle subject.

    Attributes
    ----------
    layout : the needle layout; lengths : (N,) fitted needle lengths, metres.
    body : the :class:`~pipeline.body.loader.Body` (kind ``"needle"``) with ``initial_pose = pose``.
    infos : one :class:`FitInfo` per fit stage.
    folder : where the subject was saved (``None`` unless ``out`` was given).
    """

    layout: NeedleLayout
    lengths: np.ndarray
    body: Body
    infos: list[FitInfo]
    folder: Path | None = None

    @property
    def xor_per_view(self) -> list[int]:
        """Residual non-overlap (pixels) per view after the last stage."""
        return self.infos[-1].xor_after


def fit_needle_subject(
    session: object,
    frame: int,
    pose: np.ndarray,
    *,
    skeleton: BodySkeleton | None = None,
    method: str = "powell",
    masks: np.ndarray | None = None,
    cameras: Sequence[Camera] | None = None,
    long_side: int = 320,
    segments: Sequence[NeedleSegment] = DEFAULT_SEGMENTS,
    config: NeedleFitConfig | None = None,
    weights: str = "rigid",
    out: str | os.PathLike | None = None,
    progress: Progress | None = None,
) -> NeedleFitResult:
    """Fit a needle body to one frame of a session with the pose known (``mocap init --body needle``).

    Parameters
    ----------
    session : a SESSION folder, an open :class:`pipeline.io.session.Session` or a
        :class:`pipeline.observe.observations.Observer`; its frame ``frame`` is observed at tracking
        resolution (``long_side``, or the Observer's) by background subtraction, unless ``masks`` and
        ``cameras`` are given.
    frame : the frame index.
    pose : (D,) the pose of that frame (from the hierarchical pose fit), for ``skeleton``.
    skeleton : the skeleton with the subject's proportions (default: the default skeleton).
    method : ``"powell"`` (discrete energy eq. 4.3.1, the default: the thesis' faster fit),
        ``"lm"`` (continuous energy eq. 4.3.2) or ``"lm+powell"`` (continuous, then discrete).
    masks, cameras : observed silhouettes (n_views, H, W) and their cameras, bypassing the session.
    long_side : tracking resolution, pixels (longer image side).
    segments : the needle segments.
    config : :class:`NeedleFitConfig`.
    weights : skin weights of the saved mesh, ``"rigid"`` or ``"smooth"``.
    out : if given, the needle SUBJECT folder to write (:func:`pipeline.body.needle.save_needle_subject`)
        with ``initial_pose = pose``; ``mocap track --subject out`` then loads it.

    Returns
    -------
    :class:`NeedleFitResult`.
    """
    sk = skeleton or load_skeleton()
    pose = sk.check_poses(pose, "pose")[0]
    if masks is None or cameras is None:
        if hasattr(session, "observe") and hasattr(session, "cameras"):
            observer = session  # an Observer already set up by the caller
        else:
            sess = open_session(session) if isinstance(session, (str, os.PathLike)) else session
            observer = Observer(sess, ObservationConfig(long_side=long_side))  # type: ignore[arg-type]
        obs = observer.observe(int(frame), colour=False)  # type: ignore[attr-defined]
        masks, cameras = obs.masks, observer.cameras
    layout = needle_layout(sk, segments)
    L, infos = fit_needles(layout, pose, cameras, masks, method=method, config=config, progress=progress)
    body = Body(sk, layout.mesh(L, weights=weights), "needle", pose)
    folder = None
    if out is not None:
        extra = {"frame": int(frame), "stages": [i.to_dict() for i in infos]}
        folder = save_needle_subject(layout, L, out, pose, weights=weights, extra=extra)
        body = Body(sk, body.mesh, "needle", pose, folder)
    log.info("needle fit (%s): residual XOR per view %s", method, infos[-1].xor_after)
    return NeedleFitResult(layout, L, body, infos, folder)
