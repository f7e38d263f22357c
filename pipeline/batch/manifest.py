"""The batch manifest ``batch.toml`` (issue #18): which takes to track, by whom, with what settings.

Shape (keys may grow, these stay)::

    output = "runs/day1"            # one folder per take under it, plus batch_report.json
    cpus_per_task = 1               # optional: CPUs each task declares (numba / OpenCV threads)
    retries = 3                     # optional: times Ray reruns a task whose worker died
    [settings]                      # any `mocap track` option, by its long name
    particles = 200
    likelihood = "silhouette"
    [performer.A]                   # optional: which take fits A's subject, and `mocap init` options
    take = "take01"                 # default: A's first take
    body = "capsule"                # ... or `subject = "path"` to use a subject made before (no init)
    [[take]]
    session = "captures/day1/take01"   # a folder, or a glob of folders ("captures/day1/take*")
    performer = "A"                 # takes of one performer share one subject (init once)
    frames = "0:120"                # optional per-take overrides of [settings]

Relative paths are relative to the manifest's folder. Everything is checked here, before any work:
the TOML itself (:func:`pipeline.core.text.read_toml`), unknown keys (the option names come from
the ``mocap track`` / ``mocap init`` parsers, so a new option is accepted at once), every take's
session folder, globs that match nothing, performers without a take, and each take's settings
through the tracker's own :class:`~pipeline.track.tracker.TrackConfig`. A session whose *content*
is bad (a broken calibration, missing frames) is not refused here: that take fails alone when it runs.
"""

from __future__ import annotations

import argparse
import difflib
import glob
import hashlib
import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from pipeline.commands import init as init_command
from pipeline.commands import track as track_command
from pipeline.core.errors import InputError
from pipeline.core.text import read_toml

TOP_KEYS = ("output", "settings", "performer", "take", "cpus_per_task", "retries")
TAKE_KEYS = ("session", "performer", "name")
PERFORMER_KEYS = ("take", "subject")
# Set by the batch itself for every task, so not settable in the manifest.
TRACK_RESERVED = ("session", "subject", "out", "resume")
INIT_RESERVED = ("session", "out")


class _Refusing(argparse.ArgumentParser):
    """An argument parser that raises instead of printing usage and exiting."""

    def error(self, message: str):  # type: ignore[override]
        raise InputError(message)


def _parser(command) -> _Refusing:
    parser = _Refusing(add_help=False)
    command.add_arguments(parser)
    return parser


def long_options(command, reserved: tuple[str, ...]) -> dict[str, argparse.Action]:
    """``{long option name without "--": action}`` of a ``pipeline.commands`` module's parser."""
    out = {}
    for action in _parser(command)._actions:
        for opt in action.option_strings:
            if opt.startswith("--") and opt[2:] not in reserved:
                out[opt[2:]] = action
    return out


TRACK_OPTIONS = long_options(track_command, TRACK_RESERVED)
INIT_OPTIONS = long_options(init_command, INIT_RESERVED)


@dataclass(frozen=True)
class TakeSpec:
    """One take: a session tracked into ``out`` with the merged settings.

    Attributes
    ----------
    name : unique name (default the session folder's name); also the output sub-folder.
    session : the SESSION folder.
    performer : who performs it; the performer's subject is used for tracking.
    out : the take's output folder (``output/name``).
    options : ``mocap track`` long options (``[settings]`` overridden by the take's own keys).
    """

    name: str
    session: Path
    performer: str
    out: Path
    options: dict

    def track_argv(self, subject: str | os.PathLike) -> list[str]:
        """The ``mocap track`` arguments of this take."""
        return [str(self.session), "--subject", str(subject), "--out", str(self.out)] + _argv(
            self.options, TRACK_OPTIONS
        )

    def track_args(self, subject: str | os.PathLike) -> argparse.Namespace:
        return _parser(track_command).parse_args(self.track_argv(subject))

    def fingerprint(self) -> str:
        """A hash of what decides this take's results (``--resume`` skips a finished take only if equal)."""
        doc = {"session": str(self.session), "options": self.options}
        return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]


@dataclass(frozen=True)
class PerformerSpec:
    """One performer: the take their subject is fitted on, or a subject made before.

    Attributes
    ----------
    name : the performer's name in the manifest.
    take : the take (name) whose session ``mocap init`` fits.
    subject : the SUBJECT folder: given (``subject = ...``, no init) or ``output/subjects/name``.
    run_init : whether the batch fits the subject.
    options : ``mocap init`` long options.
    """

    name: str
    take: str
    subject: Path
    run_init: bool
    options: dict = field(default_factory=dict)

    def init_argv(self, session: Path) -> list[str]:
        return [str(session), "--out", str(self.subject)] + _argv(self.options, INIT_OPTIONS)

    def init_args(self, session: Path) -> argparse.Namespace:
        return _parser(init_command).parse_args(self.init_argv(session))


@dataclass(frozen=True)
class Manifest:
    """A validated ``batch.toml``."""

    path: Path
    output: Path
    takes: tuple[TakeSpec, ...]
    performers: dict[str, PerformerSpec]
    cpus_per_task: int = 1
    retries: int = 3


def _argv(options: dict, known: dict[str, argparse.Action]) -> list[str]:
    argv: list[str] = []
    for key, value in options.items():
        if isinstance(known[key], argparse._StoreTrueAction):
            if value:
                argv.append(f"--{key}")
        else:
            argv += [f"--{key}", str(value)]
    return argv


_GLOB = re.compile(r"[*?\[]")


def _line_of(text: str, key: str, table: str | None = None, nth: int = 0) -> int | None:
    """Best-effort line of ``key = ...`` (inside the ``nth`` ``[[table]]`` / ``[table]`` if given)."""
    lines = text.splitlines()
    start = 0
    if table is not None:
        heads = [i for i, ln in enumerate(lines) if ln.strip().split("#")[0].strip() == table]
        if nth >= len(heads):
            return None
        start = heads[nth] + 1
    pat = re.compile(rf"^\s*[\"']?{re.escape(key)}[\"']?\s*=")
    for i in range(start, len(lines)):
        if table is not None and i > start and lines[i].lstrip().startswith("["):
            break
        if pat.match(lines[i]):
            return i + 1
    return None


def _header_line(text: str, table: str, nth: int = 0) -> int | None:
    """Line of the ``nth`` ``[[table]]`` / ``[table]`` header."""
    heads = [i + 1 for i, ln in enumerate(text.splitlines()) if ln.split("#")[0].strip() == table]
    return heads[nth] if nth < len(heads) else None


def _unknown(key: str, allowed, what: str) -> str:
    near = difflib.get_close_matches(key, list(allowed), n=1)
    hint = f"; did you mean {near[0]!r}?" if near else ""
    return f"unknown key {key!r} ({what}){hint}"


def _check_options(
    options: dict, known: dict, extra: tuple[str, ...], what: str, path: Path, text: str, table, nth
) -> None:
    for key, value in options.items():
        if key in extra:
            continue
        if key not in known:
            raise InputError(
                _unknown(key, list(known) + list(extra), what),
                path=path,
                line=_line_of(text, key, table, nth),
                field=key,
            )
        if not isinstance(value, (str, int, float, bool)):
            raise InputError(
                f"must be a string, number or boolean, not {type(value).__name__}",
                path=path,
                line=_line_of(text, key, table, nth),
                field=key,
            )


def _resolve(base: Path, value: str) -> Path:
    p = Path(value).expanduser()
    return p if p.is_absolute() else base / p


def _paths_resolved(options: dict, known: dict, base: Path) -> dict:
    """Options whose parser type is a path, made absolute against the manifest's folder."""
    return {k: str(_resolve(base, v)) if known[k].type is Path else v for k, v in options.items()}


def load_manifest(path: str | os.PathLike) -> Manifest:
    """Read and validate ``batch.toml``; raises :class:`InputError` naming the file, line and key."""
    path = Path(path)
    doc = read_toml(path, missing="manifest not found")  # the line of a TOML syntax error
    text = path.read_text(encoding="utf-8")  # for the lines of bad keys
    base = path.resolve().parent
    for key in doc:
        if key not in TOP_KEYS:
            raise InputError(
                _unknown(key, TOP_KEYS, "top level"), path=path, line=_line_of(text, key), field=key
            )
    if not isinstance(doc.get("output"), str):
        raise InputError("missing or not a string: the output folder", path=path, field="output")
    output = _resolve(base, doc["output"])
    cpus = doc.get("cpus_per_task", 1)
    retries = doc.get("retries", 3)
    for name, value, low in (("cpus_per_task", cpus, 1), ("retries", retries, 0)):
        if not isinstance(value, int) or isinstance(value, bool) or value < low:
            raise InputError(
                f"must be an integer >= {low}, got {value!r}",
                path=path,
                line=_line_of(text, name),
                field=name,
            )
    settings = doc.get("settings", {})
    if not isinstance(settings, dict):
        raise InputError("must be a table of `mocap track` options", path=path, field="settings")
    _check_options(settings, TRACK_OPTIONS, (), "not a `mocap track` option", path, text, "[settings]", 0)
    raw_takes = doc.get("take", [])
    if not isinstance(raw_takes, list) or not raw_takes:
        raise InputError("no [[take]]: the manifest lists no take to track", path=path, field="take")

    takes: list[TakeSpec] = []
    for n, raw in enumerate(raw_takes):
        where = f"take {n + 1}"
        if not isinstance(raw, dict):
            raise InputError("must be a table", path=path, field=where)
        _check_options(
            raw, TRACK_OPTIONS, TAKE_KEYS, "not a take key or `mocap track` option", path, text, "[[take]]", n
        )
        for key in ("session", "performer"):
            if not isinstance(raw.get(key), str) or not raw[key]:
                raise InputError(
                    f"missing or not a string: {key!r}",
                    path=path,
                    line=_header_line(text, "[[take]]", n),
                    field=f"{where}.{key}",
                )
        line = _line_of(text, "session", "[[take]]", n)
        pattern = str(_resolve(base, raw["session"]))
        if _GLOB.search(raw["session"]):
            sessions = sorted(Path(p) for p in glob.glob(pattern) if Path(p).is_dir())
            if not sessions:
                raise InputError(
                    f"no session folder matches the glob {raw['session']!r}",
                    path=path,
                    line=line,
                    field=f"{where}.session",
                )
            if "name" in raw:
                raise InputError(
                    "a glob of sessions cannot share one name; remove 'name'",
                    path=path,
                    line=_line_of(text, "name", "[[take]]", n),
                    field=f"{where}.name",
                )
        else:
            sessions = [Path(pattern)]
            if not sessions[0].is_dir():
                raise InputError(
                    f"session folder not found: {pattern}", path=path, line=line, field=f"{where}.session"
                )
        own = {k: v for k, v in raw.items() if k not in TAKE_KEYS}
        options = _paths_resolved({**settings, **own}, TRACK_OPTIONS, base)
        for session in sessions:
            name = raw.get("name", session.name)
            if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9._-]+", name) or name == "subjects":
                raise InputError(
                    f"take name {name!r} must be letters, digits, '.', '_', '-' (not 'subjects')",
                    path=path,
                    line=line,
                    field=f"{where}.name",
                )
            take = TakeSpec(name, session, raw["performer"], output / name, options)
            try:  # the tracker's own checks of the settings, before any work
                track_command.config_from_args(take.track_args("SUBJECT"))
            except InputError as exc:
                raise InputError(f"take {name!r}: {exc}", path=path, line=line) from None
            takes.append(take)
    names = [t.name for t in takes]
    for name in names:
        if names.count(name) > 1:
            raise InputError(
                f"two takes are named {name!r}; give them distinct 'name' keys", path=path, field="take"
            )

    performers = _performers(doc.get("performer", {}), takes, output, base, path, text)
    return Manifest(path, output, tuple(takes), performers, cpus, retries)


def _performers(raw_all, takes, output: Path, base: Path, path: Path, text: str) -> dict[str, PerformerSpec]:
    if not isinstance(raw_all, dict):
        raise InputError("must be tables [performer.NAME]", path=path, field="performer")
    by_performer: dict[str, list[TakeSpec]] = {}
    for t in takes:
        by_performer.setdefault(t.performer, []).append(t)
    for name in raw_all:
        if name not in by_performer:
            raise InputError(
                f"performer {name!r} has no take",
                path=path,
                line=_header_line(text, f"[performer.{name}]"),
                field=f"performer.{name}",
            )
    out: dict[str, PerformerSpec] = {}
    for name, own in by_performer.items():
        raw = raw_all.get(name, {})
        table = f"[performer.{name}]"
        if not isinstance(raw, dict):
            raise InputError("must be a table", path=path, field=f"performer.{name}")
        _check_options(
            raw,
            INIT_OPTIONS,
            PERFORMER_KEYS,
            "not a performer key or `mocap init` option",
            path,
            text,
            table,
            0,
        )
        take = raw.get("take", own[0].name)
        if take not in [t.name for t in own]:
            raise InputError(
                f"{take!r} is not one of {name}'s takes ({', '.join(t.name for t in own)})",
                path=path,
                line=_line_of(text, "take", table),
                field=f"performer.{name}.take",
            )
        options = _paths_resolved(
            {k: v for k, v in raw.items() if k not in PERFORMER_KEYS}, INIT_OPTIONS, base
        )
        if "subject" in raw:
            subject = _resolve(base, str(raw["subject"]))
            if not subject.is_dir():
                raise InputError(
                    f"subject folder not found: {subject}",
                    path=path,
                    line=_line_of(text, "subject", table),
                    field=f"performer.{name}.subject",
                )
            spec = PerformerSpec(name, take, subject, False, options)
        else:
            spec = PerformerSpec(name, take, output / "subjects" / name, True, options)
            session = next(t.session for t in own if t.name == take)
            try:
                init_command.config_from_args(spec.init_args(session))
                init_command.anchor_from_args(spec.init_args(session))
            except InputError as exc:
                raise InputError(f"performer {name!r}: {exc}", path=path) from None
        out[name] = spec
    return out
