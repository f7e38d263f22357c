"""Blender side of ``mocap synth --renderer cycles``: a room, lights and the performer, rendered by Cycles.

Run with bpy as a module (what :mod:`pipeline.synth.cycles_render` does)::

    python -m blender_addon.synth_cycles JOB.npz OUT_FOLDER

``JOB.npz`` holds everything the scene needs as plain arrays (no pipeline objects cross the process
boundary), all in the DESIGN.md world frame (metres, Z up) and OpenCV camera convention:

- ``cam_names`` (C,), ``K`` (C, 3, 3), ``R`` (C, 3, 3), ``t`` (C, 3), ``size`` (2,) width, height;
- ``floor_rgb`` (2, 3) the two floor colours, ``floor_pattern`` ``checker`` (default), ``plain``
  or ``planks`` (pipeline.synth.appearance.FLOORS), ``wall_rgb`` (4, 3) wall tints, ``room`` (2,) half
  side and height, metres;
- ``faces`` (Fb, 3) body triangles, ``vertex_rgb`` (V, 3) garment albedo (display sRGB in [0, 1], as
  the raster renderer uses it), ``vertices`` (F, V, 3) the posed body per frame (float32);
- ``samples``, ``denoise`` (0/1), ``seed``, ``threads`` (0 = all), ``plates`` (0/1) and
  ``alpha_frames`` (list of frame numbers that also get a coverage pass).

Writes ``OUT/background/<cam>.png`` (clean plates, the room without the performer),
``OUT/<cam>/<frame:06d>.png`` (RGB) and, for ``alpha_frames``, ``OUT/alpha/<cam>/<frame:06d>.png``
(the performer's coverage: the room hidden, a transparent film, one sample per pixel at the pixel
centre, so it is comparable with a z-buffer mask), and ``OUT/timing.json`` (seconds per beauty
image). Progress goes to stdout as ``MOCAP_PROGRESS done total`` lines.

The scene: a closed room (a checkered, plain or boarded floor with a noise-modulated texture,
brick-textured walls, a ceiling) lit by three area lights (key, fill, rim); the body is one
smooth-shaded mesh with its per-vertex albedo as a colour attribute feeding a Principled BSDF with a
high roughness and some sheen (cloth). Cameras reproduce the OpenCV intrinsics exactly through
:func:`blender_addon.adapters.blender_camera_params` (horizontal sensor fit, principal point as lens
shift). The view transform is "Standard", so the PNGs are display sRGB like the raster renderer's.

Differential rendering is the default when the job has plates and denoising (``differential`` 0 in
the job turns it off). Path tracing the whole room at ``samples`` for every image is where the time went
(~0.8 CPU-s per sample per 640x480 image on this machine, ~75 % of it at the first hit, so fewer
bounces or cheaper shaders buy little). The room is static, so each image is instead assembled from

- ``P_hq``: the clean plate, rendered once per camera at ``PLATE_SAMPLE_FACTOR x samples`` with the
  high-quality denoiser (also written as ``background/<cam>.png``);
- ``P_lo`` and ``R_lo``: the room without and with the performer at ``PAIR_SAMPLES`` per pixel and
  ``PAIR_PERCENT`` % of the resolution, same seed, so their noise is correlated and ``R_lo / P_lo``
  is the performer's effect on the room (shadows, occlusion, light bounced off the body) with little
  of the room's own noise and none of its texture (``P_lo`` once per camera, ``R_lo`` per image);
- ``C``: a border render of the performer's bounding box (projected vertices plus ``CROP_MARGIN``
  pixels) at ``samples`` with the light tree and the high-quality denoiser, which is where the
  sample budget matters (silhouette edges, face, hands, cloth).

``image = w C + (1 - w) P_hq up(R_lo / P_lo)`` in linear light, ``up`` bilinear to full resolution,
``w`` 1 inside the crop and ramping to 0 over its outer ``CROP_RAMP`` pixels. This is differential
rendering (Debevec, SIGGRAPH 1998: a rendered object's effect on a scene added to a picture of it)
with the picture replaced by the high-sample plate and the effect taken as a ratio, so that it can
be computed at low resolution (for diffuse surfaces the ratio is the change of irradiance, smooth
outside the crop, while the texture comes from the plate). Every term is a Cycles render of the same
scene. On the walk session (640x480, 6 samples) the images are closer to a 128-sample reference than
the direct 6-sample renders and cost ~5x less CPU per image (benchmarks/sessions/README.md). The
world is black: the room is closed, so the world light was never seen and only took light samples.
Intermediate renders are 16-bit PNGs in ``OUT/.work``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import bpy
import cv2
import numpy as np
from mathutils import Matrix

from blender_addon.adapters import blender_camera_params, camera_world_matrix

TILE = 0.5  # floor tile side, metres (as the raster room)
PLANK = (1.2, 0.2)  # floor board length (along x) and width, metres (pipeline.synth.appearance.PLANK)
LIGHTS = (  # name, location (x, y, z fraction of the room height), size m, power W, colour
    ("Key", (2.2, -3.0, 0.93), 3.0, 420.0, (1.0, 0.96, 0.9)),
    ("Fill", (-3.2, -1.0, 0.93), 3.0, 220.0, (0.9, 0.95, 1.0)),
    ("Rim", (0.5, 3.5, 0.93), 2.0, 260.0, (1.0, 1.0, 1.0)),
)
PAIR_SAMPLES = 2  # samples of R_lo / P_lo, the pair that carries the performer's effect on the room
PAIR_PERCENT = 50  # their resolution, percent (the ratio is smooth outside the crop)
RATIO_MAX = 2.0  # R_lo / P_lo is clipped to [0, RATIO_MAX] (a body pixel's ratio means nothing)
PLATE_SAMPLE_FACTOR = 2  # the clean plates get this many times ``samples`` (once per camera)
CROP_MARGIN = 16  # pixels around the performer's projected bounding box rendered at ``samples``
CROP_RAMP = 8  # pixels over which the crop fades into the differential image (< CROP_MARGIN)


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """Display sRGB in [0, 1] to linear (the IEC 61966-2-1 curve); Blender's colours are linear."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c: np.ndarray) -> np.ndarray:
    """Linear to display sRGB in [0, 1], the inverse of :func:`srgb_to_linear` (values clipped)."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, c * 12.92, 1.055 * c ** (1.0 / 2.4) - 0.055)


# ------------------------------------------------------------------ scene


def _material(name: str) -> tuple[bpy.types.Material, bpy.types.NodeTree, bpy.types.Node]:
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    tree = mat.node_tree
    bsdf = next(n for n in tree.nodes if n.type == "BSDF_PRINCIPLED")
    return mat, tree, bsdf


def _object_coords(tree: bpy.types.NodeTree) -> bpy.types.NodeSocket:
    return tree.nodes.new("ShaderNodeTexCoord").outputs["Object"]


def _planks(tree: bpy.types.NodeTree, rgb: np.ndarray, coords: bpy.types.NodeSocket) -> bpy.types.NodeSocket:
    """Staggered boards (``PLANK``) of colours between the two, dark seams, and a grain along them."""
    brick = tree.nodes.new("ShaderNodeTexBrick")
    brick.offset, brick.offset_frequency = 0.37, 1
    a, b = srgb_to_linear(rgb[0]), srgb_to_linear(rgb[1])
    brick.inputs["Color1"].default_value = (*a, 1.0)
    brick.inputs["Color2"].default_value = (*b, 1.0)
    brick.inputs["Mortar"].default_value = (*(0.45 * b), 1.0)
    brick.inputs["Scale"].default_value = 1.0  # object units: the sizes below are metres
    brick.inputs["Brick Width"].default_value = PLANK[0]
    brick.inputs["Row Height"].default_value = PLANK[1]
    brick.inputs["Mortar Size"].default_value = 0.004
    brick.inputs["Bias"].default_value = 0.0
    grain = tree.nodes.new("ShaderNodeTexWave")
    grain.wave_type, grain.bands_direction = "BANDS", "Y"  # bands across y: lines along the boards
    grain.inputs["Scale"].default_value = 6.0
    grain.inputs["Distortion"].default_value = 4.0
    grain.inputs["Detail"].default_value = 3.0
    mix = tree.nodes.new("ShaderNodeMix")
    mix.data_type, mix.blend_type = "RGBA", "MULTIPLY"
    mix.inputs["Factor"].default_value = 0.2
    tree.links.new(coords, brick.inputs["Vector"])
    tree.links.new(coords, grain.inputs["Vector"])
    tree.links.new(brick.outputs["Color"], mix.inputs["A"])
    tree.links.new(grain.outputs["Color"], mix.inputs["B"])
    return mix.outputs["Result"]


def floor_material(rgb: np.ndarray, pattern: str = "checker") -> bpy.types.Material:
    """The floor: checkered tiles of ``TILE`` metres (``plain``: both colours the same, so one colour;
    ``planks``: boards), each colour modulated by a soft noise (scuffs, grain)."""
    mat, tree, bsdf = _material("MocapFloor")
    coords = _object_coords(tree)
    if pattern == "planks":
        base = _planks(tree, rgb, coords)
    else:
        checker = tree.nodes.new("ShaderNodeTexChecker")
        checker.inputs["Scale"].default_value = 1.0 / TILE  # cells of 1 / Scale object units (metres)
        checker.inputs["Color1"].default_value = (*srgb_to_linear(rgb[0]), 1.0)
        checker.inputs["Color2"].default_value = (*srgb_to_linear(rgb[1]), 1.0)
        tree.links.new(coords, checker.inputs["Vector"])
        base = checker.outputs["Color"]
    noise = tree.nodes.new("ShaderNodeTexNoise")
    noise.inputs["Scale"].default_value = 3.0
    noise.inputs["Detail"].default_value = 6.0
    mix = tree.nodes.new("ShaderNodeMix")
    mix.data_type = "RGBA"
    mix.blend_type = "MULTIPLY"
    mix.inputs["Factor"].default_value = 0.35
    tree.links.new(coords, noise.inputs["Vector"])
    tree.links.new(base, mix.inputs["A"])
    tree.links.new(noise.outputs["Color"], mix.inputs["B"])
    tree.links.new(mix.outputs["Result"], bsdf.inputs["Base Color"])
    bsdf.inputs["Roughness"].default_value = 0.45
    return mat


def wall_material(rgb: np.ndarray, k: int) -> bpy.types.Material:
    """Painted brick: the wall tint with darker mortar and per-brick variation."""
    mat, tree, bsdf = _material(f"MocapWall{k}")
    brick = tree.nodes.new("ShaderNodeTexBrick")
    base = srgb_to_linear(rgb)
    brick.inputs["Color1"].default_value = (*base, 1.0)
    brick.inputs["Color2"].default_value = (*(base * 0.82), 1.0)
    brick.inputs["Mortar"].default_value = (*(base * 0.55), 1.0)
    brick.inputs["Scale"].default_value = 1.6
    brick.inputs["Mortar Size"].default_value = 0.015
    uv = tree.nodes.new("ShaderNodeUVMap")  # the walls' UVs are metres along the wall and up
    tree.links.new(uv.outputs["UV"], brick.inputs["Vector"])
    tree.links.new(brick.outputs["Color"], bsdf.inputs["Base Color"])
    bsdf.inputs["Roughness"].default_value = 0.85
    return mat


def body_material() -> bpy.types.Material:
    """Cloth: the per-vertex albedo (attribute ``albedo``), rough, with sheen and a fine weave bump."""
    mat, tree, bsdf = _material("MocapBody")
    attr = tree.nodes.new("ShaderNodeAttribute")
    attr.attribute_name = "albedo"
    tree.links.new(attr.outputs["Color"], bsdf.inputs["Base Color"])
    bsdf.inputs["Roughness"].default_value = 0.8
    bsdf.inputs["Sheen Weight"].default_value = 0.4
    bsdf.inputs["Sheen Roughness"].default_value = 0.5
    weave = tree.nodes.new("ShaderNodeTexWave")
    weave.inputs["Scale"].default_value = 120.0
    bump = tree.nodes.new("ShaderNodeBump")
    bump.inputs["Strength"].default_value = 0.08
    tree.links.new(_object_coords(tree), weave.inputs["Vector"])
    tree.links.new(weave.outputs["Fac"], bump.inputs["Height"])
    tree.links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
    return mat


def _quad(name: str, corners: Sequence[Sequence[float]], mat: bpy.types.Material) -> bpy.types.Object:
    """A one-quad mesh with UVs in metres: u along its first edge, v along its last (corner 0 -> 3)."""
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([tuple(c) for c in corners], [], [(0, 1, 2, 3)])
    c = np.asarray(corners, dtype=np.float64)
    du, dv = c[1] - c[0], c[3] - c[0]
    lu, lv = np.linalg.norm(du), np.linalg.norm(dv)
    uvs = [((p - c[0]) @ du / lu, (p - c[0]) @ dv / lv) for p in c]
    mesh.uv_layers.new(name="UVMap").data.foreach_set("uv", np.asarray(uvs, dtype=np.float32).ravel())
    mesh.materials.append(mat)
    ob = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def build_room(half: float, height: float, floor_rgb: np.ndarray, wall_rgb: np.ndarray,
               floor_pattern: str = "checker") -> list:
    """Floor, four walls and a ceiling of a square room of side ``2 half`` centred on the origin."""
    h, z = half, height
    floor = floor_material(floor_rgb, floor_pattern)
    obs = [_quad("Floor", [(-h, -h, 0), (h, -h, 0), (h, h, 0), (-h, h, 0)], floor)]
    walls = [
        [(-h, h, 0), (h, h, 0), (h, h, z), (-h, h, z)],
        [(h, -h, 0), (h, h, 0), (h, h, z), (h, -h, z)],
        [(-h, -h, 0), (h, -h, 0), (h, -h, z), (-h, -h, z)],
        [(-h, -h, 0), (-h, h, 0), (-h, h, z), (-h, -h, z)],
    ]
    for k, corners in enumerate(walls):
        obs.append(_quad(f"Wall{k}", corners, wall_material(wall_rgb[k], k)))
    ceiling, _, bsdf = _material("MocapCeiling")
    bsdf.inputs["Base Color"].default_value = (0.8, 0.8, 0.8, 1.0)
    obs.append(_quad("Ceiling", [(-h, -h, z), (h, -h, z), (h, h, z), (-h, h, z)], ceiling))
    return obs


def build_lights(height: float) -> list:
    out = []
    for name, (x, y, zf), size, power, colour in LIGHTS:
        data = bpy.data.lights.new(name, "AREA")
        data.size, data.energy, data.color = size, power, colour
        ob = bpy.data.objects.new(name, data)
        ob.location = (x, y, zf * height)  # area lights shine down their local -Z
        bpy.context.scene.collection.objects.link(ob)
        out.append(ob)
    return out


def build_body(faces: np.ndarray, vertices: np.ndarray, vertex_rgb: np.ndarray) -> bpy.types.Object:
    mesh = bpy.data.meshes.new("Performer")
    mesh.vertices.add(len(vertices))
    mesh.vertices.foreach_set("co", np.asarray(vertices, dtype=np.float32).ravel())
    n = len(faces)
    mesh.loops.add(3 * n)
    mesh.loops.foreach_set("vertex_index", np.asarray(faces, dtype=np.int32).ravel())
    mesh.polygons.add(n)
    mesh.polygons.foreach_set("loop_start", np.arange(0, 3 * n, 3, dtype=np.int32))
    mesh.update()
    mesh.validate()
    rgba = np.ones((len(vertices), 4), dtype=np.float32)
    rgba[:, :3] = srgb_to_linear(vertex_rgb)
    attr = mesh.color_attributes.new("albedo", "FLOAT_COLOR", "POINT")
    attr.data.foreach_set("color", rgba.ravel())
    mesh.shade_smooth()
    mesh.materials.append(body_material())
    ob = bpy.data.objects.new("Performer", mesh)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def build_cameras(names, K, R, t, size) -> list:
    out = []
    for i, name in enumerate(names):
        params = blender_camera_params(K[i], size)
        data = bpy.data.cameras.new(str(name))
        data.sensor_fit = "HORIZONTAL"
        data.sensor_width = params["sensor_width"]
        data.lens = params["lens"]
        data.shift_x, data.shift_y = params["shift_x"], params["shift_y"]
        data.clip_start, data.clip_end = 0.05, 100.0
        ob = bpy.data.objects.new(str(name), data)
        ob.matrix_world = Matrix(camera_world_matrix(R[i], t[i]).tolist())
        ob["pixel_aspect"] = (params["pixel_aspect_x"], params["pixel_aspect_y"])
        bpy.context.scene.collection.objects.link(ob)
        out.append(ob)
    return out


def setup_render(scene: bpy.types.Scene, size, samples: int, denoise: bool, seed: int, threads: int) -> None:
    scene.render.engine = "CYCLES"
    cy = scene.cycles
    cy.device = "CPU"
    cy.samples = int(samples)
    cy.use_adaptive_sampling = False  # the same work for every image: comparable timings
    cy.seed = int(seed)
    cy.max_bounces, cy.diffuse_bounces, cy.glossy_bounces = 2, 2, 1
    cy.transmission_bounces, cy.volume_bounces, cy.transparent_max_bounces = 0, 0, 2
    cy.sample_clamp_indirect = 4.0  # no fireflies at low sample counts
    cy.caustics_reflective = cy.caustics_refractive = False
    cy.use_denoising = bool(denoise)
    if denoise:
        cy.denoiser = "OPENIMAGEDENOISE"
        cy.denoising_quality = "FAST"  # direct renders; the differential path sets it per render
        cy.denoising_input_passes = "RGB_ALBEDO_NORMAL"
        cy.denoising_prefilter = "FAST"
    scene.render.resolution_x, scene.render.resolution_y = int(size[0]), int(size[1])
    scene.render.resolution_percentage = 100
    scene.render.use_persistent_data = True  # keep the BVH / shaders between renders
    if threads > 0:
        scene.render.threads_mode, scene.render.threads = "FIXED", int(threads)
    else:
        scene.render.threads_mode = "AUTO"
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_depth = "8"
    scene.render.film_transparent = False
    world = bpy.data.worlds.new("MocapWorld")
    world.use_nodes = True
    # black: the room is closed, a world light is never seen and would only take light samples
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    scene.world = world


def render_to(scene: bpy.types.Scene, cam_ob, path: Path, border=None) -> tuple[float, float]:
    """Render the scene through ``cam_ob`` into ``path``; (wall, CPU) seconds, all threads' CPU time.

    ``border`` (x0, y0, x1, y1), pixels, y down, end exclusive: render only that box, cropped to it.
    """
    scene.camera = cam_ob
    pa = cam_ob["pixel_aspect"]
    render = scene.render
    render.pixel_aspect_x, render.pixel_aspect_y = float(pa[0]), float(pa[1])
    render.filepath = str(path)
    render.use_border = border is not None
    if border is not None:
        w, h = render.resolution_x, render.resolution_y
        x0, y0, x1, y1 = border
        eps = 1e-3  # Blender takes int(fraction * size): land safely past the integer either way
        render.use_crop_to_border = True
        render.border_min_x, render.border_max_x = (x0 + eps) / w, (x1 + eps) / w
        render.border_min_y, render.border_max_y = (h - y1 + eps) / h, (h - y0 + eps) / h  # y up
    t0, c0 = time.perf_counter(), time.process_time()
    bpy.ops.render.render(write_still=True)
    return time.perf_counter() - t0, time.process_time() - c0


class CoveragePass:
    """Switch the scene to the performer's coverage (alpha) and back.

    The room is hidden, the film transparent, one sample per pixel taken at the pixel centre (pixel
    filter width 0.01 px), no bounces, no denoising: alpha is 1 exactly where the pixel centre's ray
    hits the body, as a z-buffer mask is.
    """

    def __init__(self, scene: bpy.types.Scene, room: list) -> None:
        self.scene, self.room = scene, room

    def __enter__(self) -> CoveragePass:
        s, cy = self.scene, self.scene.cycles
        render = s.render
        self.saved = (cy.samples, cy.use_denoising, cy.filter_width, cy.max_bounces, render.film_transparent)
        self.depth = render.image_settings.color_depth
        cy.samples, cy.use_denoising, cy.filter_width, cy.max_bounces = 1, False, 0.01, 0
        s.render.film_transparent = True
        s.render.image_settings.color_mode = "RGBA"
        s.render.image_settings.color_depth = "8"
        for ob in self.room:
            ob.hide_render = True
        return self

    def __exit__(self, *exc) -> None:
        s, cy = self.scene, self.scene.cycles
        cy.samples, cy.use_denoising, cy.filter_width, cy.max_bounces, s.render.film_transparent = self.saved
        s.render.image_settings.color_mode = "RGB"
        s.render.image_settings.color_depth = self.depth
        for ob in self.room:
            ob.hide_render = False


# ------------------------------------------------------------------ differential rendering


def set_pass(scene: bpy.types.Scene, samples: int, quality: str, light_tree: bool,
             percent: int = 100) -> None:
    """Samples, denoiser quality, light tree and resolution percentage for the next render."""
    cy = scene.cycles
    cy.samples = int(samples)
    cy.use_light_tree = bool(light_tree)
    if cy.use_denoising:
        cy.denoising_quality = quality
    scene.render.resolution_percentage = int(percent)


def render_pair(scene: bpy.types.Scene, cam_ob, path: Path) -> np.ndarray:
    """Render R_lo or P_lo (settings that must match each other exactly) and read it back, linear."""
    set_pass(scene, PAIR_SAMPLES, "FAST", light_tree=False, percent=PAIR_PERCENT)
    try:
        render_to(scene, cam_ob, path)
    finally:
        scene.render.resolution_percentage = 100
    return read_linear(path)


def read_linear(path: Path) -> np.ndarray:
    """(H, W, 3) float32 linear light of a PNG written by Blender (8 or 16 bit; cv2's BGR order)."""
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None or img.ndim != 3:
        raise RuntimeError(f"Cycles wrote no colour image {path}")
    scale = 65535.0 if img.dtype == np.uint16 else 255.0
    return srgb_to_linear(img[..., :3].astype(np.float64) / scale).astype(np.float32)


def write_srgb8(path: Path, linear: np.ndarray) -> None:
    """Write linear light (cv2's BGR order) as an 8-bit display-sRGB PNG."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), np.rint(linear_to_srgb(linear) * 255.0).astype(np.uint8)):
        raise RuntimeError(f"could not write {path}")


def crop_box(K: np.ndarray, R: np.ndarray, t: np.ndarray, vertices: np.ndarray, size,
             margin: int) -> tuple[int, int, int, int] | None:
    """Pixel box (x0, y0, x1, y1), end exclusive, around the projected vertices plus ``margin``.

    The whole image when a vertex is not in front of the camera (the projection's box would not bound
    the body), None when the box misses the image.
    """
    w, h = int(size[0]), int(size[1])
    x = np.asarray(vertices, dtype=np.float64) @ np.asarray(R, dtype=np.float64).T + np.asarray(t)
    if (x[:, 2] <= 1e-3).any():
        return 0, 0, w, h
    p = x @ np.asarray(K, dtype=np.float64).T
    uv = p[:, :2] / p[:, 2:3]
    x0, y0 = np.floor(uv.min(axis=0)).astype(int) - margin
    x1, y1 = np.ceil(uv.max(axis=0)).astype(int) + margin + 1
    x0, y0, x1, y1 = max(0, x0), max(0, y0), min(w, x1), min(h, y1)
    if x0 >= x1 or y0 >= y1:
        return None
    return int(x0), int(y0), int(x1), int(y1)


def crop_weight(box: tuple[int, int, int, int], size, ramp: int) -> np.ndarray:
    """(y1 - y0, x1 - x0) weights of the crop: 1 inside, down to 0 over ``ramp`` pixels at its edges.

    No ramp where the box touches the image border (there is nothing beyond to blend with).
    """
    w, h = int(size[0]), int(size[1])
    x0, y0, x1, y1 = box

    def ramp_1d(lo: int, hi: int, n: int) -> np.ndarray:
        c = np.arange(lo, hi, dtype=np.float32) + 0.5
        out = np.ones_like(c)
        if lo > 0:
            out = np.minimum(out, (c - lo) / ramp)
        if hi < n:
            out = np.minimum(out, (hi - c) / ramp)
        return out

    return ramp_1d(y0, y1, h)[:, None] * ramp_1d(x0, x1, w)[None, :]


def render_differential(scene, cam_ob, camera: dict, vertices: np.ndarray, samples: int,
                        plate_hq: np.ndarray, plate_lo: np.ndarray, work: Path,
                        path: Path) -> tuple[float, float, float]:
    """One image by differential rendering (module docstring); (wall s, CPU s, crop fraction)."""
    t0, c0 = time.perf_counter(), time.process_time()
    size = (scene.render.resolution_x, scene.render.resolution_y)
    frame_lo = render_pair(scene, cam_ob, work / "frame_lo.png")
    ratio = np.clip(frame_lo / np.maximum(plate_lo, 1e-4), 0.0, RATIO_MAX)
    image = plate_hq * cv2.resize(ratio, size, interpolation=cv2.INTER_LINEAR)
    box = crop_box(camera["K"], camera["R"], camera["t"], vertices, size, CROP_MARGIN)
    frac = 0.0
    if box is not None:
        x0, y0, x1, y1 = box
        whole = box == (0, 0, size[0], size[1])
        set_pass(scene, samples, "HIGH", light_tree=True)
        render_to(scene, cam_ob, work / "crop.png", border=None if whole else box)
        crop = read_linear(work / "crop.png")
        if crop.shape[:2] != (y1 - y0, x1 - x0):
            raise RuntimeError(f"Cycles rendered a {crop.shape[1]}x{crop.shape[0]} crop for box {box}")
        wgt = crop_weight(box, size, CROP_RAMP)[..., None]
        image[y0:y1, x0:x1] = wgt * crop + (1.0 - wgt) * image[y0:y1, x0:x1]
        frac = (x1 - x0) * (y1 - y0) / float(size[0] * size[1])
    write_srgb8(path, image)
    return time.perf_counter() - t0, time.process_time() - c0, frac


def render_job(job: dict, out: Path) -> dict:
    """Render the plates and every frame of ``job`` (the arrays of JOB.npz) into ``out``."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    size = [int(v) for v in job["size"]]
    samples = int(job["samples"])
    setup_render(scene, size, samples, bool(job["denoise"]), int(job["seed"]), int(job["threads"]))
    plates = bool(int(job["plates"]))
    differential = bool(int(job.get("differential", 1))) and plates and bool(job["denoise"])
    half, height = (float(v) for v in job["room"])
    pattern = str(job["floor_pattern"]) if "floor_pattern" in job else "checker"
    room = build_room(half, height, job["floor_rgb"], job["wall_rgb"], pattern)
    lights = build_lights(height)
    names = [str(n) for n in job["cam_names"]]
    cams = build_cameras(names, job["K"], job["R"], job["t"], size)
    calib = {n: {"K": job["K"][i], "R": job["R"][i], "t": job["t"][i]} for i, n in enumerate(names)}
    verts = np.asarray(job["vertices"], dtype=np.float32)
    n_frames = len(verts)
    alpha_frames = {int(f) for f in np.asarray(job["alpha_frames"]).ravel()}
    scene.render.image_settings.color_mode = "RGB"
    scene.render.image_settings.color_depth = "16" if differential else "8"
    work = out / ".work"
    timing = {"plates_s": [], "plates_cpu_s": [], "images_s": [], "alpha_s": [], "images_cpu_s": [],
              "crop_fraction": [], "lights": len(lights), "samples": samples,
              "mode": "differential" if differential else "direct"}
    if differential:
        timing.update(pair_samples=PAIR_SAMPLES, pair_percent=PAIR_PERCENT,
                      plate_samples=PLATE_SAMPLE_FACTOR * samples)
    total = n_frames * len(cams) + (len(cams) if plates else 0)
    done = 0
    plate_hq: dict[str, np.ndarray] = {}
    plate_lo: dict[str, np.ndarray] = {}
    for cam in cams if plates else []:
        t0, c0 = time.perf_counter(), time.process_time()
        if differential:
            set_pass(scene, PLATE_SAMPLE_FACTOR * samples, "HIGH", light_tree=True)
            render_to(scene, cam, work / "plate.png")
            plate_hq[cam.name] = read_linear(work / "plate.png")
            write_srgb8(out / "background" / f"{cam.name}.png", plate_hq[cam.name])
            plate_lo[cam.name] = render_pair(scene, cam, work / "plate_lo.png")
        else:
            render_to(scene, cam, out / "background" / f"{cam.name}.png")
        timing["plates_s"].append(time.perf_counter() - t0)
        timing["plates_cpu_s"].append(time.process_time() - c0)
        done += 1
        print(f"MOCAP_PROGRESS {done} {total}", flush=True)
    body = build_body(np.asarray(job["faces"]), verts[0], np.asarray(job["vertex_rgb"]))
    mesh = body.data
    for f in range(n_frames):
        mesh.vertices.foreach_set("co", verts[f].ravel())
        mesh.update()
        for cam in cams:
            path = out / cam.name / f"{f:06d}.png"
            if differential:
                wall, cpu, frac = render_differential(scene, cam, calib[cam.name], verts[f], samples,
                                                      plate_hq[cam.name], plate_lo[cam.name], work, path)
                timing["crop_fraction"].append(frac)
            else:
                wall, cpu = render_to(scene, cam, path)
            timing["images_s"].append(wall)
            timing["images_cpu_s"].append(cpu)
            done += 1
            print(f"MOCAP_PROGRESS {done} {total}", flush=True)
        if f in alpha_frames:
            with CoveragePass(scene, room + lights):
                for cam in cams:
                    path = out / "alpha" / cam.name / f"{f:06d}.png"
                    timing["alpha_s"].append(render_to(scene, cam, path)[0])
    shutil.rmtree(work, ignore_errors=True)
    (out / "timing.json").write_text(json.dumps(timing), encoding="utf-8")
    return timing


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m blender_addon.synth_cycles", description=__doc__)
    parser.add_argument("job", type=Path, help="JOB.npz")
    parser.add_argument("out", type=Path, help="output folder")
    args = parser.parse_args(argv)
    with np.load(args.job, allow_pickle=False) as data:
        job = {k: data[k] for k in data.files}
    args.out.mkdir(parents=True, exist_ok=True)
    render_job(job, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
