"""``mocap export OUT --format fbx|glb --out FILE``: the tracked subject as FBX or glTF (issue #17).

OUT is a ``mocap track`` output folder; the subject is the one its ``report.json`` names (or
``--subject``). The scene (the skinned, textured subject driven by ``OUT/motion.bvh``) is built and
written by Blender's own exporters in a Blender job (:mod:`blender_addon.io_motion.scene_export`), so
``pipeline`` never imports bpy.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from pipeline.core.blender_job import BlenderJob, run_job
from pipeline.core.errors import InputError, MissingInputError

FORMATS = ("fbx", "glb", "gltf")
JOB_MODULE = "blender_addon.io_motion.scene_export"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("out", type=Path, help="a 'mocap track' output folder (motion.bvh, report.json)")
    parser.add_argument("--format", choices=FORMATS, default=None,
                        help="fbx, glb (binary glTF) or gltf (default: from --out's extension)")  # fmt: skip
    parser.add_argument("--out", dest="file", type=Path, required=True, help="the file to write")
    parser.add_argument("--subject", type=Path, help="subject folder (default: the one in OUT/report.json)")
    parser.add_argument("--blender", help="a Blender binary to export with (default: bpy as a module)")
    parser.add_argument("--timeout", type=float, default=600.0, help="stop Blender after this many seconds")


def subject_of_track_output(out: Path) -> Path:
    """The subject folder that ``mocap track`` tracked ``out`` with (``out/report.json``'s ``subject``)."""
    report_path = out / "report.json"
    if not report_path.is_file():
        raise MissingInputError("no report.json here: is this a 'mocap track' output folder?", path=out)
    try:
        report = json.loads(report_path.read_text(encoding="utf-8"))
    except ValueError as exc:
        raise InputError(f"not JSON ({exc})", path=report_path) from None
    subject = report.get("subject") if isinstance(report, dict) else None
    if not isinstance(subject, str) or not subject:
        raise InputError("no subject named (pass --subject)", path=report_path, field="subject")
    path = Path(subject)
    return path if path.is_absolute() or path.is_dir() else out / path


def export_job(out: Path, file: Path, fmt: str, subject: Path) -> BlenderJob:
    """The Blender job that writes ``file`` from the track output ``out`` and ``subject``."""
    return BlenderJob(
        f"{fmt} export", JOB_MODULE, (str(out), str(file), "--format", fmt, "--subject", str(subject))
    )


def run(args: argparse.Namespace) -> int:
    fmt = args.format or args.file.suffix.lstrip(".").lower()
    if fmt not in FORMATS:
        raise InputError(f"unknown format {fmt!r}: use --format fbx|glb|gltf", field="--format")
    if not (args.out / "motion.bvh").is_file():
        raise MissingInputError("no motion.bvh here (run 'mocap track' first)", path=args.out)
    subject = args.subject or subject_of_track_output(args.out)
    if not (subject / "subject.json").is_file():
        raise MissingInputError("no subject.json here (pass --subject)", path=subject)
    result = run_job(export_job(args.out.resolve(), args.file.resolve(), fmt, subject.resolve()),
                     blender=args.blender, timeout_s=args.timeout)  # fmt: skip
    summary = json.loads(result.stdout[-1]) if result.stdout and result.stdout[-1].startswith("{") else {}
    print(
        f"{fmt} -> {args.file}: {summary.get('bones', '?')} bones, {summary.get('vertices', '?')} vertices, "
        f"{summary.get('frames', '?')} frames at {summary.get('fps', '?')} fps, "
        f"{'textured' if summary.get('textured') else 'untextured'} ({result.wall_s:.1f} s in Blender)"
    )
    return 0
