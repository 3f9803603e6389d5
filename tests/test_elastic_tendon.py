"""The elastic tendon (simkit.muscle.elastic: Millard et al. 2013's damped equilibrium muscle)
against OpenSim 4.6's Millard2012EquilibriumMuscle with the same parameters: its curves, the static
fibre-tendon equilibrium, 2 s driven by a prescribed MTU length and excitation (a sinusoid and a
step), the tendon's stored and returned work; a batch equals its single runs bit for bit; the
explicit step's stability bound; bad values are one line."""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from simkit.muscle import elastic as E
from simkit.muscle import millard as M
from simkit.muscle.stage import activate

osim = pytest.importorskip("opensim", reason="the opensim package is not installed "
                                             "(pip install opensim)")
osim.Logger.removeFileSink()                       # no opensim.log in the working directory
osim.Logger.setLevelString("warn")                 # nor the Manager's reports

# gait2392's soleus (a long tendon, 25 deg pennation) and vastus medialis (a short one):
# Fmax N, l_opt m, l_slack m, pennation rad (Delp et al. 1990, as OpenSim's gait2392 model)
SOLEUS = (3549.0, 0.050, 0.250, math.radians(25.0))
VASTUS = (1294.0, 0.089, 0.126, math.radians(5.0))
TAU = SimpleNamespace(tau_act=0.010, tau_deact=0.040)   # Millard2012EquilibriumMuscle's defaults
DT = 0.0005                                             # bipV2's step (simkit.build)


def opensim_mtu(fmax, l_opt, l_slack, alpha, length, excitation, *, compliant=True,
                activation=None):
    """An OpenSim model of one Millard2012EquilibriumMuscle (fiber_damping 0.1, minimum
    activation 0) from the ground to a block on a slider whose coordinate, the MTU length, is
    prescribed by the OpenSim Function `length` (None: free, set by the caller); `excitation` (a Function) is its control, with
    Millard's first-order activation dynamics (tau 10 / 40 ms) starting at `activation`.
    Returns (model, state, muscle)."""
    model = osim.Model()
    model.setGravity(osim.Vec3(0, 0, 0))
    block = osim.Body("block", 1.0, osim.Vec3(0), osim.Inertia(1e-3))
    model.addBody(block)
    slider = osim.SliderJoint("slider", model.getGround(), block)
    model.addJoint(slider)
    x = slider.updCoordinate()
    x.setRangeMin(-10.0)
    x.setRangeMax(10.0)
    if length is not None:
        x.setPrescribedFunction(length)
        x.setDefaultIsPrescribed(True)
    mtu = osim.Millard2012EquilibriumMuscle("mtu", fmax, l_opt, l_slack, alpha)
    mtu.setFiberDamping(0.1)
    mtu.setMinimumActivation(0.0)
    mtu.setMinControl(0.0)
    mtu.setActivationTimeConstant(TAU.tau_act)
    mtu.setDeactivationTimeConstant(TAU.tau_deact)
    mtu.set_ignore_tendon_compliance(not compliant)
    if activation is not None:
        mtu.setDefaultActivation(activation)
    mtu.addNewPathPoint("origin", model.getGround(), osim.Vec3(0, 0, 0))
    mtu.addNewPathPoint("insertion", block, osim.Vec3(0, 0, 0))
    model.addForce(mtu)
    control = osim.PrescribedController()
    control.addActuator(mtu)
    control.prescribeControlForActuator("mtu", excitation)
    model.addController(control)
    state = model.initSystem()
    return model, state, mtu


def opensim_run(params, length, excitation, times, u0, compliant=True):
    """OpenSim's fibre length, tendon force and tendon potential energy at `times`, from the
    static equilibrium at t = 0 (equilibrateMuscles), integrated to 1e-9."""
    model, state, mtu = opensim_mtu(*params, length, excitation, compliant=compliant, activation=u0)
    model.equilibrateMuscles(state)
    manager = osim.Manager(model)
    manager.setIntegratorAccuracy(1e-9)
    state.setTime(0.0)
    manager.initialize(state)
    out = []
    for t in times:
        if t > 0:
            state = manager.integrate(float(t))
        model.realizeDynamics(state)
        out.append((mtu.getFiberLength(state), mtu.getTendonForce(state),
                    mtu.getTendonPotentialEnergy(state) if compliant else 0.0))
    return np.array(out)


def our_run(params, length, excitation, compliant=True):
    """Our MTU stepped as simkit.muscle.stage steps it: Thelen-form activation (tau 10 / 40 ms,
    as Millard's), the Millard step reading the activation at the step's start. Per step:
    (fibre length, tendon force, tendon strain)."""
    fmax, l_opt, l_slack, alpha = params
    a, l_ce, rows = excitation[:1].copy(), None, []
    velocity = np.gradient(length, DT)
    for k in range(len(length)):
        L = length[k:k + 1]
        if compliant:
            fib, l_ce = E.step(a, l_ce, L, fmax, l_opt, l_slack, alpha, DT)
        else:
            fib = E.rigid_step(a, L, velocity[k:k + 1], fmax, l_opt, l_slack, alpha)
        rows.append((fib.fibre_length[0], fib.force[0], fib.tendon_strain[0]))
        a = activate(TAU, a, excitation[k:k + 1], DT)
    return np.array(rows)


def test_the_curves_are_opensims():
    """Millard's four curves (the damped model's settings) and their slopes, against OpenSim's
    ActiveForceLengthCurve (minimum 0), ForceVelocityCurve, FiberForceLengthCurve and
    TendonForceLengthCurve, over and beyond their domains."""
    active = osim.ActiveForceLengthCurve()
    active.setMinValue(0.0)
    for ours, theirs, lo, hi in ((M.FL, active, 0.2, 2.0), (M.FV, osim.ForceVelocityCurve(), -1.2, 1.2),
                                 (M.FPE, osim.FiberForceLengthCurve(), 0.8, 2.2),
                                 (M.FT, osim.TendonForceLengthCurve(), 0.95, 1.1)):
        x = np.linspace(lo, hi, 1501)
        y, dydx = M.evaluate(ours, x)
        assert np.abs(y - [theirs.calcValue(float(v)) for v in x]).max() < 1e-11
        assert np.abs(dydx - [theirs.calcDerivative(float(v), 1) for v in x]).max() < 1e-9


@pytest.mark.parametrize("params", [SOLEUS, VASTUS], ids=["soleus", "vastus"])
def test_static_equilibrium_is_opensims(params):
    """10 MTU lengths x 3 activations: the fibre length within 1e-6 l_opt and the tendon force
    within 1e-6 Fmax of OpenSim's computeInitialFiberEquilibrium (equilibrateMuscles)."""
    fmax, l_opt, l_slack, alpha = params
    lengths = l_slack + l_opt * np.cos(alpha) * np.linspace(0.5, 1.5, 10)
    width = E.fibre_width(l_opt, alpha)
    l_min = E.shortest_fibre(l_opt, width)
    for a in (0.05, 0.4, 1.0):
        model, state, mtu = opensim_mtu(*params, None, osim.Constant(a), activation=a)
        coordinate = model.getCoordinateSet().get(0)
        for L in lengths:
            coordinate.setValue(state, float(L))
            model.equilibrateMuscles(state)
            model.realizeDynamics(state)
            ours = E.equilibrium(np.array([a]), np.array([L]), l_opt, l_slack, width, l_min)
            force = E.compliant(np.array([a]), ours, np.array([L]), fmax, l_opt, l_slack, width,
                                l_min).force
            assert abs(ours[0] - mtu.getFiberLength(state)) < 1e-6 * l_opt
            assert abs(force[0] - mtu.getTendonForce(state)) < 1e-6 * fmax


def _drive(case, params):
    """(OpenSim length and excitation Functions, our samples of them, times) of 2 s: `sine`
    stretches the MTU by +-0.3 l_opt at 1 Hz under an excitation of 0.5 +- 0.3 at 1.3 Hz; `step`
    holds it and steps the excitation 0.05 -> 1 at 0.5 s and back at 1.5 s (at a sample: our
    excitation holds over each step, as a controller's)."""
    fmax, l_opt, l_slack, alpha = params
    t = np.arange(4001) * DT
    L0 = 1.01 * l_slack + l_opt * math.cos(alpha)
    if case == "sine":
        w, A = 2 * math.pi, 0.3 * l_opt
        return (osim.Sine(A, w, 0.0, L0), osim.Sine(0.3, 2 * math.pi * 1.3, 0.0, 0.5),
                L0 + A * np.sin(w * t), 0.5 + 0.3 * np.sin(2 * math.pi * 1.3 * t), t)
    X, Y = [0.0, 0.4999, 0.5, 1.4999, 1.5, 2.0], [0.05, 0.05, 1.0, 1.0, 0.05, 0.05]
    u = osim.PiecewiseLinearFunction()
    for x, y in zip(X, Y):
        u.addPoint(x, y)
    return osim.Constant(L0), u, np.full(len(t), L0), np.interp(t, X, Y), t


@pytest.mark.parametrize("case", ["sine", "step"])
@pytest.mark.parametrize("params", [SOLEUS, VASTUS], ids=["soleus", "vastus"])
def test_driven_mtu_follows_opensim(case, params):
    """2 s at our step of 0.5 ms against OpenSim's integrator (accuracy 1e-9): fibre length
    within 1 % of l_opt and tendon force within 1 % of Fmax at every millisecond."""
    fmax, l_opt = params[0], params[1]
    length_fn, excitation_fn, length, excitation, t = _drive(case, params)
    theirs = opensim_run(params, length_fn, excitation_fn, t[::2], excitation[0])
    ours = our_run(params, length, excitation)[::2]
    assert np.ptp(theirs[:, 1]) > 0.3 * fmax                       # it does work
    assert np.abs(ours[:, 0] - theirs[:, 0]).max() < 0.01 * l_opt
    assert np.abs(ours[:, 1] - theirs[:, 1]).max() < 0.01 * fmax


def test_inextensible_tendon_follows_opensim():
    """ignore_tendon_compliance: the sine drive, force within 1 % of Fmax."""
    length_fn, excitation_fn, length, excitation, t = _drive("sine", VASTUS)
    theirs = opensim_run(VASTUS, length_fn, excitation_fn, t[::2], excitation[0], compliant=False)
    ours = our_run(VASTUS, length, excitation, compliant=False)[::2]
    assert np.abs(ours[:, 0] - theirs[:, 0]).max() < 1e-6
    assert np.abs(ours[:, 1] - theirs[:, 1]).max() < 0.01 * VASTUS[0]


@pytest.mark.parametrize("a", [0.0, 0.5], ids=["passive", "active"])
def test_a_stretch_shorten_cycle_returns_the_tendons_stored_work(a):
    """The soleus stretched by 0.6 l_opt and back (1 s, a cosine) at constant activation: the
    work done on the tendon so far, the integral of F_T dl_T, is at every 10 ms the change of
    its elastic energy (OpenSim's tendon potential energy) within 1 % of the most it stores: what
    the stretch stores, the shortening returns (the tendon is a spring: no work is lost in it).
    Passive, the tendon ends slack: the cycle's net work is 0 within 1 %; the curve's own
    integral gives the stored energy."""
    fmax, l_opt, l_slack, alpha = SOLEUS
    t = np.arange(2001) * DT
    L0 = l_slack + l_opt * math.cos(alpha)
    A = 0.3 * l_opt
    length = L0 + A - A * np.cos(2 * math.pi * t)
    ours = our_run(SOLEUS, length, np.full(len(t), a))
    tendon, force = l_slack * (1.0 + ours[:, 2]), ours[:, 1]
    work = np.concatenate(([0.0], np.cumsum(0.5 * (force[1:] + force[:-1]) * np.diff(tendon))))
    length_fn = osim.Sine(-A, 2 * math.pi, math.pi / 2, L0 + A)   # -A cos(2 pi t) + L0 + A
    theirs = opensim_run(SOLEUS, length_fn, osim.Constant(a), t[::20], a)
    energy = theirs[:, 2] - theirs[0, 2]
    most = energy.max()
    assert most > 1.0                                              # J: the tendon is loaded
    assert np.abs(work[::20] - energy).max() < 0.01 * most
    assert work.max() - work[-1] > 0.5 * most                      # it gives back what it stored
    if a == 0.0:
        assert ours[-1, 2] <= 0.0 and abs(work[-1]) < 0.01 * most
        peak = np.argmax(tendon)
        curve = fmax * l_slack * M.integral(M.FT, 1.0, tendon[peak] / l_slack)
        assert abs(curve - work[peak]) < 0.01 * most


def test_a_batch_of_tendons_equals_its_single_runs_bit_for_bit():
    """Six MTUs of different Fmax, l_opt, l_slack and pennation stepped together (with random
    lengths and excitations) equal each one stepped alone, bit for bit, over 400 steps."""
    rng = np.random.default_rng(3)
    n, steps = 6, 400
    fmax, l_opt = rng.uniform(500, 4000, n), rng.uniform(0.04, 0.12, n)
    l_slack, alpha = l_opt * rng.uniform(1.0, 6.0, n), np.radians(rng.uniform(0, 30, n))
    t = np.arange(steps)[:, None] * DT
    length = l_slack + l_opt * (1.0 + 0.3 * np.sin(2 * np.pi * rng.uniform(0.5, 3, n) * t))
    excitation = rng.uniform(0, 1, (steps, n))

    def run(rows):
        a, l_ce, out = excitation[0, rows].copy(), None, []
        for k in range(steps):
            fib, l_ce = E.step(a, l_ce, length[k, rows], fmax[rows], l_opt[rows], l_slack[rows],
                               alpha[rows], DT)
            out.append(np.stack(fib))
            a = activate(TAU, a, excitation[k, rows], DT)
        return np.array(out)

    batch = run(np.arange(n))
    for i in range(n):
        assert np.array_equal(batch[:, :, i:i + 1], run(np.array([i])))


def test_the_stability_bound_holds_in_a_stiff_run():
    """A muscle at the bound's edge (l_slack 0.8 l_opt: |lambda| dt up to 2.0 at 0.5 ms) driven
    hard stays bounded and smooth, while the bound's value grows with dt and l_opt / l_slack."""
    assert E.euler_stiffness(1 / 0.8, 0.0, DT) < E.euler_stiffness(1 / 0.8, 0.0, 2 * DT)
    assert E.euler_stiffness(1 / 5.0, 0.0, DT) < E.euler_stiffness(1 / 1.0, 0.0, DT)
    params = (2000.0, 0.1, 0.085, 0.0)
    assert E.euler_stiffness(params[1] / params[2], 0.0, DT) < 2.0
    t = np.arange(2000) * DT
    length = params[2] + params[1] * (1.0 + 0.4 * np.sin(2 * np.pi * 3 * t))
    out = our_run(params, length, np.where(np.sin(2 * np.pi * 2 * t) > 0, 1.0, 0.0))
    assert np.isfinite(out).all() and out[:, 1].max() < 2.0 * params[0]
    # no step-to-step oscillation: the force's second difference stays small
    assert np.abs(np.diff(out[:, 1], 2)).max() < 0.05 * params[0]


# ------------------------------------------------------------------ bad values, one line each

def _set_file(tmp_path, **changes):
    """wang2012 written to a file with its lVAS changed (`changes`) and tendon "elastic"."""
    import dataclasses

    from gaits import toml_io
    from gaits.library import load_gait
    from gaits.muscles import load_muscles
    biped = load_gait("fWalk").biped
    mset = load_muscles("wang2012", biped)
    muscles = tuple(dataclasses.replace(m, **changes) if m.name == "lVAS" else
                    dataclasses.replace(m, tendon="inextensible") for m in mset.muscles)
    path = tmp_path / "bad.toml"
    toml_io.write(dataclasses.replace(mset, muscles=muscles), path)
    return path, biped


@pytest.mark.parametrize("changes, words", [
    (dict(tendon="elastic", l_slack=-0.1), "l_slack: muscle 'lVAS': must be > 0"),
    (dict(tendon="elastic", pennation_deg=90.0), "pennation_deg: muscle 'lVAS': must be in [0, 90)"),
    (dict(tendon="springy"), "tendon: muscle 'lVAS': expected one of switching, rigid, elastic"),
    (dict(tendon="rigid", pennation_deg=10.0), "pennation_deg 10 needs a tendon of elastic or"),
])
def test_bad_tendon_values_are_one_line_at_load(tmp_path, changes, words):
    from gaits.errors import MusclegaitError
    from gaits.muscles import load_muscles
    path, biped = _set_file(tmp_path, **changes)
    with pytest.raises(MusclegaitError) as err:
        load_muscles(path, biped)
    assert words in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("changes, words", [
    (dict(tendon="elastic", l_opt=0.03, l_slack=0.05), "is too short for its path"),
    (dict(tendon="inextensible", l_slack=0.001), "is too short for its path"),
    (dict(tendon="elastic", l_slack=0.06, l_opt=0.12), "is too stiff for explicit Euler at dt"),
])
def test_a_tendon_too_short_or_too_stiff_is_one_line_at_build(tmp_path, changes, words):
    import simkit
    from gaits.errors import MusclegaitError
    from gaits.muscles import load_muscles
    path, biped = _set_file(tmp_path, **changes)
    with pytest.raises(MusclegaitError) as err:
        simkit.build(biped, muscles=load_muscles(path, biped), engine="numpy")
    assert words in str(err.value) and "lVAS" in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("gait_file, actuation", [
    ("fWalk", "muscle-56-elastic-damping-2"),
    ("gaits/bipv2/reflex-wang2012-damping-2.toml", "wang2012-elastic-damping-2")])
def test_the_compiled_engine_agrees_with_numpy_over_elastic_rollouts(gait_file, actuation):
    """Whole rollouts, 0.5 s: SimBiCon's torques through the muscle stage, and the reflexes'
    excitations (which read the elastic fibres back), the fibres logged; within 1e-8 as every
    gait (tests/test_engines.py)."""
    import simkit
    from gaits.library import load_gait
    from gaits.muscles import load_muscles
    from test_engines import assert_close
    gait = load_gait(gait_file)
    mset = load_muscles(actuation, gait.biped)
    rec = simkit.Record(groups=("q_qd", "com", "contact", "activations", "muscle_forces", "fibres"),
                        rate_hz=200)
    res = {e: simkit.rollout(simkit.build(gait, muscles=mset, engine=e), [gait.controller], 0.5,
                             record=rec)[0] for e in ("numpy", "compiled")}
    assert not res["numpy"].failure and res["numpy"].steps == res["compiled"].steps
    assert np.abs(res["numpy"].trajectory["tendon_strain"]).max() > 0.01
    assert_close(res, 1e-8, actuation)


def test_the_compiled_engine_refuses_an_unknown_tendon_code_in_one_line():
    import dataclasses

    import simkit
    from gaits.errors import MusclegaitError
    from gaits.library import load_gait
    from gaits.muscles import load_muscles
    from simkit.muscle import kernel as cm
    gait = load_gait("fWalk")
    model = simkit.build(gait, muscles=load_muscles("wang2012-elastic", gait.biped), engine="numpy")
    mm = dataclasses.replace(model.muscles, tendons=np.where(np.arange(model.muscles.nm) == 2, 9,
                                                             model.muscles.tendons))
    with pytest.raises(MusclegaitError, match="unknown tendon code 9"):
        cm.muscle_tables(mm)


def test_an_unknown_tendon_code_raises():
    """A MuscleModel whose tendon code is none of TENDON_MODELS' (not one a set can name: the
    reader refuses those) fails in the stage instead of running as another model."""
    import dataclasses

    from gaits.library import load_gait
    from gaits.muscles import load_muscles
    import simkit
    from simkit.muscle.stage import MuscleParams, fibre
    gait = load_gait("fWalk")
    model = simkit.build(gait, muscles=load_muscles("wang2012", gait.biped), engine="numpy")
    mm = dataclasses.replace(model.muscles, tendon=7)
    with pytest.raises(ValueError, match="unknown tendon code 7"):
        fibre(mm, MuscleParams.defaults(mm, 1), np.ones((1, mm.nm)), np.zeros((1, mm.nm)))


# ------------------------------------------------------------------ in the muscle stage

@pytest.fixture(scope="module")
def reflex_on_elastic():
    """The calibrated reflex gait on wang2012-elastic (NumPy engine)."""
    import simkit
    from gaits.library import load_gait
    from gaits.muscles import load_muscles
    gait = load_gait("gaits/bipv2/reflex-wang2012-damping-2.toml")
    mset = load_muscles("wang2012-elastic-damping-2", gait.biped)
    return gait, mset, simkit.build(gait, muscles=mset, engine="numpy")


def test_the_stage_integrates_each_elastic_fibre(reflex_on_elastic):
    """In a rollout the elastic fibres are a state: logged every step, l_CE(t + dt) = l_CE(t) +
    dt v_CE(t) (explicit Euler, none at its bound), the tendon's force is f_T of its strain, and
    the muscle force applied is the tendon's."""
    import simkit
    from simkit.muscle.model import ELASTIC
    gait, mset, model = reflex_on_elastic
    rec = simkit.rollout(model, [gait.controller], 0.1,
                         record=simkit.Record(("fibres", "muscle_forces"), 1 / model.dt))[0].trajectory
    mm = model.muscles
    k = mm.compliant
    assert len(k) and (mm.tendons[k] == ELASTIC).all()
    l, v = rec["fibre_length"][:, k].astype(float), rec["fibre_velocity"][:, k].astype(float)
    assert np.abs(v).max() > 0.01                              # m/s: the fibres do move
    np.testing.assert_allclose(l[1:], l[:-1] + model.dt * v[:-1], rtol=0, atol=2e-7)  # float32
    f_t = M.evaluate(M.FT, 1.0 + rec["tendon_strain"][:, k].astype(float))[0] * mm.fmax[k]
    np.testing.assert_allclose(rec["tendon_force"][:, k], f_t, rtol=1e-5, atol=1e-2)
    np.testing.assert_array_equal(rec["tendon_force"], rec["muscle_force"])


@pytest.mark.parametrize("engine", ["numpy", "compiled"])
def test_a_batch_of_elastic_sets_equals_its_single_runs_bit_for_bit(reflex_on_elastic, engine):
    """Three bipeds whose muscles have different tendon slack lengths and pennation angles
    (per-biped sets), stepped together, equal each one run alone, on either engine."""
    import dataclasses

    import simkit
    gait, mset, _ = reflex_on_elastic
    model = simkit.build(gait, muscles=mset, engine=engine)
    sets = [dataclasses.replace(mset, muscles=tuple(
        dataclasses.replace(m, l_slack=m.l_slack * (1 + 0.02 * b),
                            pennation_deg=m.pennation_deg + (b if m.pennation_deg else 0))
        for m in mset.muscles)) for b in range(3)]
    record = simkit.Record(("q_qd", "fibres"), 200)
    batch = simkit.rollout(model, [gait.controller] * 3, 0.15, muscles=sets, record=record)
    for b in range(3):
        alone = simkit.rollout(model, [gait.controller], 0.15, muscles=[sets[b]], record=record)[0]
        for name, values in alone.trajectory.items():
            assert np.array_equal(values, batch[b].trajectory[name]), (b, name)
    assert not np.array_equal(batch[0].trajectory["fibre_length"], batch[2].trajectory["fibre_length"])


def test_export_osim_writes_millard_muscles_with_our_parameters(tmp_path):
    """export-osim writes wang2012-elastic's muscles as Millard2012EquilibriumMuscles: at a walking
    pose with activation 0.6, OpenSim's equilibrium tendon force of each (equilibrateMuscles;
    the inextensible ones' rigid-tendon force) is ours within 1e-6 Fmax."""
    from gaits.library import load_biped
    from gaits.muscles import load_muscles
    from storage.interop.opensim_model import write_osim
    biped = load_biped("bipV2")
    mset = load_muscles("wang2012-elastic", biped)
    model = osim.Model(str(write_osim(biped, tmp_path / "w.osim", mset)))
    state = model.initSystem()
    pose = {"hip_flexion_l": 0.4, "knee_angle_l": 0.6, "ankle_angle_l": -0.2, "knee_angle_r": 0.3}
    for name, value in pose.items():
        model.getCoordinateSet().get(name).setValue(state, value)
    controls = model.updControls(state)
    muscles = [osim.Millard2012EquilibriumMuscle.safeDownCast(model.getMuscles().get(i))
               for i in range(model.getMuscles().getSize())]
    assert len(muscles) == len(mset.muscles) and all(m is not None for m in muscles)
    for m in muscles:
        m.setControls(osim.Vector(1, 0.6), controls)
    model.setControls(state, controls)
    model.equilibrateMuscles(state)
    model.realizeDynamics(state)
    a = np.array([0.6])
    for om, m in zip(muscles, mset.muscles):
        L = np.array([om.getLength(state)])
        p = (m.fmax, m.l_opt, m.l_slack, math.radians(m.pennation_deg))
        assert om.get_ignore_tendon_compliance() == (m.tendon == "inextensible")
        if m.tendon == "elastic":
            ours = E.step(a, None, L, *p, DT)[0].force[0]
        else:
            ours = E.rigid_step(a, L, np.zeros(1), *p).force[0]
        assert abs(om.getTendonForce(state) - ours) < 1e-6 * m.fmax, m.name


def test_reflexes_and_metabolics_read_the_elastic_fibre(reflex_on_elastic):
    """After 0.2 s of the reflex gait on wang2012-elastic: the reflex sensors' l_CE/l_opt and
    F/Fmax of each elastic muscle are its fibre state's and its tendon's (not the rigid-tendon
    (l_MTU - l_slack)/l_opt), and Umberger 2010's mechanical work rate is -F_CE v_CE of the fibre
    (shortening), not of the MTU."""
    from simkit import engine
    from simkit.metabolics import muscle_power
    from simkit.params import make_params
    from simkit.reflex import PER_SIDE, _NM, signals
    from simkit.state import from_gait_state
    gait, mset, model = reflex_on_elastic
    params = make_params(model, [gait.controller])
    start = from_gait_state(model, gait.controller.start)
    sim = engine.start(model, params, start.q, start.qd)
    sim.run(400)
    data, mm = sim.data, model.muscles
    out, spec = data.muscle_out, sim.params.control_spec
    sensed = signals(spec, sim.params, data)
    for s in range(2):
        idx = spec.muscles[s]
        elastic = np.isin(idx, mm.compliant)
        assert elastic.any()
        o = s * PER_SIDE
        np.testing.assert_array_equal(sensed[0, o + _NM:o + 2 * _NM][elastic],
                                      out.fibre_length[0, idx][elastic] / mm.l_opt[idx][elastic])
        np.testing.assert_array_equal(sensed[0, o:o + _NM][elastic],
                                      out.tendon_force[0, idx][elastic] / mm.fmax[idx][elastic])
        rigid = (out.length[0, idx] - mm.l_slack[idx]) / mm.l_opt[idx]
        assert not np.allclose(sensed[0, o + _NM:o + 2 * _NM][elastic], rigid[elastic], atol=1e-3)
    work = muscle_power(mm, out).work[0]
    k = mm.compliant
    shortening = out.fibre_velocity[0, k] < 0
    assert shortening.any()
    np.testing.assert_allclose(work[k][shortening], -(out.active_force[0, k] * out.fibre_velocity[0, k])
                               [shortening] * 1.0, rtol=1e-12)
    assert not np.allclose(out.fibre_velocity[0, k], out.velocity[0, k], atol=1e-3)


def test_the_fibres_group_on_either_engine_for_the_reports_tendons():
    """muscle-56 (switching tendons) logs the fibres group on both engines: no pennation, the
    tendon's force the muscle's, its strain (l_MTU - l_CE) / l_slack - 1, the engines alike."""
    import simkit
    from gaits.library import load_gait
    from gaits.muscles import load_muscles
    gait = load_gait("fWalk")
    mset = load_muscles("muscle-56", gait.biped)
    l_slack = np.array([m.l_slack for m in mset.muscles])
    record = simkit.Record(("fibres", "muscle_forces"), 400)
    runs = {}
    for engine in ("numpy", "compiled"):
        model = simkit.build(gait, muscles=mset, engine=engine)
        runs[engine] = tr = simkit.rollout(model, [gait.controller], 0.1, record=record)[0].trajectory
        assert not tr["pennation"].any()
        np.testing.assert_array_equal(tr["tendon_force"], tr["muscle_force"])
        np.testing.assert_allclose(tr["tendon_strain"],
                                   (tr["muscle_length"].astype(float) - tr["fibre_length"]) / l_slack - 1,
                                   rtol=0, atol=1e-5)
    for name in runs["numpy"]:
        np.testing.assert_allclose(runs["compiled"][name], runs["numpy"][name], rtol=1e-6, atol=1e-6)


def test_the_recorded_pennation_is_the_constant_thickness_angle_of_the_fibre():
    """The `pennation` channel of a Millard muscle (derived where it is recorded: the step uses
    only cos alpha) is alpha_opt at l_CE = l_opt, grows as the fibre shortens with l_CE sin(alpha)
    held at the thickness l_opt sin(alpha_opt), stops at acos(0.1), and its cosine is the step's
    (elastic.cos_pennation); the report's muscles have none."""
    from gaits.library import load_gait
    from gaits.muscles import load_muscles
    import simkit
    from simkit.muscle.stage import MuscleOutputs, MuscleParams, tendon_state
    gait = load_gait("fWalk")
    mm = simkit.build(gait, muscles=load_muscles("muscle-56-elastic", gait.biped)).muscles
    params = MuscleParams.defaults(mm, 3)
    millard = np.concatenate((mm.compliant, mm.inextensible))
    assert (params.pennation[0, millard] > 0).any()
    l_ce = params.l_opt * np.array([[1.0], [0.6], [1e-3]])           # l_opt, shorter, at the cap
    zero = np.zeros_like(l_ce)
    out = MuscleOutputs(*(zero,) * 6, l_ce, *(zero,) * 5, tendon_strain=zero, tendon_force=zero)
    alpha = tendon_state(mm, out, params)[0]
    np.testing.assert_allclose(alpha[0, millard], params.pennation[0, millard], rtol=1e-12, atol=1e-15)
    width = params.l_opt[1, millard] * np.sin(params.pennation[1, millard])
    np.testing.assert_allclose(l_ce[1, millard] * np.sin(alpha[1, millard]), width, rtol=1e-12)
    pennated = params.pennation[2, millard] > 0
    np.testing.assert_allclose(alpha[2, millard][pennated], math.acos(0.1), rtol=1e-12)
    np.testing.assert_allclose(np.cos(alpha[1, millard]),
                               E.cos_pennation(l_ce[1, millard], width), rtol=1e-12)
    report = np.setdiff1d(np.arange(mm.nm), millard)
    assert not alpha[:, report].any()
