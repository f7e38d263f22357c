"""``mocap clean IN``: clean a clip: feet pinned while in contact, optional low-pass (issue #17).

- IN: a ``mocap track`` output folder (its ``motion.bvh`` is read; the cleaned clip goes to
  ``IN/clean/``: ``motion.bvh``, ``motion.asf`` + ``motion.amc``, ``joints.csv``, ``clean.json``), or
  a motion file (``.bvh``, ``.amc``; ``--out`` names the cleaned file, by its extension as in
  ``mocap convert``).
- Feet: contact from the ankle's height and speed, pinned by two-bone IK with blends
  (:mod:`pipeline.track.cleanup`); ``--no-feet`` turns it off.
- ``--lowpass HZ``: zero-phase Butterworth low-pass of every curve first; off by default.

A command of its own rather than options of ``mocap track``: tracking takes minutes per frame and
cleaning a fraction of a second, so a user tunes the clean-up on a finished take (and on clips
from elsewhere) without tracking again; the raw output stays beside the clean one for comparison.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from pipeline.commands.convert import load_motion, save_motion
from pipeline.core.atomic import atomic_write
from pipeline.core.errors import InputError, MissingInputError
from pipeline.track.cleanup import CleanConfig, clean_motion
from pipeline.track.contacts import ContactConfig


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", metavar="IN", help="a `mocap track` output folder, or a .bvh / .amc clip")
    parser.add_argument(
        "--out",
        metavar="PATH",
        help="output: a folder for a track folder (default IN/clean), a .bvh / .amc / .csv file for a clip",
    )
    parser.add_argument("--no-feet", action="store_true", help="do not pin the feet")
    parser.add_argument("--lowpass", type=float, default=0.0, metavar="HZ",
                        help="low-pass cutoff in Hz (default 0: off; 6 suits walking at 30 fps)")  # fmt: skip
    d = ContactConfig()
    parser.add_argument(
        "--contact-height",
        type=float,
        default=d.height,
        metavar="M",
        help=f"ankle height above its floor level that counts as contact (default {d.height})",
    )
    parser.add_argument(
        "--contact-speed",
        type=float,
        default=d.speed,
        metavar="M/S",
        help=f"ankle speed below which a low foot is planted (default {d.speed})",
    )
    parser.add_argument(
        "--min-frames",
        type=int,
        default=d.min_frames,
        help=f"shortest contact, longest gap closed (default {d.min_frames})",
    )
    parser.add_argument("--blend", type=int, default=d.blend,
                        help=f"frames to blend the pin in and out (default {d.blend})")  # fmt: skip
    parser.add_argument(
        "--asf", metavar="PATH", help="skeleton of an .amc input (default: the .asf beside it)"
    )


def config_from_args(args: argparse.Namespace) -> CleanConfig:
    contact = ContactConfig(height=args.contact_height, speed=args.contact_speed,
                            min_frames=args.min_frames, blend=args.blend)  # fmt: skip
    return CleanConfig(feet=not args.no_feet, contact=contact, lowpass=args.lowpass)


def run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    src = Path(args.input)
    if src.is_dir():
        clip = src / "motion.bvh"
        if not clip.is_file():
            raise MissingInputError("not a `mocap track` output folder (no motion.bvh)", path=src)
        motion = load_motion(clip)
        res = clean_motion(motion, config)
        dest = Path(args.out) if args.out else src / "clean"
        dest.mkdir(parents=True, exist_ok=True)
        written = save_motion(res.motion, dest / "motion.bvh", order=None)
        written += save_motion(res.motion, dest / "motion.amc")
        written += save_motion(res.motion, dest / "joints.csv")
    else:
        if not args.out:
            raise InputError("a clip needs --out FILE (.bvh, .amc or .csv)", field="--out")
        if Path(args.out).resolve() == src.resolve():
            raise InputError("output would overwrite the input", path=args.out)
        motion = load_motion(src, asf=args.asf)
        res = clean_motion(motion, config)
        written = save_motion(res.motion, Path(args.out), order=None)
        dest = Path(args.out).parent
    summary = {"input": str(src), "settings": {"feet": config.feet, "lowpass_hz": config.lowpass,
               "contact": vars(config.contact)}, **res.summary()}  # fmt: skip
    report = dest / (Path(args.out).stem + ".clean.json" if not src.is_dir() else "clean.json")
    with atomic_write(report, "w") as fh:
        json.dump(summary, fh, indent=1)
    n = sum(len(c) for c in res.contacts.values())
    before, after = summary["slide_before"]["mean_mm"], summary["slide_after"]["mean_mm"]
    print(f"cleaned {motion.num_frames} frames: {n} foot contacts, slide {before:.1f} -> {after:.1f} mm per "
          "contact; wrote "
          f"{', '.join(str(p) for p in [*written, report])}")  # fmt: skip
    return 0
