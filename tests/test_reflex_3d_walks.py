"""End to end: the 3D reflex gait (Geyer & Herr 2010's sagittal laws with Song & Geyer 2015's
frontal hip abductor / adductor laws) calibrated on h1922-elastic walks 20 s with every failure
criterion on both engines, its legs muscle-driven in both planes (docs/controllers.md gives its
figures and the calibration, experiments/reflex_h1922_elastic_cma.toml)."""
from __future__ import annotations

from pathlib import Path

import pytest

from optimize.simulation import simulate

FAILURES = ("com_drop", "heading", "leg_crossing", "non_foot_contact", "diverged")
GAIT = Path(__file__).parents[1] / "gaits" / "bipv2" / "reflex-h1922-elastic.toml"


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["compiled", "numpy"])
def test_the_3d_reflex_gait_walks_20_s(engine):
    out = simulate(str(GAIT), duration=20.0, actuation="h1922-elastic", failures=FAILURES,
                   engine=engine)
    assert out["survived"], out
    assert 0.7 <= out["mean_speed"] <= 1.5 and out["steps"] >= 20
