"""Rollouts end to end: batch identity, pushes, and the seven bipV2 gaits walking."""
import dataclasses

import numpy as np
import pytest

import simkit
from gaits.library import load_gait
from optimize.failures import FAILURES, make_monitors


def monitors(model):
    return make_monitors({n: FAILURES[n].settings for n in ("com_drop", "heading", "diverged")}, model)


def scaled_gains(controller, factor):
    pd = tuple(dataclasses.replace(g, kp=g.kp * factor, kd=g.kd * factor) for g in controller.pd)
    return dataclasses.replace(controller, pd=pd)


@pytest.fixture(scope="module")
def fwalk():
    gait = load_gait("fWalk")
    return gait, simkit.build(gait)


def test_row_of_a_batch_equals_the_single_run_bit_for_bit(fwalk):
    """B = 64 bipeds with different gains; rows 0 and 41 equal their B = 1 runs over 2 s."""
    gait, model = fwalk
    factors = np.linspace(0.9, 1.1, 64)
    batch = [scaled_gains(gait.controller, f) for f in factors]
    rec = simkit.Record(groups=("q_qd",), rate_hz=50)
    many = simkit.rollout(model, batch, 2.0, record=rec)
    for i in (0, 41):
        one = simkit.rollout(model, [batch[i]], 2.0, record=rec)[0]
        assert np.array_equal(many[i].trajectory["q"], one.trajectory["q"])
        assert np.array_equal(many[i].trajectory["qd"], one.trajectory["qd"])
    assert not np.array_equal(many[0].trajectory["q"], many[41].trajectory["q"])


def test_a_sideways_push_moves_the_walker_sideways(fwalk):
    gait, model = fwalk
    rec = simkit.Record(groups=("com",), rate_hz=100)
    push = simkit.Push("torso", (150.0, 0.0, 0.0), start=1.0, duration=0.1)
    base, pushed = (simkit.rollout(model, [gait.controller], 1.6, record=rec, pushes=p)[0]
                    for p in ((), (push,)))
    before = base.trajectory["time"] < 1.0
    assert np.array_equal(base.trajectory["com"][before], pushed.trajectory["com"][before])
    dx = pushed.trajectory["com"][-1, 0] - base.trajectory["com"][-1, 0]
    assert dx > 0.02                                   # pushed toward +x


def test_fwalk_walks_20_seconds(fwalk):
    """SimBiCon's fWalk: no fall for 20 s, COM above 0.9 x start, heading within 45°, 0.8–1.4 m/s."""
    gait, model = fwalk
    res = simkit.rollout(model, [gait.controller], 20.0, monitors=monitors(model))[0]
    assert res.failure == "", f"{res.failure} at {res.failure_time}"
    assert res.stats["min_com_ratio"] >= 0.9
    assert res.stats["max_heading_deviation"] < np.radians(45)
    assert 0.8 <= res.stats["mean_speed"] <= 1.4
    assert res.steps >= 25


# gait: (lowest, highest) mean forward speed over 10 s: what its name says
GAIT_SPEEDS = {"iWalk": (-0.2, 0.2), "bWalk": (-1.2, -0.3), "fJog": (1.2, 2.5),
               "fJollyJog": (1.0, 2.5), "sadWalk": (0.5, 1.5), "stylizedWalk": (0.5, 1.5)}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(GAIT_SPEEDS))
def test_gait_runs_10_seconds_and_does_what_its_name_says(name):
    gait = load_gait(name)
    model = simkit.build(gait)
    res = simkit.rollout(model, [gait.controller], 10.0, monitors=monitors(model))[0]
    assert res.failure == "", f"{res.failure} at {res.failure_time}"
    lo, hi = GAIT_SPEEDS[name]
    assert lo <= res.stats["mean_speed"] <= hi
    assert res.steps >= 10


def test_fwalk_recovers_from_a_sideways_push(fwalk):
    """150 N on the torso for 0.1 s (the walker survives up to ~225-250 N: docs/simulate.md)."""
    gait, model = fwalk
    push = simkit.Push("torso", (150.0, 0.0, 0.0), start=2.0, duration=0.1)
    res = simkit.rollout(model, [gait.controller], 6.0, monitors=monitors(model), pushes=(push,))[0]
    assert res.failure == "", f"{res.failure} at {res.failure_time}"
    assert res.stats["mean_speed"] > 0.8
