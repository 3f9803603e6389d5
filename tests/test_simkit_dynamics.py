"""The simulator against independent facts: Pinocchio's ABA, energy conservation, momentum."""
import dataclasses

import numpy as np
import pytest

from gaits.library import load_biped, load_gait
from simkit import Params, dynamics, forces, kinematics, pipeline
from simkit.build import build
from simkit.integrator import integrate
from simkit.state import from_gait_state, reference_state

pin = pytest.importorskip("pinocchio", reason="Pinocchio (pin) is the dynamics oracle")
import oracles  # noqa: E402  (tests/oracles.py)
from oracles import random_state  # noqa: E402


@pytest.fixture(scope="module")
def model():
    return build(load_biped("bipV2"))


def test_aba_matches_pinocchio_on_random_states(model):
    rng = np.random.default_rng(0)
    pm = oracles.pinocchio_model(model)
    pdata = pm.createData()
    worst = 0.0
    for _ in range(25):
        q, qd = random_state(model, rng)
        tau = rng.normal(size=model.nv) * 10.0
        kin = kinematics.forward_kinematics(model, q[None], qd[None])
        qdd = dynamics.aba(model, kin, tau[None], np.zeros((1, model.nb, 6)), model.armature)[0]
        qp, vp, tp = oracles.to_pinocchio(model, q, qd, tau)
        ref = oracles.from_pinocchio_acc(model, q, qd, pin.aba(pm, pdata, qp, vp, tp))
        worst = max(worst, np.abs(qdd - ref).max())
    assert worst <= 1e-8


@pytest.mark.parametrize("B, rows", [(8, range(8)), (300, (0, 150, 255, 256, 299))])
def test_batched_aba_rows_equal_single_calls(model, B, rows):
    """B = 300 runs as two ABA chunks and takes the component-first 3x3 inverses."""
    rng = np.random.default_rng(1)
    states = [random_state(model, rng) for _ in range(B)]
    q = np.array([s[0] for s in states])
    qd = np.array([s[1] for s in states])
    tau = rng.normal(size=(B, model.nv))
    f = rng.normal(size=(B, model.nb, 6))
    batch = dynamics.aba(model, kinematics.forward_kinematics(model, q, qd), tau, f, model.armature)
    for i in rows:
        one = dynamics.aba(model, kinematics.forward_kinematics(model, q[i:i + 1], qd[i:i + 1]), tau[i:i + 1],
                           f[i:i + 1], model.armature)
        assert np.array_equal(batch[i], one[0])


def joint_space_inertia(model, q):
    """M(q) from the ABA: its columns at rest without gravity are M^-1 e_i."""
    m = dataclasses.replace(model, gravity=0.0)
    kin = kinematics.forward_kinematics(m, q[None], np.zeros((1, m.nv)))
    Minv = np.stack([dynamics.aba(m, kin, e[None], np.zeros((1, m.nb, 6)), m.armature)[0]
                     for e in np.eye(m.nv)], axis=1)
    return np.linalg.inv(Minv)


def test_biped_armature_adds_to_the_joint_diagonal_of_the_inertia_matrix(model, tmp_path):
    """The original bipV2 has no armature (issue 10); a biped file's `armature` adds a 1 on
    every joint DOF's diagonal of M(q) times its value, and nothing on the root's six."""
    from gaits import toml_io
    assert model.armature.max() == 0.0
    path = tmp_path / "heavy.toml"
    toml_io.write(dataclasses.replace(load_biped("bipV2"), armature=0.01), path)
    heavy = build(toml_io.read_biped(path))
    q, _ = random_state(model, np.random.default_rng(3))
    extra = joint_space_inertia(heavy, q) - joint_space_inertia(model, q)
    expected = np.diag(np.r_[np.zeros(6), np.full(model.nv - 6, 0.01)])
    assert np.abs(extra - expected).max() < 1e-9


def kinetic_energy(model, state):
    kin = kinematics.forward_kinematics(model, state.q, state.qd)
    I = dynamics.spatial_inertias(model, kin)
    V = kin.V
    rotor = 0.5 * (model.armature * state.qd ** 2).sum(-1)
    return 0.5 * np.einsum("bni,bnij,bnj->b", V, I, V) + rotor


def test_energy_is_conserved_without_gravity_damping_or_contact():
    """From fWalk's start state (joint rates up to 7.6 rad/s), lifted clear of the ground.
    Semi-implicit Euler drifts O(h): with N(0,1) random rates on every DOF it reaches ~3e-3."""
    gait = load_gait("fWalk")
    model = dataclasses.replace(build(gait, limit_stiffness=0.0, limit_damping=0.0), gravity=0.0)
    state = from_gait_state(model, gait.controller.start)
    state.q[:, 1] += 2.0
    e0 = kinetic_energy(model, state)[0]
    worst = 0.0
    data = pipeline.init(model, Params(), state.q, state.qd)
    for _ in range(int(1.0 / model.dt)):
        data = pipeline.step(model, Params(), data)
        worst = max(worst, abs(kinetic_energy(model, data)[0] - e0) / e0)
    assert worst < 1e-3


def test_external_force_changes_momentum_by_its_wrench(model):
    """Newton–Euler: d/dt of the total spatial momentum at the origin equals [p x F; F]."""
    model = dataclasses.replace(model, gravity=0.0)
    state = reference_state(model)
    state.q[:, 1] += 3.0

    def momentum(q, qd):
        kin = kinematics.forward_kinematics(model, q, qd)
        return (dynamics.spatial_inertias(model, kin) @ kin.V[..., None])[..., 0].sum(1)[0]

    kin = kinematics.forward_kinematics(model, state.q, state.qd)
    foot = model.body_index("lFoot")
    local = np.array([[0.02, -0.03, -0.09]])
    p = kin.pos[0, foot] + local[0]                       # reference pose: body axes = world
    F = np.array([30.0, 100.0, -20.0])
    f = forces.point_forces(model, kin, np.array([foot]), local, F[None, None])
    qdd = dynamics.aba(model, kin, np.zeros((1, model.nv)), f, model.armature)
    h = 1e-6
    q1, qd1 = integrate(model, state.q, state.qd, qdd, h)
    rate = (momentum(q1, qd1) - momentum(state.q, state.qd)) / h
    assert np.allclose(rate, np.r_[np.cross(p, F), F], atol=1e-5)


def test_point_velocities_match_finite_differences(model):
    rng = np.random.default_rng(3)
    q, qd = random_state(model, rng)
    h = 1e-7
    k0 = kinematics.forward_kinematics(model, q[None], qd[None])
    q1, _ = integrate(model, q[None], qd[None], np.zeros((1, model.nv)), h)
    k1 = kinematics.forward_kinematics(model, q1, qd[None])
    assert np.allclose((k1.pos - k0.pos) / h, k0.vel, atol=1e-4)


def test_a_singular_root_inertia_fails_only_its_own_row():
    """A diverged biped can make its root solve singular: its row turns NaN (the rollout then
    fails it as diverged), the other rows keep the bits they have alone."""
    rng = np.random.default_rng(4)
    A = rng.normal(size=(3, 6, 6))
    A = A @ A.transpose(0, 2, 1) + np.eye(6)
    A[1] = 0.0
    b = rng.normal(size=(3, 6, 1))
    x = dynamics._solve(A, b)
    assert np.isnan(x[1]).all()
    for i in (0, 2):
        assert np.array_equal(x[i], np.linalg.solve(A[i:i + 1], b[i:i + 1])[0])
