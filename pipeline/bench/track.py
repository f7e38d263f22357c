"""``mocap bench track``: tracking accuracy and speed per configuration on benchmark sessions.

Configurations (thesis chapters 5-7, in the order the issue lists them):

- ``apf_silhouette``       annealed particle filter (Alg. 5), relaxed silhouettes (6.1);
- ``cma_silhouette``       CMA-Annealing (Alg. 9 as written), relaxed silhouettes;
- ``cma1_silhouette``      CMA-Annealing as first read (``cma_annealing_first``), relaxed silhouettes;
- ``cma_lab``              + colour: L2 in CIELab over the support (6.2.1);
- ``cma_cie94``            + colour: CIE94 at sampled pixels (6.2);
- ``cma_colour``           + colour: CIEDE2000 at sampled pixels (6.2);
- ``cma_colour_mi``        + mutual information (6.3);
- ``cma_gradual``          silhouettes + colour by gradual sampling (6.4);
- ``cma_compressive``      + compressive evaluation (7.3), multilevel (eq. 7.3.6, K = 2805 ... 30000);
- ``cma_compressive1``     + compressive evaluation, single level (eq. 7.3.4, K = 30000, M = 16583).

The ``cmaes_*`` configurations are the same likelihoods with CMA-ES (Alg. 8) as the per-frame
optimiser, the tracker's default since it tracks better than CMA-Annealing at the same budget.

With the session's 2D landmarks (``SESSION/keypoints/``, ``mocap segment``; issue 15):

- ``cmaes_silhouette_keypoints``  relaxed silhouettes + the keypoint reprojection term;
- ``cmaes_keypoints``             the keypoint term alone;
- ``triangulate``                 the baseline without a body model, as FreeMoCap and Pose2Sim work:
  the landmarks triangulated per frame and mapped to the joints (:mod:`pipeline.bench.triangulation`);
- ``triangulate_filtered``        the same, low-passed at 6 Hz as both tools do by default.

Evidence: the thesis' configurations use background subtraction (``--silhouettes background``:
the clean plate, else the temporal median) and no landmarks at all, even on a session that has
masks and keypoints, so that their figures stay the thesis' method; the keypoint configurations use
``--silhouettes auto`` (the session's masks where present) and the landmarks everywhere: to seed
init, in the energy, to re-initialise a lost frame. ``--silhouettes`` overrides the source of all.
Each record says which silhouettes each session's run used. A configuration that needs landmarks on
a session without them is refused before any work, with the ``mocap segment`` line to run: it is not
run automatically, because segmenting writes ``SESSION/masks`` as well, which silently becomes the
silhouette source of every later ``auto`` run on that session (benchmark sessions are shared), and
a benchmark should measure its inputs, not change them.

Sessions: the benchmark sessions of ``mocap bench sessions`` where they exist (``--sessions``), else
raster sessions made here from the CMU walk (12_01) and jumps / turn (01_01). Each session is tracked
from ``mocap init`` on its first frame, as a user would, run once per session and evidence (the
silhouette source, with or without landmarks) and body and kept in
``WORK/init/<session>/<evidence>[+needle]``: ``--bodies pca needle`` runs every configuration from
the data-driven body (4.3.2, ``mocap init --body pca``, the default) and from the needle body (4.3.1,
``--body needle``; rows ``CONFIG+needle``), same sessions, frames and seed; ``--from-truth``
tracks from the true subject and first pose (``SESSION/gt/subject``) instead, so
the figures measure tracking alone. Seconds per frame are wall-clock on the machine of the run, with
the number of evaluations per frame alongside. The baselines need no init and no subject.
"""

from __future__ import annotations

import argparse
import logging
import tempfile
import time
from pathlib import Path

from pipeline.commands.track import add_limb_arguments, limb_settings

log = logging.getLogger(__name__)

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "cmu"

THESIS_EVIDENCE = {"silhouettes": "background", "reinit": False}  # the images only
LANDMARK_EVIDENCE = {"silhouettes": "auto", "reinit": True}  # + masks where present, and landmarks

# name -> TrackConfig keyword arguments
CONFIGS: dict[str, dict] = {
    "apf_silhouette": {"optimiser": "apf", "likelihoods": ("silhouette",)},
    "cma_silhouette": {"optimiser": "cma_annealing", "likelihoods": ("silhouette",)},
    "cma1_silhouette": {"optimiser": "cma_annealing_first", "likelihoods": ("silhouette",)},
    "cma_lab": {"optimiser": "cma_annealing", "likelihoods": ("silhouette", "colour")},
    "cma_cie94": {"optimiser": "cma_annealing", "likelihoods": ("silhouette", "cie94")},
    "cma_colour": {"optimiser": "cma_annealing", "likelihoods": ("silhouette", "ciede2000")},
    "cma_colour_mi": {"optimiser": "cma_annealing", "likelihoods": ("silhouette", "ciede2000", "mi")},
    "cma_gradual": {"optimiser": "cma_annealing", "likelihoods": ("gradual", "ciede2000")},
    "cma_compressive": {"optimiser": "cma_annealing", "likelihoods": ("silhouette", "compressive")},
    "cma_compressive1": {"optimiser": "cma_annealing", "likelihoods": ("silhouette", "compressive_single")},
    "cmaes_silhouette": {"optimiser": "cmaes", "likelihoods": ("silhouette",)},
    "cmaes_lab": {"optimiser": "cmaes", "likelihoods": ("silhouette", "colour")},
    "cmaes_cie94": {"optimiser": "cmaes", "likelihoods": ("silhouette", "cie94")},
    "cmaes_colour": {"optimiser": "cmaes", "likelihoods": ("silhouette", "ciede2000")},
    "cmaes_colour_mi": {"optimiser": "cmaes", "likelihoods": ("silhouette", "ciede2000", "mi")},
    "cmaes_gradual": {"optimiser": "cmaes", "likelihoods": ("gradual", "ciede2000")},
    "cmaes_compressive": {"optimiser": "cmaes", "likelihoods": ("silhouette", "compressive")},
    "cmaes_compressive1": {"optimiser": "cmaes", "likelihoods": ("silhouette", "compressive_single")},
}
CONFIGS = {name: {**kw, **THESIS_EVIDENCE} for name, kw in CONFIGS.items()}
CONFIGS["cmaes_silhouette_keypoints"] = {
    "optimiser": "cmaes", "likelihoods": ("silhouette", "keypoints"), **LANDMARK_EVIDENCE,
}  # fmt: skip
CONFIGS["cmaes_keypoints"] = {"optimiser": "cmaes", "likelihoods": ("keypoints",), **LANDMARK_EVIDENCE}

# name -> pipeline.bench.triangulation.TriangulationConfig keyword arguments
BASELINES: dict[str, dict] = {
    "triangulate": {},
    "triangulate_filtered": {"lowpass_hz": 6.0},
}
BODIES = ("pca", "needle")  # mocap init --body: the data-driven body (4.3.2) and the needle body (4.3.1)
THESIS_CONFIGS = [name for name in CONFIGS if not name.startswith(("cmaes_", "cma1_"))]
SILHOUETTE_CHOICES = ("auto", "masks", "background")


def needs_landmarks(name: str) -> bool:
    """Whether configuration ``name`` cannot run without ``SESSION/keypoints/``."""
    return name in BASELINES or "keypoints" in CONFIGS[name]["likelihoods"]


def uses_landmarks(name: str) -> bool:
    """Whether configuration ``name`` uses the landmarks where the session has them (init seed,
    re-initialisation, the energy)."""
    return name in BASELINES or needs_landmarks(name) or bool(CONFIGS[name]["reinit"])


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--sessions", type=Path, nargs="*", help="SESSION folders (default: made here)")
    parser.add_argument("--configs", nargs="*", default=THESIS_CONFIGS + ["cmaes_silhouette"],
                        choices=list(CONFIGS) + list(BASELINES),
                        help="configurations (default: the thesis' six and cmaes_silhouette); triangulate: "
                             "the landmarks triangulated per frame, no body model")  # fmt: skip
    parser.add_argument("--frames", type=int, default=60, help="frames per session (default 60)")
    parser.add_argument("--particles", type=int, default=200)
    parser.add_argument("--layers", type=int, default=10)
    parser.add_argument("--resolution", type=int, default=320, help="tracking resolution (longer side)")
    parser.add_argument("--size", default="640x480", help="image size of sessions made here")
    parser.add_argument("--work", type=Path, help="folder for sessions and outputs (default: a temp dir)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--bodies", nargs="+", choices=BODIES, default=["pca"],
                        help="bodies mocap init fits (default pca; `--bodies pca needle` tracks each "
                             "configuration from both, the needle rows named CONFIG+needle)")  # fmt: skip
    parser.add_argument("--from-truth", action="store_true",
                        help="track from the true subject and first pose instead of mocap init")  # fmt: skip
    parser.add_argument("--anchor", default="frame",
                        help="mocap init --anchor: frame (default: track forwards from frame 0), auto (the "
                        "best-initialised frame, tracked both ways from it) or a frame number")  # fmt: skip
    add_limb_arguments(parser)  # the tracker's limb search, for every configuration
    parser.add_argument("--silhouettes", choices=SILHOUETTE_CHOICES,
                        help="silhouette source of every configuration (default: each its own: "
                             "the thesis' ones background subtraction, the keypoint ones auto)")  # fmt: skip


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


def _initialise(session: Path, work: Path, silhouettes: str, landmarks: bool, body: str = "pca",
                anchor: str = "frame") -> Path:
    """``mocap init`` on frame 0 (``body``: the MakeHuman shape space body, or the needle body) with
    the given evidence and ``--anchor`` (``frame``: none, tracking starts at frame 0), cached in
    ``WORK/init/<session>/<silhouettes>[+landmarks][+needle][+anchor-<anchor>]``."""
    from pipeline.track.anchor import parse_anchor
    from pipeline.track.init import InitConfig, run_init

    name = silhouettes + ("+landmarks" if landmarks else "") + ("" if body == "pca" else f"+{body}")
    name += "" if anchor == "frame" else f"+anchor-{anchor}"
    out = work / "init" / session.name / name
    if not (out / "subject.json").is_file():
        summary = run_init(session, out, body=body, anchor=parse_anchor(anchor),
                           config=InitConfig(silhouettes=silhouettes, landmarks=landmarks))  # fmt: skip
        print(f"init {session.name} ({out.name}): standing height {summary['standing_height_m']:.3f} m "
              f"(true {summary.get('true_height_m', float('nan')):.3f} m)")  # fmt: skip
    return out


def _check(args: argparse.Namespace, sessions: list[Path]) -> None:
    """Everything that can be refused, before any init or tracking: unknown sessions, and landmarks
    (and their frames) where a configuration needs them."""
    from pipeline.bench.triangulation import check_keypoints
    from pipeline.core.errors import InputError
    from pipeline.track.run import open_session

    if args.frames < 1:
        raise InputError(f"must be at least 1, got {args.frames}", field="--frames")
    needing = [n for n in args.configs if needs_landmarks(n)]
    for path in sessions:
        session = open_session(path)
        if session.n_frames < args.frames:
            raise InputError(f"has {session.n_frames} frames, fewer than --frames {args.frames}", path=path)
        if needing:
            check_keypoints(
                path, session.cameras, range(args.frames), "configuration(s) " + ", ".join(needing)
            )


def _sources(report: dict) -> str:
    """One word for a run's silhouettes: the source of every camera, or ``cam=source`` pairs."""
    cams = report.get("silhouettes", {}).get("cameras", {})
    kinds = sorted({row["source"] for row in cams.values()})
    if len(kinds) == 1:
        return kinds[0]
    return ",".join(f"{c}={row['source']}" for c, row in cams.items())


def _per_frame_mm(joints_csv: Path, session: Path) -> list[float]:
    """The per-frame MPJPE series of a run's ``joints.csv`` (``report.json`` keeps the summary only)."""
    from pipeline.evaluate.metrics import mpjpe
    from pipeline.io.joints_csv import read_joints_csv

    pred, gt = read_joints_csv(joints_csv), read_joints_csv(session / "gt" / "joints.csv")
    return mpjpe(
        pred.positions, pred.frames, pred.names, gt.positions, gt.frames, gt.names
    ).per_frame_mm.tolist()


def _summary(name: str, per_session: list[dict], args: argparse.Namespace, base: str | None = None) -> dict:
    import numpy as np

    done = [r for r in per_session if r["mpjpe_mean_mm"] is not None]
    means = np.array([r["mpjpe_mean_mm"] for r in done])
    stds = np.array([r["mpjpe_std_mm"] for r in done])
    all_done = bool(done) and len(done) == len(per_session)
    start = "truth" if args.from_truth else f"mocap init --anchor {args.anchor}"
    return {
        "config": name,
        "mpjpe_mean_mm": float(means.mean()) if all_done else None,
        "mpjpe_std_mm": float(np.sqrt(np.mean(stds**2 + (means - means.mean()) ** 2))) if all_done else None,
        "mpjpe_max_mm": float(max(r["mpjpe_max_mm"] for r in done)) if all_done else None,
        "s_per_frame": float(np.mean([r["s_per_frame"] for r in per_session])),
        "evals_per_frame": 0 if (base or name) in BASELINES else int(args.particles * args.layers),
        "sessions": [r["path"] for r in per_session],
        "per_session": per_session,
        "frames": args.frames,
        "resolution": None if (base or name) in BASELINES else args.resolution,
        "start": "none (no body model)" if (base or name) in BASELINES else start,
    }


def _row(name: str, r: dict) -> str:
    mm = (f"{r['mpjpe_mean_mm']:7.1f} +- {r['mpjpe_std_mm']:5.1f} {r['mpjpe_max_mm']:7.1f}"
          if r["mpjpe_mean_mm"] is not None else f"{'n/a':>16} {'n/a':>7}")  # fmt: skip
    extra = (f"missing joints in {r['frames_missing']} frames" if "frames_missing" in r
             else f"silhouettes {r['silhouettes']}")  # fmt: skip
    return f"{name:<27} {r['session']:<30} {mm} {r['s_per_frame']:8.2f} {r['evals_per_frame']:6d}  {extra}"


def run(args: argparse.Namespace) -> dict:
    from pipeline.bench.triangulation import TriangulationConfig, run_baseline
    from pipeline.track.anchor import parse_anchor
    from pipeline.track.run import track_session
    from pipeline.track.tracker import TrackConfig

    parse_anchor(args.anchor)  # refused before any work, with or without --sessions
    w, h = (int(v) for v in args.size.lower().split("x"))
    if args.sessions:
        _check(args, args.sessions)
    elif any(needs_landmarks(n) for n in args.configs):
        from pipeline.core.errors import InputError

        raise InputError("needs --sessions with SESSION/keypoints/ (mocap segment): the sessions made here "
                         "have no landmarks", field="--configs")  # fmt: skip
    tmp = None
    if args.work is None:
        tmp = tempfile.TemporaryDirectory()
        work = Path(tmp.name)
    else:
        work = args.work
        work.mkdir(parents=True, exist_ok=True)
    sessions = args.sessions or _make_sessions(work, args.frames, (w, h), args.seed)
    frames = f"0:{args.frames}"
    records = []
    print(f"{'config':<27} {'session':<30} {'MPJPE mm':>16} {'max':>7} {'s/frame':>8} {'evals':>6}")
    # every configuration from each body (the baselines have none)
    runs = [(n, b) for n in args.configs for b in (["pca"] if n in BASELINES else args.bodies)]
    for base, body in runs:
        name = base if body == "pca" else f"{base}+{body}"
        per_session = []
        for session in sessions:
            out = work / "out" / name / session.name
            if base in BASELINES:
                t0 = time.perf_counter()
                rep = run_baseline(session, out, TriangulationConfig(**BASELINES[name]), frames=frames)
                seconds = (time.perf_counter() - t0) / args.frames
                ev, missing = rep["evaluation"] or {}, rep["missing"]
                row = {"frames_missing": missing["frames_with_a_missing_joint"],
                       "missing_per_joint": missing["per_joint_frames"],
                       "never_triangulated": missing["never_triangulated"], "evals_per_frame": 0}  # fmt: skip
            else:
                kw = dict(CONFIGS[base])
                if args.silhouettes:
                    kw["silhouettes"] = args.silhouettes
                kw.update(limb_settings(args))
                cfg = TrackConfig(particles=args.particles, layers=args.layers, long_side=args.resolution,
                                  seed=args.seed, **kw)  # fmt: skip
                if args.from_truth:
                    subject = session / "gt" / "subject"
                else:
                    subject = _initialise(session, work, cfg.silhouettes, uses_landmarks(base), body,
                                          args.anchor)  # fmt: skip
                rep = track_session(session, subject, out, cfg, frames=frames)
                ev, tot = rep.get("evaluation") or {}, rep["totals"]
                seconds = tot["seconds_per_frame"]
                ev["per_frame_mm"] = _per_frame_mm(out / "joints.csv", session) if ev else None
                row = {"silhouettes": _sources(rep), "landmarks": "keypoints" in rep and uses_landmarks(base),
                       "reinitialised_frames": rep.get("keypoints", {}).get("reinitialised_frames", []),
                       "evals_per_frame": tot["evaluations"] // max(tot["frames"], 1),
                       "subject": str(subject), "body": "truth" if args.from_truth else body}  # fmt: skip
            row = {"session": session.name, "path": str(session), "s_per_frame": seconds,
                   **{k: ev.get(k) for k in ("mpjpe_mean_mm", "mpjpe_std_mm", "mpjpe_max_mm")},
                   "per_joint_mean_mm": ev.get("per_joint_mean_mm"), "per_frame_mm": ev.get("per_frame_mm"),
                   **row}  # fmt: skip
            per_session.append(row)
            print(_row(name, row))
        records.append(_summary(name, per_session, args, base))
    if tmp is not None:
        tmp.cleanup()
    return {"configs": records}
