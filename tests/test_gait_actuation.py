"""A gait file names the actuation it was calibrated with: every command runs it on that set
unless told otherwise, a set that lacks the controller's muscles is one line at load, and the
gaits `export --format gait` writes name theirs."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from gaits import toml_io
from gaits.builtin import GAIT_DIR
from gaits.errors import MusclegaitError
from gaits.library import load_gait
from gaits.muscles import MUSCLE_SETS
from optimize.actuation import build_model, muscle_set, needed_muscles
from optimize.cli import main
from optimize.experiment import parse_experiment
from optimize.run import prepare, stored_setup
from storage.reader import Run

ROOT = Path(__file__).parents[1]
REFLEX = GAIT_DIR / "reflex-wang2012-damping-2.toml"
SHIPPED = sorted(GAIT_DIR.glob("*.toml")) + sorted((ROOT / "experiments").glob("*/*.toml"))
GAIT_FILES = [p for p in SHIPPED if toml_io.load_toml(p).get("format") == "musclegait-gait/1"]
EVERY_CRITERION = "com_drop,heading,leg_crossing,non_foot_contact,diverged"


def simulate_json(capsys, *args) -> dict:
    capsys.readouterr()                          # what earlier commands printed
    assert main(["simulate", *map(str, args), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def one_line_error(capsys, args) -> str:
    capsys.readouterr()
    assert main([str(a) for a in args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    return err


@pytest.mark.parametrize("path", GAIT_FILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_shipped_gait_builds_on_the_actuation_it_names(path):
    """A calibration shipped as <gait>-<set>.toml names <set>; a reflex controller's set has
    every muscle its laws drive; the model builds on it."""
    gait = load_gait(path)
    suffix = next((s for s in sorted(MUSCLE_SETS, key=len, reverse=True) if path.stem.endswith(f"-{s}")), None)
    if suffix and path.parent == GAIT_DIR:
        assert gait.actuation == suffix
    mset = muscle_set(gait, gait.actuation)
    assert set(needed_muscles(gait.controller)) <= {m.name for m in (mset.muscles if mset else ())}
    model = build_model(gait, mset, engine="numpy")
    assert (model.muscles is None) == (gait.actuation == "torque")


def test_musclegait_simulate_the_reflex_gait_20_s_walks_without_actuation(capsys):
    """The issue's command (compiled engine: 20 s of walking in a few seconds), with every
    failure criterion on; and it is the rollout --actuation wang2012-damping-2 gives."""
    out = simulate_json(capsys, REFLEX, "--duration", "20", "--failures", EVERY_CRITERION)
    assert out["survived"] and out["actuation"] == "wang2012-damping-2", out
    assert 0.7 <= out["mean_speed"] <= 1.5 and out["steps"] >= 20
    own = simulate_json(capsys, REFLEX, "--duration", "2")
    given = simulate_json(capsys, REFLEX, "--duration", "2", "--actuation", "wang2012-damping-2")
    assert own["distance"] == given["distance"] and own["feedback_torque"] == given["feedback_torque"]


@pytest.mark.parametrize("actuation, says", [
    ("torque", "and torque actuation has none (the gait's own actuation: wang2012-damping-2)"),
    ("muscle-56", "that the set muscle-56 lacks: lGLU, lHFL"),
])
def test_a_set_without_the_controller_s_muscles_is_one_line_naming_them(capsys, actuation, says):
    err = one_line_error(capsys, ["simulate", REFLEX, "--actuation", actuation, "--duration", "0.1"])
    assert says in err and "rTA" in err
    err = one_line_error(capsys, ["evaluate", REFLEX, "--actuation", actuation,
                                  "--scenarios", ROOT / "experiments/scenarios/reflex_heldout_noise.toml"])
    assert says in err


def test_a_set_lacking_some_of_the_muscles_names_only_those(tmp_path, capsys):
    """wang2012 with the left ankle torque-driven drops the muscles that cross only that joint
    (gaits.muscles: SOL and TA; GAS crosses the knee too)."""
    (tmp_path / "no-left-ankle.toml").write_text(
        'format = "musclegait-muscles/1"\nextends = "wang2012"\n'
        '[[actuation]]\njoint = "lAnkle"\nmode = "torque"\n')
    err = one_line_error(capsys, ["simulate", REFLEX, "--actuation", tmp_path / "no-left-ankle.toml"])
    assert err.endswith(" lacks: lSOL, lTA (the gait's own actuation: wang2012-damping-2)\n"), err


def test_an_experiment_runs_on_the_gait_s_actuation_unless_it_names_one():
    text = (f'gait = "{REFLEX}"\n[objective]\nfeedback_torque = 1.0\n'
            '[[parameters]]\nselect = "reflex.SOL.gain"\nbounds = [0.5, 2.0]\nrelative = "factor"\n'
            '[driver]\nkind = "cma"\nstop = { generations = 1 }\n')
    setup = prepare(parse_experiment(text, "x.toml"))
    assert setup.experiment.actuation == setup.spec.actuation == "wang2012-damping-2"
    with pytest.raises(MusclegaitError, match="x.toml: actuation: .*muscle-56 lacks: lGLU"):
        prepare(parse_experiment('actuation = "muscle-56"\n' + text, "x.toml"))


def test_a_run_keeps_the_actuation_it_ran_on_when_its_gait_file_changes(tmp_path):
    """An experiment that names no actuation runs on its gait's; the run file records it, so
    the stored experiment (resume, evaluate, export) runs on it even after the gait file
    names another set."""
    gait = tmp_path / "reflex.toml"
    gait.write_text(REFLEX.read_text())
    (tmp_path / "x.toml").write_text(
        f'gait = "{gait}"\nduration = 0.05\n[objective]\nfeedback_torque = 1.0\n'
        '[[parameters]]\nselect = "reflex.SOL.gain"\nbounds = [0.5, 2.0]\nrelative = "factor"\n'
        '[driver]\nkind = "cma"\npopsize = 2\nstop = { generations = 1 }\n')
    run = tmp_path / "r.h5"
    assert main(["optimize", str(tmp_path / "x.toml"), "--backend", "serial", "--quiet",
                 "--engine", "numpy", "--out", str(run)]) == 0
    meta = Run(run).meta
    assert meta["meta"]["actuation"] == "wang2012-damping-2"
    gait.write_text(REFLEX.read_text().replace('actuation = "wang2012-damping-2"', 'actuation = "wang2012"'))
    assert load_gait(gait).actuation == "wang2012"
    assert stored_setup(meta, run, "test").spec.actuation == "wang2012-damping-2"


@pytest.mark.parametrize("parameter, actuation", [
    ("pd.lKnee.kp", "muscle-56"),                         # the run's set, by name
    ("muscle.lKnee_*.fmax", "cand-muscles.toml"),         # its own set, written beside it
])
def test_an_exported_gait_names_its_actuation_and_runs_on_it(tmp_path, capsys, monkeypatch, parameter,
                                                              actuation):
    run = tmp_path / "r.h5"
    assert main(["optimize", str(ROOT / "experiments/fwalk_muscle56_cma.toml"), "--backend", "serial",
                 "--generations", "1", "--set", "duration=0.05", "--set", "driver.popsize=2",
                 "--set", f'parameters=[{{select = "{parameter}", bounds = [0.5, 2.0], '
                 'relative = "factor"}]', "--quiet", "--out", str(run)]) == 0
    assert Run(run).meta["meta"]["actuation"] == "muscle-56"
    (tmp_path / "out").mkdir()
    gait_file = tmp_path / "out" / "cand.toml"
    assert main(["export", str(run), "--rollout", "0", "--format", "gait", "--out", str(gait_file)]) == 0
    assert toml_io.load_toml(gait_file)["actuation"] == actuation
    monkeypatch.chdir(tmp_path)                  # from another folder: a set file is found beside it
    out = simulate_json(capsys, "out/cand.toml", "--duration", "0.05", "--engine", "numpy")
    assert out["actuation"] == (actuation if actuation == "muscle-56" else str(Path("out") / actuation))


def test_a_gait_s_actuation_is_checked_at_load(tmp_path):
    text = REFLEX.read_text()
    for value, says in [("muscle", "actuation: expected torque, a muscle set"),
                        ("missing.toml", "actuation: no muscle-set file")]:
        (tmp_path / "g.toml").write_text(text.replace('actuation = "wang2012-damping-2"', f'actuation = "{value}"'))
        with pytest.raises(MusclegaitError, match=says) as err:
            load_gait(tmp_path / "g.toml")
        assert "\n" not in str(err.value)
