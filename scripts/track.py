"""Track a capture session headless, as ``mocap track`` does, optionally saving a ready .blend.

    blender -b -P scripts/track.py -- SESSION --subject SUBJECT --out OUT [mocap track options] [--blend PATH]
    python scripts/track.py SESSION --subject SUBJECT --out OUT [...] [--blend PATH]   (bpy as a module)

The options are those of ``mocap track`` (DESIGN.md section 8: ``--particles``, ``--layers``,
``--likelihood``, ``--frames A:B``, ``--resume``, ``--overlay`` ...), parsed by the pipeline's own
``pipeline.commands.track.add_arguments`` and run in-process by its ``run``. With ``--blend PATH`` the
result is also assembled in Blender and saved: the calibrated cameras with their footage as
backgrounds, the subject (rigged, skinned) when its shape space is available, and ``OUT/motion.bvh``
as an armature animating it. ``--blend`` alone with ``--no-track`` assembles an existing OUT.

Bad input (missing session or subject, unknown option value, a tracker error) prints one line on
stderr and exits 2; nothing is half-written.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
from pathlib import Path

# A `blender -b -P` script is not an extension: make the repository importable explicitly.
_REPO = Path(__file__).resolve().parent.parent
if str(_REPO) not in sys.path:
    sys.path.insert(0, str(_REPO))

PROG = "track.py"
log = logging.getLogger("scripts.track")


class ScriptError(Exception):
    """One-line failure of this script (exit status 2)."""


def _track_module():
    try:
        return importlib.import_module("pipeline.commands.track")
    except ModuleNotFoundError as exc:
        if exc.name == "pipeline.commands.track":
            return None
        raise


def make_parser(track) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=PROG, description="mocap track, from Blender or the bpy module")
    if track is not None:
        track.add_arguments(parser)
    else:  # the documented interface (DESIGN.md section 8), so bad input is still caught first
        parser.add_argument("session")
        parser.add_argument("--subject", required=True)
        parser.add_argument("--out", required=True)
    parser.add_argument("--blend", help="also save a .blend with cameras, footage, subject and animation")
    parser.add_argument("--no-track", action="store_true",
                        help="do not track; only assemble the .blend from an existing OUT")
    return parser


def check_inputs(args: argparse.Namespace) -> None:
    """Refuse early, with one line, what would fail later."""
    session = getattr(args, "session", None)
    if session is not None and not os.path.isdir(session):
        raise ScriptError(f"{session}: no such session folder")
    subject = getattr(args, "subject", None)
    if subject is not None and not os.path.isdir(subject) and not args.no_track:
        raise ScriptError(f"{subject}: no such subject folder (make one with 'mocap init' or 'mocap subject "
                          "make')")
    if args.blend:
        if not args.blend.endswith(".blend"):
            raise ScriptError(f"{args.blend}: --blend must name a .blend file")
        parent = os.path.dirname(os.path.abspath(args.blend))
        if not os.path.isdir(parent):
            raise ScriptError(f"{parent}: the folder for --blend does not exist")
    if args.no_track and not os.path.isfile(os.path.join(args.out, "motion.bvh")):
        raise ScriptError(f"{os.path.join(args.out, 'motion.bvh')}: nothing tracked yet (drop --no-track)")


def assemble_blend(session: str, subject: str | None, out: str, blend: str) -> list[str]:
    """Save a .blend: cameras + footage of ``session``, the subject, ``out/motion.bvh`` animating it.

    Returns the warnings (parts that could not be added, e.g. no shape space for the subject mesh).
    """
    import bpy

    import blender_addon

    warnings: list[str] = []

    def report(level: set, message: str) -> None:
        if "ERROR" in level or "WARNING" in level:
            warnings.append(message)
        log.info(message)

    bpy.ops.wm.read_factory_settings(use_empty=True)
    registered = hasattr(bpy.types.Scene, "mocap")
    if not registered:
        blender_addon.register()
    try:
        from blender_addon.io_motion import work as io_work
        from blender_addon.session import work as session_work
        from blender_addon.subject import work as subject_work

        context = bpy.context
        context.scene.mocap.session.session_dir = os.path.abspath(session)
        session_work.open_session(context, os.path.abspath(session), report=report)
        if subject:
            context.scene.mocap.subject.subject_dir = os.path.abspath(subject)
            try:
                subject_work.load_subject_folder(context, os.path.abspath(subject))
                subject_work.select_subject_mesh(context)
            except (ValueError, OSError, ImportError) as exc:
                report({"WARNING"}, f"subject not added: {exc}")
        io_work.load(context, os.path.join(out, "motion.bvh"), report=report,
                     frame_start=context.scene.frame_start, use_selected_mesh=True)
        bpy.ops.wm.save_as_mainfile(filepath=os.path.abspath(blend), check_existing=False)
    finally:
        if not registered:
            blender_addon.unregister()
    return warnings


def missing_environment() -> str:
    """One line saying how to run this script where the pipeline's packages are, or "" when they are.

    A Blender binary runs its own Python, which has numpy (4.2+ builds) but not the pipeline's other
    packages (OpenCV, numba, ...) and ignores ``PYTHONPATH`` unless started with
    ``--python-use-system-env``.
    """
    import importlib.util

    missing = [m for m in ("numpy", "cv2", "numba", "scipy") if importlib.util.find_spec(m) is None]
    if not missing:
        return ""
    version = f"{sys.version_info.major}.{sys.version_info.minor}"
    return (f"{PROG}: error: this Python ({sys.executable}, {version}) lacks {', '.join(missing)}: install "
            f"the pipeline (pip install -e .) in a Python {version} environment and run "
            f"PYTHONPATH=ENV/lib/python{version}/site-packages blender -b --python-use-system-env "
            "--python-exit-code 2 -P scripts/track.py -- ..., or run 'mocap track' / "
            "'python scripts/track.py' in that environment (see blender_addon/README.md)")


def main(argv: list[str] | None = None) -> int:
    if argv is None:
        argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    problem = missing_environment()
    if problem:
        print(problem, file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    from pipeline.core.errors import MocapError

    track = _track_module()
    args = make_parser(track).parse_args(argv)
    try:
        check_inputs(args)
        if not args.no_track:
            if track is None:
                raise ScriptError("mocap track is not available in this version of the pipeline")
            code = int(track.run(args) or 0)
            if code:
                return code
        if args.blend:
            for warning in assemble_blend(args.session, args.subject, args.out, args.blend):
                print(f"{PROG}: warning: {warning}", file=sys.stderr)
            print(f"{PROG}: saved {args.blend}", file=sys.stderr)
    except (ScriptError, MocapError, ValueError, FileNotFoundError, NotADirectoryError, RuntimeError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
