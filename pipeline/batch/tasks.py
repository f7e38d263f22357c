"""The work of one batch task: fit a performer's subject, track a take, evaluate it.

Plain functions (no Ray import at module level): :mod:`pipeline.batch.graph` wraps them with
``ray.remote`` and wires them into the graph ``init(performer) -> track(take) -> evaluate(take)``.
Each returns a small dict; input errors (:class:`~pipeline.core.errors.MocapError`, ``ValueError``,
``FileNotFoundError``) become ``{"error": "one line"}`` so that a bad take fails alone and Ray does
not retry it. A worker that dies (``kill -9``, out of memory) raises nothing here: Ray reruns the
task (``max_retries``) and :func:`track_take` continues from the take's per-frame checkpoint
(``mocap track --resume``), so the outputs equal an uninterrupted run's.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from pipeline.batch import node
from pipeline.batch.manifest import PerformerSpec, TakeSpec
from pipeline.core.errors import MocapError

EXPECTED = (MocapError, ValueError, FileNotFoundError, NotADirectoryError, IsADirectoryError)
ATTEMPTS = "batch_attempts.txt"  # in a take's folder: one line "pid node" per start of its track task
DONE = "batch_take.json"  # in a take's folder: the take's report row, written last


def one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}" if not isinstance(exc, EXPECTED) else text[0]


def _node_id() -> str:
    try:
        import ray

        return ray.get_runtime_context().get_node_id()
    except Exception:  # outside Ray (tests calling the functions directly)
        return "local"


def _prepare(cpus: int) -> None:
    node.use_node_cache()  # before the first numba import of this worker process
    node.limit_threads(cpus)


def init_performer(spec: PerformerSpec, session: str, cpus: int = 1) -> dict:
    """``mocap init`` of one performer on their chosen take; ``{"subject", "node", "seconds"}``."""
    t0 = time.perf_counter()
    if not spec.run_init:
        return {"subject": str(spec.subject), "node": None, "seconds": 0.0}
    try:
        _prepare(cpus)
        from pipeline.commands.init import anchor_from_args, config_from_args
        from pipeline.track.init import run_init

        args = spec.init_args(Path(session))
        if args.body == "pca":
            node.ensure_assets()
        run_init(
            args.session,
            args.out,
            frame=args.frame,
            body=args.body,
            config=config_from_args(args),
            shape_space=args.shape_space,
            calibration=args.calibration,
            anchor=anchor_from_args(args),
        )
    except EXPECTED as exc:
        return {"error": f"init of performer {spec.name}: {one_line(exc)}", "node": _node_id()}
    return {"subject": str(spec.subject), "node": _node_id(), "seconds": time.perf_counter() - t0}


def _warm_up(take: TakeSpec, subject: str) -> None:
    """Track the take's first frame with a tiny budget and its likelihood, then evaluate it: compiles
    the kernels the take's tasks use."""
    from pipeline.commands.track import track_from_args

    args = take.track_args(subject)
    args.particles, args.layers, args.popsize, args.frames, args.overlay = 8, 2, 8, "0:1", False
    with tempfile.TemporaryDirectory(prefix="mocap-warm-") as tmp:
        args.out = Path(tmp)
        track_from_args(args, resume=False)
        _evaluate(take, subject, Path(tmp))  # the silhouette kernels of the IoU


def _count_attempt(out: Path, node_id: str) -> int:
    """Note this start (worker pid, node) in ``OUT/batch_attempts.txt``; returns the attempt number."""
    out.mkdir(parents=True, exist_ok=True)
    with open(out / ATTEMPTS, "a+", encoding="utf-8") as fh:
        fh.write(f"{os.getpid()} {node_id}\n")
        fh.seek(0)
        return len(fh.read().splitlines())


def track_take(
    take: TakeSpec, subject: dict, cpus: int = 1, progress: Callable[[str, int, int], None] | None = None
) -> dict:
    """``mocap track --resume`` of one take with its performer's subject.

    Returns ``{"take", "node", "attempts", "frames", "seconds_per_frame", "warmed"}`` or ``{"error"}``.
    """
    base = {"take": take.name, "node": _node_id()}
    if "error" in subject:
        return {**base, "error": subject["error"]}
    base["attempts"] = _count_attempt(take.out, base["node"])
    try:
        _prepare(cpus)
        from pipeline import __version__
        from pipeline.commands.track import config_from_args, track_from_args

        args = take.track_args(subject["subject"])
        config = config_from_args(args)
        key = f"{__version__}-{node.source_stamp()}-{'+'.join(config.likelihoods)}-{config.optimiser}"
        warmed = node.warm_once(key, lambda: _warm_up(take, subject["subject"]))

        def bar(done: int, total: int, message: str = "") -> None:
            if progress is not None:
                progress(take.name, done, total)

        # the batch removed a stale checkpoint before the first attempt (unless --resume): resuming
        # here is what makes a retried task continue where the killed one stopped
        report = track_from_args(args, bar, resume=True)
    except EXPECTED as exc:
        return {**base, "error": one_line(exc)}
    import numba

    t = report["totals"]
    return {
        **base,
        "frames": t["frames"],
        "seconds_per_frame": t["seconds_per_frame"],
        "warmed": warmed,
        "threads": numba.get_num_threads(),
        "numba_cache": str(numba.config.CACHE_DIR),
    }


def evaluate_take(take: TakeSpec, subject: dict, tracked: dict, cpus: int = 1) -> dict:
    """MPJPE against ``SESSION/gt/joints.csv`` where it exists, and the silhouette IoU of the track.

    Returns the take's report row (also written to ``OUT/batch_take.json`` when the take is done).
    """
    row = {
        "take": take.name,
        "performer": take.performer,
        "session": str(take.session),
        "out": str(take.out),
        **{k: v for k, v in tracked.items() if k != "take"},
    }
    if "error" in tracked:
        return {**row, "status": "failed"}
    try:
        _prepare(cpus)
        row.update(_evaluate(take, subject["subject"], take.out))
    except EXPECTED as exc:
        return {**row, "status": "failed", "error": f"evaluate: {one_line(exc)}"}
    row.update(status="done", fingerprint=take.fingerprint())
    from pipeline.core.atomic import atomic_write

    with atomic_write(take.out / DONE) as fh:
        json.dump(row, fh, indent=1)
    return row


def _evaluate(take: TakeSpec, subject: str, out_dir: Path) -> dict:
    import numpy as np

    from pipeline.body.loader import load_body
    from pipeline.evaluate.metrics import mpjpe
    from pipeline.io.joints_csv import read_joints_csv
    from pipeline.observe.observations import ObservationConfig, Observer
    from pipeline.synth.cycles_render import mask_iou
    from pipeline.track.overlay import model_silhouettes
    from pipeline.track.run import open_session

    args = take.track_args(subject)
    session = open_session(args.session, calibration=args.calibration)
    out: dict = {}
    if session.gt_path is not None:
        pred = read_joints_csv(out_dir / "joints.csv")
        gt = read_joints_csv(session.gt_path)
        res = mpjpe(pred.positions, pred.frames, pred.names, gt.positions, gt.frames, gt.names)
        out["mpjpe_mm"] = res.mean
        out["mpjpe_std_mm"] = res.std
    body = load_body(subject)
    poses = np.load(out_dir / "pose.npz")
    observer = Observer(session, ObservationConfig(long_side=args.resolution))
    verts = body.pose_vertices(poses["poses"])
    faces = np.ascontiguousarray(body.mesh.faces)
    ious = []
    for k, f in enumerate(poses["frames"]):
        model = model_silhouettes(verts[k], faces, observer.cameras)
        observed = observer.masks(observer.images(int(f)))
        ious.append([mask_iou(m, o) for m, o in zip(model, observed, strict=True)])
    out["iou"] = float(np.mean(ious)) if ious else None
    return out


def finished_row(take: TakeSpec) -> dict | None:
    """The row of a take finished before with the same settings (``--resume`` skips it), else None."""
    path = take.out / DONE
    try:
        row = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return row if row.get("fingerprint") == take.fingerprint() and row.get("status") == "done" else None


def reset_take(take: TakeSpec, *, resume: bool) -> None:
    """Before a take's first attempt: forget the attempts and, without ``--resume``, the checkpoint."""
    for name in (ATTEMPTS, DONE) + (() if resume else ("checkpoint.npz",)):
        with contextlib.suppress(FileNotFoundError):
            os.unlink(take.out / name)
