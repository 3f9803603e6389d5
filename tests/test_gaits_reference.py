"""Our bipV2 files equal the import of the original SimBiCon 1.5 files (skipped when the
reference folder is absent)."""
import os
import warnings
from pathlib import Path

import pytest

from gaits.errors import FormatError
from gaits.library import GAITS, load_biped, load_gait
from gaits.schema import Gait
from gaits.simbicon import read_rbs, read_rs, read_sbc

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
