"""Contact sheets: one frame of a session from every camera, tiled, for looking at a session at a glance."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from pipeline.camera.calibration import read_calibration
from pipeline.core.atomic import atomic_save
from pipeline.core.errors import MissingInputError


def contact_sheet(
    session: str | os.PathLike, frame: int = 0, columns: int = 2, label: bool = True, scale: float = 1.0
) -> np.ndarray:
    """(H, W, 3) uint8 RGB: frame ``frame`` of every camera of ``session``, ``columns`` per row.

    Cameras come in calibration order; each tile (resized by ``scale``, area-averaged) carries the
    camera name and frame number.
    """
    session = Path(session)
    cams = read_calibration(session / "calibration.toml")
    tiles = []
    for cam in cams:
        path = session / cam.name / f"{frame:06d}.png"
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            raise MissingInputError("missing frame", path=path)
        if scale != 1.0:
            img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        if label:
            cv2.putText(img, f"{cam.name}  frame {frame}", (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.55,
                        (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(img)
    h, w = tiles[0].shape[:2]
    rows = -(-len(tiles) // columns)
    sheet = np.zeros((rows * h, columns * w, 3), np.uint8)
    for k, tile in enumerate(tiles):
        r, c = divmod(k, columns)
        sheet[r * h:(r + 1) * h, c * w:(c + 1) * w] = cv2.resize(tile, (w, h))
    return cv2.cvtColor(sheet, cv2.COLOR_BGR2RGB)


def write_contact_sheet(
    session: str | os.PathLike, out: str | os.PathLike, frame: int = 0, scale: float = 1.0
) -> Path:
    """Write :func:`contact_sheet` of ``session`` as a PNG (atomically); returns ``out``."""
    rgb = contact_sheet(session, frame, scale=scale)
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise OSError(f"could not encode {out}")
    atomic_save(out, lambda fh: fh.write(buf.tobytes()))
    return Path(out)
