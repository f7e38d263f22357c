"""Capture sessions: calibrated cameras, their frames, clean plates and ground truth (DESIGN.md section 6).

Layout::

    SESSION/calibration.toml        anipose calibration (or any file pipeline.camera.importers reads,
                                    e.g. SESSION/calibration/Calib.qca.txt, or one given explicitly)
    SESSION/<cam>/000000.png ...    one folder of frames per camera (png, jpg, bmp, tif), or
    SESSION/videos/<cam>.mp4        one video per camera (OpenCV / FFmpeg: mp4, avi, mov, mkv, webm);
                                    other names through ``videos={camera: path}``
    SESSION/background/<cam>.png    optional clean plate per camera
    SESSION/masks/<cam>/000000.png  optional person masks per camera and frame (8-bit grey, > 127 =
                                    person, the frame's size), from any source: ``mocap segment``, a
                                    user's own segmenter, a green-screen key, Blender's compositor
    SESSION/gt/joints.csv           optional ground truth (synthetic sessions)

``<cam>`` is the camera's ``name`` in the calibration. Frames are decoded lazily and returned as
``(H, W, 3) uint8`` RGB arrays (read-only: they live in a small LRU cache; copy before editing).
"""

from __future__ import annotations

import dataclasses
import logging
import os
import re
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np

from pipeline.camera.calibration import Calibration
from pipeline.camera.importers import (
    IMAGE_SUFFIXES,
    VIDEO_SUFFIXES,
    find_calibration_file,
    load_calibration,
    natural_key,
)
from pipeline.camera.model import Camera
from pipeline.core.errors import InputError, MissingInputError
from pipeline.core.progress import Progress, report

log = logging.getLogger(__name__)

_RESERVED = {"videos", "background", "gt", "calibration", "masks", "keypoints"}
MASK_THRESHOLD = 127  # a mask pixel above this is the person


@dataclass(frozen=True)
class FrameSource:
    """Where one camera's frames come from.

    Parameters
    ----------
    kind : ``"images"`` (a folder of image files) or ``"video"``.
    path : the folder or the video file.
    files : the image files in frame order (empty for a video).
    n_frames : number of frames available.
    size : (width, height) of the frames, pixels.
    fps : frame rate of the video, if known.
    """

    kind: Literal["images", "video"]
    path: Path
    files: tuple[Path, ...]
    n_frames: int
    size: tuple[int, int]
    fps: float | None = None


class _VideoReader:
    """Frame-exact random access to one video's frames.

    Reading forward decodes frame after frame. A jump further than :attr:`_MAX_GRAB` frames seeks
    (``CAP_PROP_POS_FRAMES``), which FFmpeg does by timestamp: exact on constant-frame-rate files
    with closed GOPs, off by some frames on variable-frame-rate files and open GOPs. So every seek
    is checked against the timestamps of all frames (one decoding pass, made on the first seek):
    the decoded frame's timestamp names the frame the seek landed on, and the reader decodes forward
    from there; landing past the target, it seeks further back, and at the last from the start.
    """

    _MAX_GRAB = 48  # decode forward instead of seeking when the target is this close
    _TOLERANCE_MS = 0.5  # timestamps of one frame agree to this; frames are >= 1 ms apart

    def __init__(self, path: Path) -> None:
        self.path = path
        self.cap = _open_video(path)
        self.next_index = 0
        self._stamps: np.ndarray | None = None

    def read(self, index: int) -> np.ndarray:
        if self.next_index <= index <= self.next_index + self._MAX_GRAB:
            self._grab_to(index)
        else:
            self._seek(index)
        ok, bgr = self.cap.retrieve()
        if not ok or bgr is None:
            raise InputError(f"cannot decode frame {index}", path=self.path)
        return bgr

    def _grab_to(self, index: int) -> None:
        """Decode forward until frame ``index`` is the one grabbed."""
        while self.next_index <= index:
            if not self.cap.grab():
                raise InputError(f"cannot decode frame {self.next_index}", path=self.path)
            self.next_index += 1

    def timestamps(self) -> np.ndarray:
        """Milliseconds of every frame, in decoding order (one pass over the file, kept)."""
        if self._stamps is None:
            cap = _open_video(self.path)
            stamps = []
            try:
                while cap.grab():
                    stamps.append(cap.get(cv2.CAP_PROP_POS_MSEC))
            finally:
                cap.release()
            self._stamps = np.asarray(stamps, dtype=np.float64)
        return self._stamps

    def _seek(self, index: int) -> None:
        stamps = self.timestamps()
        if index >= len(stamps):
            raise InputError(
                f"cannot decode frame {index}: the video has {len(stamps)} frames", path=self.path
            )
        target = index
        while target > 0:
            self.cap.set(cv2.CAP_PROP_POS_FRAMES, target)
            landed = self._landed(stamps)
            if landed is not None and landed <= index:
                self.next_index = landed + 1
                self._grab_to(index)
                return
            log.debug("%s: seek to frame %d landed on %s; seeking further back", self.path, target, landed)
            target = max(0, target - 2 * self._MAX_GRAB)
        self.cap.release()  # from the start
        self.cap = _open_video(self.path)
        self.next_index = 0
        self._grab_to(index)

    def _landed(self, stamps: np.ndarray) -> int | None:
        """Grab one frame and name it by its timestamp (None: no frame, or a timestamp not in the file)."""
        if not self.cap.grab():
            return None
        at = int(np.argmin(np.abs(stamps - self.cap.get(cv2.CAP_PROP_POS_MSEC))))
        return at if abs(stamps[at] - self.cap.get(cv2.CAP_PROP_POS_MSEC)) <= self._TOLERANCE_MS else None

    def close(self) -> None:
        self.cap.release()


def _open_video(path: Path) -> cv2.VideoCapture:
    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    if not cap.isOpened():
        cap.release()
        raise InputError("cannot open video (corrupt file or unsupported codec)", path=path)
    return cap


def _probe_video(path: Path) -> FrameSource:
    cap = _open_video(path)
    try:
        ok, bgr = cap.read()
        if not ok or bgr is None:
            raise InputError("cannot decode the first frame (corrupt file or unsupported codec)", path=path)
        count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        if count <= 0:  # container without a frame count: count by decoding
            count = 1
            while cap.grab():
                count += 1
        fps = cap.get(cv2.CAP_PROP_FPS)
    finally:
        cap.release()
    size = (int(bgr.shape[1]), int(bgr.shape[0]))
    return FrameSource(
        "video", path, (), count, size, float(fps) if fps and np.isfinite(fps) and fps > 0 else None
    )


def _read_image(path: Path) -> np.ndarray:
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise InputError("cannot read image (corrupt or unsupported file)", path=path)
    return bgr


def _check_image(path: Path, size: tuple[int, int]) -> None:
    """Refuse an image that is not a readable image file of ``size`` (its header and data checked)."""
    from PIL import Image, UnidentifiedImageError  # noqa: PLC0415 (only the checks need it)

    if not path.is_file():
        raise InputError("not an image file (a folder?)", path=path)
    try:
        with Image.open(path) as img:
            got = img.size
            if img.format == "PNG":
                img.verify()  # reads every chunk and its checksum without decoding: truncation shows
            else:
                img.load()
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        raise InputError(f"cannot read image ({' '.join(str(exc).split())[:80]})", path=path) from None
    if got != size:
        want = f"{size[0]}x{size[1]}"
        raise InputError(f"image is {got[0]}x{got[1]}, the camera's other frames {want}", path=path)


def _numbered_name(like: Path, number: int) -> Path:
    """The file of frame ``number`` named as ``like`` is (same digits, same suffix)."""
    return like.with_name(f"{number:0{len(like.stem)}d}{like.suffix}")


def _probe_images(folder: Path) -> FrameSource:
    files = sorted(
        (f for f in folder.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES), key=lambda f: natural_key(f.name)
    )
    if not files:
        raise InputError("frame folder holds no images (png, jpg, bmp, tif)", path=folder)
    stems = [f.stem for f in files]
    if all(s.isdigit() for s in stems):
        numbers = [int(s) for s in stems]
        if numbers != list(range(numbers[0], numbers[0] + len(numbers))):
            have = set(numbers)
            gap = next(n for n in range(numbers[0], numbers[-1]) if n not in have)
            raise InputError(
                "frame missing: the frame numbers jump over it (the other cameras' frames would shift)",
                path=_numbered_name(files[0], gap),
            )
    first = _read_image(files[0])
    return FrameSource("images", folder, tuple(files), len(files), (int(first.shape[1]), int(first.shape[0])))


class Session:
    """A capture session: calibrated cameras with lazily decoded frames.

    Create with :meth:`Session.open`. Attributes:

    - ``root``: the session folder.
    - ``cameras`` / ``calibration``: the cameras that go with the frames (a camera's size may
      differ from the file's under ``allow_crop`` / ``allow_rescale``); ``file_calibration``: as read.
    - ``sources``: a :class:`FrameSource` per camera; ``n_frames``; ``fps`` (calibration
      metadata, else the videos', else None); ``background_paths``; ``gt_path``
      (``gt/joints.csv`` or None); ``mask_paths``: per camera ``{frame: file}`` of
      ``masks/<cam>/<frame:06d>.png``, or None where the camera has no masks folder.
    """

    def __init__(
        self,
        root: Path,
        calibration: Calibration,
        cameras: Sequence[Camera],
        sources: Sequence[FrameSource],
        n_frames: int,
        *,
        background_paths: Sequence[Path | None],
        gt_path: Path | None,
        fps: float | None,
        cache_frames: int = 32,
        mask_paths: Sequence[Mapping[int, Path] | None] | None = None,
    ) -> None:
        self.root = root
        self.file_calibration = calibration
        self.cameras: tuple[Camera, ...] = tuple(cameras)
        self.calibration = Calibration(self.cameras, calibration.metadata)
        self.sources: tuple[FrameSource, ...] = tuple(sources)
        self.n_frames = n_frames
        self.background_paths: tuple[Path | None, ...] = tuple(background_paths)
        self.gt_path = gt_path
        self.fps = fps
        self.mask_paths: tuple[Mapping[int, Path] | None, ...] = (
            tuple(mask_paths) if mask_paths is not None else (None,) * len(self.cameras)
        )
        self.cache_frames = max(0, int(cache_frames))
        self._cache: OrderedDict[tuple[int, int], np.ndarray] = OrderedDict()
        self._videos: dict[int, _VideoReader] = {}
        self._backgrounds: dict[int, np.ndarray | None] = {}

    # ------------------------------------------------------------------ opening

    @classmethod
    def open(
        cls,
        path: str | os.PathLike,
        *,
        calibration: str | os.PathLike | Calibration | None = None,
        videos: Mapping[str, str | os.PathLike] | None = None,
        allow_crop: int = 0,
        allow_rescale: bool = False,
        cache_frames: int = 32,
        **calibration_options: Any,
    ) -> Session:
        """Open the session folder ``path``.

        Parameters
        ----------
        path : the session folder.
        calibration : a calibration file (any format :func:`~pipeline.camera.importers.load_calibration`
            reads) or a :class:`Calibration`; default ``SESSION/calibration.toml`` or the single
            calibration file in ``SESSION/`` or ``SESSION/calibration/``.
        videos : camera name -> video file (relative to ``path`` or absolute), for videos not named
            ``videos/<cam>.<ext>``; cameras not in the mapping are looked up as usual.
        allow_crop : accept frames up to this many pixels narrower / shorter than the calibration
            (codec padding: the Pose2Sim demo's cam01 / cam02 are 1080 px wide against a 1088 px
            calibration). The crop is taken at the right / bottom edge, so K is unchanged and
            the camera's size becomes the frame size (a warning is logged).
        allow_rescale : accept frames that are a uniform resize of the calibrated image (same
            aspect ratio); the camera is :meth:`~pipeline.camera.model.Camera.resized` to match.
        cache_frames : number of decoded frames kept (LRU).
        **calibration_options : passed to the calibration importer (``units``, ``sizes`` ...).

        Raises
        ------
        MissingInputError when the folder or calibration is missing; InputError naming the camera
        and file when a camera has no frames, frame sizes disagree with the calibration, a video
        cannot be decoded, or a background plate has the wrong size; InputError naming the file
        and frame when a mask has the wrong size or a masks folder misses frames
        (:func:`find_masks`).
        """
        root = Path(path)
        if not root.is_dir():
            raise MissingInputError("session folder not found", path=root)
        if isinstance(calibration, Calibration):
            calib = calibration
        else:
            calib_path = Path(calibration) if calibration is not None else None
            if calib_path is None:
                calib_path = root / "calibration.toml"
                if not calib_path.is_file():
                    calib_path = find_calibration_file(root)
            calib = load_calibration(calib_path, **calibration_options)
        videos = {
            str(k): (root / v if not Path(v).is_absolute() else Path(v)) for k, v in (videos or {}).items()
        }
        unknown = sorted(set(videos) - set(calib.names))
        if unknown:
            raise InputError(
                f"videos names cameras not in the calibration: {unknown} (have {calib.names})", field="videos"
            )

        cameras, sources, used = [], [], set()
        for cam in calib:
            source = _find_source(root, cam.name, videos.get(cam.name))
            used.add(source.path.resolve())
            cameras.append(_match_size(cam, source, allow_crop, allow_rescale))
            sources.append(source)
        _warn_about_unused(root, calib.names, used)

        counts = [s.n_frames for s in sources]
        n_frames = min(counts)
        if len(set(counts)) > 1 and all(s.kind == "images" for s in sources):
            longest = sources[counts.index(max(counts))]
            short = counts.index(n_frames)
            missing = sources[short].path / longest.files[n_frames].name
            raise InputError(
                f"frame missing: camera {cameras[short].name} has {n_frames} frames, "
                f"camera {cameras[counts.index(max(counts))].name} {max(counts)}",
                path=missing,
            )
        if len(set(counts)) > 1:
            detail = ", ".join(f"{c.name}: {n}" for c, n in zip(cameras, counts, strict=True))
            log.warning(
                "%s: cameras have different frame counts (%s); using the first %d", root, detail, n_frames
            )

        backgrounds = []
        for cam in cameras:
            found = [root / "background" / f"{cam.name}{ext}" for ext in IMAGE_SUFFIXES]
            backgrounds.append(next((f for f in found if f.is_file()), None))
        masks = [find_masks(root, cam, n_frames) for cam in cameras]
        gt = root / "gt" / "joints.csv"
        fps = calib.fps or next((s.fps for s in sources if s.fps), None)
        session = cls(
            root,
            calib,
            cameras,
            sources,
            n_frames,
            background_paths=backgrounds,
            gt_path=gt if gt.is_file() else None,
            fps=fps,
            cache_frames=cache_frames,
            mask_paths=masks,
        )
        log.info(
            "session %s: %d cameras, %d frames%s",
            root,
            len(cameras),
            n_frames,
            f" at {fps:g} fps" if fps else "",
        )
        return session

    # ------------------------------------------------------------------ access

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.cameras]

    @property
    def n_cameras(self) -> int:
        return len(self.cameras)

    def __len__(self) -> int:
        return self.n_frames

    def camera_index(self, cam: int | str) -> int:
        """Index of a camera given by index or name."""
        if isinstance(cam, str):
            if cam not in self.names:
                raise InputError(f"no camera named {cam!r} (have {self.names})", field="camera")
            return self.names.index(cam)
        if not -self.n_cameras <= cam < self.n_cameras:
            raise InputError(f"camera index {cam} out of range for {self.n_cameras} cameras", field="camera")
        return int(cam) % self.n_cameras

    def frame(self, cam: int | str, index: int) -> np.ndarray:
        """Frame ``index`` of camera ``cam`` (index or name) as a read-only ``(H, W, 3) uint8`` RGB array."""
        c = self.camera_index(cam)
        if not 0 <= index < self.n_frames:
            raise InputError(f"frame {index} out of range [0, {self.n_frames})", field="frame")
        key = (c, int(index))
        hit = self._cache.get(key)
        if hit is not None:
            self._cache.move_to_end(key)
            return hit
        source = self.sources[c]
        if source.kind == "images":
            bgr = _read_image(source.files[index])
            where = source.files[index]
        else:
            reader = self._videos.get(c)
            if reader is None:
                reader = self._videos[c] = _VideoReader(source.path)
            bgr = reader.read(index)
            where = source.path
        if (bgr.shape[1], bgr.shape[0]) != source.size:
            raise InputError(
                f"frame {index} is {bgr.shape[1]}x{bgr.shape[0]}, not {source.size[0]}x{source.size[1]}",
                path=where,
            )
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)  # cameras[c].size == source.size (see _match_size)
        rgb.flags.writeable = False
        if self.cache_frames:
            self._cache[key] = rgb
            while len(self._cache) > self.cache_frames:
                self._cache.popitem(last=False)
        return rgb

    def frames(self, index: int) -> list[np.ndarray]:
        """Frame ``index`` of every camera, in camera order."""
        return [self.frame(c, index) for c in range(self.n_cameras)]

    def check_frames(self, start: int = 0, stop: int | None = None, progress: Progress | None = None) -> None:
        """Refuse, before any work, frames ``start`` to ``stop - 1`` that could not be read later.

        Every image file is opened and its header read (a missing, empty, truncated, fake or
        folder-named image, or one of another size, is refused naming the file); every video is
        decoded (grabbed) up to frame ``stop - 1``, so a video broken half-way is refused now, naming
        the first frame that does not decode. Also reads every clean plate.
        """
        stop = self.n_frames if stop is None else stop
        total = len(self.sources)
        for c, source in enumerate(self.sources):
            if source.kind == "images":
                for path in source.files[start:stop]:
                    _check_image(path, source.size)
            else:
                cap = _open_video(source.path)
                try:
                    for f in range(stop):
                        if not cap.grab():
                            raise InputError(
                                f"cannot decode frame {f} (the video holds {f} decodable frames, "
                                f"{source.n_frames} declared)",
                                path=source.path,
                            )
                finally:
                    cap.release()
            self.background(c)
            report(progress, c + 1, total, f"checked camera {self.cameras[c].name}")

    def background(self, cam: int | str) -> np.ndarray | None:
        """The clean plate ``background/<cam>.png`` as ``(H, W, 3) uint8`` RGB, or None if absent."""
        c = self.camera_index(cam)
        if c not in self._backgrounds:
            path = self.background_paths[c]
            image = None
            if path is not None:
                image = cv2.cvtColor(_read_image(path), cv2.COLOR_BGR2RGB)
                want = self.cameras[c].size
                if (image.shape[1], image.shape[0]) != want:
                    raise InputError(
                        f"background is {image.shape[1]}x{image.shape[0]} but camera {self.cameras[c].name} "
                        f"frames are {want[0]}x{want[1]}",
                        path=path,
                    )
                image.flags.writeable = False
            self._backgrounds[c] = image
        return self._backgrounds[c]

    def backgrounds(self) -> list[np.ndarray | None]:
        return [self.background(c) for c in range(self.n_cameras)]

    def has_masks(self, cam: int | str) -> bool:
        """Whether camera ``cam`` has a ``masks/<cam>/`` folder."""
        return self.mask_paths[self.camera_index(cam)] is not None

    def check_masks(self, cam: int | str, frames: Sequence[int]) -> None:
        """Refuse (InputError naming the file and frame) if camera ``cam`` lacks a mask of ``frames``."""
        c = self.camera_index(cam)
        paths = self.mask_paths[c]
        folder = self.root / "masks" / self.cameras[c].name
        if paths is None:
            raise InputError(f"camera {self.cameras[c].name} has no masks folder", path=folder)
        missing = [int(f) for f in frames if int(f) not in paths]
        if missing:
            more = f" (and {len(missing) - 1} more frames)" if len(missing) > 1 else ""
            raise InputError(
                f"frame {missing[0]}: mask missing{more}", path=folder / f"{missing[0]:06d}.png"
            )

    def mask(self, cam: int | str, index: int) -> np.ndarray:
        """The person mask of frame ``index`` of camera ``cam`` as ``(H, W) bool`` (True = person)."""
        c = self.camera_index(cam)
        self.check_masks(c, [index])
        path = self.mask_paths[c][index]  # type: ignore[index]
        grey = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if grey is None:
            raise InputError(f"frame {index}: cannot read mask (corrupt or unsupported file)", path=path)
        _check_mask_size((grey.shape[1], grey.shape[0]), self.cameras[c], index, path)
        return grey > MASK_THRESHOLD

    # ------------------------------------------------------------------ lifetime

    def close(self) -> None:
        """Release open videos and drop the cache."""
        for reader in self._videos.values():
            reader.close()
        self._videos.clear()
        self._cache.clear()

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Session({str(self.root)!r}, cameras={self.names}, n_frames={self.n_frames})"


# ---------------------------------------------------------------------- discovery


def _find_source(root: Path, name: str, video: Path | None) -> FrameSource:
    if video is not None:
        if not video.is_file():
            raise MissingInputError(f"video for camera {name} not found", path=video)
        return _probe_video(video)
    folder = root / name
    if folder.is_dir() and any(f.suffix.lower() in IMAGE_SUFFIXES for f in folder.iterdir()):
        return _probe_images(folder)
    vids = root / "videos"
    candidates = [vids / f"{name}{ext}" for ext in VIDEO_SUFFIXES]
    for cand in candidates:
        if cand.is_file():
            return _probe_video(cand)
    if vids.is_dir():  # Pose2Sim style: cam01_take3.mp4 for camera cam01
        pattern = re.compile(re.escape(name) + r"[_\-. ]", re.IGNORECASE)
        loose = [f for f in vids.iterdir() if f.suffix.lower() in VIDEO_SUFFIXES and pattern.match(f.name)]
        if len(loose) == 1:
            log.info("camera %s: using video %s", name, loose[0])
            return _probe_video(loose[0])
        if len(loose) > 1:
            raise InputError(
                f"camera {name}: several videos match ({', '.join(f.name for f in loose)}); pass videos=",
                path=vids,
            )
    raise InputError(
        f"camera {name}: no frames; expected a folder {folder} of images or a video videos/{name}.mp4 "
        "(or pass videos={camera: path})",
        path=root,
        field=name,
    )


def _match_size(cam: Camera, source: FrameSource, allow_crop: int, allow_rescale: bool) -> Camera:
    (w, h), (cw, ch) = source.size, cam.size
    if (w, h) == (cw, ch):
        return cam
    if 0 <= cw - w <= allow_crop and 0 <= ch - h <= allow_crop:
        log.warning(
            "camera %s: frames are %dx%d, calibration %dx%d; taking the frames as cropped at right/bottom",
            cam.name, w, h, cw, ch,
        )  # fmt: skip
        return dataclasses.replace(cam, size=(w, h))
    if allow_rescale and abs(w / cw - h / ch) < 1e-3:
        log.warning(
            "camera %s: frames are %dx%d, calibration %dx%d; rescaling the camera", cam.name, w, h, cw, ch
        )
        return cam.resized((w, h))
    raise InputError(
        f"camera {cam.name}: frames are {w}x{h} but the calibration says {cw}x{ch}",
        path=source.path,
        field=cam.name,
    )


def _warn_about_unused(root: Path, names: Sequence[str], used: set[Path]) -> None:
    extra = []
    vids = root / "videos"
    if vids.is_dir():
        extra += [f for f in vids.iterdir() if f.suffix.lower() in VIDEO_SUFFIXES and f.resolve() not in used]
    for d in root.iterdir():
        if d.is_dir() and d.name not in _RESERVED and d.name not in names and d.resolve() not in used:
            if any(f.suffix.lower() in IMAGE_SUFFIXES for f in d.iterdir()):
                extra.append(d)
    if extra:
        log.warning(
            "%s: %d frame source(s) match no calibrated camera (%s): the calibration has %d cameras %s",
            root, len(extra), ", ".join(sorted(f.name for f in extra)), len(names), list(names),
        )  # fmt: skip


# ---------------------------------------------------------------------- masks


def _image_size(path: Path) -> tuple[int, int] | None:
    """(width, height) of an image file: from the PNG header (no decoding), else by decoding."""
    with open(path, "rb") as fh:
        head = fh.read(24)
    if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR":
        return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    return None if img is None else (int(img.shape[1]), int(img.shape[0]))


def _check_mask_size(size: tuple[int, int], cam: Camera, frame: int, path: Path) -> None:
    if tuple(size) != tuple(cam.size):
        raise InputError(
            f"frame {frame}: mask is {size[0]}x{size[1]} but camera {cam.name} frames are "
            f"{cam.size[0]}x{cam.size[1]}",
            path=path,
        )


def find_masks(root: Path, cam: Camera, n_frames: int) -> dict[int, Path] | None:
    """The masks ``root/masks/<cam>/<frame:06d>.png`` of one camera, checked, or None without a folder.

    Every mask must have the camera's frame size (read from the PNG header, so checking a clip costs
    no decoding). A folder may cover part of the clip (``mocap segment --frames A:B``); the frames a
    run needs are checked by :meth:`Session.check_masks`. Files whose name is not a frame number, or
    a number past the clip, are logged and left out.

    Raises
    ------
    InputError naming the file and frame for a mask of the wrong size or an unreadable one; naming
    the folder when it holds no masks at all.
    """
    folder = root / "masks" / cam.name
    if not folder.is_dir():
        return None
    found: dict[int, Path] = {}
    ignored = []
    for f in sorted(folder.iterdir(), key=lambda f: natural_key(f.name)):
        if f.suffix.lower() not in IMAGE_SUFFIXES:
            continue
        if not f.stem.isdigit() or int(f.stem) >= n_frames:
            ignored.append(f.name)
            continue
        frame = int(f.stem)
        size = _image_size(f)
        if size is None:
            raise InputError(f"frame {frame}: cannot read mask (corrupt or unsupported file)", path=f)
        _check_mask_size(size, cam, frame, f)
        found[frame] = f
    if ignored:
        log.warning("%s: %d files are not masks of frames 0..%d (%s%s)", folder, len(ignored), n_frames - 1,
                    ", ".join(ignored[:3]), ", ..." if len(ignored) > 3 else "")
    if not found:
        raise InputError(f"masks folder of camera {cam.name} holds no masks <frame:06d>.png", path=folder)
    log.info("camera %s: masks of %d of %d frames", cam.name, len(found), n_frames)
    return found


# ---------------------------------------------------------------------- backgrounds


def estimate_background(
    session: Session,
    cam: int | str,
    n_samples: int = 25,
    *,
    frames: Sequence[int] | None = None,
    progress: Progress | None = None,
) -> np.ndarray:
    """Clean plate estimate: the per-pixel temporal median of frames sampled over the clip.

    Parameters
    ----------
    session : the session.
    cam : camera index or name.
    n_samples : number of frames, evenly spaced over the clip (all of them if the clip is shorter).
    frames : explicit frame indices instead.
    progress : called as ``progress(done, total, message)``.

    Returns
    -------
    (H, W, 3) uint8 RGB image. A performer who keeps moving vanishes; one who stands still for
    more than half of the sampled frames stays in the plate.
    """
    if frames is None:
        if n_samples < 1:
            raise InputError(f"n_samples must be at least 1, got {n_samples}", field="n_samples")
        frames = np.unique(
            np.linspace(0, session.n_frames - 1, min(n_samples, session.n_frames)).round().astype(int)
        )
    frames = [int(f) for f in frames]
    if not frames:
        raise InputError("no frames to estimate a background from", field="frames")
    stack = []
    for i, f in enumerate(frames):
        stack.append(session.frame(cam, f))
        report(progress, i + 1, len(frames), f"background {session.cameras[session.camera_index(cam)].name}")
    images = np.stack(stack)  # (F, H, W, 3) uint8
    out = np.empty(images.shape[1:], dtype=np.uint8)
    rows = max(1, (64 << 20) // max(1, images[0, 0].nbytes * len(frames) * 8))  # bound the float work space
    for y in range(0, images.shape[1], rows):
        out[y : y + rows] = np.round(np.median(images[:, y : y + rows], axis=0)).astype(np.uint8)
    return out
