"""Plots of evaluation results: error per frame and per-joint bars (PNG, matplotlib Agg)."""

from __future__ import annotations

import io
import os

import numpy as np

from pipeline.core.atomic import atomic_write
from pipeline.evaluate.metrics import OVER_THRESHOLD_MM, MPJPEResult


def plot_mpjpe(result: MPJPEResult, path: str | os.PathLike, title: str = "") -> None:
    """Write a PNG with MPJPE per frame (top) and the per-joint mean error (bottom)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 7), constrained_layout=True)
    ax1.plot(result.frames, result.per_frame_mm, lw=1.5, color="tab:blue", label="MPJPE")
    ax1.axhline(result.mean, color="tab:blue", ls="--", lw=1, label=f"mean {result.mean:.1f} mm")
    ax1.axhline(OVER_THRESHOLD_MM, color="tab:red", ls=":", lw=1, label=f"{OVER_THRESHOLD_MM:.0f} mm")
    ax1.set_xlabel("frame")
    ax1.set_ylabel("error (mm)")
    ax1.set_ylim(bottom=0)
    ax1.legend(loc="upper right", fontsize=8)
    ax1.set_title(title or f"MPJPE {result.mean:.1f} +- {result.std:.1f} mm (max {result.max:.1f})")
    names = list(result.per_joint_mm)
    values = np.array([result.per_joint_mm[n] for n in names])
    ax2.bar(range(len(names)), values, color="tab:gray")
    ax2.set_xticks(range(len(names)), names, rotation=45, ha="right", fontsize=8)
    ax2.set_ylabel("mean error (mm)")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    with atomic_write(path, "wb") as fh:
        fh.write(buf.getvalue())
