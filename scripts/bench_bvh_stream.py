"""Peak memory of ``mocap convert BIG.bvh OUT.csv --frames 0:10`` on a generated BVH (issue #19).

Writes a BVH of about ``--mb`` megabytes (the 31-joint CMU layout of the demo clip, its frames
repeated), then runs, each in a fresh process, and reports the peak resident memory of both:

- ``stream``: ``mocap convert BIG.bvh OUT.csv --frames 0:10`` (the streaming reader keeps 10 frames);
- ``whole``: the baseline, the whole text read and parsed at once (``parse_bvh(read_text(BIG))``).

Usage: ``python scripts/bench_bvh_stream.py --mb 200`` (the issue's size; default 20 to stay small).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def make_big_bvh(path: Path, megabytes: float) -> int:
    """A BVH of about ``megabytes`` MB: the demo clip's hierarchy with its frames repeated."""
    sys.path.insert(0, str(REPO))
    from pipeline.demo import DEMO_CLIP  # noqa: PLC0415

    text = Path(DEMO_CLIP).read_text(encoding="utf-8")
    head, body = text.split("MOTION", 1)
    frames = [s for s in body.split("\n")[3:] if s.strip()]
    per_frame = sum(len(s) + 1 for s in frames) / len(frames)
    n = int(megabytes * 1e6 / per_frame)
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(head + f"MOTION\nFrames: {n}\nFrame Time: 0.008333\n")
        for k in range(0, n, len(frames)):
            fh.write("\n".join(frames[: n - k]) + "\n")
    return n


def peak_rss_mb(cmd: list[str]) -> tuple[float, float]:
    """(peak resident MB, wall seconds) of one child process."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{cmd} failed")
    return usage.ru_maxrss / 1024.0, time.perf_counter() - t0  # ru_maxrss is in KiB on Linux


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--mb", type=float, default=20.0, help="size of the generated BVH (default 20 MB)")
    parser.add_argument("--out", type=Path, help="write the results as JSON here")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        big = Path(tmp) / "big.bvh"
        n = make_big_bvh(big, args.mb)
        size_mb = big.stat().st_size / 1e6
        stream = peak_rss_mb(
            [
                sys.executable,
                "-m",
                "pipeline",
                "-q",
                "convert",
                str(big),
                str(Path(tmp) / "o.csv"),
                "--frames",
                "0:10",
            ]
        )
        whole = peak_rss_mb(
            [sys.executable, "-c", "import sys; from pipeline.io.bvh import parse_bvh; from pipeline.core"
             ".text import read_text; parse_bvh(read_text(sys.argv[1])).frames(0, 10)", str(big)]
        )  # fmt: skip
    doc = {
        "file_mb": round(size_mb, 1),
        "frames": n,
        "stream_peak_mb": round(stream[0], 1),
        "stream_s": round(stream[1], 2),
        "whole_peak_mb": round(whole[0], 1),
        "whole_s": round(whole[1], 2),
        "peak_ratio_whole_over_stream": round(whole[0] / stream[0], 2),
    }
    print(json.dumps(doc, indent=1))
    if args.out:
        args.out.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
