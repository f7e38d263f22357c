"""Import other ecosystems' calibrations into :class:`~pipeline.camera.calibration.Calibration`.

Every importer returns cameras in our convention (DESIGN.md section 3: OpenCV pinhole, world ->
camera ``R, t`` in metres, pixel centres at integers). Supported:

=====================  ==========================================================================
format                 notes
=====================  ==========================================================================
anipose / aniposelib   ``calibration.toml`` (:func:`pipeline.camera.calibration.read_calibration`)
Pose2Sim ``.toml``     the same layout: camera tables keyed by name, 4 distortion coefficients,
                       float sizes; translation in metres
Qualisys ``.qca.txt``  XML. ``transform`` = camera pose in the world (rows ``r1j`` are the
                       camera's axes in world coordinates, ``x, y, z`` its centre in mm) in a
                       camera frame looking along -z with y up; intrinsics in 1/64 pixel
caliscope              ``camera_array.toml``: ``[cameras.N]`` with 3x3 ``rotation`` and
                       ``translation`` (world -> camera, metres) and raw-sensor ``matrix``
EasyMocap              ``intri.yml`` (``K_<cam>``, ``dist_<cam>``, optional ``H_/W_<cam>``) and
                       ``extri.yml`` (``R_<cam>`` Rodrigues or ``Rot_<cam>`` 3x3, ``T_<cam>``); without
                       ``H_/W_`` the sizes come from the frames beside the files (``videos/<cam>.*``
                       or ``images/<cam>/``)
FreeMoCap              a recording folder: ``*_camera_calibration.toml`` (anipose layout, in
                       millimetres: the ChArUco square size's unit) and ``synchronized_videos/``
=====================  ==========================================================================

Every format goes through the same units check
(:func:`pipeline.camera.calibration.check_units`): a rig that looks millimetres apart is refused with
the fix, unless ``units`` is given.

:func:`load_calibration` picks the reader from the file (or folder) and :func:`convert_calibration`
writes any of them as ``calibration.toml``.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from pipeline.camera.calibration import (
    UNIT_SCALE,
    Calibration,
    calibration_from_dict,
    check_units,
    read_calibration,
    write_calibration,
)
from pipeline.camera.model import Camera, rodrigues_to_matrix
from pipeline.core.errors import InputError, MissingInputError
from pipeline.core.text import read_text, read_toml

log = logging.getLogger(__name__)

FORMATS = ("anipose", "pose2sim", "qualisys", "caliscope", "easymocap", "freemocap")
FREEMOCAP_VIDEOS = "synchronized_videos"
# frame files of a session or a dataset folder (also used by pipeline.io.session)
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v")
# Qualisys camera models that film video; the others (Miqus M / Arqus / Oqus marker cameras) see only
# markers. "none" is what Pose2Sim writes for converted calibrations.
_QUALISYS_VIDEO_MODELS = ("video", "none")

# Qualisys camera frame (x right, y up, looking along -z) -> OpenCV camera frame (y down, +z):
# a rotation by pi about x, as Pose2Sim's calib_qca_fun does.
_QUALISYS_TO_OPENCV = np.diag([1.0, -1.0, -1.0])


def natural_key(text: str) -> list[Any]:
    """Sort key putting ``cam2`` before ``cam10``."""
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", text)]


# ---------------------------------------------------------------------- dispatch


def detect_format(path: str | os.PathLike) -> str:
    """Name the calibration format of a file: one of :data:`FORMATS`.

    Raises InputError when the file is none of them.
    """
    path = Path(path)
    name = path.name.lower()
    if path.is_dir() and (path / FREEMOCAP_VIDEOS).is_dir() or name.endswith("_camera_calibration.toml"):
        return "freemocap"
    if name.endswith(".qca.txt") or name.endswith(".qca"):
        return "qualisys"
    if name.endswith((".yml", ".yaml")):
        return "easymocap"
    head = _read_text(path)[:4096]
    if head.lstrip().startswith("<?xml") or "<calibration" in head:
        return "qualisys"
    if head.lstrip().startswith("%YAML"):
        return "easymocap"
    if name.endswith(".toml"):
        data = _load_toml(path)
        cams = data.get("cameras")
        if isinstance(cams, Mapping) and any(isinstance(v, Mapping) for v in cams.values()):
            return "caliscope"
        meta = data.get("metadata", {})
        if isinstance(meta, Mapping) and "units" in meta:
            return "anipose"
        tables = [v for k, v in data.items() if k != "metadata" and isinstance(v, Mapping)]
        if tables and all(len(np.ravel(v.get("distortions", []))) == 4 for v in tables):
            return "pose2sim"
        return "anipose"
    raise InputError(
        "unknown calibration format; expected calibration.toml (anipose / Pose2Sim), .qca.txt (Qualisys), "
        "camera_array.toml (caliscope) or intri.yml + extri.yml (EasyMocap)",
        path=path,
    )


def find_calibration_file(folder: str | os.PathLike) -> Path:
    """The calibration file in ``folder`` (or its ``calibration/`` subfolder), by preference:
    ``calibration.toml``, ``camera_array.toml``, ``*.qca.txt``, ``intri.yml``, a single ``*.toml``.
    """
    folder = Path(folder)
    freemocap = sorted(folder.glob("*_camera_calibration.toml"))
    if len(freemocap) == 1:
        return freemocap[0]
    for where in (folder, folder / "calibration"):
        if not where.is_dir():
            continue
        for name in ("calibration.toml", "camera_array.toml"):
            if (where / name).is_file():
                return where / name
        for pattern in ("*.qca.txt", "intri.yml", "*.toml"):
            found = sorted(where.glob(pattern))
            found = [f for f in found if f.name.lower() != "config.toml"]
            if len(found) == 1:
                return found[0]
            if len(found) > 1:
                raise InputError(
                    f"several calibration files ({', '.join(f.name for f in found)}); name one explicitly",
                    path=where,
                )
    raise MissingInputError(
        "no calibration file (calibration.toml, camera_array.toml, *.qca.txt, intri.yml)", path=folder
    )


def load_calibration(
    path: str | os.PathLike, *, format: str | None = None, units: str | None = None, **options: Any
) -> Calibration:
    """Read any supported calibration file (or the one in a folder) into a :class:`Calibration`.

    Parameters
    ----------
    path : a calibration file, or a folder holding one (see :func:`find_calibration_file`); a
        FreeMoCap recording folder.
    format : force one of :data:`FORMATS` instead of detecting it.
    units : the length unit of the file's translations (``"m"``, ``"cm"``, ``"mm"``), overriding
        the file's label and the format's default; without it a rig that looks millimetres apart is
        refused with the fix.
    **options : passed to the reader (``binning_factor`` and ``include_marker_cameras`` for
        Qualisys, ``sizes`` for EasyMocap, ``include_ignored`` for caliscope).
    """
    path = Path(path)
    if path.is_dir() and (format == "freemocap" or (format is None and (path / FREEMOCAP_VIDEOS).is_dir())):
        fmt = "freemocap"
    else:
        if path.is_dir():
            path = find_calibration_file(path)
        if not path.exists():
            raise MissingInputError("calibration file not found", path=path)
        fmt = format or detect_format(path)
    if fmt not in FORMATS:
        raise InputError(f"unknown format {fmt!r}; expected one of {FORMATS}", field="format")
    if units is not None and units not in UNIT_SCALE:
        raise InputError(f"unknown units {units!r}; expected one of {sorted(UNIT_SCALE)}", field="units")
    log.info("reading %s calibration %s", fmt, path)
    if fmt in ("anipose", "pose2sim", "freemocap"):
        reader = {"anipose": read_calibration, "pose2sim": read_pose2sim, "freemocap": read_freemocap}[fmt]
        return reader(path, units=units, **options)
    reader = {"qualisys": read_qualisys, "caliscope": read_caliscope, "easymocap": read_easymocap}[fmt]
    calib = reader(path, **options)
    if units is None:
        check_units(calib, path)
        return calib
    return scale_translations(calib, UNIT_SCALE[units])


def scale_translations(calib: Calibration, scale: float) -> Calibration:
    """The same rig with every camera translation multiplied by ``scale`` (a change of length unit)."""
    cams = tuple(dataclasses.replace(c, t=c.t * scale) for c in calib)
    return Calibration(cams, calib.metadata)


def convert_calibration(src: str | os.PathLike, dst: str | os.PathLike, **options: Any) -> Calibration:
    """Import ``src`` (any supported format) and write it to ``dst`` as anipose ``calibration.toml``."""
    calib = load_calibration(src, **options)
    write_calibration(dst, calib)
    return calib


# ---------------------------------------------------------------------- helpers


def _read_text(path: Path) -> str:
    if not path.is_file():
        raise MissingInputError("calibration file not found", path=path)
    return read_text(path)


def _load_toml(path: Path) -> dict[str, Any]:
    return read_toml(path, "calibration file not found")


def _camera(path: Path, field: str, **kwargs: Any) -> Camera:
    try:
        return Camera(**kwargs)
    except InputError as exc:
        raise InputError(exc.message, path=path, field=f"{field}.{exc.field}") from None


# ---------------------------------------------------------------------- Pose2Sim


def read_pose2sim(path: str | os.PathLike, *, units: str | None = None) -> Calibration:
    """Read a Pose2Sim calibration ``.toml`` (anipose layout; translation in metres)."""
    path = Path(path)
    calib = calibration_from_dict(_load_toml(path), path=path, units=units)
    meta = dict(calib.metadata)
    meta.setdefault("source", "pose2sim")
    return Calibration(calib.cameras, meta)


# ---------------------------------------------------------------------- Qualisys


def read_qualisys(
    path: str | os.PathLike, *, binning_factor: int = 1, include_marker_cameras: bool = False
) -> Calibration:
    """Read a Qualisys QTM calibration export (``.qca.txt``, XML).

    Parameters
    ----------
    path : the ``.qca.txt`` file.
    binning_factor : 2 when the video was recorded with 2x2 pixel binning (e.g. 540p), as in
        Pose2Sim's ``[calibration.convert.qualisys] binning_factor``.
    include_marker_cameras : keep marker-only cameras too. By default only video cameras are read
        (``model`` naming a video camera, e.g. ``"Miqus Video"``, or ``"none"`` as Pose2Sim writes):
        a QTM system's marker cameras (``"Miqus M3"``, ``"Arqus A12"`` ...) film no images to track.

    Notes
    -----
    Per camera (``serial`` = name):

    - ``transform``: ``r11..r33`` is a rotation whose ROWS are the camera's x, y, z axes in world
      coordinates, for a camera frame with y up that looks along -z; ``x, y, z`` is the camera
      centre in millimetres. So ``R = diag(1, -1, -1) @ [r_ij]`` and ``t = -R @ centre / 1000``.
    - ``intrinsic``: ``focalLengthU/V``, ``centerPointU/V`` and ``skew`` in 1/64 pixel of the full
      sensor; ``fov_video`` gives the video window (its ``left, top`` offset the principal point
      and ``right - left + 1, bottom - top + 1`` is the image size); a ``video_resolution`` of
      ``"720p"`` etc. rescales a 1080p sensor calibration.
    - ``radialDistortion1-3``, ``tangentalDistortion1-2`` are read as OpenCV's ``k1, k2, k3, p1,
      p2`` on normalised coordinates, unscaled. (Pose2Sim divides them by 64 as well, which makes
      them practically zero; for points of the Pose2Sim demo's capture volume the two choices
      differ by a median of ~1 px and at most 3-7 px per camera, near the image borders.)

    The camera frame convention was checked on the Pose2Sim demo: the floor grid projected with
    this mapping lies on the force plates in all four portrait videos, with world +Z pointing up.
    """
    path = Path(path)
    text = _read_text(path)
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise InputError(f"not valid XML ({exc})", path=path, line=exc.position[0]) from None
    tags = root.findall("cameras/camera")
    if not tags:
        raise InputError("no <cameras>/<camera> elements", path=path)
    if binning_factor <= 0:
        raise InputError(f"binning_factor must be positive, got {binning_factor}", field="binning_factor")
    cameras: list[Camera] = []
    skipped: list[str] = []
    for index, tag in enumerate(tags):
        name = tag.get("serial") or f"cam{index + 1:02d}"
        where = f"camera {name}"
        if tag.get("active", "1") == "0":
            log.info("%s: skipping inactive camera %s", path, name)
            continue
        model = (tag.get("model") or "none").strip()
        if not include_marker_cameras and not any(v in model.lower() for v in _QUALISYS_VIDEO_MODELS):
            log.info("%s: skipping marker-only camera %s (model %s)", path, name, model)
            skipped.append(f"{name} ({model})")
            continue

        def number(element: str, attribute: str, _tag: ET.Element = tag, _where: str = where) -> float:
            node = _tag.find(element)
            if node is None:
                raise InputError(f"missing <{element}>", path=path, field=_where)
            raw = node.get(attribute)
            if raw is None:
                raise InputError(f"missing attribute {attribute!r}", path=path, field=f"{_where}.{element}")
            try:
                value = float(raw)
            except ValueError:
                raise InputError(
                    f"not a number: {raw!r}", path=path, field=f"{_where}.{element}.{attribute}"
                ) from None
            if not np.isfinite(value):
                raise InputError("NaN or infinity", path=path, field=f"{_where}.{element}.{attribute}")
            return value

        res = tag.get("video_resolution")
        lines = int(res[:-1]) if res and res not in ("N/A",) and res[:-1].isdigit() else 1080
        scale = lines / 1080.0 / binning_factor
        left, top = number("fov_video", "left"), number("fov_video", "top")
        width = (number("fov_video", "right") - left + 1) * scale
        height = (number("fov_video", "bottom") - top + 1) * scale
        sub = 64.0
        fu = number("intrinsic", "focalLengthU") / sub * scale
        fv = number("intrinsic", "focalLengthV") / sub * scale
        cu = (number("intrinsic", "centerPointU") / sub / binning_factor - left) * lines / 1080.0
        cv = (number("intrinsic", "centerPointV") / sub / binning_factor - top) * lines / 1080.0
        skew_node = tag.find("intrinsic")
        has_skew = skew_node is not None and skew_node.get("skew") is not None
        skew = number("intrinsic", "skew") / sub * scale if has_skew else 0.0
        dist = [
            number("intrinsic", "radialDistortion1"),
            number("intrinsic", "radialDistortion2"),
            number("intrinsic", "tangentalDistortion1"),
            number("intrinsic", "tangentalDistortion2"),
            number("intrinsic", "radialDistortion3"),
        ]
        rows = np.array([[number("transform", f"r{i}{j}") for j in (1, 2, 3)] for i in (1, 2, 3)])
        centre = np.array([number("transform", axis) for axis in "xyz"]) / 1000.0  # mm -> m
        R = _QUALISYS_TO_OPENCV @ rows
        if abs(width - round(width)) > 1e-6 or abs(height - round(height)) > 1e-6:
            raise InputError(f"image size {width} x {height} is not whole pixels", path=path, field=where)
        cameras.append(
            _camera(
                path,
                where,
                name=name,
                size=(int(round(width)), int(round(height))),
                K=np.array([[fu, skew, cu], [0.0, fv, cv], [0.0, 0.0, 1.0]]),
                dist=dist,
                R=R,
                t=-R @ centre,
            )
        )
    if not cameras:
        if skipped:
            raise InputError(
                f"no video cameras: {len(skipped)} marker-only cameras ({', '.join(skipped[:4])}); "
                "pass include_marker_cameras=True to read them anyway",
                path=path,
            )
        raise InputError("no active cameras", path=path)
    cameras.sort(key=lambda c: natural_key(c.name))
    return Calibration(tuple(cameras), {"source": "qualisys"})


# ---------------------------------------------------------------------- caliscope


def read_caliscope(path: str | os.PathLike, *, include_ignored: bool = False) -> Calibration:
    """Read a caliscope ``camera_array.toml``.

    Cameras are named ``cam_<cam_id>`` (caliscope's ``port`` in older files). ``rotation`` (3x3)
    and ``translation`` (metres) map world to camera; the intrinsics refer to the raw, unrotated
    sensor image (``rotation_count`` only affects caliscope's display). Verified on
    ``caliscope_4cam``: triangulating its ChArUco detections (``xy.csv``) with these cameras
    reprojects to under 1 px RMS. The world frame is caliscope's (often one camera's frame), so it
    is not necessarily Z up (``mocap calibration align`` sets the floor). Cameras marked
    ``ignore = true`` are skipped unless ``include_ignored``. ``fisheye = true`` cameras carry
    OpenCV's fisheye ``k1..k4`` in ``distortions`` (read as such, not as ``k1, k2, p1, p2``).
    """
    path = Path(path)
    data = _load_toml(path)
    tables = data.get("cameras")
    if not isinstance(tables, Mapping) or not tables:
        raise InputError("no [cameras.N] tables", path=path, field="cameras")
    cameras = []
    for key in sorted(tables, key=natural_key):
        table = tables[key]
        where = f"cameras.{key}"
        if not isinstance(table, Mapping):
            raise InputError("expected a table", path=path, field=where)
        if table.get("ignore", False) and not include_ignored:
            log.warning("%s: camera %s is marked ignore = true; skipped", path, key)
            continue
        cam_id = table.get("cam_id", table.get("port", key))
        for required in ("size", "matrix", "distortions", "rotation", "translation"):
            if required not in table:
                extra = (
                    " (an intrinsics-only calibration cannot place cameras)"
                    if required in ("rotation", "translation")
                    else ""
                )
                raise InputError(f"missing {required!r}{extra}", path=path, field=f"{where}.{required}")
        fisheye = table.get("fisheye", False)
        if not isinstance(fisheye, bool):
            raise InputError(
                f"fisheye must be true or false, got {fisheye!r}", path=path, field=f"{where}.fisheye"
            )
        fields = {}
        for name, shapes in (
            ("size", [(2,)]),
            ("matrix", [(3, 3)]),
            # fisheye: k1..k4 of OpenCV's fisheye model; else OpenCV's k1, k2, p1, p2[, k3]
            ("distortions", [(4,), (1, 4)] if fisheye else [(4,), (5,), (1, 5)]),
            ("rotation", [(3, 3), (3,)]),
            ("translation", [(3,), (3, 1)]),
        ):
            try:
                arr = np.asarray(table[name], dtype=np.float64)
            except (TypeError, ValueError):
                raise InputError(
                    f"expected numbers, got {table[name]!r}", path=path, field=f"{where}.{name}"
                ) from None
            if arr.shape not in shapes:
                raise InputError(
                    f"expected shape {shapes[0]}, got {arr.shape}", path=path, field=f"{where}.{name}"
                )
            fields[name] = arr
        rot = fields["rotation"]
        cameras.append(
            _camera(
                path,
                where,
                name=f"cam_{cam_id}",
                size=tuple(fields["size"].tolist()),
                K=fields["matrix"],
                dist=fields["distortions"].reshape(-1),
                R=rot if rot.shape == (3, 3) else rodrigues_to_matrix(rot),
                t=fields["translation"].reshape(3),
                fisheye=fisheye,
            )
        )
    if not cameras:
        raise InputError("every camera is marked ignore = true", path=path)
    return Calibration(tuple(cameras), {"source": "caliscope"})


# ---------------------------------------------------------------------- EasyMocap


def read_easymocap(
    path: str | os.PathLike,
    extri: str | os.PathLike | None = None,
    *,
    sizes: Mapping[str, tuple[int, int]] | tuple[int, int] | None = None,
) -> Calibration:
    """Read an EasyMocap ``intri.yml`` + ``extri.yml`` pair (OpenCV FileStorage YAML).

    Parameters
    ----------
    path : ``intri.yml`` or ``extri.yml`` (the other is taken from the same folder), or the folder.
    extri : the extrinsics file, when not beside ``path``.
    sizes : image (width, height) per camera name, or one size for all. By default the files'
        ``H_<cam>`` / ``W_<cam>`` entries, else (EasyMocap writes them only sometimes) the size of
        the first frame of ``videos/<cam>.*`` or ``images/<cam>/`` beside the files, as EasyMocap's
        dataset folders hold them. ``T_<cam>`` is in metres.
    """
    path = Path(path)
    folder = path if path.is_dir() else path.parent
    intri_path = folder / "intri.yml" if path.is_dir() or path.name == "extri.yml" else path
    extri_path = Path(extri) if extri is not None else folder / "extri.yml"
    intri_fs = _open_filestorage(intri_path)
    extri_fs = _open_filestorage(extri_path)
    try:
        names = _fs_names(intri_fs, intri_path)
        cameras = []
        for name in names:
            K = _fs_mat(intri_fs, intri_path, f"K_{name}", [(3, 3)])
            dist_node = intri_fs.getNode(f"dist_{name}")
            dist = (
                np.zeros(5)
                if dist_node.empty()
                else _fs_mat(intri_fs, intri_path, f"dist_{name}", [(1, 5), (5, 1), (1, 4), (4, 1)]).reshape(
                    -1
                )
            )
            if not extri_fs.getNode(f"R_{name}").empty():
                R = rodrigues_to_matrix(_fs_mat(extri_fs, extri_path, f"R_{name}", [(3, 1), (1, 3)]))
            else:
                R = _fs_mat(extri_fs, extri_path, f"Rot_{name}", [(3, 3)])
            t = _fs_mat(extri_fs, extri_path, f"T_{name}", [(3, 1), (1, 3)]).reshape(3)
            size = _easymocap_size(intri_fs, intri_path, name, sizes, folder)
            cameras.append(
                _camera(intri_path, f"camera {name}", name=name, size=size, K=K, dist=dist, R=R, t=t)
            )
    finally:
        intri_fs.release()
        extri_fs.release()
    return Calibration(tuple(cameras), {"source": "easymocap"})


def _open_filestorage(path: Path) -> cv2.FileStorage:
    if not path.is_file():
        raise MissingInputError("EasyMocap calibration file not found (intri.yml and extri.yml)", path=path)
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:  # a parse error surfaces as SystemError in cv2 4.11
        cause = exc.__cause__ or exc.__context__ or exc
        detail = str(cause).strip().splitlines()[-1] if str(cause).strip() else type(cause).__name__
        raise InputError(f"not a readable OpenCV YAML file ({detail})", path=path) from None
    if not fs.isOpened():
        raise InputError("not a readable OpenCV YAML file", path=path)
    return fs


def _fs_names(fs: cv2.FileStorage, path: Path) -> list[str]:
    node = fs.getNode("names")
    if node.empty() or not node.isSeq() or node.size() == 0:
        raise InputError("missing the 'names' list of cameras", path=path, field="names")
    names = []
    for i in range(node.size()):
        item = node.at(i)
        names.append(item.string() if item.isString() else str(int(item.real())))
    return names


def _fs_mat(fs: cv2.FileStorage, path: Path, key: str, shapes: list[tuple[int, int]]) -> np.ndarray:
    node = fs.getNode(key)
    if node.empty():
        raise InputError("missing", path=path, field=key)
    mat = node.mat()
    if mat is None:
        raise InputError("not an !!opencv-matrix", path=path, field=key)
    mat = np.asarray(mat, dtype=np.float64)
    if mat.shape not in shapes:
        raise InputError(f"expected shape {shapes[0]}, got {mat.shape}", path=path, field=key)
    if not np.all(np.isfinite(mat)):
        raise InputError("contains NaN or infinity", path=path, field=key)
    return mat


def _easymocap_size(
    fs: cv2.FileStorage,
    path: Path,
    name: str,
    sizes: Mapping[str, tuple[int, int]] | tuple[int, int] | None,
    folder: Path,
) -> tuple[int, int]:
    if sizes is not None:
        if isinstance(sizes, Mapping):
            if name not in sizes:
                raise InputError(f"no size given for camera {name!r}", field="sizes")
            w, h = sizes[name]
        else:
            w, h = sizes
        return int(w), int(h)
    h_node, w_node = fs.getNode(f"H_{name}"), fs.getNode(f"W_{name}")
    if not (h_node.empty() or w_node.empty()):
        return int(w_node.real()), int(h_node.real())
    size = first_frame_size(folder, name)
    if size is None:
        raise InputError(
            f"no image size for camera {name!r}: no H_/W_ entries and no frames in videos/{name}.* or "
            f"images/{name}/ beside the file; pass sizes={{camera: (width, height)}}",
            path=path,
            field=f"H_{name}",
        )
    log.info("camera %s: image size %dx%d taken from its frames", name, *size)
    return size


def first_frame_size(folder: Path, name: str) -> tuple[int, int] | None:
    """(width, height) of camera ``name``'s first frame in ``folder/videos/<name>.*`` or
    ``folder/images/<name>/`` (EasyMocap's dataset layout); None when there is neither."""
    videos = sorted(f for f in (folder / "videos").glob(f"{name}.*") if f.suffix.lower() in VIDEO_SUFFIXES)
    images = folder / "images" / name
    frames = (
        sorted(
            (f for f in images.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES),
            key=lambda f: natural_key(f.name),
        )
        if images.is_dir()
        else []
    )
    if videos:
        cap = cv2.VideoCapture(str(videos[0]), cv2.CAP_FFMPEG)
        try:
            ok, frame = cap.read()
        finally:
            cap.release()
        if not ok or frame is None:
            raise InputError(
                "cannot decode the first frame (corrupt file or unsupported codec)", path=videos[0]
            )
    elif frames:
        frame = cv2.imread(str(frames[0]), cv2.IMREAD_UNCHANGED)
        if frame is None:
            raise InputError("cannot read image (corrupt or unsupported file)", path=frames[0])
    else:
        return None
    return int(frame.shape[1]), int(frame.shape[0])


# ---------------------------------------------------------------------- FreeMoCap


def read_freemocap(path: str | os.PathLike, *, units: str | None = None) -> Calibration:
    """Read a FreeMoCap recording's calibration (the recording folder or its TOML file).

    FreeMoCap calibrates with anipose and writes ``<recording>_camera_calibration.toml`` in the
    anipose layout (``[cam_N]`` tables, ``[metadata]``) with translations in the unit of the
    ChArUco square size, millimetres; so ``units`` defaults to ``"mm"`` unless the file labels its
    own. The videos are in ``synchronized_videos/`` (:func:`freemocap_videos`).
    """
    path = Path(path)
    toml_path = path if path.is_file() else find_calibration_file(path)
    data = _load_toml(toml_path)
    meta = data.get("metadata", {})
    labelled = isinstance(meta, Mapping) and "units" in meta
    calib = calibration_from_dict(data, path=toml_path, units=units or (None if labelled else "mm"))
    if units is None:
        check_units(calib, toml_path)
    return Calibration(calib.cameras, {**calib.metadata, "source": "freemocap"})


def freemocap_videos(folder: str | os.PathLike, calib: Calibration) -> dict[str, Path]:
    """Camera name -> its video in a FreeMoCap recording's ``synchronized_videos/``.

    A video whose name holds the camera's name or number (``cam_0`` -> ``Camera_000``, ``Cam0``) is
    that camera's; otherwise the videos are taken in natural order, one per camera.
    """
    vids_dir = Path(folder) / FREEMOCAP_VIDEOS
    if not vids_dir.is_dir():
        raise MissingInputError(f"no {FREEMOCAP_VIDEOS}/ folder in the FreeMoCap recording", path=folder)
    videos = sorted(
        (f for f in vids_dir.iterdir() if f.suffix.lower() in VIDEO_SUFFIXES),
        key=lambda f: natural_key(f.name),
    )
    if len(videos) != len(calib):
        raise InputError(
            f"{len(videos)} videos for {len(calib)} calibrated cameras ({', '.join(calib.names)})",
            path=vids_dir,
        )
    numbers = [re.findall(r"\d+", v.stem) for v in videos]
    by_number: dict[str, Path] = {}
    for cam in calib:
        digits = re.findall(r"\d+", cam.name)
        if digits:
            hits = [v for v, n in zip(videos, numbers, strict=True) if n and int(n[-1]) == int(digits[-1])]
            if len(hits) == 1:
                by_number[cam.name] = hits[0]
    if len(set(by_number.values())) == len(calib):
        return by_number
    return dict(zip(calib.names, videos, strict=True))
