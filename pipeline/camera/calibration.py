"""Multi-camera calibrations and the anipose / aniposelib ``calibration.toml`` format (DESIGN.md section 6).

File layout (one table per camera, in order, then metadata)::

    [cam_0]
    name = "cam_0"
    size = [640, 480]                        # width, height in pixels
    matrix = [[fx, s, cx], [0, fy, cy], [0, 0, 1]]
    distortions = [k1, k2, p1, p2, k3]       # OpenCV order; 4 values are read as k3 = 0
    rotation = [rx, ry, rz]                  # Rodrigues vector, world -> camera
    translation = [tx, ty, tz]               # world -> camera, metres
    fisheye = false                          # optional

    [metadata]
    units = "m"
    up_axis = "z"
    fps = 30.0                               # optional

Reading accepts what aniposelib and Pose2Sim write: camera tables under any key (a table is a
camera when it has ``matrix``), sizes written as floats (``1088.0``), 4 distortion coefficients,
and extra metadata keys (``adjusted``, ``error``), which are kept. ``units`` of ``"mm"`` or
``"cm"`` are converted to metres; ``up_axis = "y"`` is converted to Z up with the BVH mapping
``(x, y, z) -> (x, -z, y)``. A file without ``units`` is taken to be in metres. aniposelib and
FreeMoCap use the board's units, often millimetres: a calibration whose cameras stand more than
:data:`MAX_RIG_RADIUS_M` from their centroid once read is refused with the fix (``units="mm"``, or
``mocap calibration convert FILE OUT --units mm``), whatever its ``units`` label says, unless the caller
names the units explicitly. Writing goes through ``tomli-w``.
"""

from __future__ import annotations

import logging
import math
import os
import tomllib
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from pipeline.camera.model import Camera, rodrigues_to_matrix
from pipeline.core.atomic import atomic_write
from pipeline.core.errors import InputError
from pipeline.core.text import read_toml

log = logging.getLogger(__name__)

UNIT_SCALE = {"m": 1.0, "cm": 0.01, "mm": 0.001}
# Camera rigs of this field (a room, a stage, a sports hall) fit in a 50 m radius; a calibration whose
# cameras are further than this from their centroid was written in millimetres or centimetres.
MAX_RIG_RADIUS_M = 50.0
# world_zup = Y_TO_Z_UP @ world_yup, the BVH / Blender mapping (x, y, z) -> (x, -z, y)
Y_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


@dataclass(frozen=True, eq=False)
class Calibration:
    """A set of calibrated cameras sharing one world frame (metres, Z up).

    Parameters
    ----------
    cameras : the cameras, in file order; names must be unique.
    metadata : free-form metadata (``fps``, ``error`` ...). ``units`` and ``up_axis`` always read
        ``"m"`` and ``"z"`` (conversion happens on import).
    """

    cameras: tuple[Camera, ...]
    metadata: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        cams = tuple(self.cameras)
        if not cams:
            raise InputError("a calibration needs at least one camera", field="cameras")
        for i, cam in enumerate(cams):
            if not isinstance(cam, Camera):
                raise InputError(f"entry {i} is a {type(cam).__name__}, not a Camera", field="cameras")
        names = [c.name for c in cams]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise InputError(f"duplicate camera names {dupes}", field="cameras")
        meta = dict(self.metadata)
        meta["units"] = "m"
        meta["up_axis"] = "z"
        fps = meta.get("fps")
        if fps is not None and (
            isinstance(fps, bool) or not (isinstance(fps, int | float) and math.isfinite(fps) and fps > 0)
        ):
            raise InputError(f"fps must be a positive number, got {fps!r}", field="metadata.fps")
        object.__setattr__(self, "cameras", cams)
        object.__setattr__(self, "metadata", meta)

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.cameras]

    @property
    def fps(self) -> float | None:
        fps = self.metadata.get("fps")
        return None if fps is None else float(fps)

    def __len__(self) -> int:
        return len(self.cameras)

    def __iter__(self) -> Iterator[Camera]:
        return iter(self.cameras)

    def __getitem__(self, key: int | str) -> Camera:
        """Camera by index or by name."""
        if isinstance(key, str):
            return self.cameras[self.index(key)]
        return self.cameras[key]

    def index(self, name: str) -> int:
        for i, cam in enumerate(self.cameras):
            if cam.name == name:
                return i
        raise InputError(f"no camera named {name!r} (have {self.names})", field="camera")

    def allclose(self, other: Calibration, atol: float = 1e-12) -> bool:
        return len(self) == len(other) and all(a.allclose(b, atol) for a, b in zip(self, other, strict=True))


# ---------------------------------------------------------------------- reading


def read_calibration(path: str | os.PathLike, *, units: str | None = None) -> Calibration:
    """Read an anipose / aniposelib / Pose2Sim ``calibration.toml``.

    Parameters
    ----------
    path : the ``.toml`` file.
    units : override the file's length unit (``"m"``, ``"cm"``, ``"mm"``); default: the file's
        ``metadata.units``, else metres.

    Raises
    ------
    MissingInputError if the file does not exist; InputError naming the file and the table / field
    for anything malformed (bad TOML, missing ``matrix``, wrong shape, NaN ...).
    """
    path = Path(path)
    data = read_toml(path, "calibration file not found")
    return calibration_from_dict(data, path=path, units=units)


def calibration_from_dict(
    data: Mapping[str, Any], *, path: str | os.PathLike | None = None, units: str | None = None
) -> Calibration:
    """Build a :class:`Calibration` from the parsed TOML tables (see :func:`read_calibration`)."""
    meta_raw = data.get("metadata", {})
    if not isinstance(meta_raw, Mapping):
        raise InputError("metadata must be a table", path=path, field="metadata")
    meta = dict(meta_raw)
    unit = units if units is not None else meta.get("units", "m")
    if unit not in UNIT_SCALE:
        raise InputError(
            f"unknown units {unit!r}; expected one of {sorted(UNIT_SCALE)}", path=path, field="metadata.units"
        )
    up = str(meta.get("up_axis", "z")).lower()
    if up not in ("z", "y"):
        raise InputError(f"up_axis must be 'z' or 'y', got {up!r}", path=path, field="metadata.up_axis")
    tables = [(k, v) for k, v in data.items() if k != "metadata" and isinstance(v, Mapping)]
    cam_tables = [(k, v) for k, v in tables if "matrix" in v]
    for key, table in tables:
        if "matrix" not in table and {"distortions", "rotation", "translation", "size"} & set(table):
            raise InputError("missing camera matrix", path=path, field=f"{key}.matrix")
    if not cam_tables:
        raise InputError("no camera tables (a [cam_N] table with a 'matrix')", path=path)
    cameras = [_camera_from_table(key, table, path, UNIT_SCALE[unit]) for key, table in cam_tables]
    if up == "y":
        cameras = [_world_y_up_to_z_up(c) for c in cameras]
    try:
        calib = Calibration(tuple(cameras), meta)
    except InputError as exc:
        raise InputError(exc.message, path=path, field=exc.field) from None
    if units is None:
        check_units(calib, path, declared=meta_raw.get("units"))
    return calib


def _field(table: Mapping[str, Any], key: str, name: str, path: Any) -> Any:
    if name not in table:
        raise InputError(f"missing {name!r}", path=path, field=f"{key}.{name}")
    return table[name]


def _array(value: Any, key: str, name: str, path: Any, shapes: Sequence[tuple[int, ...]]) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"expected numbers, got {value!r}", path=path, field=f"{key}.{name}") from None
    if arr.shape not in shapes:
        want = " or ".join(str(s) for s in shapes)
        raise InputError(f"expected shape {want}, got {arr.shape}", path=path, field=f"{key}.{name}")
    if not np.all(np.isfinite(arr)):
        raise InputError("contains NaN or infinity", path=path, field=f"{key}.{name}")
    return arr


def _camera_from_table(key: str, table: Mapping[str, Any], path: Any, scale: float) -> Camera:
    name = str(table.get("name", key))
    size = _array(_field(table, key, "size", path), key, "size", path, [(2,)])
    if not np.all((size == np.round(size)) & (size > 0)):
        raise InputError(
            f"size must be two positive integers, got {size.tolist()}", path=path, field=f"{key}.size"
        )
    K = _array(_field(table, key, "matrix", path), key, "matrix", path, [(3, 3)])
    dist = _array(table.get("distortions", [0.0] * 5), key, "distortions", path, [(4,), (5,), (1, 4), (1, 5)])
    rot = _array(_field(table, key, "rotation", path), key, "rotation", path, [(3,), (3, 3)])
    trans = _array(_field(table, key, "translation", path), key, "translation", path, [(3,)])
    fisheye = table.get("fisheye", False)
    if not isinstance(fisheye, bool):
        raise InputError(f"fisheye must be true or false, got {fisheye!r}", path=path, field=f"{key}.fisheye")
    R = rot if rot.shape == (3, 3) else rodrigues_to_matrix(rot)
    try:
        return Camera(name, (int(size[0]), int(size[1])), K, dist.reshape(-1), R, trans * scale, fisheye)
    except InputError as exc:
        field_name = {"K": "matrix", "dist": "distortions", "R": "rotation", "t": "translation"}.get(
            exc.field or "", exc.field
        )
        raise InputError(exc.message, path=path, field=f"{key}.{field_name}") from None


def _world_y_up_to_z_up(cam: Camera) -> Camera:
    # x_cam = R x_yup + t = R A^T x_zup + t with x_zup = A x_yup
    return Camera(cam.name, cam.size, cam.K, cam.dist, cam.R @ Y_TO_Z_UP.T, cam.t, cam.fisheye)


def rig_radius(calib: Calibration) -> float:
    """The largest distance of a camera centre from the cameras' centroid, metres (0 for one camera)."""
    centres = np.array([c.center for c in calib])
    return float(np.linalg.norm(centres - centres.mean(axis=0), axis=1).max())


def check_units(calib: Calibration, path: Any = None, *, declared: object = None) -> None:
    """Refuse a calibration whose cameras look millimetres (or centimetres) apart.

    Raises InputError with the fix when the rig radius (:func:`rig_radius`) exceeds
    :data:`MAX_RIG_RADIUS_M`; ``declared`` is the file's own ``units`` label, quoted in the message.
    """
    radius = rig_radius(calib)
    if radius <= MAX_RIG_RADIUS_M:
        return
    guess = "mm" if radius / 1000.0 <= MAX_RIG_RADIUS_M else "cm"
    label = f"labelled units = {declared!r}" if declared is not None else "no metadata.units"
    raise InputError(
        f"cameras stand {radius:.0f} m from their centroid ({label}): the translations look like {guess}; "
        f"read it with --units {guess} (mocap calibration convert FILE OUT --units {guess})",
        path=path,
        field="translation",
    )


# ---------------------------------------------------------------------- writing


def calibration_to_dict(calib: Calibration) -> dict[str, Any]:
    """The TOML tables of :func:`write_calibration` (``cam_0`` ..., then ``metadata``)."""
    out: dict[str, Any] = {}
    for i, cam in enumerate(calib.cameras):
        table: dict[str, Any] = {
            "name": cam.name,
            "size": [int(cam.size[0]), int(cam.size[1])],
            "matrix": cam.K.tolist(),
            "distortions": cam.dist.tolist(),
            "rotation": cam.rodrigues.tolist(),
            "translation": cam.t.tolist(),
        }
        if cam.fisheye:
            table["fisheye"] = True
        out[f"cam_{i}"] = table
    meta = {k: v for k, v in calib.metadata.items() if v is not None}
    out["metadata"] = meta
    return out


def _plain(value: Any, where: str) -> Any:
    """``value`` with numpy scalars and arrays turned into the Python types tomli-w writes."""
    if isinstance(value, np.ndarray):
        return [_plain(v, where) for v in value.tolist()]
    if isinstance(value, np.bool_ | np.integer | np.floating):
        return value.item()
    if isinstance(value, Mapping):
        return {str(k): _plain(v, f"{where}.{k}") for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v, where) for v in value]
    if isinstance(value, bool | int | float | str):
        return value
    raise InputError(f"cannot write a {type(value).__name__} to calibration.toml", field=where)


def calibration_to_toml(calib: Calibration) -> str:
    """The text of :func:`write_calibration`: anipose layout, one table per camera, then ``metadata``.

    Floats are written as their shortest round-trip repr (tomli-w), nested metadata as sub-tables.
    """
    return tomli_w.dumps(_plain(calibration_to_dict(calib), "calibration"))


def write_calibration(path: str | os.PathLike, calib: Calibration) -> None:
    """Write ``calib`` as an anipose ``calibration.toml`` (atomically: temp file + rename).

    Floats are written with Python's shortest round-trip repr, so reading back reproduces every
    parameter to the last bit except ``R``, which goes through a Rodrigues vector (~1e-15).
    """
    text = calibration_to_toml(calib)
    tomllib.loads(text)  # never write a file we could not read back
    with atomic_write(path, "w") as handle:
        handle.write(text)
