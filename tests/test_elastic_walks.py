"""End to end: the gaits calibrated on Millard et al. 2013's elastic tendon walk 20 s with every
failure criterion on both engines (docs/muscles.md and docs/controllers.md give their figures):
the SimBiCon muscle fWalk on muscle-56-elastic-damping-2 and the reflex gait (Geyer & Herr
2010) on wang2012-elastic-damping-2, each on the set its file names."""
from __future__ import annotations

from pathlib import Path

import pytest

from optimize.simulation import simulate

FAILURES = ("com_drop", "heading", "leg_crossing", "non_foot_contact", "diverged")
GAITS = Path(__file__).parents[1] / "gaits" / "bipv2"


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["compiled", "numpy"])
def test_the_elastic_muscle_fwalk_walks_20_s(engine):
    """`fWalk` on muscle-56-elastic-damping-2 loads its shipped calibration (gaits.builtin)."""
    out = simulate("fWalk", duration=20.0, actuation="muscle-56-elastic-damping-2",
                   failures=FAILURES, engine=engine)
    assert out["calibrated"] == "fwalk-muscle-56-elastic-damping-2.toml"
    assert out["survived"], out
    assert 0.7 <= out["mean_speed"] <= 1.4 and out["steps"] >= 25


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["compiled", "numpy"])
def test_the_elastic_reflex_gait_walks_20_s(engine):
    out = simulate(str(GAITS / "reflex-wang2012-elastic-damping-2.toml"), duration=20.0,
                   actuation="wang2012-elastic-damping-2", failures=FAILURES, engine=engine)
    assert out["survived"], out
    assert 0.7 <= out["mean_speed"] <= 1.5 and out["steps"] >= 20
