"""``mocap bench silhouettes``: background subtraction against the true masks of the benchmark sessions.

For every benchmark session (:mod:`pipeline.bench.sessions`, made or reused from the cache; the
low-contrast garment sets included by default here) the silhouettes the tracker observes
(:class:`pipeline.observe.observations.Observer` at ``--resolution``, clean plates, no neural model)
are compared with the renderer's true masks ``gt/masks/<cam>/<frame>.png`` (area-resized to the same
resolution, > 1/2 = person; exactly half covered = undecided, left out of the IoU, :func:`iou`; the
strict IoU, those pixels counted as background, beside it) by intersection over union, per camera
(mean and worst frame), under
three shadow rules side by side:

- ``texture+floor`` (the default): lightness ratio, predicted chroma, kept texture, and the
  cross-view floor test (:mod:`pipeline.observe.shadows`), thresholds adapted to the noise;
- ``texture``: the same without the floor test;
- ``lightness``: the earlier rule (a darkening of up to 35 L with a chroma change of at most 6 is
  lighting; fixed threshold 12), for comparison.

All three share the change test (per pixel and the region test) and the clean-up; they differ
in the shadow rule. Also reported: the share of the changed pixels each rule removed as shadow, per
camera.
Target (#15): IoU >= 0.90 per camera on every session.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

RULES = ("texture+floor", "texture", "lightness")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from pipeline.bench import sessions

    sessions.add_arguments(parser)
    parser.set_defaults(renderer="raster", low_contrast=True)
    parser.add_argument("--step", type=int, default=5, help="every STEP-th frame is measured (default 5)")
    parser.add_argument(
        "--resolution", type=int, default=320, help="longer image side, as the tracker observes (default 320)"
    )
    parser.add_argument("--rules", default=",".join(RULES), help=f"shadow rules to compare (default {RULES})")
    parser.add_argument(
        "--session-dir",
        type=Path,
        action="append",
        default=[],
        help="measure this SESSION folder (with gt/masks) instead of the benchmark set",
    )


def _config(rule: str, resolution: int):
    from pipeline.observe.observations import ObservationConfig
    from pipeline.observe.silhouette import BackgroundConfig

    if rule == "lightness":
        bg = BackgroundConfig(shadow_rule="lightness", threshold=12.0, noise_factor=0.0)
        return ObservationConfig(
            long_side=resolution, background=bg, floor_shadows=False, silhouettes="background"
        )
    return ObservationConfig(
        long_side=resolution, floor_shadows=rule == "texture+floor", silhouettes="background"
    )


def _coverage(session, cam: int, frame: int, size: tuple[int, int]) -> np.ndarray:
    """(h, w) float32: the share of the true mask's pixels (full resolution) in each pixel at ``size``."""
    import cv2

    path = session.root / "gt" / "masks" / session.cameras[cam].name / f"{frame:06d}.png"
    grey = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if grey is None:
        from pipeline.core.errors import InputError

        raise InputError("cannot read the true mask", path=path)
    return cv2.resize((grey > 127).astype(np.float32), size, interpolation=cv2.INTER_AREA)


def iou(mask: np.ndarray, coverage: np.ndarray) -> tuple[float, float]:
    """IoU of ``mask`` with the true mask of ``coverage`` (> 1/2 covered), strict and fair.

    The true mask is one sample per pixel centre at full resolution; area-averaged to the tracking
    resolution, a pixel with exactly half its samples covered is undecided (its true coverage is as
    likely above a half as below), yet ``> 1/2`` calls it background. The fair IoU leaves such pixels
    out of both the intersection and the union (whatever the mask says there is right); the strict
    one counts them as background. Where the two resolutions are equal, they agree.
    """
    truth = coverage > 0.5
    decided = coverage != 0.5
    inter = (mask & truth).sum()
    strict = inter / max(1, (mask | truth).sum())
    fair = inter / max(1, ((mask | truth) & decided).sum())
    return float(strict), float(fair)


def measure(path: Path, rules: list[str], resolution: int, step: int) -> dict:
    """Per rule and camera: mean and worst IoU over frames, shadow share, threshold."""
    from pipeline.io.session import Session
    from pipeline.observe.observations import Observer

    session = Session.open(path)
    frames = list(range(0, session.n_frames, max(1, step)))
    out: dict = {"path": str(path), "frames": frames, "rules": {}}
    for rule in rules:
        observer = Observer(session, _config(rule, resolution))
        ious = np.zeros((len(frames), session.n_cameras))
        strict = np.zeros_like(ious)
        for k, f in enumerate(frames):
            masks = observer.observe(f, colour=False).masks
            for c in range(session.n_cameras):
                strict[k, c], ious[k, c] = iou(masks[c], _coverage(session, c, f, observer.size))
        rep = observer.silhouette_report()["cameras"]
        out["rules"][rule] = {
            name: {
                "iou_mean": float(ious[:, c].mean()),
                "iou_min": float(ious[:, c].min()),
                "iou_strict_mean": float(strict[:, c].mean()),
                "iou_strict_min": float(strict[:, c].min()),
                "shadow_removed": rep[name].get("shadow_removed", 0.0),
                "threshold_lab": rep[name].get("threshold_lab"),
            }
            for c, name in enumerate(session.names)
        }
    return out


def run(args: argparse.Namespace) -> dict:
    from pipeline.bench import sessions

    rules = [r.strip() for r in args.rules.split(",") if r.strip()]
    bad = sorted(set(rules) - set(RULES))
    if bad:
        from pipeline.core.errors import InputError

        raise InputError(f"unknown rule(s) {bad}; choose from {RULES}", field="--rules")
    if args.session_dir:
        targets = [(p.name, p) for p in args.session_dir]
    else:
        sessions.run(args)  # makes (or reuses) the sessions in the cache
        root = sessions.cache_root(args.cache)
        targets = [(s.name, root / sessions.session_tag(s, args)) for s in sessions.choose_sessions(args)]
    rows = {}
    for name, path in targets:
        rows[name] = measure(path, rules, args.resolution, args.step)
    print(f"silhouette IoU vs true masks at {args.resolution} px (mean / worst frame per camera)")
    for name, r in rows.items():
        for rule in rules:
            cams = r["rules"][rule]
            cells = "  ".join(
                f"{c} {v['iou_mean']:.3f}/{v['iou_min']:.3f} sh {100 * v['shadow_removed']:.0f}%"
                for c, v in cams.items()
            )
            print(f"  {name:<14}{rule:<15}{cells}")
    summary = {
        rule: float(min(v["iou_mean"] for r in rows.values() for v in r["rules"][rule].values()))
        for rule in rules
    }
    summary_strict = {
        rule: float(min(v["iou_strict_mean"] for r in rows.values() for v in r["rules"][rule].values()))
        for rule in rules
    }
    for rule in rules:
        print(f"  worst camera mean IoU, {rule}: {summary[rule]:.3f} (target >= 0.90); "
              f"half-covered pixels counted as background: {summary_strict[rule]:.3f}")
    return {
        "bench": "silhouettes",
        "resolution": args.resolution,
        "iou": "half-covered pixels of the area-averaged true mask undecided (iou_strict: background)",
        "sessions": rows,
        "worst_camera_mean_iou": summary,
        "worst_camera_mean_iou_strict": summary_strict,
    }
