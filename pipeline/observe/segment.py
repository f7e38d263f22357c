"""Person masks and 2D landmarks from the camera images (``mocap segment``, issue #15 item 2).

Writes, for every camera ``<cam>`` and frame ``f`` of the range:

- ``SESSION/masks/<cam>/<f:06d>.png``: 8-bit, 255 = person (> 127 counts as person), the
  detector's segmentation thresholded at 0.5; an empty mask where the detector finds nobody; the
  camera's previous mask where the view followed another person (below: the session's mask
  loader wants a file for every frame);
- ``SESSION/keypoints/<cam>.npz``: the 33 landmarks (:mod:`pipeline.observe.keypoints`), pixels
  at the camera's full resolution; NaN where nobody was found or the view was dropped.

Frames are processed in order, all cameras of a frame together, one detector per camera (MediaPipe
tracks the person from frame to frame in its video mode). After each frame the landmarks of the
views are triangulated by RANSAC (:func:`~pipeline.observe.landmark_model.triangulate_ransac`).
A view whose landmarks agree with the others once the person's left and right are swapped (the
detector took a back view for a front view: the demo's cam02 for 20 frames) is relabelled
(:func:`~pipeline.observe.landmark_model.relabel_mirrored`); its mask is the right person's and is
kept. A view whose landmarks are still mostly outliers followed someone else (the Pose2Sim demo's
cam01 has a second person) or locked onto a wrong pose (in video mode the detector starts each frame
from the previous one's landmarks, so a bad first detection can hold for the whole clip: a Cycles
jumps session's cam_2 stayed 30-50 px off for 40 frames at 640x480). That view's detector is reset
and the frame detected again; if the new landmarks agree with the other views they are kept (counted
as ``redetected``), else the view's landmarks are dropped for that frame (NaN). Its mask is kept if
it holds the person the other views agree on (most of their triangulated landmarks project onto it:
a wrong pose of the right person, ``masks_kept``), else the camera's previous mask is held (another
person; an empty mask at the first frame). Each file is written atomically (temporary file, then
rename): a crash or a video that fails mid-way leaves whole files only, and the keypoint files hold
exactly the frames done, so a second run resumes
(frames already in the keypoint files are skipped).

The detector is MediaPipe BlazePose (``mediapipe==0.10.14``, the ``[segment]`` extra: its wheel
bundles the landmark model with a segmentation head, so it runs offline), imported lazily; any
object with :meth:`Detector.detect` can stand in (tests, other models).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from pipeline.core.atomic import atomic_save
from pipeline.core.errors import InputError, MocapError
from pipeline.core.progress import Progress, report
from pipeline.io.session import Session
from pipeline.observe.keypoints import (
    N_LANDMARKS,
    CameraKeypoints,
    keypoints_folder,
    read_camera_keypoints,
    write_camera_keypoints,
)
from pipeline.observe.landmark_model import inconsistent_views, relabel_mirrored, triangulate_ransac

log = logging.getLogger(__name__)

MASKS = "masks"
EXTRA = "segment"  # the pyproject extra that installs the detector


class MissingExtraError(MocapError):
    """An optional dependency is not installed; the message names the extra to install."""


@dataclass(frozen=True)
class Detection:
    """One person found in one image: ``xy`` (33, 2) pixels, ``visibility`` (33,), ``mask`` (H, W)
    float32 person probability."""

    xy: np.ndarray
    visibility: np.ndarray
    mask: np.ndarray


class Detector(Protocol):
    def detect(self, rgb: np.ndarray) -> Detection | None:
        """The person in ``rgb`` ((H, W, 3) uint8, consecutive frames of one camera), or None."""
        ...

    def close(self) -> None: ...

    # optional: ``reset()`` forgets the frames before, so that the next :meth:`detect` finds the
    # person afresh instead of following the previous frame's (segment_session calls it on a view
    # whose landmarks disagree with the other views')


class MediaPipeDetector:
    """MediaPipe BlazePose (``model_complexity`` 1, segmentation on) in video mode, one per camera."""

    def __init__(self, model_complexity: int = 1, min_confidence: float = 0.5) -> None:
        pose_module = import_mediapipe_pose()
        self._pose = pose_module.Pose(
            static_image_mode=False, model_complexity=model_complexity, enable_segmentation=True,
            min_detection_confidence=min_confidence, min_tracking_confidence=min_confidence,
        )  # fmt: skip

    def detect(self, rgb: np.ndarray) -> Detection | None:
        h, w = rgb.shape[:2]
        res = self._pose.process(np.ascontiguousarray(rgb))
        if res.pose_landmarks is None:
            return None
        lm = res.pose_landmarks.landmark
        # normalised [0, 1] image coordinates (0 = the left edge) -> pixels with centres at integers
        xy = np.array([[p.x * w - 0.5, p.y * h - 0.5] for p in lm], dtype=np.float32)
        vis = np.array([p.visibility for p in lm], dtype=np.float32)
        mask = res.segmentation_mask
        if mask is None:
            mask = np.zeros((h, w), np.float32)
        return Detection(xy, vis, np.asarray(mask, dtype=np.float32))

    def reset(self) -> None:
        """Forget the tracked person: the next image runs the person detector again."""
        self._pose.reset()

    def close(self) -> None:
        self._pose.close()


def import_mediapipe_pose():
    """``mediapipe.solutions.pose``, or :class:`MissingExtraError` saying what to install."""
    try:
        from mediapipe.python.solutions import pose
    except ImportError:
        raise MissingExtraError(
            f"person segmentation needs MediaPipe: pip install 'mocap-pipeline[{EXTRA}]' "
            "&& pip install mediapipe==0.10.14 --no-deps"
        ) from None
    return pose


def mask_path(root: Path, cam: str, frame: int) -> Path:
    return root / MASKS / cam / f"{frame:06d}.png"


def _write_mask(path: Path, mask: np.ndarray) -> None:
    ok, buf = cv2.imencode(".png", mask)
    if not ok:  # pragma: no cover - encoding a uint8 image does not fail
        raise InputError("cannot encode mask", path=path)
    atomic_save(path, lambda fh: fh.write(buf.tobytes()))


@dataclass
class _CameraRows:
    frames: list[int]
    xy: list[np.ndarray]
    vis: list[np.ndarray]

    def add(self, frame: int, xy: np.ndarray, vis: np.ndarray) -> None:
        self.frames.append(frame)
        self.xy.append(xy)
        self.vis.append(vis)

    def keypoints(self, cam) -> CameraKeypoints:
        order = np.argsort(self.frames)
        n = len(order)
        xy = np.stack(self.xy)[order] if n else np.zeros((0, N_LANDMARKS, 2), np.float32)
        vis = np.stack(self.vis)[order] if n else np.zeros((0, N_LANDMARKS), np.float32)
        return CameraKeypoints(cam.name, cam.size, np.asarray(self.frames)[order], xy, vis)


def _existing(path: Path, cam, start: int, stop: int) -> _CameraRows:
    """The rows of an earlier run's file (resume), refused if it is for another camera or size."""
    rows = _CameraRows([], [], [])
    if not path.is_file():
        return rows
    kp = read_camera_keypoints(path)
    if kp.camera != cam.name or tuple(kp.size) != tuple(cam.size):
        raise InputError(
            f"an earlier file for camera {kp.camera!r} at {kp.size[0]}x{kp.size[1]} is in the way of camera "
            f"{cam.name!r} at {cam.size[0]}x{cam.size[1]}; remove it", path=path,
        )  # fmt: skip
    for f, xy, vis in zip(kp.frames, kp.xy, kp.visibility, strict=True):
        rows.add(int(f), xy, vis)
    return rows


def _stack(found: list[Detection | None], n: int) -> tuple[np.ndarray, np.ndarray]:
    """(C, 33, 2) pixels and (C, 33) visibility of the views' detections (NaN / 0 where none)."""
    xy = np.full((n, N_LANDMARKS, 2), np.nan, np.float32)
    vis = np.zeros((n, N_LANDMARKS), np.float32)
    for c, d in enumerate(found):
        if d is not None:
            xy[c], vis[c] = d.xy, d.visibility
    return xy, vis


def _binary_mask(d: Detection, cam, threshold: float) -> np.ndarray:
    """The detection's person probability at the camera's size, thresholded to 0 / 255."""
    prob = d.mask
    if prob.shape != (cam.height, cam.width):
        prob = cv2.resize(prob, cam.size, interpolation=cv2.INTER_LINEAR)
    return np.where(prob > threshold, 255, 0).astype(np.uint8)


def mask_confirmed(mask: np.ndarray, cam, points: np.ndarray, *, share: float = 0.75, least: int = 6) -> bool:
    """Whether ``mask`` (H, W) holds the person whose landmarks the views agree on: at least
    ``share`` of the triangulated ``points`` (L, 3) that project into the image (and at least
    ``least`` of them) fall on it. Tells a wrong pose of the right person (keep the mask) from
    another person (do not)."""
    pts = points[np.isfinite(points).all(-1)]
    if len(pts) < least:
        return False
    uv, depth = cam.project_with_depth(pts)
    px = np.round(uv).astype(int)
    inside = (
        (depth > 0) & (px[:, 0] >= 0) & (px[:, 0] < cam.width) & (px[:, 1] >= 0) & (px[:, 1] < cam.height)
    )
    if int(inside.sum()) < least:
        return False
    return bool(np.mean(mask[px[inside, 1], px[inside, 0]] > 127) >= share)


def segment_session(
    session: Session,
    frames: range,
    *,
    detector_factory: Callable[[], Detector] | None = None,
    threshold: float = 0.5,
    flush_every: int = 10,
    progress: Progress | None = None,
) -> dict:
    """Write masks and keypoints for ``frames`` of every camera (module docstring); returns a summary
    (frames done, skipped, views dropped per camera, seconds per image)."""
    factory = detector_factory or MediaPipeDetector
    root = session.root
    cams = session.cameras
    kp_paths = [keypoints_folder(root) / f"{c.name}.npz" for c in cams]
    rows = [_existing(p, c, frames.start, frames.stop) for p, c in zip(kp_paths, cams, strict=True)]
    done = set.intersection(*(set(r.frames) for r in rows)) if rows else set()
    todo = [f for f in frames if f not in done]
    summary = {"frames": len(todo), "skipped": len(frames) - len(todo),
               "dropped": {c.name: 0 for c in cams}, "no_person": {c.name: 0 for c in cams},
               "redetected": {c.name: 0 for c in cams}, "relabelled": {c.name: 0 for c in cams},
               "masks_kept": {c.name: 0 for c in cams}}  # fmt: skip
    if not todo:
        log.info("all %d frames already segmented", len(frames))
        return summary
    detectors = [factory() for _ in cams]
    seconds, images = 0.0, 0

    def flush() -> None:
        for path, r, cam in zip(kp_paths, rows, cams, strict=True):
            write_camera_keypoints(path, r.keypoints(cam))

    try:
        for i, f in enumerate(todo):
            found, rgbs = [], []
            for c in range(len(cams)):
                rgbs.append(session.frame(c, f))
                t0 = time.perf_counter()
                found.append(detectors[c].detect(rgbs[c]))
                seconds += time.perf_counter() - t0
                images += 1
            xy, vis = _stack(found, len(cams))
            xy, vis, mirrored = relabel_mirrored(cams, xy, vis)  # left and right swapped in a view
            points, inliers, _ = triangulate_ransac(cams, xy, vis)
            bad = inconsistent_views(inliers, vis)
            for c in np.flatnonzero(bad):
                # In video mode a detector tracks its person from the previous frame's landmarks, so a
                # wrong start (a collapsed pose, another person) can hold for many frames. Start it
                # afresh (a new detection) and look at this frame again; keep that if it agrees.
                reset = getattr(detectors[c], "reset", None)
                if reset is None:
                    continue
                reset()
                t0 = time.perf_counter()
                again = detectors[c].detect(rgbs[c])
                seconds += time.perf_counter() - t0
                trial = found[:c] + [again] + found[c + 1 :]
                txy, tvis, tmirrored = relabel_mirrored(cams, *_stack(trial, len(cams)))
                tpoints, tin, _ = triangulate_ransac(cams, txy, tvis)
                if again is not None and not inconsistent_views(tin, tvis)[c]:
                    found, xy, vis, points, inliers, mirrored = trial, txy, tvis, tpoints, tin, tmirrored
                    summary["redetected"][cams[c].name] += 1
                else:
                    reset()  # the next frame starts afresh too
            bad = inconsistent_views(inliers, vis)
            for c, cam in enumerate(cams):
                d = found[c]
                if f in rows[c].frames:  # resumed half-way through this frame: redo it
                    k = rows[c].frames.index(f)
                    for lst in (rows[c].frames, rows[c].xy, rows[c].vis):
                        del lst[k]
                mask = None if d is None else _binary_mask(d, cam, threshold)
                if bad[c]:
                    summary["dropped"][cam.name] += 1
                    log.info(
                        "frame %d, camera %s: the landmarks disagree with the other views'; dropped",
                        f,
                        cam.name,
                    )
                    rows[c].add(
                        f, np.full((N_LANDMARKS, 2), np.nan, np.float32), np.zeros(N_LANDMARKS, np.float32)
                    )
                    if mask is not None and mask_confirmed(mask, cam, points):
                        # a wrong pose of the right person: the mask holds the person the other views see
                        summary["masks_kept"][cam.name] += 1
                    else:
                        # another person: the session's mask loader wants a file per frame, so the
                        # camera's last mask stands in (the person moves little between frames), an
                        # empty one at the first frame
                        prev = mask_path(root, cam.name, f - 1)
                        mask = cv2.imread(str(prev), cv2.IMREAD_GRAYSCALE) if prev.is_file() else None
                        if mask is None or mask.shape != (cam.height, cam.width):
                            mask = np.zeros((cam.height, cam.width), np.uint8)
                    _write_mask(mask_path(root, cam.name, f), mask)
                    continue
                if mirrored[c] is not None:
                    summary["relabelled"][cam.name] += 1
                    log.info("frame %d, camera %s: left and right swapped (%s)", f, cam.name, mirrored[c])
                if mask is None:
                    summary["no_person"][cam.name] += 1
                    mask = np.zeros((cam.height, cam.width), np.uint8)
                _write_mask(mask_path(root, cam.name, f), mask)
                rows[c].add(f, xy[c], vis[c])
            if (i + 1) % flush_every == 0:
                flush()
            report(progress, i + 1, len(todo), f"frame {f}")
    finally:
        flush()  # whole files with exactly the frames done (a failure mid-way resumes from here)
        for d in detectors:
            d.close()
    summary["seconds_per_image"] = seconds / max(images, 1)
    return summary


__all__ = [
    "EXTRA",
    "MASKS",
    "Detection",
    "Detector",
    "MediaPipeDetector",
    "MissingExtraError",
    "import_mediapipe_pose",
    "mask_path",
    "segment_session",
]
