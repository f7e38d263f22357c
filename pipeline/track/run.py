"""``track_session``: the whole of ``mocap track`` as one function (used by the CLI, the batch script
``scripts/track.py`` and the Blender add-on)."""

from __future__ import annotations

import logging
import os
from dataclasses import replace
from pathlib import Path

import numpy as np

from pipeline.body.loader import load_body
from pipeline.body.start_poses import read_start_poses
from pipeline.core.atomic import check_output_path, locked_folder
from pipeline.core.errors import InputError
from pipeline.core.progress import Progress
from pipeline.io.motion import parse_frame_range
from pipeline.io.session import Session
from pipeline.observe.keypoints import load_session_keypoints
from pipeline.observe.landmark_model import load_offsets
from pipeline.observe.observations import ObservationConfig, Observer
from pipeline.track import SMOOTHING
from pipeline.track.anchor import Plan, plan_direction
from pipeline.track.bidirectional import smooth_record
from pipeline.track.outputs import write_outputs
from pipeline.track.tracker import TrackConfig, Tracker, TrackRecord

log = logging.getLogger(__name__)


def open_session(path: str | os.PathLike, *, calibration: str | os.PathLike | None = None) -> Session:
    """Open a session, tolerating codec padding of up to 8 pixels (real cameras: Pose2Sim demo)."""
    return Session.open(path, calibration=calibration, allow_crop=8)


def track_session(
    session_path: str | os.PathLike,
    subject: str | os.PathLike,
    out: str | os.PathLike,
    config: TrackConfig | None = None,
    *,
    frames: str = ":",
    resume: bool = False,
    overlay: bool = False,
    calibration: str | os.PathLike | None = None,
    progress: Progress | None = None,
    direction: str = "auto",
    smooth: str = "rts",
) -> dict:
    """Track a session and write the outputs of DESIGN.md section 7 into ``out``.

    ``direction`` (pipeline/track/anchor.py, ``plan_direction``): ``forward`` from the range's first
    frame, ``both`` ways from the subject's anchor frame, or ``auto`` (both when the anchor lies inside
    the range after its first frame). ``smooth``: ``rts`` runs the spread-weighted two-pass smoother
    over the tracked poses (pipeline/track/rts_smoother.py) before the outputs, ``none`` does not.

    Everything that can be refused is checked before any tracking, and ``out`` is created only after:
    the output path, the session (calibration against the images: camera count, sizes, units; every
    frame of the range readable, no gaps; videos decodable to the range's last frame; clean plates),
    the ground truth, the subject (and that its first pose is seen by some camera), the settings, the
    frame range. ``out`` is then locked (``out/.lock``): a second run into it is refused.

    Returns
    -------
    The report (also written to ``out/report.json``); with ground truth (``SESSION/gt/joints.csv``) it
    includes the MPJPE summary.
    """
    config = config or TrackConfig()
    if smooth not in SMOOTHING:
        raise InputError(f"must be one of {', '.join(SMOOTHING)}, not {smooth!r}", field="--smooth")
    out = Path(out)
    check_output_path(out, "--out")
    if out.exists() and not out.is_dir():
        raise InputError("is a file; --out must be a folder", path=out)
    session = open_session(session_path, calibration=calibration)
    if session.n_frames < 1:
        raise InputError("the session has no frames", path=session_path)
    body = load_body(subject)
    start, stop = parse_frame_range(frames, session.n_frames)
    plan = plan_direction(direction, read_start_poses(subject, body.initial_pose), session_path, start, stop)
    if plan.start_pose is not None:
        body = replace(body, initial_pose=plan.start_pose)
    gt = None
    if session.gt_path is not None:
        from pipeline.io.joints_csv import read_joints_csv

        gt = read_joints_csv(session.gt_path)
    session.check_frames(start, stop)
    check_in_view(body, session)
    observer = Observer(
        session, ObservationConfig(long_side=config.long_side, silhouettes=config.silhouettes)
    )
    observer.check_frames(range(start, stop))  # the masks, where they are used
    keypoints = load_session_keypoints(session.root, session.cameras, session.n_frames)
    with locked_folder(out):
        span = (start, stop)
        return _track(session_path, session, observer, keypoints, body, subject, out, config, gt, span,
                      resume, overlay, progress, plan, smooth)  # fmt: skip


def check_in_view(body, session: Session) -> None:
    """Refuse a subject whose first pose no camera sees (wrong units or placement: every frame would
    be tracked against empty images)."""
    from pipeline.body.kinematics import joint_positions

    points = joint_positions(body.initial_pose[None], body.skeleton)[0]  # (J, 3) metres
    for cam in session.cameras:
        uv, depth = cam.project_with_depth(points)
        w, h = cam.size
        inside = (depth > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        if inside.any():
            return
    raise InputError(
        "the subject's first pose projects outside every camera's image: check the calibration "
        "(translations in metres? the right cameras?) and the subject's initial pose",
        path=session.root,
        field="calibration",
    )


def _track(session_path, session, observer, keypoints, body, subject, out, config, gt, span, resume, overlay,
           progress, plan: Plan, smooth: str) -> dict:  # fmt: skip
    """The tracking itself, once every check passed and ``out`` is locked."""
    start, stop = span
    checkpoint = out / "checkpoint.npz"
    if checkpoint.exists() and not resume:
        log.info("starting afresh: removing the old checkpoint %s", checkpoint)
        checkpoint.unlink()
    model_colours = None
    if config.needs_colour and body.kind == "makehuman" and (Path(subject) / "texture.png").is_file():
        from pipeline.texture.model_colours import model_colours_lab  # the blended texture (#8)

        model_colours = model_colours_lab(subject)
        log.info("model colours from %s", Path(subject) / "texture.png")
    tracker = Tracker(observer, body, config, fps=session.fps, model_colours=model_colours,
                      keypoints=keypoints, offsets=load_offsets(subject, body.skeleton))
    tracked = tracker.run(range(start, stop), checkpoint=checkpoint, resume=resume, progress=progress,
                          anchor=plan.anchor)  # fmt: skip
    smoothed = smooth == "rts" and len(tracked.frames) >= 3
    record = smooth_record(tracked, body.skeleton) if smoothed else tracked
    extra: dict = {"session": str(session_path), "subject": str(subject), "direction": plan.direction,
                   "anchor_frame": plan.anchor, "smoothing": "rts" if smoothed else "none"}  # fmt: skip
    if keypoints is not None:
        arr = record.arrays(body.skeleton.n_dofs)
        err = np.concatenate([tracker.keypoint_errors(p[None], int(f))[0].ravel()
                              for f, p in zip(arr["frames"], arr["poses"], strict=True)])
        extra["keypoints"] = {
            "median_px": float(np.nanmedian(err)) if np.isfinite(err).any() else None,
            # from the record, so that a resumed run reports the frames re-initialised before it too
            "reinitialised_frames": [
                int(f) for f, again in zip(record.frames, record.reinitialised, strict=True) if again
            ],
        }
    error_mm = None
    if gt is not None:
        res = _evaluate(record, body.skeleton, gt)
        extra["evaluation"] = {k: v for k, v in res.to_dict().items() if k != "per_frame"}
        error_mm = res.per_frame_mm
        if smoothed:
            raw = _evaluate(tracked, body.skeleton, gt)
            extra["evaluation_unsmoothed"] = {k: v for k, v in raw.to_dict().items() if k != "per_frame"}
    if overlay:
        extra["silhouette_iou"] = write_overlays(out, tracker, record, error_mm)
    extra["silhouettes"] = observer.silhouette_report(frames=range(start, stop))
    return write_outputs(out, record, body, config, float(session.fps or 30.0), extra)


def _evaluate(record: TrackRecord, skeleton, gt):
    """MPJPE of a record's poses against the ground truth (``SESSION/gt/joints.csv``)."""
    from pipeline.body.kinematics import joint_positions
    from pipeline.evaluate.metrics import mpjpe

    arr = record.arrays(skeleton.n_dofs)
    pred = joint_positions(arr["poses"], skeleton)
    return mpjpe(pred, arr["frames"], skeleton.joint_names, gt.positions, gt.frames, gt.names)


def write_overlays(out: Path, tracker: Tracker, record, error_mm: np.ndarray | None) -> dict:
    """``out/overlay/NNNNNN.png`` (model contour green, observed silhouette red) and ``energy.png``.

    Returns the intersection over union of the reprojected model silhouettes and the observed
    foreground masks: the mean over frames per camera, and overall.
    """
    from pipeline.track.overlay import contour_overlay, model_silhouettes, plot_energy, write_png

    folder = out / "overlay"
    folder.mkdir(exist_ok=True)
    arr = record.arrays(tracker.body.skeleton.n_dofs)
    verts = tracker.body.pose_vertices(arr["poses"])
    ious = []
    for k, f in enumerate(arr["frames"]):
        imgs = tracker.observer.images(int(f))
        model = model_silhouettes(verts[k], tracker.faces, tracker.observer.cameras)
        observed = tracker.observer.masks(imgs, int(f))
        inter = (model & observed).reshape(len(model), -1).sum(1)
        union = (model | observed).reshape(len(model), -1).sum(1)
        ious.append(inter / np.maximum(union, 1))
        write_png(folder / f"{int(f):06d}.png", contour_overlay(imgs, model, observed))
    plot_energy(folder / "energy.png", arr["frames"], arr["energy"], arr["spread"].mean(axis=1), error_mm)
    iou = np.array(ious)
    names = [c.name for c in tracker.observer.cameras]
    return {"mean": float(iou.mean()), "per_camera": dict(zip(names, iou.mean(axis=0).tolist(), strict=True))}
