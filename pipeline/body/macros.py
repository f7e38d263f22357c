"""MakeHuman's macro interpolation: the synthesised population of bodies (thesis 4.3.2).

A body is MakeHuman's base mesh plus its targets, each weighted by MakeHuman's macro interpolation of
eight properties (gender, age, muscle, weight, height, chest, waist and hip circumference). This module
reads ``macro.json`` into :class:`MacroModifier` s (piecewise-linear blends between named categories),
makes the population grid over :data:`PROPERTY_RANGES` (:func:`population_grid`) and gives every body's
target weights (:func:`population_target_weights`). Pure numpy: Blender's Python runs it too
(``blender_addon/builders/shape_set.py``).

Conventions: property values are MakeHuman macro values in [0, 1]; the chest / waist / hip values are
measure-target weights in [-1, 1] (negative = the ``decr`` target). Target names are paths relative to
MakeHuman's ``targets/`` folder.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from pipeline.body.assets import read_json
from pipeline.core.errors import InputError
from pipeline.core.validate import as_rng

PROPERTIES = ("gender", "age", "muscle", "weight", "height", "chest", "waist", "hip")
# Property ranges of the synthesised population (MakeHuman macro values; measure-target weights in
# [-1, 1], negative = the ``decr`` target). Age 0.45..0.80 is about 23 to 64 years in MakeHuman's scale
# (0.1875 = 11 y, 0.5 = 25 y, 1.0 = 90 y): adults, as a motion-capture performer is. MakeHuman's height
# slider spans 1.29 .. 2.38 m for the average body; 0.25 .. 0.70 keeps to about 1.4 .. 2.0 m.
PROPERTY_RANGES: dict[str, tuple[float, float]] = {
    "gender": (0.0, 1.0),
    "age": (0.45, 0.80),
    "muscle": (0.0, 1.0),
    "weight": (0.0, 1.0),
    "height": (0.25, 0.70),
    "chest": (-1.0, 1.0),
    "waist": (-1.0, 1.0),
    "hip": (-1.0, 1.0),
}
MEASURE_TARGETS = {"chest": "measure-bust-circ", "waist": "measure-waist-circ", "hip": "measure-hips-circ"}
RACES = ("african", "asian", "caucasian")


@dataclass(frozen=True)
class MacroModifier:
    """One macro modifier of ``macro.json``: piecewise-linear blend between named categories.

    ``breaks`` are the part boundaries ``0 = b_0 < b_1 < ... < b_n = 1``; within part ``i`` a value
    ``v`` gives weight ``(b_{i+1} - v) / (b_{i+1} - b_i)`` to ``low[i]`` and the rest to ``high[i]``.
    A category named ``""`` is the neutral shape (no target).
    """

    name: str
    breaks: tuple[float, ...]
    low: tuple[str, ...]
    high: tuple[str, ...]

    def __post_init__(self) -> None:
        if len(self.breaks) != len(self.low) + 1 or len(self.low) != len(self.high):
            raise InputError("breaks must have one more entry than parts", field=f"{self.name}.breaks")
        if np.any(np.diff(self.breaks) <= 0):
            raise InputError("breaks must increase", field=f"{self.name}.breaks")

    @property
    def categories(self) -> tuple[str, ...]:
        out: list[str] = []
        for c in (*self.low, *self.high):
            if c and c not in out:
                out.append(c)
        return tuple(out)

    def weights(self, values: np.ndarray) -> dict[str, np.ndarray]:
        """Category weights ``{category: (N,)}`` for macro values ``(N,)`` in [0, 1] (neutral omitted)."""
        v = np.clip(np.asarray(values, dtype=np.float64), 0.0, 1.0)
        out = {c: np.zeros_like(v) for c in self.categories}
        b = np.asarray(self.breaks)
        part = np.clip(np.searchsorted(b, v, side="right") - 1, 0, len(self.low) - 1)
        t = (v - b[part]) / (b[part + 1] - b[part])
        for i, (lo, hi) in enumerate(zip(self.low, self.high, strict=True)):
            sel = part == i
            if lo:
                out[lo][sel] += 1.0 - t[sel]
            if hi:
                out[hi][sel] += t[sel]
        return out


def read_macro(path: str | os.PathLike) -> dict[str, MacroModifier]:
    """Read ``macro.json``: the macro modifiers and their parts.

    The file gives each part a ``lowest`` / ``highest`` value slightly outside the exact boundaries
    (e.g. 0.1874998 / 0.1874999); the boundary is their midpoint rounded to 1e-4, the ends 0 and 1.
    """
    data = read_json(path)
    try:
        mods = {}
        for name, spec in data["macrotargets"].items():
            parts = spec["parts"]
            breaks = [0.0]
            for a, b in zip(parts[:-1], parts[1:], strict=True):
                breaks.append(round(0.5 * (float(a["highest"]) + float(b["lowest"])), 4))
            breaks.append(1.0)
            mods[name] = MacroModifier(
                name, tuple(breaks), tuple(p["low"] for p in parts), tuple(p["high"] for p in parts)
            )
    except (KeyError, TypeError, ValueError) as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(f"unexpected macro.json layout ({exc})", path=path) from None
    return mods


def population_grid(
    levels: int = 3, *, subset: int | None = None, rng: np.random.Generator | int | None = 0
) -> np.ndarray:
    """The synthesised population: every combination of ``levels`` values of the eight properties.

    Parameters
    ----------
    levels : values per property, evenly spaced over :data:`PROPERTY_RANGES` (3 -> 6561 bodies).
    subset : if given, a random subset of that many bodies of the full grid (without repetition).
    rng : generator or seed for the subset.

    Returns
    -------
    (N, 8) float64 property values in the order of :data:`PROPERTIES`.
    """
    if levels < 1:
        raise InputError("need at least one level", field="levels")
    axes = [
        np.linspace(*PROPERTY_RANGES[p], levels) if levels > 1 else np.array([0.5 * sum(PROPERTY_RANGES[p])])
        for p in PROPERTIES
    ]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(PROPERTIES))
    if subset is not None:
        if not 1 <= subset <= len(grid):
            raise InputError(f"subset must be in [1, {len(grid)}]", field="subset")
        grid = grid[np.sort(as_rng(rng).choice(len(grid), size=subset, replace=False))]
    return grid


def population_target_weights(
    macro: dict[str, MacroModifier],
    properties: np.ndarray,
    race: tuple[float, float, float] = (1 / 3, 1 / 3, 1 / 3),
) -> tuple[list[str], np.ndarray]:
    """MakeHuman's macro interpolation: target weights of every body.

    Combines the modifiers as MakeHuman's macro combinations do: ``racegenderage``
    (``<race>-<gender>-<age>``), ``genderagemuscleweight`` (``universal-<g>-<a>-<m>-<w>``),
    ``genderagemuscleweightheight`` (``height/<g>-<a>-<m>-<w>-<h>``); a target's weight is the product
    of its categories' weights. Proportions stay neutral. The chest / waist / hip properties weight
    the ``measure-*-circ-incr`` (positive) or ``-decr`` (negative) targets.

    Returns
    -------
    names : target paths relative to ``targets/`` (only targets with a non-zero weight somewhere).
    weights : (N, T) float64.
    """
    props = np.asarray(properties, dtype=np.float64)
    if props.ndim != 2 or props.shape[1] != len(PROPERTIES):
        raise InputError(f"expected (N, {len(PROPERTIES)}) properties", field="properties")
    col = {p: props[:, i] for i, p in enumerate(PROPERTIES)}
    wg = macro["gender"].weights(col["gender"])
    wa = macro["age"].weights(col["age"])
    wm = macro["muscle"].weights(col["muscle"])
    ww = macro["weight"].weights(col["weight"])
    wh = macro["height"].weights(col["height"])
    cols: dict[str, np.ndarray] = {}
    for r, wr in zip(RACES, race, strict=True):
        for g, a in ((g, a) for g in wg for a in wa):
            cols[f"macrodetails/{r}-{g}-{a}.target.gz"] = wr * wg[g] * wa[a]
    for g in wg:
        for a in wa:
            for m in wm:
                for w in ww:
                    base = wg[g] * wa[a] * wm[m] * ww[w]
                    cols[f"macrodetails/universal-{g}-{a}-{m}-{w}.target.gz"] = base
                    for h in wh:
                        cols[f"macrodetails/height/{g}-{a}-{m}-{w}-{h}.target.gz"] = base * wh[h]
    for prop, stem in MEASURE_TARGETS.items():
        v = col[prop]
        cols[f"torso/{stem}-incr.target.gz"] = np.clip(v, 0.0, None)
        cols[f"torso/{stem}-decr.target.gz"] = np.clip(-v, 0.0, None)
    names = [n for n, w in cols.items() if np.any(w != 0)]
    return names, np.stack([cols[n] for n in names], axis=1)
