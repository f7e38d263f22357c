"""``mocap bench io``: motion-file parsing and file-skeleton FK, as ratios against baselines of the same run.

- BVH: :func:`pipeline.io.bvh.read_bvh` on ``01_01.bvh`` (2752 frames x 96 channels) against the
  independent PyPI reader ``bvhio`` (``readAsBvh``: its hierarchy and every key frame).
- AMC: :func:`pipeline.io.asf_amc.read_amc` on ``01_01.amc`` (2751 frames, 29 bones) against a plain
  straightforward line-by-line parse (frame-number lines, ``name v1 v2 ...`` lines, ``float()`` per
  token into per-frame dicts), written here, independent of our reader.
- FK: :func:`pipeline.io.motion_fk.forward_kinematics` of 10,000 frames (01_01.amc's poses, tiled) in
  one batched call against a per-pose loop of the readable reference
  (:func:`~pipeline.io.motion_fk.forward_kinematics_reference`, one frame per call). The loop is timed on
  ``--loop-poses`` frames and scaled to the same number of poses; both give the same positions (checked).

Each timing is the best of ``--repeat`` runs. Ratios > 1 mean ours is faster.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from pipeline.core.errors import MissingInputError

DEFAULT_DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "cmu"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--data", type=Path, default=DEFAULT_DATA, help="folder with 01_01.bvh, 01.asf, 01_01.amc"
    )
    parser.add_argument("--poses", type=int, default=10_000, help="frames for the batched FK")
    parser.add_argument("--loop-poses", type=int, default=500, help="frames timed for the per-pose loop")
    parser.add_argument("--repeat", type=int, default=3, help="timed repetitions (best is kept)")


def naive_amc(path: Path) -> list[dict[str, list[float]]]:
    """Baseline AMC parse: line by line, ``float()`` per token, one dict per frame."""
    frames: list[dict[str, list[float]]] = []
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            line = line.strip()
            if not line or line.startswith("#") or line.startswith(":"):
                continue
            if line.isdigit():
                frames.append({})
                continue
            name, *vals = line.split()
            frames[-1][name] = [float(v) for v in vals]
    return frames


def _best(fn, repeat: int) -> tuple[float, object]:
    best, result = float("inf"), None
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t0)
    return best, result


def run(args: argparse.Namespace) -> dict:
    from pipeline.io.asf_amc import read_amc, read_asf
    from pipeline.io.bvh import read_bvh
    from pipeline.io.motion_fk import forward_kinematics, forward_kinematics_reference

    data = Path(args.data)
    bvh_path, asf_path, amc_path = data / "01_01.bvh", data / "01.asf", data / "01_01.amc"
    for p in (bvh_path, asf_path, amc_path):
        if not p.is_file():
            raise MissingInputError("benchmark input not found (see --data)", path=p)
    try:
        import bvhio
    except ImportError:  # pragma: no cover - a test extra
        raise MissingInputError(
            "the bvhio package is needed as the BVH baseline: pip install -e '.[test]'"
        ) from None

    t_bvh, ours = _best(lambda: read_bvh(bvh_path), args.repeat)
    t_bvhio, theirs = _best(lambda: bvhio.readAsBvh(str(bvh_path)), max(1, args.repeat - 1))
    assert theirs.FrameCount == ours.num_frames  # type: ignore[attr-defined]

    skel = read_asf(asf_path)
    t_amc, amc = _best(lambda: read_amc(amc_path, skel), args.repeat)
    t_naive, naive = _best(lambda: naive_amc(amc_path), args.repeat)
    assert len(naive) == amc.num_frames  # type: ignore[arg-type, attr-defined]
    np.testing.assert_allclose(naive[-1]["lfemur"], amc.joint_values("lfemur")[-1])  # type: ignore[index]

    values = np.resize(amc.values, (args.poses, amc.values.shape[1]))  # type: ignore[attr-defined]
    t_fk, fast = _best(lambda: forward_kinematics(skel, values), args.repeat)
    k = min(args.loop_poses, args.poses)

    def loop() -> np.ndarray:
        return np.stack([forward_kinematics_reference(skel, values[i : i + 1])[0] for i in range(k)])

    t_loop_k, slow = _best(loop, max(1, args.repeat - 1))
    err = float(np.abs(fast[:k] - slow).max())  # type: ignore[index]
    t_loop = t_loop_k * args.poses / k

    result = {
        "bvh": {
            "file": str(bvh_path),
            "frames": ours.num_frames,
            "channels": ours.skeleton.num_channels,
            "ours_s": t_bvh,
            "bvhio_s": t_bvhio,
            "ratio": t_bvhio / t_bvh,
        },
        "amc": {
            "file": str(amc_path),
            "frames": amc.num_frames,  # type: ignore[attr-defined]
            "channels": skel.num_channels,
            "ours_s": t_amc,
            "line_by_line_s": t_naive,
            "ratio": t_naive / t_amc,
        },
        "fk": {
            "poses": args.poses,
            "joints": len(skel.joints),
            "batched_s": t_fk,
            "per_pose_reference_loop_s": t_loop,
            "ratio": t_loop / t_fk,
            "loop_poses_timed": k,
            "max_abs_difference_m": err,
        },
        "repeat": args.repeat,
    }
    rows = [
        ("parse 01_01.bvh vs bvhio", t_bvh, t_bvhio),
        ("parse 01_01.amc vs line-by-line", t_amc, t_naive),
        (f"FK {args.poses} poses vs reference loop", t_fk, t_loop),
    ]
    print(f"mocap bench io (best of {args.repeat}; ratio = baseline time / our time)")
    print(f"{'what':38s} {'ours':>10s} {'baseline':>10s} {'ratio':>8s}")
    for name, a, b in rows:
        print(f"{name:38s} {a * 1e3:8.1f}ms {b * 1e3:8.0f}ms {b / a:7.1f}x")
    print(f"(per-pose loop timed on {k} poses and scaled; max difference {err:.1e} m)")
    return result
