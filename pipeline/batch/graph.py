"""The batch graph on Ray: ``init`` once per performer, ``track`` per take, ``evaluate`` per take.

::

    init(performer A) ──> track(take01) ──> evaluate(take01) ─┐
                     └──> track(take02) ──> evaluate(take02) ─┼─> batch_report.json + table
    init(performer B) ──> track(take03) ──> evaluate(take03) ─┘

Ray resolves a task's ``ObjectRef`` arguments before it runs it, so the edges are just the refs
passed along. Every task declares ``num_cpus = cpus_per_task`` and ``max_retries = retries``: a task
whose worker dies is rerun (the track task then resumes from its checkpoint). The runtime is
embedded by default (``ray.init(num_cpus=workers)``: no server to set up); ``address`` joins a
running cluster (``"auto"``, ``"HOST:PORT"`` or ``"ray://HOST:10001"``), whose nodes must see the
manifest's paths (sessions, output) at the same place, e.g. on a shared file system.

Progress: tasks send ``(take, done, total)`` to a small actor; the driver prints one line per take
when it starts and ends, and an overall bar over all frames with its ETA.
"""

from __future__ import annotations

import logging
import os
import sys
import time
from typing import TextIO

from pipeline.batch import tasks
from pipeline.batch.manifest import Manifest
from pipeline.batch.report import write_report
from pipeline.core import progress as progress_mod
from pipeline.core.errors import InputError

log = logging.getLogger(__name__)

OBJECT_STORE_BYTES = 200 * 1024**2  # the graph moves only small dicts; Ray's default is 30 % of RAM


class ProgressHub:
    """A Ray actor collecting ``take -> (done, total)`` frames from the track tasks."""

    def __init__(self) -> None:
        self.state: dict[str, tuple[int, int]] = {}

    def update(self, take: str, done: int, total: int) -> None:
        self.state[take] = (int(done), int(total))

    def snapshot(self) -> dict[str, tuple[int, int]]:
        return dict(self.state)


class HubProgress:
    """The picklable progress callable a track task calls: forwards to the :class:`ProgressHub`."""

    def __init__(self, hub) -> None:
        self.hub = hub

    def __call__(self, take: str, done: int, total: int) -> None:
        self.hub.update.remote(take, done, total)


def connect(address: str | None, workers: int | None, *, verbose: bool = False) -> dict:
    """Start an embedded Ray runtime or join a cluster; returns ``{"address", "cpus", "nodes"}``."""
    import ray

    common = dict(log_to_driver=verbose, logging_level=logging.INFO if verbose else logging.WARNING)
    try:
        if address:
            if workers is not None:
                log.warning("--workers is ignored with --address: the cluster's nodes declare their CPUs")
            ray.init(address=address, **common)
        else:
            ray.init(  # "local": a new runtime even if `ray start` left a cluster address behind
                address="local",
                num_cpus=workers or os.cpu_count() or 1,
                include_dashboard=False,
                object_store_memory=OBJECT_STORE_BYTES,
                **common,
            )
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise InputError(f"cannot start or reach Ray ({exc})", field="--address") from None
    nodes = [n for n in ray.nodes() if n.get("Alive")]
    return {
        "address": address or "embedded",
        "cpus": int(ray.cluster_resources().get("CPU", 0)),
        "nodes": len(nodes),
    }


def run_batch(
    manifest: Manifest,
    *,
    address: str | None = None,
    workers: int | None = None,
    resume: bool = False,
    verbose: bool = False,
    stream: TextIO | None = None,
) -> dict:
    """Run the whole manifest; write and return ``batch_report.json``'s content.

    Raises ``KeyboardInterrupt`` after cancelling the tasks and writing the report (rows of the takes
    not finished are ``interrupted``); a rerun with ``resume`` skips the finished takes and resumes
    the others from their checkpoints.
    """
    import ray

    stream = stream if stream is not None else sys.stderr
    if not address and workers is not None and manifest.cpus_per_task > workers:
        raise InputError(
            f"cpus_per_task = {manifest.cpus_per_task} is more than --workers {workers}",
            path=manifest.path,
            field="cpus_per_task",
        )
    t0 = time.perf_counter()
    cluster = connect(address, workers, verbose=verbose)
    try:
        return _run(ray, manifest, cluster, resume, stream, t0)
    finally:
        ray.shutdown()


def _say(stream: TextIO, line: str) -> None:
    if progress_mod.ProgressBar(stream=stream).mode == "none":
        return
    progress_mod.end_line()
    stream.write(line + "\n")
    stream.flush()


def _run(ray, manifest: Manifest, cluster: dict, resume: bool, stream: TextIO, t0: float) -> dict:
    cpus, retries = manifest.cpus_per_task, manifest.retries
    opts = dict(num_cpus=cpus, max_retries=retries)
    init_remote = ray.remote(tasks.init_performer).options(**opts)
    track_remote = ray.remote(tasks.track_take).options(**opts)
    eval_remote = ray.remote(tasks.evaluate_take).options(**opts)
    hub = ray.remote(num_cpus=0)(ProgressHub).remote()

    rows: dict[str, dict] = {}
    todo = []
    for take in manifest.takes:
        row = tasks.finished_row(take) if resume else None
        if row is not None:
            rows[take.name] = {**row, "status": "skipped", "note": "finished before (--resume)"}
            _say(stream, f"{take.name}: skipped, finished before")
        else:
            todo.append(take)
    subjects: dict[str, object] = {}
    all_refs = []
    for name in sorted({t.performer for t in todo}):
        spec = manifest.performers[name]
        session = next(t.session for t in manifest.takes if t.name == spec.take)
        if not spec.run_init or (resume and (spec.subject / "init" / "summary.json").is_file()):
            subjects[name] = {"subject": str(spec.subject), "node": None, "seconds": 0.0}
        else:
            subjects[name] = init_remote.remote(spec, str(session), cpus)
            all_refs.append(subjects[name])
    pending: dict = {}
    for take in todo:
        tasks.reset_take(take, resume=resume)
        subject = subjects[take.performer]
        tracked = track_remote.remote(take, subject, cpus, HubProgress(hub))
        evaluated = eval_remote.remote(take, subject, tracked, cpus)
        all_refs += [tracked, evaluated]
        pending[evaluated] = take

    bar = progress_mod.ProgressBar("batch", stream=stream, unit="frames")
    started: set[str] = set()
    by_name = {t.name: t for t in todo}
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
            for ref in ready:
                take = pending.pop(ref)
                try:
                    row = ray.get(ref)
                except ray.exceptions.RayError as exc:  # a worker died more often than retries allow
                    row = {
                        "take": take.name,
                        "performer": take.performer,
                        "status": "failed",
                        "error": _ray_error(exc),
                    }
                rows[take.name] = row
                _say(stream, _take_line(row))
            state = ray.get(hub.snapshot.remote())
            for name in sorted(set(state) - started):
                started.add(name)
                if name in by_name and name not in rows:
                    _say(stream, f"{name}: tracking ({state[name][1]} frames)")
            _overall(bar, state, todo, rows)
    except KeyboardInterrupt:
        for ref in all_refs:
            try:
                ray.cancel(ref, force=True)
            except Exception:  # already finished, or the runtime is going down
                log.debug("cancel", exc_info=True)
        for take in pending.values():
            rows[take.name] = {
                "take": take.name,
                "performer": take.performer,
                "status": "interrupted",
                "note": "rerun with --resume to continue from its checkpoint",
            }
        _finish(manifest, cluster, rows, resume, t0, interrupted=True)
        raise
    return _finish(manifest, cluster, rows, resume, t0)


def _ray_error(exc: BaseException) -> str:
    cause = getattr(exc, "cause", None)
    if cause is not None and not isinstance(cause, type(exc)):
        return tasks.one_line(cause)
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}"


def _take_line(row: dict) -> str:
    if row.get("status") != "done":
        return f"{row['take']}: {row.get('status')}: {row.get('error', '')}".rstrip(": ")
    parts = [
        f"{row['take']}: done",
        f"{row.get('frames')} frames",
        f"{row.get('seconds_per_frame', 0):.2f} s/frame",
    ]
    if row.get("mpjpe_mm") is not None:
        parts.append(f"MPJPE {row['mpjpe_mm']:.1f} mm")
    if row.get("iou") is not None:
        parts.append(f"IoU {row['iou']:.3f}")
    return ", ".join(parts)


def _overall(bar, state: dict, todo: list, rows: dict) -> None:
    """The overall bar over all frames; takes not started yet count as the mean known length."""
    if not todo:
        return
    known = [total for _, total in state.values()]
    mean = sum(known) / len(known) if known else 1
    total = done = 0
    for take in todo:
        d, t = state.get(take.name, (0, 0))
        finished = take.name in rows
        t = t or (rows[take.name].get("frames") or 0 if finished else round(mean))
        total += t
        done += t if finished else d
    n_done = sum(1 for t in todo if t.name in rows)
    now = (min(done, total), max(total, 1), n_done)
    if now != getattr(bar, "_batch_last", None):  # a line only when something moved
        bar._batch_last = now
        bar(now[0], now[1], f"{n_done}/{len(todo)} takes")


def _finish(
    manifest: Manifest, cluster: dict, rows: dict, resume: bool, t0: float, *, interrupted: bool = False
) -> dict:
    ordered = [
        rows.get(t.name, {"take": t.name, "performer": t.performer, "status": "interrupted"})
        for t in manifest.takes
    ]
    nodes: dict[str, int] = {}
    for r in ordered:
        if r.get("node") and r.get("status") == "done":
            nodes[r["node"]] = nodes.get(r["node"], 0) + 1
    counts: dict[str, int] = {}
    for r in ordered:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    summary = {
        "manifest": str(manifest.path),
        "output": str(manifest.output),
        "ray": cluster,
        "cpus_per_task": manifest.cpus_per_task,
        "resume": resume,
        "interrupted": interrupted,
        "wall_s": time.perf_counter() - t0,
        "counts": counts,
        "takes_per_node": nodes,
        "takes": ordered,
    }
    manifest.output.mkdir(parents=True, exist_ok=True)
    write_report(manifest.output / "batch_report.json", summary)
    return summary
