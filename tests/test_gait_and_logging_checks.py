"""Values that load but mean nothing are one line at load: a logging rate above the
simulation's (a rollout logs at most once a step, so the file would say one rate and hold
another), and an FSM state whose next_state names no state."""
from __future__ import annotations

import numpy as np
import pytest
import tomli_w

from gaits import toml_io
from gaits.builtin import GAIT_DIR
from gaits.errors import MusclegaitError
from optimize.cli import main
from optimize.experiment import parse_experiment
from storage.reader import Run
from test_optimize_experiment import MINIMAL


@pytest.mark.parametrize("dt, rate, ok", [(0.0005, 2000.0, True), (0.0005, 1e7, False),
                                          (0.0005, 2000.5, False), (0.001, 1000.0, True),
                                          (0.001, 2000.0, False)])
def test_an_experiment_logs_at_most_once_a_step(dt, rate, ok):
    text = f"dt = {dt}\n{MINIMAL}[logging]\nrate_hz = {rate}\n"
    if ok:
        assert parse_experiment(text, "x.toml").logging.rate_hz == rate
        return
    with pytest.raises(MusclegaitError) as err:
        parse_experiment(text, "x.toml")
    assert str(err.value) == (f"x.toml: logging.rate_hz: must be at most {1 / dt:g} Hz, the "
                              f"simulation's rate (1/dt: a rollout logs at most once a step)")


def test_simulate_logs_what_its_file_says_and_refuses_a_rate_above_the_step_s(tmp_path, capsys):
    path = tmp_path / "r.h5"
    assert main(["simulate", "fWalk", "--duration", "0.01", "--rate", "2000", "--out", str(path)]) == 0
    run = Run(path)
    time = run.rollout(0).trajectory["time"]
    assert run.meta["rate_hz"] == 2000.0 and np.allclose(np.diff(time), 1 / 2000.0)
    capsys.readouterr()
    assert main(["simulate", "fWalk", "--duration", "0.01", "--rate", "1e7", "--out",
                 str(tmp_path / "fast.h5")]) == 2
    err = capsys.readouterr().err
    assert "--rate must be at most 2000 Hz" in err and err.count("\n") == 1
    assert not (tmp_path / "fast.h5").exists()


@pytest.mark.parametrize("next_state, ok", [(0, True), (-1, True), (None, True), (1, False),
                                            (7, False), (-2, False)])
def test_a_next_state_that_names_no_state_is_one_line_at_load(tmp_path, next_state, ok):
    """fWalk has one FSM state (0): it goes on to itself (0), SimBiCon's default (-1: state 0,
    its setFSMStateTo) or none given; any other index names no state."""
    data = toml_io.load_toml(GAIT_DIR / "fwalk.toml")
    data["biped"] = str(GAIT_DIR / "biped.toml")
    state = data["controller"]["states"][0]
    assert len(data["controller"]["states"]) == 1 and state["next_state"] == 0
    if next_state is None:
        del state["next_state"]
    else:
        state["next_state"] = next_state
    (tmp_path / "g.toml").write_text(tomli_w.dumps(data))
    if ok:
        assert toml_io.read_gait(tmp_path / "g.toml").controller.states[0].next_state == \
            (-1 if next_state is None else next_state)
        return
    with pytest.raises(MusclegaitError) as err:
        toml_io.read_gait(tmp_path / "g.toml")
    assert str(err.value) == (f"{tmp_path / 'g.toml'}: controller.states[0].next_state: no state "
                              f"{next_state} (the states: 0; -1 or none given: state 0)")
