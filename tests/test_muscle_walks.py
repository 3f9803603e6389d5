"""End to end: the muscle-driven fWalk walks 20 s with every failure criterion on (issue 9),
fully muscle-driven and in the report's partial configurations and the Wang 2012 set."""
from __future__ import annotations

import pytest

from optimize.simulation import simulate

FAILURES = ("com_drop", "heading", "leg_crossing", "non_foot_contact", "diverged")


@pytest.mark.slow
@pytest.mark.parametrize("actuation", ["muscle-56", "muscle-56-but-hips", "muscle-56-but-back",
                                       "muscle-56-damping-2", "wang2012"])
def test_muscle_driven_fwalk_walks_20_s(actuation):
    out = simulate("fWalk", duration=20.0, actuation=actuation, failures=FAILURES)
    assert out["survived"], out
    assert 0.7 <= out["mean_speed"] <= 1.4
    assert out["steps"] >= 25


@pytest.mark.slow
def test_the_person_like_calibration_walks_like_its_figures():
    """fWalk's calibration for muscle-56-damping-2 (joint damper 2 N m s/rad), fitted to
    subject01, walks 20 s with every criterion, its hip flexion within 3 deg RMS of the
    subject's and its knee at r > 0.9 (docs/muscles.md gives the figures)."""
    import simkit
    from gaits.builtin import gait_for
    from gaits.library import load_gait
    from optimize.actuation import build_model, muscle_set
    from optimize.failures import FAILURES as CRITERIA, make_monitors
    from storage import analysis
    gait = load_gait(gait_for("fWalk", "muscle-56-damping-2")[0])
    model = build_model(gait, muscle_set(gait, "muscle-56-damping-2"))
    res, = simkit.rollout(model, [gait.controller], 20.0, record=simkit.Record(("q_qd", "contact"), 100.0),
                          monitors=make_monitors({n: CRITERIA[n].settings for n in FAILURES}, model))
    assert not res.failure, res.failure
    out = analysis.compare(analysis.trajectory_gait(gait.biped, res.trajectory, "person"),
                           analysis.reference_gait(), settle=2.0, coordinates=["hip_flexion", "knee_angle"])
    c = out["coordinates"]
    assert max(c["hip_flexion"][s]["rms"] for s in analysis.SIDES) < 3.0
    assert min(c["knee_angle"][s]["r"] for s in analysis.SIDES) > 0.9


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["compiled", "numpy"])
def test_the_calibrated_reflex_gait_walks_20_s(engine):
    """The reflex controller's calibration (Geyer & Herr 2010 on wang2012's leg muscles, a
    2 N m s/rad joint damper, gaits/bipv2/reflex-wang2012-damping-2.toml) walks 20 s with every
    failure criterion on both engines, at walking speed (docs/controllers.md gives its figures)."""
    from pathlib import Path
    gait = Path(__file__).parents[1] / "gaits" / "bipv2" / "reflex-wang2012-damping-2.toml"
    out = simulate(str(gait), duration=20.0, actuation="wang2012-damping-2", failures=FAILURES,
                   engine=engine)
    assert out["survived"], out
    assert 0.7 <= out["mean_speed"] <= 1.5 and out["steps"] >= 20
