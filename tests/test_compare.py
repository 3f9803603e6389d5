"""`musclegait compare` and `storage.analysis`: the .mot reader against OpenSim, the reference
trial's events, identities of the gait-cycle measures, the muscle gait's heel strikes, the CLI."""
import dataclasses
import json
import math

import numpy as np
import pytest

from gaits.errors import MusclegaitError
from gaits.library import load_biped
from optimize.cli import main
from storage import analysis
from storage.interop import opensim_coords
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
        assert {analysis.column(mine, "l"), analysis.column(mine, "r")} <= names
        assert sign == (-1.0 if theirs == "knee_angle" else 1.0)
    assert set(analysis.COMPARED) <= set(analysis.known_coordinates())
    assert {"pelvis_tilt", "pelvis_list", "lumbar_extension"} <= set(analysis.MIDLINE)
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


# The rotation axes of gait2392's coordinates in their parent body's frame (x forward, y up,
# z right), as OpenSim's gait2392 model defines them (Delp et al. 1990; joints ground_pelvis,
# back, hip_r/_l, knee_r/_l, ankle_r/_l, subtalar_r/_l): a coordinate's value is the rotation
# of the child about that axis (right-hand rule). gait2392's ankle and subtalar axes are oblique
# (ankle_r (-0.105, -0.174, 0.979), subtalar_r (0.787, 0.605, -0.121); _l mirrored): here
# their principal directions, dorsiflexion about the lateral axis and inversion about the
# forward one.
GAIT2392_AXES = {
    "pelvis_tilt": (0, 0, 1), "pelvis_list": (1, 0, 0), "pelvis_rotation": (0, 1, 0),
    "lumbar_extension": (0, 0, 1), "lumbar_bending": (1, 0, 0), "lumbar_rotation": (0, 1, 0),
    "hip_flexion_r": (0, 0, 1), "hip_adduction_r": (1, 0, 0), "hip_rotation_r": (0, 1, 0),
    "hip_flexion_l": (0, 0, 1), "hip_adduction_l": (-1, 0, 0), "hip_rotation_l": (0, -1, 0),
    "knee_angle_r": (0, 0, 1), "knee_angle_l": (0, 0, 1),
    "ankle_angle_r": (0, 0, 1), "ankle_angle_l": (0, 0, 1),
    "subtalar_angle_r": (1, 0, 0), "subtalar_angle_l": (-1, 0, 0),
}
X, Y, Z = 0, 1, 2                                      # our frame: x left, y up, z forward


def _ours(axis_opensim) -> np.ndarray:
    """An OpenSim (x forward, y up, z right) direction in our frame (x left, y up, z forward)."""
    fx, uy, rz = axis_opensim
    return np.array([-rz, uy, fx], float)


def _pose_coordinates(biped, relative: dict) -> dict:
    """gait2392 coordinates (deg) of the pose whose bodies turn by relative[child] = (axis in our
    parent frame, deg) against their parents (the pelvis against the ground): body
    orientations built from the root out, then read as a logged rollout's body poses are
    (opensim_coords.q_from_poses, as run_gait does)."""
    from simkit import spatial
    from gaits.schema import breadth_first
    lay = opensim_coords.layout(biped)
    names = [b.name for b in biped.bodies]

    def rel(body):
        axis, deg = relative.get(body, ((1.0, 0.0, 0.0), 0.0))
        return spatial.axis_angle_quat(np.asarray(axis, float), math.radians(deg))

    world = {biped.root: rel(biped.root)}
    for j in breadth_first(biped.root, biped.joints):
        world[j.child] = spatial.quat_mul(world[j.parent], rel(j.child))
    quat = np.array([[world[n] for n in names]])
    pos = np.zeros((1, len(names), 3))
    pos[0, names.index(biped.root)] = biped.root_position
    q = opensim_coords.q_from_poses(lay, names, pos, quat)
    c = np.degrees(opensim_coords.coordinates(lay, q))[0]
    return analysis.to_gait2392(dict(zip(lay.names, c)))


def _child_of(biped, coordinate) -> str:
    """The body a gait2392 coordinate turns, on our biped (via its joint's OpenSim layout)."""
    mine, _ = analysis.ours_of(coordinate)
    lay = opensim_coords.layout(biped)
    return next(j.child for j in lay.joints if mine in [c.name for c in j.rotations])


@pytest.mark.parametrize("coordinate", sorted(GAIT2392_AXES))
def test_known_pose_gives_gait2392s_value_and_sign(coordinate):
    """A body turned by 17 deg about gait2392's axis of `coordinate` (in our frame) reads as
    coordinate = +17 deg after MAPPING, every other mapped coordinate 0: the same axes, signs and
    names as gait2392's (the knee turned so is hyperextended: ours -17, gait2392's +17)."""
    biped = load_biped("bipV2")
    child = _child_of(biped, coordinate)
    g = _pose_coordinates(biped, {child: (_ours(GAIT2392_AXES[coordinate]), 17.0)})
    assert {analysis.column(c, s) for c in analysis.COMPARED for s in analysis.SIDES} <= set(g)
    for k, v in g.items():
        assert v == pytest.approx(17.0 if k == coordinate else 0.0, abs=1e-9), k


def test_anterior_pelvic_tilt_and_trunk_extension():
    """Pelvis tilted forward (its top toward +z, forward) by 12 deg, the torso extended (leaning
    back) by 15 deg against the pelvis, the right pelvis side dropped by 5 deg, the left hip
    flexed by 25 deg, the right knee flexed by 40 deg: gait2392's pelvis_tilt = -12 (anterior
    < 0), lumbar_extension = +15, pelvis_list = +5 (right side down), hip_flexion_l = +25,
    knee_angle_r = -40 (flexion < 0)."""
    from simkit import spatial
    biped = load_biped("bipV2")
    left, up, forward = np.eye(3)
    anterior = (left, 12.0)            # about +x (left): the up axis turns toward +z (forward)
    R = spatial.quat_to_mat(spatial.axis_angle_quat(anterior[0], math.radians(anterior[1])))
    assert (R @ up)[Z] > 0.2                               # the pelvis's top leans forward
    extended = (-left, 15.0)           # about the right axis: the torso's up turns backward
    assert (spatial.quat_to_mat(spatial.axis_angle_quat(extended[0], math.radians(15))) @ up)[Z] < -0.2
    g = _pose_coordinates(biped, {"pelvis": anterior, "torso": extended})
    assert g["pelvis_tilt"] == pytest.approx(-12.0) and g["lumbar_extension"] == pytest.approx(15.0)
    assert g["pelvis_list"] == pytest.approx(0.0, abs=1e-9)
    # right side down: about +z (forward) the pelvis's right (-x) turns down
    down = (forward, 5.0)
    assert (spatial.quat_to_mat(spatial.axis_angle_quat(forward, math.radians(5))) @ -left)[Y] < 0
    flexed = {"lUpperleg": (-left, 25.0), "rLowerleg": (left, 40.0)}
    turn = {b: spatial.quat_to_mat(spatial.axis_angle_quat(a, math.radians(d))) for b, (a, d) in flexed.items()}
    assert (turn["lUpperleg"] @ -up)[Z] > 0.2 and (turn["rLowerleg"] @ -up)[Z] < -0.2   # knee forward, foot back
    g = _pose_coordinates(biped, {"pelvis": down, **flexed})
    assert g["pelvis_list"] == pytest.approx(5.0) and g["pelvis_tilt"] == pytest.approx(0.0, abs=1e-9)
    assert g["hip_flexion_l"] == pytest.approx(25.0) and g["knee_angle_r"] == pytest.approx(-40.0)


# ------------------------------------------------------------------ identities

def test_reference_against_itself():
    ref = analysis.reference_gait()
    res = analysis.compare(ref, ref, settle=0.0)
    assert list(res["coordinates"]) == list(analysis.COMPARED) and res["missing"] == {}
    for name, per in res["coordinates"].items():
        assert list(per) == list(analysis.SIDES)
        for side, m in per.items():
            if name == "subtalar_angle":          # locked in subject01's IK: constant, no r
                assert math.isnan(m["r"]) and m["reference"]["rom"] < analysis.FLAT
            else:
                assert m["r"] == pytest.approx(1.0, abs=1e-12)
            assert m["rms"] == pytest.approx(0, abs=1e-12) and m["ours"] == m["reference"]
    text = "\n".join(analysis.summary_lines(res))
    assert "r n/a where a curve is constant: ours subtalar_angle_l (15.1 deg)" in text
    assert "pelvis_tilt posterior tilt (anterior < 0)" in text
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
    coords = {analysis.column(c, s): x for c in analysis.COMPARED for s in analysis.SIDES}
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
    from storage.interop.export import write_mot
    from storage.reader import Run
    mot_path = write_mot(Run(str(muscle_run)), 0, tmp_path / "own.mot")
    res = analysis.compare_run(muscle_run, 0, reference=mot_path, settle=0.0, events="kinematics")
    assert res["events"]["reference"].startswith("kinematics")
    assert list(res["coordinates"]) == list(analysis.COMPARED) and res["missing"] == {}
    for per in res["coordinates"].values():
        for m in per.values():
            assert m["strides"] == m["reference_strides"] >= 8
            assert m["r"] == pytest.approx(1.0, abs=1e-9) and m["rms"] < 1e-4


def test_midline_coordinates_are_cut_at_each_foots_strikes():
    """pelvis_tilt is one column; its left and right curves are that column over the left and
    the right foot's strides (the reference's pelvis list mirrors between them: r = -0.94)."""
    ref = analysis.reference_gait()
    res = analysis.compare(ref, ref, settle=0.0)
    for s, side in enumerate(analysis.SIDES):
        sp = analysis.strides(ref.events, s, ref.time)
        want = analysis.normalise(ref.time, ref.coords["pelvis_tilt"], sp).mean(0)
        np.testing.assert_array_equal(res["curves"]["pelvis_tilt"][side]["reference_mean"], want)
    lst = res["curves"]["pelvis_list"]
    assert analysis.curve_measures(lst["l"]["reference_mean"], lst["r"]["reference_mean"])["r"] < -0.9
    assert analysis.tracked_columns(["pelvis_tilt", "lumbar_extension_r"]) == [
        "pelvis_tilt_l", "pelvis_tilt_r", "lumbar_extension_r"]
    assert analysis.source_column("pelvis_tilt_r") == "pelvis_tilt" == analysis.ours_of("pelvis_tilt_l")[0]
    curves = analysis.reference_curves(columns=["pelvis_tilt_l", "pelvis_tilt_r"])
    np.testing.assert_array_equal(curves["pelvis_tilt_r"], res["curves"]["pelvis_tilt"]["r"]["reference_mean"])


def _hinge_ankle_biped():
    """bipV2 with hinge ankles (dorsiflexion only): no subtalar coordinate."""
    biped = load_biped("bipV2")
    joints = tuple(dataclasses.replace(j, type="hinge", axes=(j.axes[0],), limits=j.limits[:2])
                   if j.name.endswith("Ankle") else j for j in biped.joints)
    return dataclasses.replace(biped, joints=joints)


def test_a_coordinate_our_biped_lacks_is_reported_not_skipped():
    biped = _hinge_ankle_biped()
    lay = opensim_coords.layout(biped)
    assert "subtalar_angle_l" not in lay.names and "ankle_angle_l" in lay.names
    t = np.arange(0.0, 8.0, 0.01)
    c = np.zeros((len(t), len(lay.names)))
    c[:, lay.names.index("pelvis_ty")] = 1.0
    for k, side in enumerate(analysis.SIDES):                # 1 s strides, the feet half apart
        phase = 2 * np.pi * (t + 0.5 * k)
        c[:, lay.names.index(f"hip_flexion_{side}")] = np.radians(20 * np.cos(phase))
        c[:, lay.names.index(f"knee_angle_{side}")] = np.radians(30 + 30 * np.sin(phase))
        c[:, lay.names.index(f"ankle_angle_{side}")] = np.radians(10 * np.sin(phase))
    c[:, lay.names.index("pelvis_tilt")] = np.radians(3 * np.sin(4 * np.pi * t))
    force = np.zeros((len(t), 2, 3))
    for k in range(2):
        force[:, k, 1] = np.where(np.mod(t + 0.5 * k, 1.0) < 0.6, 400.0, 0.0)
    ours = analysis.trajectory_gait(biped, {"time": t, "q": opensim_coords.q_of(lay, c),
                                            "foot_force": force}, "hinge ankles")
    res = analysis.compare(ours, analysis.reference_gait(), settle=1.0)
    assert res["missing"] == {"subtalar_angle": "ours has no subtalar_angle_l or subtalar_angle_r"}
    assert list(res["coordinates"]) == [n for n in analysis.COMPARED if n != "subtalar_angle"]
    m = res["coordinates"]["ankle_angle"]["l"]
    assert m["strides"] >= 5 and m["ours"]["rom"] == pytest.approx(20, abs=0.1)
    assert math.isnan(res["coordinates"]["hip_rotation"]["r"]["r"])   # ours constant (0): no r
    text = "\n".join(analysis.summary_lines(res))
    assert "not compared: subtalar_angle (ours has no subtalar_angle_l or subtalar_angle_r)" in text
    assert "ours hip_rotation_r (0.0 deg)" in text
    # a reference without a column: the same, the other way round
    ref = analysis.reference_gait()
    short = dataclasses.replace(ref, coords={k: v for k, v in ref.coords.items() if k != "lumbar_extension"})
    res = analysis.compare(ref, short, settle=0.0)
    assert res["missing"] == {"lumbar_extension": "the reference has no lumbar_extension"}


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
    assert list(out["coordinates"]) == list(analysis.COMPARED) and out["missing"] == {}
    for name in ("pelvis_tilt", "pelvis_list", "lumbar_extension", "hip_rotation", "subtalar_angle"):
        assert set(out["coordinates"][name]) == {"l", "r"}
    assert out["coordinates"]["subtalar_angle"]["l"]["r"] is None          # nan -> null
    knee = out["coordinates"]["knee_angle"]["r"]
    assert 0.5 < knee["r"] <= 1 and knee["rms"] > 0 and knee["reference"]["rom"] > 60
    assert out["vertical_force"]["reference"]["l"]["stances"] >= 1
    assert 0.8 < out["timing"]["ours"]["stride_time"] < 1.6
    assert main(["compare", str(path)]) == 0
    text = capsys.readouterr().out
    assert "knee_angle" in text and "stride time" in text
    assert "lumbar_extension r" in text and "one curve each, cut at each foot's heel strikes" in text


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
