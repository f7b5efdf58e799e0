"""The improved cross-entropy method (iCEM, Pinneri et al. 2020, Alg. 1), distribution-agnostic.

Per call of :meth:`ICEM.optimize` (one planning cycle), for iteration ``i = 0 .. iterations-1``:

1. draw ``N_i = max(2 * elites, population / decay^i)`` samples from the distribution;
2. add a fraction ``keep_elites`` of the elites: in iteration 0 the previous cycle's elites,
   shifted by the distribution (warm start across time steps), later the previous
   iteration's; in the last iteration also the distribution's mean;
3. score all samples, keep the ``elites`` best, refit the distribution to them (with momentum);
4. remember the best sample seen in this cycle.

The distribution supplies ``sample(n, rng)``, ``fit(elites)``, ``mean_sample()``,
``shift_samples(x)`` and ``warm_start()``; the planner supplies ``evaluate(samples) -> costs``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, NamedTuple, Optional

import numpy as np

from hipbi_ros.core.exceptions import ConfigError, check_range


@dataclass(frozen=True)
class ICEMConfig:
    """iCEM hyper-parameters (defaults as in Pinneri et al. 2020 where they apply).

    Attributes:
        population: samples in the first iteration (N).
        elites: number of elites (k).
        iterations: CEM iterations per planning cycle.
        population_decay: population shrink factor per iteration (gamma).
        keep_elites: fraction of elites carried to the next iteration / cycle (xi).
        momentum: weight of the old distribution in each refit (alpha).
    """

    population: int = 64
    elites: int = 8
    iterations: int = 3
    population_decay: float = 1.25
    keep_elites: float = 0.3
    momentum: float = 0.1

    def __post_init__(self):
        check_range("population", self.population, 2)
        check_range("elites", self.elites, 1)
        check_range("iterations", self.iterations, 1)
        check_range("population_decay", self.population_decay, 1.0)
        check_range("keep_elites", self.keep_elites, 0.0, 1.0)
        check_range("momentum", self.momentum, 0.0, 1.0, high_open=True)
        if self.elites > self.population:
            raise ConfigError(
                f"elites: expected <= population ({self.population}), got {self.elites}"
            )

    def sizes(self) -> list:
        """Number of fresh samples drawn in each iteration."""
        return [
            max(2 * self.elites, int(self.population / self.population_decay**i))
            for i in range(self.iterations)
        ]

    def sample_count(self) -> int:
        """Upper bound on the samples scored per planning cycle (fresh + kept + mean)."""
        kept = int(round(self.keep_elites * self.elites))
        return sum(self.sizes()) + kept * self.iterations + 1


class ICEMResult(NamedTuple):
    """Outcome of one planning cycle.

    Attributes:
        best: the best sample seen.
        best_cost: its cost.
        costs: per-iteration best cost, (iterations,).
        evaluated: number of samples scored.
    """

    best: np.ndarray
    best_cost: float
    costs: np.ndarray
    evaluated: int


class ICEM:
    """Distribution-agnostic iCEM optimiser (see module docstring)."""

    def __init__(self, distribution, evaluate: Callable, config: ICEMConfig, rng):
        self.dist = distribution
        self.evaluate = evaluate
        self.config = config
        self.rng = rng
        self._elites: Optional[np.ndarray] = None

    def reset(self):
        """Forget the warm start and the kept elites."""
        self._elites = None
        self.dist.reset()

    def optimize(self) -> ICEMResult:
        cfg = self.config
        kept_n = int(round(cfg.keep_elites * cfg.elites))
        if self._elites is not None:
            self.dist.warm_start()
        carry = None if self._elites is None else self.dist.shift_samples(self._elites)
        best, best_cost, evaluated = None, np.inf, 0
        per_iter = np.empty(cfg.iterations)
        for i, n in enumerate(cfg.sizes()):
            parts = [self.dist.sample(n, self.rng)]
            if carry is not None and kept_n:
                parts.append(carry[:kept_n])
            if i == cfg.iterations - 1:
                parts.append(self.dist.mean_sample()[None])
            x = np.concatenate(parts, axis=0)
            c = np.asarray(self.evaluate(x), dtype=float)
            c = np.where(np.isfinite(c), c, np.inf)
            evaluated += x.shape[0]
            order = np.argsort(c, kind="stable")
            elites = x[order[: cfg.elites]]
            if c[order[0]] < best_cost:
                best_cost, best = float(c[order[0]]), x[order[0]].copy()
            per_iter[i] = c[order[0]]
            self.dist.fit(elites, cfg.momentum)
            carry = elites
        self._elites = carry
        return ICEMResult(best, best_cost, per_iter, evaluated)
