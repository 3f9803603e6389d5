"""Input that reads but cannot make a sane run is refused in one line naming the key, with the
limit and its reason (issue 24 §3); files that are not UTF-8 text are one line too (§4). The
SimBiCon readers' and the gait / biped TOML cases are with their readers' tests
(tests/test_gaits_simbicon.py, tests/test_gaits_toml.py)."""
import dataclasses

import pytest

import simkit
from gaits import toml_io
from gaits.errors import MusclegaitError
from gaits.library import biped_of, load_biped, load_gait
from gaits.muscles import MUSCLE_DIR, load_muscles
from optimize.cli import main
from optimize.experiment import load_experiment, parse_experiment

from test_optimize_experiment import MINIMAL  # noqa: E402  (one minimal experiment)


def one_line(call, *args):
    with pytest.raises(MusclegaitError) as err:
        call(*args)
    text = str(err.value)
    assert "\n" not in text, text
    return text


# ---------------------------------------------------------------- experiments and --set

@pytest.mark.parametrize("overrides, message", [
    (["driver.popsize=10000000"], "driver.popsize: must be >= 2 and <= 10000 (a generation's candidates"),
    (["driver.kind=random", "driver.popsize=10000000"], "driver.popsize: must be >= 1 and <= 10000"),
    (["driver.restarts=10"], "driver.restarts: must be >= 0, and each restart doubles the population: "
                             "popsize 16 x 2^restarts must stay <= 10000 (got 10)"),
    (["driver.restarts=1000000000"], "driver.restarts: must be >= 0"),
    (["duration=1e9"], "duration: must be in (0, 600] s"),
    (["dt=5.0"], "dt: must be in [1e-05, 0.001] s: the step is explicit"),
    (["dt=1e-9"], "dt: must be in [1e-05, 0.001] s"),
])
def test_experiment_sizes_past_sanity_are_one_line(overrides, message):
    assert message in one_line(parse_experiment, MINIMAL, "bad.toml", overrides)


def test_the_limits_themselves_are_accepted():
    exp = parse_experiment(MINIMAL, "ok.toml", ["driver.popsize=10000", "duration=600", "dt=0.001",
                                                "driver.restarts=0"])
    assert (exp.driver.popsize, exp.duration, exp.dt) == (10000, 600.0, 0.001)
    exp = parse_experiment(MINIMAL, "ok.toml", ["driver.popsize=8", "driver.restarts=10"])
    assert exp.driver.restarts == 10                            # 8 x 2^10 = 8192


SCENARIOS = '\n[[scenarios]]\nname = "r"\n[scenarios.random]\ncount = 4\nslope_deg = [-1, 1]\n'


@pytest.mark.parametrize("text, overrides, message", [
    (SCENARIOS, ["scenarios.0.random.count=10000000"],
     "scenarios[0].random.count: must be an integer in [1, 1000] (got 10000000)"),
    (SCENARIOS + SCENARIOS.replace('"r"', '"s"').replace("count = 4", "count = 999"), [],
     "scenarios[1].random.count: 999 more scenarios make more than 1000 in all"),
    (SCENARIOS, ["scenarios.0.random.count=1000", "driver.popsize=101"],
     "scenarios: 101 candidates x 1000 scenarios = 101000 rollouts a generation, more than 100000"),
    ('\n[[scenarios]]\nname = "n"\nnoise = { q = 0.01, seed = -3 }\n', [],
     "scenarios[0].noise.seed: must be in [0, 2**32) (it seeds NumPy's generator) (got -3)"),
    (SCENARIOS.replace("count = 4", "count = 4\nnoise = { q = 0.01, seed = -3 }"), [],
     "scenarios[0].random.noise.seed: must be in [0, 2**32)"),
    (SCENARIOS.replace("count = 4", "count = 4\nseed = 4294967296"), [],
     "scenarios[0].random.seed: must be an integer in [0, 2**32)"),
])
def test_scenario_sets_past_sanity_are_one_line(text, overrides, message):
    assert message in one_line(parse_experiment, MINIMAL + text, "bad.toml", overrides)


def test_a_negative_noise_seed_was_every_rollout_an_error():
    """What the refusal spares: NumPy refuses the seed inside every rollout."""
    import numpy as np
    with pytest.raises(ValueError):
        np.random.default_rng(-3)
    exp = parse_experiment(MINIMAL + '\n[[scenarios]]\nname = "n"\nnoise = { q = 0.01, seed = 7 }\n')
    assert exp.scenarios[0].conditions.noise == (0.01, 0.0, 7)


def test_optimize_with_dt_5_is_exit_2_and_one_line(tmp_path, capsys):
    exp = tmp_path / "e.toml"
    exp.write_text(MINIMAL)
    assert main(["optimize", str(exp), "--set", "dt=5.0", "--out", str(tmp_path / "r.h5"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "dt: must be in [1e-05, 0.001] s" in err and err.count("\n") == 1
    assert not (tmp_path / "r.h5").exists()


# ---------------------------------------------------------------- build

def test_build_refuses_a_time_step_the_explicit_step_cannot_take():
    gait = load_gait("fWalk")
    assert "dt = 5 s: must be in [1e-05, 0.001] s" in one_line(simkit.build, gait, 5.0)
    assert simkit.build(gait, 0.001).dt == 0.001


def test_build_refuses_limits_lo_above_hi_from_any_source():
    """A ball joint's second stop pair is (minSwing2, maxSwing1) (SimBiCon notes §8.1): a file
    check of the written pairs does not see it."""
    biped = load_biped("bipV2")
    hip = biped.joint("lHip")
    bad = dataclasses.replace(hip, limits=(-1.3, -0.5, 0.0, 1.0, -0.25, 1.0))   # minSwing2 0 > maxSwing1
    biped = dataclasses.replace(biped, joints=tuple(bad if j.name == "lHip" else j for j in biped.joints))
    assert "joint 'lHip': its lower limit is above its upper one on DOF 1 (0 > -0.5)" in \
        one_line(simkit.build, biped)


# ---------------------------------------------------------------- muscle sets

def muscle_file(tmp_path, text, name="m.toml"):
    path = tmp_path / name
    path.write_text('format = "musclegait-muscles/1"\nname = "m"\n' + text)
    return path


PAIR = (MUSCLE_DIR / "elbow-pair.toml").read_text().split('name = "elbow-pair"\n', 1)[1]


@pytest.mark.parametrize("text, message", [
    ('default = "muscle"\nmuscles = []\n',
     "joint 'pelvis_torso' is muscle-driven (default = \"muscle\") but the set has no muscles"),
    ('muscles = []\nactuation = [{ joint = "lKnee", mode = "muscle" }]\n',
     "joint 'lKnee' is muscle-driven (actuation) but the set has no muscles"),
    (PAIR.replace('{ joint = "rElbow", mode = "muscle" },', '{ joint = "rElbow", mode = "muscle" },\n'
                  '    { joint = "lKnee", mode = "muscle" },'),
     "joint 'lKnee' is muscle-driven (actuation) but no muscle of the set crosses it"),
    (PAIR.replace("l_slack = 0.0517\n", "l_slack = 0.0517\ndelay = 1e6\n", 1),
     "muscles[0].delay: muscle 'lElbow_ext': must be in [0, 0.1] s (got 1e+06)"),
    (PAIR.replace('body = "lLowerarm"\npos = [-0.290458, 0.0, -0.03377]',
                  'body = "lUpperarm"\npos = [-0.021013, 0.0, -0.033734]', 1),
     "muscles[0].via: muscle 'lElbow_ext': via points 0 and 1 coincide (on 'lUpperarm'"),
    (PAIR.replace("fmax = 400.0", "fmax = -400.0", 1), "muscles[0].fmax: muscle 'lElbow_ext': must be > 0"),
    (PAIR.replace("l_opt = 0.0775", "l_opt = 0.0", 1), "muscles[0].l_opt: muscle 'lElbow_ext': must be > 0"),
])
def test_muscle_sets_that_cannot_run_are_one_line(tmp_path, text, message):
    path = muscle_file(tmp_path, text)
    assert message in one_line(load_muscles, path, load_biped("bipV2"))


def test_via_points_that_meet_at_a_joint_centre_are_refused_at_build(tmp_path):
    """On two bodies, at the joint centre of both: no length at any pose."""
    biped = load_biped("bipV2")
    elbow = biped.joint("lElbow")
    text = PAIR.replace('pos = [-0.021013, 0.0, -0.033734]', f'pos = {list(elbow.parent_pos)}', 1) \
        .replace('pos = [-0.290458, 0.0, -0.03377]', f'pos = {list(elbow.child_pos)}', 1)
    mset = load_muscles(muscle_file(tmp_path, text), biped)
    message = one_line(lambda: simkit.build(load_gait("fWalk"), muscles=mset))
    assert "muscle 'lElbow_ext': via points 0 and 1 coincide at the reference pose" in message


def test_build_refuses_muscle_joints_without_muscles_and_long_delays():
    gait = load_gait("fWalk")
    mset = load_muscles("elbow-pair", gait.biped)
    empty = dataclasses.replace(mset, muscles=())
    assert "has no muscles, but joint 'lElbow' is muscle-driven" in \
        one_line(lambda: simkit.build(gait, muscles=empty))
    assert "a neural delay of 0.5 s (delay_scale 100); it must be in [0, 0.1] s" in one_line(
        lambda: simkit.build(gait, muscles=mset, muscle_options={"delay_scale": 100.0}))


# ---------------------------------------------------------------- files that are not UTF-8 text

LATIN1 = "# Müller's gait\n".encode("latin-1")


def test_non_utf8_gait_biped_state_controller_and_muscle_files_are_one_line(tmp_path):
    readers = {"gait": (toml_io.read_gait, "fwalk.toml"), "biped": (toml_io.read_biped, "biped.toml"),
               "state": (toml_io.read_state, None), "controller": (toml_io.read_controller, None)}
    for kind, (reader, name) in readers.items():
        path = tmp_path / f"{kind}.toml"
        body = (MUSCLE_DIR.parent / name).read_bytes() if name else b'format = "x"\n'
        path.write_bytes(LATIN1 + body)
        message = one_line(reader, path)
        assert message == f"{path}:1: not UTF-8 text (byte 0xfc); save the file as UTF-8", message
    assert "not UTF-8 text" in one_line(load_gait, tmp_path / "gait.toml")
    assert "not UTF-8 text" in one_line(biped_of, tmp_path / "biped.toml")
    muscles = tmp_path / "m.toml"
    text = (MUSCLE_DIR / "elbow-pair.toml").read_bytes() + b"\n"
    muscles.write_bytes(text + LATIN1)
    line = text.count(b"\n") + 1
    message = one_line(load_muscles, muscles, load_biped("bipV2"))
    assert f"m.toml:{line}: not UTF-8 text (byte 0xfc)" in message


def test_non_utf8_experiment_is_one_line_exit_2(tmp_path, capsys):
    path = tmp_path / "e.toml"
    path.write_bytes(MINIMAL.encode() + LATIN1)
    assert one_line(load_experiment, path) == f"{path}:11: not UTF-8 text (byte 0xfc); save the " \
                                               f"experiment file as UTF-8"
    assert main(["optimize", str(path), "--out", str(tmp_path / "r.h5"), "--quiet"]) == 2
    assert "not UTF-8 text" in capsys.readouterr().err
    gait = tmp_path / "g.toml"
    gait.write_bytes(LATIN1 + (MUSCLE_DIR.parent / "fwalk.toml").read_bytes())
    assert main(["simulate", str(gait), "--duration", "0.01"]) == 2
    err = capsys.readouterr().err
    assert "not UTF-8 text" in err and err.count("\n") == 1
