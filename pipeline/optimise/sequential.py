"""The stateful form of an optimiser for tracking: one run per frame, the state carried across frames.

:class:`SequentialOptimiser` carries the particles and the learnt covariance from frame to frame
(the temporal model ``p(x_t | x_{t-1})``) and blends the covariance with the across-frame rule
``P_{0,t} = beta P_{0,t-1} + (1 - beta) P_0`` (section 5.4, Alg. 9). :class:`TrackingState` is
that carry, as plain arrays for checkpoints.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.core.errors import InputError
from pipeline.core.validate import as_array, as_rng
from pipeline.optimise.base import Energy, Optimiser, OptimiseResult, check_problem
from pipeline.optimise.bounds import Bounds, enforce
from pipeline.optimise.perturbation import Perturbation


@dataclass(frozen=True)
class TrackingState:
    """What :class:`SequentialOptimiser` carries from frame ``t - 1`` to frame ``t``.

    Attributes
    ----------
    frame : number of frames processed so far.
    x : (D,) the last frame's best pose.
    particles : (N, D) the last frame's final particles.
    weights : (N,) their normalised weights.
    covariance : (D, D) the blended perturbation covariance ``P_{0,t}`` for the *next* frame.
    """

    frame: int
    x: np.ndarray
    particles: np.ndarray
    weights: np.ndarray
    covariance: np.ndarray

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Plain arrays for ``np.savez`` (checkpoints)."""
        return {"frame": np.asarray(self.frame), "x": self.x, "particles": self.particles,
                "weights": self.weights, "covariance": self.covariance}

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> TrackingState:
        return cls(int(arrays["frame"]), np.asarray(arrays["x"]), np.asarray(arrays["particles"]),
                   np.asarray(arrays["weights"]), np.asarray(arrays["covariance"]))


class SequentialOptimiser:
    """The stateful form for tracking: one optimisation per frame, carrying particles and covariance.

    Frame ``t`` starts from frame ``t - 1``'s final particles (optionally shifted by the tracker's
    motion prediction) and the blended covariance (Alg. 9, across frames)::

        P_{0,t} = beta P_{0,t-1} + (1 - beta) P_0

    where ``P_{0,t-1}`` is the covariance the optimiser learnt in frame ``t - 1``
    (``OptimiseResult.covariance``: ``P_M`` for CMA-Annealing, ``sigma^2 C`` for CMA-ES, the
    fixed ``P0`` for the particle filters and PSO) and ``P_0`` the configured base covariance.

    Parameters
    ----------
    optimiser : any optimiser dataclass (e.g. ``CMAAnnealing(n_particles=200)``).
    x0 : (D,) the first frame's initial pose.
    P0 : (D, D) or (D,) variances, the base perturbation covariance ``P_0``.
    budget : evaluations per frame (e.g. 200 particles x 10 layers = 2000).
    beta : blend weight in [0, 1] (0: always restart from ``P_0``).
    bounds, perturbation : as for ``run``.
    state : a :class:`TrackingState` to resume from (checkpoints), else the first frame starts at x0.
    """

    def __init__(
        self,
        optimiser: Optimiser,
        x0: object,
        P0: object,
        *,
        budget: int,
        beta: float = 0.5,
        bounds: Bounds | None = None,
        perturbation: Perturbation | None = None,
        state: TrackingState | None = None,
    ) -> None:
        self.optimiser = optimiser
        self.x0, self.P0 = check_problem(x0, P0, bounds)
        if int(budget) < 1:
            raise InputError("must be positive", field="budget")
        if not (0.0 <= float(beta) <= 1.0):
            raise InputError(f"must be in [0, 1], not {beta!r}", field="beta")
        self.budget = int(budget)
        self.beta = float(beta)
        self.bounds = bounds
        self.perturbation = perturbation
        self.state = state

    def step(
        self,
        energy: Energy,
        *,
        rng: np.random.Generator | int | None = None,
        shift: np.ndarray | None = None,
    ) -> OptimiseResult:
        """Optimise one frame's energy; update and return the carried state with the result.

        ``shift`` (D,) is added to every carried particle first (e.g. a constant-velocity
        prediction from the tracker); the best carried pose is shifted too.
        """
        rng = as_rng(rng)
        st = self.state
        if st is None:
            x0, cov, parts, wts = self.x0, self.P0, None, None
        else:
            x0, cov, parts, wts = st.x, st.covariance, st.particles, st.weights
            if shift is not None:
                s = as_array(shift, "shift", shape=(self.x0.size,))
                x0, parts = enforce(x0 + s, self.bounds), enforce(parts + s, self.bounds)
        res = self.optimiser.run(energy, x0, cov, budget=self.budget, bounds=self.bounds, rng=rng,
                                 perturbation=self.perturbation, particles=parts, weights=wts)
        learnt = res.covariance
        blended = self.beta * learnt + (1.0 - self.beta) * self.P0  # P_{0,t} = b P_{0,t-1} + (1-b) P_0
        self.state = TrackingState(frame=(0 if st is None else st.frame) + 1, x=res.x.copy(),
                                   particles=res.particles.copy(), weights=res.weights.copy(),
                                   covariance=blended)
        return res
