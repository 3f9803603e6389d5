"""A warm start of the compiled engine loads its step from the cache without setting up Numba's
compiler (simkit/compiled/loading.py: the typing and lowering registries, 0.2-0.4 s of a start),
and the step it loads runs the same bits as the one built."""
import json
import subprocess
import sys

PROBE = """
import json, sys
import simkit
from gaits.library import load_gait
from simkit.state import reference_state
gait = load_gait("fWalk")
model = simkit.build(gait, engine="compiled")
s = reference_state(model, 1)
sim = simkit.engine.start(model, simkit.make_params(model, [gait.controller]), s.q, s.qd)
sim.run(400)
print(json.dumps({"built": sim.built, "q": sim.S.q.tolist(), "qd": sim.S.qd.tolist(),
                  "registries": [m for m in ("numba.np.linalg", "numba.np.arraymath",
                                             "numba.typed.typeddict") if m in sys.modules]}))
"""


def start_in_a_fresh_process() -> dict:
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, check=True,
                         timeout=900).stdout
    return json.loads(out.splitlines()[-1])


def test_a_warm_start_loads_the_step_without_the_compilers_registries_and_runs_the_same_bits():
    first = start_in_a_fresh_process()       # builds the torque-driven step if not cached yet
    second = start_in_a_fresh_process()
    assert not second["built"]
    assert second["registries"] == []        # what Numba's compiler set-up imports
    assert (second["q"], second["qd"]) == (first["q"], first["qd"])


def test_the_startup_bench_times_each_part_of_a_simulate_start():
    """optimize.bench.startup: every part of the command's start is timed in a fresh process,
    and the engine's start, loaded from the cache, is a part of the command's wall time."""
    from optimize.bench.startup import ROWS, startup
    start_in_a_fresh_process()               # the step built, if it was not (the bench times loads)
    result = startup("fWalk", "torque", duration=0.2, repeat=1)
    seconds = {name: row["median"] for name, row in result["seconds"].items()}
    assert set(seconds) == {"musclegait --help", *ROWS, "simulate"}
    assert all(s >= 0 for s in seconds.values()) and seconds["muscle TOML"] < seconds["gait TOML"]
    assert 0 < seconds["engine start"] < seconds["simulate"] and 0 < seconds["steps"] < seconds["rollout"]
