"""The compiled SimBiCon controller (simkit.control.kernel) against the NumPy one
(simkit.control): torques, targets and strengths to rounding, the FSM exactly.

Inputs: realistic states from a short fWalk rollout (and a bigBird one), perturbed; every FSM
state, both stances, phases below and above 0.5 and past 1; foot forces with and without
contact (zero total, negative share); heading control off on some rows and non-zero desired
headings; per-biped gains, knots, feedback, damping and predictive torque scales."""
from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest

import simkit
from gaits.library import GAITS, load_gait
from simkit.compiled import cache as compiled_cache
from simkit.control import kernel as cs
from simkit.kinematics_kernel import Kin, kin_from_numpy
from simkit.control import (ControlInputs, ControlState, advance_control, compile_controllers,
                            compute_torques, init_control)
from simkit.kinematics import center_of_mass, forward_kinematics

compiled_cache.enable()          # these tests call the kernels directly (not through the engine)

REFERENCE = Path(os.environ.get("MUSCLEGAIT_REFERENCE")
                 or Path(__file__).resolve().parents[1].parent / "shared" / "reference")
DATA = REFERENCE / "simbicon" / "simbicon-1.5-cef" / "data"
BIGBIRD = sorted((DATA / "controllers" / "bigBird").glob("*.sbc")) if DATA.is_dir() else []


# ------------------------------------------------------------------ inputs

def _rollout_states(model, controller, duration):
    rec = simkit.Record(groups=("q_qd", "controller"), rate_hz=200)
    tr = simkit.rollout(model, [controller], duration, record=rec)[0].trajectory
    return tr["q"], tr["qd"], tr["phase"], tr["stance"]


@pytest.fixture(scope="module")
def bipv2():
    gait = load_gait("fWalk")
    model = simkit.build(gait)
    return model, _rollout_states(model, gait.controller, 0.2)


@pytest.fixture(scope="module")
def bigbird():
    if not BIGBIRD:
        pytest.skip(f"no SimBiCon reference data at {DATA}")
    from gaits.simbicon import read_rbs, read_sbc
    biped = read_rbs(DATA / "characters" / "bigBird.rbs")
    controllers = {p.stem: read_sbc(p, biped) for p in BIGBIRD}
    model = simkit.build(biped)
    return model, controllers, _rollout_states(model, controllers["walk"], 0.1)


def _kinematics(model, states, B, rng):
    """B perturbed samples of the rollout: kinematics (NumPy), com, com_vel, and the recorded
    (phase, stance) of each sample. Row 0: pelvis at 0.3 m (half height fade); row 1: pelvis
    upside down with w = y = 0 (degenerate heading: the identity)."""
    q_all, qd_all, phase, stance = states
    idx = rng.integers(0, len(q_all), B)
    q = q_all[idx] + rng.normal(scale=0.05, size=(B, q_all.shape[1]))
    qd = qd_all[idx] + rng.normal(scale=0.5, size=(B, qd_all.shape[1]))
    for sl in [np.arange(3, 7)] + list(model.ball_q4):
        q[:, sl] /= np.linalg.norm(q[:, sl], axis=1, keepdims=True)
    q[0, 1] = 0.3
    q[1, 3:7] = (0.0, 0.6, 0.0, 0.8)
    kin = forward_kinematics(model, q, qd)
    com, com_vel = center_of_mass(model, kin)
    return kin, com, com_vel, phase[idx], stance[idx].astype(np.int64)


def _foot_forces(B, rng):
    """(B, 2, 3): contact on both feet, then patterns: no contact (zero total), one foot only,
    a negative stance share, a total under ZERO_TOL, swing forces around 20 N."""
    ff = rng.normal(scale=20.0, size=(B, 2, 3))
    ff[:, :, 1] = rng.uniform(0.0, 500.0, (B, 2))
    for b in range(B):
        k = b % 7
        if k == 1:
            ff[b] = 0.0
        elif k == 2:
            ff[b, rng.integers(2), 1] = 0.0
        elif k == 3:
            ff[b, :, 1] = (-60.0, 300.0) if b % 2 else (300.0, -60.0)
        elif k == 4:
            ff[b, :, 1] = (3e-11, 1e-11)
        elif k == 5:
            ff[b, :, 1] = rng.choice([19.9, 20.1, -20.1, -19.9], 2)
    return ff


def _perturbed(spec, params, rng):
    """New ControlParams with every biped's values changed (gains, clamps, knots, feedback,
    damping on most rows, a predictive torque on half, heading control off on a quarter)."""
    B, S = params.B, spec.splines.S
    u = lambda lo, hi, shape: rng.uniform(lo, hi, shape)
    F = len(spec.fb_labels)
    b = np.arange(B)
    return dataclasses.replace(
        params,
        kp=params.kp * u(0.7, 1.3, params.kp.shape), kd=params.kd * u(0.7, 1.3, params.kd.shape),
        max_torque=params.max_torque * u(0.2, 1.0, params.max_torque.shape),
        scale=params.scale * u(0.5, 1.0, params.scale.shape),
        knot_v=params.knot_v * u(0.8, 1.2, (B, S, 1)) + rng.normal(scale=0.05, size=(B, S, 1)),
        knot_t=params.knot_t * u(0.9, 1.1, (B, S, 1)),
        fb_cd=params.fb_cd * u(0.5, 1.5, (B, F)), fb_cv=params.fb_cv * u(0.5, 1.5, (B, F)),
        fb_d_min=-u(0.02, 0.3, (B, F)), fb_d_max=u(0.02, 0.3, (B, F)),
        fb_v_min=-u(0.05, 0.6, (B, F)), fb_v_max=u(0.05, 0.6, (B, F)),
        duration=params.duration * u(0.8, 1.2, params.duration.shape),
        stance_hip_damping=np.where(b % 3 == 0, -1.0, u(5.0, 40.0, B)),
        stance_hip_max_velocity=u(0.2, 4.0, B),
        root_predictive_torque_scale=np.where(b % 2 == 1, u(-0.5, 0.5, B), 0.0),
        desired_heading=rng.normal(scale=0.8, size=B), heading_control=b % 4 != 1)


def _scaled(controller, factor):
    pd = tuple(dataclasses.replace(g, kp=g.kp * factor, kd=g.kd * factor) for g in controller.pd)
    return dataclasses.replace(controller, pd=pd)


def _kin_batch(kin, com, com_vel) -> Kin:
    c = lambda a: np.ascontiguousarray(a, dtype=float)
    return Kin(R=c(kin.R), quat=c(kin.quat), pos=c(kin.pos), anchor=c(kin.anchor), S=c(kin.S),
               S_root=c(kin.S_root), s=c(kin.s), V=c(kin.V), vel=c(kin.vel), qd_pad=c(kin.qd_pad),
               joint_quat=c(kin.joint_quat), com=c(com), com_vel=c(com_vel))


# ------------------------------------------------------------------ torques

def _check_torques(model, controllers, states, seed, B=28):
    rng = np.random.default_rng(seed)
    spec, params = compile_controllers(model, controllers)
    params = _perturbed(spec, params, rng)
    kin, com, com_vel, rec_phase, rec_stance = _kinematics(model, states, B, rng)
    ns = spec.n_states
    b = np.arange(B)
    state = (b % ns).astype(np.int64)
    stance = ((b // ns) % 2).astype(np.int64)
    phase = np.array([0.0, 0.2, 0.45, 0.55, 0.8, 1.0, 1.3])[b % 7]
    real = b % 5 == 4                       # the rollout's own phase and stance
    phase[real] = rec_phase[real]
    stance[real] = rec_stance[real]
    assert {(s, t) for s, t in zip(state, stance)} == {(s, t) for s in range(ns) for t in (0, 1)}
    assert (phase < 0.5).any() and ((phase > 0.5) & (phase < 1)).any() and (phase > 1).any()
    strength = rng.uniform(0.3, 1.2, (B, model.nj))
    ff = _foot_forces(B, rng)

    cstate = ControlState(state.copy(), phase.copy(), stance.copy(), np.zeros(B), strength.copy())
    inputs = ControlInputs(kin.quat, kin.omega, kin.pos, com, com_vel, ff, kin.R)
    ref_torque, ref_targets = compute_torques(spec, params, cstate, inputs, targets=True)

    CT, CB = cs.control_tables(spec), cs.control_params(spec, params)
    W = cs.make_control_work(CT)
    torque = np.full((B, model.nj, 3), np.nan)
    targets = np.full((B, model.nj, 4), np.nan)
    new_strength = strength.copy()
    cs.compute_torques_batch(CT, CB, state, phase, stance, new_strength, _kin_batch(kin, com, com_vel),
                             ff, torque, targets, True, W)
    scale = np.abs(ref_torque).max()
    assert scale > 10.0 and np.isfinite(torque).all()
    for r in range(B):
        what = f"{controllers[0].name}: biped {r} state {state[r]} stance {stance[r]} phase {phase[r]}"
        np.testing.assert_allclose(torque[r], ref_torque[r], rtol=1e-12, atol=1e-12 * scale, err_msg=what)
        np.testing.assert_allclose(targets[r], ref_targets[r], rtol=1e-12, atol=1e-12, err_msg=what)
    np.testing.assert_allclose(new_strength, cstate.strength, rtol=1e-12, atol=1e-12)

    # one biped alone (kin_from_numpy), without targets: the same bits, targets untouched
    for r in (0, 1, B - 1):
        t1 = np.empty((model.nj, 3))
        g1 = np.full((model.nj, 4), np.nan)
        s1 = strength[r].copy()
        cs.compute_torques(CT, CB, r, int(state[r]), float(phase[r]), int(stance[r]), s1,
                           kin_from_numpy(kin, com, com_vel, r), ff[r], t1, g1, False, W)
        np.testing.assert_array_equal(t1, torque[r])
        np.testing.assert_array_equal(s1, new_strength[r])
        assert np.isnan(g1).all()
    return spec, params, CT, CB


@pytest.mark.parametrize("name", GAITS)
def test_bipv2_gait_torques_match_numpy(bipv2, name):
    model, states = bipv2
    ctrl = load_gait(name).controller
    controllers = [_scaled(ctrl, f) for f in np.linspace(0.9, 1.1, 28)]
    spec, params, CT, CB = _check_torques(model, controllers, states, seed=GAITS.index(name))
    assert CT.n_states == 1 and CT.Sm == spec.splines.Sm
    assert (CB.stance_hip_damping > 0).any() and (CB.root_predictive_torque_scale != 0).any()


def _multi_state(model):
    """A 4-state controller made of several gaits' states: footDown and timeUp transitions, the
    four stance rules, an out-of-range next state (-> 0), a zero duration (transition at once)."""
    base = load_gait("fWalk").controller
    st = lambda g: load_gait(g).controller.states[0]
    r = dataclasses.replace
    states = (r(st("fWalk"), index=0, next_state=1, transition="footDown", stance="reverse"),
              r(st("iWalk"), index=1, next_state=2, transition="timeUp", stance="same", duration=0.0),
              r(st("fJog"), index=2, next_state=9, transition="footDown", stance="right"),
              r(st("bWalk"), index=3, next_state=0, transition="timeUp", stance="left", duration=0.3))
    return r(base, name="multi", states=states, start_state=1, starting_stance=None,
             stance_hip_damping=20.0, root_predictive_torque_scale=0.4)


def test_multi_state_controller_torques_match_numpy(bipv2):
    model, states = bipv2
    ctrl = _multi_state(model)
    controllers = [_scaled(ctrl, f) for f in np.linspace(0.9, 1.1, 32)]
    spec, _, CT, _ = _check_torques(model, controllers, states, seed=11, B=32)
    assert CT.n_states == 4 and list(CT.next_state) == [1, 2, 0, 0]


@pytest.mark.parametrize("name", [p.stem for p in BIGBIRD] or ["walk"])
def test_bigbird_torques_match_numpy(bigbird, name):
    model, controllers, states = bigbird
    ctrl = controllers[name]
    _check_torques(model, [_scaled(ctrl, f) for f in np.linspace(0.9, 1.1, 16)], states,
                   seed=100 + len(name), B=16)


# ------------------------------------------------------------------ FSM

def _check_fsm(model, ctrl, seed, B=40, steps=400):
    rng = np.random.default_rng(seed)
    spec, params = compile_controllers(model, [ctrl] * B)
    params = _perturbed(spec, params, rng)
    if spec.n_states == 1:                   # some rows with T = 0: a transition every step
        duration = params.duration.copy()
        duration[::9] = 0.0
        params = dataclasses.replace(params, duration=duration)
    CT, CB = cs.control_tables(spec), cs.control_params(spec, params)
    cstate = init_control(spec, params)
    cstate.state = rng.integers(0, spec.n_states, B)
    cstate.stance = rng.integers(0, 2, B)
    cstate.phase = rng.uniform(0.0, 1.05, B)
    cstate.time = rng.uniform(0.0, 0.5, B)
    state, phase = cstate.state.copy(), cstate.phase.copy()
    stance, time = cstate.stance.copy(), cstate.time.copy()
    swapped = np.zeros(B, dtype=bool)
    seen = set()
    for step in range(steps):
        ff = np.zeros((B, 2, 3))
        ff[:, :, 1] = rng.choice([0.0, 10.0, 19.99, 20.0, 20.01, -25.0, 300.0], (B, 2))
        dt = model.dt if step % 50 else 0.02
        cstate, ref_swapped = advance_control(spec, params, cstate, ff, dt)
        cs.advance_control_batch(CT, CB, state, phase, stance, time, ff, dt, swapped)
        np.testing.assert_array_equal(state, cstate.state)
        np.testing.assert_array_equal(phase, cstate.phase)
        np.testing.assert_array_equal(stance, cstate.stance)
        np.testing.assert_array_equal(time, cstate.time)
        np.testing.assert_array_equal(swapped, ref_swapped)
        seen.update(zip(state.tolist(), swapped.tolist()))
    assert {s for s, _ in seen} == set(range(spec.n_states)) and {w for _, w in seen} == {False, True}


def test_fsm_matches_numpy_single_state(bipv2):
    model, _ = bipv2
    _check_fsm(model, load_gait("fWalk").controller, seed=3)
    _check_fsm(model, dataclasses.replace(load_gait("fJog").controller, states=(dataclasses.replace(
        load_gait("fJog").controller.states[0], transition="timeUp"),)), seed=4)


def test_fsm_matches_numpy_multi_state(bipv2):
    model, _ = bipv2
    _check_fsm(model, _multi_state(model), seed=5)


def test_init_control_matches_numpy(bipv2):
    model, _ = bipv2
    base = _multi_state(model)
    for start, starting in ((0, None), (1, None), (2, None), (3, None), (2, "left"), (0, "right"), (7, None)):
        ctrl = dataclasses.replace(base, start_state=start, starting_stance=starting)
        spec, params = compile_controllers(model, [ctrl])
        ref = init_control(spec, params)
        strength = np.zeros(model.nj)
        got = cs.init_control(cs.control_tables(spec), strength)
        assert got == (ref.state[0], 0.0, ref.stance[0], 0.0)
        np.testing.assert_array_equal(strength, ref.strength[0])


# ------------------------------------------------------------------ tables

def test_tables_are_contiguous_typed_arrays_and_scalars(bipv2):
    model, _ = bipv2
    spec, params = compile_controllers(model, [_multi_state(model)] * 3)
    CT, CB = cs.control_tables(spec), cs.control_params(spec, params)
    for rec in (CT, CB, cs.make_control_work(CT)):
        for name, v in rec._asdict().items():
            if isinstance(v, np.ndarray):
                assert v.flags.c_contiguous and v.flags.writeable, name   # one Numba type
                assert v.dtype in (np.float64, np.int64, np.bool_), name
            else:
                assert type(v) in (int, float, bool), name
    assert CB.desired_heading.flags.writeable and CB.kp2.shape == (3, spec.R)
    # the component axes recovered from the monomials are the controllers' unit axes
    st = _multi_state(model).states[2]
    for t, tr in enumerate(st.trajectories):
        for c, co in enumerate(tr.components):
            a = np.asarray(co.axis, float)
            np.testing.assert_allclose(CT.comp_axis[2, t, c], a / np.linalg.norm(a), atol=1e-15)
