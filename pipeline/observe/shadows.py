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
  texture test could not decide) a candidate needs at least one view that confirms it;
- and a candidate on the floor so rejected becomes performer only where the other views leave
  room for a body on its ray (:func:`occupied_rays`, the visual hull along the ray): a change that
  one view alone sees on the floor, with nothing standing in front of it in the others, is a
  reflection on a glossy floor or a soft shadow's faint fringe, not a leg.

This module checks what the thesis takes as given (6.1: silhouettes from background subtraction
with a shadow model); it does not implement one of its equations.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import cv2
import numpy as np

from pipeline.camera.model import Camera, project_points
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
    cameras : the views' cameras (for :func:`occupied_rays`; empty: that test is off).
    directions : (V, H * W, 3) float32 unit directions of the pixels' rays (world).
    middle, radius : centre (x, y) and radius of the capture area's disc, metres.
    """

    on_floor: np.ndarray
    links: np.ndarray
    cameras: tuple[Camera, ...] = ()
    directions: np.ndarray | None = None
    middle: tuple[float, float] = (0.0, 0.0)
    radius: float = np.inf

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
        directions = np.zeros((n, h * w, 3), np.float32)
        ground = np.array([c.center[:2] for c in cameras])
        middle = ground.mean(axis=0)
        if radius is None:
            radius = max(2.0, float(np.linalg.norm(ground - middle, axis=1).max()))
        for v, cam in enumerate(cameras):
            origin, direction = cam.back_project_rays(pix)
            directions[v] = direction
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
        return cls(on_floor.reshape(n, h, w), links, tuple(cameras), directions,
                   (float(middle[0]), float(middle[1])), float(radius))

    @property
    def seen_fraction(self) -> np.ndarray:
        """(V,) share of each view's pixels that show the floor."""
        return self.on_floor.reshape(len(self.on_floor), -1).mean(axis=1)


def _ray_samples(origin: np.ndarray, d: np.ndarray, floor: FloorMaps, height: float,
                 samples: int) -> tuple[np.ndarray, np.ndarray]:
    """Points of rays ``origin + s d`` (``d``: (N, 3)) inside the capture cylinder, above the floor
    and below ``height``: ``(N, K, 3)`` points and ``(N, K)`` bool (the point exists)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        s_floor = -origin[2] / d[:, 2]  # where the ray meets z = 0 (on the floor: > 0)
        s_top = np.where(origin[2] > height, (height - origin[2]) / d[:, 2], 0.0)
        # where the ray enters the cylinder |xy - middle| <= radius: the smaller root of
        # |o + s d - m|^2 = r^2 in the plane
        oxy = origin[:2] - np.asarray(floor.middle)
        a = np.maximum(d[:, 0] ** 2 + d[:, 1] ** 2, 1e-12)
        b = d[:, 0] * oxy[0] + d[:, 1] * oxy[1]
        disc = b**2 - a * (oxy @ oxy - floor.radius**2)
        s_in = np.where(np.isfinite(floor.radius), (-b - np.sqrt(np.maximum(disc, 0.0))) / a, 0.0)
    s0 = np.maximum(np.maximum(s_top, s_in), 0.0)
    frac = (np.arange(samples) + 0.5) / samples
    s = s0[:, None] + frac[None, :] * (s_floor - s0)[:, None]  # (N, K), strictly above the floor
    ok = np.isfinite(s) & (s > 0) & (s_floor > s0)[:, None]
    s = np.where(ok, s, 0.0)
    return origin + s[..., None] * d[:, None, :], ok


def _project_all(points: np.ndarray, cameras: Sequence[Camera]) -> tuple[np.ndarray, np.ndarray]:
    """(M, 3) world points into every camera at once: (C, M, 2) pixels and (C, M) depths."""
    if any(c.fisheye for c in cameras):
        pairs = [c.project_with_depth(points) for c in cameras]
        return np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs])
    out = project_points(points.reshape(-1, 1, 3), np.stack([c.K for c in cameras]),
                         np.stack([c.R for c in cameras]), np.stack([c.t for c in cameras]),
                         np.stack([c.dist for c in cameras]))[:, :, 0]  # (M, C, 3): one call
    return out[..., :2].transpose(1, 0, 2), out[..., 2].T


def occupied_rays(pixels: Sequence[np.ndarray], solid: Sequence[np.ndarray], floor: FloorMaps,
                  height: float = 2.5, samples: int = 48) -> list[np.ndarray]:
    """Whether anything solid may stand on the rays of ``pixels`` above the floor, per view.

    The visual hull of the other views (Laurentini's, along one ray): points of the ray from the
    camera to the floor, ``samples`` of them evenly spaced over its part inside the capture
    area's cylinder (the disc of :class:`FloorMaps`, heights ``0 < z <= height``: where a performer
    can be), are projected into every other view; a point is occupied when at least two other views
    (one in a two-camera rig) see it and each view whose image it falls in shows ``solid`` there
    (a performer's pixel). A ray with no occupied point sees the floor with nothing in front of
    it: whatever changed there is on the floor (a shadow, a reflection, a change of the light),
    not the performer.

    Parameters
    ----------
    pixels : per view, (N_v,) flat pixel indices of that view whose rays are asked about.
    solid : per view (H, W) bool, the pixels the performer may cover (dilated for calibration slack).
    floor : the rig's :class:`FloorMaps` (with its cameras and ray directions).

    Returns
    -------
    Per view, (N_v,) bool.
    """
    cams = floor.cameras
    n = len(cams)
    h, w = solid[0].shape
    flat_solid = np.stack([np.asarray(m, bool).ravel() for m in solid])
    need = min(2, n - 1)
    chunks, owners = [], []
    for v, pix in enumerate(pixels):
        if len(pix):
            points, ok = _ray_samples(cams[v].center, floor.directions[v][pix].astype(np.float64),
                                      floor, height, samples)
            chunks.append((points.reshape(-1, 3), ok.ravel()))
            owners.append(v)
    out = [np.zeros(len(p), bool) for p in pixels]
    if not chunks:
        return out
    uv, depth = _project_all(np.concatenate([c[0] for c in chunks]), cams)  # one call for all views
    x = np.rint(uv[..., 0]).astype(np.int32)
    y = np.rint(uv[..., 1]).astype(np.int32)
    seen = (depth > 0) & (x >= 0) & (x < w) & (y >= 0) & (y < h)  # (C, M)
    hit = flat_solid[np.arange(n)[:, None], np.clip(y, 0, h - 1) * w + np.clip(x, 0, w - 1)]
    start = 0
    for (_, ok), v in zip(chunks, owners, strict=True):
        sl = slice(start, start + len(ok))
        start += len(ok)
        others = np.arange(n) != v
        sn, ht = seen[others, sl], hit[others, sl]
        occupied = ok & ((ht | ~sn).all(axis=0)) & (sn.sum(axis=0) >= need)
        out[v] = occupied.reshape(len(pixels[v]), samples).any(axis=1)
    return out


def _occupied_sparse(pixels: Sequence[np.ndarray], solid: Sequence[np.ndarray],
                     floor: FloorMaps) -> list[np.ndarray]:
    """:func:`occupied_rays` on a quarter of the rays: the pixels of even rows and columns, and
    those with no such pixel among their 8 neighbours (thin structures); every other pixel takes
    the answer "occupied" if a tested neighbour has it."""
    h, w = solid[0].shape
    box = np.ones((3, 3), np.uint8)
    tested = []
    for pix in pixels:
        y, x = np.divmod(pix, w)
        grid = (y % 2 == 0) & (x % 2 == 0)
        img = np.zeros(h * w, np.uint8)
        img[pix[grid]] = 1
        tested.append(grid | (cv2.dilate(img.reshape(h, w), box).ravel()[pix] == 0))
    answers = occupied_rays([p[t] for p, t in zip(pixels, tested, strict=True)], solid, floor)
    out = []
    for pix, t, a in zip(pixels, tested, answers, strict=True):
        img = np.zeros(h * w, np.uint8)
        img[pix[t][a]] = 1
        o = cv2.dilate(img.reshape(h, w), box).ravel()[pix] > 0
        o[t] = a
        out.append(o)
    return out


def confirm_shadows(
    views: Sequence[Classified], floor: FloorMaps, ratio_tolerance: float = 0.06, slack: int = 2
) -> list[Classified]:
    """Each view's classification with the shadow candidates the floor test rejects moved to the
    performer (module docstring). ``views``: one :class:`Classified` per camera of ``floor``;
    ``ratio_tolerance``: how far the lightness ratios of one floor point may differ between views;
    ``slack``: pixels the other views' performer is grown by for :func:`occupied_rays`."""
    disc = cv2.getStructuringElement(cv2.MORPH_RECT, (3, 3))  # one pixel of calibration slack
    darkened = [cv2.dilate(c.shadow.astype(np.uint8), disc).ravel() > 0 for c in views]
    ratios = [c.ratio.ravel() for c in views]
    plain = [cv2.erode(c.unchanged.astype(np.uint8), disc).ravel() > 0 for c in views]
    hidden = [c.foreground.ravel() for c in views]
    rejected = []
    for v, c in enumerate(views):
        idx = np.flatnonzero(c.shadow)
        if not len(idx):
            rejected.append(idx)
            continue
        votes_shadow = np.zeros(len(idx), np.int32)
        votes_plain = np.zeros(len(idx), np.int32)
        for u in range(len(views)):
            if u == v:
                continue
            q = floor.links[v, u, idx]
            ok = q >= 0
            ok[ok] = ~hidden[u][q[ok]]  # the performer hides the floor point there: no vote
            alike = np.abs(ratios[u][q[ok]] - ratios[v].ravel()[idx[ok]]) <= ratio_tolerance
            votes_shadow[ok] += darkened[u][q[ok]] & alike
            votes_plain[ok] += darkened[u][q[ok]] & ~alike  # darkened, but not as this pixel is
            votes_plain[ok] += plain[u][q[ok]]
        flat = ~c.textured.ravel()[idx]
        reject = ~floor.on_floor[v].ravel()[idx] | (votes_plain > votes_shadow) | (flat & (votes_shadow == 0))
        rejected.append(idx[reject])
    if floor.cameras and floor.directions is not None:
        # a rejected candidate on the floor is the performer only if the other views leave room for
        # a body in front of the floor point (a change seen by one view alone, with nothing in
        # front of the floor in the others, is a reflection or a soft shadow's fringe)
        grow = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * slack + 1, 2 * slack + 1))
        solid = []
        for v, (c, r) in enumerate(zip(views, rejected, strict=True)):
            fg = c.foreground.copy().ravel()
            # the other views' rejected candidates count, but not those that only the region test
            # found on the floor (faint, and what is being asked: a reflection beside the feet in
            # one view would otherwise vouch for the same reflection in the next)
            weak = np.zeros(len(r), bool) if c.weak is None else c.weak.ravel()[r]
            fg[r[~(weak & floor.on_floor[v].ravel()[r])]] = True
            solid.append(cv2.dilate(fg.reshape(c.shadow.shape).astype(np.uint8), grow) > 0)
        on = [floor.on_floor[v].ravel()[r] for v, r in enumerate(rejected)]
        occupied = _occupied_sparse([r[o] for r, o in zip(rejected, on, strict=True)], solid, floor)
        for v, (r, o, occ) in enumerate(zip(rejected, on, occupied, strict=True)):
            keep = ~o
            keep[o] = occ
            rejected[v] = r[keep]
    out = []
    for c, r in zip(views, rejected, strict=True):
        if not len(r):
            out.append(c)
            continue
        shadow = c.shadow.copy().ravel()
        fg = c.foreground.copy().ravel()
        shadow[r] = False
        fg[r] = True
        out.append(replace(c, foreground=fg.reshape(c.shadow.shape), shadow=shadow.reshape(c.shadow.shape)))
    return out


def hull_checked_fill(masks: Sequence[np.ndarray], views: Sequence[Classified], floor: FloorMaps,
                      slack: int = 2) -> list[np.ndarray]:
    """The views' cleaned silhouettes without the pixels the clean-up added on the floor where the
    other views leave no room for a body.

    The closing, hole filling and smoothing add pixels that the classification did not find
    performer (:attr:`Classified.foreground`); on the floor such a pixel is the floor seen
    between two legs as often as a gap in a garment. It stays only where the ray is occupied in the
    other views' *cleaned* silhouettes, grown by ``slack`` pixels (:func:`occupied_rays`): a gap
    filled in every view is kept; floor that another view sees clear of the body goes.

    Parameters
    ----------
    masks : per view (H, W) bool cleaned silhouettes.
    views : per view the :class:`Classified` they were cleaned from (after :func:`confirm_shadows`).
    floor : the rig's :class:`FloorMaps` (with cameras and ray directions).

    Returns
    -------
    Per view (H, W) bool, subsets of ``masks``.
    """
    grow = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * slack + 1, 2 * slack + 1))
    solid = [cv2.dilate(np.asarray(m, np.uint8), grow) > 0 for m in masks]
    added = [np.flatnonzero(m & ~c.foreground & floor.on_floor[v])
             for v, (m, c) in enumerate(zip(masks, views, strict=True))]
    occupied = occupied_rays(added, solid, floor)
    out = []
    for m, a, o in zip(masks, added, occupied, strict=True):
        flat = np.array(m, bool).ravel()
        flat[a[~o]] = False
        out.append(flat.reshape(np.shape(m)))
    return out
