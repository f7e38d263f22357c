"""Overlays: the model's contour over each camera image, and an energy / error plot per frame."""

from __future__ import annotations

import io
from pathlib import Path

import cv2
import numpy as np

from pipeline.core.atomic import atomic_write
from pipeline.render.raster import render_silhouette
from pipeline.render.scene import project_vertices


def contour_overlay(
    images: np.ndarray, model_masks: np.ndarray, observed: np.ndarray | None = None
) -> np.ndarray:
    """A contact sheet: each view with the model contour (green) and observed silhouette contour (red).

    Parameters
    ----------
    images : (Vw, H, W, 3) uint8 RGB.
    model_masks : (Vw, H, W) bool silhouettes of the model.
    observed : optional (Vw, H, W) bool observed silhouettes.

    Returns
    -------
    (rows * H, cols * W, 3) uint8 RGB, views in a grid of 2 columns.
    """
    tiles = []
    for k, img in enumerate(images):
        tile = np.ascontiguousarray(img.copy())
        if observed is not None:
            cs, _ = cv2.findContours(observed[k].astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
            cv2.drawContours(tile, cs, -1, (255, 60, 60), 1)
        cs, _ = cv2.findContours(model_masks[k].astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(tile, cs, -1, (40, 255, 40), 1)
        tiles.append(tile)
    cols = 2 if len(tiles) > 1 else 1
    while len(tiles) % cols:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.concatenate(tiles[r * cols : (r + 1) * cols], axis=1) for r in range(len(tiles) // cols)]
    return np.concatenate(rows, axis=0)


def model_silhouettes(vertices: np.ndarray, faces: np.ndarray, cameras) -> np.ndarray:
    """(Vw, H, W) bool silhouettes of posed vertices (V, 3) in every camera."""
    return render_silhouette(project_vertices(vertices, cameras), faces, cameras[0].size) > 0


def write_png(path: Path, rgb: np.ndarray) -> None:
    """Write an RGB image as PNG atomically."""
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise OSError(f"could not encode {path}")
    with atomic_write(path, "wb") as fh:
        fh.write(buf.tobytes())


def plot_energy(
    path: Path, frames: np.ndarray, energy: np.ndarray, spread: np.ndarray, error_mm: np.ndarray | None = None
) -> None:
    """Energy (and MPJPE if known) per frame, PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = 3 if error_mm is not None else 2
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.4 * n), sharex=True, constrained_layout=True)
    axes[0].plot(frames, energy, color="tab:purple")
    axes[0].set_ylabel("best energy")
    axes[1].plot(frames, spread, color="tab:orange")
    axes[1].set_ylabel("particle spread")
    if error_mm is not None:
        axes[2].plot(frames, error_mm, color="tab:blue")
        axes[2].axhline(100, color="tab:red", ls=":", lw=1)
        axes[2].set_ylabel("MPJPE (mm)")
        axes[2].set_ylim(bottom=0)
    axes[-1].set_xlabel("frame")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    with atomic_write(path, "wb") as fh:
        fh.write(buf.getvalue())
