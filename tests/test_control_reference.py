"""An independent, literal scalar transcription of SimBiCon's controller (SimBiCon notes §4), one biped
at a time, following SimBiController::computeTorques / PoseController::computePDTorque /
computeHipTorques step by step in parent coordinates and SimBiCon's own sign — then compared
with the batched simkit.control on random states of real gaits.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from simkit.control import (advance_control, compile_controllers, compute_torques, init_control)
from simkit.control import catmull_rom
from test_control_fixtures import fwalk, fwalk_controller, make_model, synthetic_kin


# ---------------------------------------------------------------- scalar quaternion algebra

def qm(a, b):
    a0, a1, a2, a3 = a
    b0, b1, b2, b3 = b
    return np.array([a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
                     a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
                     a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
                     a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0])


def qc(q):
    return np.array([q[0], -q[1], -q[2], -q[3]])


def rot(q, u):
    """Quaternion::rotate: v*(u·v) + t*s + v×t with t = u*s + v×u."""
    s, v = q[0], np.asarray(q[1:])
    t = u * s + np.cross(v, u)
    return v * np.dot(u, v) + t * s + np.cross(v, t)


def rq(angle, axis):
    axis = np.asarray(axis, float)
    return np.concatenate([[math.cos(angle / 2)], axis * math.sin(angle / 2)])


def heading_of(q):
    n = math.hypot(q[0], q[2])
    return np.array([q[0] / n, 0.0, q[2] / n, 0.0])


def sgn(x):
    return -1.0 if x < 0 else 1.0


def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


# ---------------------------------------------------------------- the controller, literally

def pd_torque(q_rel, q_rel_d, w_rel, kp, kd, strength, scale, max_t):
    """PoseController::computePDTorque (SimBiCon sign, result in the frame of q_rel's parent)."""
    q_err = qm(qc(q_rel), q_rel_d)
    torque = np.zeros(3)
    sin_t = min(np.linalg.norm(q_err[1:]), 1.0)
    if not abs(sin_t) < 1e-10:
        abs_angle = 2 * math.asin(sin_t)
        torque = q_err[1:] * (1 / sin_t * abs_angle * (-kp) * sgn(q_err[0]))
    torque = rot(q_rel, torque)
    torque = torque + (np.zeros(3) - w_rel) * (-kd)
    torque = torque * strength
    tc = rot(qc(q_rel), torque)                      # scaleAndLimitTorque
    tc = tc * scale
    tc = np.clip(tc, -scale * max_t, scale * max_t)
    return rot(q_rel, tc)


def reference_step(model, ctrl, state_index, stance, phi, strength, kin, b,
                   desired_heading=0.0):
    """computeTorques for biped b. Returns (torques in OUR sign (on the child), strength)."""
    jn = list(model.joint_names)
    bn = list(model.body_names)
    nj = len(jn)
    jp, jc = model.joint_parent, model.joint_child
    q = kin.body_quat[b]
    w = kin.body_omega[b]
    pos = kin.body_pos[b]
    gains = {g.joint: g for g in ctrl.pd}

    def prm(name):
        g = gains.get(name)
        if g is None:
            return 0.0, 0.0, 0.0, np.zeros(3)
        return g.kp, g.kd, g.max_torque, np.array(g.scale, float)

    st = ctrl.states[state_index]
    root = bn.index(model.biped.root)
    l_hip, r_hip = jn.index("lHip"), jn.index("rHip")
    stance_foot = bn.index("lFoot" if stance == 0 else "rFoot")
    swing_hip = r_hip if stance == 0 else l_hip
    stance_hip = l_hip if stance == 0 else r_hip

    # updateDAndV
    char_frame = heading_of(q[root])
    d = rot(qc(char_frame), kin.com[b] - pos[stance_foot])
    v = rot(qc(char_frame), kin.com_vel[b])

    def resolve(name):
        if name == "root":
            return -1
        if name.startswith("SWING_"):
            return jn.index(("r" if stance == 0 else "l") + name[6:])
        if name.startswith("STANCE_"):
            return jn.index(("l" if stance == 0 else "r") + name[7:])
        return jn.index(name)

    def ev(knots, default):
        if not knots:
            return default
        return catmull_rom(sorted(knots, key=lambda k: k[0]), phi_use)

    phi_use = min(phi, 1.0)
    sign_rev = -1.0 if stance == 1 else 1.0
    d0 = np.array([ev(st.d_traj_x, 0.0) * sign_rev, 0.0, ev(st.d_traj_z, 0.0)])
    v0 = np.array([ev(st.v_traj_x, 0.0) * sign_rev, 0.0, ev(st.v_traj_z, 0.0)])

    targets = [np.array([1.0, 0, 0, 0]) for _ in range(nj)]
    rel_cf = [False] * nj
    strength = list(strength)
    q_root_d = np.array([1.0, 0, 0, 0])
    root_strength = 1.0
    for tr in st.trajectories:
        j = resolve(tr.joint)
        qt = np.array([1.0, 0, 0, 0])
        for co in tr.components:
            base = ev(co.knots, 0.0)
            if (stance == 0 and co.reverse_on == "left") or (stance == 1 and co.reverse_on == "right"):
                base = -base
            fbv = 0.0
            if co.feedback is not None:
                fb = co.feedback
                a = unit(fb.axis)
                dd = float(np.dot(d - d0, a))
                vv = float(np.dot(v - v0, a))
                dd = fb.d_min if dd < fb.d_min else dd
                vv = fb.v_min if vv < fb.v_min else vv
                dd = fb.d_max if dd > fb.d_max else dd
                vv = fb.v_max if vv > fb.v_max else vv
                fbv = dd * fb.cd + vv * fb.cv
            qt = qm(rq(base + fbv, unit(co.axis)), qt)
        s = ev(tr.strength, 1.0)
        if j == -1:
            q_root_d = qt
            root_strength = s
        else:
            if tr.character_frame or j == swing_hip:
                rel_cf[j] = True
            targets[j] = qt
            strength[j] = s

    # PoseController::computeTorques
    torques = []
    for j in range(nj):
        kp, kd, mt, sc = prm(jn[j])
        p, c = jp[j], jc[j]
        if not rel_cf[j]:
            q_rel = qm(qc(q[p]), q[c])
            w_rel = rot(qc(q[p]), w[c] - w[p])
            t = pd_torque(q_rel, targets[j], w_rel, kp, kd, strength[j], sc, mt)
            torques.append(rot(q[p], t))
        else:
            torques.append(pd_torque(q[c], qm(char_frame, targets[j]), w[c], kp, kd,
                                     strength[j], sc, mt))

    # getStanceFootWeightRatio (feet + toes)
    ff = kin.foot_force[b]
    f_st, f_sw = ff[stance], ff[1 - stance]
    tot = (f_st + f_sw)[1]
    ratio = -1.0 if abs(tot) < 1e-10 else f_st[1] / tot
    if ratio < 0:
        root_strength = 0.0

    # computeHipTorques (heading control on)
    q_root_dw = qm(rq(desired_heading, [0, 1, 0]), q_root_d)
    rs = min(max(root_strength, 0.0), 1.0)
    kp, kd, mt, sc = prm("root")
    root_torque = pd_torque(q[root], q_root_dw, w[root], kp, kd, 1.0, sc, mt)
    make_up = np.zeros(3)
    for j in range(nj):
        if jp[j] == root:
            make_up -= torques[j]
    make_up -= root_torque
    make_up += rot(char_frame, np.array([0, 0, ctrl.root_predictive_torque_scale * 9.8 * d[0]]))
    t_st = torques[stance_hip] + make_up * ratio * rs
    t_sw = torques[swing_hip] + make_up * (1 - ratio) * rs
    if ctrl.stance_hip_damping > 0:
        wr = w[root][1] - w[jc[stance_hip]][1]
        if abs(wr) > ctrl.stance_hip_max_velocity:
            wr = ctrl.stance_hip_max_velocity * sgn(wr)
        t_st[1] -= ctrl.stance_hip_damping * wr * wr * sgn(wr)
    for hip, t in ((stance_hip, t_st), (swing_hip, t_sw)):
        _, _, mt, sc = prm(jn[hip])
        qh = q[jc[hip]]
        tc = np.clip(rot(qc(qh), t), -sc * mt, sc * mt)
        torques[hip] = rot(qh, tc)
    h = min(max(pos[root][1], 0.2), 0.4)
    h = (h - 0.2) / (0.4 - 0.2)
    return -np.array([t * h for t in torques]), np.array(strength)


# ---------------------------------------------------------------- comparisons

def _gaits():
    out = [fwalk()]
    try:
        from gaits.library import GAITS, load_gait
        out = [(load_gait(n).biped, load_gait(n).controller) for n in GAITS]
    except ImportError:
        pass
    return out


@pytest.mark.parametrize("case", range(len(_gaits())))
def test_batched_equals_literal_reference(case):
    biped, ctrl = _gaits()[case]
    model = make_model(biped)
    B = 12
    spec, params = compile_controllers(model, [ctrl] * B)
    cs = init_control(spec, params)
    rng = np.random.default_rng(case)
    cs.stance = rng.integers(0, 2, B)
    cs.phase = rng.uniform(-0.05, 1.2, B)
    cs.strength = rng.uniform(0.3, 1.2, (B, model.nj))
    kin = synthetic_kin(model, B, seed=10 + case, spread=0.6)
    kin.foot_force[0] = 0.0                       # no contact: root strength 0
    kin.body_pos[1, 0, 1] = 0.3                   # height fade 0.5
    kin.body_omega[2, 0, 1] = 9.0                 # stance-hip damping saturates
    strength0 = cs.strength.copy()
    torque, _ = compute_torques(spec, params, cs, kin)
    for b in range(B):
        ref, ref_strength = reference_step(model, ctrl, 0, int(cs.stance[b]), float(cs.phase[b]),
                                           strength0[b], kin, b)
        np.testing.assert_allclose(torque[b], ref, rtol=1e-9, atol=1e-9 * (1 + np.abs(ref).max()),
                                   err_msg=f"{ctrl.name} biped {b}")
        np.testing.assert_allclose(cs.strength[b], ref_strength, rtol=0, atol=1e-15)


def test_reference_rollout_of_controller_state():
    """Phase, stance and strength evolve the same over many steps with random foot forces."""
    model = make_model()
    ctrl = fwalk_controller()
    spec, params = compile_controllers(model, [ctrl])
    cs = init_control(spec, params)
    rng = np.random.default_rng(5)
    phase, stance, strength = 0.0, 0, np.ones(model.nj)
    for step in range(1200):
        kin = synthetic_kin(model, 1, seed=step)
        kin.foot_force[0, :, 1] = rng.choice([0.0, 10.0, 30.0], size=2)
        torque, _ = compute_torques(spec, params, cs, kin)
        ref, strength = reference_step(model, ctrl, 0, stance, phase, strength, kin, 0)
        np.testing.assert_allclose(torque[0], ref, rtol=1e-9, atol=1e-7)
        cs, swapped = advance_control(spec, params, cs, kin.foot_force, model.dt)
        phase += model.dt / 0.7
        f_sw = abs(kin.foot_force[0, 1 - stance, 1])
        if (phase > 0.5 and f_sw > 20.0) or phase >= 1:
            stance, phase = 1 - stance, 0.0
            assert swapped[0]
        else:
            assert not swapped[0]
        assert cs.stance[0] == stance and abs(cs.phase[0] - phase) < 1e-12
