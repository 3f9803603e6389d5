"""CMA-ES through pycma's ask/tell, with bounds, per-parameter scales and IPOP/BIPOP restarts.

pycma's `seed` option reseeds the global `np.random`; every ES is built with the global state
saved and restored, and then draws from a private RandomState set to the state pycma seeded.
So the driver never touches the caller's global RNG and draws exactly what plain pycma with the
same seed draws. pycma's `signals_filename` is off: pycma would otherwise read options (which
it `eval`s) from a `cma_signals.in` in the working directory at every iteration.

Restarts (when pycma's own termination fires and restarts remain), as in `cma.fmin2`:
ipop doubles the population each restart; bipop interleaves such runs with small-population,
small-step local runs (Hansen 2009). A restart starts from a uniform point in the box, drawn
from the driver's own Generator, which also seeds each new ES.

Checkpoints (`state()`): the driver's restart bookkeeping and Generator, what the current ES
was made from (x0, sigma0, popsize, seed, maxiter), the ES fields of ES_FIELDS, its stop
record and its RandomState (MT19937: 624 key words, position, cached Gaussian). `from_state`
builds that ES again from its options (the rest of pycma's state is a function of them) and
sets those fields; tests/test_optimize_drivers.py checks that every data field of the resumed
ES then equals the uninterrupted one's.
"""
from __future__ import annotations

import copy
import math
import warnings

import numpy as np

from optimize.drivers.base import Driver, DriverSettings
from optimize.drivers.state import BadState, take, take_array

# The fields of a pycma 4 CMAEvolutionStrategy (paths from the ES) that change as it runs.
ES_FIELDS = (
    # the distribution: mean, step size, covariance and its eigendecomposition, evolution paths
    "mean", "mean_after_tell", "mean_old", "mean_old_old", "_isotropic_mean_shift",
    "sigma", "_sigma_old", "_sigma_rescaled_by", "pc", "pc2", "pc_neg", "dC", "C", "B", "D",
    "sm.C", "sm.B", "sm.D", "sm._inverse_root_C", "sm.count_tell", "sm.count_eigen",
    "sm.last_update", "sm._corr_condition", "sm._corr_condition_count_eigen",
    "sm._beta_diagonal_acceleration", "adapt_sigma.ps", "adapt_sigma.delta",
    "adapt_sigma._last_multiplier", "adapt_sigma._ps_updated_iteration",
    "adapt_sigma.is_initialized", "sigma_vec.scaling", "sigma_vec.is_identity",
    # the recombination weights: tell re-finalizes the negative ones, in place (the last bit
    # drifts in 10-D)
    "sp.weights", "sp.weights._c1", "sp.weights._cmu", "sp.weights.finalized",
    # counters
    "countiter", "countevals", "itereigenupdated", "count_eigen", "number_of_injections",
    "number_of_solutions_asked", "number_of_injections_delivered", "evaluations_per_f_value",
    "_isotropic_mean_shift_iteration", "noiseS", "hsiglist", "_flgtelldone",
    "_is_independent_sample", "sent_solutions.last_iteration",
    "sent_solutions.last_solution_index", "more_to_write._lenhist",
    # the last population, and the directions injected into the next (selective mirrors of a
    # population under 6, Auger et al. 2011)
    "ary", "pop_sorted", "pop", "pop_injection_directions", "pop_injection_solutions",
    "_mirrormethod1_done", "_path_for_invariant_update",
    # fitness history and the best so far (termination criteria read them)
    "fit.fit", "fit.bndpen", "fit.fit_plus_pen", "fit.idx", "fit.fvals", "fit.hist",
    "fit.histbest", "fit.histmedian", "fit.median", "fit.median0", "fit.median_min",
    "fit.median_previous", "fit.median_got_worse", "fit.flatfit_iterations",
    "best.x", "best.x_geno", "best.f", "best.evals", "best.evalsall", "best.compared",
    "best.last.x", "best.last.f", "_stoptolxstagnation.count", "_stoptolxstagnation.count_x",
    "_stoptolxstagnation.x",
)
_MISSING = object()


class CMAES(Driver):
    kind = "cma"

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
                "maxiter": maxiter, "maxfevals": math.inf, "verbose": -9, "verb_log": 0,
                "signals_filename": ""}
        saved = np.random.get_state()
        try:
            es = cma.CMAEvolutionStrategy(list(x0), sigma0, opts)
            rng = np.random.RandomState()
            rng.set_state(np.random.get_state())  # as pycma seeded it
        finally:
            np.random.set_state(saved)
        es.opts["randn"] = es.sm.randn = rng.randn  # pycma's only two holders of its randn
        return es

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

    # --- checkpoints ---------------------------------------------------------------------

    def _state_values(self) -> dict:
        es = self.es
        _, key, pos, has_gauss, gauss = es.sm.randn.__self__.get_state()
        stops = es._stopdict
        values = {"rng": self.rng.bit_generator.state, "runs": [list(r) for r in self.runs],
                  "large_runs": self.large_runs, "run_start": self.run_start,
                  "regime": self.regime, "restarts_left": self.restarts_left,
                  "es.x0": es.x0, "es.sigma0": es.sigma0, "es.popsize": es.popsize,
                  "es.seed": es.opts["seed"], "es.maxiter": es.opts["maxiter"],
                  "es.rng.key": key, "es.rng.pos": pos, "es.rng.has_gauss": has_gauss,
                  "es.rng.gauss": gauss, "es.stops": dict(stops),
                  "es.stops.list": list(stops.stoplist), "es.stops.lastiter": stops.lastiter}
        mirrors = getattr(es, "_indices_of_selective_mirrors", None)   # a range, or a list
        if mirrors is not None:
            values["es.mirrors"] = ([mirrors.start, mirrors.stop, mirrors.step]
                                    if isinstance(mirrors, range) else list(mirrors))
            values["es.mirrors.range"] = isinstance(mirrors, range)
        for path in ES_FIELDS:
            v = _get(es, path)
            if v is not _MISSING:
                values["es." + path] = v
        return values

    def _restore(self, values: dict) -> None:
        self.rng.bit_generator.state = take(values, "rng", dict)
        runs = take(values, "runs", list)
        if not all(isinstance(r, list) and len(r) == 2 and r[0] in ("small", "large")
                   and isinstance(r[1], int) for r in runs):
            raise BadState("field runs: not a list of [regime, evaluations]")
        self.runs = [tuple(r) for r in runs]
        self.large_runs, self.run_start = take(values, "large_runs", int), take(values, "run_start", int)
        self.restarts_left = take(values, "restarts_left", int)
        self.regime = take(values, "regime", str)
        if self.regime not in ("small", "large"):
            raise BadState(f"field regime: {self.regime!r}")
        popsize, seed = take(values, "es.popsize", int), take(values, "es.seed", int)
        if popsize < 2 or seed < 1:
            raise BadState(f"fields es.popsize, es.seed: {popsize}, {seed}")
        es = self._new_es(take_array(values, "es.x0", "float64", (len(self.lower),)),
                          float(take(values, "es.sigma0", float, int)), popsize, seed,
                          float(take(values, "es.maxiter", float, int)))
        for path in ES_FIELDS:
            if "es." + path in values:
                _set(es, path, values["es." + path])
        es.sm.randn.__self__.set_state((
            "MT19937", take_array(values, "es.rng.key", "uint32", (624,)),
            take(values, "es.rng.pos", int), take(values, "es.rng.has_gauss", int),
            float(take(values, "es.rng.gauss", float, int))))
        if "es.mirrors" in values:
            mirrors = take(values, "es.mirrors", list)
            if not all(isinstance(i, int) and not isinstance(i, bool) for i in mirrors) or (
                    take(values, "es.mirrors.range", bool) and len(mirrors) != 3):
                raise BadState(f"field es.mirrors: {mirrors!r}")
            es._indices_of_selective_mirrors = (range(*mirrors) if values["es.mirrors.range"]
                                                else mirrors)
        if es.countiter and not hasattr(es, "timer"):   # made by the first ask; read by no result
            from cma.utilities.utils import ElapsedWCTime
            es.timer = ElapsedWCTime()
        stops = es._stopdict
        stops.update(take(values, "es.stops", dict))
        stops.stoplist = take(values, "es.stops.list", list)
        stops.lastiter = take(values, "es.stops.lastiter", int)
        _dry_run(es)
        self.es = es


def _get(es, path: str):
    obj = es
    for name in path.split("."):
        obj = getattr(obj, name, _MISSING)
        if obj is _MISSING:
            break
    return obj


def _set(es, path: str, value) -> None:
    """es.<path> = value, which must be like what the rebuilt ES holds there: an array of its
    dtype and shape, a number for a number; into a list subclass (pycma's weights), in place."""
    *parents, name = path.split(".")
    obj = es
    for p in parents:
        obj = getattr(obj, p)
    old = getattr(obj, name, _MISSING)
    if isinstance(old, list) and type(old) is not list:
        if not (isinstance(value, list) and len(value) == len(old)
                and all(isinstance(x, float) for x in value)):
            raise BadState(f"field es.{path}: expected {len(old)} numbers")
        old[:] = value
        return
    if isinstance(old, np.ndarray) and not (isinstance(value, np.ndarray) and value.dtype == old.dtype
                                            and value.shape == old.shape):
        raise BadState(f"field es.{path}: {_described(value)}, expected {_described(old)}")
    number = (int, float, np.number)
    if isinstance(old, number) and not isinstance(old, bool) and not (
            isinstance(value, number) and not isinstance(value, (bool, np.bool_))):
        raise BadState(f"field es.{path}: {_described(value)}, expected a number")
    setattr(obj, name, value)


def _described(v) -> str:
    return f"{v.dtype} array of shape {v.shape}" if isinstance(v, np.ndarray) else type(v).__name__


def _dry_run(es) -> None:
    """Ask and tell a copy of the restored ES once: values that pycma cannot work with (a wrong
    length, a non-number) are a BadState now rather than an error in the resumed run."""
    try:
        trial = copy.deepcopy(es)
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            X = trial.ask()
            trial.tell(X, list(np.arange(len(X), dtype=float)))
    except Exception as exc:            # pycma's own checks raise anything; nothing of it runs on
        raise BadState(f"pycma cannot continue from it ({type(exc).__name__}: {exc})") from None
