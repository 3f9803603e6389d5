"""Windows of observations: a rollout that hands its monitors and objective terms many instants
at once gives the same bits as one that observes one instant at a time (`window=1`), on both
engines, with rows that fail inside a window, turns, pushes, a sloped ground, every shipped
failure criterion and objective term, and a recorded trajectory."""

from pathlib import Path

import numpy as np
import pytest

import simkit
from gaits.library import load_gait
from optimize.actuation import build_model, muscle_set
from optimize.failures import FAILURES, make_monitors
from optimize.objectives import MEASURE_MISS, MUSCLE_OBJECTIVES, OBJECTIVES, TRACKING_MISS, Accumulator
from simkit.conditions import Conditions

GAITS = Path(__file__).resolve().parents[1] / "gaits" / "bipv2"
CRITERIA = ("com_drop", "heading", "leg_crossing", "non_foot_contact", "self_collision", "diverged")
SETTLE = {"tracking", "muscle_timing"}


def objective(model) -> dict:
    """Every shipped term, with its defaults (the whole-record ones settle after 0.3 s)."""
    out = {}
    for name, term in OBJECTIVES.items():
        if name in MUSCLE_OBJECTIVES and model.muscles is None:
            continue
        out[name] = {"weight": 1.0, **term.settings, **({"settle": 0.3} if name in SETTLE else {})}
    return out


def conditions():
    """Four bipeds: plain; turning at 0.4 s on a 3-degree slope; pushed over at 0.3 s (it falls
    inside a window); a noised start pushed back at 0.55 s."""
    return [Conditions(),
            Conditions(turn=(0.4, 0.5), slope=np.radians(3.0), friction=0.8),
            Conditions(pushes=(simkit.Push("torso", (500.0, 0.0, 0.0), start=0.3, duration=0.3),)),
            Conditions(pushes=(simkit.Push("torso", (0.0, 0.0, -600.0), start=0.55, duration=0.3),),
                       noise=(0.02, 0.05, 7))]


def run(model, controller, duration, window, monitors=None):
    cons = conditions()
    accumulator = Accumulator(objective(model), model, len(cons))
    groups = simkit.rollout_channel_groups(model)
    groups = tuple(g for g in groups if g not in simkit.channels.FAMILY_GROUPS)
    return simkit.rollout(
        model, [controller] * len(cons), duration, conditions=cons, window=window,
        monitors=make_monitors({n: FAILURES[n].settings for n in CRITERIA}, model) if monitors is None
        else monitors, accumulators=[accumulator], record=simkit.Record(groups, rate_hz=100.0))


def assert_same(a, b):
    for x, y in zip(a, b, strict=True):
        assert (x.failure, x.steps) == (y.failure, y.steps)
        assert x.duration == y.duration
        assert x.failure_time == y.failure_time or (np.isnan(x.failure_time) and np.isnan(y.failure_time))
        assert x.terms == y.terms and x.stats == y.stats
        assert x.trajectory.keys() == y.trajectory.keys()
        for k in x.trajectory:
            assert np.array_equal(x.trajectory[k], y.trajectory[k], equal_nan=True), k


@pytest.mark.parametrize("engine, gait, actuation, duration", [
    ("compiled", "fWalk", "torque", 3.0),
    ("compiled", GAITS / "fwalk-muscle-56-elastic-damping-2.toml", "muscle-56-elastic-damping-2", 2.0),
    ("numpy", "fWalk", "torque", 0.8)])
def test_windows_give_the_bits_of_one_instant_at_a_time(engine, gait, actuation, duration):
    gait = load_gait(gait)
    model = build_model(gait, muscle_set(gait, actuation), engine=engine)
    one = run(model, gait.controller, duration, window=1)
    assert one[2].failure and one[2].failure_time < duration       # some rows fail in a window
    assert one[0].failure == "" and one[0].terms["slip"] < MEASURE_MISS     # measured strides
    if duration >= 3.0:
        assert one[0].terms["tracking"] < TRACKING_MISS
    for window in (None, 7):
        assert_same(one, run(model, gait.controller, duration, window=window))


class OneAtATime:
    """com_drop as a user's monitor that takes one instant at a time (no `windowed`)."""
    name = "com_drop"

    def __init__(self, model):
        self.inner, self.times = FAILURES["com_drop"](model, **FAILURES["com_drop"].settings), []

    def __call__(self, model, obs):
        assert isinstance(obs.t, float) and obs.window_shape is None
        self.times.append(obs.t)
        return self.inner(model, obs)


def test_a_monitor_without_windows_sees_every_instant_alone():
    gait = load_gait("fWalk")
    model = build_model(gait, None, engine="compiled")
    mine = OneAtATime(model)
    others = make_monitors({n: FAILURES[n].settings for n in CRITERIA if n != "com_drop"}, model)
    slow = run(model, gait.controller, 1.0, window=None, monitors=[mine, *others])
    assert len(mine.times) == len(set(mine.times)) and np.all(np.diff(mine.times) > 0)
    assert len(mine.times) == 201                       # every 5 ms observation, 0 to 1 s
    fast = run(model, gait.controller, 1.0, window=None,
               monitors=make_monitors({n: FAILURES[n].settings for n in CRITERIA}, model))
    assert_same(slow, fast)


@pytest.mark.parametrize("engine", ["compiled", "numpy"])
def test_run_window_reaches_the_instants_of_consecutive_runs(engine):
    """Sim.run_window(seg) leaves in slot k the instant run(seg[k]) after run(seg[k-1])... reaches."""
    gait = load_gait("fWalk")
    model = simkit.build(gait, engine=engine)
    params = simkit.make_params(model, [gait.controller] * 2)
    s = simkit.state.from_gait_state(model, gait.controller.start)
    q, qd = np.repeat(s.q, 2, 0), np.repeat(s.qd, 2, 0)
    seg = [3, 10, 1, 10]
    win = simkit.engine.start(model, params, q, qd, targets=True).run_window(seg, targets=True)
    sim = simkit.engine.start(model, params, q, qd, targets=True)
    for k, n in enumerate(seg):
        swaps = sim.run(n, targets=True)
        d = sim.data
        assert win.t[k] == d.t and np.array_equal(win.swaps[k], swaps)
        for name in ("q", "qd", "com", "com_vel", "torque", "targets", "foot_force", "foot_cop"):
            assert np.array_equal(getattr(win, name)[k], getattr(d, name)), name
        for name in ("pos", "quat", "R", "vel", "omega", "joint_quat"):
            assert np.array_equal(getattr(win.kin, name)[k], getattr(d.kin, name)), name
        assert np.array_equal(win.stance[k], d.control.stance)
        assert np.array_equal(win.phase[k], d.control.phase)
        assert np.array_equal(win.desired_heading[k], sim.desired_heading)


def test_a_term_without_windows_gets_every_instant_alone(monkeypatch):
    """A user's term without `windowed` sees one instant a call, and its rollout's other terms
    and failures are those of the windowed rollout."""
    import optimize.objectives as objectives

    class Bounce(objectives.Term):
        name = "bounce"
        times = []

        def value(self, model, obs):
            assert isinstance(obs.t, float) and obs.window_shape is None
            Bounce.times.append(obs.t)
            return np.square(obs.com_vel[:, 1])

    monkeypatch.setitem(objectives.OBJECTIVES, "bounce", Bounce)
    gait = load_gait("fWalk")
    model = build_model(gait, None, engine="compiled")
    cons = conditions()

    def go(names):
        acc = Accumulator({n: {"weight": 1.0} for n in names}, model, len(cons))
        res = simkit.rollout(model, [gait.controller] * len(cons), 1.0, conditions=cons,
                             monitors=make_monitors({n: FAILURES[n].settings for n in CRITERIA}, model),
                             accumulators=[acc])
        return acc, res
    slow_acc, slow = go(["feedback_torque", "bounce"])
    fast_acc, fast = go(["feedback_torque"])
    assert not slow_acc.windowed and fast_acc.windowed
    assert len(Bounce.times) == 201 and np.all(np.diff(Bounce.times) > 0)      # 0 to 1 s, 5 ms apart
    for x, y in zip(slow, fast):
        assert (x.failure, x.duration, x.steps) == (y.failure, y.duration, y.steps)
        assert np.array_equal(x.failure_time, y.failure_time, equal_nan=True)
        assert x.terms["feedback_torque"] == y.terms["feedback_torque"]
        assert x.terms["bounce"] >= 0.0
