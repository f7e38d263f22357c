"""``mocap texture``: blend a session's images onto a subject's UV atlas and write ``SUBJECT/texture.png``.

The subject's tracking proxy carries the atlas (``proxy.npz``: xatlas UVs, ``atlas_size``); the texture
is blended onto it (pipeline/texture/blend.py) from the frames asked for, each posed by

- ``SUBJECT/subject.json``'s pose of the frame ``mocap init`` fitted (``fitted_frame`` /
  ``fitted_pose``; a subject without them: ``initial_pose`` for the first frame) when no pose file is
  given (:mod:`pipeline.body.start_poses`),
- a pose file (``--poses``): a tracking result ``OUT/pose.npz`` or a synthetic session's
  ``SESSION/gt/poses.npz`` (``poses (N, 25)``, optional ``frames (N,)``),
- and, for other frames without a pose file, ``SESSION/gt/poses.npz`` when the session has one.

Writes, each atomically: ``SUBJECT/texture.png`` (sRGB, the atlas, v up = image top),
``SUBJECT/texture_cases.png`` (grey levels :data:`CASE_GREY`: which case of 6.2 coloured each texel),
``SUBJECT/texture_full.png`` (optional: the same texture on the full mesh's MakeHuman UVs, for
Blender), ``SUBJECT/texture_preview.png`` (for every camera of the first frame: the real image next to the
textured subject rendered with the same camera, both cropped around the subject), and
``SUBJECT/texture.json`` (frames, poses used, coverage figures).
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from pipeline.body.start_poses import read_start_poses
from pipeline.core.atomic import atomic_save, atomic_write
from pipeline.core.errors import InputError, MissingInputError
from pipeline.core.progress import Progress, report
from pipeline.texture.binding import BindingConfig, bind_vertices, weld_vertices
from pipeline.texture.blend import TextureResult, blend_texture, rasterise_atlas

log = logging.getLogger(__name__)

#: Grey level of each texel's 6.2 case in ``texture_cases.png``: outside the charts 0, filled 85,
#: interpolated from bound vertices 170, blended from common images 255.
CASE_GREY = np.array([0, 255, 170, 85], dtype=np.uint8)

__all__ = [
    "CASE_GREY",
    "load_cases",
    "load_texture",
    "parse_frames",
    "render_preview",
    "reprojection_errors",
    "resolve_poses",
    "save_png",
    "texture_session",
]


def parse_frames(text: str | None, n_frames: int) -> list[int] | None:
    """``"A:B"``, ``"A:B:S"`` (0-based, B exclusive) or ``"0,10,20"`` -> frame list; ``None`` stays None."""
    if text is None:
        return None
    text = text.strip()
    try:
        if ":" in text:
            parts = [int(p) if p.strip() else None for p in text.split(":")]
            if len(parts) not in (2, 3):
                raise ValueError
            frames = list(range(n_frames))[slice(*parts)]
        else:
            frames = [int(p) for p in text.split(",") if p.strip()]
    except ValueError:
        raise InputError(f"expected A:B, A:B:S or a list 0,10,20, got {text!r}", field="frames") from None
    bad = [f for f in frames if not 0 <= f < n_frames]
    if bad:
        raise InputError(f"frames {bad} are outside the session's 0..{n_frames - 1}", field="frames")
    if not frames:
        raise InputError(f"{text!r} selects no frame of {n_frames}", field="frames")
    return sorted(set(frames))


def _read_pose_file(path: Path, n_dofs: int) -> dict[int, np.ndarray]:
    if not path.is_file():
        raise MissingInputError("pose file not found", path=path)
    try:
        z = np.load(path, allow_pickle=False)
        poses = np.asarray(z["poses"], dtype=np.float64)
        frames = np.asarray(z["frames"], dtype=np.int64) if "frames" in z else np.arange(len(poses))
    except (KeyError, ValueError, OSError) as exc:
        raise InputError(f"unreadable pose file ({exc}); expected 'poses' (N, D)", path=path) from None
    if poses.ndim != 2 or poses.shape[1] != n_dofs or len(frames) != len(poses):
        raise InputError(
            f"expected poses ({len(frames)}, {n_dofs}), got {poses.shape}", path=path, field="poses"
        )
    if not np.all(np.isfinite(poses)):
        raise InputError("poses are not all finite", path=path, field="poses")
    return {int(f): p for f, p in zip(frames, poses, strict=True)}


def resolve_poses(
    session_root: Path,
    initial_pose: np.ndarray,
    n_frames: int,
    frames: Sequence[int] | None,
    poses_path: Path | None,
    pose_frame: int = 0,
) -> tuple[list[int], np.ndarray, str]:
    """The frames to blend and their poses (module docstring): ``(frames, poses (N, D), source)``;
    ``initial_pose`` is the subject's pose of frame ``pose_frame``."""
    d = len(initial_pose)
    if poses_path is not None:
        table = _read_pose_file(Path(poses_path), d)
        if frames is None:
            inside = [f for f in table if 0 <= f < n_frames]
            frames = [min(inside)] if inside else []
        missing = [f for f in frames if f not in table]
        if missing or not frames:
            raise InputError(f"the pose file has no pose for frames {missing or 'of the session'}",
                             path=poses_path, field="frames")
        return list(frames), np.stack([table[f] for f in frames]), str(poses_path)
    if frames is None or list(frames) == [pose_frame]:
        return [pose_frame], np.asarray(initial_pose, dtype=np.float64)[None], "subject initial_pose"
    gt = session_root / "gt" / "poses.npz"
    if gt.is_file():
        log.info("posing frames %s by the session's ground truth %s", list(frames), gt)
        table = _read_pose_file(gt, d)
        missing = [f for f in frames if f not in table]
        if missing:
            raise InputError(f"no ground-truth pose for frames {missing}", path=gt, field="frames")
        return list(frames), np.stack([table[f] for f in frames]), str(gt)
    raise InputError(
        f"frames other than {pose_frame} need their poses: pass --poses OUT/pose.npz (a tracking result)",
        field="poses",
    )


def save_png(path: str | os.PathLike, rgb: np.ndarray) -> Path:
    """Write an RGB image (uint8, or float in [0, 1]) as PNG, atomically."""
    img = np.asarray(rgb)
    if img.dtype != np.uint8:
        img = np.clip(np.rint(np.asarray(img, dtype=np.float64) * 255.0), 0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(".png", cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    if not ok:
        raise OSError(f"could not encode {path}")
    atomic_save(path, lambda fh: fh.write(buf.tobytes()))
    return Path(path)


def load_texture(subject: str | os.PathLike) -> np.ndarray:
    """``SUBJECT/texture.png`` (or the file itself) as float64 sRGB ``(H, W, 3)`` in [0, 1]."""
    path = Path(subject)
    if path.is_dir():
        path = path / "texture.png"
    if not path.is_file():
        raise MissingInputError("no texture; blend one with `mocap texture SESSION --subject SUBJECT`",
                                path=path)
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise InputError("unreadable texture image", path=path)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB).astype(np.float64) / 255.0


def write_full_mesh_texture(
    subject: str | os.PathLike,
    out: str | os.PathLike | None = None,
    texture: np.ndarray | None = None,
    proxy=None,
    size: int = 0,
) -> Path:
    """The proxy-atlas texture carried over to the full mesh's MakeHuman UVs, written as PNG.

    This is what Blender shows on the subject's full mesh (its UVs are MakeHuman's, not the proxy's
    xatlas atlas that ``texture.png`` is in; :func:`pipeline.texture.transfer.transfer_texture`).

    Parameters
    ----------
    subject : the subject folder.
    out : the PNG to write (default ``SUBJECT/texture_full.png``).
    texture : (H, W, 3) float proxy-atlas texture (default: ``SUBJECT/texture.png``).
    proxy : the subject's proxy (default: ``SUBJECT/proxy.npz``).
    size : texels of the square full-mesh atlas (0: the longer side of ``texture``).
    """
    from pipeline.body.proxy import load_proxy
    from pipeline.body.subject import load_subject, subject_body_mesh
    from pipeline.texture.transfer import transfer_texture

    texture = load_texture(subject) if texture is None else texture
    proxy = load_proxy(subject) if proxy is None else proxy
    full = subject_body_mesh(load_subject(subject), uvs=True)
    size = int(size) or max(texture.shape[:2])
    full_tex = transfer_texture(
        texture, proxy.vertices, proxy.triangles, proxy.uvs, full.vertices, full.faces, full.uvs, (size, size)
    )
    return save_png(Path(subject) / "texture_full.png" if out is None else out, full_tex)


def load_cases(subject: str | os.PathLike) -> np.ndarray:
    """``SUBJECT/texture_cases.png`` back as the (H, W) int8 case map (0 outside, 1, 2, 3: the 6.2 cases)."""
    path = Path(subject)
    if path.is_dir():
        path = path / "texture_cases.png"
    grey = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if grey is None:
        raise MissingInputError("no texture case map; run `mocap texture`", path=path)
    lut = np.zeros(256, np.int8)
    lut[CASE_GREY] = np.arange(len(CASE_GREY), dtype=np.int8)
    return lut[grey]


def _crop_box(screen: np.ndarray, size: tuple[int, int], margin: float = 0.15) -> tuple[int, int, int, int]:
    w, h = size
    ok = np.isfinite(screen[:, :2]).all(axis=1) & (screen[:, 2] > 0)
    if not ok.any():
        return 0, 0, w, h
    x0, y0 = screen[ok, :2].min(axis=0)
    x1, y1 = screen[ok, :2].max(axis=0)
    pad = margin * max(x1 - x0, y1 - y0)
    x0, y0 = int(max(0, np.floor(x0 - pad))), int(max(0, np.floor(y0 - pad)))
    x1, y1 = int(min(w, np.ceil(x1 + pad))), int(min(h, np.ceil(y1 + pad)))
    if x1 - x0 < 8 or y1 - y0 < 8:
        return 0, 0, w, h
    return x0, y0, x1, y1


def render_preview(
    posed: np.ndarray,
    faces: np.ndarray,
    uvs: np.ndarray,
    texture: np.ndarray,
    cameras: Sequence,
    images: Sequence[np.ndarray],
    *,
    tile_height: int = 360,
    background: float = 0.5,
    columns: int = 2,
) -> np.ndarray:
    """Per camera: the real image and the textured subject rendered by that camera, side by side.

    Both are cropped to the subject's projected bounding box (plus a margin) and scaled to
    ``tile_height`` pixels; the camera pairs are laid out in ``columns`` columns.
    Returns (H, W, 3) uint8 RGB.
    """
    from pipeline.render.raster import render_textured
    from pipeline.render.scene import project_vertices

    rows = []
    for cam, img in zip(cameras, images, strict=True):
        sv = project_vertices(posed, [cam])[0]
        syn = render_textured(sv, faces, cam.size, uvs, texture, background=background)
        x0, y0, x1, y1 = _crop_box(sv, cam.size)
        real = np.asarray(img)[y0:y1, x0:x1]
        syn8 = np.clip(np.rint(syn[y0:y1, x0:x1] * 255.0), 0, 255).astype(np.uint8)
        s = tile_height / real.shape[0]
        dsize = (max(1, int(round(real.shape[1] * s))), tile_height)
        interp = cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR
        tiles = [cv2.resize(np.ascontiguousarray(t), dsize, interpolation=interp) for t in (real, syn8)]
        row = np.concatenate([tiles[0], np.full((tile_height, 4, 3), 255, np.uint8), tiles[1]], axis=1)
        cv2.putText(row, cam.name, (6, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 0), 2, cv2.LINE_AA)
        rows.append(row)
    width = max(r.shape[1] for r in rows)
    rows = [np.pad(r, ((0, 4), (0, width + 8 - r.shape[1]), (0, 0)), constant_values=255) for r in rows]
    columns = max(1, min(int(columns), len(rows)))
    blank = np.full_like(rows[0], 255)
    lines = [np.concatenate((rows[i : i + columns] + [blank] * columns)[:columns], axis=1)
             for i in range(0, len(rows), columns)]  # fmt: skip
    return np.concatenate(lines, axis=0)


def reprojection_errors(
    posed: np.ndarray,
    faces: np.ndarray,
    uvs: np.ndarray,
    texture: np.ndarray,
    cameras: Sequence,
    images: Sequence[np.ndarray],
) -> list[float]:
    """Median CIEDE2000 per camera between the textured subject rendered there and the real image, over
    the pixels the subject covers (a self-consistency figure: it mixes texture and registration error)."""
    from pipeline.observe.colour import delta_e_ciede2000, rgb_to_lab
    from pipeline.render.raster import render_textured, render_visibility
    from pipeline.render.scene import project_vertices

    out = []
    for cam, img in zip(cameras, images, strict=True):
        sv = project_vertices(posed, [cam])[0]
        face, _ = render_visibility(sv, faces, cam.size, depth=False)
        on = face >= 0
        if not on.any():
            out.append(float("nan"))
            continue
        syn = render_textured(sv, faces, cam.size, uvs, texture)[on]
        real = np.asarray(img)[on]
        de = delta_e_ciede2000(rgb_to_lab(np.clip(syn, 0, 1), np.float64), rgb_to_lab(real, np.float64))
        out.append(float(np.median(de)))
    return out


class _LazyFrames(Sequence):
    """The session's frames ``(camera, frame)`` as a sequence read on demand (bounded memory)."""

    def __init__(self, session, keys: list[tuple[int, int]]) -> None:
        self.session = session
        self.keys = keys

    def __len__(self) -> int:
        return len(self.keys)

    def __getitem__(self, m):
        if isinstance(m, slice):
            return [self[i] for i in range(*m.indices(len(self)))]
        c, f = self.keys[m]
        return self.session.frame(c, f)


def texture_session(
    session_path: str | os.PathLike,
    subject: str | os.PathLike,
    *,
    frames: str | None = None,
    poses: str | os.PathLike | None = None,
    calibration: str | os.PathLike | None = None,
    config: BindingConfig | None = None,
    background_check: bool = True,
    inpaint: bool = False,
    out: str | os.PathLike | None = None,
    preview: bool = True,
    full_mesh: int = 0,
    progress: Progress | None = None,
) -> dict:
    """Blend the texture of ``subject`` from a session (module docstring) and write the files.

    Parameters
    ----------
    session_path : the SESSION folder; subject : the SUBJECT folder (a MakeHuman subject with a proxy).
    frames : frame selection (:func:`parse_frames`); default the first frame.
    poses : pose file (``pose.npz``) for the frames; default as in the module docstring.
    calibration : a calibration file if not ``SESSION/calibration.toml``.
    config : binding settings; background_check : the registration-error check against the clean
        plates (or temporal-median backgrounds when the session has none).
    inpaint : inpaint texels no camera saw (OpenCV) instead of interpolating filled vertex colours.
    out : the texture file (default ``SUBJECT/texture.png``); the preview and ``texture.json`` go beside.
    preview : write ``texture_preview.png``.
    full_mesh : also write ``texture_full.png``, the texture carried over to the full mesh's MakeHuman
        UVs (what Blender shows), this many texels square; 0 = not.

    Returns
    -------
    The summary written to ``texture.json``.
    """
    from pipeline.body.loader import load_body
    from pipeline.body.proxy import load_proxy
    from pipeline.io.session import Session, estimate_background

    subject = Path(subject)
    body = load_body(subject)
    if body.kind != "makehuman":
        raise InputError(
            "a capsule subject has no UV atlas to texture; use a MakeHuman subject", path=subject
        )
    proxy = load_proxy(subject)
    if proxy.atlas_size[0] < 1 or proxy.atlas_size[1] < 1:
        raise InputError("the proxy has no UV atlas; remake the subject", path=subject / "proxy.npz")
    config = config or BindingConfig()
    session = Session.open(session_path, calibration=calibration, allow_crop=8, cache_frames=8)
    try:
        chosen = parse_frames(frames, session.n_frames)
        known = read_start_poses(subject, body.initial_pose)  # the fitted frame's pose, where recorded
        fitted = known.fitted_frame is not None and known.of_session(session.root)
        frame0 = known.fitted_frame if fitted else 0
        pose0 = known.poses[frame0] if fitted else body.initial_pose
        used, pose_arr, pose_source = resolve_poses(
            session.root, pose0, session.n_frames, chosen, Path(poses) if poses else None, frame0
        )
        posed_frames = body.pose_vertices(pose_arr)  # (N, V, 3)
        cams, posed, keys, backs = [], [], [], []
        plates = []
        for c in range(session.n_cameras):
            plate = session.background(c) if background_check else None
            if plate is None and background_check:
                log.info("no clean plate for %s: estimating the background (temporal median)",
                         session.cameras[c].name)
                plate = estimate_background(session, c)
            plates.append(plate)
        for i, f in enumerate(used):
            for c, cam in enumerate(session.cameras):
                cams.append(cam)
                posed.append(posed_frames[i])
                keys.append((c, f))
                backs.append(plates[c])
        images = _LazyFrames(session, keys)
        posed_arr = np.stack(posed)
        weld = weld_vertices(proxy.vertices, proxy.triangles)
        report(progress, 0, 3, f"binding {len(keys)} images")
        binding = bind_vertices(posed_arr, proxy.triangles, cams, images=images,
                                backgrounds=backs if background_check else None, weld=weld, config=config)
        report(progress, 1, 3, "blending")
        atlas = rasterise_atlas(proxy.uvs, proxy.triangles, proxy.atlas_size)
        result: TextureResult = blend_texture(
            posed_arr, proxy.triangles, proxy.uvs, cams, images, binding, atlas, weld=weld, inpaint=inpaint
        )
        report(progress, 2, 3, "writing")
        tex_path = Path(out) if out is not None else subject / "texture.png"
        tex_path.parent.mkdir(parents=True, exist_ok=True)
        save_png(tex_path, result.texture)
        cases_path = tex_path.with_name(tex_path.stem + "_cases.png")
        ok, cases_png = cv2.imencode(".png", CASE_GREY[result.case])
        if not ok:
            raise OSError(f"could not encode {cases_path}")
        atomic_save(cases_path, lambda fh: fh.write(cases_png.tobytes()))
        written = {"texture": str(tex_path), "cases": str(cases_path)}
        if preview:
            n = session.n_cameras
            sheet = render_preview(posed_arr[0], proxy.triangles, proxy.uvs, result.texture,
                                   cams[:n], images[:n])
            prev_path = tex_path.with_name(tex_path.stem + "_preview.png")
            save_png(prev_path, sheet)
            written["preview"] = str(prev_path)
        if full_mesh:
            full_path = tex_path.with_name(tex_path.stem + "_full.png")
            write_full_mesh_texture(subject, full_path, result.texture, proxy, full_mesh)
            written["full_mesh"] = str(full_path)
        n = session.n_cameras
        errors = reprojection_errors(posed_arr[0], proxy.triangles, proxy.uvs, result.texture,
                                     cams[:n], images[:n])  # fmt: skip
        summary = {
            "session": str(session.root),
            "subject": str(subject),
            "frames": used,
            "poses": pose_source,
            "cameras": session.names,
            "atlas_size": list(proxy.atlas_size),
            "background_check": bool(background_check),
            "binding": {k: getattr(config, k) for k in config.__dataclass_fields__},
            "coverage": result.stats,
            "reprojection_ciede2000_median": dict(zip(session.names, errors, strict=True)),
            "files": written,
        }
        with atomic_write(tex_path.with_name(tex_path.stem + ".json"), "w") as fh:
            json.dump(summary, fh, indent=1)
        report(progress, 3, 3, "written")
        return summary
    finally:
        session.close()
