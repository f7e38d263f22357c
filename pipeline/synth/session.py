"""``mocap synth``: a capture session with ground truth, from a motion clip performed by a subject.

Writes the DESIGN.md section 6 layout::

    SESSION/calibration.toml             the virtual rig (anipose format)
    SESSION/cam_0/000000.png ...         frames per camera
    SESSION/background/cam_0.png         clean plates
    SESSION/gt/joints.csv                every skeleton joint (the 16 named ones included), metres, world
    SESSION/gt/poses.npz                 ground-truth pose vectors (F, 25), DOF names, frame numbers
    SESSION/gt/subject.json              features, measured height, clip, frames, seed, renderer
                                         (Cycles: samples, seconds per image, coverage IoU)
    SESSION/gt/subject/                  the performer as a SUBJECT folder (for tracking with a known body)
    SESSION/gt/masks/cam_0/000000.png    true silhouettes (0/255)

The session is assembled in a hidden temporary folder beside SESSION (``.SESSION.<random>.tmp``,
locked while it is written) and renamed into place only when complete, so an interrupted run never
leaves a half-written session behind; one killed outright (SIGKILL) leaves its folder, which the next
run into the same place removes (a folder whose lock nobody holds is stale).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import logging
import os
import shutil
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from pipeline.body.kinematics import joint_positions
from pipeline.body.limits import load_joint_limits
from pipeline.body.loader import Body, capsule_subject, save_capsule_subject
from pipeline.camera.calibration import write_calibration
from pipeline.core.atomic import save_npz
from pipeline.core.errors import InputError, MissingInputError
from pipeline.core.progress import Progress, report
from pipeline.core.validate import as_rng
from pipeline.io.joints_csv import JointPositions, write_joints_csv
from pipeline.io.motion import Motion
from pipeline.synth.appearance import check_floor, check_garments, floor_colours, make_appearance
from pipeline.synth.cameras import RingRig
from pipeline.synth.cycles_render import CyclesSettings, render_session_frames
from pipeline.synth.raster_render import make_room, render_performer, render_plates
from pipeline.synth.retarget import resample, retarget

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SynthConfig:
    """Settings of a synthetic session.

    Attributes
    ----------
    frames : number of frames to take (``None`` = all from ``start``).
    start : first frame of the resampled clip.
    fps : frame rate of the session (the clip is resampled to it).
    rig : the camera ring.
    renderer : ``"raster"`` (the project's rasteriser) or ``"cycles"`` (Blender Cycles).
    seed : seeds clothing colours, the room tints, camera gains and sensor noise.
    noise : sensor noise standard deviation in [0, 1] units.
    cycles : samples, denoising, threads of the Cycles renderer (ignored by the raster one).
    garments : one of :data:`pipeline.synth.appearance.GARMENT_SETS` (``random``: drawn from the seed;
        ``grey``, ``beige``, ``dark``: low-contrast clothes on a floor of nearly their colour).
    shadows : the raster renderer casts the key light's shadow on the floor (Cycles always does).
    floor : the floor's pattern, one of :data:`pipeline.synth.appearance.FLOORS` (``checker`` 0.5 m
        tiles, ``plain``, ``planks``); its colours are the room's draws or the garment set's floor.
    """

    frames: int | None = 60
    start: int = 0
    fps: float = 30.0
    rig: RingRig = field(default_factory=RingRig)
    renderer: str = "raster"
    seed: int = 0
    noise: float = 2.0 / 255.0
    cycles: CyclesSettings = field(default_factory=CyclesSettings)
    garments: str = "random"
    shadows: bool = False
    floor: str = "checker"

    def __post_init__(self) -> None:
        check_garments(self.garments)
        check_floor(self.floor)
        if self.frames is not None and self.frames < 1:
            raise InputError(f"need at least one frame, got {self.frames}", field="frames")
        if self.start < 0:
            raise InputError(f"start must be >= 0, got {self.start}", field="start")
        if not 1.0 <= self.fps <= 1000.0:
            raise InputError(f"fps must be in [1, 1000], got {self.fps}", field="fps")
        if self.renderer not in ("raster", "cycles"):
            raise InputError(
                f"renderer must be 'raster' or 'cycles', not {self.renderer!r}", field="renderer"
            )


def clip_frames(motion: Motion, config: SynthConfig) -> Motion:
    """The part of the clip the session covers, resampled to the session's frame rate.

    A leading T-pose frame (as the cgspeed conversions of the CMU database prepend) is dropped
    first: it is not part of the performance. It is recognised as a jump: frame 0 differs from frame 1
    by far more than any later frame differs from its successor.
    """
    if motion.num_frames == 0:
        raise InputError("the clip has no frames", field="motion")
    if _has_leading_tpose(motion):
        log.info("dropping the clip's leading T-pose frame")
        motion = motion.frames(1, None)
    clip = resample(motion, config.fps)
    stop = clip.num_frames if config.frames is None else config.start + config.frames
    if config.start >= clip.num_frames:
        raise InputError(
            f"start frame {config.start} is past the clip's end "
            f"({clip.num_frames} frames at {config.fps:g} fps)",
            field="start",
        )
    if stop > clip.num_frames:
        log.warning(
            "clip has only %d frames at %g fps; taking %d",
            clip.num_frames,
            config.fps,
            clip.num_frames - config.start,
        )
    return clip.frames(config.start, min(stop, clip.num_frames))


def _has_leading_tpose(motion: Motion) -> bool:
    rot = np.array([c.endswith("rotation") for j in motion.skeleton.joints for c in j.channels])
    if motion.num_frames < 4 or not rot.any():
        return False
    steps = np.abs(np.diff(motion.values[:, rot], axis=0)).max(axis=1)  # (F-1,) degrees
    return bool(steps[0] > 20.0 and steps[0] > 10.0 * np.percentile(steps[1:], 99))


def _write_png(path: Path, rgb: np.ndarray) -> None:
    img = rgb if rgb.ndim == 2 else cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    if not cv2.imwrite(str(path), img):
        raise OSError(f"could not write {path}")


def make_session(
    motion: Motion,
    out: str | os.PathLike,
    *,
    body: Body | None = None,
    render_body: Body | None = None,
    config: SynthConfig | None = None,
    clip_name: str = "",
    overwrite: bool = False,
    progress: Progress | None = None,
) -> Path:
    """Synthesise a session from ``motion`` performed by ``body``.

    Parameters
    ----------
    motion : the clip (CMU naming; BVH or ASF/AMC as read by pipeline/io).
    out : the SESSION folder to create.
    body : the performer (skeleton + mesh); default a 1.75 m capsule body.
    render_body : the mesh to render if different from ``body`` (the full MakeHuman mesh while
        ``body`` carries the tracking proxy); same skeleton.
    config : :class:`SynthConfig`.
    clip_name : recorded in ``gt/subject.json``.
    overwrite : replace an existing SESSION folder.
    progress : callback ``(done, total, message)``.

    Returns
    -------
    The SESSION path.
    """
    config = config or SynthConfig()
    out = Path(out)
    if out.exists() and not overwrite:
        raise InputError("already exists; choose another --out or remove it", path=out)
    body = body or capsule_subject()
    shown = render_body or body
    rng = as_rng(config.seed)
    clip = clip_frames(motion, config)
    limits = load_joint_limits(body.skeleton)
    poses = retarget(clip, body.skeleton, limits, progress=progress)
    cams = config.rig.cameras()
    calib = config.rig.calibration(fps=config.fps)

    out.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_folders(out)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    lock = open(tmp / _LOCK, "w")  # noqa: SIM115 (held until the folder is renamed or removed)
    fcntl.flock(lock, fcntl.LOCK_EX)
    try:
        write_calibration(tmp / "calibration.toml", calib)
        floor = floor_colours(config.garments)
        # drawn for both renderers: a seed gives the same performer
        room = make_room(rng, floor=floor, pattern=config.floor)
        plates = render_plates(room, cams) if config.renderer == "raster" else None
        gains = rng.uniform(0.93, 1.07, size=(len(cams), 3))
        appearance = make_appearance(shown.mesh, shown.skeleton, rng, config.garments)
        for d in ("background", "gt/masks"):
            (tmp / d).mkdir(parents=True, exist_ok=True)
        for c, cam in enumerate(cams):
            (tmp / cam.name).mkdir()
            (tmp / "gt" / "masks" / cam.name).mkdir()
            if plates is not None:
                plate = np.clip(np.rint(plates[c] * gains[c] * 255.0), 0, 255).astype(np.uint8)
                _write_png(tmp / "background" / f"{cam.name}.png", plate)
        verts = shown.pose_vertices(poses)
        cycles_info = None
        if config.renderer == "cycles":
            cycles_info = render_session_frames(
                tmp, verts, shown.mesh.faces, appearance.vertex_rgb, cams, rng,
                gains=gains, noise=config.noise, settings=config.cycles, seed=config.seed,
                write_png=_write_png, progress=progress, floor=floor, floor_pattern=config.floor,
            )
        else:
            for f in range(len(poses)):
                images, masks = render_performer(
                    verts[f],
                    shown.mesh.faces,
                    appearance.vertex_rgb,
                    cams,
                    plates,
                    rng,
                    noise=config.noise,
                    gains=gains,
                    shadows=config.shadows,
                )
                for c, cam in enumerate(cams):
                    _write_png(tmp / cam.name / f"{f:06d}.png", images[c])
                    _write_png(tmp / "gt" / "masks" / cam.name / f"{f:06d}.png", masks[c] * 255)
                report(progress, f + 1, len(poses), "rendering")
        joints = joint_positions(poses, body.skeleton)
        frames = np.arange(len(poses))
        write_joints_csv(tmp / "gt" / "joints.csv", JointPositions(body.skeleton.joint_names, joints, frames))
        dof_names = np.asarray([d.name for d in body.skeleton.dofs])
        gt_poses = {"poses": poses, "frames": frames, "dof_names": dof_names}
        save_npz(tmp / "gt" / "poses.npz", gt_poses, compress=True)
        _save_subject_copy(body, tmp / "gt" / "subject", poses[0])
        doc = {
            "clip": clip_name,
            "clip_frames": [config.start, config.start + len(poses)],
            "fps": config.fps,
            "seed": config.seed,
            "renderer": config.renderer,
            "garment_set": config.garments,
            "floor": config.floor,
            "raster_shadows": config.shadows,
            "body": body.kind,
            "measured_height_m": float(shown.mesh.vertices[:, 2].max() - shown.mesh.vertices[:, 2].min()),
            "features": _features(body),
            "garments": appearance.garment_rgb,
            "rig": asdict(config.rig),
            "cameras": [cam.name for cam in cams],
            "frames": len(poses),
        }
        if cycles_info is not None:
            doc["cycles"] = {
                "samples": config.cycles.samples,
                "denoise": config.cycles.denoise,
                "seconds_per_image": cycles_info.seconds_per_image,
                "cpu_seconds_per_image": cycles_info.cpu_seconds_per_image,
                "seconds_per_plate": cycles_info.seconds_per_plate,
                "blender_wall_s": cycles_info.wall_s,
                "alpha_iou": cycles_info.alpha_iou,
            }
        with open(tmp / "gt" / "subject.json", "w", encoding="utf-8") as fh:
            json.dump(doc, fh, indent=1)
        if out.exists():
            shutil.rmtree(out)
        os.replace(tmp, out)
        (out / _LOCK).unlink()
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        lock.close()
    log.info("session with %d frames x %d cameras -> %s", len(poses), len(cams), out)
    return out


_LOCK = ".lock"


def remove_stale_folders(out: Path) -> list[Path]:
    """Remove the ``.OUT.<random>.tmp`` folders of killed runs beside ``out`` (those whose lock is
    free); returns them. A run still writing holds its folder's lock, so it is left alone."""
    removed = []
    for folder in out.parent.glob(f".{out.name}.*.tmp"):
        if not folder.is_dir() or folder.is_symlink():
            continue
        try:
            with open(folder / _LOCK, "a") as fh:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
                shutil.rmtree(folder, ignore_errors=True)
        except BlockingIOError:
            continue  # another run is writing it
        except OSError:
            with contextlib.suppress(OSError):
                shutil.rmtree(folder)
        removed.append(folder)
        log.info("removed %s, left by an interrupted run", folder)
    return removed


def _features(body: Body) -> dict:
    if body.folder is not None and (body.folder / "subject.json").is_file():
        doc = json.loads((body.folder / "subject.json").read_text(encoding="utf-8"))
        return {"requested": doc.get("features"), "measured": doc.get("measured")}
    return {"height_m": float(body.skeleton.rest_positions[:, 2].max())}


def _save_subject_copy(body: Body, folder: Path, first_pose: np.ndarray) -> None:
    """The performer as a SUBJECT folder whose initial pose is the true first pose."""
    if body.kind == "capsule":
        save_capsule_subject(body, folder, first_pose)
        return
    if body.folder is None:
        raise MissingInputError("a MakeHuman body must come from a subject folder", path=None)
    shutil.copytree(body.folder, folder)
    doc_path = folder / "subject.json"
    doc = json.loads(doc_path.read_text(encoding="utf-8"))
    doc["initial_pose"] = [float(x) for x in first_pose]
    doc_path.write_text(json.dumps(doc, indent=1), encoding="utf-8")
