"""The fast synthetic renderer (``mocap synth --renderer raster``): a simple room and the performer.

Everything goes through the project's own z-buffer rasteriser (pipeline/render/): a floor
(checkered tiles by default, or plain, or boards: ``SynthConfig.floor``) and four walls (the clean
plate), then the skinned body with per-vertex clothing colours, Lambert shading from one key light
plus ambient, composited over the plate, plus Gaussian sensor noise and a small per-camera gain
(white balance) difference. Optionally a hard cast shadow of the key light on the floor
(``shadows``: the body flattened onto z = 0 along the light and darkened into the plate; no soft
edges, no self-shadowing). No motion blur: this renderer is for fast tests; ``--renderer cycles``
is the realistic one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.camera.model import Camera
from pipeline.core.validate import as_rng
from pipeline.render.raster import render_colour, render_silhouette, render_visibility
from pipeline.render.scene import project_vertices
from pipeline.synth.appearance import PLANK, floor_tiles, vertex_normals

KEY_LIGHT = np.array([0.35, -0.55, 0.76])  # towards the light: above, in front, to the left
AMBIENT = 0.45
SHADOW_FACTOR = AMBIENT + 0.15  # the floor in the key light's shadow: ambient plus some bounce


def cast_shadow_masks(vertices: np.ndarray, faces: np.ndarray, cameras: Sequence[Camera]) -> np.ndarray:
    """(C, H, W) bool: where the body's shadow from the (distant) key light falls on the floor z = 0.

    Each vertex ``v`` slides along the light direction ``l`` to the floor, ``v - (v_z / l_z) l``; the
    flattened body's silhouette in each camera is its shadow there.
    """
    light = KEY_LIGHT / np.linalg.norm(KEY_LIGHT)
    v = np.asarray(vertices, dtype=np.float64)
    flat = v - (np.maximum(v[:, 2], 0.0) / light[2])[:, None] * light[None]
    return render_silhouette(project_vertices(flat, cameras), faces, cameras[0].size) > 0


@dataclass(frozen=True)
class Room:
    """Static scene geometry: vertices (V, 3), faces (F, 3), per-corner colours (F, 3, 3) in [0, 1]."""

    vertices: np.ndarray
    faces: np.ndarray
    corner_rgb: np.ndarray


def _grid(origin, du, dv, nu, nv):
    """Vertices and faces of an nu x nv grid of quads spanning origin + [0, nu] du + [0, nv] dv."""
    u, v = np.meshgrid(np.arange(nu + 1), np.arange(nv + 1), indexing="ij")
    verts = origin + u[..., None] * du + v[..., None] * dv
    idx = np.arange((nu + 1) * (nv + 1)).reshape(nu + 1, nv + 1)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    cell = np.concatenate([(u[:-1, :-1] + v[:-1, :-1]).reshape(-1)] * 2)
    return verts.reshape(-1, 3), faces, cell


def _planks(half: float, floor_a: np.ndarray, floor_b: np.ndarray):
    """Floor of staggered boards (:data:`PLANK`): a grid of 0.1 m x board-width cells, every board one
    mix of the two colours, every cell a slight grain (a fixed pattern, not drawn from the room's rng)."""
    length, width = PLANK
    cell = 0.1
    nu, nv = int(round(2 * half / cell)), int(round(2 * half / width))
    v, f, _ = _grid(np.array([-half, -half, 0.0]), np.array([cell, 0, 0]), np.array([0, width, 0]), nu, nv)
    iu, iv = (a.reshape(-1) for a in np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij"))
    pattern = np.random.default_rng(20240)
    stagger = pattern.uniform(0.0, length, size=nv)
    board = np.floor(((iu + 0.5) * cell + stagger[iv]) / length).astype(np.int64)
    mix = pattern.uniform(0.0, 1.0, size=(nv, int(board.max()) + 1))[iv, board]
    grain = pattern.uniform(0.96, 1.04, size=len(iu))
    col = (floor_a[None] * (1.0 - mix[:, None]) + floor_b[None] * mix[:, None]) * grain[:, None]
    return v, f, np.concatenate([col, col])


def make_room(rng: np.random.Generator | int | None = None, half: float = 7.0, height: float = 3.0,
              floor: np.ndarray | None = None, pattern: str = "checker") -> Room:
    """A square room of side ``2 * half`` metres: a floor, four walls of different tints.

    ``floor``: (2, 3) colours instead of the drawn ones (the draws are made all the same);
    ``pattern``: one of :data:`pipeline.synth.appearance.FLOORS` (default the checkered 0.5 m tiles).
    """
    rng = as_rng(rng)
    tile = 0.5
    n = int(round(2 * half / tile))
    parts_v, parts_f, parts_c = [], [], []
    offset = 0
    floor_a, floor_b = floor_tiles(pattern, rng, floor)
    if pattern == "planks":
        v, f, col = _planks(half, floor_a, floor_b)
    else:
        origin = np.array([-half, -half, 0.0])
        v, f, cell = _grid(origin, np.array([tile, 0, 0]), np.array([0, tile, 0]), n, n)
        col = np.where((cell % 2 == 0)[:, None], floor_a, floor_b)
    parts_v.append(v), parts_f.append(f), parts_c.append(col)
    offset += len(v)
    nh = int(round(height / tile))
    walls = [  # origin, du, dv: du along the wall, dv up; oriented to face the room centre
        (np.array([-half, half, 0.0]), np.array([tile, 0, 0]), np.array([0, 0, tile])),
        (np.array([half, -half, 0.0]), np.array([0, tile, 0]), np.array([0, 0, tile])),
        (np.array([half, -half, 0.0]), np.array([-tile, 0, 0]), np.array([0, 0, tile])),
        (np.array([-half, half, 0.0]), np.array([0, -tile, 0]), np.array([0, 0, tile])),
    ]
    for k, (o, du, dv) in enumerate(walls):
        v, f, cell = _grid(o, du, dv, n, nh)
        base = np.array([0.75, 0.72, 0.66]) * (0.85 + 0.05 * k) * rng.uniform(0.92, 1.05, size=3)
        stripe = ((cell // 3) % 2 == 0)[:, None]
        col = np.where(stripe, base, base * 0.9)
        parts_v.append(v), parts_f.append(f + offset), parts_c.append(col)
        offset += len(v)
    faces = np.concatenate(parts_f).astype(np.int32)
    corner = np.repeat(np.concatenate(parts_c)[:, None, :], 3, axis=1)
    return Room(np.concatenate(parts_v), faces, np.clip(corner, 0, 1))


def render_plates(room: Room, cameras: Sequence[Camera]) -> np.ndarray:
    """Clean plates: the empty room seen by every camera, (C, H, W, 3) float32 in [0, 1].

    All cameras must share one image size (the synthetic rig does).
    """
    screen = project_vertices(room.vertices, cameras)  # (C, V, 3)
    size = cameras[0].size
    return render_colour(screen, room.faces, size, room.corner_rgb, background=0.8)


def shade(vertices: np.ndarray, faces: np.ndarray, vertex_rgb: np.ndarray) -> np.ndarray:
    """Lambert-shaded per-vertex colours of posed meshes.

    Parameters
    ----------
    vertices : (N, V, 3) posed vertices.
    faces : (F, 3).
    vertex_rgb : (V, 3) albedo in [0, 1].

    Returns
    -------
    (N, V, 3) float64 shaded colours.
    """
    normals = vertex_normals(vertices, faces)
    light = KEY_LIGHT / np.linalg.norm(KEY_LIGHT)
    lambert = np.clip(normals @ light, 0.0, 1.0)
    return vertex_rgb[None] * (AMBIENT + (1.0 - AMBIENT) * lambert)[..., None]


def render_performer(
    vertices: np.ndarray,
    faces: np.ndarray,
    vertex_rgb: np.ndarray,
    cameras: Sequence[Camera],
    plates: np.ndarray,
    rng: np.random.Generator | int | None = None,
    *,
    noise: float = 2.0 / 255.0,
    gains: np.ndarray | None = None,
    shadows: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Images and true silhouettes of one posed body from every camera.

    Parameters
    ----------
    vertices : (V, 3) posed body vertices, metres.
    faces : (F, 3) body triangles.
    vertex_rgb : (V, 3) clothing albedo.
    cameras : the rig (one image size).
    plates : (C, H, W, 3) clean plates from :func:`render_plates`.
    rng : sensor noise.
    noise : standard deviation of the Gaussian sensor noise, in [0, 1] units.
    gains : (C, 3) per-camera colour gains (white balance); ``None`` for 1.
    shadows : darken the plate by :data:`SHADOW_FACTOR` where the body's key-light shadow falls on
        the floor (:func:`cast_shadow_masks`).

    Returns
    -------
    images : (C, H, W, 3) uint8 RGB.
    masks : (C, H, W) uint8, 1 where the performer is visible.
    """
    rng = as_rng(rng)
    shaded = shade(vertices[None], faces, vertex_rgb)[0]
    screen = project_vertices(vertices, cameras)  # (C, V, 3)
    size = cameras[0].size
    face_ids, _ = render_visibility(screen, faces, size, depth=False)
    body = render_colour(screen, faces, size, shaded, background=0.0)
    mask = (face_ids >= 0).astype(np.uint8)
    if shadows:
        shade_mask = cast_shadow_masks(vertices, faces, cameras)
        plates = np.where(shade_mask[..., None], plates * SHADOW_FACTOR, plates)
    img = np.where(mask[..., None] > 0, body, plates)
    if gains is not None:
        img = img * np.asarray(gains, dtype=np.float32)[:, None, None, :]
    img = img + rng.normal(0.0, noise, size=img.shape).astype(np.float32)
    return np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8), mask
