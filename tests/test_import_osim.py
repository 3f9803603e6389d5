"""`musclegait import-osim`: subject01's scaled gait2392 model (gaits/reference/subject01.osim)
imported without OpenSim, checked against OpenSim 4.6 on the original model at 20 poses of the
same subject's recorded trial: MTU lengths, moment arms about hip, knee and ankle, masses, centre
of mass, leg lengths; OpenSim's SimmSpline against ours; the imported biped standing on its own
contact for 1 s; a batch with different muscle strengths equal to its single runs; bad models
refused in one line with nothing written. Needs the `opensim` package; skipped without it."""
import dataclasses
import xml.etree.ElementTree as ET

import numpy as np
import pytest

osim = pytest.importorskip("opensim", reason="the opensim package is not installed "
                                              "(pip install -e '.[opensim]')")
osim.Logger.removeFileSink()                       # no opensim.log in the working directory
osim.Logger.setLevelString("error")                # nor a warning per missing display mesh

import simkit  # noqa: E402
from constant_excitation import ConstantExcitation  # noqa: E402
from gaits.builtin import GAIT_DIR  # noqa: E402
from gaits.library import load_biped  # noqa: E402
from gaits.muscles import load_muscles  # noqa: E402
from gaits.schema import JointActuation, MuscleSet  # noqa: E402
from optimize.cli import main  # noqa: E402
from simkit import Params, kinematics, pipeline  # noqa: E402
from storage.interop import mot  # noqa: E402
from storage.interop.osim_import import import_osim  # noqa: E402
from storage.interop.osim_import.coordinates import lengths_and_arms, q_of  # noqa: E402
from storage.interop.osim_import.functions import Function, evaluate  # noqa: E402
from oracles import open_opensim_model, set_opensim_pose  # noqa: E402  (tests/oracles.py)

MODEL = GAIT_DIR.parent / "reference" / "subject01.osim"
TRIAL = GAIT_DIR.parent / "reference" / "subject01_walk1_ik.mot"
POSES = 20
ARM_COORDINATES = [f"{c}_{s}" for s in "rl" for c in
                   ("hip_flexion", "hip_adduction", "hip_rotation", "knee_angle", "ankle_angle")]
# gait2392's quadriceps insert on moving path points (the patella, Delp 1990): fixed points
# cannot follow their moment arm about the knee (docs/import-osim.md)
QUADRICEPS = ("rect_fem", "vas_med", "vas_int", "vas_lat")


@pytest.fixture(scope="module")
def imported():
    im = import_osim(MODEL)
    return im, simkit.build(im.biped, muscles=im.muscles, engine="numpy")


@pytest.fixture(scope="module")
def trial_poses():
    """(coordinate names, (POSES, n) values in rad and m) evenly through the recorded trial."""
    trial = mot.read(TRIAL)
    rows = np.linspace(0, len(trial.time) - 1, POSES).astype(int)
    values = trial.data[rows].copy()
    angles = [i for i, n in enumerate(trial.columns) if not n.endswith(("_tx", "_ty", "_tz"))]
    if trial.in_degrees:
        values[:, angles] = np.radians(values[:, angles])
    return list(trial.columns), values


def opensim_model():
    return open_opensim_model(MODEL)



@pytest.fixture(scope="module")
def opensim_paths(trial_poses):
    """OpenSim's MTU lengths (POSES, nm) and moment arms (POSES, nm, ARM_COORDINATES) (each
    muscle about its own side's coordinates, 0 about the other's), muscles in the file's order."""
    names, values = trial_poses
    model, state = opensim_model()
    muscles = model.getMuscles()
    cs = model.getCoordinateSet()
    nm = muscles.getSize()
    lengths, arms = np.zeros((POSES, nm)), np.zeros((POSES, nm, len(ARM_COORDINATES)))
    for t in range(POSES):
        set_opensim_pose(model, state, names, values[t])
        for m in range(nm):
            muscle = muscles.get(m)
            lengths[t, m] = muscle.getLength(state)
            for c, coord in enumerate(ARM_COORDINATES):
                if coord[-1] == muscle.getName()[-1]:
                    arms[t, m, c] = muscle.computeMomentArm(state, cs.get(coord))
    return [muscles.get(m).getName() for m in range(nm)], lengths, arms


@pytest.fixture(scope="module")
def our_paths(imported, trial_poses):
    im, model = imported
    return lengths_and_arms(model, im.maps, q_of(model, im.maps, *trial_poses), ARM_COORDINATES)


def test_simm_spline_is_opensims():
    rng = np.random.default_rng(3)
    for n in (2, 3, 4, 7, 12):
        x, y = np.sort(rng.uniform(-2, 2, n)), rng.normal(size=n)
        spline = osim.SimmSpline()
        for a, b in zip(x, y):
            spline.addPoint(float(a), float(b))
        at = np.linspace(-3, 3, 61)                       # outside the knots too
        v = osim.Vector(1, 0.0)
        ref = []
        for a in at:
            v.set(0, float(a))
            ref.append(spline.calcValue(v))
        np.testing.assert_allclose(evaluate(Function("SimmSpline", tuple(x), tuple(y)), at), ref,
                                   rtol=0, atol=1e-12)


def test_names_masses_and_the_whole_body_are_opensims(imported, trial_poses):
    im, model = imported
    om, state = opensim_model()
    bodies = om.getBodySet()
    assert sorted(model.body_names) == sorted(bodies.get(i).getName() for i in range(bodies.getSize()))
    for b in im.biped.bodies:
        assert b.mass == bodies.get(b.name).getMass()                     # exact
    assert im.biped.total_mass == pytest.approx(om.getTotalMass(state), rel=1e-12)
    names, values = trial_poses
    kin = kinematics.forward_kinematics(model, q_of(model, im.maps, names, values),
                                        np.zeros((POSES, model.nv)))
    com = (model.body_mass[:, None] * kin.pos).sum(1) / model.total_mass
    index = {n: i for i, n in enumerate(model.body_names)}
    for t in (0, POSES // 2, POSES - 1):
        set_opensim_pose(om, state, names, values[t])
        ref = om.calcMassCenterPosition(state)
        ref = np.array([-ref.get(2), ref.get(1), ref.get(0)])              # our axes
        # 1 % of the height of the centre of mass above the ground, in each direction
        assert np.abs(com[t] - ref).max() < 0.01 * ref[1]
        for side in "rl":                                  # hip centre to ankle centre
            hip, ankle = (bodies.get(f"{n}_{side}").getPositionInGround(state) for n in ("femur", "talus"))
            ref_leg = np.linalg.norm([hip.get(i) - ankle.get(i) for i in range(3)])
            ours = np.linalg.norm(kin.anchor[t, model.joint_names.index(f"hip_{side}")] -
                                  kin.anchor[t, model.joint_names.index(f"ankle_{side}")])
            assert ours == pytest.approx(ref_leg, rel=0.01)
    assert index[im.biped.root] == 0


def test_mtu_lengths_within_2_percent_of_opensims(imported, opensim_paths, our_paths):
    names, ref, _ = opensim_paths
    assert names == list(imported[1].muscles.names)
    error = np.abs(our_paths[0] - ref) / ref
    worst = int(error.max(0).argmax())
    assert error.max() < 0.02, f"{names[worst]}: {100 * error.max():.2f} %"


def test_moment_arms_about_hip_knee_and_ankle_within_5_mm_of_opensims(opensim_paths, our_paths):
    names, _, ref = opensim_paths
    error = np.abs(our_paths[1] - ref)                                    # (POSES, nm, coords)
    quads = np.array([n.rsplit("_", 1)[0] in QUADRICEPS for n in names])
    worst = np.unravel_index(error[:, ~quads].argmax(), error[:, ~quads].shape)
    assert error[:, ~quads].max() < 0.005, \
        f"{np.array(names)[~quads][worst[1]]} about {ARM_COORDINATES[worst[2]]}: " \
        f"{1000 * error[:, ~quads].max():.1f} mm"
    # the quadriceps: their fixed insertions and groove points cost up to 15 mm about the knee,
    # 5 mm about the hip
    knees = [i for i, c in enumerate(ARM_COORDINATES) if c.startswith("knee")]
    assert error[:, quads][..., knees].max() < 0.015
    assert np.delete(error[:, quads], knees, axis=2).max() < 0.005


LEAN = 0.08     # rad: forward at the ankles, so that the COM sits over the middle of the feet


def standing(im):
    """(model, state): the imported biped with every joint a stiff passive spring toward the
    reference pose but the ankles, dorsiflexed LEAN, leaning LEAN forward, its lowest contact
    sphere on y = 0."""
    rest = {f"ankle_{s}": (LEAN,) for s in "lr"}
    springs = MuscleSet("springs", (), tuple(JointActuation(j.name, "passive", 3000.0, 0.0,
                                                            rest.get(j.name, ()))
                                             for j in im.biped.joints))
    model = simkit.build(im.biped, damping=20.0, muscles=springs, engine="numpy")
    state = simkit.state.reference_state(model)
    for name in rest:
        state.q[0, model.q_index[model.joint_names.index(name)]] = LEAN
    state.q[0, 3:7] = [np.cos(LEAN / 2), np.sin(LEAN / 2), 0.0, 0.0]
    kin = kinematics.forward_kinematics(model, state.q, state.qd)
    b = model.sphere_body
    y = kin.pos[0, b, 1] + (kin.R[0, b, 1] * model.sphere_pos).sum(-1) - model.sphere_radius
    state.q[0, 1] -= y.min()
    return model, state


def test_the_imported_biped_stands_on_its_own_feet(imported):
    """Held by joint springs, leaning over its feet: after 0.5 s of settling its contact force
    is its weight (1 %) and it stays up for the rest of 1 s, swaying less than 1 cm (the springs
    are no balance controller)."""
    model, state = standing(imported[0])
    params = Params()
    data = pipeline.init(model, params, state.q, state.qd)
    force, pelvis = [], []
    for _ in range(int(round(1.0 / model.dt))):
        data = pipeline.step(model, params, data)
        force.append(data.foot_force[0].sum(0)[1])
        pelvis.append(data.q[0, :3].copy())
    half = len(force) // 2
    weight = model.total_mass * model.gravity
    assert abs(np.mean(force[half:]) - weight) / weight < 0.01
    pelvis = np.array(pelvis[half:])
    assert np.abs(pelvis - pelvis[0]).max() < 0.01


def test_a_batch_with_different_strengths_equals_its_single_runs(imported):
    im, model = imported
    stronger = [MuscleSet(im.muscles.name, tuple(dataclasses.replace(m, fmax=m.fmax * k)
                                                 for m in im.muscles.muscles))
                for k in (0.7, 1.3)]
    cons = [ConstantExcitation(0.3), ConstantExcitation(0.3)]
    record = simkit.Record(("body_poses", "activations"), 200.0)
    both = simkit.rollout(model, cons, 0.15, record=record, muscles=stronger)
    for con, mset, got in zip(cons, stronger, both):
        one, = simkit.rollout(model, [con], 0.15, record=record, muscles=[mset])
        for key in ("body_pos", "body_quat", "activation"):
            assert np.array_equal(one.trajectory[key], got.trajectory[key])
    assert not np.array_equal(both[0].trajectory["body_pos"], both[1].trajectory["body_pos"])


def test_the_command_writes_files_that_load_as_imported(imported, tmp_path, capsys):
    out = tmp_path / "subject01"
    assert main(["import-osim", str(MODEL), "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "approximated:" in printed and "left out:" in printed and "92 muscles" in printed
    biped = load_biped(out / "biped.toml")
    assert biped == imported[0].biped
    assert load_muscles(out / "muscles.toml", biped) == imported[0].muscles
    assert (out / "import-report.txt").read_text() == imported[0].report() + "\n"


def retag(kind, name, tag):
    """A change renaming the element `kind` named `name` to `tag`."""
    def change(root):
        next(e for e in root.iter(kind) if e.get("name") == name).tag = tag
    return change


def rename_first_body(old, new):
    def change(root):
        next(e for e in root.iter("socket_parent_frame") if e.text == f"/bodyset/{old}").text = f"/bodyset/{new}"
    return change


BAD = [
    (None, "not an OpenSim model (not XML"),
    (retag("CustomJoint", "knee_r", "EllipsoidJoint"), "joint 'knee_r': unsupported joint type EllipsoidJoint"),
    (retag("Millard2012EquilibriumMuscle", "soleus_r", "RigidTendonMuscle"),
     "muscle 'soleus_r': unsupported muscle type RigidTendonMuscle"),
    (rename_first_body("calcn_r", "heel_r"), "no body 'heel_r' in the model"),
]


@pytest.mark.parametrize("change, message", BAD, ids=["not-xml", "joint-type", "muscle-type",
                                                       "missing-body"])
def test_a_bad_model_is_one_line_naming_it_and_nothing_is_written(change, message, tmp_path, capsys):
    bad = tmp_path / "bad.osim"
    if change is None:
        bad.write_text("this is not XML <", encoding="utf-8")
    else:
        tree = ET.parse(MODEL)
        change(tree.getroot())
        tree.write(bad, encoding="utf-8")
    out = tmp_path / "out"
    assert main(["import-osim", str(bad), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err
    assert not out.exists()
