"""The compiled ABA (simkit.dynamics_kernel) against the NumPy ABA and Pinocchio."""
import numpy as np
import pytest

from gaits.library import load_biped, load_gait
from simkit.compiled import cache as compiled_cache
from simkit import dynamics, kinematics, pipeline
from simkit.build import build
from simkit import dynamics_kernel as caba
from simkit.kinematics_kernel import kin_from_numpy
from simkit.params import make_params
from simkit.state import from_gait_state

from oracles import random_state  # tests/oracles.py

compiled_cache.enable()          # these tests call the kernels directly (not through the engine)


@pytest.fixture(scope="module")
def model():
    return build(load_biped("bipV2"))


@pytest.fixture(scope="module")
def heavy():
    """Armature and damping: the default diagonal (armature + h damping) differs from both."""
    return build(load_biped("bipV2"), armature=0.01, damping=2.0)


def random_batch(model, B, seed):
    rng = np.random.default_rng(seed)
    states = [random_state(model, rng) for _ in range(B)]
    q = np.array([s[0] for s in states])
    qd = np.array([s[1] for s in states])
    return q, qd, rng.normal(size=(B, model.nv)) * 10.0, rng.normal(size=(B, model.nb, 6)) * 20.0


def compiled(model, kin, tau, f_ext, T=None):
    """Biped by biped through `aba` (kin_from_numpy), (B, nv)."""
    T = caba.aba_tables(model) if T is None else T
    W = caba.make_aba_work(model)
    B = tau.shape[0]
    zero = np.zeros((B, 3))
    out = np.full((B, model.nv), -1.0)
    for b in range(B):
        caba.aba(T, kin_from_numpy(kin, zero, zero, b), tau[b], f_ext[b], W, out[b])
    return out


def assert_close(out, ref):
    scale = np.abs(ref).max(axis=1, keepdims=True)
    assert np.all(np.abs(out - ref) <= 1e-12 * np.abs(ref) + 1e-11 * scale)


@pytest.mark.parametrize("which", ["model", "heavy"])
def test_matches_numpy_aba_on_random_states(which, request):
    model = request.getfixturevalue(which)
    q, qd, tau, f = random_batch(model, 40, seed=0)
    kin = kinematics.forward_kinematics(model, q, qd)
    ref = dynamics.aba(model, kin, tau, f)
    assert_close(compiled(model, kin, tau, f), ref)


def test_given_armature_replaces_the_implicit_diagonal(heavy):
    q, qd, tau, f = random_batch(heavy, 20, seed=1)
    kin = kinematics.forward_kinematics(heavy, q, qd)
    for arm in (heavy.armature, np.linspace(0.0, 0.05, heavy.nv)):
        ref = dynamics.aba(heavy, kin, tau, f, arm)
        assert_close(compiled(heavy, kin, tau, f, caba.aba_tables(heavy, armature=arm)), ref)
    # per-DOF values on a ball joint: it takes the padded path, not the shift to its anchor
    kinds = caba.aba_tables(heavy, armature=np.linspace(0.0, 0.05, heavy.nv)).kind
    assert (kinds[heavy.ball_joint] == caba.PADDED).all()
    kinds = caba.aba_tables(heavy).kind
    assert (kinds[heavy.ball_joint] == caba.SHIFTED_BALL).all()
    assert (kinds[heavy.hinge_joint] == caba.SINGLE).all() and (kinds[heavy.univ_joint] == caba.PADDED).all()


def test_padded_path_of_every_joint_agrees(heavy):
    """Every joint on its three padded slots (the NumPy sweep's step) gives the same qdd."""
    q, qd, tau, f = random_batch(heavy, 20, seed=2)
    kin = kinematics.forward_kinematics(heavy, q, qd)
    T = caba.aba_tables(heavy)
    T = T._replace(kind=np.full_like(T.kind, caba.PADDED))
    assert_close(compiled(heavy, kin, tau, f, T), dynamics.aba(heavy, kin, tau, f))


def test_batch_rows_equal_single_calls(model):
    q, qd, tau, f = random_batch(model, 7, seed=3)
    kin = kinematics.forward_kinematics(model, q, qd)
    T, W = caba.aba_tables(model), caba.make_aba_work(model)
    out = np.zeros((7, model.nv))
    caba.aba_batch(T, caba.kin_batch_from_numpy(kin), tau, f, W, out)
    assert np.array_equal(out, compiled(model, kin, tau, f, T))
    assert_close(out, dynamics.aba(model, kin, tau, f))


def test_matches_numpy_aba_on_walking_states():
    """fWalk's pipeline: the forces of each step (contact, control, passive) and its qdd."""
    gait = load_gait("fWalk")
    model = build(gait, damping=0.5)
    params = make_params(model, [gait.controller] * 2)
    s = from_gait_state(model, gait.controller.start, B=2)
    s.qd[1] += np.random.default_rng(4).normal(0.0, 0.3, model.nv)
    data = pipeline.init(model, params, s.q, s.qd)
    T, W = caba.aba_tables(model), caba.make_aba_work(model)
    worst = 0.0
    for i in range(300):
        data = pipeline.step(model, params, data)
        if i % 20:
            continue
        tau = dynamics._sum(data.qfrc_passive, data.qfrc_control, data.qfrc_spring)
        f = dynamics._sum(data.f_contact, data.f_applied, data.f_muscle)
        out = np.zeros((2, model.nv))
        caba.aba_batch(T, caba.kin_batch_from_numpy(data.kin), np.ascontiguousarray(tau),
                       np.ascontiguousarray(f), W, out)
        assert_close(out, data.qdd)
        worst = max(worst, np.abs(f).max())
    assert worst > 10.0                   # the feet touched the ground


def test_matches_pinocchio_on_random_states(model):
    pin = pytest.importorskip("pinocchio", reason="Pinocchio (pin) is the dynamics oracle")
    import oracles  # noqa: E402  (tests/oracles.py)
    rng = np.random.default_rng(0)
    pm = oracles.pinocchio_model(model)
    pdata = pm.createData()
    T, W = caba.aba_tables(model, armature=model.armature), caba.make_aba_work(model)
    zero = np.zeros((1, 3))
    worst = 0.0
    for _ in range(25):
        q, qd = random_state(model, rng)
        tau = rng.normal(size=model.nv) * 10.0
        kin = kinematics.forward_kinematics(model, q[None], qd[None])
        qdd = np.zeros(model.nv)
        caba.aba(T, kin_from_numpy(kin, zero, zero, 0), tau, np.zeros((model.nb, 6)), W, qdd)
        qp, vp, tp = oracles.to_pinocchio(model, q, qd, tau)
        ref = oracles.from_pinocchio_acc(model, q, qd, pin.aba(pm, pdata, qp, vp, tp))
        worst = max(worst, np.abs(qdd - ref).max())
    assert worst <= 1e-8


def test_a_non_finite_state_gives_a_nan_row_only(model):
    q, qd, tau, f = random_batch(model, 3, seed=5)
    q[1, 8] = np.nan
    qd[2, 20] = np.inf
    with np.errstate(invalid="ignore"):
        kin = kinematics.forward_kinematics(model, q, qd)
    out = np.zeros((3, model.nv))
    caba.aba_batch(caba.aba_tables(model), caba.kin_batch_from_numpy(kin), tau, f,
                   caba.make_aba_work(model), out)
    assert np.isnan(out[1]).all() and np.isnan(out[2]).all()
    with np.errstate(invalid="ignore"):
        assert_close(out[:1], dynamics.aba(model, kin.take(slice(0, 1)), tau[:1], f[:1]))


def test_a_singular_root_matrix_gives_nan():
    rng = np.random.default_rng(6)
    A = rng.normal(size=(6, 6))
    A = A @ A.T + np.eye(6)
    b = rng.normal(size=6)
    x = b.copy()
    caba.solve6(A.copy(), x)
    assert np.allclose(A @ x, b, rtol=0, atol=1e-12)
    for bad in (np.zeros((6, 6)), np.diag([1.0, 1.0, 0.0, 1.0, 1.0, 1.0])):
        x = b.copy()
        caba.solve6(bad, x)
        assert np.isnan(x).all()
