"""Synthetic observations with known answers, for tests, sweeps and the likelihood bench.

:func:`observe` renders a :class:`~pipeline.render.scene.Scene` at a known pose over a
textured background and returns the :class:`~pipeline.observe.observations.FrameObservations` of
that frame (silhouettes exact, Lab images and backgrounds). :func:`ring_cameras` places ``Vw``
cameras on a circle looking at a point. :func:`ellipsoid_mesh` and :func:`rigid_body` give a small
closed mesh moved by a 6-DOF pose, for tests that do not need the articulated body.
"""

from __future__ import annotations

import numpy as np

from pipeline.body.primitives import capsule_body
from pipeline.body.skeleton import load_skeleton
from pipeline.body.skinning import skin_mesh
from pipeline.camera.model import Camera
from pipeline.core.rotations import euler_to_matrix
from pipeline.core.validate import as_rng
from pipeline.observe.colour import rgb_to_lab
from pipeline.observe.observations import FrameObservations
from pipeline.render.scene import Scene


def ring_cameras(n: int = 4, size: tuple[int, int] = (160, 120), radius: float = 4.0, height: float = 1.2,
                 target: tuple[float, float, float] = (0.0, 0.0, 1.0), fov: float = 50.0) -> list:
    """``n`` distortion-free cameras on a horizontal circle, looking at ``target`` (metres)."""
    cams = []
    for i in range(n):
        a = 2 * np.pi * i / n + 0.3
        eye = (radius * np.cos(a), radius * np.sin(a), height)
        cams.append(Camera.look_at(eye, target, fov=fov, size=size, name=f"cam_{i}"))
    return cams


def ellipsoid_mesh(radii: tuple[float, float, float] = (0.25, 0.15, 0.5), n_lat: int = 12,
                   n_lon: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """A closed UV ellipsoid: vertices ``(V, 3)`` (metres, centred at 0) and faces ``(F, 3)`` CCW outside."""
    verts = [(0.0, 0.0, radii[2])]
    for i in range(1, n_lat):
        th = np.pi * i / n_lat
        for j in range(n_lon):
            ph = 2 * np.pi * j / n_lon
            verts.append((radii[0] * np.sin(th) * np.cos(ph), radii[1] * np.sin(th) * np.sin(ph),
                          radii[2] * np.cos(th)))
    verts.append((0.0, 0.0, -radii[2]))
    v = np.array(verts)
    faces = []
    ring = lambda i, j: 1 + (i - 1) * n_lon + (j % n_lon)  # noqa: E731
    for j in range(n_lon):
        faces.append((0, ring(1, j), ring(1, j + 1)))
    for i in range(1, n_lat - 1):
        for j in range(n_lon):
            a, b, c, d = ring(i, j), ring(i, j + 1), ring(i + 1, j), ring(i + 1, j + 1)
            faces += [(a, c, d), (a, d, b)]
    last = len(v) - 1
    for j in range(n_lon):
        faces.append((last, ring(n_lat - 1, j + 1), ring(n_lat - 1, j)))
    f = np.array(faces, dtype=np.int32)
    # orient counter-clockwise seen from outside: normal along the centroid direction
    tri = v[f]
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    flip = np.einsum("ij,ij->i", nrm, tri.mean(1)) < 0
    f[flip] = f[flip][:, ::-1]
    return v, f


def rigid_body(vertices: np.ndarray, centre: tuple[float, float, float] = (0.0, 0.0, 1.0)):
    """Callable ``(N, >=6) poses -> (N, V, 3)``: translation ``pose[0:3]`` (m), ZXY Euler ``pose[3:6]``."""
    v0 = np.asarray(vertices, dtype=np.float64)
    c = np.asarray(centre, dtype=np.float64)

    def vertices_of(poses: np.ndarray) -> np.ndarray:
        p = np.atleast_2d(np.asarray(poses, dtype=np.float64))
        r = euler_to_matrix(p[:, 3:6], order="ZXY")
        return np.einsum("nij,vj->nvi", r, v0) + (c + p[:, :3])[:, None, :]

    return vertices_of


def vertex_colours_lab(vertices: np.ndarray, rng: np.random.Generator | int | None = 0) -> np.ndarray:
    """Smoothly varying per-vertex colours in Lab ``(V, 3)`` (a clothing-like pattern with a hue split)."""
    v = np.asarray(vertices, dtype=np.float64)
    g = as_rng(rng)
    z = (v[:, 2] - v[:, 2].min()) / max(np.ptp(v[:, 2]), 1e-9)
    rgb = np.stack([0.2 + 0.6 * z, 0.3 + 0.3 * (v[:, 0] > v[:, 0].mean()), 0.8 - 0.6 * z], 1)
    rgb = np.clip(rgb + 0.03 * g.standard_normal(rgb.shape), 0, 1)
    return rgb_to_lab(rgb, np.float64)


def background_lab(size: tuple[int, int], n_views: int,
                   rng: np.random.Generator | int | None = 0) -> np.ndarray:
    """Textured, smoothly varying backgrounds ``(Vw, H, W, 3)`` float32 Lab (grey-green walls and noise)."""
    w, h = size
    g = as_rng(rng)
    yy, xx = np.mgrid[:h, :w] / max(h, w)
    out = []
    for v in range(n_views):
        rgb = np.stack([0.45 + 0.15 * np.sin(6 * xx + v), 0.5 + 0.1 * np.cos(5 * yy + 2 * v),
                        0.4 + 0.1 * np.sin(3 * (xx + yy))], -1)
        rgb = np.clip(rgb + 0.02 * g.standard_normal(rgb.shape), 0, 1)
        out.append(rgb_to_lab(rgb))
    return np.stack(out).astype(np.float32)


def observe(scene: Scene, pose: np.ndarray, backgrounds: np.ndarray | None = None,
            noise: float = 0.0, rng: np.random.Generator | int | None = 0) -> FrameObservations:
    """Observations of ``scene`` at ``pose``: exact silhouettes, model over ``backgrounds`` (+ noise), Lab."""
    g = as_rng(rng)
    screen = scene.screen(np.atleast_2d(pose))
    masks = scene.silhouettes(screen)[0]
    if scene.colours is None:
        return FrameObservations(masks=masks)
    bg = background_lab(scene.size, scene.n_views, g) if backgrounds is None else backgrounds
    img, cov = scene.colour_images(screen)
    lab = np.where(cov[0][..., None], img[0], bg)
    if noise:
        lab = lab + noise * g.standard_normal(lab.shape)
    return FrameObservations(masks=masks, lab=lab.astype(np.float32), background_lab=bg)


#: sRGB colour per capsule-body part group: shirt, skin, trousers, shoes.
_PART_RGB = {
    "pelvis": (0.25, 0.25, 0.45), "abdomen": (0.2, 0.35, 0.7), "chest": (0.2, 0.35, 0.7),
    "l_shoulder": (0.2, 0.35, 0.7), "r_shoulder": (0.2, 0.35, 0.7),
    "l_upper_arm": (0.25, 0.45, 0.8), "r_upper_arm": (0.15, 0.3, 0.65),
    "neck": (0.85, 0.65, 0.5), "head": (0.8, 0.6, 0.45), "l_forearm": (0.85, 0.65, 0.5),
    "r_forearm": (0.8, 0.6, 0.48), "l_hand": (0.85, 0.65, 0.5), "r_hand": (0.8, 0.6, 0.48),
    "l_thigh": (0.3, 0.3, 0.35), "r_thigh": (0.35, 0.3, 0.3), "l_calf": (0.3, 0.3, 0.35),
    "r_calf": (0.35, 0.3, 0.3), "l_foot": (0.1, 0.1, 0.1), "r_foot": (0.12, 0.1, 0.1),
}

#: A pose of the capsule body with every DOF away from its rest value (radians, metres).
CAPSULE_TRUE_POSE = np.array([
    0.03, -0.02, 0.0, 0.4, 0.05, -0.05,  # root translation, yaw / pitch / roll
    0.15, 0.1, 0.2,  # neck
    0.5, 0.3, 0.2, 0.6,  # left shoulder, elbow
    0.5, -0.2, -0.2, 0.5,  # right shoulder, elbow
    0.3, 0.1, 0.1, 0.4,  # left hip, knee
    -0.2, 0.1, -0.1, 0.3,  # right hip, knee
])


def capsule_scene(size: tuple[int, int] = (160, 120), n_views: int = 4, cull_backfaces: bool = False):
    """The articulated capsule body (``pipeline.body.primitives``, ~2.7k triangles) seen by ``n_views``.

    Returns ``(scene, true_pose (25,))``; vertices come from FK + linear blend skinning. Raises
    ImportError if the body modules are not available.
    """
    skeleton = load_skeleton()
    mesh = capsule_body(skeleton)
    rgb = np.array([_PART_RGB.get(mesh.part_names[p], (0.5, 0.5, 0.5)) for p in mesh.vertex_parts])
    z = mesh.vertices[:, 2] / max(float(mesh.vertices[:, 2].max()), 1e-9)
    rgb = np.clip(rgb * (0.85 + 0.3 * z[:, None]), 0, 1)  # a gentle top-lit shading

    def vertices_of(poses: np.ndarray) -> np.ndarray:
        return skin_mesh(mesh, np.atleast_2d(poses), skeleton)

    cams = ring_cameras(n_views, size, radius=4.5, height=1.3, target=(0.0, 0.0, 0.9), fov=32.0)
    scene = Scene(vertices_of, cams, mesh.faces, rgb_to_lab(rgb, np.float64), cull_backfaces=cull_backfaces)
    return scene, CAPSULE_TRUE_POSE.copy()
