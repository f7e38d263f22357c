"""``mocap bench track``: tracking accuracy and speed per configuration on benchmark sessions.

Configurations (thesis chapters 5-7, in the order the issue lists them):

- ``apf_silhouette``       annealed particle filter (Alg. 5), relaxed silhouettes (6.1);
- ``cma_silhouette``       CMA-Annealing (Alg. 9 as written), relaxed silhouettes;
- ``cma1_silhouette``      CMA-Annealing as first read (``cma_annealing_first``), relaxed silhouettes;
- ``cma_colour``           + colour: CIEDE2000 at sampled pixels (6.2);
- ``cma_colour_mi``        + mutual information (6.3);
- ``cma_gradual``          silhouettes + colour by gradual sampling (6.4);
- ``cma_compressive``      + compressive evaluation (7.3).

Sessions: the benchmark sessions of ``mocap bench sessions`` where they exist (``--sessions``), else
raster sessions made here from the CMU walk (12_01) and jumps / turn (01_01). Each session is tracked
from ``mocap init`` on its first frame (run once per session, kept in ``WORK/init/<session>``), as a
user would; ``--from-truth`` tracks from the true subject and first pose (``SESSION/gt/subject``)
instead, so the figures measure tracking alone. Seconds per frame are wall-clock on the machine of
the run, with the number of evaluations per frame alongside.

The ``cmaes_*`` configurations are the same likelihoods with CMA-ES (Alg. 8) as the per-frame
optimiser, the tracker's default since it tracks better than CMA-Annealing at the same budget.
"""

from __future__ import annotations

import argparse
import logging
import tempfile
from pathlib import Path

log = logging.getLogger(__name__)

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "cmu"

CONFIGS: dict[str, dict] = {
    "apf_silhouette": {"optimiser": "apf", "likelihoods": ("silhouette",)},
    "cma_silhouette": {"optimiser": "cma_annealing", "likelihoods": ("silhouette",)},
    "cma1_silhouette": {"optimiser": "cma_annealing_first", "likelihoods": ("silhouette",)},
    "cma_colour": {"optimiser": "cma_annealing", "likelihoods": ("silhouette", "ciede2000")},
    "cma_colour_mi": {"optimiser": "cma_annealing", "likelihoods": ("silhouette", "ciede2000", "mi")},
    "cma_gradual": {"optimiser": "cma_annealing", "likelihoods": ("gradual", "ciede2000")},
    "cma_compressive": {"optimiser": "cma_annealing", "likelihoods": ("silhouette", "compressive")},
    "cmaes_silhouette": {"optimiser": "cmaes", "likelihoods": ("silhouette",)},
    "cmaes_colour": {"optimiser": "cmaes", "likelihoods": ("silhouette", "ciede2000")},
    "cmaes_colour_mi": {"optimiser": "cmaes", "likelihoods": ("silhouette", "ciede2000", "mi")},
    "cmaes_gradual": {"optimiser": "cmaes", "likelihoods": ("gradual", "ciede2000")},
    "cmaes_compressive": {"optimiser": "cmaes", "likelihoods": ("silhouette", "compressive")},
}
THESIS_CONFIGS = [name for name in CONFIGS if not name.startswith(("cmaes_", "cma1_"))]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--sessions", type=Path, nargs="*", help="SESSION folders (default: made here)")
    parser.add_argument("--configs", nargs="*", default=THESIS_CONFIGS + ["cmaes_silhouette"],
                        choices=list(CONFIGS),
                        help="configurations (default: the thesis' six and cmaes_silhouette)")  # fmt: skip
    parser.add_argument("--frames", type=int, default=60, help="frames per session (default 60)")
    parser.add_argument("--particles", type=int, default=200)
    parser.add_argument("--layers", type=int, default=10)
    parser.add_argument("--resolution", type=int, default=320, help="tracking resolution (longer side)")
    parser.add_argument("--size", default="640x480", help="image size of sessions made here")
    parser.add_argument("--work", type=Path, help="folder for sessions and outputs (default: a temp dir)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--from-truth", action="store_true",
                        help="track from the true subject and first pose instead of mocap init")  # fmt: skip


def _make_sessions(work: Path, frames: int, size: tuple[int, int], seed: int) -> list[Path]:
    from pipeline.io.bvh import read_bvh
    from pipeline.synth.cameras import RingRig
    from pipeline.synth.session import SynthConfig, make_session

    out = []
    for clip, start in (("12_01.bvh", 0), ("01_01.bvh", 30)):
        path = work / f"raster_{Path(clip).stem}_{frames}f"
        if not (path / "calibration.toml").is_file():
            cfg = SynthConfig(frames=frames, start=start, rig=RingRig(size=size), seed=seed)
            make_session(read_bvh(DATA / clip), path, config=cfg, clip_name=clip)
        out.append(path)
    return out


def _initialise(sessions: list[Path], work: Path) -> dict[Path, Path]:
    """``mocap init`` on frame 0 of each session (MakeHuman shape space body), cached in WORK/init."""
    from pipeline.track.init import run_init

    subjects = {}
    for session in sessions:
        out = work / "init" / session.name
        if not (out / "subject.json").is_file():
            summary = run_init(session, out)
            print(f"init {session.name}: standing height {summary['standing_height_m']:.3f} m "
                  f"(true {summary.get('true_height_m', float('nan')):.3f} m)")  # fmt: skip
        subjects[session] = out
    return subjects


def run(args: argparse.Namespace) -> dict:
    import numpy as np

    from pipeline.track.run import track_session
    from pipeline.track.tracker import TrackConfig

    w, h = (int(v) for v in args.size.lower().split("x"))
    tmp = None
    if args.work is None:
        tmp = tempfile.TemporaryDirectory()
        work = Path(tmp.name)
    else:
        work = args.work
        work.mkdir(parents=True, exist_ok=True)
    sessions = args.sessions or _make_sessions(work, args.frames, (w, h), args.seed)
    subjects = {s: s / "gt" / "subject" for s in sessions} if args.from_truth else _initialise(sessions, work)
    records = []
    print(f"{'config':<18} {'session':<28} {'MPJPE mm':>16} {'max':>7} {'s/frame':>8} {'evals':>6}")
    for name in args.configs:
        cfg = TrackConfig(particles=args.particles, layers=args.layers, long_side=args.resolution,
                          seed=args.seed, **CONFIGS[name])  # fmt: skip
        per_session = []
        for session in sessions:
            out = work / "out" / name / session.name
            rep = track_session(session, subjects[session], out, cfg, frames=f"0:{args.frames}")
            ev = rep["evaluation"]
            per_session.append((ev, rep["totals"]))
            print(
                f"{name:<18} {session.name:<28} {ev['mpjpe_mean_mm']:7.1f} +- {ev['mpjpe_std_mm']:5.1f} "
                f"{ev['mpjpe_max_mm']:7.1f} {rep['totals']['seconds_per_frame']:8.2f} "
                f"{rep['totals']['evaluations'] // max(rep['totals']['frames'], 1):6d}"
            )
        means = np.array([e["mpjpe_mean_mm"] for e, _ in per_session])
        stds = np.array([e["mpjpe_std_mm"] for e, _ in per_session])
        records.append(
            {
                "config": name,
                "mpjpe_mean_mm": float(means.mean()),
                "mpjpe_std_mm": float(np.sqrt(np.mean(stds**2 + (means - means.mean()) ** 2))),
                "mpjpe_max_mm": float(max(e["mpjpe_max_mm"] for e, _ in per_session)),
                "s_per_frame": float(np.mean([t["seconds_per_frame"] for _, t in per_session])),
                "evals_per_frame": int(args.particles * args.layers),
                "sessions": [str(s) for s in sessions],
                "per_session": [
                    {"session": s.name, "s_per_frame": t["seconds_per_frame"],
                     **{k: e[k] for k in ("mpjpe_mean_mm", "mpjpe_std_mm", "mpjpe_max_mm")}}
                    for s, (e, t) in zip(sessions, per_session, strict=True)
                ],  # fmt: skip
                "frames": args.frames,
                "resolution": args.resolution,
                "start": "truth" if args.from_truth else "mocap init",
            }
        )
    if tmp is not None:
        tmp.cleanup()
    return {"configs": records}
