"""Virtual camera rigs for synthetic sessions: cameras on a ring around the capture volume.

World frame of DESIGN.md section 3 (metres, Z up, floor at z = 0). The default rig resembles a
HumanEva-style lab: 4 colour cameras about 4.5 m from the centre of the volume, mounted between 1.6
and 2.6 m high, looking at a point about 1 m above the floor, with a ~55 degree horizontal field of
view so a standing person fills roughly two thirds of a 4:3 image's height.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.camera.calibration import Calibration
from pipeline.camera.model import Camera
from pipeline.core.errors import InputError


@dataclass(frozen=True)
class RingRig:
    """Placement of ``count`` cameras evenly around a vertical axis.

    Attributes
    ----------
    count : number of cameras (>= 1).
    radius : horizontal distance of each camera from ``centre``, metres.
    heights : camera heights above the floor, metres, used cyclically (alternating heights give the
        tracker some top-down parallax, as real rigs do).
    centre : (x, y) of the ring's axis, metres.
    target_height : height of the point every camera looks at, metres.
    fov : horizontal field of view, degrees.
    size : image (width, height), pixels.
    start_angle : azimuth of the first camera, degrees, measured from -Y (the performer's front)
        towards +X.
    """

    count: int = 4
    radius: float = 4.5
    heights: tuple[float, ...] = (1.8, 2.4)
    centre: tuple[float, float] = (0.0, 0.0)
    target_height: float = 1.0
    fov: float = 55.0
    size: tuple[int, int] = (640, 480)
    start_angle: float = 30.0

    def __post_init__(self) -> None:
        if int(self.count) < 1:
            raise InputError(f"need at least one camera, got {self.count}", field="cameras")
        if not self.radius > 0.5:
            raise InputError(f"ring radius must exceed 0.5 m, got {self.radius}", field="radius")
        if not self.heights or any(not 0.0 < h < 20.0 for h in self.heights):
            raise InputError(f"camera heights must be in (0, 20) m, got {self.heights}", field="heights")
        if not 5.0 < self.fov < 150.0:
            raise InputError(f"field of view must be in (5, 150) degrees, got {self.fov}", field="fov")
        w, h = self.size
        if w < 16 or h < 16:
            raise InputError(f"image size must be at least 16x16, got {w}x{h}", field="size")

    def cameras(self) -> list[Camera]:
        """The rig's cameras, named ``cam_0`` ... in azimuth order."""
        cams = []
        cx, cy = self.centre
        target = np.array([cx, cy, self.target_height])
        for i in range(int(self.count)):
            az = np.radians(self.start_angle + 360.0 * i / self.count)
            height = self.heights[i % len(self.heights)]
            eye = np.array([cx + self.radius * np.sin(az), cy - self.radius * np.cos(az), height])
            cams.append(Camera.look_at(eye, target, fov=self.fov, size=tuple(self.size), name=f"cam_{i}"))
        return cams

    def calibration(self, fps: float | None = None) -> Calibration:
        """The rig as a :class:`Calibration` (``fps`` stored in the metadata)."""
        meta = {} if fps is None else {"fps": float(fps)}
        return Calibration(tuple(self.cameras()), meta)
