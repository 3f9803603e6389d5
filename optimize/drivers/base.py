"""What every driver shares: ask/tell bookkeeping, the best so far, stop rules, checkpoints.

A driver proposes a population X (lambda, D) with `ask()`, receives its fitness F (lambda,) with
`tell(X, F)` (lower is better, finite), and says why it stops with `stop()` ("" = go on).
`state()` is its whole state (RNG included) as data: (named numpy arrays, a JSON-able dict;
optimize.drivers.state), what a run file stores as a generation's checkpoint. The class's
`from_state(space, settings, seed, arrays, attrs)` builds the driver the experiment makes and
puts that state into it, so a resumed run asks exactly what the uninterrupted one would have.
Nothing of a checkpoint is code: a damaged or edited one is a BadState, never something run.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from importlib.metadata import version

import numpy as np

from optimize.drivers.state import BadState, decode, encode, take, take_array

_VERSIONED = ("numpy", "cma")
STOP_RULES = ("generations", "evaluations", "target", "stagnation")


@dataclass(frozen=True)
class StopRules:
    """Stop when any limit is reached: generations, evaluations (rollouts), best fitness <= target,
    or `stagnation` generations without a new best. None = no such limit."""
    generations: int | None = None
    evaluations: int | None = None
    target: float | None = None
    stagnation: int | None = None


@dataclass(frozen=True)
class DriverSettings:
    kind: str                        # a key of optimize.drivers.DRIVERS
    popsize: int
    stop: StopRules
    sigma0: float = 0.2              # cma: initial step, in units of each parameter's scale
    restarts: int = 0                # cma: restarts after convergence (population grows)
    restart_strategy: str = "ipop"   # cma: "ipop" | "bipop"


class Driver:
    kind = ""                            # its key in optimize.drivers.DRIVERS

    def __init__(self, stop: StopRules):
        self.stop_rules = stop
        self.generation = 0              # generations told so far
        self.evaluations = 0             # rollouts told so far
        self.best_x: np.ndarray | None = None
        self.best_f = math.inf
        self.best_generation = -1

    def ask(self) -> np.ndarray:
        """The next population, (lambda, D)."""
        raise NotImplementedError

    def _tell(self, X: np.ndarray, F: np.ndarray) -> None:
        raise NotImplementedError

    def _converged(self) -> str:
        """The driver's own reason to stop ("" = none)."""
        return ""

    def tell(self, X, F) -> None:
        X, F = np.asarray(X, float), np.asarray(F, float)
        if not np.isfinite(F).all():
            raise ValueError("fitness values must be finite")
        self._tell(X, F)
        i = int(np.argmin(F))
        if F[i] < self.best_f:
            self.best_x, self.best_f, self.best_generation = X[i].copy(), float(F[i]), self.generation
        self.generation += 1
        self.evaluations += len(F)

    def stop(self) -> str:
        """Why the run ends now: "generations", "evaluations", "target", "stagnation", the
        driver's own reason, or "" to continue."""
        rules = self.stop_rules
        if rules.target is not None and self.best_f <= rules.target:
            return "target"
        if rules.generations is not None and self.generation >= rules.generations:
            return "generations"
        if rules.evaluations is not None and self.evaluations >= rules.evaluations:
            return "evaluations"
        if rules.stagnation is not None and self.generation - 1 - self.best_generation >= rules.stagnation:
            return "stagnation"
        return self._converged()

    # --- checkpoints ---------------------------------------------------------------------

    def state(self) -> tuple[dict, dict]:
        """(arrays, attrs): this driver's state as data (see the module's doc)."""
        values = {"generation": self.generation, "evaluations": self.evaluations,
                  "best_x": self.best_x, "best_f": self.best_f,
                  "best_generation": self.best_generation,
                  "stop": {k: getattr(self.stop_rules, k) for k in STOP_RULES},
                  **self._state_values()}
        arrays, attrs = encode(values)
        return arrays, {"driver": self.kind, "versions": {m: version(m) for m in _VERSIONED},
                        **attrs}

    def _state_values(self) -> dict:
        """The subclass's own state: {name: value} for `encode`."""
        raise NotImplementedError

    def _restore(self, values: dict) -> None:
        """Put the subclass's own state (decoded `_state_values`) into this driver."""
        raise NotImplementedError

    @classmethod
    def from_state(cls, space, settings, seed: int, arrays: dict, attrs: dict) -> "Driver":
        """The driver that (space, settings, seed) make, in the state `state()` returned; BadState
        when the data is not a state of this driver (warns when numpy or cma changed since it
        was written: the resumed run then need not be bit-identical)."""
        if not isinstance(attrs, dict) or attrs.get("driver") != cls.kind:
            found = attrs.get("driver") if isinstance(attrs, dict) else None
            raise BadState(f"a state of driver {found!r}, not of the experiment's {cls.kind!r}")
        driver = cls(space, settings, seed)
        try:
            values = decode(arrays, attrs)
            driver._restore_base(values, len(space.names))
            driver._restore(values)
        except BadState:
            raise
        except (KeyError, TypeError, ValueError, IndexError, AttributeError, ArithmeticError) as exc:
            raise BadState(f"{type(exc).__name__}: {exc}") from None
        versions = attrs.get("versions")
        if isinstance(versions, dict):
            changed = [f"{m} {v} -> {version(m)}" for m, v in versions.items()
                       if m in _VERSIONED and version(m) != v]
            if changed:
                warnings.warn(f"checkpoint written with other library versions ({', '.join(changed)}); "
                              "the resumed run may differ from an uninterrupted one", stacklevel=2)
        return driver

    def _restore_base(self, values: dict, dim: int) -> None:
        self.generation = _count(values, "generation")
        self.evaluations = _count(values, "evaluations")
        self.best_generation = take(values, "best_generation", int)
        self.best_f = float(take(values, "best_f", float, int))
        self.best_x = None if values.get("best_x") is None else take_array(
            values, "best_x", "float64", (dim,))
        stop = take(values, "stop", dict)
        if set(stop) != set(STOP_RULES) or not all(
                v is None or (isinstance(v, (int, float)) and not isinstance(v, bool))
                for v in stop.values()):
            raise BadState(f"field stop: {stop!r} is not a set of stop rules")
        self.stop_rules = StopRules(**stop)


def _count(values: dict, name: str) -> int:
    n = take(values, name, int)
    if n < 0:
        raise BadState(f"field {name}: {n} < 0")
    return n
