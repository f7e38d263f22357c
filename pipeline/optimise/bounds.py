"""Box constraints (joint limits) of the optimisers and the rule that enforces them.

Bounds rule
-----------
:class:`Bounds` with ``rule="reflect"`` (the default) folds a coordinate that leaves ``[lower, upper]``
back in by mirror reflection at the limit (repeatedly, so any value maps inside). Reflection keeps a
Gaussian perturbation's density continuous up to the limit and puts no probability mass *on* the
limit; ``rule="clip"`` (projection onto the box) is available but piles particles on the boundary,
where they become identical in that coordinate and a covariance learnt from them degenerates.
Infinite limits mean "unbounded" (e.g. the root translation). Units are those of each coordinate
(metres, radians).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.core.errors import InputError
from pipeline.core.validate import as_array

BOUND_RULES = ("reflect", "clip")


@dataclass(frozen=True)
class Bounds:
    """Box constraints (joint limits) and the rule that enforces them.

    Parameters
    ----------
    lower, upper : (D,) float64, in the units of each coordinate (metres, radians); ``-inf`` /
        ``inf`` for an unbounded side. ``lower <= upper`` everywhere.
    rule : ``"reflect"`` (default, mirror at the limit) or ``"clip"`` (project onto the box); see
        the module docstring for why reflect is the default.
    """

    lower: np.ndarray
    upper: np.ndarray
    rule: str = "reflect"

    def __post_init__(self) -> None:
        lower = as_array(self.lower, "lower", finite=False).reshape(-1)
        upper = as_array(self.upper, "upper", finite=False).reshape(-1)
        if lower.shape != upper.shape:
            raise InputError(f"lower has {lower.size} entries, upper has {upper.size}", field="upper")
        if np.any(np.isnan(lower)) or np.any(np.isnan(upper)):
            raise InputError("bounds must not be NaN", field="lower")
        if np.any(lower > upper):
            i = int(np.argmax(lower > upper))
            raise InputError(f"lower[{i}] = {lower[i]} exceeds upper[{i}] = {upper[i]}", field="lower")
        if self.rule not in BOUND_RULES:
            raise InputError(f"must be one of {BOUND_RULES}, not {self.rule!r}", field="rule")
        lower.setflags(write=False)
        upper.setflags(write=False)
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)

    @classmethod
    def box(cls, low: float, high: float, dim: int, rule: str = "reflect") -> Bounds:
        """The same interval ``[low, high]`` in every one of ``dim`` coordinates."""
        return cls(np.full(dim, float(low)), np.full(dim, float(high)), rule)

    @property
    def dim(self) -> int:
        return int(self.lower.size)

    @property
    def width(self) -> np.ndarray:
        """(D,) ``upper - lower`` (``inf`` where unbounded)."""
        return self.upper - self.lower

    def contains(self, x: np.ndarray) -> np.ndarray:
        """(...,) bool: every coordinate of ``x`` (..., D) inside the box (limits included)."""
        return np.all((x >= self.lower) & (x <= self.upper), axis=-1)

    def apply(self, x: np.ndarray) -> np.ndarray:
        """Return ``x`` (..., D) moved inside the box by the rule; a new array."""
        x = np.asarray(x, dtype=np.float64)
        if self.rule == "clip":
            return np.clip(x, self.lower, self.upper)
        return reflect(x, self.lower, self.upper)


def reflect(x: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Fold ``x`` into ``[lower, upper]`` by repeated mirror reflection at the limits.

    For a finite interval of width ``w`` this is the triangle wave of period ``2 w``:
    ``y = (x - lower) mod 2w``, ``x' = lower + (w - |y - w|)``; a single finite limit mirrors once.
    Coordinates already inside are returned unchanged (bit for bit).
    """
    x = np.array(x, dtype=np.float64, copy=True)
    lo = np.broadcast_to(lower, x.shape)
    hi = np.broadcast_to(upper, x.shape)
    out = (x < lo) | (x > hi)
    if not out.any():
        return x
    xo, lo, hi = x[out], lo[out], hi[out]
    width = hi - lo
    finite = np.isfinite(width)
    res = np.empty_like(xo)
    # both limits finite: triangle wave
    w = width[finite]
    y = np.mod(xo[finite] - lo[finite], 2.0 * w)
    res[finite] = lo[finite] + (w - np.abs(y - w))
    # one finite limit: a single mirror
    half = ~finite
    below = half & (xo < lo)
    above = half & (xo > hi)
    res[below] = 2.0 * lo[below] - xo[below]
    res[above] = 2.0 * hi[above] - xo[above]
    x[out] = res
    return x


def enforce(x: np.ndarray, bounds: Bounds | None) -> np.ndarray:
    """``bounds.apply(x)``, or ``x`` itself when there are no bounds."""
    return x if bounds is None else bounds.apply(x)
