"""``mocap bench likelihood``: time per batch of poses x views for every likelihood (thesis 6-7).

A synthetic frame (a ~2.5k-triangle mesh seen by 4 cameras; the articulated capsule body when
``pipeline.body.primitives`` provides it, else a closed ellipsoid of the same triangle count) is
evaluated for a batch of perturbed poses by each likelihood. Reported per likelihood: the median
seconds per batch, the ratio against the plain silhouette XOR measured in the same run, the
evaluations (poses x views) per second, and the share of the image's pixels it touches:

- gradual sampling: its sample sets, at the first and the last annealing layer (timed at both);
- compressive: measurements ``M`` per pixel (and ``K`` per pixel in the JSON), at the first and the
  last layer (timed at both), with the default measurement (the sparse JL one, fused with the
  transform) and with the random-sign DCT (``compressive-dct``);
- CIEDE2000 / MI: their sampled pixels; the others: every pixel.
"""

from __future__ import annotations

import argparse
import logging
import time

import numpy as np

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--size", default="320x240", help="image size WxH (default 320x240)")
    parser.add_argument("--poses", type=int, default=200, help="poses per batch (default 200)")
    parser.add_argument("--views", type=int, default=4, help="cameras (default 4)")
    parser.add_argument("--repeats", type=int, default=3, help="timed repeats, median reported (default 3)")
    parser.add_argument("--mesh", choices=("auto", "ellipsoid", "capsule"), default="auto",
                        help="body mesh (default: the capsule body when available)")
    parser.add_argument("--only", default="", help="comma-separated likelihood names to run")


def _parse_size(text: str) -> tuple[int, int]:
    from pipeline.core.errors import InputError

    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise InputError(f"expected WxH, got {text!r}", field="--size") from None
    if w < 16 or h < 16:
        raise InputError(f"image too small: {text}", field="--size")
    return w, h


def build_frame(size: tuple[int, int], views: int, mesh: str = "auto"):
    """A synthetic frame: ``(scene, observations, true_pose, mesh_name, n_triangles)``."""
    from pipeline.observe import synthetic as S
    from pipeline.render.scene import Scene

    scene = None
    name = "ellipsoid"
    if mesh in ("auto", "capsule"):
        try:
            scene, true = S.capsule_scene(size, views)
            name = "capsule"
        except ImportError:
            if mesh == "capsule":
                raise
    if scene is None:
        v, f = S.ellipsoid_mesh((0.3, 0.18, 0.85), n_lat=36, n_lon=36)
        scene = Scene(S.rigid_body(v), S.ring_cameras(views, size), f, S.vertex_colours_lab(v))
        true = np.array([0.02, -0.03, 0.01, 0.2, 0.1, -0.1])
    obs = S.observe(scene, true, noise=1.0)
    return scene, obs, true, name, int(len(scene.faces))


def _likelihoods(scene, obs, n_pixels: int):
    from pipeline.observe import likelihood as L

    n_samples = max(500, n_pixels // 20)
    return {
        "xor": lambda: L.SilhouetteXOR(obs, scene),  # the baseline of the ratios
        "silhouette": lambda: L.RelaxedSilhouette(obs, scene),
        "colour": lambda: L.ColourLab(obs, scene),
        "ciede2000": lambda: L.ColourDeltaE(obs, scene, n_samples=n_samples),
        "mi": lambda: L.MutualInformationLikelihood(obs, scene, n_samples=n_samples),
        "gradual": lambda: L.GradualSampling(obs, scene),
        "compressive": lambda: L.CompressiveLikelihood(obs, scene),
        "compressive-dct": lambda: L.CompressiveLikelihood(obs, scene, measurement="dct"),
    }


def _touched(name: str, lik, n_pixels: int) -> dict:
    if name == "gradual":
        first = lik.fraction
        lik.set_layer(lik.config.layers - 1)
        last = lik.fraction
        lik.set_layer(0)
        return {"pixel_fraction": first, "pixel_fraction_last_layer": last}
    if name.startswith("compressive"):
        first = (lik.m / n_pixels, lik.k / n_pixels)
        lik.set_layer(lik.schedule.layers - 1)
        last = (lik.m / n_pixels, lik.k / n_pixels, lik.m, lik.k)
        lik.set_layer(0)
        return {"pixel_fraction": first[0], "pixel_fraction_last_layer": last[0],
                "k_fraction": first[1], "k_fraction_last_layer": last[1],
                "m_first": int(lik.m), "k_first": int(lik.k), "m_last": int(last[2]), "k_last": int(last[3]),
                "coefficients": int(lik.n_coeffs)}
    if name in ("ciede2000", "mi"):
        return {"pixel_fraction": float(np.mean([len(p) for p in lik.pixels])) / n_pixels}
    return {"pixel_fraction": 1.0}


def run(args: argparse.Namespace) -> dict:
    size = _parse_size(args.size)
    scene, obs, true, mesh_name, n_tri = build_frame(size, args.views, args.mesh)
    rng = np.random.default_rng(0)
    poses = true[None] + rng.normal(0.0, 0.02, (args.poses, len(true)))
    n_pixels = size[0] * size[1]
    wanted = [s for s in args.only.split(",") if s]
    makers = _likelihoods(scene, obs, n_pixels)
    if wanted:
        makers = {k: v for k, v in makers.items() if k in wanted or k == "xor"}
    scene.screen(poses[:4])
    t_screen = []
    for _ in range(max(1, args.repeats)):
        t0 = time.perf_counter()
        scene.screen(poses)
        t_screen.append(time.perf_counter() - t0)
    screen_s = float(np.median(t_screen))
    cases = []
    base = None
    for name, make in makers.items():
        lik = make()
        lik(poses[:4])  # compile / warm caches
        times = []
        for _ in range(max(1, args.repeats)):
            t0 = time.perf_counter()
            lik(poses)
            times.append(time.perf_counter() - t0)
        t = float(np.median(times))
        if name == "xor":
            base = t
        case = {"likelihood": name, "seconds_per_batch": t, "ratio_vs_xor": t / base,
                "evals_per_s": args.poses * args.views / t,
                "ms_per_render": 1e3 * t / (args.poses * args.views)}
        if name.startswith(("gradual", "compressive")):  # these depend on the annealing layer
            lik.set_layer(9)
            lik(poses[:4])
            last = []
            for _ in range(max(1, args.repeats)):
                t0 = time.perf_counter()
                lik(poses)
                last.append(time.perf_counter() - t0)
            lik.set_layer(0)
            case["seconds_per_batch_last_layer"] = float(np.median(last))
            case["ratio_vs_xor_last_layer"] = float(np.median(last)) / base
        case.update(_touched(name, lik, n_pixels))
        cases.append(case)
        log.info("%s: %.3f s", name, t)
    print(f"mocap bench likelihood: {args.poses} poses x {args.views} views, {size[0]}x{size[1]}, "
          f"mesh {mesh_name} ({n_tri} triangles), median of {args.repeats}; "
          f"poses -> screen vertices (FK, skinning, projection, in every row): {screen_s:.3f} s")
    head = ("likelihood", "s/batch", "x XOR", "ms/render", "pixels", "| layer 9:", "x XOR", "pixels")
    print(f"{head[0]:<18} {head[1]:>9} {head[2]:>7} {head[3]:>10} {head[4]:>8} {head[5]:>10} {head[6]:>7} "
          f"{head[7]:>7}")
    for c in cases:
        last = c.get("pixel_fraction_last_layer")
        lr = c.get("ratio_vs_xor_last_layer")
        print(f"{c['likelihood']:<18} {c['seconds_per_batch']:>9.3f} {c['ratio_vs_xor']:>7.2f} "
              f"{c['ms_per_render']:>10.3f} {c['pixel_fraction']:>8.3f} {'':>10} "
              f"{'' if lr is None else f'{lr:.2f}':>7} {'' if last is None else f'{last:.3f}':>7}")
    return {"size": list(size), "poses": args.poses, "views": args.views, "mesh": mesh_name,
            "triangles": n_tri, "baseline": "xor", "screen_seconds_per_batch": screen_s,
            "cases": cases}
