"""`musclegait compare` and `storage.analysis`: the .mot reader against OpenSim, the reference
trial's events, identities of the gait-cycle measures, the muscle gait's heel strikes, the CLI."""
import json
import math

import numpy as np
import pytest

from gaits.errors import MusclegaitError
from gaits.library import load_biped
from optimize.cli import main
from storage import analysis, opensim_coords
from storage.interop import mot

SHIPPED = [analysis.REFERENCE_IK, analysis.REFERENCE_GRF]
README_HEEL_STRIKES = {"l": (1.247, 2.460), "r": (0.618, 1.853)}      # gaits/reference/README.md


# ------------------------------------------------------------------ the reader

@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_reader_equals_opensim(path):
    opensim = pytest.importorskip("opensim")
    ours = mot.read(path)
    table = opensim.TimeSeriesTable(str(path))
    assert ours.columns == tuple(table.getColumnLabels())
    np.testing.assert_array_equal(ours.time, np.array(table.getIndependentColumn()))
    np.testing.assert_array_equal(ours.data, table.getMatrix().to_numpy())
    assert ours.in_degrees
    assert ours.header["nRows"] == str(len(ours.time))
    np.testing.assert_array_equal(ours.column(ours.columns[3]), ours.data[:, 3])


@pytest.mark.parametrize("content, problem", [
    (b"", "empty file"),
    (b"version=1\ntime\ta\n0\t1\n", "no 'endheader'"),
    (b"endheader\ntime\ta\tb\n0\t1\t2\n0.1\t1\n", "2 values, the header names 3 columns"),
    (b"endheader\ntime\ta\n0\t1\n0.1\tx\n", "non-numeric value 'x'"),
    (b"endheader\nframe\ta\n0\t1\n", "no time column"),
    (b"endheader\ntime\ta\n", "no rows of data"),
    (b"endheader\ntime\ta\n0\t\xff\n", "not a UTF-8 text file"),
    (b"nRows=3\nendheader\ntime\ta\n0\t1\n", "the header says 3, the file has 1"),
])
def test_bad_files_are_one_line(tmp_path, content, problem):
    path = tmp_path / "bad.mot"
    path.write_bytes(content)
    with pytest.raises(MusclegaitError) as exc:
        mot.read(path)
    msg = str(exc.value)
    assert str(path) in msg and problem in msg and "\n" not in msg


def test_column_by_name_names_the_columns():
    table = mot.read(analysis.REFERENCE_IK)
    assert table.column("knee_angle_r").shape == table.time.shape
    with pytest.raises(MusclegaitError, match="no column 'knee'.*knee_angle_r"):
        table.column("knee")


# ------------------------------------------------------------------ reference events

def test_reference_heel_strikes_from_forces_match_the_readme():
    ref = analysis.reference_gait()
    t, ev = ref.force_time, ref.force_events
    dt = float(np.median(np.diff(t)))
    for s, side in enumerate(analysis.SIDES):
        got = t[ev.heel_strikes[s]]
        assert len(got) == 2
        np.testing.assert_allclose(got, README_HEEL_STRIKES[side], atol=dt)
    assert abs(ref.body_weight - 714) < 10               # mean vertical force over whole strides


def test_kinematic_heel_strikes_land_near_the_force_events():
    ref = analysis.reference_gait()
    kin = analysis.kinematic_events(ref.coords)
    dt = float(np.median(np.diff(ref.time)))             # 60 Hz
    matched = 0
    for s, side in enumerate(analysis.SIDES):
        for hs in README_HEEL_STRIKES[side]:
            if hs < ref.time[0] + 0.25:     # the IK starts at 0.5 s, inside that foot's excursion
                continue
            nearest = np.min(np.abs(ref.time[kin.heel_strikes[s]] - hs))
            assert nearest <= 3 * dt + 1e-9, (side, hs, nearest)
            matched += 1
    assert matched >= 3


# ------------------------------------------------------------------ the coordinate table

def test_mapping_table_signs():
    names = set(opensim_coords.layout(load_biped("bipV2")).names)
    for mine, theirs, sign, _ in analysis.MAPPING:
        assert {f"{mine}_l", f"{mine}_r"} <= names
        assert sign == (-1.0 if theirs == "knee_angle" else 1.0)
    lay = opensim_coords.layout(load_biped("bipV2"))
    c = np.zeros((1, len(lay.names)))
    i = lay.names.index
    c[0, i("knee_angle_r")] = math.radians(30)            # ours: knee flexion > 0
    c[0, i("hip_flexion_l")] = math.radians(20)
    c[0, i("ankle_angle_r")] = math.radians(10)           # dorsiflexion
    c[0, 0] = 0.0
    q = opensim_coords.q_of(lay, c)
    back = np.degrees(opensim_coords.coordinates(lay, q))[0]
    g = analysis.to_gait2392(dict(zip(lay.names, back)))
    assert g["knee_angle_r"] == pytest.approx(-30) and g["hip_flexion_l"] == pytest.approx(20)
    assert g["ankle_angle_r"] == pytest.approx(10) and g["knee_angle_l"] == pytest.approx(0)


# ------------------------------------------------------------------ identities

def test_reference_against_itself():
    ref = analysis.reference_gait()
    res = analysis.compare(ref, ref, settle=0.0)
    for name, per in res["coordinates"].items():
        for side, m in per.items():
            assert m["r"] == pytest.approx(1.0, abs=1e-12) and m["rms"] == pytest.approx(0, abs=1e-12)
            assert m["ours"] == m["reference"]
    assert res["coordinates"]["knee_angle"]["r"]["reference"]["rom"] == pytest.approx(71, abs=1.5)
    assert res["coordinates"]["hip_flexion"]["r"]["reference"]["rom"] == pytest.approx(43, abs=1.5)
    vf = res["vertical_force"]
    assert vf["ours"] == vf["reference"] and 0.9 < vf["reference"]["r"]["peak1"] < 1.4
    tr = res["timing"]["reference"]
    assert tr["r"]["stride_time"] == pytest.approx(1.235, abs=0.002)
    assert tr["l"]["stride_time"] == pytest.approx(1.213, abs=0.002)


def _sine_gait(name, phase, offset, period=1.0, amp=20.0):
    t = np.arange(0.0, 10.0 + 1e-9, 0.005)
    x = amp * np.sin(2 * np.pi * t / period + phase) + offset
    hs = np.flatnonzero(np.isclose(np.mod(t + 1e-9, period), 0.0, atol=1e-6))[1:]
    coords = {f"{c}_{s}": x for c in analysis.COMPARED for s in analysis.SIDES}
    ev = analysis.Events((hs, hs), None, "synthetic")
    return analysis.Gait(name, t, coords, ev)


@pytest.mark.parametrize("phase, offset", [(0.0, 5.0), (math.pi / 3, 0.0), (math.pi / 2, -3.0)])
def test_shifted_sine_gives_the_known_r_and_rms(phase, offset):
    amp = 20.0
    ref, ours = _sine_gait("ref", 0.0, 0.0), _sine_gait("ours", phase, offset)
    m = analysis.compare(ours, ref, settle=0.0)["coordinates"]["knee_angle"]["l"]
    # over whole periods: r = cos(phase), RMS^2 = offset^2 + 2 amp^2 sin^2(phase / 2); the
    # 101-point grid repeats its end point, hence the tolerances
    assert m["r"] == pytest.approx(math.cos(phase), abs=0.01)
    assert m["rms"] == pytest.approx(math.hypot(offset, math.sqrt(2) * amp * math.sin(phase / 2)),
                                     rel=0.01, abs=1e-9)
    assert m["ours"]["rom"] == pytest.approx(2 * amp, rel=1e-3)
    assert m["ours"]["max_percent"] == pytest.approx(100 * ((0.25 - phase / (2 * np.pi)) % 1), abs=1)


def test_run_against_its_own_exported_mot(muscle_run, tmp_path):
    from storage.export import write_mot
    from storage.reader import Run
    mot_path = write_mot(Run(str(muscle_run)), 0, tmp_path / "own.mot")
    res = analysis.compare_run(muscle_run, 0, reference=mot_path, settle=0.0, events="kinematics")
    assert res["events"]["reference"].startswith("kinematics")
    for per in res["coordinates"].values():
        for m in per.values():
            assert m["strides"] == m["reference_strides"] >= 8
            assert m["r"] == pytest.approx(1.0, abs=1e-9) and m["rms"] < 1e-4


# ------------------------------------------------------------------ our heel strikes

def test_muscle_gait_one_heel_strike_per_stride_per_side(muscle_run):
    from storage.reader import Run
    run = Run(str(muscle_run))
    tr = run.rollout(0, ["foot_force", "stance"]).trajectory
    t, fy = tr["time"], tr["foot_force"][:, :, 1]
    ev = analysis.force_events(t, fy)
    swaps = analysis.stance_events(tr["stance"])
    raw = sum(int(np.sum((fy[:-1, s] < 20) & (fy[1:, s] >= 20))) for s in range(2))
    hs = ev.heel_strikes
    assert raw > len(hs[0]) + len(hs[1]) + 10          # the swing foot scuffs mid-swing: not strikes
    events = sorted([(k, 0) for k in hs[0]] + [(k, 1) for k in hs[1]])
    assert all(a[1] != b[1] for a, b in zip(events, events[1:]))   # the feet alternate
    for s in range(2):                                  # each strike is a stance swap to that foot
        assert len(hs[s]) >= 10
        for k in hs[s]:
            assert np.min(np.abs(swaps.heel_strikes[s] - k)) <= 2
        assert np.all(ev.toe_offs[s][:-1] > hs[s][:-1])
    g = analysis.run_gait(run, 0, "stance")
    res = analysis.compare(g, analysis.reference_gait())
    assert res["timing"]["ours"]["l"]["strides"] >= 8


# ------------------------------------------------------------------ the command

def test_cli_end_to_end(tmp_path, capsys):
    path, fig = tmp_path / "fwalk.h5", tmp_path / "cycle.png"
    assert main(["simulate", "fWalk", "--duration", "6", "--out", str(path),
                 "--groups", "q_qd,contact"]) == 0
    capsys.readouterr()
    assert main(["compare", str(path), "--json", "--out", str(fig)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert fig.stat().st_size > 10_000 and out["figure"] == str(fig)
    assert out["reference"] == "subject01_walk1_ik.mot" and out["rollout"] == 0
    knee = out["coordinates"]["knee_angle"]["r"]
    assert 0.5 < knee["r"] <= 1 and knee["rms"] > 0 and knee["reference"]["rom"] > 60
    assert out["vertical_force"]["reference"]["l"]["stances"] >= 1
    assert 0.8 < out["timing"]["ours"]["stride_time"] < 1.6
    assert main(["compare", str(path)]) == 0
    text = capsys.readouterr().out
    assert "knee_angle" in text and "stride time" in text


def test_cli_errors_are_one_line(tmp_path, capsys):
    path = tmp_path / "com.h5"
    assert main(["simulate", "fWalk", "--duration", "0.2", "--out", str(path), "--groups", "com"]) == 0
    capsys.readouterr()
    assert main(["compare", str(path)]) == 2
    err = capsys.readouterr().err
    assert "q_qd" in err and "contact" in err and err.count("\n") == 1
    bad = tmp_path / "bad.mot"
    bad.write_text("time\ta\n0\t1\n")
    assert main(["compare", str(path), "--reference", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(bad) in err and "no 'endheader'" in err
