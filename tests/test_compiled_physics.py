"""The compiled kinematics and small physics stages (simkit.kinematics_kernel and the *_kernel modules of contact, pushes, limits, actuation, integration) equal their
NumPy references to rounding: on random states, on walking states of the seven gaits (stage by
stage along short pipeline runs, with time and phase pushes), deep in the ground, on tilted
grounds with other friction, with passive-mode and muscle-driven joints, and on bigBird."""
from __future__ import annotations

import dataclasses
from pathlib import Path
from types import SimpleNamespace
import os

import numpy as np
import pytest

import simkit
from gaits.library import GAITS, load_biped, load_gait
from gaits.muscles import load_muscles
from gaits.schema import JointActuation, MuscleSet
from simkit.compiled import cache as compiled_cache
from simkit import actuation, contact, control, dynamics, forces, integrator, kinematics, passive, pipeline
from simkit import kinematics_kernel as ck
from simkit import actuation_kernel as cka, contact_kernel as ckc, forces_kernel as ckf
from simkit import integrator_kernel as cki, passive_kernel as ckp
from simkit.contact import Ground
from simkit.forces import Push, Pushes
from simkit.params import make_params
from simkit.state import from_gait_state

from oracles import random_state  # tests/oracles.py

compiled_cache.enable()          # these tests call the kernels directly (not through the engine)

REFERENCE = Path(os.environ.get("MUSCLEGAIT_REFERENCE")
                 or Path(__file__).resolve().parents[1].parent / "shared" / "reference")
CHARACTERS = REFERENCE / "simbicon" / "simbicon-1.5-cef" / "data" / "characters"


def close(got, ref, what="", rtol=1e-12, floor=0.0):
    """got == ref to rtol, with atol rtol x the reference's scale (at least `floor`)."""
    ref = np.asarray(ref, float)
    finite = np.abs(ref[np.isfinite(ref)])
    scale = max(float(finite.max()) if finite.size else 0.0, floor)
    np.testing.assert_allclose(got, ref, rtol=rtol, atol=rtol * (scale or 1.0), err_msg=what)


def random_states(model, n, seed=0):
    rng = np.random.default_rng(seed)
    q, qd = zip(*(random_state(model, rng) for _ in range(n)))
    return np.array(q), np.array(qd)


def kin_batch(kin, com, com_vel) -> ck.Kin:
    """A NumPy Kinematics (B leading) as a batched Kin (copies)."""
    c = lambda a: np.ascontiguousarray(a, dtype=float)
    return ck.Kin(**{f: c(com if f == "com" else com_vel if f == "com_vel" else getattr(kin, f))
                     for f in ck.Kin._fields})


def numpy_kin(model, q, qd):
    kin = kinematics.forward_kinematics(model, q, qd)
    return kin, kin_batch(kin, *kinematics.center_of_mass(model, kin))


def compiled_kin(model, q, qd) -> ck.Kin:
    KB = ck.make_kin_batch(model, q.shape[0])
    ck.forward_kinematics_batch(ck.kin_tables(model), np.ascontiguousarray(q), np.ascontiguousarray(qd), KB)
    return KB


def lowered(model, q, qd, depth):
    """q with each biped's root moved so its lowest contact sphere is `depth` (B,) deep."""
    kin = kinematics.forward_kinematics(model, q, qd)
    b = model.sphere_body
    y = kin.pos[:, b, 1] + (kin.R[:, b, 1, :] * model.sphere_pos).sum(-1) - model.sphere_radius
    q = q.copy()
    q[:, 1] -= y.min(1) + depth
    return q


# --- models and states ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def model():
    return simkit.build(load_gait("fWalk"))


def spring_set(biped, k=3000.0, b=20.0, rest=False, only=None):
    """Every joint (or those in `only`) a passive spring–damper; rest: nonzero rest angles."""
    acts = []
    for j in biped.joints:
        if only is not None and j.name not in only:
            continue
        n = {"ball": 3, "hinge": 1, "universal": 2}[j.type]
        r = tuple(0.1 * (i + 1) * (-1) ** i for i in range(n)) if rest else ()
        acts.append(JointActuation(j.name, "passive", k, b, r))
    return MuscleSet("test springs", (), tuple(acts))


@pytest.fixture(scope="module")
def passive_model():
    """As optimize/commands/bench.py::passive_model: every joint a spring–damper toward the
    reference pose, joint damping on every DOF."""
    return simkit.build(load_biped("bipV2"), damping=20.0, muscles=spring_set(load_biped("bipV2")))


@pytest.fixture(scope="module")
def mixed_model():
    """Some joints passive with rest offsets (balls, hinges, universals), the rest torque."""
    biped = load_biped("bipV2")
    only = {"lHip", "rKnee", "lAnkle", "rShoulder", "lElbow", "pelvis_torso"}
    return simkit.build(biped, muscles=spring_set(biped, 500.0, 7.0, rest=True, only=only))


@pytest.fixture(scope="module")
def walks(model):
    """Stage-by-stage records of short pipeline runs of the seven gaits, two bipeds each (phase
    and time pushes, one on a tilted ground): per gait a dict of stacked per-step arrays."""
    out = []
    steps, every = 240, 6
    for g, name in enumerate(GAITS):
        gait = load_gait(name)
        rows = [(Push("pelvis", (60.0, 0.0, 30.0), 0.0, 0.02, phase=0.02),
                 Push("torso", (0.0, -40.0, 20.0), 0.03, 0.02),
                 Push("pelvis", (-20.0, 10.0, 5.0), 0.01, 0.05, phase=0.9)),
                (Push("lFoot", (0.0, 0.0, 30.0), 0.06, 0.03, phase=0.03),
                 Push("torso", (15.0, 0.0, 0.0), 0.0, 0.5))]
        params = make_params(model, [gait.controller] * 2)
        s = from_gait_state(model, gait.controller.start, B=2)
        x, z = s.q[0, 0], s.q[0, 2]                     # planes through the start's feet
        tilt = Ground.tilted([0.0, 0.02 + 0.01 * g], [0.0, 0.3 * g], [[x, 0, z], [x, 0.003, z]],
                             [0.8, 0.6], [0.8, 0.5])
        params = dataclasses.replace(params, pushes=Pushes.per_biped(model, rows),
                                     ground=tilt if g % 2 else None)
        data = pipeline.init(model, params, s.q, s.qd)
        pu = params.pushes
        P = len(pu.body)
        body = np.asarray(pu.body, np.int64)
        push_start, cycle = np.zeros((2, P)), np.zeros((2, 2))
        for b in range(2):
            ckf.init_push_state(pu.start[b], pu.phase[b], push_start[b], cycle[b])
        rec = {k: [] for k in ("q", "qd", "torque", "qfrc_control", "f_contact", "foot_force",
                               "foot_cop", "qfrc_passive", "qdd", "q_next", "qd_next")}
        fired = 0
        for i in range(steps):
            data = pipeline.forward(model, params, data)
            q, qd = data.q.copy(), data.qd.copy()
            data = contact.stage(model, params, data)
            ph, st = data.control.phase.copy(), data.control.stance.astype(np.int64)
            data = forces.stage(model, params, data)
            f = np.zeros((2, model.nb, 6))
            active = np.zeros(2, bool)
            KB = kin_batch(data.kin, data.com, data.com_vel)
            ckf.push_forces_batch(body, pu.force, pu.start, pu.duration, pu.phase, push_start, cycle,
                                 True, ph, st, float(data.t), KB, f, active)
            ref = np.zeros_like(f) if data.f_applied is None else data.f_applied
            close(f, ref, f"{name} step {i} pushes")
            assert active.any() == (data.f_applied is not None)
            np.testing.assert_array_equal(push_start, data.push_start)
            np.testing.assert_array_equal(cycle[:, 0], data.cycle_phase)
            fired += int(np.isfinite(push_start[pu.phase == pu.phase]).sum())
            data = passive.stage(model, data)
            data = dynamics.stage(model, data)
            data = integrator.stage(model, data)
            data = control.phase_stage(model, params, data)
            if i % every == 0:
                for k, v in (("q", q), ("qd", qd), ("torque", data.torque),
                             ("qfrc_control", data.qfrc_control), ("f_contact", data.f_contact),
                             ("foot_force", data.foot_force), ("foot_cop", data.foot_cop),
                             ("qfrc_passive", data.qfrc_passive), ("qdd", data.qdd),
                             ("q_next", data.q), ("qd_next", data.qd)):
                    rec[k].append(np.array(v))
        assert fired > 0                                # some phase push triggered
        assert np.isfinite(data.q).all()
        r = {k: np.concatenate(v) for k, v in rec.items()}      # (2 n, ...), biped-major per step
        r["ground"] = params.ground
        r["name"] = name
        out.append(r)
    return out


def walk_ground(w):
    """The batch Ground of the stacked records of a walk (rows alternate bipeds 0, 1)."""
    g = w["ground"]
    if g is None:
        return None
    n = w["q"].shape[0] // 2
    return g.take(np.tile([0, 1], n))


# --- kinematics ----------------------------------------------------------------------------

def check_kin(model, q, qd):
    kin, ref = numpy_kin(model, q, qd)
    got = compiled_kin(model, q, qd)
    for f in ck.Kin._fields:
        close(getattr(got, f), getattr(ref, f), f)


def test_kinematics_random_states(model):
    check_kin(model, *random_states(model, 40))


def test_kinematics_walking_states(model, walks):
    for w in walks:
        check_kin(model, w["q"], w["qd"])


def test_kinematics_single_biped_kernel(model):
    q, qd = random_states(model, 1, seed=3)
    K = ck.make_kin(model)
    ck.forward_kinematics(ck.kin_tables(model), q[0], qd[0], K)
    _, ref = numpy_kin(model, q, qd)
    for f in ck.Kin._fields:
        close(getattr(K, f), getattr(ref, f)[0], f)


# --- contact -------------------------------------------------------------------------------

def check_contact(model, q, qd, ground=None, touching=True):
    kin, KB = numpy_kin(model, q, qd)
    ref = contact.contact_forces(model, kin, ground)
    B = q.shape[0]
    f_ext, ff, cop = np.zeros((B, model.nb, 6)), np.zeros((B, 2, 3)), np.zeros((B, 2, 3))
    if ground is None:
        args = (False, np.zeros((B, 3, 3)), np.zeros((B, 3)), np.zeros(B), np.zeros(B))
    else:
        args = (True, np.ascontiguousarray(ground.rotation), np.ascontiguousarray(ground.origin),
                np.ascontiguousarray(ground.mu_static, float), np.ascontiguousarray(ground.mu_dynamic, float))
    ckc.contact_forces_batch(ckc.contact_tables(model), KB, *args, f_ext, ff, cop)
    weight = model.total_mass * model.gravity       # forces near zero depth: depth = r - y cancels
    for got, r, what, floor in zip((f_ext, ff, cop), ref, ("f_ext", "foot_force", "foot_cop"),
                                   (weight, weight, 1.0)):
        close(got, r, what, floor=floor)
    if touching:
        assert (np.abs(ref[1][:, :, 1]) > 1.0).mean() > 0.3       # feet carry load
    return ref


def test_contact_walking_states(model, walks):
    for w in walks:
        ref = check_contact(model, w["q"], w["qd"], walk_ground(w), touching=False)
        close(ref[0], w["f_contact"])
        close(ref[1], w["foot_force"])


@pytest.mark.parametrize("depth", [0.0, 0.002, 0.01, 0.03])
def test_contact_pressed_into_the_ground(model, walks, depth):
    q = np.concatenate([w["q"][::4] for w in walks])
    qd = np.concatenate([w["qd"][::4] for w in walks])
    rng = np.random.default_rng(1)
    qd = qd + rng.normal(size=qd.shape) * 0.3                   # slips across the transition
    check_contact(model, lowered(model, q, qd, depth), qd, touching=depth > 0)


def test_contact_random_states_in_the_ground(model):
    q, qd = random_states(model, 40, seed=2)
    rng = np.random.default_rng(2)
    check_contact(model, lowered(model, q, qd, rng.uniform(0.0, 0.03, 40)), qd * 0.2, touching=False)


def test_contact_tilted_ground(model, walks):
    q = np.concatenate([w["q"][::3] for w in walks])
    qd = np.concatenate([w["qd"][::3] for w in walks])
    B = q.shape[0]
    rng = np.random.default_rng(3)
    q = lowered(model, q, qd, rng.uniform(0.0, 0.02, B))
    slope = rng.uniform(-0.3, 0.3, B)
    slope[:3] = 0.0                                             # level, through the ground branch
    ground = Ground.tilted(slope, rng.uniform(-np.pi, np.pi, B),
                           np.c_[rng.normal(size=B), rng.uniform(-0.01, 0.01, B), rng.normal(size=B)],
                           rng.uniform(0.3, 1.2, B), rng.uniform(0.2, 0.9, B))
    check_contact(model, q, qd, ground, touching=False)


# --- pushes --------------------------------------------------------------------------------

def run_pushes(model, pushes, B, steps, with_control=True, seed=0):
    """Compare simkit.forces.stage with push_forces over `steps` synthetic steps (phase advancing
    with random rates, stance swapping, phases sometimes past 1)."""
    rng = np.random.default_rng(seed)
    q, qd = random_states(model, B, seed=seed)
    kin, KB = numpy_kin(model, q, qd)
    P = len(pushes.body)
    body = np.asarray(pushes.body, np.int64)
    ps, cyc = np.zeros((B, P)), np.zeros((B, 2))
    for b in range(B):
        ckf.init_push_state(pushes.start[b], pushes.phase[b], ps[b], cyc[b])
    phase, stance = rng.uniform(0, 1, B), rng.integers(0, 2, B)
    data = SimpleNamespace(t=0.0, kin=kin, push_start=None, cycle_phase=None, f_applied=None,
                           control=SimpleNamespace(phase=phase, stance=stance) if with_control else None)
    params = SimpleNamespace(pushes=pushes)
    dt = 0.01
    n_active = 0
    for i in range(steps):
        data.t = i * dt
        if with_control:
            data.control = SimpleNamespace(phase=phase.copy(), stance=stance.copy())
        data = forces.stage(model, params, data)
        f = np.zeros((B, model.nb, 6))
        act = np.zeros(B, bool)
        ckf.push_forces_batch(body, pushes.force, pushes.start, pushes.duration, pushes.phase, ps, cyc,
                             with_control, phase.copy() if with_control else np.zeros(B),
                             stance.astype(np.int64) if with_control else np.zeros(B, np.int64),
                             data.t, KB, f, act)
        ref = np.zeros_like(f) if data.f_applied is None else data.f_applied
        close(f, ref, f"step {i}")
        assert act.any() == (data.f_applied is not None)
        n_active += act.sum()
        if data.push_start is not None:
            np.testing.assert_array_equal(ps, data.push_start)
        if data.cycle_phase is not None:
            np.testing.assert_array_equal(cyc[:, 0], data.cycle_phase)
        phase = phase + rng.uniform(0.02, 0.3, B)
        swap = phase > rng.uniform(1.0, 1.2, B)
        stance = np.where(swap, 1 - stance, stance)
        phase = np.where(swap, 0.0, phase)
    return n_active, ps


def test_pushes_phase_and_time(model):
    rows = [(Push("pelvis", (100.0, 0.0, 0.0), 0.1, 0.05, phase=0.3),
             Push("pelvis", (0.0, 50.0, -20.0), 0.0, 0.2),
             Push("torso", (0.0, 0.0, 70.0), 0.2, 0.03, phase=0.95),
             Push("lFoot", (5.0, 5.0, 5.0), 0.05, 0.1, phase=0.0)),
            (Push("torso", (-30.0, 0.0, 10.0), 0.15, 0.2),),
            (),
            (Push("pelvis", (10.0, 20.0, 30.0), 0.0, 0.02, phase=0.5),
             Push("pelvis", (1.0, 2.0, 3.0), 0.3, 1.0, phase=0.25))]
    pushes = Pushes.per_biped(model, rows)
    n, ps = run_pushes(model, pushes, len(rows), 60)
    assert n > 10 and np.isfinite(ps[0, 0]) and np.isfinite(ps[3, 1])


def test_pushes_time_only_and_without_control(model):
    rows = [(Push("pelvis", (100.0, 0.0, 0.0), 0.1, 0.05), Push("torso", (0.0, 0.0, 7.0), 0.0, 0.3)),
            (Push("torso", (-30.0, 0.0, 10.0), 0.15, 0.2),)]
    n, _ = run_pushes(model, Pushes.per_biped(model, rows), 2, 40, seed=1)   # NumPy: no triggers
    assert n > 5
    rows = [(Push("pelvis", (100.0, 0.0, 0.0), 0.1, 0.05, phase=0.3), Push("torso", (0.0, 0.0, 7.0), 0.0, 0.3)),
            (Push("torso", (-30.0, 0.0, 10.0), 0.15, 0.2, phase=0.1),)]
    n, ps = run_pushes(model, Pushes.per_biped(model, rows), 2, 40, with_control=False, seed=2)
    assert n > 5 and np.isinf(ps[0, 0]) and np.isinf(ps[1, 0])       # nothing triggers


# --- passive, springs, torques -------------------------------------------------------------

def check_passive(model, q, qd):
    kin, KB = numpy_kin(model, q, qd)
    out = np.zeros_like(qd)
    ckp.passive_forces_batch(ckp.passive_tables(model), q, qd, KB, out)
    ref = passive.joint_limit_forces(model, q, qd, kin) + passive.damping_forces(model, qd)
    close(out, ref, "qfrc_passive")
    return ref


def test_passive_random_and_walking_states(model, passive_model, walks):
    q, qd = random_states(model, 40, seed=4)
    ref = check_passive(model, q, qd)
    assert (ref != 0).mean() > 0.2                               # limits reached
    check_passive(passive_model, q, qd)                          # with damping
    for w in walks:
        close(check_passive(model, w["q"], w["qd"]), w["qfrc_passive"])


def check_springs(model, q, qd):
    kin, KB = numpy_kin(model, q, qd)
    out = np.full_like(qd, np.nan)
    cka.spring_forces_batch(cka.spring_tables(model), q, qd, KB, out)
    ref = np.zeros_like(qd) if model.springs is None else actuation.spring_forces(model, q, qd, kin)
    close(out, ref, "qfrc_spring")
    return ref


def test_springs(model, passive_model, mixed_model, walks):
    q, qd = random_states(model, 30, seed=5)
    assert (check_springs(passive_model, q, qd)[:, 6:] != 0).all()
    ref = check_springs(mixed_model, q, qd)
    assert (ref != 0).any() and (ref == 0).any()
    check_springs(model, q, qd)                                  # no springs: zeros
    for w in walks[:3]:
        check_springs(passive_model, w["q"], w["qd"])
        check_springs(mixed_model, w["q"], w["qd"])


@pytest.fixture(scope="module")
def muscle_models():
    gait = load_gait("fWalk")
    return [simkit.build(gait, muscles=load_muscles(n, gait.biped)) for n in ("wang2012", "muscle-56-but-hips")]


def check_torques(model, q, qd, torque):
    kin, KB = numpy_kin(model, q, qd)
    out = np.full_like(qd, np.nan)
    cka.torque_forces_batch(cka.torque_tables(model), KB, np.ascontiguousarray(torque), out)
    ref = actuation.torque_forces(model, kin, torque)
    close(out, ref, "qfrc_control")
    return out


def test_torques(model, passive_model, mixed_model, muscle_models, walks):
    q, qd = random_states(model, 30, seed=6)
    torque = np.random.default_rng(6).normal(size=(30, model.nj, 3)) * 50.0
    out = check_torques(model, q, qd, torque)
    assert (out[:, :6] == 0).all() and (out[:, 6:] != 0).all()
    for m in muscle_models + [mixed_model]:
        out = check_torques(m, q, qd, torque)
        assert (out[:, m.torque_free_v] == 0).all() and m.torque_free_v.size
    assert (check_torques(passive_model, q, qd, torque) == 0).all()
    for w in walks:
        close(check_torques(model, w["q"], w["qd"], w["torque"]), w["qfrc_control"])


# --- integration ---------------------------------------------------------------------------

def check_integrate(model, q, qd, qdd, h):
    ref_q, ref_qd = integrator.integrate(model, q, qd, qdd, h)
    q2, qd2 = q.copy(), qd.copy()
    cki.integrate_batch(cki.integrate_tables(model), q2, qd2, np.ascontiguousarray(qdd), h)
    close(qd2, ref_qd, "qd")
    close(q2, ref_q, "q")
    return q2, qd2


def test_integrate(model, walks):
    q, qd = random_states(model, 30, seed=7)
    qdd = np.random.default_rng(7).normal(size=qd.shape) * 100.0
    qd[0, 3:6] = 0.0                                            # zero rotation rates
    qdd[0, 3:6] = 0.0
    for h in (0.0005, 0.01):
        check_integrate(model, q, qd, qdd, h)
    for w in walks:
        check_integrate(model, w["q"], w["qd"], w["qdd"], model.dt)
        q2, qd2 = check_integrate(model, w["q"], w["qd"], w["qdd"], model.dt)
        close(q2, w["q_next"])
        close(qd2, w["qd_next"])


# --- another character ---------------------------------------------------------------------

@pytest.mark.skipif(not (CHARACTERS / "bigBird.rbs").is_file(), reason="no SimBiCon reference data")
def test_big_bird():
    from gaits.simbicon import read_rbs
    biped = read_rbs(CHARACTERS / "bigBird.rbs")
    m = simkit.build(biped, muscles=spring_set(biped, 200.0, 3.0, rest=True, only={j.name for j in biped.joints[::2]}))
    q, qd = random_states(m, 20, seed=8)
    check_kin(m, q, qd)
    rng = np.random.default_rng(8)
    ql = lowered(m, q, qd, rng.uniform(0.0, 0.02, 20))
    check_contact(m, ql, qd * 0.2, touching=False)
    check_passive(m, q, qd)
    check_springs(m, q, qd)
    check_torques(m, q, qd, rng.normal(size=(20, m.nj, 3)) * 30.0)
    check_integrate(m, q, qd, rng.normal(size=qd.shape) * 50.0, m.dt)
