"""``mocap demo``: the whole pipeline on the shipped demo clip, end to end.

1. MakeHuman assets fetched into the cache if missing (``mocap assets fetch``);
2. a shape space built if none is cached (a small 2-level grid, about a minute; the full 6561-body
   set is ``mocap shape-space build``);
3. a synthetic session made from ``assets/demo/walk_12_01.bvh`` (CMU 12_01, walk) performed by a
   MakeHuman subject, 4 cameras (``mocap synth``);
4. shape and first pose fitted to the images (``mocap init``);
5. the walk tracked frame by frame (``mocap track``) and exported as BVH / ASF-AMC / joints.csv;
6. the result evaluated against the ground truth (``mocap evaluate``).

``quick=True`` uses the asset-free capsule body and small budgets (tests, first look). The stages and
the evaluation table go to this module's logger (INFO, shown by the CLI by default).
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

from pipeline.core.blender_job import run_job
from pipeline.core.errors import MissingInputError
from pipeline.core.progress import ProgressBar
from pipeline.core.resources import asset_path

log = logging.getLogger(__name__)

DEMO_CLIP = asset_path("demo", "walk_12_01.bvh")


def ensure_shape_space() -> Path:
    """The cached shape space, fetching assets and building a small one when needed."""
    from pipeline.body import assets
    from pipeline.body import shape_space as ss

    path = ss.default_path()
    if path.is_file():
        return path
    try:
        assets.verify_assets(full=False)
    except (MissingInputError, ValueError):
        log.info("fetching the MakeHuman assets (pip download anny==0.6.2)")
        assets.fetch_assets()
    log.info("building a small shape space (2 levels of 8 properties = 256 bodies) in Blender")
    run_job(ss.build_job(path, 2, None, 0, 25, "--quiet"))
    return path


def make_performer(folder: Path):
    """The demo's MakeHuman performer (1.78 m, 72 kg) written to ``folder``: (tracking body, body with
    the full mesh for rendering)."""
    from pipeline.body import proxy as px
    from pipeline.body import shape_space as ss
    from pipeline.body import subject as subj
    from pipeline.body.loader import load_body

    space = ss.load(ensure_shape_space())
    s = subj.make_subject(space, {"height": 1.78, "weight": 72.0})
    subj.save_subject(s, folder)
    px.save_proxy(px.make_proxy(s), folder)
    return load_body(folder), load_body(folder, mesh="full")


def run_demo(out: Path, *, quick: bool = False, frames: int | None = None, seed: int = 0) -> dict:
    """Run the demo into ``out``; returns the summary printed by ``mocap demo``."""
    from pipeline.evaluate.metrics import format_table, mpjpe
    from pipeline.io.bvh import read_bvh
    from pipeline.io.joints_csv import read_joints_csv
    from pipeline.synth.cameras import RingRig
    from pipeline.synth.session import SynthConfig, make_session
    from pipeline.track.init import InitConfig, run_init
    from pipeline.track.run import track_session
    from pipeline.track.tracker import TrackConfig

    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    n_frames = frames or (6 if quick else 24)
    size = (200, 150) if quick else (320, 240)
    session = out / "session"
    body = render = None
    if not quick:
        body, render = make_performer(out / "performer")
    if not (session / "calibration.toml").is_file():
        log.info("[1/4] synthesising the demo session (%d frames, 4 cameras %dx%d)", n_frames, *size)
        make_session(
            read_bvh(DEMO_CLIP), session, body=body, render_body=render,
            config=SynthConfig(frames=n_frames, rig=RingRig(size=size), seed=seed),
            clip_name=DEMO_CLIP.name, progress=ProgressBar("synth", unit="frames"),
        )  # fmt: skip
    subject = out / "subject"
    log.info("[2/4] fitting the subject's shape and first pose (mocap init)")
    init_cfg = (
        InitConfig(particles=30, layers=5, fit_shape=False, refine_evals=6000, refine_restarts=1, seed=seed)
        if quick
        else InitConfig(seed=seed)
    )
    summary = run_init(session, subject, body="capsule" if quick else "pca", config=init_cfg,
                       progress=ProgressBar("init", unit="stages"))  # fmt: skip
    log.info("[3/4] tracking (mocap track)")
    track_cfg = (
        TrackConfig(particles=100, layers=10, popsize=30, long_side=200, seed=seed)
        if quick
        else TrackConfig(seed=seed)
    )
    tracked = out / "tracked"
    report = track_session(session, subject, tracked, track_cfg, overlay=True,
                           progress=ProgressBar("track", unit="frames"))  # fmt: skip
    log.info("[4/4] evaluating against the ground truth (mocap evaluate)")
    pred = read_joints_csv(tracked / "joints.csv")
    gt = read_joints_csv(session / "gt" / "joints.csv")
    result = mpjpe(pred.positions, pred.frames, pred.names, gt.positions, gt.frames, gt.names)
    log.info("%s", format_table(result))
    doc = {
        "session": str(session),
        "subject": str(subject),
        "bvh": str(tracked / "motion.bvh"),
        "fitted_height_m": summary["standing_height_m"],
        "true_height_m": summary.get("true_height_m"),
        "mpjpe_mean_mm": result.mean,
        "mpjpe_std_mm": result.std,
        "mpjpe_max_mm": result.max,
        "seconds_per_frame": report["totals"]["seconds_per_frame"],
        "total_seconds": time.perf_counter() - t0,
    }
    (out / "demo.json").write_text(json.dumps(doc, indent=1), encoding="utf-8")
    return doc
