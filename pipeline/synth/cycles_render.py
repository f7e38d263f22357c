"""The realistic synthetic renderer (``mocap synth --renderer cycles``): Blender Cycles as a Blender job.

``pipeline`` never imports bpy: the posed meshes, garment colours, room tints and the calibration go to
``python -m blender_addon.synth_cycles JOB.npz OUT`` (a job of :mod:`pipeline.core.blender_job`: the
same interpreter, bpy as a module) as plain arrays; that script builds a closed room (a checkered,
plain or boarded floor, brick walls, ceiling), three area lights and the performer (per-vertex albedo
into a cloth-like Principled BSDF), renders the clean plates and every frame from every camera with
Cycles on the CPU (few samples + OpenImageDenoise; each frame by differential rendering: plate + the
performer's effect + a crop around the performer), and writes PNGs that are read back here. What the
camera adds comes afterwards, as in the raster renderer: a per-camera colour gain (white balance) and
Gaussian sensor noise.

True silhouettes (``gt/masks``) are not taken from Cycles: the project's z-buffer rasteriser draws
the same triangles with the same cameras exactly and cheaply. Cycles' own coverage of the body (a
separate pass with the room hidden and one sample at every pixel centre) can be rendered for some
frames (:attr:`CyclesSettings.alpha_frames`) to check that the two agree (IoU, recorded in
``gt/subject.json``).
"""

from __future__ import annotations

import json
import logging
import shutil
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from pipeline.camera.model import Camera, common_size
from pipeline.core.blender_job import BlenderJob, bpy_available, run_job
from pipeline.core.errors import InputError
from pipeline.core.progress import Progress
from pipeline.core.validate import as_rng
from pipeline.render.raster import render_visibility
from pipeline.render.scene import project_vertices
from pipeline.synth.appearance import check_floor, floor_tiles

log = logging.getLogger(__name__)

ROOM_HALF = 7.0  # metres, as the raster room
ROOM_HEIGHT = 3.5  # a little taller than the raster room's 3 m: the upper cameras see no wall top
SCRIPT_MODULE = "blender_addon.synth_cycles"


@dataclass(frozen=True)
class CyclesSettings:
    """How Cycles renders a session.

    Attributes
    ----------
    samples : path-tracing samples per pixel (>= 1) on the performer; few, the denoiser does the rest.
        With plates and denoising the rest of each image is differential (the plates at twice the
        samples, plus a 2-sample half-resolution pair for the performer's shadows;
        blender_addon/synth_cycles.py).
    denoise : run OpenImageDenoise on every image (bpy 5.0.1 ships it).
    threads : CPU threads for Cycles, 0 = all.
    alpha_frames : frames that also get Cycles' coverage pass (to compare with the masks).
    timeout_s : give up on the Blender subprocess after that many seconds (``None`` = never).
    """

    samples: int = 6
    denoise: bool = True
    threads: int = 0
    alpha_frames: tuple[int, ...] = ()
    timeout_s: float | None = None

    def __post_init__(self) -> None:
        if int(self.samples) < 1:
            raise InputError(f"need at least one sample, got {self.samples}", field="samples")
        if int(self.threads) < 0:
            raise InputError(f"threads must be >= 0, got {self.threads}", field="threads")
        if any(int(f) < 0 for f in self.alpha_frames):
            raise InputError(f"alpha frames must be >= 0, got {self.alpha_frames}", field="alpha_frames")


def cycles_available() -> bool:
    """Whether this interpreter can run the Blender side (bpy importable as a module)."""
    return bpy_available()


def room_colours(rng: np.random.Generator | int | None = None, floor: np.ndarray | None = None,
                 pattern: str = "checker") -> tuple[np.ndarray, np.ndarray]:
    """Floor colours (2, 3) and wall tints (4, 3), display sRGB, drawn like the raster room's
    (``floor``: colours instead of the drawn ones, the draws made all the same; ``pattern`` one of
    :data:`pipeline.synth.appearance.FLOORS`)."""
    rng = as_rng(rng)
    floor = floor_tiles(pattern, rng, floor)
    walls = np.array([[0.75, 0.72, 0.66]]) * (0.85 + 0.05 * np.arange(4))[:, None]
    walls = walls * rng.uniform(0.92, 1.05, size=(4, 3))
    return np.clip(floor, 0, 1), np.clip(walls, 0, 1)


def _job_arrays(
    cameras: Sequence[Camera],
    faces: np.ndarray,
    vertex_rgb: np.ndarray,
    vertices: np.ndarray,
    floor_rgb: np.ndarray,
    wall_rgb: np.ndarray,
    settings: CyclesSettings,
    seed: int,
    plates: bool,
    floor_pattern: str = "checker",
) -> dict[str, np.ndarray]:
    size = common_size(cameras, field="size")
    check_floor(floor_pattern)
    for cam in cameras:
        if cam.is_distorted or cam.fisheye or abs(cam.K[0, 1]) > 1e-9:
            raise InputError(
                f"camera {cam.name!r}: Cycles renders an ideal pinhole (no distortion, no skew)",
                field="cameras",
            )
    return {
        "cam_names": np.asarray([cam.name for cam in cameras]),
        "K": np.stack([cam.K for cam in cameras]),
        "R": np.stack([cam.R for cam in cameras]),
        "t": np.stack([cam.t for cam in cameras]),
        "size": np.asarray(size, dtype=np.int64),
        "floor_rgb": np.asarray(floor_rgb, dtype=np.float64),
        "floor_pattern": np.asarray(floor_pattern),
        "wall_rgb": np.asarray(wall_rgb, dtype=np.float64),
        "room": np.array([ROOM_HALF, ROOM_HEIGHT]),
        "faces": np.asarray(faces, dtype=np.int32),
        "vertex_rgb": np.asarray(vertex_rgb, dtype=np.float32),
        "vertices": np.asarray(vertices, dtype=np.float32),
        "samples": np.int64(settings.samples),
        "denoise": np.int64(bool(settings.denoise)),
        "seed": np.int64(seed),
        "threads": np.int64(settings.threads),
        "plates": np.int64(bool(plates)),
        "alpha_frames": np.asarray(sorted({int(f) for f in settings.alpha_frames}), dtype=np.int64),
    }


def run_blender(job: dict[str, np.ndarray], out: Path, *, timeout_s: float | None = None,
                progress: Progress | None = None) -> dict:
    """Run the Blender side on ``job`` (arrays as :mod:`blender_addon.synth_cycles` documents them).

    Returns the timing record the script writes (seconds per plate, per image, per coverage image).
    Raises :class:`pipeline.core.blender_job.BlenderJobError` (a ``RuntimeError``) with Blender's last error
    line when the job fails or runs past ``timeout_s``.
    """
    if not cycles_available():
        raise InputError("the Cycles renderer needs bpy (pip install bpy==5.0.1)", field="renderer")
    out.mkdir(parents=True, exist_ok=True)
    job_path = out / "job.npz"
    np.savez(job_path, **job)
    run_job(BlenderJob("Cycles rendering", SCRIPT_MODULE, (str(job_path), str(out))), progress=progress,
            progress_message="rendering (Cycles)", timeout_s=timeout_s)  # fmt: skip
    return json.loads((out / "timing.json").read_text(encoding="utf-8"))


def _read_rgb(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise RuntimeError(f"Cycles wrote no image {path}")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def read_alpha(path: Path) -> np.ndarray:
    """(H, W) uint8 alpha of an RGBA PNG written by the coverage pass."""
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None or img.ndim != 3 or img.shape[2] != 4:
        raise RuntimeError(f"Cycles wrote no RGBA coverage image {path}")
    return img[..., 3]


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boolean masks (1 when both are empty)."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    union = np.count_nonzero(a | b)
    return 1.0 if union == 0 else float(np.count_nonzero(a & b) / union)


def body_masks(vertices: np.ndarray, faces: np.ndarray, cameras: Sequence[Camera]) -> np.ndarray:
    """(C, H, W) uint8 true silhouettes of one posed body, 1 where it covers the pixel centre."""
    face_ids, _ = render_visibility(project_vertices(vertices, cameras), faces, cameras[0].size, depth=False)
    return (face_ids >= 0).astype(np.uint8)


def finish(image: np.ndarray, gain: np.ndarray, rng: np.random.Generator, noise: float) -> np.ndarray:
    """What the camera adds to a rendered image (uint8 RGB): colour gain, then Gaussian sensor noise."""
    img = image.astype(np.float32) / 255.0 * np.asarray(gain, dtype=np.float32)
    if noise > 0:
        img = img + rng.normal(0.0, noise, size=img.shape).astype(np.float32)
    return np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8)


@dataclass(frozen=True)
class CyclesOutput:
    """What :func:`render_session_frames` produced.

    Attributes
    ----------
    plates : (C, H, W, 3) uint8 clean plates (gain applied, no noise, as the raster path).
    seconds_per_image : mean Cycles wall time per beauty image (performer in the room).
    cpu_seconds_per_image : mean CPU time (all threads) Cycles spent per beauty image.
    seconds_per_plate : mean Cycles wall time per clean plate.
    alpha_iou : ``{"cam_0/000000": IoU}`` of Cycles' coverage against our masks, for ``alpha_frames``.
    wall_s : the whole Blender subprocess, seconds (start-up and scene building included).
    """

    plates: np.ndarray
    seconds_per_image: float
    cpu_seconds_per_image: float
    seconds_per_plate: float
    alpha_iou: dict[str, float]
    wall_s: float


def render_session_frames(
    folder: Path,
    vertices: np.ndarray,
    faces: np.ndarray,
    vertex_rgb: np.ndarray,
    cameras: Sequence[Camera],
    rng: np.random.Generator,
    *,
    gains: np.ndarray,
    noise: float,
    settings: CyclesSettings,
    seed: int,
    write_png,
    progress: Progress | None = None,
    floor: np.ndarray | None = None,
    floor_pattern: str = "checker",
) -> CyclesOutput:
    """Render a session's plates, frames and masks with Cycles into the session folder ``folder``.

    Parameters
    ----------
    folder : the (temporary) SESSION folder; ``cam_*/``, ``background/`` and ``gt/masks/cam_*/`` exist.
    vertices : (F, V, 3) posed body per frame, metres, world.
    faces : (Fb, 3) body triangles.
    vertex_rgb : (V, 3) garment albedo in [0, 1].
    cameras : the rig (one image size, ideal pinholes).
    rng : draws the room tints, then the sensor noise frame by frame.
    gains : (C, 3) per-camera colour gains.
    noise : sensor noise standard deviation in [0, 1] units.
    settings : :class:`CyclesSettings`.
    seed : Cycles' sampling seed.
    write_png : ``(path, rgb_or_grey uint8) -> None`` (the session's writer).
    floor : (2, 3) floor colours instead of the drawn ones (low-contrast garment sets).
    floor_pattern : one of :data:`pipeline.synth.appearance.FLOORS`.
    """
    floor_rgb, wall_rgb = room_colours(rng, floor, floor_pattern)
    job = _job_arrays(cameras, faces, vertex_rgb, vertices, floor_rgb, wall_rgb, settings, seed, True,
                      floor_pattern)
    work = Path(tempfile.mkdtemp(prefix=".cycles.", dir=folder))
    t0 = time.perf_counter()
    timing = run_blender(job, work, timeout_s=settings.timeout_s, progress=progress)
    wall = time.perf_counter() - t0
    plates = np.stack(
        [finish(_read_rgb(work / "background" / f"{cam.name}.png"), gains[c], rng, 0.0)
         for c, cam in enumerate(cameras)]
    )
    for c, cam in enumerate(cameras):
        write_png(folder / "background" / f"{cam.name}.png", plates[c])
    ious: dict[str, float] = {}
    for f in range(len(vertices)):
        masks = body_masks(vertices[f], faces, cameras)
        for c, cam in enumerate(cameras):
            img = finish(_read_rgb(work / cam.name / f"{f:06d}.png"), gains[c], rng, noise)
            write_png(folder / cam.name / f"{f:06d}.png", img)
            write_png(folder / "gt" / "masks" / cam.name / f"{f:06d}.png", masks[c] * 255)
            alpha_path = work / "alpha" / cam.name / f"{f:06d}.png"
            if alpha_path.is_file():
                ious[f"{cam.name}/{f:06d}"] = mask_iou(read_alpha(alpha_path) >= 128, masks[c] > 0)
    shutil.rmtree(work, ignore_errors=True)
    if ious:
        log.info("Cycles coverage vs our masks: IoU min %.4f mean %.4f", min(ious.values()),
                 float(np.mean(list(ious.values()))))
    return CyclesOutput(
        plates,
        float(np.mean(timing["images_s"])) if timing["images_s"] else float("nan"),
        float(np.mean(timing["images_cpu_s"])) if timing["images_cpu_s"] else float("nan"),
        float(np.mean(timing["plates_s"])) if timing["plates_s"] else float("nan"),
        ious,
        wall,
    )
