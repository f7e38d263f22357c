"""Clothing colours of a synthetic performer: garments per body part, colours drawn from a seed.

Garments follow the skin weights: every vertex belongs to the skeleton joint with its largest weight
and that joint's garment (shirt on the torso and upper arms, trousers on the pelvis and legs, shoes on
the feet, skin on the neck, face, forearms and hands, hair on the top and back of the head). The shirt
carries horizontal stripes and the trousers a faint vertical seam pattern, so that colour likelihoods
and texture blending (#8) have structure to lock on to, not only flat patches.

Garment sets (:data:`GARMENT_SETS`): ``random`` draws the colours from the seed; the low-contrast
sets of :data:`LOW_CONTRAST` (``grey``: light grey-blue clothes on a light grey floor, ``beige``:
beige on a light beige floor, ``dark``: dark on dark) fix the clothes *and* the floor they stand on
(both renderers take the floor from :func:`floor_colours`), so that the benchmark sees performers
whose clothes differ from the floor by little more than shading, the case a darkening-only shadow
rule deletes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.body.mesh import BodyMesh
from pipeline.body.skeleton import BodySkeleton
from pipeline.core.errors import InputError
from pipeline.core.validate import as_rng

GARMENTS = ("skin", "hair", "shirt", "trousers", "shoes")

JOINT_GARMENT = {
    "Hips": "trousers",
    "Spine": "shirt",
    "Spine1": "shirt",
    "LeftShoulder": "shirt",
    "RightShoulder": "shirt",
    "LeftArm": "shirt",
    "RightArm": "shirt",
    "Neck": "skin",
    "Head": "skin",
    "HeadEnd": "skin",
    "LeftForeArm": "skin",
    "RightForeArm": "skin",
    "LeftHand": "skin",
    "RightHand": "skin",
    "LeftHandEnd": "skin",
    "RightHandEnd": "skin",
    "LeftUpLeg": "trousers",
    "RightUpLeg": "trousers",
    "LeftLeg": "trousers",
    "RightLeg": "trousers",
    "LeftFoot": "shoes",
    "RightFoot": "shoes",
    "LeftToeBase": "shoes",
    "RightToeBase": "shoes",
    "LeftToeEnd": "shoes",
    "RightToeEnd": "shoes",
}

SKIN_TONES = np.array([[0.96, 0.80, 0.69], [0.88, 0.67, 0.52], [0.70, 0.50, 0.36], [0.45, 0.31, 0.22]])
HAIR = np.array([[0.10, 0.07, 0.05], [0.35, 0.22, 0.12], [0.75, 0.60, 0.35], [0.20, 0.20, 0.20]])


@dataclass(frozen=True)
class Palette:
    """A fixed low-contrast outfit and the floor under it (display sRGB in [0, 1]).

    Attributes
    ----------
    floor : the two checker tile colours of the floor.
    shirt, trousers, shoes : garment base colours (skin and hair are still drawn from the seed).
    """

    floor: tuple[tuple[float, float, float], tuple[float, float, float]]
    shirt: tuple[float, float, float]
    trousers: tuple[float, float, float]
    shoes: tuple[float, float, float]


LOW_CONTRAST = {
    "grey": Palette(((0.62, 0.62, 0.63), (0.57, 0.57, 0.58)), (0.64, 0.64, 0.66), (0.58, 0.60, 0.65),
                    (0.50, 0.50, 0.52)),
    "beige": Palette(((0.80, 0.72, 0.60), (0.75, 0.68, 0.57)), (0.84, 0.77, 0.66), (0.78, 0.69, 0.56),
                     (0.70, 0.62, 0.50)),
    "dark": Palette(((0.17, 0.17, 0.18), (0.14, 0.14, 0.15)), (0.10, 0.10, 0.12), (0.08, 0.08, 0.09),
                    (0.05, 0.05, 0.05)),
}
GARMENT_SETS = ("random", *LOW_CONTRAST)

# Floor patterns (``SynthConfig.floor``; both renderers): ``checker`` 0.5 m tiles of two colours (the
# default), ``plain`` one colour (the first tile colour; Cycles keeps its soft scuff noise), ``planks``
# staggered boards 0.2 m x 1.2 m, each board a mix of the two colours (Cycles adds seams and grain).
FLOORS = ("checker", "plain", "planks")
# the two colours of each pattern before the room's draws scale them (a garment set's floor replaces them)
FLOOR_BASE = {
    "checker": ((0.58, 0.56, 0.52), (0.40, 0.40, 0.42)),
    "plain": ((0.58, 0.56, 0.52), (0.58, 0.56, 0.52)),
    "planks": ((0.66, 0.50, 0.34), (0.50, 0.36, 0.24)),
}
PLANK = (1.2, 0.2)  # board length (along x) and width, metres


def floor_colours(garments: str) -> np.ndarray | None:
    """(2, 3) floor tile colours a garment set fixes, or None (``random``: the room's own)."""
    check_garments(garments)
    palette = LOW_CONTRAST.get(garments)
    return None if palette is None else np.asarray(palette.floor, dtype=np.float64)


def floor_tiles(floor: str, rng: np.random.Generator, fixed: np.ndarray | None = None) -> np.ndarray:
    """(2, 3) colours of a floor pattern: :data:`FLOOR_BASE` times two draws from ``rng`` (made
    whatever the pattern, so a seed gives the same performer on every floor), or ``fixed`` (a garment
    set's floor, :func:`floor_colours`); ``plain`` uses the first colour twice."""
    check_floor(floor)
    base = np.asarray(FLOOR_BASE[floor], dtype=np.float64)
    tiles = base * rng.uniform(0.9, 1.1, size=(2, 1))
    if fixed is not None:
        tiles = np.array(fixed, dtype=np.float64)
    if floor == "plain":
        tiles[1] = tiles[0]
    return np.clip(tiles, 0.0, 1.0)


def check_floor(floor: str) -> None:
    if floor not in FLOORS:
        raise InputError(f"must be one of {', '.join(FLOORS)}, not {floor!r}", field="floor")


def check_garments(garments: str) -> None:
    if garments not in GARMENT_SETS:
        raise InputError(f"must be one of {', '.join(GARMENT_SETS)}, not {garments!r}", field="garments")


@dataclass(frozen=True)
class Appearance:
    """Colours of one performer.

    Attributes
    ----------
    garment_of_vertex : (V,) int, index into :data:`GARMENTS`.
    vertex_rgb : (V, 3) float64 linear-ish sRGB in [0, 1] (pattern included, before shading).
    garment_rgb : garment name -> base colour (3,).
    """

    garment_of_vertex: np.ndarray
    vertex_rgb: np.ndarray
    garment_rgb: dict[str, tuple[float, float, float]]


def _hsv_to_rgb(h: float, s: float, v: float) -> np.ndarray:
    i = int(h * 6.0) % 6
    f = h * 6.0 - int(h * 6.0)
    p, q, t = v * (1 - s), v * (1 - f * s), v * (1 - (1 - f) * s)
    return np.array([(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)][i])


def garment_labels(mesh: BodyMesh, skeleton: BodySkeleton) -> np.ndarray:
    """(V,) garment index per vertex from the dominant skin weight (and hair on top of the head).

    Parameters
    ----------
    mesh : the rest-pose body mesh (skin weights name the skeleton's joints).
    skeleton : the skeleton in the same rest pose.
    """
    rest_vertices = mesh.vertices
    rows = np.arange(mesh.n_vertices)
    dominant = mesh.skin_indices[rows, np.argmax(mesh.skin_weights, axis=1)]
    dominant_names = np.asarray(mesh.joint_names)[dominant]
    lut = {name: GARMENTS.index(JOINT_GARMENT.get(name, "skin")) for name in set(dominant_names.tolist())}
    lab = np.array([lut[n] for n in dominant_names.tolist()], dtype=np.int64)
    head = skeleton.rest_positions[skeleton.index("Head")]
    top = skeleton.rest_positions[skeleton.index("HeadEnd")]
    on_head = np.isin(dominant_names, ["Head", "HeadEnd"])
    rel = (rest_vertices[:, 2] - head[2]) / max(top[2] - head[2], 1e-6)
    behind = rest_vertices[:, 1] - head[1]  # +Y is behind the person (who faces -Y)
    hair = on_head & ((rel > 0.55) | ((rel > 0.15) & (behind > 0.02)))
    lab[hair] = GARMENTS.index("hair")
    return lab


def make_appearance(
    mesh: BodyMesh, skeleton: BodySkeleton, rng: np.random.Generator | int | None = None,
    garments: str = "random",
) -> Appearance:
    """Clothing colours for a performer; the same seed gives the same colours.

    ``garments``: one of :data:`GARMENT_SETS`; a low-contrast set replaces the drawn shirt, trousers
    and shoes (the seed is drawn from all the same, so skin, hair and what follows stay as they are).
    """
    check_garments(garments)
    rng = as_rng(rng)
    lab = garment_labels(mesh, skeleton)
    rest_vertices = mesh.vertices
    shirt = _hsv_to_rgb(rng.uniform(), rng.uniform(0.45, 0.85), rng.uniform(0.55, 0.9))
    trousers = _hsv_to_rgb(rng.uniform(), rng.uniform(0.2, 0.6), rng.uniform(0.2, 0.45))
    shoes = _hsv_to_rgb(rng.uniform(), rng.uniform(0.0, 0.3), rng.uniform(0.08, 0.3))
    base = {
        "skin": SKIN_TONES[rng.integers(len(SKIN_TONES))],
        "hair": HAIR[rng.integers(len(HAIR))],
        "shirt": shirt,
        "trousers": trousers,
        "shoes": shoes,
    }
    if garments in LOW_CONTRAST:
        palette = LOW_CONTRAST[garments]
        base.update(shirt=np.asarray(palette.shirt), trousers=np.asarray(palette.trousers),
                    shoes=np.asarray(palette.shoes))
    rgb = np.array([base[GARMENTS[g]] for g in lab], dtype=np.float64)
    z = rest_vertices[:, 2]
    stripe = (np.sin(2 * np.pi * z / 0.09) > 0.4) & (lab == GARMENTS.index("shirt"))
    rgb[stripe] = 0.55 * rgb[stripe] + 0.45  # lighter stripes
    on_trousers = lab == GARMENTS.index("trousers")
    seam = (np.abs(np.sin(2 * np.pi * rest_vertices[:, 0] / 0.07)) > 0.92) & on_trousers
    rgb[seam] *= 0.75
    return Appearance(lab, np.clip(rgb, 0, 1), {k: tuple(float(c) for c in v) for k, v in base.items()})


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals of a batch of meshes.

    Parameters
    ----------
    vertices : (N, V, 3) float64.
    faces : (F, 3) int, counter-clockwise seen from outside.

    Returns
    -------
    (N, V, 3) float64 unit normals (zero for unused vertices).
    """
    v = np.asarray(vertices, dtype=np.float64)
    a, b, c = (v[:, faces[:, k]] for k in range(3))
    fn = np.cross(b - a, c - a)  # (N, F, 3), length = 2 * area
    out = np.zeros_like(v)
    for k in range(3):
        np.add.at(out, (slice(None), faces[:, k]), fn)
    return out / np.maximum(np.linalg.norm(out, axis=-1, keepdims=True), 1e-12)
