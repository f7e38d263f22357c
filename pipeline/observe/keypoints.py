"""2D body landmarks per camera and frame: the ``SESSION/keypoints/<cam>.npz`` format (DESIGN.md 6).

Landmarks are MediaPipe BlazePose's 33 (:data:`LANDMARKS`, in its order; "left" is the person's
left). One file per camera holds

- ``xy`` : (F, 33, 2) float32, pixels at the camera's full resolution (origin top-left, pixel
  centres at integers, DESIGN.md 3); NaN where no person was found (or the view was dropped);
- ``visibility`` : (F, 33) float32 in [0, 1] (0 where ``xy`` is NaN);
- ``camera`` : the camera's name; ``size`` : (2,) int, (width, height) of the frames;
- ``frames`` : (F,) int64, the session frame of each row (rows are sorted, not necessarily all).

:class:`SessionKeypoints` is the set of a session's files, as ``(C, F, 33, ...)`` arrays over the
session's frames (NaN for frames no file covers). Readers refuse a file for a camera the
calibration lacks, of another image size, or with inconsistent arrays, naming the file and field.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.core.atomic import atomic_save
from pipeline.core.errors import InputError

# BlazePose's 33 landmarks, in the model's order.
LANDMARKS: tuple[str, ...] = (
    "nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner", "right_eye",
    "right_eye_outer", "left_ear", "right_ear", "mouth_left", "mouth_right", "left_shoulder",
    "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_pinky",
    "right_pinky", "left_index", "right_index", "left_thumb", "right_thumb", "left_hip", "right_hip",
    "left_knee", "right_knee", "left_ankle", "right_ankle", "left_heel", "right_heel",
    "left_foot_index", "right_foot_index",
)  # fmt: skip
N_LANDMARKS = len(LANDMARKS)
FOLDER = "keypoints"


def landmark_index(name: str) -> int:
    """Index of a landmark name of :data:`LANDMARKS`."""
    try:
        return LANDMARKS.index(name)
    except ValueError:
        raise InputError(f"unknown landmark {name!r}", field="landmark") from None


@dataclass(frozen=True)
class CameraKeypoints:
    """One camera's landmarks (the content of one ``keypoints/<cam>.npz``; module docstring)."""

    camera: str
    size: tuple[int, int]
    frames: np.ndarray
    xy: np.ndarray
    visibility: np.ndarray

    def __post_init__(self) -> None:
        f = np.asarray(self.frames, dtype=np.int64).reshape(-1)
        xy = np.asarray(self.xy, dtype=np.float32)
        vis = np.asarray(self.visibility, dtype=np.float32)
        if xy.shape != (f.size, N_LANDMARKS, 2):
            raise InputError(f"xy has shape {xy.shape}, expected ({f.size}, {N_LANDMARKS}, 2)", field="xy")
        if vis.shape != (f.size, N_LANDMARKS):
            raise InputError(
                f"visibility has shape {vis.shape}, expected ({f.size}, {N_LANDMARKS})", field="visibility"
            )
        if f.size and (np.any(np.diff(f) <= 0) or f[0] < 0):
            raise InputError("frames must be increasing and non-negative", field="frames")
        vis = np.where(np.isfinite(xy).all(-1), np.nan_to_num(np.clip(vis, 0, 1)), 0).astype(np.float32)
        object.__setattr__(self, "frames", f)
        object.__setattr__(self, "xy", xy)
        object.__setattr__(self, "visibility", vis)
        object.__setattr__(self, "size", (int(self.size[0]), int(self.size[1])))


def write_camera_keypoints(path: str | os.PathLike, kp: CameraKeypoints) -> None:
    """Write one camera's file atomically (temporary file, then rename)."""
    atomic_save(
        path,
        lambda fh: np.savez_compressed(
            fh, camera=np.asarray(kp.camera), size=np.asarray(kp.size, dtype=np.int64), frames=kp.frames,
            xy=kp.xy, visibility=kp.visibility, landmarks=np.asarray(LANDMARKS),
        ),
    )  # fmt: skip


def read_camera_keypoints(path: str | os.PathLike) -> CameraKeypoints:
    """Read one ``keypoints/<cam>.npz``; InputError naming the file and field when malformed."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise InputError(f"unreadable keypoints file ({exc})", path=path) from None
    for key in ("camera", "size", "frames", "xy", "visibility"):
        if key not in data:
            raise InputError("missing array", path=path, field=key)
    if data["size"].shape != (2,):
        raise InputError(f"expected (2,), got shape {data['size'].shape}", path=path, field="size")
    try:
        return CameraKeypoints(
            str(data["camera"]),
            tuple(int(v) for v in data["size"]),
            data["frames"],
            data["xy"],
            data["visibility"],
        )
    except InputError as exc:
        raise InputError(exc.message, path=path, field=exc.field) from None


@dataclass(frozen=True)
class SessionKeypoints:
    """A session's landmarks over its frames.

    Attributes
    ----------
    xy : (C, F, 33, 2) float64 full-resolution pixels, NaN where missing.
    visibility : (C, F, 33) float64 in [0, 1], 0 where missing.
    names : the C camera names, in calibration order.
    """

    xy: np.ndarray
    visibility: np.ndarray
    names: tuple[str, ...]

    @property
    def n_frames(self) -> int:
        return int(self.xy.shape[1])

    def frame(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """``(xy (C, 33, 2), visibility (C, 33))`` of one frame."""
        return self.xy[:, index], self.visibility[:, index]


def keypoints_folder(session_root: str | os.PathLike) -> Path:
    return Path(session_root) / FOLDER


def load_session_keypoints(
    session_root: str | os.PathLike, cameras: Sequence, n_frames: int
) -> SessionKeypoints | None:
    """The session's ``keypoints/<cam>.npz`` as one :class:`SessionKeypoints`, or None without files.

    ``cameras`` are the session's (full-resolution) cameras. Refused with one line naming the file:
    a file for a camera the calibration does not have (a keypoints set of another camera count or
    naming), a camera without a file while others have one, a file whose ``camera`` or ``size``
    disagrees with the calibration, frames beyond the session's.
    """
    folder = keypoints_folder(session_root)
    if not folder.is_dir():
        return None
    files = {p.stem: p for p in sorted(folder.glob("*.npz"))}
    if not files:
        return None
    names = [c.name for c in cameras]
    extra = sorted(set(files) - set(names))
    if extra:
        raise InputError(
            f"keypoints for cameras {extra} that the calibration does not have ({len(names)} cameras: "
            f"{names}); the keypoints were made for another camera set",
            path=files[extra[0]],
        )
    missing = [n for n in names if n not in files]
    if missing:
        raise InputError(
            f"no keypoints file for camera(s) {missing} (have {sorted(files)}); run mocap segment again",
            path=folder / f"{missing[0]}.npz",
        )
    xy = np.full((len(names), n_frames, N_LANDMARKS, 2), np.nan)
    vis = np.zeros((len(names), n_frames, N_LANDMARKS))
    for c, cam in enumerate(cameras):
        kp = read_camera_keypoints(files[cam.name])
        if kp.camera != cam.name:
            raise InputError(
                f"file is for camera {kp.camera!r}, not {cam.name!r}", path=files[cam.name], field="camera"
            )
        if tuple(kp.size) != tuple(cam.size):
            raise InputError(
                f"landmarks are for {kp.size[0]}x{kp.size[1]} images but camera {cam.name} is "
                f"{cam.size[0]}x{cam.size[1]}",
                path=files[cam.name], field="size",
            )  # fmt: skip
        if kp.frames.size and kp.frames[-1] >= n_frames:
            raise InputError(
                f"frame {int(kp.frames[-1])} is beyond the session's {n_frames} frames",
                path=files[cam.name],
                field="frames",
            )
        xy[c, kp.frames] = kp.xy
        vis[c, kp.frames] = kp.visibility
    return SessionKeypoints(xy, vis, tuple(names))


__all__ = [
    "FOLDER",
    "LANDMARKS",
    "N_LANDMARKS",
    "CameraKeypoints",
    "SessionKeypoints",
    "keypoints_folder",
    "landmark_index",
    "load_session_keypoints",
    "read_camera_keypoints",
    "write_camera_keypoints",
]
