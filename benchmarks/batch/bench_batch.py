"""Benchmark of ``mocap batch`` (issue #18): scaling 1 -> 2 workers, and overhead against ``mocap track``.

Run from the repository root (see benchmarks/batch/README.md for the figures)::

    python benchmarks/batch/bench_batch.py --work /tmp/bench_batch --json benchmarks/batch/results.json

Everything is timed as a separate ``python -m pipeline ...`` process (wall clock), in the same run:

1. 4 raster takes (capsule body, 2 cameras) as one batch with ``--workers 1`` and ``--workers 2``
   (``cpus_per_task = 1``): the ratio of the two wall times;
2. one take as a batch of one (``--workers 1``) against ``mocap track`` of the same take with the same
   settings: the ratio of the wall times, the fixed cost (start of Ray, warm-up) and the ratio of
   the tracker's own seconds per frame (both reports).

A first, untimed batch compiles the kernels into the node-local numba cache, so that no timed run
pays compilation.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def make_takes(work: Path, n: int, frames: int, size: tuple[int, int]) -> list[Path]:
    from pipeline.demo import DEMO_CLIP
    from pipeline.io.bvh import read_bvh
    from pipeline.synth.cameras import RingRig
    from pipeline.synth.session import SynthConfig, make_session

    out = []
    for i in range(n):
        path = work / "cap" / f"take{i + 1:02d}"
        if not path.is_dir():
            config = SynthConfig(frames=frames, start=10 + 7 * i, rig=RingRig(count=2, size=size), seed=i)
            make_session(read_bvh(DEMO_CLIP), path, config=config)
        out.append(path)
    return out


def manifest(path: Path, output: str, sessions: list[Path], settings: dict) -> Path:
    subject = sessions[0] / "gt" / "subject"
    lines = [f'output = "{output}"', "[settings]"] + [f"{k} = {json.dumps(v)}" for k, v in settings.items()]
    lines += ["[performer.A]", f'subject = "{subject}"']
    for s in sessions:
        lines += ["[[take]]", f'session = "{s}"', 'performer = "A"']
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def timed(argv: list[str]) -> float:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "pipeline", "-q", *argv], check=False, env=env,
                   stdout=subprocess.DEVNULL)  # fmt: skip
    return time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--takes", type=int, default=4)
    ap.add_argument("--frames", type=int, default=4)
    ap.add_argument("--size", default="128x96")
    ap.add_argument("--particles", type=int, default=40)
    ap.add_argument("--layers", type=int, default=5)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    w, h = (int(v) for v in args.size.split("x"))
    work = args.work
    work.mkdir(parents=True, exist_ok=True)
    takes = make_takes(work, args.takes, args.frames, (w, h))
    settings = {"particles": args.particles, "layers": args.layers, "popsize": 20, "resolution": max(w, h)}

    timed(["batch", str(manifest(work / "warm.toml", "warm", takes[:1], settings)), "--workers", "1"])
    all_takes = manifest(work / "all.toml", "runs", takes, settings)
    one = timed(["batch", str(all_takes), "--workers", "1"])
    two = timed(["batch", str(all_takes), "--workers", "2"])
    single = manifest(work / "one.toml", "single", takes[:1], settings)
    batch1 = timed(["batch", str(single), "--workers", "1"])
    track_argv = ["track", str(takes[0]), "--subject", str(takes[0] / "gt" / "subject"), "--out",
                  str(work / "track1")] + [f"--{k}={v}" for k, v in settings.items()]  # fmt: skip
    track1 = timed(track_argv)
    spf_batch = json.loads((work / "single" / "take01" / "report.json").read_text())["totals"][
        "seconds_per_frame"
    ]
    spf_track = json.loads((work / "track1" / "report.json").read_text())["totals"]["seconds_per_frame"]
    result = {
        "machine": f"{os.cpu_count()} CPUs; load average at the end {os.getloadavg()[0]:.1f}",
        "takes": args.takes, "frames": args.frames, "size": args.size, "settings": settings,
        "scaling": {"workers_1_s": one, "workers_2_s": two, "speedup_2_over_1": one / two},
        "overhead": {
            "batch_of_one_s": batch1, "mocap_track_s": track1, "wall_ratio": batch1 / track1,
            "fixed_cost_s": batch1 - track1, "seconds_per_frame_batch": spf_batch,
            "seconds_per_frame_track": spf_track, "per_frame_ratio": spf_batch / spf_track,
        },
    }  # fmt: skip
    print(json.dumps(result, indent=1))
    if args.json:
        args.json.write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
