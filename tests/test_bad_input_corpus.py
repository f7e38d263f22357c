"""A corpus of malformed motion files made from the shared CMU / BVH files (issue #19).

Each variant is one small, deliberate break of a real file (cut to its first frames first, to keep the
corpus fast). For every variant ``mocap convert`` must exit with status 2 and print exactly one line on
stderr naming the file and line, with no traceback and no output file left behind.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from shared_folder import SHARED_DATA, shared_file

from pipeline.cli import main

KEEP_FRAMES = 12
BVH_FILES = sorted(
    str(p.relative_to(SHARED_DATA)) for d in ("bvh", "cmu") if (SHARED_DATA / d).is_dir()
    for p in (SHARED_DATA / d).glob("*.bvh")
)  # fmt: skip


def _cut_bvh(text: str) -> list[str]:
    """The file's lines with only its first KEEP_FRAMES frames (``Frames:`` adjusted)."""
    lines = text.replace("\r\n", "\n").split("\n")
    k = next(i for i, s in enumerate(lines) if s.strip().lower().startswith("frames"))
    body = [s for s in lines[k + 2 :] if s.strip()][:KEEP_FRAMES]
    return lines[:k] + [f"Frames: {len(body)}", lines[k + 1]] + body


def _first_frame(lines: list[str]) -> int:
    return next(i for i, s in enumerate(lines) if s.strip().lower().startswith("frame time")) + 1


def _row(lines: list[str], k: int) -> int:
    """Index of frame line ``k`` (the last frame line for a short file)."""
    return min(_first_frame(lines) + k, len(lines) - 1)


def _set_token(lines: list[str], row: int, col: int, value: str) -> list[str]:
    tok = lines[row].split()
    tok[col] = value
    return lines[:row] + [" ".join(tok)] + lines[row + 1 :]


def _replace_first(lines: list[str], pattern: str, new: str) -> list[str]:
    k = next(i for i, s in enumerate(lines) if re.search(pattern, s))
    return lines[:k] + [re.sub(pattern, new, lines[k], count=1)] + lines[k + 1 :]


def _drop_first(lines: list[str], pattern: str) -> list[str]:
    k = next(i for i, s in enumerate(lines) if re.fullmatch(pattern, s.strip()))
    return lines[:k] + lines[k + 1 :]


BVH_BREAKS = {
    "cut mid-frame": lambda ls: ls[: _row(ls, 5)] + [" ".join(ls[_row(ls, 5)].split()[:4])],
    "no MOTION": lambda ls: _drop_first(ls, r"(?i)MOTION"),
    "a word for a number": lambda ls: _set_token(ls, _row(ls, 2), 3, "abc"),
    "1e308": lambda ls: _set_token(ls, _row(ls, 1), 4, "1e308"),
    "NaN": lambda ls: _set_token(ls, _first_frame(ls), 5, "nan"),
    "too few frames": lambda ls: _replace_first(ls, r"(?i)frames:\s*\d+", f"Frames: {KEEP_FRAMES + 7}"),
    "too many frames": lambda ls: _replace_first(ls, r"(?i)frames:\s*\d+", "Frames: 0"),
    "frame time 0": lambda ls: _replace_first(ls, r"(?i)frame time:.*", "Frame Time: 0"),
    "unknown channel": lambda ls: _replace_first(ls, r"Xrotation", "Wrotation"),
    "no opening brace": lambda ls: _drop_first(ls, r"\{"),
    "no HIERARCHY": lambda ls: _drop_first(ls, r"(?i)HIERARCHY"),
    "extra value": lambda ls: ls[:-1] + [ls[-1] + " 1.0"],
    "short line": lambda ls: (
        ls[: _row(ls, 3)] + [" ".join(ls[_row(ls, 3)].split()[:-1])] + ls[_row(ls, 3) + 1 :]
    ),
    "bad offset": lambda ls: _replace_first(ls, r"(?i)OFFSET\s+\S+", "OFFSET 0x"),
    "empty": lambda ls: [],
}

AMC_BREAKS = {
    "cut mid-bone": lambda ls: ls[:-3] + [" ".join(ls[-3].split()[:2])],
    "a word for a number": lambda ls: _set_token(ls, 5, 1, "abc"),
    "1e308": lambda ls: _set_token(ls, 6, 1, "1e308"),
    "NaN": lambda ls: _set_token(ls, 7, 1, "nan"),
    "unknown bone": lambda ls: _set_token(ls, 8, 0, "tail"),
    "repeated bone": lambda ls: ls[:9] + [ls[8]] + ls[9:],
    "missing values": lambda ls: ls[:10] + [ls[10].split()[0]] + ls[11:],
    "only a header": lambda ls: [s for s in ls if s.startswith(":") or s.startswith("#")],
}


def _check(capsys, tmp_path: Path, src: Path, out: Path, *extra: str) -> None:
    code = main(["convert", str(src), str(out), *extra])
    err = capsys.readouterr().err.splitlines()
    assert code == 2, err
    assert len(err) == 1, err
    assert "Traceback" not in err[0]
    assert re.search(re.escape(str(src)) + r":\d+", err[0]), err[0]  # the file and its line
    assert not out.exists()
    leftovers = [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]
    assert not leftovers, leftovers


@pytest.mark.parametrize("name", BVH_FILES)
def test_malformed_bvh_variants_are_refused(name, tmp_path, capsys):
    lines = _cut_bvh(shared_file(name).read_text(encoding="utf-8", errors="replace"))
    for what, damage in BVH_BREAKS.items():
        src = tmp_path / f"{Path(name).stem}-{what.replace(' ', '_')}.bvh"
        src.write_text("\n".join(damage(list(lines))) + "\n")
        try:
            _check(capsys, tmp_path, src, tmp_path / "out.csv")
        except AssertionError as exc:
            raise AssertionError(f"{name}, {what}: {exc}") from None


def test_malformed_amc_variants_are_refused(tmp_path, capsys):
    asf = shared_file("cmu/01.asf")
    lines = shared_file("cmu/01_01.amc").read_text().split("\n")
    first = next(i for i, s in enumerate(lines) if s.strip() == "1")
    block = next(i for i, s in enumerate(lines) if s.strip() == "2") - first
    lines = lines[: first + 6 * block]
    assert len(BVH_FILES) * len(BVH_BREAKS) + len(AMC_BREAKS) >= 100
    for what, damage in AMC_BREAKS.items():
        src = tmp_path / f"01_01-{what.replace(' ', '_')}.amc"
        src.write_text("\n".join(damage(list(lines))) + "\n")
        try:
            _check(capsys, tmp_path, src, tmp_path / "out.csv", "--asf", str(asf))
        except AssertionError as exc:
            raise AssertionError(f"01_01.amc, {what}: {exc}") from None
