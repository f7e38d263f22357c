"""Shadows lie on the floor: the cross-view test of shadow candidates (world floor z = 0).

A cast shadow is a darkening *of the floor*: the floor point behind a shadow pixel is darkened in
every view that sees it. A garment that happens to look like darkened floor (grey trousers on a grey
floor, seen against a flat part of it) is not on the floor: the floor point behind it, seen from
another camera, is usually plain floor. :class:`FloorMaps` links every pixel of every view, through
the floor point its ray meets, to the pixel of every other view that sees the same point (cameras at
tracking resolution, DESIGN.md conventions: world Z up, floor at z = 0). :func:`confirm_shadows` takes
each view's shadow candidates (:func:`pipeline.observe.silhouette.classify`) and keeps as shadow only

- pixels whose ray meets the floor inside the capture area (the disc the cameras stand around,
  where the performer and so their shadow is; a ray through the wall behind the performer meets the
  plane z = 0 only beyond it), and
- of those, the ones that the other views do not contradict: a candidate becomes performer when more
  views see its floor point as plain background than as darkened by the same ratio (a diffuse
  floor in a shadow is darkened alike in every view; a grey leg seen in front of the floor point in
  another view is darkened by a ratio of its own). Views where the point is hidden behind the
  performer's other pixels, or outside the image, do not vote; and on a flat plate (where the
  texture test could not decide) a candidate needs at least one view that confirms it.

This module checks what the thesis takes as given (6.1: silhouettes from background subtraction
with a shadow model); it does not implement one of its equations.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import cv2
import numpy as np

from pipeline.camera.model import Camera
from pipeline.observe.silhouette import Classified


@dataclass(frozen=True)
class FloorMaps:
    """Floor correspondences between the views of one rig (one image size).

    Attributes
    ----------
    on_floor : (V, H, W) bool, the pixel's ray meets z = 0 in front of the camera, inside the capture
        area.
    links : (V, V, H * W) int32, ``links[v, u, p]``: the flat pixel of view ``u`` that sees the floor
        point behind pixel ``p`` of view ``v`` (-1: not on the floor, outside ``u``'s image, ``u == v``).
    """

    on_floor: np.ndarray
    links: np.ndarray

    @classmethod
    def from_cameras(cls, cameras: Sequence[Camera], radius: float | None = None) -> FloorMaps:
        """Maps for ``cameras`` (all of one size). The capture area is the disc of ``radius`` metres
        around the cameras' mean ground position; by default the furthest camera's distance from it
        (a ring of cameras: the ring), at least 2 m."""
        w, h = cameras[0].size
        yy, xx = np.mgrid[0:h, 0:w]
        pix = np.stack([xx, yy], -1).reshape(-1, 2).astype(np.float64)
        n = len(cameras)
        on_floor = np.zeros((n, h * w), bool)
        links = np.full((n, n, h * w), -1, np.int32)
        ground = np.array([c.center[:2] for c in cameras])
        middle = ground.mean(axis=0)
        if radius is None:
            radius = max(2.0, float(np.linalg.norm(ground - middle, axis=1).max()))
        for v, cam in enumerate(cameras):
            origin, direction = cam.back_project_rays(pix)
            with np.errstate(divide="ignore", invalid="ignore"):
                s = -origin[:, 2] / direction[:, 2]  # ray parameter where z = 0
            ok = np.isfinite(s) & (s > 0)
            points = origin + np.where(ok, s, 0.0)[:, None] * direction
            ok &= np.linalg.norm(points[:, :2] - middle, axis=1) <= radius
            on_floor[v] = ok
            points = points[ok]
            for u, other in enumerate(cameras):
                if u == v:
                    continue
                uv, depth = other.project_with_depth(points)
                q = np.rint(uv).astype(np.int64)
                inside = (depth > 0) & (q[:, 0] >= 0) & (q[:, 0] < w) & (q[:, 1] >= 0) & (q[:, 1] < h)
                flat = np.where(inside, q[:, 1] * w + q[:, 0], -1)
                links[v, u, np.flatnonzero(ok)] = flat
        return cls(on_floor.reshape(n, h, w), links)

    @property
    def seen_fraction(self) -> np.ndarray:
        """(V,) share of each view's pixels that show the floor."""
        return self.on_floor.reshape(len(self.on_floor), -1).mean(axis=1)


def confirm_shadows(
    views: Sequence[Classified], floor: FloorMaps, ratio_tolerance: float = 0.06
) -> list[Classified]:
    """Each view's classification with the shadow candidates the floor test rejects moved to the
    performer (module docstring). ``views``: one :class:`Classified` per camera of ``floor``;
    ``ratio_tolerance``: how far the lightness ratios of one floor point may differ between views."""
    disc = cv2.getStructuringElement(cv2.MORPH_RECT, (3, 3))  # one pixel of calibration slack
    darkened = [cv2.dilate(c.shadow.astype(np.uint8), disc).ravel() > 0 for c in views]
    ratios = [c.ratio.ravel() for c in views]
    plain = [cv2.erode(c.unchanged.astype(np.uint8), disc).ravel() > 0 for c in views]
    out = []
    for v, c in enumerate(views):
        idx = np.flatnonzero(c.shadow)
        if not len(idx):
            out.append(c)
            continue
        votes_shadow = np.zeros(len(idx), np.int32)
        votes_plain = np.zeros(len(idx), np.int32)
        for u in range(len(views)):
            if u == v:
                continue
            q = floor.links[v, u, idx]
            ok = q >= 0
            alike = np.abs(ratios[u][q[ok]] - ratios[v].ravel()[idx[ok]]) <= ratio_tolerance
            votes_shadow[ok] += darkened[u][q[ok]] & alike
            votes_plain[ok] += darkened[u][q[ok]] & ~alike  # darkened, but not as this pixel is
            votes_plain[ok] += plain[u][q[ok]]
        flat = ~c.textured.ravel()[idx]
        reject = ~floor.on_floor[v].ravel()[idx] | (votes_plain > votes_shadow) | (flat & (votes_shadow == 0))
        shadow = c.shadow.copy().ravel()
        fg = c.foreground.copy().ravel()
        shadow[idx[reject]] = False
        fg[idx[reject]] = True
        out.append(replace(c, foreground=fg.reshape(c.shadow.shape), shadow=shadow.reshape(c.shadow.shape)))
    return out
