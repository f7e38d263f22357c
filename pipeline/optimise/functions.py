"""Benchmark functions of section 5.4.3 (eqs. 5.4.1-5.4.4) and the CMA-ES test functions.

All take ``X : (N, D)`` and return ``(N,)`` float64; every one has its global minimum 0.

- Ackley (eq. 5.4.1): ``-20 exp(-0.2 sqrt(mean x^2)) - exp(mean cos(2 pi x)) + 20 + e``,
  minimum at 0, domain ``[-32.768, 32.768]^D``.
- Rastrigin (eq. 5.4.2): ``10 D + sum(x^2 - 10 cos(2 pi x))``, minimum at 0, ``[-5.12, 5.12]^D``.
- Griewank (eq. 5.4.3): ``1 + sum(x^2) / 4000 - prod cos(x_i / sqrt(i))``, minimum at 0,
  ``[-600, 600]^D``.
- Rosenbrock (eq. 5.4.4): ``sum 100 (x_{i+1} - x_i^2)^2 + (1 - x_i)^2``, minimum at 1,
  ``[-2.048, 2.048]^D``.
- sphere ``sum x^2`` and ellipsoid ``sum 10^(6 (i - 1) / (D - 1)) x_i^2`` (no domain; CMA-ES oracle
  tests).

The domains of Ackley, Rastrigin and Griewank are the thesis' own (section 5.4.3 gives
``(-32.768, 32.768)``, ``[-5.12, 5.12]`` and ``(-600, 600)``); it gives none for Rosenbrock, whose
``[-2.048, 2.048]`` is the customary one. They are stated in the benchmark output.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


def _rows(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    return x[None, :] if x.ndim == 1 else x


def ackley(x: np.ndarray) -> np.ndarray:
    """Ackley's function, eq. 5.4.1: (N, D) -> (N,)."""
    x = _rows(x)
    d = x.shape[1]
    a = -20.0 * np.exp(-0.2 * np.sqrt(np.sum(x * x, axis=1) / d))
    b = -np.exp(np.sum(np.cos(2.0 * math.pi * x), axis=1) / d)
    return np.maximum(a + b + 20.0 + math.e, 0.0)  # round-off can give -4e-16 at the optimum


def rastrigin(x: np.ndarray) -> np.ndarray:
    """Rastrigin's function, eq. 5.4.2: (N, D) -> (N,)."""
    x = _rows(x)
    return 10.0 * x.shape[1] + np.sum(x * x - 10.0 * np.cos(2.0 * math.pi * x), axis=1)


def griewank(x: np.ndarray) -> np.ndarray:
    """Griewank's function, eq. 5.4.3: (N, D) -> (N,)."""
    x = _rows(x)
    i = np.arange(1, x.shape[1] + 1)
    return np.maximum(1.0 + np.sum(x * x, axis=1) / 4000.0 - np.prod(np.cos(x / np.sqrt(i)), axis=1), 0.0)


def rosenbrock(x: np.ndarray) -> np.ndarray:
    """Rosenbrock's function, eq. 5.4.4: (N, D) -> (N,)."""
    x = _rows(x)
    return np.sum(100.0 * (x[:, 1:] - x[:, :-1] ** 2) ** 2 + (1.0 - x[:, :-1]) ** 2, axis=1)


def sphere(x: np.ndarray) -> np.ndarray:
    """``sum x^2``: (N, D) -> (N,)."""
    x = _rows(x)
    return np.sum(x * x, axis=1)


def ellipsoid(x: np.ndarray) -> np.ndarray:
    """Ellipsoid with condition number 1e6: ``sum 10^(6 (i-1)/(D-1)) x_i^2``: (N, D) -> (N,)."""
    x = _rows(x)
    d = x.shape[1]
    c = 10.0 ** (6.0 * np.arange(d) / max(d - 1, 1))
    return (x * x) @ c


@dataclass(frozen=True)
class BenchmarkFunction:
    """A benchmark function with its domain ``[low, high]^D`` (the same interval in every coordinate)."""

    name: str
    f: Callable[[np.ndarray], np.ndarray]
    low: float
    high: float
    equation: str

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return self.f(x)


BENCHMARKS: dict[str, BenchmarkFunction] = {
    "ackley": BenchmarkFunction("ackley", ackley, -32.768, 32.768, "5.4.1"),
    "rastrigin": BenchmarkFunction("rastrigin", rastrigin, -5.12, 5.12, "5.4.2"),
    "griewank": BenchmarkFunction("griewank", griewank, -600.0, 600.0, "5.4.3"),
    "rosenbrock": BenchmarkFunction("rosenbrock", rosenbrock, -2.048, 2.048, "5.4.4"),
}
