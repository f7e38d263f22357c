"""Joint limits: a box ``lower <= pose <= upper`` in pose coordinates (thesis appendix A.3).

``assets/joint_limits.toml`` gives anatomical ranges in degrees (NASA-STD-3000 joint motion ranges,
see the file for the source of each entry), measured from the anatomical neutral posture with the
sign convention of each DOF. Pose coordinates are measured from the skeleton's rest pose instead, so
:func:`load_joint_limits` subtracts the rest pose's own anatomical angles
(``BodySkeleton.rest_angles``): ``lower_pose = radians(lower_anat) - rest_angle``. Translations
(metres) are copied as they are.

The box is what the optimisers need: ``clip`` projects onto it, ``reflect`` mirrors excursions back
inside (keeps the distribution of a random walk near a bound symmetric, as particle filters prefer),
``contains`` tests membership.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.body.skeleton import BodySkeleton
from pipeline.core.errors import InputError
from pipeline.core.resources import asset_path
from pipeline.core.text import read_toml
from pipeline.core.validate import as_rng

log = logging.getLogger(__name__)

DEFAULT_LIMITS_PATH = asset_path("joint_limits.toml")


def _last_dim(poses: object, d: int, name: str = "poses") -> np.ndarray:
    arr = np.asarray(poses, dtype=np.float64)
    if arr.shape[-1:] != (d,):
        raise InputError(f"expected shape (..., {d}), got {arr.shape}", field=name)
    return arr


@dataclass(frozen=True, eq=False)
class JointLimits:
    """Box limits of the pose vector.

    Attributes
    ----------
    lower, upper : (D,) float64, pose coordinates (metres for DOFs 0-2, radians otherwise),
        ``lower < upper``.
    dof_names : (D,) names of the DOFs, as in the skeleton.
    sources : (D,) where each range comes from.
    """

    lower: np.ndarray
    upper: np.ndarray
    dof_names: tuple[str, ...] = ()
    sources: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        lo = np.array(self.lower, dtype=np.float64)
        hi = np.array(self.upper, dtype=np.float64)
        if lo.ndim != 1 or lo.shape != hi.shape:
            raise InputError(
                f"lower and upper must be (D,) of equal length, got {lo.shape}, {hi.shape}", field="lower"
            )
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise InputError("limits must be finite", field="lower")
        bad = np.flatnonzero(lo >= hi)
        if bad.size:
            raise InputError(f"lower >= upper for DOF {int(bad[0])}", field="upper")
        names = tuple(self.dof_names) or tuple(f"dof{i}" for i in range(lo.size))
        if len(names) != lo.size:
            raise InputError(f"expected {lo.size} names, got {len(names)}", field="dof_names")
        sources = tuple(self.sources) or ("",) * lo.size
        lo.setflags(write=False)
        hi.setflags(write=False)
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)
        object.__setattr__(self, "dof_names", names)
        object.__setattr__(self, "sources", sources)

    @property
    def n_dofs(self) -> int:
        """D."""
        return self.lower.size

    @property
    def width(self) -> np.ndarray:
        """(D,) ``upper - lower``."""
        return self.upper - self.lower

    @property
    def centre(self) -> np.ndarray:
        """(D,) midpoint of each range."""
        return 0.5 * (self.lower + self.upper)

    def clip(self, poses: np.ndarray) -> np.ndarray:
        """Project poses onto the box. (..., D) -> (..., D)."""
        return np.clip(_last_dim(poses, self.n_dofs), self.lower, self.upper)

    def reflect(self, poses: np.ndarray) -> np.ndarray:
        """Mirror values outside the box back in at the bound they crossed, repeatedly (a triangle
        wave of period ``2 * width``), so any value maps inside. (..., D) -> (..., D)."""
        x = _last_dim(poses, self.n_dofs)
        w = self.width
        y = np.mod(x - self.lower, 2.0 * w)
        y = np.where(y > w, 2.0 * w - y, y)
        out = self.lower + y
        # values already inside are returned exactly
        inside = (x >= self.lower) & (x <= self.upper)
        return np.where(inside, x, np.clip(out, self.lower, self.upper))

    def contains(self, poses: np.ndarray, *, atol: float = 0.0) -> np.ndarray:
        """Whether each pose is inside the box (within ``atol``). (..., D) -> (...,) bool."""
        x = _last_dim(poses, self.n_dofs)
        return np.all((x >= self.lower - atol) & (x <= self.upper + atol), axis=-1)

    def violation(self, poses: np.ndarray) -> np.ndarray:
        """Distance outside the box per DOF (0 inside). (..., D) -> (..., D) float64."""
        x = _last_dim(poses, self.n_dofs)
        return np.maximum(self.lower - x, 0.0) + np.maximum(x - self.upper, 0.0)

    def sample(self, n: int, rng: np.random.Generator | int | None = None) -> np.ndarray:
        """``n`` poses uniform in the box, (n, D) float64."""
        return as_rng(rng).uniform(self.lower, self.upper, size=(n, self.n_dofs))

    def restricted(self, dofs: list[int] | np.ndarray, lower: np.ndarray, upper: np.ndarray) -> JointLimits:
        """A copy with the ranges of ``dofs`` replaced (e.g. a narrower root translation box)."""
        lo, hi = self.lower.copy(), self.upper.copy()
        lo[np.asarray(dofs)] = lower
        hi[np.asarray(dofs)] = upper
        return JointLimits(lo, hi, self.dof_names, self.sources)


def load_joint_limits(skeleton: BodySkeleton, path: str | os.PathLike | None = None) -> JointLimits:
    """Joint limits for ``skeleton``'s DOFs, in its pose coordinates.

    Parameters
    ----------
    skeleton : the skeleton (its DOF names select the entries; its ``rest_angles`` shift them).
    path : a limits TOML file; ``None`` for ``assets/joint_limits.toml``.

    Returns
    -------
    :class:`JointLimits` with D = ``skeleton.n_dofs``.

    Raises
    ------
    MissingInputError if the file does not exist; InputError naming the file and entry when an
    entry is malformed or a DOF of the skeleton has no limits.
    """
    p = Path(DEFAULT_LIMITS_PATH if path is None else path)
    doc = read_toml(p, "joint limits file not found")
    meta = doc.get("meta", {})
    entries = doc.get("limits")
    if not isinstance(entries, list):
        raise InputError("no [[limits]] entries", path=p, field="limits")
    table: dict[str, tuple[float, float, str]] = {}
    for k, e in enumerate(entries):
        name = e.get("dof")
        where = f"limits[{k}]" + (f" ({name})" if name else "")
        if not isinstance(name, str):
            raise InputError("missing dof", path=p, field=where)
        if name in table:
            raise InputError("duplicate entry", path=p, field=where)
        lo, hi = e.get("lower"), e.get("upper")
        if not all(isinstance(v, int | float) and np.isfinite(v) for v in (lo, hi)) or lo >= hi:
            raise InputError(f"need finite lower < upper, got {lo!r}, {hi!r}", path=p, field=where)
        src = str(e.get("source", ""))
        # expand the short source keys of [meta] ("nasa", "aaos") into their citations
        cited = [
            f"{key}: {text}"
            for key, text in meta.items()
            if key != "units" and key in src.split(" ") or key == src
        ]
        table[name] = (float(lo), float(hi), src + (" [" + "; ".join(cited) + "]" if cited else ""))
    lower = np.empty(skeleton.n_dofs)
    upper = np.empty(skeleton.n_dofs)
    sources = []
    for i, d in enumerate(skeleton.dofs):
        if d.name not in table:
            raise InputError(f"no limits for DOF {d.name!r}", path=p, field="limits")
        lo, hi, src = table[d.name]
        if d.kind == "rotation":
            lo, hi = np.radians(lo) - skeleton.rest_angles[i], np.radians(hi) - skeleton.rest_angles[i]
        lower[i], upper[i] = lo, hi
        sources.append(src)
    log.debug("loaded joint limits for %d DOFs from %s", skeleton.n_dofs, p)
    return JointLimits(lower, upper, skeleton.dof_names, tuple(sources))
