"""Calibration fixtures written the way other tools' own code writes them."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2

from pipeline.camera.model import Camera


def write_easymocap(
    folder: Path, cams: Sequence[Camera], *, sizes: bool = True, rotations: bool = False
) -> None:
    """``intri.yml`` + ``extri.yml`` through OpenCV's FileStorage, as EasyMocap writes them.

    ``sizes``: write the ``H_`` / ``W_`` entries (EasyMocap writes them only sometimes);
    ``rotations``: also write the 3x3 ``Rot_`` beside the Rodrigues ``R_``.
    """
    intri = cv2.FileStorage(str(folder / "intri.yml"), cv2.FILE_STORAGE_WRITE)
    extri = cv2.FileStorage(str(folder / "extri.yml"), cv2.FILE_STORAGE_WRITE)
    for fs in (intri, extri):
        fs.startWriteStruct("names", cv2.FileNode_SEQ)
        for cam in cams:
            fs.write("", cam.name)
        fs.endWriteStruct()
    for cam in cams:
        intri.write(f"K_{cam.name}", cam.K)
        intri.write(f"dist_{cam.name}", cam.dist.reshape(1, 5))
        if sizes:
            intri.write(f"H_{cam.name}", cam.size[1])
            intri.write(f"W_{cam.name}", cam.size[0])
        extri.write(f"R_{cam.name}", cam.rodrigues.reshape(3, 1))
        if rotations:
            extri.write(f"Rot_{cam.name}", cam.R)
        extri.write(f"T_{cam.name}", cam.t.reshape(3, 1))
    intri.release()
    extri.release()
