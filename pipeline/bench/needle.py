"""``mocap bench needle``: the needle-body fits on a synthetic session (thesis 4.3.1, figures 4.14-4.15).

On one frame of a synthetic session (true pose ``gt/poses.npz``, true silhouettes ``gt/masks``, the
performer ``gt/subject``), the needle lengths of the whole body are fitted from the initial profile
by each method (``powell``: discrete energy eq. 4.3.1; ``lm``: continuous energy eq. 4.3.2 with
uniform needles per disk; ``lm+powell``: the continuous fit, then the discrete one). For each it
reports CPU and wall time, energy evaluations and the residual XOR non-overlap per view, beside the
non-overlap of the needle body's starting shape and of the session's own (data-driven) body posed
the same way. Speed is quoted as a ratio against the Powell fit measured in the same run (CPU time:
the machine is shared). With ``--overlay DIR`` each fit's contour (green) is drawn over the camera
images with the observed silhouette's contour (red), and the XOR pixels in a second sheet.

Without ``--session``, a small capsule-body session of the shipped demo clip is synthesised in a
temporary folder.
"""

from __future__ import annotations

import argparse
import logging
import tempfile
from pathlib import Path

import cv2
import numpy as np

from pipeline.core.resources import asset_path

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--session", type=Path, default=None, help="a synthetic SESSION (with gt/)")
    parser.add_argument("--frame", type=int, default=0, help="the frame to fit (default 0)")
    parser.add_argument("--methods", default="powell,lm,lm+powell", help="comma-separated fit methods")
    parser.add_argument("--dense-jacobian", action="store_true",
                        help="continuous fit with dense finite differences")  # fmt: skip
    parser.add_argument("--overlay", type=Path, default=None, help="folder for overlay images")
    parser.add_argument("--out-subject", type=Path, default=None,
                        help="save the last method's needle subject here (for mocap track)")  # fmt: skip


def _masks(session: Path, cams, frame: int) -> np.ndarray:
    from pipeline.core.errors import MissingInputError

    out = []
    for cam in cams:
        path = session / "gt" / "masks" / cam.name / f"{frame:06d}.png"
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise MissingInputError("missing true silhouette", path=path)
        out.append(img > 0)
    return np.stack(out)


def _crop_boxes(masks: np.ndarray, margin: int = 10) -> list[tuple[slice, slice]]:
    """Per view, the bounding box of the silhouette plus a margin, all of one size (the largest)."""
    h, w = masks.shape[1:]
    boxes = []
    for m in masks:
        ys, xs = np.nonzero(m)
        if len(xs) == 0:
            boxes.append((0, 0, w, h))
            continue
        boxes.append((xs.min() - margin, ys.min() - margin, xs.max() + margin + 1, ys.max() + margin + 1))
    bw = min(w, max(b[2] - b[0] for b in boxes))
    bh = min(h, max(b[3] - b[1] for b in boxes))
    out = []
    for x0, y0, x1, y1 in boxes:
        cx, cy = (x0 + x1) // 2, (y0 + y1) // 2
        sx = int(np.clip(cx - bw // 2, 0, w - bw))
        sy = int(np.clip(cy - bh // 2, 0, h - bh))
        out.append((slice(sy, sy + bh), slice(sx, sx + bw)))
    return out


def _grid(tiles: list[np.ndarray]) -> np.ndarray:
    return np.concatenate(tiles, axis=1)


def _sheet(images: np.ndarray, model: np.ndarray, observed: np.ndarray, label: str) -> tuple[np.ndarray, ...]:
    """Two contact sheets, views side by side, cropped to the person and enlarged: contours (model
    green, observed red) and the XOR (green: model only, red: observation only, grey: both)."""
    boxes = _crop_boxes(observed > 0)
    scale = max(1, int(round(360 / (boxes[0][0].stop - boxes[0][0].start))))
    contours, xors = [], []
    for k, (ys, xs) in enumerate(boxes):
        img = np.ascontiguousarray(images[k][ys, xs])
        m, o = model[k][ys, xs] > 0, observed[k][ys, xs] > 0
        size = (img.shape[1] * scale, img.shape[0] * scale)
        big = cv2.resize(img, size, interpolation=cv2.INTER_NEAREST)
        for mask, colour in ((o, (255, 60, 60)), (m, (40, 255, 40))):
            up = cv2.resize(mask.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST)
            cs, _ = cv2.findContours(up, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
            cv2.drawContours(big, cs, -1, colour, 1)
        contours.append(big)
        x = img // 3
        x[m & o] = (110, 110, 110)
        x[m & ~o] = (40, 220, 40)
        x[~m & o] = (230, 50, 50)
        xors.append(cv2.resize(x, size, interpolation=cv2.INTER_NEAREST))
    sheets = (_grid(contours), _grid(xors))
    for sheet in sheets:
        cv2.putText(sheet, label, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    return sheets


def _demo_session(folder: Path) -> Path:
    from pipeline.io.bvh import read_bvh
    from pipeline.synth.cameras import RingRig
    from pipeline.synth.session import SynthConfig, make_session

    clip = asset_path("demo", "walk_12_01.bvh")
    config = SynthConfig(frames=1, rig=RingRig(size=(320, 240)))
    return make_session(read_bvh(clip), folder / "session", config=config, clip_name=clip.name)


def run(args: argparse.Namespace) -> dict:
    from pipeline.body.loader import load_body
    from pipeline.body.needle import needle_layout, save_needle_subject
    from pipeline.body.needle_fit import METHODS, NeedleFitConfig, PosedNeedles, fit_needles, xor_per_view
    from pipeline.core.errors import InputError
    from pipeline.io.session import Session
    from pipeline.render.raster import render_silhouette
    from pipeline.render.scene import project_vertices

    methods = [m for m in args.methods.split(",") if m]
    for m in methods:
        if m not in METHODS:
            raise InputError(f"unknown method {m!r} (have {METHODS})", field="methods")
    tmp = None
    session_path = args.session
    if session_path is None:
        tmp = tempfile.TemporaryDirectory(prefix="mocap-bench-needle-")
        session_path = _demo_session(Path(tmp.name))
    session = Session.open(session_path)
    cams = list(session.cameras)
    frame = int(args.frame)
    poses = np.load(session_path / "gt" / "poses.npz")["poses"]
    pose = poses[frame]
    masks = _masks(session_path, cams, frame)
    images = np.stack(session.frames(frame))
    truth = load_body(session_path / "gt" / "subject")
    layout = needle_layout(truth.skeleton)
    posed = PosedNeedles(layout, pose, cams)
    L0 = layout.initial_lengths()

    data_model = render_silhouette(
        project_vertices(truth.pose_vertices(pose[None])[0], cams), truth.mesh.faces, cams[0].size
    )
    rows = [
        {"body": f"{truth.kind} (data-driven, {truth.mesh.n_faces} triangles)",
         "xor_per_view": xor_per_view(data_model, masks)},
        {"body": f"needle, initial profile ({layout.faces.shape[0]} triangles)",
         "xor_per_view": xor_per_view(posed.silhouettes(L0), masks)},
    ]  # fmt: skip
    sheets = {"data_driven": data_model, "needle_initial": posed.silhouettes(L0)}
    fits = {}
    last = None
    for m in methods:
        config = NeedleFitConfig(sparse_jacobian=not args.dense_jacobian)
        L, infos = fit_needles(layout, pose, cams, masks, method=m, config=config)
        model = posed.silhouettes(L)
        fits[m] = {
            "cpu_s": sum(i.cpu_seconds for i in infos),
            "wall_s": sum(i.seconds for i in infos),
            "evaluations": sum(i.evaluations for i in infos),
            "xor_per_view": xor_per_view(model, masks),
        }
        rows.append({"body": f"needle, fitted by {m}", "xor_per_view": fits[m]["xor_per_view"]})
        sheets[f"needle_{m.replace('+', '_')}"] = model
        last = (m, L, infos)
    base = fits.get("powell")
    for rec in fits.values():
        rec["cpu_ratio_vs_powell"] = rec["cpu_s"] / base["cpu_s"] if base else None
    silhouette_px = [int(np.count_nonzero(x)) for x in masks]
    if args.overlay is not None:
        from pipeline.track.overlay import write_png

        args.overlay.mkdir(parents=True, exist_ok=True)
        for name, model in sheets.items():
            xor = xor_per_view(model, masks)
            label = f"{name}: XOR {sum(xor)} px ({100.0 * sum(xor) / sum(silhouette_px):.1f} % of silhouette)"
            contours, grid = _sheet(images, model, masks, label)
            write_png(args.overlay / f"{name}_contours.png", contours)
            write_png(args.overlay / f"{name}_xor.png", grid)
    if args.out_subject is not None and last is not None:
        m, L, infos = last
        save_needle_subject(layout, L, args.out_subject, pose,
                            extra={"frame": frame, "stages": [i.to_dict() for i in infos]})  # fmt: skip

    w, h = cams[0].size
    print(f"needle fits on {session_path} frame {frame}: {len(cams)} views {w}x{h}, "
          f"{layout.n_needles} needles, silhouette {silhouette_px} px")  # fmt: skip
    print(f"{'body':48s} {'XOR per view (px)':28s} {'total':>6s} {'% of sil.':>9s}")
    for r in rows:
        x = r["xor_per_view"]
        print(f"{r['body']:48s} {str(x):28s} {sum(x):6d} {100.0 * sum(x) / sum(silhouette_px):8.1f}%")
    print(f"{'method':12s} {'CPU s':>8s} {'wall s':>8s} {'evals':>7s} {'CPU / powell':>13s}")
    for m, rec in fits.items():
        ratio = rec["cpu_ratio_vs_powell"]
        print(f"{m:12s} {rec['cpu_s']:8.2f} {rec['wall_s']:8.2f} {rec['evaluations']:7d} "
              f"{'' if ratio is None else f'{ratio:13.3f}'}")  # fmt: skip
    record = {
        "session": str(session_path),
        "frame": frame,
        "views": len(cams),
        "size": list(cams[0].size),
        "needles": layout.n_needles,
        "silhouette_px": silhouette_px,
        "bodies": rows,
        "fits": fits,
        "dense_jacobian": bool(args.dense_jacobian),
    }
    if tmp is not None:
        tmp.cleanup()
    return record
