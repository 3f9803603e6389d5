"""The compiled muscle stage (simkit.muscle.kernel) against the NumPy one
(simkit.muscle.stage.muscle_step): every shipped set on fWalk, sequences longer than the delay
buffer, per-biped parameters, the tendon / activation / direct / biarticular / static variants."""
from __future__ import annotations

import dataclasses
import zlib

import numpy as np
import pytest

import simkit
from gaits.library import load_gait
from gaits.muscles import MUSCLE_SETS, load_muscles
from simkit.compiled import cache as compiled_cache
from simkit import integrator, kinematics, pipeline
from simkit.muscle import kernel as cm
from simkit.muscle import millard_kernel as mk
from simkit.kinematics_kernel import Kin, kin_from_numpy
from simkit.muscle import crossing_arms, muscle_paths
from simkit.muscle.stage import (RIGID, MuscleOutputs, MuscleParams, MuscleState, muscle_step,
                                static_forces, tendon_state)
from simkit.params import make_params

compiled_cache.enable()          # these tests call the kernels directly (not through the engine)

GAIT = load_gait("fWalk")
RTOL = 1e-12


N_STEPS = 60          # > H = 41, the longest delay buffer of the shipped sets (20 ms)


@pytest.fixture(scope="module")
def start_states():
    """(q, qd) every 20 ms of a 0.2 s torque-driven walk of fWalk."""
    model = simkit.build(GAIT)
    res = simkit.rollout(model, [GAIT.controller], 0.2, record=simkit.Record(groups=("q_qd",), rate_hz=50))[0]
    return res.trajectory["q"], res.trajectory["qd"]


@pytest.fixture(scope="module")
def walk(start_states):
    """The muscles' inputs over N_STEPS steps of a torque-driven walk of 3 bipeds from perturbed
    states of `start_states`: per step (kin, com, com_vel, controller torques + noise). The
    muscles do not act on this walk (so no variant can make it diverge); each test feeds the
    same inputs to repeated NumPy muscle_step calls and to the compiled step."""
    model = simkit.build(GAIT)
    rng = np.random.default_rng(0)
    q, qd = start_states
    q, qd = _perturbed(model, q[[2, 6, 9]], qd[[2, 6, 9]], rng, 0.05)
    params = make_params(model, [GAIT.controller] * 3)
    data = pipeline.init(model, params, q, qd)
    steps = []
    for _ in range(N_STEPS):
        data = pipeline.forward(model, params, data)
        torque = data.torque + rng.normal(0, 10.0, data.torque.shape)
        steps.append((data.kin, data.com, data.com_vel, np.ascontiguousarray(torque)))
        data = pipeline.advance(model, params, data)
    assert np.isfinite(data.q).all() and np.abs(data.qd).max() < 100
    return steps


def _perturbed(model, q, qd, rng, scale):
    """(q, qd) with every joint DOF moved by N(0, scale) rad and N(0, 10 scale) rad/s."""
    step = rng.normal(0, scale, qd.shape)
    step[:, :6] = 0.0
    q, _ = integrator.integrate(model, q, step, np.zeros_like(step), 1.0)
    return q, qd + rng.normal(0, 10 * scale, qd.shape)


def _kin_batch(kin, com, com_vel) -> Kin:
    """A NumPy Kinematics as a Kin of (B, ...) arrays (the batch wrapper's input)."""
    c = lambda a: np.ascontiguousarray(a, dtype=float)
    return Kin(R=c(kin.R), quat=c(kin.quat), pos=c(kin.pos), anchor=c(kin.anchor), S=c(kin.S),
               S_root=c(kin.S_root), s=c(kin.s), V=c(kin.V), vel=c(kin.vel), qd_pad=c(kin.qd_pad),
               joint_quat=c(kin.joint_quat), com=c(com), com_vel=c(com_vel))


def _model(name, options=None, **replace):
    mset = load_muscles(name, GAIT.biped)
    if replace:
        mset = dataclasses.replace(mset, **replace)
    return simkit.build(GAIT, muscles=mset, muscle_options=options), mset


def _scaled_sets(mset, B, rng):
    """B copies of the set with Fmax, l_opt, l_slack scaled per biped and muscle."""
    out = []
    for _ in range(B):
        out.append(dataclasses.replace(mset, muscles=tuple(
            dataclasses.replace(m, fmax=m.fmax * rng.uniform(0.6, 1.5), l_opt=m.l_opt * rng.uniform(0.8, 1.2),
                                l_slack=m.l_slack * rng.uniform(0.8, 1.2)) for m in mset.muscles)))
    return out


def _check_outputs(out_c, f_c, out_np, f_np, rtol=RTOL):
    """Compiled out (B, N_OUTPUTS, nm), f (B, nb, 6) against NumPy's MuscleOutputs and f_muscle:
    rtol, atol rtol times the quantity's largest magnitude (F~ = r . tau / |r|^2 may cancel).
    (A set without Millard muscles has no tendon strain and force in NumPy's.)"""
    for k, name in enumerate(cm.OUTPUT_FIELDS):
        ref = getattr(out_np, name)
        if ref is None:
            assert k >= 12
            continue
        assert np.isfinite(ref).all()
        np.testing.assert_allclose(out_c[:, k], ref, rtol=rtol, atol=rtol * np.abs(ref).max(),
                                   err_msg=name)
    np.testing.assert_allclose(f_c, f_np, rtol=rtol, atol=rtol * np.abs(f_np).max())


def _compare(model, mparams, steps, rtol=RTOL):
    """Feed the steps' inputs to repeated NumPy muscle_step calls and to muscle_step_batch, both
    from the initial state; compare the outputs, forces and states every step. Returns the
    compiled (out, MuscleBuffers) of every step."""
    mm = model.muscles
    mt = cm.muscle_tables(mm)
    B = mparams.fmax.shape[0]
    rec = cm.muscle_record(mt, mparams, B)
    assert (rec.E is None) == (not mm.millard)
    ms = rec.S
    state = MuscleState.initial(mm, B)
    f, out = np.zeros((B, model.nb, 6)), np.zeros((B, cm.N_OUTPUTS, mm.nm))
    outs = []
    for kin, com, com_vel, torque in steps:
        kin, com, com_vel, torque = kin.take(slice(B)), com[:B], com_vel[:B], torque[:B]
        state, f_np, out_np = muscle_step(mm, mparams, state, kin, torque, model.dt)
        cm.muscle_step_batch(mt, rec.P, ms, rec.E, _kin_batch(kin, com, com_vel),
                             np.ascontiguousarray(torque), model.dt, f, out, rec.W)
        _check_outputs(out, f, out_np, f_np, rtol)
        ref = cm.buffers_from_state(state)
        assert np.array_equal(ms.head, ref.head) and np.array_equal(ms.started, ref.started)
        np.testing.assert_allclose(ms.activation, ref.activation, rtol=rtol, atol=rtol)
        np.testing.assert_allclose(ms.history, ref.history, rtol=rtol, atol=rtol)
        if rec.E is not None:                          # the elastic tendons' fibre lengths
            ref = np.full((B, mm.nm), np.nan) if state.fibre_length is None else state.fibre_length
            np.testing.assert_allclose(rec.E.fibre_length, ref, rtol=rtol, atol=0)
        outs.append(out.copy())
    return np.array(outs), ms


# ------------------------------------------------------------------ every shipped set

@pytest.mark.parametrize("name", list(MUSCLE_SETS))
def test_every_shipped_set_matches_numpy_over_more_than_the_delay_buffer(name, walk):
    """Three bipeds with different Fmax/l_opt/l_slack, N_STEPS > H steps (the delay buffer wraps).
    The static distribution (wang2012) agrees to 1e-10: its solve is conditioned by STATIC_EPS.
    The elastic sets (Millard's elastic and inextensible tendons, their fibre lengths a state)
    agree to 1e-10: their fibre velocity solves stop at a residual of 1e-10 Fmax, so curves a
    bit apart (the compiled tables, 4e-12 from the Bézier curves) may take one Newton step more."""
    model, mset = _model(name)
    mm = model.muscles
    assert N_STEPS > mm.history
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    mparams = MuscleParams.of(mm, _scaled_sets(mset, 3, rng))
    outs, _ = _compare(model, mparams, walk, 1e-10 if (mm.static or mm.millard) else RTOL)
    v_ce = outs[:, :, cm.O_FIBRE_VELOCITY]
    assert (v_ce < 0).any() and (v_ce > 0).any()          # both branches of f_v
    if mm.millard:                                        # the tendons stretch and go slack
        strain = outs[:, :, cm.OUTPUT_FIELDS.index("tendon_strain")][:, :, mm.compliant]
        assert (strain > 0.01).any() and (strain < 0).any()
        last = MuscleOutputs(*(outs[-1][:, k] for k in range(cm.N_OUTPUTS)))
        assert (tendon_state(mm, last, mparams)[0] > 0.05).any()   # pennated fibres
    else:
        compliant = outs[:, :, cm.O_LNORM] == 1.0
        assert compliant.any() and (~compliant).any()     # both tendon states
    assert (outs[:, :, cm.O_DESIRED] > 0).any() and (outs[:, :, cm.O_DESIRED] == 0).any()


def test_excitation_is_exactly_the_delayed_desired_activation(walk):
    """The excitation of every muscle at step k is bit for bit the desired activation of step
    k - delay (a~ of step 0 before the start), over more than H steps, one biped at a time."""
    model, _ = _model("muscle-56")
    mm = model.muscles
    mt = cm.muscle_tables(mm)
    mb = cm.muscle_batch(MuscleParams.defaults(mm, 3))
    ms, W = cm.muscle_buffers(mt, 3), cm.make_muscle_work(mt)
    f, out = np.zeros((model.nb, 6)), np.zeros((cm.N_OUTPUTS, mm.nm))
    desired, excitation = [], []
    for kin, com, com_vel, torque in walk:
        cm.muscle_step(mt, mb, 1, ms, None, kin_from_numpy(kin, com, com_vel, 1), torque[1], model.dt,
                       f, out, W, False, out[0])
        desired.append(out[cm.O_DESIRED].copy()), excitation.append(out[cm.O_EXCITATION].copy())
    desired, excitation = np.array(desired), np.array(excitation)
    k = np.arange(len(walk))
    assert len(set(mm.delay_steps.tolist())) > 1 and len(walk) > mm.history
    for m, d in enumerate(mm.delay_steps):
        assert np.array_equal(excitation[:, m], desired[np.maximum(k - d, 0), m])
    assert np.ptp(desired, axis=0).max() > 0.01          # the demand does change
    assert ms.started[1] and not ms.started[[0, 2]].any()   # other rows untouched


# ------------------------------------------------------------------ variants

VARIANTS = {                    # name: (set, build_muscles options, MuscleSet fields replaced)
    "rigid tendon": ("muscle-56", None, dict(tendon="rigid")),
    "asymmetric activation": ("muscle-56", dict(tau_act=0.01, tau_deact=0.04), {}),
    "fast activation": ("elbow-6", dict(activation_rate=3000.0), {}),      # rate dt > 1: a = u
    "no delay": ("elbow-pair", dict(delay_scale=0.0), {}),
    "long delay": ("elbow-6", dict(delay_scale=2.0), {}),
    "direct": ("muscle-56", dict(direct=True), {}),
    "direct static": ("wang2012", dict(direct=True), {}),
    "clip": ("muscle-56", None, dict(biarticular="clip")),
    "positive": ("muscle-56", None, dict(biarticular="positive")),
    "wang2012 report mean": ("wang2012", None, dict(distribution="report")),
    "wang2012 report positive": ("wang2012", dict(tau_act=0.02, tau_deact=0.03),
                                 dict(distribution="report", biarticular="positive")),
    "wang2012 report clip rigid": ("wang2012", None, dict(distribution="report", biarticular="clip",
                                                          tendon="rigid")),
    "static muscle-56": ("muscle-56", None, dict(distribution="static")),
    "static elbow-6": ("elbow-6", dict(tau_act=0.015, tau_deact=0.05), dict(distribution="static")),
    "inextensible": ("muscle-56", None, dict(tendon="inextensible")),
    "elastic thelen": ("wang2012-elastic", dict(tau_act=0.01, tau_deact=0.04), {}),
}


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_variants_match_numpy(variant, walk):
    name, options, replace = VARIANTS[variant]
    model, mset = _model(name, options, **replace)
    mm = model.muscles
    rng = np.random.default_rng(zlib.crc32(variant.encode()))
    mparams = MuscleParams.of(mm, _scaled_sets(mset, 3, rng))
    n = min(N_STEPS, mm.history + 5)
    outs, ms = _compare(model, mparams, walk[:n], 1e-10 if (mm.static or mm.millard) else RTOL)
    if mm.direct:                                     # state untouched, F = max(F~, 0) >= 0
        assert not ms.started.any() and not ms.activation.any() and not ms.head.any()
        assert outs[:, :, cm.O_FORCE].max() > 0
    if mm.tendon == RIGID:
        np.testing.assert_array_equal(outs[:, :, cm.O_FIBRE_VELOCITY], outs[:, :, cm.O_VELOCITY])
        assert (outs[:, :, cm.O_PASSIVE] > 0).any()      # stretched past l_opt: f_pl


def test_a_set_mixing_millard_and_report_tendons_matches_numpy(walk):
    """muscle-56-elastic with every third muscle on the report's switching tendon and every
    fifth on the rigid one: each column runs its own model on both engines."""
    from gaits.muscles import load_muscles as load
    mset = load("muscle-56-elastic", GAIT.biped)
    muscles = list(mset.muscles)
    for i in range(0, len(muscles), 3):
        muscles[i] = dataclasses.replace(muscles[i], tendon="switching", pennation_deg=0.0)
    for i in range(1, len(muscles), 5):
        muscles[i] = dataclasses.replace(muscles[i], tendon="rigid", pennation_deg=0.0)
    mset = dataclasses.replace(mset, muscles=tuple(muscles))
    model = simkit.build(GAIT, muscles=mset)
    mm = model.muscles
    assert mm.mixed and len(mm.compliant) and mm.switching.any() and (mm.tendons == RIGID).any()
    mparams = MuscleParams.of(mm, _scaled_sets(mset, 3, np.random.default_rng(5)))
    outs, _ = _compare(model, mparams, walk[:mm.history + 5], 1e-10)
    strain = outs[:, :, cm.OUTPUT_FIELDS.index("tendon_strain")]
    report = np.flatnonzero(mm.switching)
    assert (strain[:, :, report] > 0).any()               # a switching tendon past l_opt


def test_static_distribution_on_random_states_and_torques(start_states):
    """wang2012's static optimization on many random poses and large random torques (active sets
    of many sizes), one biped at a time against NumPy's batch (which stops when no biped's set
    changes: the compiled per-biped stop gives the same forces)."""
    model, _ = _model("wang2012")
    mm = model.muscles
    rng = np.random.default_rng(11)
    q, qd = start_states
    B = 40
    rows = rng.integers(0, q.shape[0], B)
    qq, qqd = _perturbed(model, q[rows], qd[rows], rng, 0.3)
    kin = kinematics.forward_kinematics(model, qq, qqd)
    com, com_vel = kinematics.center_of_mass(model, kin)
    torque = rng.normal(0, 80, (B, model.nj, 3))
    arms = crossing_arms(mm, kin, muscle_paths(mm, kin))
    F_np = static_forces(mm, arms, torque, kin)
    # the claim: NumPy's batch stop (no biped's set changed) = each biped alone, bit for bit
    alone = [static_forces(mm, arms[:, b:b + 1], torque[b:b + 1], kin.take([b]))[0] for b in range(B)]
    assert np.array_equal(np.array(alone), F_np)
    mt = cm.muscle_tables(mm)
    W = cm.make_muscle_work(mt)
    out = np.zeros((cm.N_OUTPUTS, mm.nm))
    dropped = []
    for b in range(B):
        K = kin_from_numpy(kin, com, com_vel, b)
        cm.muscle_paths(mt, K, out, W)
        cm.crossing_arms(mt, K, W)
        cm.desired_force(mt, K, np.ascontiguousarray(torque[b]), W)
        np.testing.assert_allclose(W.f_desired, F_np[b], rtol=1e-10, atol=1e-10 * np.abs(F_np[b]).max())
        dropped.append(int((~W.active).sum()))
    assert min(dropped) < max(dropped) and max(dropped) > 2


def test_nan_inputs_propagate(walk):
    """A NaN velocity of one body and a NaN torque of one joint: the muscles that read them get
    NaN forces (as in NumPy, whose gathers by matrix product spread a NaN further: 0 NaN = NaN),
    the others agree with NumPy wherever NumPy is finite."""
    model, _ = _model("muscle-56", dict(delay_scale=0.0))
    mm = model.muscles
    kin, com, com_vel, torque = walk[0]
    kin = kin.take(slice(1))
    kin.V = kin.V.copy()
    kin.V[0, 1, 5] = np.nan
    torque = torque[:1].copy()
    torque[0, 3] = np.nan
    _, f_np, out_np = muscle_step(mm, MuscleParams.defaults(mm, 1), MuscleState.initial(mm, 1), kin,
                                  torque, model.dt)
    mt = cm.muscle_tables(mm)
    f, out = np.zeros((1, model.nb, 6)), np.zeros((1, cm.N_OUTPUTS, mm.nm))
    cm.muscle_step_batch(mt, cm.muscle_batch(MuscleParams.defaults(mm, 1)), cm.muscle_buffers(mt, 1), None,
                         _kin_batch(kin, com[:1], com_vel[:1]), torque, model.dt, f, out,
                         cm.make_muscle_work(mt))
    reads = np.isin(mt.seg_body_a, [1]) | np.isin(mt.seg_body_b, [1]) | (mt.cross_joint == 3)
    stiff = out[0, cm.O_LNORM] != 1.0
    assert np.isnan(out[0, cm.O_FORCE, reads & stiff]).all()        # v_CE or F~ NaN
    assert not np.isnan(out[0, :, ~reads]).any()
    for k, name in enumerate(cm.OUTPUT_FIELDS[:12]):
        ref = getattr(out_np, name)
        assert (np.isnan(ref) | ~np.isnan(out[:, k])).all(), name    # NaN only where NumPy's is
        ok = ~np.isnan(ref)
        if ok.any():
            np.testing.assert_allclose(out[:, k][ok], ref[ok], rtol=RTOL,
                                       atol=RTOL * np.abs(ref[ok]).max(), err_msg=name)


def test_lu_solve_matches_numpy():
    rng = np.random.default_rng(1)
    for n in (1, 2, 5, 8):
        A = rng.normal(size=(n, n))
        b = rng.normal(size=n)
        x = b.copy()
        cm.lu_solve(A.copy(), np.zeros(n, np.int64), x, n)
        np.testing.assert_allclose(x, np.linalg.solve(A, b), rtol=1e-10, atol=1e-12)


def test_state_converters_round_trip():
    model, _ = _model("elbow-6")
    mm = model.muscles
    rng = np.random.default_rng(4)
    state = MuscleState(rng.normal(size=(mm.history, mm.nm, 3)), 4, rng.normal(size=(3, mm.nm)), True)
    back = cm.buffers_to_state(cm.buffers_from_state(state))
    assert np.array_equal(back.history, state.history) and back.head == 4 and back.started
    assert np.array_equal(back.activation, state.activation)
    fresh = cm.buffers_to_state(cm.muscle_buffers(cm.muscle_tables(mm), 3))
    init = MuscleState.initial(mm, 3)
    assert np.array_equal(fresh.history, init.history) and fresh.head == init.head
    assert not fresh.started


def test_single_biped_calls_equal_the_batch_wrapper(walk):
    """muscle_step on row b alone (rows in another order) equals the batch wrapper's row b bit for
    bit: a biped's result does not depend on its batch."""
    model, mset = _model("wang2012")
    rng = np.random.default_rng(8)
    mt = cm.muscle_tables(model.muscles)
    mb = cm.muscle_batch(MuscleParams.of(model.muscles, _scaled_sets(mset, 3, rng)))
    ms_b, ms_1, W = cm.muscle_buffers(mt, 3), cm.muscle_buffers(mt, 3), cm.make_muscle_work(mt)
    f_b, out_b = np.zeros((3, model.nb, 6)), np.zeros((3, cm.N_OUTPUTS, mt.nm))
    f_1, out_1 = np.zeros((model.nb, 6)), np.zeros((cm.N_OUTPUTS, mt.nm))
    for kin, com, com_vel, torque in walk[:8]:
        cm.muscle_step_batch(mt, mb, ms_b, None, _kin_batch(kin, com, com_vel), torque, model.dt, f_b, out_b, W)
        for b in (2, 0, 1):
            cm.muscle_step(mt, mb, b, ms_1, None, kin_from_numpy(kin, com, com_vel, b), torque[b], model.dt,
                           f_1, out_1, W, False, out_1[0])
            assert np.array_equal(out_1, out_b[b]) and np.array_equal(f_1, f_b[b])
    for a, c in zip(ms_b, ms_1):
        assert np.array_equal(a, c)


@compiled_cache.kernel
def _curve_values(which, xs, out):
    for i in range(xs.shape[0]):
        if which == 0:
            y, d = mk.curve_value(mk.FL, xs[i])
            e, de = mk.exact_value(mk.EXACT_FL, xs[i])
        elif which == 1:
            y, d = mk.curve_value(mk.FPE, xs[i])
            e, de = mk.exact_value(mk.EXACT_FPE, xs[i])
        elif which == 2:
            y, d = mk.curve_value(mk.FT, xs[i])
            e, de = mk.exact_value(mk.EXACT_FT, xs[i])
        else:
            y, d = mk.curve_value(mk.FV, xs[i])
            e, de = mk.exact_value(mk.millard.FV, xs[i])
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = y, d, e, de


def test_the_kernels_curves_are_millards():
    """The step's Hermite tables within 1e-11 of Millard's Bézier curves in value and 2e-8 of the
    largest slope (at 400 k points in and around each domain, the knots and table points
    included); the equilibrium's exact evaluation is millard.evaluate bit for bit."""
    from simkit.muscle import millard
    rng = np.random.default_rng(3)
    for which, c in enumerate((millard.FL, millard.FPE, millard.FT, millard.FV)):
        xs = np.concatenate([rng.uniform(c.x0 - 0.1, c.x1 + 0.1, 400_000), c.knots, c.table_x])
        out = np.empty((len(xs), 4))
        _curve_values(which, xs, out)
        y, d = millard.evaluate(c, xs)
        assert np.abs(out[:, 0] - y).max() < 1e-11
        assert np.abs(out[:, 1] - d).max() < 2e-8 * np.abs(d).max()
        assert np.array_equal(out[:, 2], y) and np.array_equal(out[:, 3], d)
