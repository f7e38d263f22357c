"""``mocap bench sessions``: the fixed set of benchmark sessions (issue #6), rendered with Cycles and cached.

Four sessions: a walk (CMU 12_01) and forward jumps with a turn (CMU 01_01, from frame 390 at 30 fps)
performed by two MakeHuman subjects (A: 1.80 m, 80 kg, male; B: 1.62 m, 56 kg, female); and three
low-contrast variants (#15: ``walk_A_grey`` light grey-blue clothes on a light grey floor,
``walk_B_beige`` beige on a light beige floor, ``jumps_A_dark`` dark on dark; see
:data:`pipeline.synth.appearance.LOW_CONTRAST`), only rendered when named (``--only``) or with
``--low-contrast``. The widened set (#16, ``--widened`` or by name with ``--only``:
:data:`WIDENED_SESSIONS`) adds six sessions of other stretches of 01_01 and of 131_01 (a squat, a deep
crouch and an arm raised at frame 0, two half-turns, the highest jump; found by
benchmarks/sessions/scan_clips.py), six more subjects from 1.50 to 2.00 m and 45 to 115 kg, both
genders, low-contrast garments and plain and boarded floors (``BenchSession.floor``). All are filmed by
the default 4-camera ring at 640x480, 60 frames at 30 fps, rendered by ``--renderer cycles`` (default)
or ``raster`` (``--shadows``: with the key light's cast shadow, tag suffix ``_sh``) and cached in
``$MOCAP_CACHE/bench_sessions/<name>_<renderer>_<W>x<H>_f<frames>_s<samples>/``; a session already in
the cache is reused, not rendered again. The tracking benchmarks (#7) read them.

Reported: the render time per image (the mean wall time of one beauty image inside Blender, scene set
up; and its CPU time, which is what an unloaded machine would take divided by its cores), against
the raster renderer measured in the same run on the same bodies and poses (``render_performer``
per image, numba compiled beforehand) as the ratio Cycles / raster; and the IoU of Cycles' own
coverage of the body against our masks on frame 0 of every camera.
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "cmu"


@dataclass(frozen=True)
class BenchSession:
    """A benchmark session: ``clip`` (a CMU data file) from frame ``start`` performed by ``subject``.

    ``start`` counts frames of the clip as a session takes it: its leading T-pose frame dropped, then
    resampled to 30 fps (:func:`pipeline.synth.session.clip_frames`; 01_01 has 688 such frames, 131_01
    249, 12_01 131). ``garments`` is a garment set, ``floor`` a floor pattern
    (:data:`pipeline.synth.appearance.GARMENT_SETS`, :data:`~pipeline.synth.appearance.FLOORS`).
    """

    name: str
    clip: str
    start: int
    subject: str
    seed: int
    garments: str = "random"
    floor: str = "checker"


SUBJECTS = {
    "A": "height=1.80,weight=80,gender=1",
    "B": "height=1.62,weight=56,gender=0",
    # the widened set's: 1.50 to 2.00 m (the top of the shape space's range), 45 to 115 kg, both genders
    "C": "height=1.50,weight=45,gender=0",
    "D": "height=2.00,weight=115,gender=1",
    "E": "height=1.68,weight=95,gender=0",
    "F": "height=1.82,weight=75,gender=1",
    "G": "height=1.92,weight=62,gender=1",
    "H": "height=1.58,weight=70,gender=1",
}
SESSIONS = (
    BenchSession("walk_A", "12_01.bvh", 0, "A", 11),
    BenchSession("walk_B", "12_01.bvh", 0, "B", 12),
    BenchSession("jumps_A", "01_01.bvh", 390, "A", 13),
    BenchSession("jumps_B", "01_01.bvh", 390, "B", 14),
)
LOW_CONTRAST_SESSIONS = (
    BenchSession("walk_A_grey", "12_01.bvh", 0, "A", 21, "grey"),
    BenchSession("walk_B_beige", "12_01.bvh", 0, "B", 22, "beige"),
    BenchSession("jumps_A_dark", "01_01.bvh", 390, "A", 23, "dark"),
)
# The widened set (#16): stretches found by benchmarks/sessions/scan_clips.py (frame numbers at 30 fps,
# see BenchSession), each reason in benchmarks/sessions/README.md. Every stretch fits 60 frames.
WIDENED_SESSIONS = (
    # 131_01 in its deepest crouch (pelvis at 0.48 of its standing height, knees bent 108 deg), rising
    BenchSession("crouch_F", "131_01_3dsmax_naming.bvh", 100, "F", 31, "random", "plain"),
    # 131_01 with one arm raised (hand at the top of the head), feet 0.9 m apart; then a crouching turn
    BenchSession("armup_C_grey", "131_01_3dsmax_naming.bvh", 60, "C", 32, "grey", "planks"),
    # 01_01 in the squat before a forward jump (pelvis 0.72, knees 88 deg)
    BenchSession("squat_D", "01_01.bvh", 49, "D", 33, "random", "planks"),
    # 01_01 turning round on the spot (180 deg over frames 260-300), then a squat and a jump
    BenchSession("turn_E_beige", "01_01.bvh", 255, "E", 34, "beige", "plain"),
    # 01_01 turning back, the fastest half-turn (164 deg in 30 frames), then a squat and a jump
    BenchSession("turnback_G", "01_01.bvh", 489, "G", 35, "random", "checker"),
    # 01_01 from just before its highest jump (the lower foot 0.35 m up at frame 612)
    BenchSession("jump_H_dark", "01_01.bvh", 600, "H", 36, "dark", "checker"),
)
ALL_SESSIONS = SESSIONS + LOW_CONTRAST_SESSIONS + WIDENED_SESSIONS


def _size(text: str) -> tuple[int, int]:
    from pipeline.commands.synth import _size as parse

    return parse(text)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--cache", type=Path, default=None,
                        help="cache folder (default $MOCAP_CACHE/bench_sessions)")
    parser.add_argument("--frames", type=int, default=60, help="frames per session (default 60)")
    parser.add_argument("--size", type=_size, default=(640, 480), help="image size WxH (default 640x480)")
    parser.add_argument("--renderer", choices=["cycles", "raster"], default="cycles")
    parser.add_argument("--samples", type=int, default=6, help="Cycles samples per pixel (default 6)")
    parser.add_argument("--cameras", type=int, default=4, help="cameras on the ring (default 4)")
    parser.add_argument("--only", default=None, help="comma-separated session names (default all: "
                        + ",".join(s.name for s in SESSIONS) + "; low-contrast: "
                        + ",".join(s.name for s in LOW_CONTRAST_SESSIONS) + "; widened: "
                        + ",".join(s.name for s in WIDENED_SESSIONS) + ")")
    parser.add_argument("--low-contrast", action="store_true",
                        help="add the low-contrast garment sessions to the default set")
    parser.add_argument("--widened", action="store_true",
                        help="the widened set instead of the default one (more motions, subjects "
                        "1.50-2.00 m, crouched and arm-up starts, other floors)")
    parser.add_argument("--shadows", action="store_true",
                        help="raster renderer: cast the key light's shadow on the floor")
    parser.add_argument("--force", action="store_true", help="render again even if cached")
    parser.add_argument("--data", type=Path, default=DATA, help="folder with the CMU clips")
    parser.add_argument("--shape-space", type=Path, default=None,
                        help="shape space for the subjects (default $MOCAP_CACHE/shape_space.npz)")


def cache_root(cache: Path | None) -> Path:
    from pipeline.body.assets import cache_dir

    return Path(cache) if cache is not None else Path(cache_dir()) / "bench_sessions"


def _subject(root: Path, key: str, space_path: Path | None = None):
    """(tracking body, full render body) of benchmark subject ``key``, made once into the cache."""
    from pipeline.body import proxy as px
    from pipeline.body import shape_space as ss
    from pipeline.body import subject as subj
    from pipeline.body.loader import load_body

    folder = root / "subjects" / key
    if not (folder / "subject.json").is_file():
        space = ss.load(space_path if space_path is not None else ss.default_path())
        subject = subj.make_subject(space, subj.parse_features(SUBJECTS[key]))
        tmp = folder.with_name(f".{key}.tmp")
        subj.save_subject(subject, tmp)
        px.save_proxy(px.make_proxy(subject), tmp)
        tmp.replace(folder)
    return load_body(folder), load_body(folder, mesh="full")


def _raster_seconds_per_image(session: Path, shown, frames: int) -> float:
    """Raster renderer per image on the session's own poses and cameras (numba warmed up first)."""
    from pipeline.camera.calibration import read_calibration
    from pipeline.synth.appearance import make_appearance
    from pipeline.synth.raster_render import make_room, render_performer, render_plates

    cams = list(read_calibration(session / "calibration.toml"))
    poses = np.load(session / "gt" / "poses.npz")["poses"][:frames]
    verts = shown.pose_vertices(poses)
    plates = render_plates(make_room(0), cams)
    rgb = make_appearance(shown.mesh, shown.skeleton, 0).vertex_rgb
    render_performer(verts[0], shown.mesh.faces, rgb, cams, plates, 0)  # compile
    t0 = time.perf_counter()
    for f in range(len(verts)):
        render_performer(verts[f], shown.mesh.faces, rgb, cams, plates, f)
    return (time.perf_counter() - t0) / (len(verts) * len(cams))


def choose_sessions(args: argparse.Namespace) -> tuple[BenchSession, ...]:
    """The sessions ``--only`` names (any of :data:`ALL_SESSIONS`), else the default set (plus the
    low-contrast ones with ``--low-contrast``), or the widened set with ``--widened`` (plus the
    low-contrast ones with both)."""
    from pipeline.core.errors import InputError

    if args.only:
        names = [n.strip() for n in args.only.split(",") if n.strip()]
        unknown = sorted(set(names) - {s.name for s in ALL_SESSIONS})
        if unknown:
            raise InputError(f"unknown session(s) {unknown}", field="--only")
        return tuple(s for s in ALL_SESSIONS if s.name in names)
    base = WIDENED_SESSIONS if getattr(args, "widened", False) else SESSIONS
    return base + (LOW_CONTRAST_SESSIONS if getattr(args, "low_contrast", False) else ())


def session_tag(spec: BenchSession, args: argparse.Namespace) -> str:
    """The cache folder name of a benchmark session under these settings."""
    w, h = args.size
    tag = f"{spec.name}_{args.renderer}_{w}x{h}_f{args.frames}"
    tag += f"_s{args.samples}" if args.renderer == "cycles" else ""
    tag += "_sh" if args.renderer == "raster" and getattr(args, "shadows", False) else ""
    return tag


def run(args: argparse.Namespace) -> dict:
    from pipeline.commands.convert import load_motion
    from pipeline.core.progress import ProgressBar
    from pipeline.synth.cameras import RingRig
    from pipeline.synth.contact import write_contact_sheet
    from pipeline.synth.cycles_render import CyclesSettings
    from pipeline.synth.session import SynthConfig, make_session

    root = cache_root(args.cache)
    chosen = choose_sessions(args)
    w, h = args.size
    rows = []
    for spec in chosen:
        out = root / session_tag(spec, args)
        body, shown = _subject(root, spec.subject, args.shape_space)
        cached = (out / "gt" / "subject.json").is_file() and not args.force
        t0 = time.perf_counter()
        if not cached:
            config = SynthConfig(
                frames=args.frames, start=spec.start, fps=30.0,
                rig=RingRig(count=args.cameras, size=(w, h)), renderer=args.renderer, seed=spec.seed,
                cycles=CyclesSettings(samples=args.samples, alpha_frames=(0,)),
                garments=spec.garments, shadows=bool(getattr(args, "shadows", False)), floor=spec.floor,
            )
            make_session(
                load_motion(args.data / spec.clip), out, body=body, render_body=shown, config=config,
                clip_name=spec.clip, overwrite=args.force, progress=ProgressBar(spec.name, unit="images"),
            )
            write_contact_sheet(out, out / "contact_sheet.png", frame=0)
        wall = time.perf_counter() - t0
        doc = json.loads((out / "gt" / "subject.json").read_text(encoding="utf-8"))
        cyc = doc.get("cycles", {})
        raster = _raster_seconds_per_image(out, shown, min(args.frames, 5))
        per_image = cyc.get("seconds_per_image")
        iou = list(cyc.get("alpha_iou", {}).values())
        rows.append({
            "name": spec.name,
            "clip": spec.clip,
            "start": spec.start,
            "subject": SUBJECTS[spec.subject],
            "garments": spec.garments,
            "floor": spec.floor,
            "path": str(out),
            "cached": cached,
            "frames": doc["frames"],
            "cameras": len(doc["cameras"]),
            "size": [w, h],
            "renderer": doc["renderer"],
            "samples": cyc.get("samples"),
            "seconds_per_image": per_image,
            "cpu_seconds_per_image": cyc.get("cpu_seconds_per_image"),
            "raster_seconds_per_image": raster,
            "ratio_vs_raster": (per_image / raster) if per_image else None,
            "alpha_iou_min": min(iou) if iou else None,
            "generation_wall_s": None if cached else wall,
        })
    print(f"benchmark sessions in {root} ({w}x{h}, {args.cameras} cameras, {args.frames} frames at 30 fps)")
    print(f"  {'session':<15}{'frames':>7}{'cached':>7}{'s/image':>9}{'cpu s':>8}{'raster s':>10}"
          f"{'ratio':>9}{'IoU':>8}")
    for r in rows:
        def num(v, fmt):
            return format(v, fmt) if v is not None else "-"

        print(f"  {r['name']:<15}{r['frames']:>7}{'yes' if r['cached'] else 'no':>7}"
              f"{num(r['seconds_per_image'], '.2f'):>9}{num(r['cpu_seconds_per_image'], '.2f'):>8}"
              f"{r['raster_seconds_per_image']:>10.4f}{num(r['ratio_vs_raster'], '.0f'):>9}"
              f"{num(r['alpha_iou_min'], '.4f'):>8}")
    timed = [r for r in rows if r["seconds_per_image"]]
    summary = {}
    if timed:
        summary = {
            "seconds_per_image": float(np.mean([r["seconds_per_image"] for r in timed])),
            "cpu_seconds_per_image": float(np.mean([r["cpu_seconds_per_image"] for r in timed])),
            "raster_seconds_per_image": float(np.mean([r["raster_seconds_per_image"] for r in timed])),
        }
        summary["ratio_vs_raster"] = summary["seconds_per_image"] / summary["raster_seconds_per_image"]
        print(f"  Cycles {summary['seconds_per_image']:.2f} s per image "
              f"(CPU {summary['cpu_seconds_per_image']:.2f} s), x{summary['ratio_vs_raster']:.0f} raster")
    return {"bench": "sessions", "cache": str(root), "sessions": rows, **summary}
