"""``mocap bench optimisers``: section 5.4.3 of the thesis, and the optimisers' per-layer overhead.

Ackley, Rastrigin, Griewank and Rosenbrock (eqs. 5.4.1-5.4.4) in ``--dim`` dimensions (30), with
``--evals`` energy evaluations (4000) per run and ``--runs`` runs (100). Run ``r`` of a function starts
every method from the same initial position, drawn uniformly in the domain from the seed
``(--seed, function, r)``; every method gets the same initial perturbation covariance
``P0 = ((high - low) / 6)^2 I`` (pycma: ``sigma0 = (high - low) / 6``) and the domain as bounds.

Methods and their settings (fixed here so the table is reproducible):

- ``apf``: annealed particle filter (Alg. 5), 100 particles x 40 layers, survival rate 0.8;
- ``pso``: particle swarm (Alg. 6), 40 particles x 100 iterations, inertia 0.9 -> 0.4, c_l = c_g = 2;
- ``cmaes``: our CMA-ES (Alg. 8), default population (14 in 30-D);
- ``pycma``: pycma's ``CMAEvolutionStrategy`` (defaults, ``bounds`` = the domain), ask/tell;
- ``cma_annealing``: CMA-Annealing as Alg. 9 writes it, 200 particles x 20 layers, survival rate 0.5;
- ``cma_annealing_first``: the first version's reading of Alg. 9 (``CMAAnnealing.first_version``),
  200 x 20, survival rate 0.3 -> 1.

``--methods`` also takes every other method of the registry (:data:`pipeline.optimise.METHODS`, e.g.
``pf``), run with its default parameters; labels come from the registry. ``--start-fraction F`` draws
the initial positions in the central fraction ``F`` of the domain and scales ``P0``'s deviation by
``F`` (section 5.4.1 assumes a start near the optimum; the thesis does not give its start).

``--layers`` (with ``--out``) also writes ``layers_<function>.png``: the weighted particle spread
``sqrt(sum_i w_i ||x_i - x_bar||^2)`` and the best energy of each layer of CMA-Annealing and its
variants (:data:`LAYER_VARIANTS`), median over the runs, to see why a variant stalls.

Outputs: a markdown table of mean +- std of the best value after 1/4, 1/2 and all of the budget
(1000, 2000, 4000), a convergence plot per function (mean best over runs, log scale) with
``--out DIR``, and with ``--json PATH`` the record
``{"functions": {NAME: {METHOD: {"evals", "mean_best", "std_best", "final_mean", "final_std"}}}}``
(plus ``settings`` and ``overhead``). The overhead section times one layer of each optimiser with
N = 200 particles in D = 25 (the tracker's size) on a trivial energy, in microseconds, and as a ratio
to drawing the layer's (200, 25) Gaussian noise, measured in the same run.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from pipeline.core.atomic import atomic_save, atomic_write
from pipeline.optimise import (
    CMAES,
    AnnealedParticleFilter,
    Bounds,
    CMAAnnealing,
    EnergyCounter,
    Optimiser,
    ParticleSwarm,
)
from pipeline.optimise import METHODS as REGISTRY
from pipeline.optimise.functions import BENCHMARKS, BenchmarkFunction

# the thesis' comparison in table order, settings fixed so the table is reproducible
OPTIMISERS: dict[str, Optimiser] = {
    "apf": AnnealedParticleFilter(n_particles=100, alpha=0.8),
    "pso": ParticleSwarm(n_particles=40),
    "cmaes": CMAES(),
    "cma_annealing": CMAAnnealing(n_particles=200),
    "cma_annealing_first": CMAAnnealing.first_version(200),
}
# CMA-Annealing and one change at a time, for the per-layer diagnostics (``--layers``)
LAYER_VARIANTS: dict[str, CMAAnnealing] = {
    "as written (alpha 0.5, c_v 0.5)": CMAAnnealing(n_particles=200),
    "no velocity (c_v = 0)": CMAAnnealing(n_particles=200, c_v=0.0),
    "c_v = 0.1": CMAAnnealing(n_particles=200, c_v=0.1),
    "no prod-alpha scale": CMAAnnealing(n_particles=200, annealed_scale=False),
    "first version's velocity": CMAAnnealing(n_particles=200, velocity="blend"),
    "first version": CMAAnnealing.first_version(200),
}
ORACLE = "pycma"
# the default --methods: pycma beside ours
METHODS = ("apf", "pso", "cmaes", ORACLE, "cma_annealing", "cma_annealing_first")
LABELS = {**{name: m.label for name, m in REGISTRY.items()},
          "cmaes": "CMA-ES (ours)", ORACLE: "CMA-ES (pycma)"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--runs", type=int, default=100, help="runs per function and method (100)")
    parser.add_argument("--evals", type=int, default=4000, help="energy evaluations per run (4000)")
    parser.add_argument("--dim", type=int, default=30, help="dimension (30)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the initial positions and methods")
    parser.add_argument("--functions", default=",".join(BENCHMARKS), help="comma-separated subset")
    parser.add_argument("--methods", default=",".join(METHODS), help="comma-separated subset")
    parser.add_argument("--out", metavar="DIR", help="write table.md and <function>.png here")
    parser.add_argument("--no-overhead", action="store_true", help="skip the per-layer overhead timing")
    parser.add_argument("--start-fraction", type=float, default=1.0,
                        help="start in this central fraction of the domain, P0 scaled alike (1)")
    parser.add_argument("--layers", action="store_true",
                        help="with --out: per-layer spread and energy of CMA-Annealing's variants")


def _run_pycma(fn: BenchmarkFunction, x0: np.ndarray, sigma0: float, budget: int, seed: int) -> np.ndarray:
    try:
        import cma  # the oracle; imported only when the pycma column is asked for
    except ImportError:
        from pipeline.core.errors import InputError

        raise InputError("pycma is not installed (pip install cma==4.6.0); or leave pycma out of --methods",
                         field="--methods") from None

    counter = EnergyCounter(fn, x0.size, budget)
    opts = {"bounds": [fn.low, fn.high], "seed": seed, "verbose": -9, "maxfevals": budget,
            "tolfun": 0, "tolx": 0, "tolfunhist": 0, "tolflatfitness": 10**9, "tolstagnation": 10**9}
    es = cma.CMAEvolutionStrategy(x0.tolist(), sigma0, opts)
    while not counter.exhausted:
        x = np.asarray(es.ask())
        before = counter.n_evals
        e = counter(x)
        if counter.n_evals - before < len(x):
            break
        es.tell(list(x), e.tolist())
    return counter.history()


def _history(method: str, fn: BenchmarkFunction, x0: np.ndarray, budget: int, seed: int,
             fraction: float = 1.0) -> np.ndarray:
    """(budget,) best-so-far energy per evaluation of one run (padded with its last value)."""
    width = (fn.high - fn.low) * fraction
    if method == ORACLE:
        h = _run_pycma(fn, x0, width / 6.0, budget, seed)
    else:
        bounds = Bounds.box(fn.low, fn.high, x0.size)
        P0 = np.eye(x0.size) * (width / 6.0) ** 2
        opt = OPTIMISERS[method] if method in OPTIMISERS else REGISTRY[method].cls()
        h = opt.run(fn, x0, P0, budget=budget, bounds=bounds, rng=seed).history
    if h.size < budget:
        h = np.concatenate([h, np.full(budget - h.size, h[-1] if h.size else math.inf)])
    return h


def _starts(fn: BenchmarkFunction, fi: int, runs: int, dim: int, seed: int, fraction: float) -> list:
    """Run ``r``'s initial position: uniform in the central ``fraction`` of the domain."""
    mid, half = 0.5 * (fn.low + fn.high), 0.5 * (fn.high - fn.low) * fraction
    return [np.random.default_rng([seed, fi, r]).uniform(mid - half, mid + half, dim) for r in range(runs)]


def layer_diagnostics(functions: list[str], runs: int, evals: int, dim: int, seed: int, fraction: float,
                      out: Path) -> dict:
    """Per-layer spread and best energy of :data:`LAYER_VARIANTS` (median over runs); PNGs in ``out``.

    Returns ``{function: {variant: {"spread": [...], "layer_best": [...], "final_median": float}}}``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    record: dict = {}
    for fi, name in enumerate(functions):
        fn = BENCHMARKS[name]
        width = (fn.high - fn.low) * fraction
        bounds = Bounds.box(fn.low, fn.high, dim)
        P0 = np.eye(dim) * (width / 6.0) ** 2
        starts = _starts(fn, fi, runs, dim, seed, fraction)
        record[name] = {}
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2), dpi=100)
        for label, opt in LAYER_VARIANTS.items():
            res = [opt.run(fn, starts[r], P0, budget=evals, bounds=bounds, rng=seed * 7919 + r)
                   for r in range(runs)]
            spread = np.median([r.info["spread"] for r in res], axis=0)
            best = np.median([r.info["layer_best"] for r in res], axis=0)
            record[name][label] = {"spread": spread.tolist(), "layer_best": best.tolist(),
                                   "final_median": float(np.median([r.energy for r in res]))}
            layers = np.arange(1, spread.size + 1)
            ax1.plot(layers, np.maximum(spread, 1e-300), label=label, lw=1.4)
            ax2.plot(layers, np.maximum(best, 1e-300), label=label, lw=1.4)
        for ax, what in ((ax1, "weighted particle spread"), (ax2, "best energy of the layer")):
            ax.set_yscale("log")
            ax.set_xlabel("layer")
            ax.set_ylabel(f"{what} (median of {runs})")
            ax.grid(True, which="both", alpha=0.3)
        ax1.set_title(f"{name.capitalize()} {dim}-D: spread per layer")
        ax2.set_title(f"{name.capitalize()} {dim}-D: energy per layer")
        ax2.legend(fontsize=7)
        fig.tight_layout()
        suffix = "" if fraction == 1.0 else f"_start{fraction:g}"
        atomic_save(out / f"layers_{name}{suffix}.png", lambda fh, f=fig: f.savefig(fh, format="png"))
        plt.close(fig)
    return record


def benchmark(
    functions: list[str],
    methods: list[str],
    runs: int,
    evals: int,
    dim: int,
    seed: int,
    progress: Callable[[str], None] | None = None,
    fraction: float = 1.0,
) -> dict:
    """Run the benchmark; returns the JSON record's ``functions`` part plus timings."""
    grid = np.unique(np.r_[np.linspace(evals / 200, evals, 200).round().astype(int), evals // 4, evals // 2])
    grid = grid[(grid >= 1) & (grid <= evals)]
    out: dict = {}
    seconds: dict = {}
    for fi, name in enumerate(functions):
        fn = BENCHMARKS[name]
        starts = _starts(fn, fi, runs, dim, seed, fraction)
        out[name] = {}
        for mi, method in enumerate(methods):
            t = time.perf_counter()
            seeds = [seed * 1_000_003 + fi * 10_007 + r * 101 + mi + 1 for r in range(runs)]
            hist = np.array([_history(method, fn, starts[r], evals, seeds[r], fraction) for r in range(runs)])
            seconds[f"{name}/{method}"] = time.perf_counter() - t
            at = hist[:, grid - 1]
            out[name][method] = {
                "evals": grid.tolist(),
                "mean_best": at.mean(axis=0).tolist(),
                "std_best": at.std(axis=0).tolist(),
                "final_mean": float(hist[:, -1].mean()),
                "final_std": float(hist[:, -1].std()),
            }
            if progress:
                progress(f"{name:<10} {LABELS[method]:<15} final {hist[:, -1].mean():.3g}"
                         f" +- {hist[:, -1].std():.2g}  ({seconds[f'{name}/{method}']:.1f} s)")
    return {"functions": out, "seconds": seconds}


def overhead(repeats: int = 200, n: int = 200, d: int = 25, layers: int = 10) -> dict:
    """Optimiser time per layer (microseconds) for N particles in D dimensions, trivial energy."""
    rng = np.random.default_rng(0)
    x0 = np.zeros(d)
    P0 = np.eye(d) * 0.01

    def trivial(x: np.ndarray) -> np.ndarray:
        return np.einsum("ij,ij->i", x, x)

    t = time.perf_counter()
    for _ in range(repeats * layers):
        rng.standard_normal((n, d))
    base_us = (time.perf_counter() - t) / (repeats * layers) * 1e6
    t = time.perf_counter()
    for _ in range(repeats * layers):
        trivial(rng.standard_normal((n, d)))
    energy_us = (time.perf_counter() - t) / (repeats * layers) * 1e6 - base_us
    result = {"n_particles": n, "dim": d, "layers": layers, "baseline_noise_us": base_us}
    for name in (m for m in OPTIMISERS if m in REGISTRY):
        opt = REGISTRY[name].make(n)  # N particles per layer / samples per generation, defaults otherwise
        reps = max(repeats // 10, 5)
        t = time.perf_counter()
        for r in range(reps):
            opt.run(trivial, x0, P0, budget=n * layers, rng=r)
        per_layer = (time.perf_counter() - t) / (reps * layers) * 1e6 - energy_us
        result[name] = {"us_per_layer": per_layer, "ratio_to_noise_draw": per_layer / base_us}
    return result


def _table(functions: dict, evals: int, runs: int, dim: int) -> str:
    marks = [evals // 4, evals // 2, evals]
    lines = [f"Best value (mean +- std over {runs} runs), {dim}-D, after {marks[0]} / {marks[1]} / "
             f"{marks[2]} evaluations", "",
             f"| function | method | {marks[0]} | {marks[1]} | {marks[2]} |", "|---|---|---|---|---|"]
    for name, per in functions.items():
        fn = BENCHMARKS[name]
        for method, rec in per.items():
            cells = []
            for k in marks:
                i = rec["evals"].index(k)
                cells.append(f"{rec['mean_best'][i]:.3g} +- {rec['std_best'][i]:.2g}")
            lines.append(f"| {name} (eq. {fn.equation}, [{fn.low:g}, {fn.high:g}]) | {LABELS[method]} | "
                         + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _plot(name: str, per: dict, path: Path, dim: int, runs: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=110)
    for method, rec in per.items():
        y = np.maximum(np.asarray(rec["mean_best"]), 1e-300)
        ax.plot(rec["evals"], y, label=LABELS[method], lw=1.5)
    ax.set_yscale("log")
    ax.set_xlabel("energy evaluations")
    ax.set_ylabel(f"best value (mean of {runs} runs)")
    ax.set_title(f"{name.capitalize()} (eq. {BENCHMARKS[name].equation}), {dim}-D")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    atomic_save(path, lambda fh: fig.savefig(fh, format="png"))
    plt.close(fig)


def run(args: argparse.Namespace) -> dict:
    functions = [f.strip() for f in args.functions.split(",") if f.strip()]
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    from pipeline.core.errors import InputError

    for f in functions:
        if f not in BENCHMARKS:
            raise InputError(f"unknown function {f!r}; choose from {', '.join(BENCHMARKS)}",
                             field="--functions")
    known = tuple(dict.fromkeys((*REGISTRY, ORACLE, *OPTIMISERS)))
    for m in methods:
        if m not in known:
            raise InputError(f"unknown method {m!r}; choose from {', '.join(known)}", field="--methods")
    if args.runs < 1 or args.evals < 4 or args.dim < 2:
        raise InputError("need --runs >= 1, --evals >= 4 and --dim >= 2", field="--runs")
    if not (0.0 < args.start_fraction <= 1.0):
        raise InputError(f"must be in (0, 1], not {args.start_fraction}", field="--start-fraction")
    if args.layers and not args.out:
        raise InputError("--layers writes PNGs: give --out DIR", field="--layers")

    def say(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    res = benchmark(functions, methods, args.runs, args.evals, args.dim, args.seed, progress=say,
                    fraction=args.start_fraction)
    table = _table(res["functions"], args.evals, args.runs, args.dim)
    over = {} if args.no_overhead else overhead()
    lines = [table]
    if over:
        lines += ["", "Optimiser overhead per layer, N = 200, D = 25 (trivial energy), and as a multiple of "
                  "drawing the layer's (200, 25) Gaussian noise in the same run:", "",
                  "| method | us per layer | x noise draw |", "|---|---|---|"]
        for m in (m for m in OPTIMISERS if m in over):
            rec = over[m]
            lines.append(f"| {LABELS[m]} | {rec['us_per_layer']:.0f} | {rec['ratio_to_noise_draw']:.1f} |")
    report = "\n".join(lines) + "\n"
    print(report)
    layers: dict = {}
    if args.out:
        out = Path(args.out)
        suffix = "" if args.start_fraction == 1.0 else f"_start{args.start_fraction:g}"
        start = "" if args.start_fraction == 1.0 else f" --start-fraction {args.start_fraction:g}"
        with atomic_write(out / f"table{suffix}.md") as fh:
            fh.write(f"# Optimiser benchmark (thesis section 5.4.3)\n\nGenerated by `mocap bench optimisers "
                     f"--runs {args.runs} --evals {args.evals} --dim {args.dim} --seed {args.seed}{start}`."
                     "\n\n")
            fh.write(report)
        for name, per in res["functions"].items():
            _plot(name, per, out / f"{name}{suffix}.png", args.dim, args.runs)
        if args.layers:
            layers = layer_diagnostics(functions, args.runs, args.evals, args.dim, args.seed,
                                       args.start_fraction, out)
    return {
        "functions": res["functions"],
        "settings": {"runs": args.runs, "evals": args.evals, "dim": args.dim, "seed": args.seed,
                     "domains": {f: [BENCHMARKS[f].low, BENCHMARKS[f].high] for f in functions},
                     "P0": "((F (high - low)) / 6)^2 I", "start_fraction": args.start_fraction,
                     "methods": {m: LABELS[m] for m in methods}},
        "seconds": res["seconds"],
        "overhead": over,
        "layers": layers,
    }
