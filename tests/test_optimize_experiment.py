"""Experiment files: validation, one-line errors naming the key, --set overrides, shipped files."""
from pathlib import Path

import pytest

from gaits.errors import MusclegaitError
from optimize.experiment import DEFAULT_EXPERIMENT, load_experiment, parse_experiment
from optimize.run import prepare

EXPERIMENTS = sorted((Path(__file__).parents[1] / "experiments").glob("*.toml"))

MINIMAL = """
gait = "fWalk"
[objective]
feedback_torque = 1.0
[[parameters]]
select = "pd.lKnee.kp"
bounds = [100.0, 600.0]
[driver]
kind = "cma"
stop = { generations = 3 }
"""


def test_minimal_experiment_gets_documented_defaults():
    exp = parse_experiment(MINIMAL, "minimal.toml")
    assert exp.name == "minimal" and exp.actuation is None           # the gait's own:
    assert prepare(exp).experiment.actuation == "torque"             # fWalk's
    assert exp.duration == 10.0 and exp.dt == 0.0005 and exp.seed == 1
    assert exp.driver.popsize == 16 and exp.driver.sigma0 == 0.2 and exp.driver.restarts == 0
    assert exp.evaluator.backend == "process" and exp.evaluator.workers == 0
    assert set(exp.failures) == {"com_drop", "heading", "leg_crossing", "diverged"}
    assert exp.failures["com_drop"] == {"ratio": 0.9}
    assert exp.failures["heading"] == {"max_deviation_deg": 45.0}
    assert exp.objective == {"feedback_torque": {"weight": 1.0}}
    assert exp.text == MINIMAL


def test_term_and_failure_settings_tables():
    text = MINIMAL.replace("feedback_torque = 1.0", "feedback_torque = 1.0\n"
                           "target_speed = { weight = 2, speed = 1.3 }\neffort = 0.0")
    text += "[failures]\ncom_drop = { ratio = 0.8 }\nheading = false\nself_collision = true\n"
    exp = parse_experiment(text)
    assert exp.objective["target_speed"] == {"weight": 2.0, "speed": 1.3}
    assert "effort" not in exp.objective                       # weight 0: not computed
    assert exp.failures["com_drop"] == {"ratio": 0.8}
    assert "heading" not in exp.failures and "self_collision" in exp.failures


def test_overrides_are_toml_typed_and_recorded():
    exp = parse_experiment(MINIMAL, "m.toml", ["driver.popsize=4", "seed=7", "evaluator.backend=serial",
                                              'logging.groups=["com"]', "parameters.0.bounds=[50, 700]",
                                              "driver.stop.target=1e2"])
    assert exp.driver.popsize == 4 and exp.seed == 7 and exp.evaluator.backend == "serial"
    assert exp.logging.groups == ("com",) and exp.parameters[0].bounds == (50.0, 700.0)
    assert exp.driver.stop.target == 100.0
    assert exp.text.startswith("# m.toml with --set driver.popsize=4")
    assert parse_experiment(exp.text).driver.popsize == 4      # the stored text re-validates


BAD = [
    ("unknown top-level key", ["colour=1"], "colour: unknown key"),
    ("unknown driver key", ["driver.sigma=0.3"], "driver.sigma: unknown key"),
    ("unknown objective term", ["objective.speed=1.0"], "objective.speed: unknown objective term"),
    ("unknown failure", ["failures.falls=true"], "failures.falls: unknown key"),
    ("diverged is mandatory", ["failures.diverged=false"], "failures.diverged: cannot be turned off"),
    ("bounds lo > hi", ["parameters.0.bounds=[600, 100]"], "parameters[0].bounds: lo > hi"),
    ("start outside bounds", ["parameters.0.start=900.0"], "parameters[0].start: 900 is outside"),
    ("popsize < 2", ["driver.popsize=1"], "driver.popsize: must be >= 2"),
    ("wrong type", ["duration=\"long\""], "duration: must be float"),
    ("bool is not an int", ["seed=true"], "seed: must be int"),
    ("seed 0 is pycma's clock seed", ["seed=0"], "seed: must be in [1, 2**32)"),
    ("unknown driver", ["driver.kind=nelder"], "driver.kind: must be one of cma, random"),
    ("unknown backend", ["evaluator.backend=mpi"], "evaluator.backend: must be one of serial"),
    ("address without ray", ["evaluator.address=auto"], "only the ray backend takes an address"),
    ("random takes no sigma0", ["driver.kind=random", "driver.sigma0=0.3"], "driver.sigma0: unknown key"),
    ("no run limit", ["driver.stop={}"], "give generations or evaluations"),
    ("unknown channel group", ['logging.groups=["muscles"]'], "unknown channel group 'muscles'"),
    ("unknown subset", ["logging.subset=some"], "logging.subset: must be one of all, best, none"),
    ("unknown actuation", ["actuation=muscle"], "actuation: must be torque, a muscle set"),
    ("relative mode", ["parameters.0.relative=percent"], "relative: must be one of factor, offset"),
    ("all weights zero", ["objective.feedback_torque=0"], "no objective term has a non-zero weight"),
    ("bad --set syntax", ["driver.popsize"], "expected key.path=value"),
    ("--set through a value", ["gait.x=1"], "'gait' is not a table"),
]
NOT_FINITE = [            # TOML has nan and inf: every number read from an experiment is finite
    ["duration=nan"], ["duration=inf"], ["dt=nan"], ["parameters.0.start=nan"],
    ["parameters.0.bounds=[nan, 600.0]"], ["parameters.0.bounds=[100.0, inf]"],
    ["parameters.0.bounds=[-inf, inf]"], ["parameters.0.scale=inf"], ["parameters.0.precision=inf"],
    ["driver.popsize=8", "driver.sigma0=nan"], ["driver.stop.target=nan"],
    ["driver.stop.target=-inf"], ["objective.feedback_torque=nan"],
    ["objective.target_speed={ weight = 1.0, speed = inf }"], ["failures.penalty=inf"],
    ["failures.com_drop.ratio=nan"], ["failures.heading.max_deviation_deg=inf"],
    ["logging.rate_hz=inf"],
]
NEGATIVE = [(["duration=-1.0"], r"duration: must be in \(0, 600\] s"),
            (["dt=-0.0005"], r"dt: must be in \[1e-05, 0.001\] s"),
            (["logging.rate_hz=-50.0"], "logging.rate_hz: must be positive"),
            (["parameters.0.precision=-1.0"], "precision: must be >= 0")]


@pytest.mark.parametrize("overrides", NOT_FINITE, ids=[o[-1] for o in NOT_FINITE])
def test_non_finite_numbers_are_refused_naming_the_key(overrides):
    key = overrides[-1].split("=")[0]
    with pytest.raises(MusclegaitError) as err:
        parse_experiment(MINIMAL, "bad.toml", overrides)
    text = str(err.value)
    assert "finite" in text and "\n" not in text
    assert text.startswith("bad.toml: " + key.replace("parameters.0", "parameters[0]")), text


@pytest.mark.parametrize("overrides, message", NEGATIVE, ids=[o[0][0] for o in NEGATIVE])
def test_negative_durations_rates_and_steps_are_refused(overrides, message):
    with pytest.raises(MusclegaitError, match=message):
        parse_experiment(MINIMAL, "bad.toml", overrides)


@pytest.mark.parametrize("what, overrides, message", BAD, ids=[b[0] for b in BAD])
def test_bad_input_is_one_clear_line(what, overrides, message):
    with pytest.raises(MusclegaitError) as err:
        parse_experiment(MINIMAL, "bad.toml", overrides)
    text = str(err.value)
    assert message in text and "\n" not in text


def test_malformed_toml_and_missing_file(tmp_path):
    with pytest.raises(MusclegaitError, match="bad.toml: not valid TOML"):
        parse_experiment("gait = ", "bad.toml")
    with pytest.raises(MusclegaitError, match="cannot read the experiment file"):
        load_experiment(tmp_path / "nope.toml")


@pytest.mark.parametrize("override, message", [
    ("gait=fWalkk", "gait: unknown gait 'fWalkk'"),
    ("parameters.0.select=pd.lknee.kp", "no joint 'lknee' in pd parameters of fWalk"),
    ("parameters.0.select=knot.SWING_Hip.w.0", "no component 'w'"),
    ("parameters.0.select=wing.x", "unknown parameter group 'wing'"),
])
def test_names_are_checked_against_the_gait(override, message):
    with pytest.raises(MusclegaitError, match=message):
        prepare(parse_experiment(MINIMAL, "bad.toml", [override]))


@pytest.mark.parametrize("path", EXPERIMENTS, ids=[p.stem for p in EXPERIMENTS])
def test_shipped_experiments_validate_against_their_gait(path):
    setup = prepare(load_experiment(path))
    assert setup.space.dim >= 6


def test_shipped_pd_experiments_cover_every_joint():
    for stem in ("fwalk_pd_cma", "fwalk_pd_random"):
        setup = prepare(load_experiment(EXPERIMENTS[0].parent / f"{stem}.toml"))
        joints = ["root"] + [j.name for j in setup.gait.biped.joints]
        assert sorted(setup.space.names) == sorted(f"pd.{j}.{k}" for j in joints for k in ("kp", "kd"))


def test_default_experiment_is_quickstart():
    assert (EXPERIMENTS[0].parent / "quickstart.toml").read_text() == DEFAULT_EXPERIMENT
    assert load_experiment(None).name == "quickstart"
