"""Muscle timing (storage.muscle_timing): the window check on synthetic curves with known peaks,
the mapping of our muscles onto the EMG groups (checked against what each group does to the
joints it crosses), the shipped CMC excitations against OpenSim's reader, `musclegait compare`
on a real reflex rollout, and the `muscle_timing` objective term equal to compare's measure."""
import json

import numpy as np
import pytest

import simkit
from gaits.errors import MusclegaitError
from gaits.library import load_biped, load_gait
from gaits.muscles import MUSCLE_SETS, load_muscles
from optimize.actuation import build_model, muscle_set
from optimize.cli import main
from optimize.experiment import parse_experiment
from optimize.objectives import Accumulator, MuscleTiming
from simkit import kinematics
from simkit.muscle import muscle_paths
from storage import analysis, muscle_timing as mt
from storage.interop import mot, opensim_coords
from storage.reader import Run

PCT = np.linspace(0.0, 100.0, 101)
TABLE = mt.load_table()
REFLEX = "gaits/bipv2/reflex-wang2012-damping-2.toml"
README_RIGHT_STRIDE = (0.618, 1.853)          # gaits/reference/README.md


def bump(centre, width=5.0, base=0.05, height=0.6):
    """A Gaussian burst around the cycle (wrapping through 0/100 %): on where it is above half
    its range, |x - centre| <= width sqrt(2 ln 2) = 1.18 width."""
    d = (PCT - centre + 50.0) % 100.0 - 50.0
    return base + height * np.exp(-0.5 * (d / width) ** 2)


# ------------------------------------------------------------------ the window check

@pytest.mark.parametrize("centre, group, inside, distance", [
    (45, "SOL", True, 0.0),          # mid-to-late stance
    (70, "SOL", False, 20.0),        # 20 % after the window's end (50 %)
    (2, "SOL", False, 8.0),          # before its start (10 %)
    (95, "SOL", False, 15.0),        # around the cycle: 15 % before 10 %, not 45 % after 50 %
    (95, "GLU", True, 0.0),          # GLU's window wraps through heel strike: 90-25 %
    (60, "GLU", False, 30.0),        # 30 % before 90 %, 35 % after 25 %
    (5, "TA", True, 0.0),            # TA's two windows: loading response ...
    (80, "TA", True, 0.0),           # ... and swing
    (35, "TA", False, 25.0),
])
def test_peak_against_the_window(centre, group, inside, distance):
    got = mt.curve_timing(bump(centre), TABLE[group])
    assert got["peak_percent"] == centre
    assert got["in_window"] is inside and got["distance"] == distance


def test_on_windows_of_known_bursts():
    assert mt.on_windows(bump(45)) == [(40.0, 50.0)]                 # +-5.9 %: the points 40..50
    assert mt.on_windows(bump(98)) == [(93.0, 3.0)]                  # through heel strike: one window
    assert mt.on_windows(bump(5) + bump(75) - 0.05) == [(0.0, 10.0), (70.0, 80.0)]
    assert mt.share_inside(bump(45), TABLE["SOL"].on) == 100.0
    assert mt.share_inside(bump(55), TABLE["SOL"].on) == pytest.approx(100 * 1 / 11)   # 50 of 50..60
    # a chattering burst (every other point off) is one burst; a 10 % silence splits it
    chatter = np.where((np.arange(101) % 2 == 0) & (PCT >= 20) & (PCT <= 40), 1.0, 0.0)
    assert mt.on_windows(chatter) == [(20.0, 40.0)]
    split = np.where(((PCT >= 20) & (PCT <= 30)) | ((PCT >= 41) & (PCT <= 50)), 1.0, 0.0)
    assert mt.on_windows(split) == [(20.0, 30.0), (41.0, 50.0)]


def test_a_flat_curve_never_fires_and_counts_the_worst():
    flat = np.full(101, 0.01)
    got = mt.curve_timing(flat, TABLE["SOL"], bump(45))
    assert np.isnan(got["peak_percent"]) and got["on"] == [] and not got["in_window"]
    assert np.isnan(got["r_cmc"])
    res = mt.timing({"lSOL": flat, "rSOL": bump(45)}, TABLE, {"SOL": bump(45)})
    assert mt.penalty(res, window=1.0) == mt.MISS_DISTANCE             # lSOL flat, rSOL inside
    assert mt.penalty(res, window=0.0, cmc=1.0) == pytest.approx(1.0)   # r: n/a -> 1, 1 -> 0
    assert mt.worst_penalty(2, 2, 1.0, 1.0) == 2 * mt.MISS_DISTANCE + 4.0


def test_penalty_sums_the_distances_and_one_minus_r():
    curves = {"lSOL": bump(70), "rSOL": bump(45), "lHAD": bump(45)}       # HAD: no window, CMC only
    cmc = {"SOL": bump(45), "HAD": bump(60)}
    res = mt.timing(curves, TABLE, cmc)
    assert "in_window" not in res["muscles"]["lHAD"]
    r = [mt.pearson(curves[n], cmc[g]) for n, g in (("lSOL", "SOL"), ("rSOL", "SOL"), ("lHAD", "HAD"))]
    assert r[1] == pytest.approx(1.0)
    assert mt.penalty(res, 2.0, 3.0) == pytest.approx(2.0 * 20.0 + 3.0 * sum(1 - x for x in r))


def test_bad_table_is_one_line(tmp_path):
    bad = tmp_path / "w.toml"
    bad.write_text('format = "musclegait-emg-windows/1"\n[groups.SOL]\non = [[10, 150]]\npeak = [40, 50]\n')
    with pytest.raises(MusclegaitError, match=r"groups\.SOL\.on: expected \[\[start, end\]"):
        mt.load_table(bad)


# ------------------------------------------------------------------ the mapping

# what each group does, in our coordinates (storage.interop.opensim_coords: hip and knee flexion,
# hip adduction, ankle dorsiflexion > 0): +1 lengthens as the coordinate grows (the muscle
# opposes that motion), -1 shortens (it drives it). A muscle must cross the group's first joint.
ACTION = {
    "GLU": {"hip_flexion": +1}, "HFL": {"hip_flexion": -1},
    "HAM": {"knee_angle": -1, "hip_flexion": +1}, "RF": {"knee_angle": +1, "hip_flexion": -1},
    "VAS": {"knee_angle": +1}, "GAS": {"ankle_angle": +1, "knee_angle": -1},
    "SOL": {"ankle_angle": +1}, "TA": {"ankle_angle": -1},
    "HAB": {"hip_adduction": +1}, "HAD": {"hip_adduction": -1}, "BFSH": {"knee_angle": -1},
}
M56_MAPPED = {f"{s}{stem}": (s, g) for s in "lr" for stem, g in (
    ("Hip_ext", "GLU"), ("Hip_flex", "HFL"), ("Hip_abd", "HAB"), ("Hip_add", "HAD"),
    ("Knee_ext", "VAS"), ("Knee_flex", "HAM"), ("Ankle_pf", "SOL"), ("Ankle_df", "TA"))}


def length_slopes(set_name):
    """{muscle: {coordinate: dl_MTU / d coordinate (m/rad)}} at bipV2's reference pose."""
    gait = load_gait("fWalk")
    model = simkit.build(gait, muscles=load_muscles(set_name, gait.biped))
    lay = opensim_coords.layout(gait.biped)
    c0 = opensim_coords.coordinates(lay, model.q_ref[None])[0]

    def lengths(c):
        q = opensim_coords.q_of(lay, c[None])
        kin = kinematics.forward_kinematics(model, q, np.zeros((1, model.nv)))
        return muscle_paths(model.muscles, kin).length[0]

    out = {n: {} for n in model.muscles.names}
    for k, name in enumerate(lay.names):
        d = np.zeros_like(c0)
        d[k] = 1e-5
        slope = (lengths(c0 + d) - lengths(c0 - d)) / 2e-5
        for n, s in zip(model.muscles.names, slope):
            out[n][name] = s
    return out


def test_wang2012_names_are_their_groups():
    names = [m.name for m in load_muscles("wang2012", load_biped("bipV2")).muscles]
    got = mt.mapped(names, TABLE)
    assert list(got) == names and len(names) == 16
    assert all(got[n] == (n[0], n[1:]) for n in names)


def test_muscle56_maps_its_leg_muscles_and_no_others():
    names = [m.name for m in load_muscles("muscle-56", load_biped("bipV2")).muscles]
    assert mt.mapped(names, TABLE) == {n: M56_MAPPED[n] for n in names if n in M56_MAPPED}
    assert set(M56_MAPPED) <= set(names)
    assert mt.group_of("pelvis_torso_flex") is None and mt.group_of("lShoulder_abd") is None
    assert mt.group_of("lumbar") is None                        # "l" + an unknown stem


@pytest.mark.parametrize("set_name", [s for s in ("wang2012", "muscle-56", "h1922") if s in MUSCLE_SETS])
def test_mapped_muscles_act_as_their_group(set_name):
    """Each mapped muscle lengthens / shortens with the joints it crosses as its group does
    (an extensor lengthens as the joint flexes), and crosses the group's first joint."""
    slopes = length_slopes(set_name)
    for name, (side, group) in mt.mapped(slopes, TABLE).items():
        for k, (coord, sign) in enumerate(ACTION[group].items()):
            s = slopes[name][f"{coord}_{side}"]
            if k == 0:
                assert abs(s) > 1e-3, (name, coord)
            if abs(s) > 1e-3:
                assert np.sign(s) == sign, (name, coord, s)


def test_every_group_names_cmc_columns_that_exist():
    store = mot.read(mt.CMC)
    for g in TABLE.values():
        assert g.cmc and all(store.has(f"{m}_{mt.CMC_SIDE}") for m in g.cmc), g.name
        assert g.sources
    assert set(mt.GROUP_OF.values()) <= set(TABLE)


# ------------------------------------------------------------------ the CMC reference

def test_cmc_file_equals_opensims_reader():
    opensim = pytest.importorskip("opensim")
    ours = mot.read(mt.CMC)
    table = opensim.TimeSeriesTable(str(mt.CMC))
    assert ours.columns == tuple(table.getColumnLabels())
    np.testing.assert_array_equal(ours.time, np.array(table.getIndependentColumn()))
    np.testing.assert_array_equal(ours.data, table.getMatrix().to_numpy())
    assert not ours.in_degrees
    assert ours.data.min() >= 0.02 - 1e-12 and ours.data.max() <= 1.0     # CMC's excitation bounds


def test_cmc_curves_are_cut_at_the_trials_right_heel_strikes():
    ref = analysis.reference_gait()
    (a, b, _), = analysis.strides(ref.force_events, 1, ref.force_time)
    assert (ref.force_time[a], ref.force_time[b]) == pytest.approx(README_RIGHT_STRIDE, abs=2e-3)
    curves = analysis.cmc_curves()
    store = mot.read(mt.CMC)
    t0, t1 = ref.force_time[a], ref.force_time[b]
    at = t0 + np.array([0.0, 0.25, 0.5]) * (t1 - t0)
    sol = store.column("soleus_r")
    np.testing.assert_allclose(curves["SOL"][[0, 25, 50]], np.interp(at, store.time, sol))
    gas = (store.column("med_gas_r") + store.column("lat_gas_r")) / 2
    np.testing.assert_allclose(curves["GAS"][[0, 25, 50]], np.interp(at, store.time, gas))


# ------------------------------------------------------------------ compare on a real rollout

@pytest.fixture(scope="module")
def reflex_run(tmp_path_factory):
    """4.5 s of the shipped reflex gait (NumPy engine) with activations logged."""
    path = tmp_path_factory.mktemp("reflex") / "reflex.h5"
    assert main(["simulate", REFLEX, "--duration", "4.5", "--engine", "numpy", "--out", str(path),
                 "--groups", "q_qd,contact,activations"]) == 0
    return path


def test_compare_times_the_reflex_muscles(reflex_run, tmp_path, capsys):
    """Geyer & Herr's soleus is driven by its own force in stance only, so it fires within stance
    and goes off by toe-off; its tibialis by its length in swing, so it is on in swing. The text,
    JSON and figure carry the same numbers."""
    import matplotlib.pyplot as plt
    kept = []
    close, plt.close = plt.close, kept.append
    try:
        fig_path = tmp_path / "cmp.png"
        capsys.readouterr()
        assert main(["compare", str(reflex_run), "--settle", "1", "--json", "--out", str(fig_path)]) == 0
    finally:
        plt.close = close
    out = json.loads(capsys.readouterr().out)
    timed = out["muscles"]
    assert timed["signal"] == "activation" and timed["unmapped"] == []
    assert set(timed["muscles"]) == {f"{s}{g}" for s in "lr" for g in
                                     ("GLU", "HFL", "HAM", "RF", "VAS", "GAS", "SOL", "TA")}
    for side in "lr":
        stance = out["timing"]["ours"][side]["stance_percent"]
        sol, ta = timed["muscles"][f"{side}SOL"], timed["muscles"][f"{side}TA"]
        assert 0 < sol["peak_percent"] < stance
        assert all(b <= stance + 5 for a, b in sol["on"] if a <= b)
        assert any(mt.inside(p, ta["on"]) for p in range(int(stance) + 5, 90))
        assert -1 <= sol["r_cmc"] <= 1
    assert timed["reference"]["SOL"]["cmc_muscles"] == ["soleus_r"]
    fig, = kept
    panels = [ax for ax in fig.axes if ax.get_title().startswith("SOL:")]
    assert len(panels) == 1 and len(fig.axes) == 6 + 8
    lines = {ln.get_label().split(":")[0]: ln for ln in panels[0].lines}
    assert set(lines) == {"lSOL", "rSOL", "CMC (gait2392)"}
    assert f"peak {timed['muscles']['lSOL']['peak_percent']:.0f} %" in lines["lSOL"].get_label()
    plt.close(fig)
    assert fig_path.stat().st_size > 10_000
    assert main(["compare", str(reflex_run), "--settle", "1"]) == 0
    text = capsys.readouterr().out
    assert "muscle timing (activation" in text and "rSOL" in text and "CMC peaks:" in text


def test_compare_without_muscle_channels_says_so(tmp_path):
    path = tmp_path / "noact.h5"
    assert main(["simulate", REFLEX, "--duration", "0.3", "--engine", "numpy", "--out", str(path),
                 "--groups", "q_qd,contact"]) == 0
    result = {"muscles": analysis.run_muscle_timing(Run(str(path)), 0, None, 0.0)[0]}
    assert result["muscles"]["signal"] is None
    assert mt.summary_lines(result) == ["  muscle timing: not measured (record the activations or "
                                        "excitations group, e.g. `--groups q_qd,contact,activations`)"]


# ------------------------------------------------------------------ the objective term

EXPERIMENT = """
gait = "REFLEX"
duration = 4.5
[objective]
muscle_timing = SETTING
[[parameters]]
select = "reflex.SOL.gain"
bounds = [0.5, 2.0]
relative = "factor"
[driver]
kind = "cma"
stop = { generations = 1 }
""".replace("REFLEX", REFLEX)


def term(**settings) -> dict:
    return {"muscle_timing": {"weight": 1.0, **MuscleTiming.settings, **settings}}


@pytest.fixture(scope="module")
def reflex_model():
    gait = load_gait(REFLEX)
    return gait, build_model(gait, muscle_set(gait, gait.actuation), engine="numpy")


def test_term_equals_compares_measure(reflex_model):
    """The term from the Accumulator = muscle_timing.penalty of compare's timing of the same
    rollout's recorded trajectory (100 Hz), for the window and the CMC parts."""
    gait, model = reflex_model
    accs = [Accumulator(term(settle=1.0), model, 1), Accumulator(term(window=0.0, cmc=1.0, settle=1.0), model, 1)]
    res, = simkit.rollout(model, [gait.controller], 4.5, accumulators=accs,
                          record=simkit.Record(groups=("q_qd", "contact", "activations"), rate_hz=100.0))
    assert not res.failure
    ours = analysis.trajectory_gait(gait.biped, res.trajectory)
    curves = analysis.muscle_curves(ours.time, dict(zip(model.muscles.names, res.trajectory["activation"].T)),
                                    ours.events, TABLE, 1.0)
    timed = mt.timing(curves, TABLE, analysis.cmc_curves())
    window, cmc = accs[0].result()["muscle_timing"][0], accs[1].result()["muscle_timing"][0]
    assert window == pytest.approx(mt.penalty(timed, 1.0, 0.0), abs=1e-9)
    assert cmc == pytest.approx(mt.penalty(timed, 0.0, 1.0), rel=1e-9)
    assert 0 < cmc < 16 * 2
    # too short for a stride after settle: the worst the measure can be
    acc = Accumulator(term(settle=1.0, cmc=1.0), model, 1)
    simkit.rollout(model, [gait.controller], 0.5, accumulators=[acc])
    assert acc.result()["muscle_timing"][0] == mt.worst_penalty(16, 16, 1.0, 1.0)


def test_experiment_reads_the_term():
    exp = parse_experiment(EXPERIMENT.replace("SETTING", "{ weight = 0.1, cmc = 2 }"), "x.toml")
    assert exp.objective["muscle_timing"] == {**MuscleTiming.settings, "weight": 0.1, "cmc": 2.0}


@pytest.mark.parametrize("setting, problem", [
    ('{ signal = "emg" }', "objective.muscle_timing.signal: 'emg' is none of activation, excitation"),
    ('{ window = -1.0 }', "objective.muscle_timing.window: must be a number >= 0"),
    ('{ window = 0.0 }', "both 0"),
    ('{ settle = -2.0 }', "objective.muscle_timing.settle: must be >= 0"),
])
def test_bad_settings_are_one_line(setting, problem):
    with pytest.raises(MusclegaitError) as exc:
        parse_experiment(EXPERIMENT.replace("SETTING", setting), "x.toml")
    assert problem in str(exc.value) and "\n" not in str(exc.value)


def test_a_model_whose_muscles_map_onto_no_group_is_refused():
    gait = load_gait("fWalk")
    model = build_model(gait, load_muscles("elbow-pair", gait.biped), engine="numpy")
    with pytest.raises(MusclegaitError, match="none of the muscles .* maps onto a muscle group"):
        Accumulator(term(), model, 1)
