"""subject01's own body (gaits/subject01, `musclegait import-osim` of his scaled gait2392 model)
under SimBiCon's torque fWalk moved onto it by joint roles (docs/import-osim.md): the shipped
files are what the importer and the role map make today, the controller finds his hips and
feet under OpenSim's names, it walks with every failure criterion (3 s here, 20 s on both
engines in the slow tests), and `export-osim` gives OpenSim back his coordinates' names with
his bodies where his own model puts them. The calibrated gait (gaits/subject01/fwalk-calibrated.toml)
comes of two calibrations: experiments/subject01_fwalk_limits_cma.toml from fwalk.toml, then the
push-off stage experiments/subject01_fwalk_pushoff_cma.toml from its start file (the first's best
with even gains); each changes only its experiment's parameters, within their bounds, and the
result walks 20 s on both engines closer to his trial (`musclegait compare`)."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import simkit
from gaits.builtin import GAIT_DIR
from gaits.library import load_biped, load_gait
from gaits.muscles import load_muscles
from gaits.schema import resolve_joint
from optimize.cli import main
from optimize.experiment import load_experiment
from optimize.params import ParamSpace
from optimize.simulation import simulate
from simkit.control.structure import compile_spec
from storage.analysis import MAPPING, compare_run
from storage.interop import mot
from storage.interop.osim_import import import_osim
from storage.interop.osim_import.gait import transfer

SUBJECT = GAIT_DIR.parent / "subject01"
GAIT = SUBJECT / "fwalk.toml"
CALIBRATED = SUBJECT / "fwalk-calibrated.toml"
EXPERIMENTS = GAIT_DIR.parents[1] / "experiments"
LIMITS = EXPERIMENTS / "subject01_fwalk_limits_cma.toml"
PUSHOFF = EXPERIMENTS / "subject01_fwalk_pushoff_cma.toml"
PUSHOFF_START = EXPERIMENTS / "subject01" / "fwalk-pushoff-start.toml"
MODEL = GAIT_DIR.parent / "reference" / "subject01.osim"
TRIAL = GAIT_DIR.parent / "reference" / "subject01_walk1_ik.mot"
# fwalk.toml's RMS (deg) against his trial over 20 s, the worse side (docs/import-osim.md)
FWALK_RMS = {"hip_flexion": 13.1, "knee_angle": 12.2, "ankle_angle": 8.4}
FAILURES = ("com_drop", "heading", "leg_crossing", "non_foot_contact", "diverged")


def test_the_shipped_body_is_a_fresh_import():
    im = import_osim(MODEL)
    biped = load_biped(SUBJECT / "biped.toml")
    assert biped == im.biped
    assert load_muscles(SUBJECT / "muscles.toml", biped) == im.muscles
    shipped = (SUBJECT / "import-report.txt").read_text()
    assert shipped.startswith("gaits/reference/subject01.osim: ")    # the command's argument
    assert shipped.split("\n", 1)[1] == im.report().split("\n", 1)[1] + "\n"


def test_the_shipped_gait_is_fwalk_moved_by_joint_roles():
    shipped = load_gait(GAIT)
    moved = transfer(load_gait("fWalk"), shipped.biped, shipped.name)
    assert shipped.controller == moved.controller and shipped.biped == moved.biped
    names = {g.joint for g in shipped.controller.pd}
    assert names == {"root"} | {j.name for j in shipped.biped.joints}
    assert shipped.controller.gain("knee_l").kp == load_gait("fWalk").controller.gain("lKnee").kp


def test_swing_and_stance_roles_resolve_to_either_naming():
    assert [resolve_joint("SWING_hip", s) for s in ("left", "right")] == ["hip_r", "hip_l"]
    assert [resolve_joint("STANCE_knee", s) for s in ("left", "right")] == ["knee_l", "knee_r"]
    assert [resolve_joint("SWING_Hip", s) for s in ("left", "right")] == ["rHip", "lHip"]
    assert resolve_joint("back", "left") == "back"


def test_simbicon_finds_the_hips_from_the_feet():
    gait = load_gait(GAIT)
    model = simkit.build(gait, engine="numpy")
    spec = compile_spec(model, gait.controller)
    assert [model.joint_names[h] for h in spec.hips] == ["hip_l", "hip_r"]
    assert [model.body_names[f] for f in spec.feet] == ["calcn_l", "calcn_r"]


def test_it_walks_3_s_with_every_failure_criterion():
    out = simulate(str(GAIT), duration=3.0, failures=FAILURES, engine="numpy", metrics=True)
    assert out["survived"], out
    m = out["metrics"]
    assert out["steps"] >= 5 and 0.4 <= out["mean_speed"] <= 1.4
    assert 0 < m["toe_clearance"] < 0.05 and 0 <= m["slip"] < 0.05      # measured on calcn/toes


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["compiled", "numpy"])
def test_it_walks_20_s_with_every_failure_criterion(engine):
    out = simulate(str(GAIT), duration=20.0, failures=FAILURES, engine=engine)
    assert out["survived"], out
    assert out["steps"] >= 35 and 0.4 <= out["mean_speed"] <= 1.4


def _changed_only_by(experiment, base, gait):
    """`gait` is `base` with only `experiment`'s parameters changed, each within its bounds."""
    space = ParamSpace.build(base.controller, list(load_experiment(experiment).parameters))
    x = space.vector(gait.controller)
    assert np.all(x >= space.lower) and np.all(x <= space.upper)
    assert not np.allclose(x, space.x0)
    rebuilt = space.controller(base.controller, x)
    assert replace(rebuilt, name=gait.controller.name) == gait.controller
    assert gait.biped == base.biped


def _even_gains(gait):
    """Each joint's left and right PD gains are the same."""
    gains = {g.joint: (g.kp, g.kd) for g in gait.controller.pd}
    for joint, kpd in gains.items():
        if joint.endswith("_l"):
            assert gains[joint[:-1] + "r"] == kpd, joint


def test_the_calibrated_gait_is_fwalk_with_the_experiments_parameters():
    """Everything the two experiments do not optimize is fwalk.toml's (biped, start state, the
    lateral targets, the state count); every optimized value lies within its bounds; the
    push-off stage optimizes no gains, so its start's even ones stay even."""
    base, start, calibrated = load_gait(GAIT), load_gait(PUSHOFF_START), load_gait(CALIBRATED)
    assert load_experiment(PUSHOFF).gait == str(PUSHOFF_START.relative_to(EXPERIMENTS.parent))
    _changed_only_by(LIMITS, base, start)
    _changed_only_by(PUSHOFF, start, calibrated)
    _even_gains(start)
    assert calibrated.controller.pd == start.controller.pd


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["compiled", "numpy"])
def test_the_calibrated_gait_walks_20_s_closer_to_his_trial(engine, tmp_path):
    """Against his trial (strides after 2 s) it meets the goals (docs/import-osim.md): stride
    time within 5 % of his 1.224 s, r >= 0.9 and RMS <= 5 deg at hip, knee and ankle, each below
    fwalk.toml's measured RMS; the knee never hyper-extended by more than 1 deg (joint_limits),
    and the two sides' stance within 2 % of the stride of each other (the gains are even)."""
    out = simulate(str(CALIBRATED), duration=20.0, failures=FAILURES, engine=engine,
                   out=str(tmp_path / "s01.h5"))
    assert out["survived"], out
    result = compare_run(tmp_path / "s01.h5")
    ours = result["timing"]["ours"]
    assert abs(ours["stride_time"] / result["timing"]["reference"]["stride_time"] - 1) < 0.05
    assert abs(ours["l"]["stance_percent"] - ours["r"]["stance_percent"]) < 2.0
    joints = result["coordinates"]
    for side in ("l", "r"):
        assert joints["knee_angle"][side]["ours"]["max"] < 1.0       # gait2392: > 0 hyper-extends
        for stem, before in FWALK_RMS.items():
            got = joints[stem][side]
            assert got["r"] >= 0.9 and got["rms"] <= 5.0 and got["rms"] < before, (stem, side, got)


def test_export_osim_gives_back_his_coordinates_and_body_positions(tmp_path):
    """The exported model names OpenSim's coordinates; at 20 poses of his trial (our signs:
    storage.analysis.MAPPING) every body's centre of mass, relative to the pelvis's, lies within
    5 mm of where his own model puts it (the knee is a fitted hinge: 3.2 mm at worst). The
    exported model's ground has our axes (x left, z forward): OpenSim's (x, y, z) is our (z, y, -x)."""
    osim = pytest.importorskip("opensim", reason="the opensim package is not installed")
    out = tmp_path / "subject01.osim"
    assert main(["export-osim", str(SUBJECT / "biped.toml"), "--muscles", "torque", "-o", str(out)]) == 0
    ours, theirs = osim.Model(str(out)), osim.Model(str(MODEL))
    states = ours.initSystem(), theirs.initSystem()

    def coordinates(m):
        cs = m.getCoordinateSet()
        return [cs.get(i).getName() for i in range(cs.getSize())]
    assert sorted(coordinates(ours)) == sorted(coordinates(theirs))
    sign = {c: 1.0 for c in coordinates(theirs)}
    sign.update({f"{stem}_{s}": k for _, stem, k, _ in MAPPING for s in "lr"})
    trial = mot.read(TRIAL)
    worst = 0.0
    for row in np.linspace(0, len(trial.time) - 1, 20).astype(int):
        where = []
        for m, state, signed in zip((ours, theirs), states, (True, False)):
            cs = m.getCoordinateSet()
            for name, value in zip(trial.columns, trial.data[row]):
                v = value if name.endswith(("_tx", "_ty", "_tz")) else np.radians(value)
                cs.get(name).setValue(state, float(v * (sign[name] if signed else 1.0)), False)
            m.realizePosition(state)
            bodies = m.getBodySet()
            where.append({bodies.get(i).getName(): np.array(
                bodies.get(i).findStationLocationInGround(state, bodies.get(i).getMassCenter()).to_numpy())
                for i in range(bodies.getSize())})
        a, b = ({n: p[[2, 1, 0]] * (1.0, 1.0, -1.0) for n, p in where[0].items()}, where[1])
        for name in b:
            worst = max(worst, np.linalg.norm((a[name] - a["pelvis"]) - (b[name] - b["pelvis"])))
    assert worst < 0.005, worst
