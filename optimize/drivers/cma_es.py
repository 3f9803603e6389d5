"""CMA-ES through pycma's ask/tell, with bounds, per-parameter scales and IPOP/BIPOP restarts.

pycma's `seed` option reseeds the global `np.random`; every ES is built with the global state
saved and restored, then made private by a pickle round trip (its `randn` becomes a bound method
of its own RandomState copy). So the driver never touches the caller's global RNG, draws exactly
what plain pycma with the same seed draws, and its pickle (the checkpoint) carries its RNG state.

Restarts (when pycma's own termination fires and restarts remain), as in `cma.fmin2`:
ipop doubles the population each restart; bipop interleaves such runs with small-population,
small-step local runs (Hansen 2009). A restart starts from a uniform point in the box, drawn
from the driver's own Generator, which also seeds each new ES.
"""
from __future__ import annotations

import math
import pickle

import numpy as np

from optimize.drivers.base import Driver
from optimize.experiment import DriverSettings


class CMAES(Driver):
    def __init__(self, space, settings: DriverSettings, seed: int):
        if seed < 1:
            raise ValueError("CMA-ES seeds start at 1 (pycma takes 0 as 'seed from the clock')")
        super().__init__(settings.stop)
        self.lower, self.upper, self.scale = space.lower, space.upper, space.scale
        self.sigma0 = settings.sigma0
        self.popsize0 = settings.popsize
        self.restarts_left = settings.restarts
        self.bipop = settings.restart_strategy == "bipop"
        self.rng = np.random.default_rng(seed)
        self.runs: list[tuple[str, int]] = []     # finished runs: (regime "large" | "small", evaluations)
        self.large_runs = 0
        self.run_start = 0                        # self.evaluations when the current ES started
        self.es = self._new_es(space.x0, self.sigma0, self.popsize0, seed)
        self.regime = "small"                     # the first run counts as small (as pycma's bipop)

    def _new_es(self, x0, sigma0, popsize, seed, maxiter=math.inf):
        import cma
        opts = {"seed": seed, "popsize": popsize, "bounds": [list(self.lower), list(self.upper)],
                "BoundaryHandler": cma.BoundTransform, "CMA_stds": list(self.scale),
                "maxiter": maxiter, "maxfevals": math.inf, "verbose": -9, "verb_log": 0}
        saved = np.random.get_state()
        try:
            es = cma.CMAEvolutionStrategy(list(x0), sigma0, opts)
            return pickle.loads(es.pickle_dumps())
        finally:
            np.random.set_state(saved)

    def _restart(self) -> None:
        self.runs.append((self.regime, self.evaluations - self.run_start))
        self.restarts_left -= 1
        small = sum(e for r, e in self.runs if r == "small")
        large = sum(e for r, e in self.runs if r == "large")
        sigma0, maxiter = self.sigma0, math.inf
        if self.bipop and small < max(1, large):         # a local run with a small population
            self.regime = "small"
            u = self.rng.random(2)
            sigma0 *= 0.01 ** u[0]
            popsize = int(self.popsize0 * (2 ** self.large_runs) ** (u[1] ** 2))
            maxiter = 0.5 * large / popsize
        else:                                            # the population doubles
            self.regime = "large"
            self.large_runs += 1
            popsize = self.popsize0 * 2 ** self.large_runs
        x0 = self.lower + self.rng.random(len(self.lower)) * (self.upper - self.lower)
        seed = int(self.rng.integers(1, 2**31 - 1))
        self.es = self._new_es(x0, sigma0, max(popsize, 2), seed, maxiter)
        self.run_start = self.evaluations

    def ask(self) -> np.ndarray:
        if self.es.stop() and self.restarts_left > 0:
            self._restart()
        return np.array(self.es.ask())

    def _tell(self, X, F) -> None:
        self.es.tell(list(X), list(F))

    def _converged(self) -> str:
        reasons = self.es.stop()
        if reasons and self.restarts_left == 0:
            return "cma: " + ", ".join(sorted(reasons))
        return ""

    @property
    def popsize(self) -> int:
        return self.es.popsize
