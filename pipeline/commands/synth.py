"""``mocap synth MOTION --out SESSION``: a synthetic capture session with ground truth (issue #6)."""

from __future__ import annotations

import argparse
from pathlib import Path

from pipeline.core.errors import InputError
from pipeline.core.progress import ProgressBar


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must look like 640x480, not {text!r}") from None
    return w, h


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("motion", type=Path, help="BVH or AMC clip (CMU naming)")
    parser.add_argument("--out", type=Path, required=True, help="SESSION folder to create")
    parser.add_argument("--asf", type=Path, help="the ASF of an AMC clip (default: the .asf beside it)")
    parser.add_argument("--cameras", type=int, default=4, help="cameras on the ring (default 4)")
    parser.add_argument("--size", type=_size, default=(640, 480), help="image size WxH (default 640x480)")
    parser.add_argument("--frames", type=int, default=60, help="frames to take (default 60)")
    parser.add_argument("--start", type=int, default=0, help="first frame at the session's fps (default 0)")
    parser.add_argument("--fps", type=float, default=30.0, help="session frame rate (default 30)")
    parser.add_argument("--radius", type=float, default=4.5, help="camera ring radius, metres (default 4.5)")
    parser.add_argument(
        "--fov", type=float, default=55.0, help="horizontal field of view, degrees (default 55)"
    )
    parser.add_argument(
        "--subject",
        default=None,
        help="a SUBJECT folder, or features height=1.75,weight=70,... for a MakeHuman body "
        "(needs `mocap assets fetch` and a shape space); default a 1.75 m capsule body",
    )
    parser.add_argument(
        "--body", choices=["makehuman", "capsule"], default=None, help="body kind for --subject features"
    )
    parser.add_argument("--renderer", choices=["raster", "cycles"], default="raster")
    parser.add_argument("--samples", type=int, default=6, help="Cycles samples per pixel (default 6)")
    parser.add_argument(
        "--garments", default="random",
        help="random (colours from the seed) or a low-contrast set on a floor of nearly its colour: "
        "grey, beige, dark (pipeline.synth.appearance.GARMENT_SETS; default random)",
    )  # fmt: skip
    parser.add_argument("--floor", default="checker",
                        help="floor pattern: checker (0.5 m tiles), plain or planks (default checker)")
    parser.add_argument("--shadows", action="store_true",
                        help="raster renderer: cast the key light's shadow on the floor (Cycles always does)")
    parser.add_argument("--seed", type=int, default=0, help="colours, room, gains and noise (default 0)")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing SESSION folder")


def resolve_body(spec: str | None, kind: str | None, work: Path):
    """(tracking body, body to render) for a --subject argument."""
    from pipeline.body.loader import capsule_subject, load_body

    if spec is None:
        return capsule_subject(), None
    if Path(spec).is_dir():
        body = load_body(spec)
        return body, (load_body(spec, mesh="full") if body.kind == "makehuman" else None)
    from pipeline.body.subject import parse_features

    features = parse_features(spec)
    if kind == "capsule":
        return capsule_subject(height=features.get("height")), None
    from pipeline.body import proxy as px
    from pipeline.body import shape_space as ss
    from pipeline.body import subject as subj

    space = ss.load(ss.default_path())
    subject = subj.make_subject(space, features)
    folder = work / "subject"
    subj.save_subject(subject, folder)
    px.save_proxy(px.make_proxy(subject), folder)
    return load_body(folder), load_body(folder, mesh="full")


def run(args: argparse.Namespace) -> int:
    import tempfile

    from pipeline.core.atomic import check_output_path
    from pipeline.synth.cameras import RingRig
    from pipeline.synth.session import SynthConfig, make_session

    check_output_path(args.out, "--out")
    if args.out.exists() and not args.overwrite:
        raise InputError("already exists; choose another --out or remove it", path=args.out)
    from pipeline.commands.convert import load_motion

    motion = load_motion(args.motion, asf=args.asf)
    if motion.num_frames == 0:
        raise InputError("the clip has no frames", path=args.motion)
    rig = RingRig(count=args.cameras, radius=args.radius, fov=args.fov, size=args.size)
    from pipeline.synth.cycles_render import CyclesSettings

    config = SynthConfig(
        frames=args.frames, start=args.start, fps=args.fps, rig=rig, renderer=args.renderer, seed=args.seed,
        cycles=CyclesSettings(samples=args.samples), garments=args.garments, shadows=args.shadows,
        floor=args.floor,
    )
    with tempfile.TemporaryDirectory() as work:
        body, shown = resolve_body(args.subject, args.body, Path(work))
        out = make_session(
            motion,
            args.out,
            body=body,
            render_body=shown,
            config=config,
            clip_name=args.motion.name,
            overwrite=args.overwrite,
            progress=ProgressBar("synth", unit="frames"),
        )
    print(f"session -> {out} ({args.cameras} cameras, {args.size[0]}x{args.size[1]})")
    return 0
