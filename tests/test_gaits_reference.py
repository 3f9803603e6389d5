"""Our bipV2 files equal the import of the original SimBiCon 1.5 files; every character and
controller of the reference data imports cleanly or is refused in one line, and every controller
walks 5 s on both engines (skipped when the reference folder is absent; nothing of it is copied
into the project)."""
import os
import warnings
from pathlib import Path

import pytest

import simkit
from gaits.errors import FormatError
from gaits.library import GAITS, load_biped, load_gait
from gaits.schema import Gait
from gaits.simbicon import read_rbs, read_rs, read_sbc
from optimize.failures import FAILURES, make_monitors

REFERENCE = Path(os.environ.get("MUSCLEGAIT_REFERENCE")
                 or Path(__file__).resolve().parents[1].parent / "shared" / "reference")
DATA = REFERENCE / "simbicon" / "simbicon-1.5-cef" / "data"
pytestmark = pytest.mark.skipif(not DATA.is_dir(), reason=f"no SimBiCon reference data at {DATA}")


@pytest.fixture(autouse=True)
def no_ignored_lines():
    with warnings.catch_warnings():
        warnings.simplefilter("error")          # the reference files have no stray lines
        yield


def test_bipv2_rbs_equals_our_biped():
    assert read_rbs(DATA / "characters" / "bipV2.rbs") == load_biped("bipV2")


@pytest.mark.parametrize("name", GAITS)
def test_each_gait_equals_the_import_of_its_sbc_and_rs(name):
    biped = read_rbs(DATA / "characters" / "bipV2.rbs")
    controller = read_sbc(DATA / "controllers" / "bipV2" / f"{name}.sbc", biped)
    state_file = "fJogState.rs" if name in ("fJog", "fJollyJog") else \
        "fWalkState.rs" if name in ("sadWalk", "stylizedWalk") else f"{name}State.rs"
    assert controller.start == read_rs(DATA / "controllers" / "bipV2" / state_file, biped)
    assert load_gait(name) == Gait(name, biped, controller)


def test_other_characters():
    chars = DATA / "characters"
    assert read_rbs(chars / "bigBird.rbs").total_mass == pytest.approx(64.1)
    assert read_rbs(chars / "raptor.rbs").total_mass == pytest.approx(77.84)
    init = read_rs(chars / "bipV2InitState.rs", load_biped("bipV2"))
    assert init.root_pos == (0.0, 1.037192, 0.0)
    with pytest.raises(FormatError, match="planar: not supported"):
        read_rbs(chars / "bip2D.rbs")


# ---------------------------------------------------------------- every character and controller

CHARACTERS = ("bigBird", "bip2D", "bipV2", "raptor")
REFUSED = {"bip2D": "planar: not supported"}       # the pelvis is kept on a plane: no 3D biped
# bigBird's unused T-pose state writes five numbers for the knees' quaternions (line 37)
REFUSED_STATES = {"bigBirdInitState.rs": "lKnee orientation: expected 4 numbers, got 5"}
CONTROLLERS = [(c, s) for c in CHARACTERS if c not in REFUSED
               for s in ("bRun", "bWalk", "iWalk", "run", "run2", "walk", "fJog", "fJollyJog",
                         "fWalk", "sadWalk", "stylizedWalk")
               if (DATA / "controllers" / c / f"{s}.sbc").is_file()]


def _gait(character, controller):
    biped = read_rbs(DATA / "characters" / f"{character}.rbs")
    return Gait(controller, biped, read_sbc(DATA / "controllers" / character / f"{controller}.sbc", biped))


def test_the_reference_data_holds_what_these_tests_walk():
    found = sorted((p.parent.name, p.stem) for p in (DATA / "controllers").glob("*/*.sbc"))
    assert [f for f in found if f[0] not in REFUSED] == sorted(CONTROLLERS)
    assert sorted(p.stem for p in (DATA / "characters").glob("*.rbs")) == sorted(CHARACTERS)


@pytest.mark.parametrize("character", CHARACTERS)
def test_each_character_imports_cleanly_or_is_refused_in_one_line(character):
    chars = DATA / "characters"
    if character in REFUSED:
        with pytest.raises(FormatError, match=REFUSED[character]) as exc:
            read_rbs(chars / f"{character}.rbs")
        assert "\n" not in str(exc.value)
        return
    biped = read_rbs(chars / f"{character}.rbs")
    simkit.build(biped)
    for rs in [chars / f"{character}InitState.rs", *(DATA / "controllers" / character).glob("*.rs")]:
        if rs.name in REFUSED_STATES:
            with pytest.raises(FormatError, match=REFUSED_STATES[rs.name]) as exc:
                read_rs(rs, biped)
            assert "\n" not in str(exc.value)
        elif rs.is_file():
            assert len(read_rs(rs, biped).joints) == len(biped.joints)


def test_the_refused_characters_controllers_import_on_their_3d_twin():
    """bip2D is bipV2 with a planar pelvis: its controller reads cleanly against bipV2."""
    controller = read_sbc(DATA / "controllers" / "bip2D" / "iWalk.sbc", load_biped("bipV2"))
    assert controller.states and controller.start is not None


def _walk(gait, engine, duration, **kw):
    model = simkit.build(gait, engine=engine)
    monitors = make_monitors({n: FAILURES[n].settings for n in ("com_drop", "heading", "diverged")},
                             model)
    return simkit.rollout(model, [gait.controller], duration, monitors=monitors, **kw)[0]


@pytest.mark.parametrize("character,controller", CONTROLLERS)
def test_each_controller_walks_5_s_on_the_compiled_engine(character, controller):
    result = _walk(_gait(character, controller), "compiled", 5.0)
    assert not result.failure, f"{character}/{controller}: {result.failure} at {result.failure_time:.2f} s"
    assert result.steps >= 8


@pytest.mark.parametrize("character,controller",
                         [c for c in CONTROLLERS if c[0] != "bipV2"])   # bipV2's: tests/test_engines.py
def test_each_controller_agrees_with_numpy_over_its_first_0_4_s(character, controller):
    """The NumPy engine's make-up torque for any number of root children (the raptor's body
    has six: neck, hips, shoulders, tail; bipV2's pelvis three): the same rollout as the
    compiled engine's. Only 0.4 s: the sums' other orders differ by 1e-15, and at 0.44 s a
    contact event of raptor/walk amplifies that to 3e-7."""
    gait = _gait(character, controller)
    record = simkit.Record(groups=("q_qd", "com", "feedback_torques", "contact"), rate_hz=200)
    res = {e: _walk(gait, e, 0.4, record=record) for e in ("numpy", "compiled")}
    a, b = res["numpy"].trajectory, res["compiled"].trajectory
    for k in a:
        scale = max(1.0, float(abs(a[k]).max()))
        assert float(abs(a[k] - b[k]).max()) / scale <= (1e-8 if k in ("q", "com") else 1e-6), k
    assert res["numpy"].steps == res["compiled"].steps


@pytest.mark.slow
@pytest.mark.parametrize("character,controller", CONTROLLERS)
def test_each_controller_walks_5_s_on_the_numpy_engine(character, controller):
    result = _walk(_gait(character, controller), "numpy", 5.0)
    assert not result.failure, f"{character}/{controller}: {result.failure} at {result.failure_time:.2f} s"
    assert result.steps >= 8
