"""OpenSim itself checks the exported model: it loads, its mass, centre of mass and body poses are
our forward kinematics, its muscle lengths and moment arms are ours, a simulated fWalk's .mot
puts its bodies where our log has them, and its muscle curves are the Hill curves of simkit.muscle.curves.

Needs the `opensim` package (`pip install -e '.[opensim]'`); skipped without it."""
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

osim = pytest.importorskip("opensim", reason="the opensim package is not installed "
                                              "(pip install -e '.[opensim]')")

import simkit  # noqa: E402
from gaits import toml_io  # noqa: E402
from gaits.library import load_biped  # noqa: E402
from gaits.muscles import MUSCLE_SETS, load_muscles  # noqa: E402
from gaits.schema import Muscle, MuscleSet, ViaPoint  # noqa: E402
from optimize.cli import main  # noqa: E402
from simkit.kinematics import center_of_mass, forward_kinematics  # noqa: E402
from simkit.muscle import curves  # noqa: E402
from simkit.muscle.model import TENDON  # noqa: E402
from simkit.muscle.stage import MuscleParams, fibre, hill_force  # noqa: E402
from storage.interop import opensim_coords  # noqa: E402
from storage.interop.opensim_model import write_osim  # noqa: E402
from storage.reader import Run  # noqa: E402
from oracles import open_opensim_model, set_opensim_pose  # noqa: E402  (tests/oracles.py)


def via(*points):
    return tuple(ViaPoint(b, p) for b, p in points)


def leg_muscles(tendon="rigid") -> MuscleSet:
    """Hip, knee and ankle muscles (two biarticular) with SCONE H0918-like Fmax; l_opt 40 % and
    l_slack 60 % of the reference-pose MTU length (the fibre at l_opt in the reference pose)."""
    sim = simkit.build(load_biped("bipV2"))
    muscles = MuscleSet("legs", (
        Muscle("glut_l", via(("pelvis", (0.09, -0.02, -0.1)), ("lUpperleg", (0.0, 0.12, -0.05))),
               1944.0, 0.147, 0.127),
        Muscle("iliopsoas_l", via(("pelvis", (0.08, 0.0, 0.07)), ("lUpperleg", (0.0, 0.1, 0.04))),
               2342.0, 0.1, 0.163),
        Muscle("vasti_l", via(("lUpperleg", (0.0, 0.0, 0.05)), ("lUpperleg", (0.0, -0.23, 0.06)),
                              ("lLowerleg", (0.0, 0.16, 0.05))), 4530.0, 0.087, 0.136),
        Muscle("rect_fem_l", via(("pelvis", (0.09, -0.02, 0.07)), ("lUpperleg", (0.0, -0.23, 0.06)),
                                 ("lLowerleg", (0.0, 0.16, 0.05))), 1169.0, 0.114, 0.305),
        Muscle("gastroc_l", via(("lUpperleg", (0.0, -0.22, -0.04)), ("lLowerleg", (0.0, 0.0, -0.05)),
                                ("lFoot", (0.0, -0.01, -0.09))), 2241.0, 0.06, 0.39),
        Muscle("soleus_l", via(("lLowerleg", (0.0, 0.0, -0.04)), ("lFoot", (0.0, -0.01, -0.09))),
               3549.0, 0.05, 0.25),
        Muscle("tib_ant_l", via(("lLowerleg", (0.01, -0.05, 0.045)), ("lFoot", (0.0, 0.0, 0.045))),
               1759.0, 0.098, 0.223),
        Muscle("hamstrings_r", via(("pelvis", (-0.09, -0.06, -0.08)), ("rLowerleg", (0.0, 0.15, -0.04))),
               2594.0, 0.109, 0.31),
    ), tendon=tendon)
    rest = our_lengths(sim, muscles, sim.q_ref[None])[0]
    return replace(muscles, muscles=tuple(replace(m, l_opt=0.4 * length, l_slack=0.6 * length)
                                          for m, length in zip(muscles.muscles, rest)))


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """(biped, layout, simkit model, muscle set, path of the .osim written by the CLI)."""
    folder = tmp_path_factory.mktemp("osim")
    muscles = leg_muscles()
    toml_io.write(muscles, folder / "legs.toml")
    out = folder / "bipv2.osim"
    assert main(["export-osim", "bipV2", "--muscles", str(folder / "legs.toml"), "-o", str(out)]) == 0
    biped = load_biped("bipV2")
    return biped, opensim_coords.layout(biped), simkit.build(biped), muscles, out



def vec(v) -> np.ndarray:
    return np.array([v.get(i) for i in range(3)])


def body_poses(model, state, names):
    """(nb, 3) positions and (nb, 3, 3) orientations of the named bodies, OpenSim's."""
    pos, rot = [], []
    for n in names:
        T = model.getBodySet().get(n).getTransformInGround(state)
        pos.append(vec(T.p()))
        rot.append([[T.R().get(i, j) for j in range(3)] for i in range(3)])
    return np.array(pos), np.array(rot)


def random_coordinates(lay, n, seed=1):
    rng = np.random.default_rng(seed)
    lo, hi = np.array([c.range for c in lay.coordinates]).T
    free = np.array([c.translation for c in lay.coordinates])
    lo, hi = np.where(free, -1.0, lo), np.where(free, 2.0, hi)         # translations: metres
    return rng.uniform(lo, hi, size=(n, len(lo)))


def test_the_model_loads_and_names_our_coordinates(exported):
    biped, lay, sim, muscles, path = exported
    model, state = open_opensim_model(path)
    cs = model.getCoordinateSet()
    assert [cs.get(i).getName() for i in range(cs.getSize())] == lay.names
    assert len(lay.names) == 6 + 28                              # the free pelvis + 28 DOF
    assert sorted(model.getBodySet().get(i).getName() for i in range(model.getNumBodies())) \
        == sorted(sim.body_names)
    assert [model.getMuscles().get(i).getName() for i in range(model.getMuscles().getSize())] \
        == [m.name for m in muscles.muscles]
    assert model.getContactGeometrySet().getSize() == len(sim.sphere_body) + 1   # + the ground
    hip = cs.get("hip_flexion_l")
    assert (hip.getRangeMin(), hip.getRangeMax()) == (-1.9, 1.3)     # our [-1.3, 1.9], negated
    assert cs.get("pelvis_ty").getDefaultValue() == biped.root_position[1]


def test_total_mass_and_centre_of_mass_are_ours(exported):
    biped, lay, sim, _, path = exported
    model, state = open_opensim_model(path)
    assert model.getTotalMass(state) == pytest.approx(biped.total_mass, rel=1e-15)
    coords = random_coordinates(lay, 5, seed=2)
    kin = forward_kinematics(sim, opensim_coords.q_of(lay, coords), np.zeros((5, sim.nv)))
    com = center_of_mass(sim, kin)[0]
    for t in range(5):
        set_opensim_pose(model, state, lay.names, coords[t])
        np.testing.assert_allclose(vec(model.calcMassCenterPosition(state)), com[t], rtol=0, atol=1e-12)


def test_every_body_pose_equals_our_forward_kinematics_at_20_random_poses(exported):
    _, lay, sim, _, path = exported
    model, state = open_opensim_model(path)
    coords = random_coordinates(lay, 20)
    q = opensim_coords.q_of(lay, coords)
    kin = forward_kinematics(sim, q, np.zeros((20, sim.nv)))
    worst = 0.0
    for t in range(20):
        set_opensim_pose(model, state, lay.names, coords[t])
        pos, rot = body_poses(model, state, sim.body_names)
        worst = max(worst, np.abs(pos - kin.pos[t]).max(), np.abs(rot - kin.R[t]).max())
    assert worst <= 1e-9
    # and the way back: our q -> coordinates gives the same coordinates (|middle angle| < 90 deg)
    np.testing.assert_allclose(opensim_coords.coordinates(lay, q), coords, rtol=0, atol=1e-12)


def our_lengths(sim, muscles, q):
    """(B, nm) MTU lengths: the sum of via-point segment lengths from our forward kinematics."""
    kin = forward_kinematics(sim, q, np.zeros((len(q), sim.nv)))
    out = np.zeros((len(q), len(muscles.muscles)))
    for k, m in enumerate(muscles.muscles):
        b = [sim.body_index(v.body) for v in m.via]
        pts = kin.pos[:, b] + (kin.R[:, b] @ np.array([v.pos for v in m.via])[..., None])[..., 0]
        out[:, k] = np.linalg.norm(np.diff(pts, axis=1), axis=-1).sum(-1)
    return out


def test_muscle_lengths_and_moment_arms_equal_ours(exported):
    """OpenSim's getLength and computeMomentArm against our via-point lengths and -dl/dtheta
    by central differences over each coordinate, at 20 random poses."""
    _, lay, sim, muscles, path = exported
    model, state = open_opensim_model(path)
    coords = random_coordinates(lay, 20, seed=3)
    n, h = len(lay.names), 1e-5
    osim_muscles = [model.getMuscles().get(m.name) for m in muscles.muscles]
    cs = model.getCoordinateSet()
    for t in range(20):
        set_opensim_pose(model, state, lay.names, coords[t])
        lengths = np.array([m.getLength(state) for m in osim_muscles])
        arms = np.array([[m.computeMomentArm(state, cs.get(c)) for c in lay.names] for m in osim_muscles])
        steps = coords[t] + h * np.concatenate((np.eye(n), -np.eye(n)))
        l_steps = our_lengths(sim, muscles, opensim_coords.q_of(lay, steps))
        ours = -(l_steps[:n] - l_steps[n:]).T / (2 * h)                       # (nm, ncoord)
        np.testing.assert_allclose(lengths, our_lengths(sim, muscles, opensim_coords.q_of(lay, coords[t:t + 1]))[0],
                                   rtol=1e-12)
        scale = np.abs(arms).max(axis=1, keepdims=True)
        assert (np.abs(ours - arms) <= 1e-6 * scale).all()
        crossing = np.abs(arms) > 1e-3 * scale
        assert crossing[[m.name for m in muscles.muscles].index("rect_fem_l"),
                        [lay.names.index("hip_flexion_l"), lay.names.index("knee_angle_l")]].all()


@pytest.mark.parametrize("name", MUSCLE_SETS)
def test_every_shipped_muscle_set_exports_with_our_lengths_and_moment_arms(name, tmp_path):
    """At 10 random poses: lengths to 1e-12, moment arms to 1e-6 of each muscle's largest."""
    biped = load_biped("bipV2")
    muscles, lay, sim = load_muscles(name, biped), opensim_coords.layout(biped), simkit.build(biped)
    path = tmp_path / f"{name}.osim"
    assert main(["export-osim", "bipV2", "--muscles", name, "-o", str(path)]) == 0
    model, state = open_opensim_model(path)
    osim_muscles = [model.getMuscles().get(m.name) for m in muscles.muscles]
    assert model.getMuscles().getSize() == len(muscles.muscles)
    cs = model.getCoordinateSet()
    coords, (n, h) = random_coordinates(lay, 10, seed=7), (len(lay.names), 1e-5)
    for t in range(10):
        set_opensim_pose(model, state, lay.names, coords[t])
        lengths = np.array([m.getLength(state) for m in osim_muscles])
        arms = np.array([[m.computeMomentArm(state, cs.get(c)) for c in lay.names] for m in osim_muscles])
        steps = coords[t] + h * np.concatenate((np.eye(n), -np.eye(n)))
        l_steps = our_lengths(sim, muscles, opensim_coords.q_of(lay, np.vstack((steps, coords[t:t + 1]))))
        np.testing.assert_allclose(lengths, l_steps[-1], rtol=1e-12)
        ours = -(l_steps[:n] - l_steps[n:2 * n]).T / (2 * h)
        assert (np.abs(ours - arms) <= 1e-6 * np.abs(arms).max(axis=1, keepdims=True)).all()


@pytest.fixture(scope="module")
def fwalk_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("fwalk") / "f.h5"
    assert main(["simulate", "fWalk", "--duration", "1", "--out", str(path),
                 "--groups", "q_qd,body_poses"]) == 0
    return path


def test_a_simulated_fwalk_as_mot_puts_the_bodies_where_our_log_has_them(exported, fwalk_run, tmp_path):
    _, lay, sim, _, path = exported
    mot = tmp_path / "f.mot"
    assert main(["export", str(fwalk_run), "--format", "mot", "--out", str(mot)]) == 0
    table = osim.TimeSeriesTable(str(mot))                   # OpenSim reads the file itself
    labels = list(table.getColumnLabels())
    assert labels == lay.names and table.getTableMetaDataAsString("inDegrees") == "yes"
    storage = osim.Storage(str(mot))
    assert storage.getSize() == table.getNumRows() == 101
    model, state = open_opensim_model(path)
    degrees = np.array([not c.translation for c in lay.coordinates])
    log = Run(fwalk_run).rollout(0).trajectory
    for row in range(0, table.getNumRows(), 10):
        values = np.array([table.getRowAtIndex(row)[i] for i in range(len(labels))])
        set_opensim_pose(model, state, labels, np.where(degrees, np.radians(values), values))
        pos, rot = body_poses(model, state, sim.body_names)
        quat = log["body_quat"][row].astype(float)
        logged_R = simkit.spatial.quat_to_mat(quat / np.linalg.norm(quat, axis=-1, keepdims=True))
        assert np.abs(pos - log["body_pos"][row]).max() < 2e-6          # float32 log
        assert np.abs(rot - logged_R).max() < 2e-6


def test_mot_from_body_poses_equals_mot_from_q(exported, fwalk_run):
    """The coordinates read back from the logged body poses equal those from the logged q."""
    biped, lay, _, _, _ = exported
    log = Run(fwalk_run).rollout(0).trajectory
    from_q = opensim_coords.coordinates(lay, log["q"])
    q = opensim_coords.q_from_poses(lay, Run(fwalk_run).geometry()["body_names"],
                                    log["body_pos"], log["body_quat"])
    np.testing.assert_allclose(opensim_coords.coordinates(lay, q), from_q, rtol=0, atol=2e-5)


# ------------------------------------------------------------------ Hill curves (report eq. 4–6)

def our_force(muscles, a, length, velocity):
    """Our Hill force of every muscle of the set at MTU lengths and velocities (nm,)."""
    params = MuscleParams(*(np.array([[getattr(m, k) for m in muscles.muscles]])
                            for k in ("fmax", "l_opt", "l_slack")))
    tendon = SimpleNamespace(tendon=TENDON[muscles.tendon])
    return hill_force(params, a, *fibre(tendon, params, np.asarray(length)[None], np.asarray(velocity)[None]))[0]


def osim_forces(path, pose, speeds, activation=0.6):
    """OpenSim's (MTU length, lengthening speed, tendon force) of every muscle of the model."""
    model, state = open_opensim_model(path)
    set_opensim_pose(model, state, list(pose), list(pose.values()))
    for name, speed in speeds.items():
        model.getCoordinateSet().get(name).setSpeedValue(state, speed)
    muscles = [osim.RigidTendonMuscle.safeDownCast(model.getMuscles().get(i))
               for i in range(model.getMuscles().getSize())]
    controls = model.updControls(state)
    for m in muscles:
        m.setControls(osim.Vector(1, activation), controls)
    model.setControls(state, controls)
    model.realizeDynamics(state)
    return np.array([[m.getLength(state), m.getLengtheningSpeed(state), m.getTendonForce(state)]
                     for m in muscles]).T


def test_exported_curves_are_simkit_muscle_curves(exported):
    model, _ = open_opensim_model(exported[4])
    m = osim.RigidTendonMuscle.safeDownCast(model.getMuscles().get("vasti_l"))
    x = np.linspace(0.3, 1.7, 57)
    v = np.linspace(-1.3, 1.3, 53)                         # v / v_max
    curve = lambda f, xs: np.array([f.calcValue(osim.Vector(1, float(s))) for s in xs])  # noqa: E731
    np.testing.assert_allclose(curve(m.get_active_force_length_curve(), x),
                               curves.active_force_length(x), rtol=1e-14)
    np.testing.assert_allclose(curve(m.get_passive_force_length_curve(), x),
                               curves.passive_force_length(x), rtol=1e-13, atol=1e-16)
    np.testing.assert_allclose(curve(m.get_force_velocity_curve(), v),
                               curves.force_velocity(v * curves.V_MAX), rtol=1e-13, atol=1e-16)


def test_muscle_forces_are_ours_but_for_the_passive_cap(exported, tmp_path):
    """Rigid tendon: OpenSim's tendon force is our Hill force, shortening and lengthening,
    except that OpenSim caps f_pl at 10 (RigidTendonMuscle; l~ > 1.94 with our constants),
    shown by a copy of the set with short tendons."""
    _, _, _, muscles, path = exported
    short = replace(muscles, muscles=tuple(replace(m, l_slack=m.l_slack / 3) for m in muscles.muscles))
    write_osim(load_biped("bipV2"), tmp_path / "short.osim", short)
    pose = {"hip_flexion_l": 0.4, "knee_angle_l": 1.0, "ankle_angle_l": -0.2, "knee_angle_r": 0.8}
    speeds = {"hip_flexion_l": -2.0, "knee_angle_l": 3.0, "ankle_angle_l": 1.5, "knee_angle_r": -2.0}
    length, speed, force = osim_forces(path, pose, speeds)
    assert (speed < -0.01).any() and (speed > 0.01).any()
    np.testing.assert_allclose(force, our_force(muscles, 0.6, length, speed), rtol=1e-12)
    length, speed, force = osim_forces(tmp_path / "short.osim", pose, speeds)
    ours = our_force(short, 0.6, length, speed)
    l_norm = (length - np.array([m.l_slack for m in short.muscles])) / np.array([m.l_opt for m in short.muscles])
    capped = curves.passive_force_length(l_norm) > 10
    assert capped.any() and (force[capped] < ours[capped]).all()
    fmax = np.array([m.fmax for m in short.muscles])
    np.testing.assert_allclose(force, ours - fmax * np.maximum(curves.passive_force_length(l_norm) - 10, 0),
                               rtol=1e-12)


def test_switching_tendon_forces_are_ours_but_in_the_compliant_regime_in_motion(tmp_path):
    """Switching tendon, exported with l~ clamped at 1: OpenSim's force is ours while the tendon
    is stiff, and while it is compliant and still; compliant and moving, OpenSim applies
    f_v(v_MTU) where our fibre is isometric (f_v = 1)."""
    muscles = leg_muscles("switching")
    path = write_osim(load_biped("bipV2"), tmp_path / "s.osim", muscles)
    l_slack, l_opt = (np.array([getattr(m, k) for m in muscles.muscles]) for k in ("l_slack", "l_opt"))
    pose = {"hip_flexion_l": 0.4, "knee_angle_l": 1.0, "ankle_angle_l": -0.2, "knee_angle_r": 0.8}
    length, _, still = osim_forces(path, pose, {})
    compliant = length - l_opt >= l_slack
    assert compliant.any() and not compliant.all()
    np.testing.assert_allclose(still, our_force(muscles, 0.6, length, 0 * length), rtol=1e-12)
    length, speed, moving = osim_forces(path, pose, {"hip_flexion_l": -2.0, "knee_angle_l": 3.0,
                                                     "ankle_angle_l": 1.5, "knee_angle_r": -2.0})
    ours = our_force(muscles, 0.6, length, speed)
    np.testing.assert_allclose(moving[~compliant], ours[~compliant], rtol=1e-12)
    fv = curves.force_velocity(speed / l_opt)
    np.testing.assert_allclose(moving[compliant], ours[compliant] * fv[compliant], rtol=1e-12)
    assert np.abs(fv[compliant] - 1).max() > 0.05


def thelen_samples(activation, tendon_strains, fibre_length=1.0):
    """OpenSim Thelen2003Muscle with our constants on a slider, fibre length fibre_length l_opt:
    per tendon strain (normalized fibre length, normalized fibre velocity, f_al, f_v, f_pl)."""
    model = osim.Model()
    body = osim.Body("slider", 1.0, osim.Vec3(0), osim.Inertia(1, 1, 1))
    model.addBody(body)
    model.addJoint(osim.SliderJoint("slide", model.getGround(), body))
    m = osim.Thelen2003Muscle("thelen", 1000.0, 0.1, 0.2, 0.0)
    for key, value in dict(KshapeActive=curves.GAMMA, KshapePassive=curves.K_PE,
                           FmaxMuscleStrain=curves.EPS0, Af=curves.A_F, Flen=curves.F_LEN,
                           max_contraction_velocity=curves.V_MAX).items():
        getattr(m, f"set_{key}")(value)
    m.addNewPathPoint("origin", model.getGround(), osim.Vec3(0))
    m.addNewPathPoint("insertion", body, osim.Vec3(0))
    model.addForce(m)
    state = model.initSystem()
    out = []
    for eps in tendon_strains:
        model.getCoordinateSet().get(0).setValue(state, 0.1 * fibre_length + 0.2 * (1 + eps), False)
        m.setActivation(state, activation)
        m.setFiberLength(state, 0.1 * fibre_length)
        model.realizeDynamics(state)
        out.append((m.getNormalizedFiberLength(state), m.getNormalizedFiberVelocity(state),
                    m.getActiveForceLengthMultiplier(state), m.getForceVelocityMultiplier(state),
                    m.getPassiveForceMultiplier(state)))
    return np.array(out).T


def test_opensim_thelen2003_with_our_constants_has_our_curves_where_the_formulas_coincide():
    """Active and passive force-length: equal everywhere. Force-velocity: equal at full
    activation while f_v < 0.95 f_len (Thelen's linear extrapolation beyond); at a < 1 Thelen
    scales v_max by (0.25 + 0.75 a) (Thelen 2003 eq. 6), ours does not."""
    strains = np.linspace(0.002, 0.05, 25)
    for fibre_length in (0.7, 1.0, 1.3):
        l, _, f_al, _, f_pl = thelen_samples(1.0, strains[-3:], fibre_length)
        np.testing.assert_allclose(f_al, curves.active_force_length(l), rtol=1e-14)
        np.testing.assert_allclose(f_pl, curves.passive_force_length(l), rtol=1e-13, atol=1e-16)
    _, v, _, f_v, _ = thelen_samples(1.0, strains)       # v in v_max l_opt/s
    inside = f_v < 0.95 * curves.F_LEN
    assert inside.sum() >= 20 and (v[inside] < 0).any() and (v[inside] > 0).any()
    np.testing.assert_allclose(f_v[inside], curves.force_velocity(v[inside] * curves.V_MAX), rtol=1e-12)
    a = 0.4
    _, v, _, f_v, _ = thelen_samples(a, strains[:8])
    assert np.abs(f_v - curves.force_velocity(v * curves.V_MAX)).max() > 0.05      # they differ ...
    np.testing.assert_allclose(f_v, curves.force_velocity(v * curves.V_MAX / (0.25 + 0.75 * a)),
                               rtol=1e-12)                 # ... by that scaling of v_max only


def test_sto_of_a_muscle_driven_fwalk_names_the_exported_muscles(tmp_path):
    run, sto, model = tmp_path / "w.h5", tmp_path / "w.sto", tmp_path / "w.osim"
    assert main(["simulate", "fWalk", "--actuation", "wang2012", "--duration", "0.1", "--out", str(run),
                 "--groups", "activations"]) == 0
    assert main(["export", str(run), "--format", "sto", "--out", str(sto)]) == 0
    assert main(["export-osim", "fWalk", "--muscles", "wang2012", "-o", str(model)]) == 0
    table = osim.TimeSeriesTable(str(sto))
    osim_model, _ = open_opensim_model(model)
    names = [osim_model.getMuscles().get(i).getName() for i in range(osim_model.getMuscles().getSize())]
    assert list(table.getColumnLabels()) == names and len(names) == 16
    logged = Run(run).rollout(0).trajectory["activation"]
    np.testing.assert_allclose(np.array([[table.getRowAtIndex(r)[i] for i in range(len(names))]
                                         for r in range(table.getNumRows())]), logged, rtol=1e-7)


def test_snapshot_draws_the_motion_as_opensim_decorates_it(exported, fwalk_run, tmp_path, capsys):
    import imageio.v3 as iio
    from storage.interop import opensim_snapshot
    mot, png = tmp_path / "f.mot", tmp_path / "f.png"
    assert main(["export", str(fwalk_run), "--format", "mot", "--out", str(mot)]) == 0
    assert opensim_snapshot.main([str(exported[4]), str(mot), str(png), "--frames", "3"]) == 0
    image = iio.imread(png)[..., :3]
    assert image.shape == (480, 1200, 3)
    drawn = (np.abs(image.astype(int) - 255).max(axis=-1) > 30).mean()
    assert 0.05 < drawn < 0.9                       # bodies and ground on a white background
    assert opensim_snapshot.main([str(tmp_path / "none.osim"), str(mot), str(png)]) == 2
    assert "no such .osim file" in capsys.readouterr().err
