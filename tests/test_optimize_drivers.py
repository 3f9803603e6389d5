"""Drivers: CMA-ES equals plain pycma, private RNGs, restarts, random search grid, stop rules,
checkpoints as data that resume bit-identically (every driver of the registry)."""
import json
import math
import os
import re
import subprocess
import sys

import cma
import numpy as np
import pytest

from optimize.drivers import DRIVERS, BadState, DriverSettings, StopRules
from optimize.params import Param, ParamSpace


def space(dim=4, precision=0.0, bound=5.0):
    return ParamSpace([Param(f"p{i}", -bound, bound, 1.0 + 0.5 * i, 2.0 + i, precision, ())
                       for i in range(dim)])


def rastrigin(X):
    X = np.asarray(X)
    return 10 * X.shape[1] + np.sum(X**2 - 10 * np.cos(2 * np.pi * X), axis=1)


def settings(kind, popsize=6, restarts=0, strategy="ipop", **stop):
    stop = StopRules(**(stop or {"generations": 1000}))
    if kind == "cma":
        return DriverSettings(kind, popsize, stop, sigma0=0.3, restarts=restarts, restart_strategy=strategy)
    return DriverSettings(kind, popsize, stop)


def generations(driver, n):
    """Run n generations on Rastrigin; the populations asked, (n, lambda, D)."""
    asked = []
    for _ in range(n):
        X = driver.ask()
        driver.tell(X, rastrigin(X))
        asked.append(X)
    return asked


def test_cma_asks_what_plain_pycma_asks():
    s = space()
    driver = DRIVERS["cma"](s, settings("cma"), seed=11)
    es = cma.CMAEvolutionStrategy(list(s.x0), 0.3, {
        "seed": 11, "popsize": 6, "bounds": [list(s.lower), list(s.upper)],
        "BoundaryHandler": cma.BoundTransform, "CMA_stds": list(s.scale), "maxiter": math.inf,
        "maxfevals": math.inf, "verbose": -9, "verb_log": 0})
    for X in generations(driver, 15):
        Y = np.array(es.ask())
        es.tell(list(Y), list(rastrigin(Y)))
        assert np.array_equal(X, Y)


def global_rng_state():
    name, keys, pos, has_gauss, gauss = np.random.get_state()
    return keys.tobytes(), pos, has_gauss, gauss


@pytest.mark.parametrize("kind", DRIVERS)
def test_drivers_leave_the_global_numpy_rng_alone(kind):
    np.random.seed(5)
    before = global_rng_state()
    driver = DRIVERS[kind](space(), settings(kind), seed=1)
    asked = generations(driver, 3)
    assert global_rng_state() == before
    np.random.seed(99)                                 # reseeding the global RNG changes nothing
    again = generations(DRIVERS[kind](space(), settings(kind), seed=1), 3)
    assert all(np.array_equal(a, b) for a, b in zip(asked, again))


@pytest.mark.parametrize("kind", DRIVERS)
def test_same_seed_same_sequence_other_seed_other(kind):
    a, b, c = (DRIVERS[kind](space(), settings(kind), seed=s) for s in (3, 3, 4))
    xa, xb, xc = generations(a, 5), generations(b, 5), generations(c, 5)
    assert all(np.array_equal(p, q) for p, q in zip(xa, xb))
    assert not np.array_equal(xa[0], xc[0])


@pytest.mark.parametrize("kind", DRIVERS)
def test_a_fresh_process_asks_the_same_with_the_smallest_seed(kind):
    script = ("import sys; sys.path.insert(0, sys.argv[1]); import test_optimize_drivers as t; "
              f"print(t.DRIVERS[{kind!r}](t.space(), t.settings({kind!r}), seed=1).ask().tobytes().hex())")
    out = subprocess.run([sys.executable, "-c", script, os.path.dirname(__file__)],
                         capture_output=True, text=True, check=True).stdout.strip()
    assert out == DRIVERS[kind](space(), settings(kind), seed=1).ask().tobytes().hex()


def test_cma_rejects_pycma_s_clock_seed():
    with pytest.raises(ValueError, match="seeds start at 1"):
        DRIVERS["cma"](space(), settings("cma"), seed=0)


CHECKPOINT_CASES = [("cma", {}), ("random", {}), ("cma", {"restarts": 3, "strategy": "ipop"}),
                    ("cma", {"restarts": 3, "strategy": "bipop"})]


def through_a_file(driver, kind, extra, seed=7, where=None):
    """The driver as `resume` gets it back: its state() with the attributes through JSON text."""
    arrays, attrs = driver.state()
    return DRIVERS[kind].from_state(where or space(), settings(kind, **extra), seed, arrays,
                                    json.loads(json.dumps(attrs)))


@pytest.mark.parametrize("kind, extra", CHECKPOINT_CASES, ids=["cma", "random", "ipop", "bipop"])
def test_checkpoint_resumes_bit_identically(kind, extra):
    n = 260 if extra else 20                           # restarts happen after ~190 generations
    straight = DRIVERS[kind](space(), settings(kind, **extra), seed=7)
    full = generations(straight, n)
    first = DRIVERS[kind](space(), settings(kind, **extra), seed=7)
    part = generations(first, n // 2)
    resumed = through_a_file(first, kind, extra)
    part += generations(resumed, n - n // 2)
    assert all(np.array_equal(p, q) for p, q in zip(full, part))
    assert resumed.best_f == straight.best_f and np.array_equal(resumed.best_x, straight.best_x)
    if extra:
        assert straight.restarts_left < 3 and len({len(X) for X in full}) > 1   # population grew


def es_data(es) -> dict:
    """Every data field reachable from a pycma ES ({path: value}; arrays as (dtype, shape,
    bytes), the RandomState as its state), and which paths are one object, leaving out pycma's
    wall-clock timers, its logger, its options (made from the driver's settings) and fields
    nothing reads back (`_tell2_args`, a record of tell's arguments; `sigma_vec._parameters`, a
    cache of values computed from options; `_stall_sigma_change_on_divergence_events`, "for
    the record only")."""
    out, first_path = {}, {}

    def walk(o, path):
        if any(skip in path for skip in ("timer", "logger", "_tell2_args", "sigma_vec._parameters",
                                         "_stall_sigma_change_on_divergence_events", "inputargs",
                                         ".es", ".opts", "_es_opts", "params['options']")):
            return
        if isinstance(o, range):
            out[path] = ("range", o.start, o.stop, o.step)
            return
        if isinstance(o, (bool, int, float, str, type(None), np.generic)):
            out[path] = (type(o).__name__ if not isinstance(o, float) else "float", o)
            return
        if id(o) in first_path:
            out[path] = ("same object as", first_path[id(o)])
            return
        first_path[id(o)] = path
        if isinstance(o, np.ndarray):
            out[path] = (o.dtype.str, o.shape, o.tobytes())
        elif isinstance(o, (list, tuple, dict)):
            items = o.items() if isinstance(o, dict) else enumerate(o)
            out[path] = (type(o).__name__, len(o))
            for k, x in items:
                walk(x, f"{path}[{k!r}]")
            for k, x in getattr(o, "__dict__", {}).items():
                walk(x, f"{path}.{k}")
        elif isinstance(o, np.random.RandomState):
            state = o.get_state()
            out[path] = (state[1].tobytes(), *state[2:])
        elif type(o).__name__ == "method":
            walk(o.__self__, f"{path}.__self__")
        elif hasattr(o, "__dict__") and not callable(o) or type(o).__module__.startswith("cma"):
            out[path] = type(o).__qualname__
            for k, x in vars(o).items():
                walk(x, f"{path}.{k}")
    walk(es, "es")
    return out


def corner(X):
    """Its optimum outside the box: the mean runs into the bounds."""
    return np.sum((np.asarray(X) - 9.0) ** 2, axis=1)


def plateau(X):
    """Coarse steps: whole populations of equal fitness (pycma's flat-fitness handling)."""
    return np.round(np.sum(np.asarray(X) ** 2, axis=1), 0)


@pytest.mark.parametrize("dim, popsize", [(4, 6), (10, 6), (5, 4)])
@pytest.mark.parametrize("f", [rastrigin, corner, plateau])
@pytest.mark.parametrize("at", [1, 7, 60])
def test_a_resumed_es_holds_every_field_of_the_uninterrupted_one(f, at, dim, popsize):
    """Not only the asks: every data field of pycma's ES (covariance, paths, histories the
    termination criteria read, counters, the RandomState) equals the uninterrupted ES's, right
    after resuming and 40 generations on (or up to pycma's stop: the plateau's flat fitness ends
    it after 17), and so does which fields are one object. (In 10-D pycma's recombination
    weights change in the last bit at each tell; under 6 it mirrors the worst samples.)"""
    def run(driver, n):
        for _ in range(n):
            if driver.stop():
                break
            X = driver.ask()
            driver.tell(X, f(X))
    where = space(dim, bound=10.0)
    straight = DRIVERS["cma"](where, settings("cma", popsize), seed=3)
    run(straight, at)
    resumed = through_a_file(straight, "cma", {"popsize": popsize}, seed=3, where=where)
    assert es_data(resumed.es) == es_data(straight.es)
    run(straight, 40), run(resumed, 40)
    assert es_data(resumed.es) == es_data(straight.es)
    assert resumed.generation == straight.generation >= min(at, 17) and resumed.stop() == straight.stop()


@pytest.mark.parametrize("kind", ["cma", "random"])
def test_identical_runs_store_identical_states(kind):
    """Two identical runs store the same checkpoint, array for array (pycma's wall-clock timers,
    which no result reads, are not part of it)."""
    a, b = (DRIVERS[kind](space(), settings(kind), seed=7) for _ in range(2))
    for _ in range(5):
        generations(a, 1), generations(b, 1)
        (arrays_a, attrs_a), (arrays_b, attrs_b) = a.state(), b.state()
        assert json.dumps(attrs_a) == json.dumps(attrs_b) and arrays_a.keys() == arrays_b.keys()
        assert all(np.array_equal(arrays_a[k], arrays_b[k]) and arrays_a[k].dtype == arrays_b[k].dtype
                   for k in arrays_a)
    assert np.array_equal(through_a_file(a, kind, {}).ask(), through_a_file(b, kind, {}).ask())


def test_a_checkpoint_holds_only_data():
    """Arrays of numbers and JSON: the RNG states as integers, no object of any class."""
    driver = DRIVERS["cma"](space(), settings("cma", restarts=1), seed=7)
    generations(driver, 3)
    arrays, attrs = driver.state()
    assert all(isinstance(a, np.ndarray) and a.dtype.kind in "fiub" for a in arrays.values())
    assert json.loads(json.dumps(attrs, allow_nan=True)) == attrs
    assert arrays["es.rng.key"].dtype == np.uint32 and arrays["es.rng.key"].shape == (624,)
    assert isinstance(attrs["fields"]["rng"]["state"]["state"], int)          # PCG64's 128 bits
    for name in ("es.mean", "es.sigma", "es.C", "es.B", "es.D", "es.pc", "es.adapt_sigma.ps"):
        assert arrays[name].dtype == np.float64
    assert attrs["fields"]["es.countiter"] == 3 and attrs["aliases"]["es.sm.C"] == "es.C"


BAD_STATES = {
    "other driver": (lambda arrays, attrs: attrs.update(driver="random"), "driver 'random'"),
    "mean too short": (lambda arrays, attrs: arrays.update({"es.mean": np.zeros(3)}),
                       "field es.mean: float64 array of shape (3,)"),
    "text for a number": (lambda arrays, attrs: attrs["fields"].update({"es.countiter": "5"}),
                          "field es.countiter: str, expected a number"),
    "no generation count": (lambda arrays, attrs: attrs["fields"].pop("generation"),
                            "no field generation"),
    "rng key cut": (lambda arrays, attrs: arrays.update({"es.rng.key": arrays["es.rng.key"][:9]}),
                    "field es.rng.key: uint32 array of shape (9,)"),
    "kind of no array": (lambda arrays, attrs: attrs["kinds"].update(ghost="array"),
                         "kinds"),
    "alias to nothing": (lambda arrays, attrs: attrs["aliases"].update({"es.B": "nothing"}),
                         "alias of 'nothing'"),
    "pycma chokes": (lambda arrays, attrs: attrs["kinds"].update({"es.fit.hist": "array"}),
                     "pycma cannot continue from it (AttributeError"),      # a list, not an array
}


@pytest.mark.parametrize("case", BAD_STATES)
def test_a_state_that_no_driver_wrote_is_a_bad_state(case):
    driver = DRIVERS["cma"](space(), settings("cma"), seed=7)
    generations(driver, 5)
    arrays, attrs = driver.state()
    attrs = json.loads(json.dumps(attrs))
    edit, message = BAD_STATES[case]
    edit(arrays, attrs)
    with pytest.raises(BadState, match=re.escape(message)):
        DRIVERS["cma"].from_state(space(), settings("cma"), 7, arrays, attrs)


def test_ipop_and_bipop_restart_after_convergence():
    for strategy in ("ipop", "bipop"):
        driver = DRIVERS["cma"](space(), settings("cma", restarts=2, strategy=strategy, evaluations=30000), 2)
        while not driver.stop():
            generations(driver, 1)
        assert driver.stop().startswith("cma: ") and driver.restarts_left == 0
        assert len(driver.runs) == 2
        assert driver.best_f <= min(rastrigin([driver.best_x]))      # the best over all runs


def test_random_search_draws_on_the_precision_grid():
    s = ParamSpace([Param("a", 0.1, 1.0, 0.5, 1.0, 0.25, ()), Param("b", -1.0, 1.0, 0.0, 1.0, 0.0, ()),
                    Param("c", 2.0, 3.0, 2.5, 1.0, 0.1, ())])
    driver = DRIVERS["random"](s, settings("random", popsize=4000), seed=0)
    X = driver.ask()
    assert X.shape == (4000, 3)
    values, counts = np.unique(X[:, 0], return_counts=True)
    assert values.tolist() == [0.25, 0.5, 0.75, 1.0] and counts.min() > 900     # uniform on the grid
    assert np.allclose(X[:, 2] / 0.1, np.round(X[:, 2] / 0.1)) and len(np.unique(X[:, 2])) == 11
    assert X[:, 2].min() >= 2.0 - 1e-12 and X[:, 2].max() <= 3.0 + 1e-12
    assert len(np.unique(X[:, 1])) == 4000 and -1 <= X[:, 1].min() and X[:, 1].max() < 1


@pytest.mark.parametrize("rule, fitness, stops_after, reason", [
    ({"generations": 3}, [5, 4, 3, 2, 1], 3, "generations"),
    ({"evaluations": 13}, [5, 4, 3, 2, 1], 3, "evaluations"),       # 6 rollouts per generation
    ({"generations": 9, "target": 2.5}, [5, 4, 3, 2, 1], 4, "target"),
    ({"generations": 9, "stagnation": 2}, [5, 4, 4.5, 4, 6, 1], 4, "stagnation"),   # 4.5, 4: no gain
])
def test_stop_rules(rule, fitness, stops_after, reason):
    driver = DRIVERS["random"](space(), settings("random", **rule), seed=0)
    for g, f in enumerate(fitness):
        if driver.stop():
            break
        driver.tell(driver.ask(), np.full(6, float(f)))
    assert (driver.generation, driver.stop()) == (stops_after, reason)


def test_tell_rejects_non_finite_fitness():
    driver = DRIVERS["cma"](space(), settings("cma"), seed=1)
    with pytest.raises(ValueError, match="finite"):
        driver.tell(driver.ask(), [1.0, 2.0, np.nan, 1.0, 1.0, 1.0])


def test_loading_a_checkpoint_of_other_library_versions_warns():
    driver = DRIVERS["random"](space(), settings("random"), seed=0)
    arrays, attrs = driver.state()
    attrs["versions"]["cma"] = "0.0.1"
    with pytest.warns(UserWarning, match="cma 0.0.1 ->"):
        DRIVERS["random"].from_state(space(), settings("random"), 0, arrays, attrs)
