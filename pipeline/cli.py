"""The ``mocap`` command line (DESIGN.md section 8).

Each sub-command lives in ``pipeline/commands/<module>.py`` and provides

- ``add_arguments(parser: argparse.ArgumentParser) -> None``
- ``run(args: argparse.Namespace) -> int``

Modules are imported only when their command runs, so ``mocap convert`` does not pay for numba or
bpy. Errors derived from :class:`pipeline.core.errors.MocapError` (and plain ``ValueError`` /
``FileNotFoundError`` from input handling) become one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

from pipeline import __version__
from pipeline.core import progress
from pipeline.core.errors import MocapError

# command name -> (module under pipeline.commands, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "assets": ("assets", "fetch the MakeHuman (MPFB2, CC0) body assets into the cache"),
    "shape-space": ("shape_space", "build the PCA shape space from MakeHuman bodies (Blender)"),
    "subject": ("subject", "make a subject body from intuitive features"),
    "convert": ("convert", "convert motion files: BVH <-> ASF/AMC <-> joints.csv"),
    "synth": ("synth", "synthesise a capture session with ground truth from a motion clip"),
    "init": ("init", "fit the subject's shape and first pose to a session"),
    "track": ("track", "track the pose frame by frame and export BVH, ASF/AMC, joints.csv"),
    "texture": ("texture", "blend the subject's texture from the camera images"),
    "evaluate": ("evaluate", "mean per-joint position error against ground truth"),
    "bench": ("bench", "benchmarks: io, body, optimisers, render, likelihood, sessions, track"),
    "demo": ("demo", "run the whole pipeline on the shipped demo clip"),
    "segment": ("segment", "person masks and 2D body landmarks per camera (MediaPipe, extra [segment])"),
    "export": ("export", "the tracked subject (skinned, textured, animated) as FBX or glTF, by Blender"),
    "calibration": ("calibration", "other tools' calibrations in (convert); floor and up axis (align)"),
    "clean": ("clean", "clean a clip: feet pinned while in contact, optional low-pass filter"),
    "batch": ("batch", "many takes at once on Ray, from a manifest (embedded, or on a cluster)"),
}

log = logging.getLogger(__name__)


def _top_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mocap",
        description="Markerless multi-view motion capture (model-based tracking).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="commands:\n" + "\n".join(f"  {n:<12} {h}" for n, (_, h) in COMMANDS.items()),
    )
    parser.add_argument("--version", action="version", version=f"mocap {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more logging (-vv: debug)")
    parser.add_argument("-q", "--quiet", action="store_true", help="only warnings and errors, no progress")
    parser.add_argument(
        "--progress", choices=progress.MODES, default="auto",
        help="auto (a bar on a terminal, plain lines otherwise), bar, lines, json (for programs) or none",
    )  # fmt: skip
    parser.add_argument("command", choices=list(COMMANDS), metavar="COMMAND", help="see below")
    return parser


def _configure_logging(verbose: int, quiet: bool) -> None:
    level = logging.WARNING if quiet else (logging.DEBUG if verbose > 1 else logging.INFO)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    if verbose < 2:
        for noisy in ("numba", "matplotlib", "PIL"):
            logging.getLogger(noisy).setLevel(logging.WARNING)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``mocap`` and ``python -m pipeline``; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    top = _top_parser()
    # Split global options from the command and its own arguments.
    idx = next((i for i, a in enumerate(argv) if a in COMMANDS), None)
    if idx is None:
        top.parse_args(argv)  # prints help / error and exits
        return 2
    glob = top.parse_args(argv[: idx + 1])
    name = glob.command
    module_name, help_text = COMMANDS[name]
    _configure_logging(glob.verbose, glob.quiet)
    progress.set_mode("none" if glob.quiet else glob.progress)
    try:
        return _run_command(name, help_text, module_name, argv[idx + 1 :])
    finally:
        progress.set_mode("auto")  # main() may be called again in this process (tests, the add-on)


def _run_command(name: str, help_text: str, module_name: str, argv: list[str]) -> int:
    try:
        module = importlib.import_module(f"pipeline.commands.{module_name}")
    except ModuleNotFoundError as exc:
        if exc.name == f"pipeline.commands.{module_name}":
            print(f"mocap {name}: not available in this version", file=sys.stderr)
            return 2
        raise
    parser = argparse.ArgumentParser(prog=f"mocap {name}", description=help_text)
    module.add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return int(module.run(args) or 0)
    except (MocapError, ValueError, FileNotFoundError, NotADirectoryError, IsADirectoryError) as exc:
        progress.end_line()
        print(f"mocap {name}: error: {exc}", file=sys.stderr)
        log.debug("details", exc_info=True)
        return 2
    except BrokenPipeError:  # output piped into `head` and the like
        return 0
    except KeyboardInterrupt:
        progress.end_line()
        print(f"mocap {name}: interrupted", file=sys.stderr)
        return 130
