"""The batch's summary: ``OUTPUT/batch_report.json`` and the table printed at the end.

One row per take: ``take, performer, status (done | failed | skipped | interrupted), frames,
mpjpe_mm (with ground truth), iou (model vs observed silhouettes, mean over frames and cameras),
seconds_per_frame, node, attempts, error`` (the take's one-line error when it failed).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from pipeline.core.atomic import atomic_write

COLUMNS = (
    ("take", "take"),
    ("frames", "frames"),
    ("mpjpe_mm", "MPJPE mm"),
    ("iou", "IoU"),
    ("seconds_per_frame", "s/frame"),
    ("status", "status"),
)


def _cell(key: str, value) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if key == "mpjpe_mm":
        return f"{value:.1f}"
    if key == "iou":
        return f"{value:.3f}"
    if key == "seconds_per_frame":
        return f"{value:.2f}"
    return str(value)


def format_table(rows: list[dict]) -> str:
    """The summary table: take, frames, MPJPE if known, IoU, s/frame, status (+ error)."""
    cells = [[h for _, h in COLUMNS]]
    for r in rows:
        status = r.get("status", "?") + (f" ({r['error']})" if r.get("error") else "")
        cells.append([_cell(k, r.get(k)) for k, _ in COLUMNS[:-1]] + [status])
    widths = [max(len(c[i]) for c in cells) for i in range(len(COLUMNS) - 1)]
    lines = ["  ".join(c[i].ljust(w) for i, w in enumerate(widths)) + "  " + c[-1] for c in cells]
    return "\n".join(line.rstrip() for line in lines)


def write_report(path: Path, summary: dict) -> None:
    """``batch_report.json`` (atomically)."""
    with atomic_write(path) as fh:
        json.dump(summary, fh, indent=1)
