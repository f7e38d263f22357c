"""Perturbation strategies: how an optimiser's Gaussian noise moves its particles (the rotation hook).

Optimisers never add noise themselves: they draw ``noise : (N, D)`` (a Gaussian sample with the
covariance of the layer) and call ``perturbation.perturb(particles, noise, rng)``.
:class:`AdditivePerturbation` returns ``particles + noise`` (the default). :class:`TangentPerturbation`
treats configured index triples as Euler angles of 3-DOF joints and applies their noise as a rotation
vector in the tangent hyperplane of the joint's current rotation (appendix A.4.4), ``R' = R exp([n]x)``,
converting back to Euler angles near the old ones; other coordinates stay additive.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from pipeline.core import rotations
from pipeline.core.errors import InputError


@runtime_checkable
class Perturbation(Protocol):
    """How a Gaussian ``noise`` sample moves ``particles``: ``perturb(particles, noise, rng) -> (N, D)``.

    ``particles`` and ``noise`` are (N, D) float64; the result is a new (N, D) array. ``rng`` is
    there for strategies that need extra randomness (the built-in ones do not use it).
    """

    def perturb(self, particles: np.ndarray, noise: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        ...


@dataclass(frozen=True)
class AdditivePerturbation:
    """``particles + noise`` (the default strategy)."""

    def perturb(self, particles: np.ndarray, noise: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return particles + noise


@dataclass(frozen=True)
class TangentPerturbation:
    """Perturb 3-DOF joints in the tangent hyperplane of their current rotation (appendix A.4.4).

    Parameters
    ----------
    triples : sequence of (i, j, k) column indexes; each names the three Euler angles (radians) of
        one joint, in the order the axes appear in ``order``. Columns in no triple are perturbed
        additively. The noise of the angle about axis ``order[k]`` becomes the rotation-vector
        component about that (signed) axis of the joint's frame.
    order : Euler order string of those angles (``pipeline.core.rotations``), e.g. ``"ZXY"``.
    orders : optional per-triple orders (joints of a skeleton differ), overriding ``order``.
    signs : optional per-triple signs: a joint turns by ``euler(signs * angles, order)`` (the
        skeleton's signed anatomical axes, pipeline/body/skeleton.py).
    extrinsic : static axes if True, rotating axes (the BVH convention, default) if False.
    frame : ``"local"`` (default): ``R' = R exp([n]x)``, the noise is a rotation vector in the
        joint's own (child) frame, i.e. in the tangent space at ``R``; ``"parent"``:
        ``R' = exp([n]x) R``.

    Notes
    -----
    The new Euler angles are the solution of ``R'`` nearest the old angles (of the two Euler
    solutions, each component shifted by a multiple of 2 pi), so a small rotation gives small angle
    changes even near wrap-around. Near gimbal lock the Euler angles of ``R'`` are not unique; the
    rotation ``R'`` itself is always exactly the perturbed one.
    """

    triples: tuple[tuple[int, int, int], ...]
    order: str = "ZXY"
    extrinsic: bool = False
    frame: str = "local"
    orders: tuple[str, ...] | None = None
    signs: tuple[tuple[float, float, float], ...] | None = None

    def __post_init__(self) -> None:
        try:
            triples = tuple(tuple(int(i) for i in t) for t in self.triples)
        except (TypeError, ValueError):
            raise InputError("must be a sequence of index triples", field="triples") from None
        if any(len(t) != 3 for t in triples):
            raise InputError("every entry must have exactly 3 indexes", field="triples")
        flat = [i for t in triples for i in t]
        if len(set(flat)) != len(flat) or any(i < 0 for i in flat):
            raise InputError("indexes must be distinct and non-negative", field="triples")
        if self.frame not in ("local", "parent"):
            raise InputError(f"must be 'local' or 'parent', not {self.frame!r}", field="frame")
        if self.order.upper() not in rotations.ALL_ORDERS:
            raise InputError(f"must be one of {rotations.ALL_ORDERS}", field="order")
        object.__setattr__(self, "triples", triples)
        object.__setattr__(self, "order", self.order.upper())
        if self.orders is not None:
            orders = tuple(str(o).upper() for o in self.orders)
            if len(orders) != len(triples) or any(o not in rotations.ALL_ORDERS for o in orders):
                raise InputError(f"need one of {rotations.ALL_ORDERS} per triple", field="orders")
            object.__setattr__(self, "orders", orders)
        if self.signs is not None:
            signs = tuple(tuple(float(v) for v in t) for t in self.signs)
            if len(signs) != len(triples) or any(len(t) != 3 or set(t) - {1.0, -1.0} for t in signs):
                raise InputError("need three signs of +-1 per triple", field="signs")
            object.__setattr__(self, "signs", signs)

    def perturb(self, particles: np.ndarray, noise: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        out = particles + noise
        if not self.triples:
            return out
        idx = np.asarray(self.triples)  # (J, 3)
        if idx.max() >= particles.shape[1]:
            raise InputError(f"index {int(idx.max())} out of range for D = {particles.shape[1]}",
                             field="triples")
        # a joint turns by R = euler(signs * angles, order): the skeleton's signed anatomical axes
        signs = np.ones(idx.shape) if self.signs is None else np.asarray(self.signs)
        orders = self.orders or (self.order,) * len(idx)
        for order in sorted(set(orders)):
            sel = np.array([o == order for o in orders])
            cols = idx[sel]
            sg = signs[sel]
            angles = particles[:, cols] * sg  # (N, J', 3)
            r = rotations.euler_to_matrix(angles, order, extrinsic=self.extrinsic)
            # the noise of the DOF about axis order[k] is a rotation about that (signed) axis
            rotvec = np.zeros(angles.shape)
            for k, axis in enumerate(order):
                rotvec[..., "XYZ".index(axis)] += sg[:, k] * noise[:, cols[:, k]]
            d = rotations.axis_angle_to_matrix(rotvec)  # exp([n]x), A.4.3
            r_new = r @ d if self.frame == "local" else d @ r  # A.4.4: move in the tangent space at R
            new = rotations.matrix_to_euler(r_new, order, extrinsic=self.extrinsic, reference=angles)
            out[:, cols] = new * sg
        return out
