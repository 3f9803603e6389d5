"""Muscle curves, activation and delays, path geometry (moment arm = -dl/dtheta), and the shipped
muscle sets' routes (report §4–5)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import simkit
from gaits.library import load_biped, load_gait
from gaits.muscles import MUSCLE_SETS, load_muscles
from gaits.schema import JointActuation, Muscle, MuscleSet, ViaPoint
from simkit import integrator, kinematics
from simkit.muscle import curves, crossing_arms, generalized_arms, muscle_paths
from simkit.muscle.stage import MuscleParams, MuscleState, activate, delayed

GAIT = load_gait("fWalk")


# ------------------------------------------------------------------ curves (report eq. 4-6)

def test_curve_landmarks():
    assert curves.active_force_length(1.0) == 1.0
    assert curves.force_velocity(0.0) == pytest.approx(1.0, abs=1e-15)
    assert curves.force_velocity(-curves.V_MAX) == 0.0
    assert curves.force_velocity(-2 * curves.V_MAX) == 0.0          # faster than vmax: no force
    assert curves.force_velocity(1e6) == pytest.approx(curves.F_LEN, rel=1e-4)
    assert curves.passive_force_length(1.0) == 0.0
    assert curves.passive_force_length(0.7) == 0.0
    # f_pl reaches 1 at the passive strain eps0 (l~ = 1 + eps0)
    assert curves.passive_force_length(1.0 + curves.EPS0) == pytest.approx(1.0)
    # continuity of f_v at 0, from both sides, and monotone increase
    eps = 1e-9
    assert curves.force_velocity(eps) - curves.force_velocity(-eps) == pytest.approx(0.0, abs=1e-8)
    v = np.linspace(-curves.V_MAX, 5 * curves.V_MAX, 2001)
    assert np.all(np.diff(curves.force_velocity(v)) > 0)
    # the Gaussian width: f_al(1 +- sqrt(gamma)) = 1/e
    assert curves.active_force_length(1 + np.sqrt(curves.GAMMA)) == pytest.approx(np.exp(-1))


# ------------------------------------------------------------------ activation and delay

def _tiny_model(delays=(0.0, 0.005, 0.02)):
    """Three knee muscles with the given delays; the other joints torque-driven."""
    muscles = tuple(Muscle(f"m{i}", (ViaPoint("lUpperleg", (0, -0.1, 0.05)),
                                     ViaPoint("lLowerleg", (0, 0.1, 0.05))), 1000, 0.1, 0.1, d)
                    for i, d in enumerate(delays))
    return simkit.build(GAIT, muscles=MuscleSet("t", muscles, (JointActuation("lKnee", "muscle"),)))


def test_activation_step_response_has_time_constant_1_over_ca():
    mm = _tiny_model().muscles
    a, h = np.zeros((1, mm.nm)), 0.0005
    n = int(round(0.01 / h))                       # one time constant, 1/c_a = 10 ms
    for _ in range(n):
        a = activate(mm, a, np.ones_like(a), h)
    exact_discrete = 1 - (1 - 100 * h) ** n        # eq. 10 is explicit Euler of da/dt = c_a (u - a)
    assert np.allclose(a, exact_discrete, rtol=1e-12)
    assert a[0, 0] == pytest.approx(1 - np.exp(-1), abs=0.01)


def test_delays_are_exact_to_the_step():
    mm = _tiny_model().muscles
    assert list(mm.delay_steps) == [0, 10, 40]
    state = MuscleState.initial(mm, 1)
    out = []
    for k in range(60):
        desired = np.full((1, mm.nm), float(k))     # the step index itself
        u, state = delayed(mm, state, desired)
        out.append(u[0].copy())
    out = np.array(out)
    for m, d in enumerate(mm.delay_steps):
        k = np.arange(60)
        assert np.array_equal(out[:, m], np.maximum(k - d, 0.0))   # before the start: a~(0)


def test_default_delays_by_attachment():
    m56 = simkit.build(GAIT, muscles=load_muscles("muscle-56", GAIT.biped)).muscles
    delay = dict(zip(m56.names, m56.delay_steps * 0.0005))
    assert delay["lAnkle_pf"] == pytest.approx(0.020)         # on the foot
    assert delay["lKnee_flex"] == pytest.approx(0.010)        # on the lower leg
    assert delay["lHip_ext"] == pytest.approx(0.005)
    assert delay["lToeJoint_ext"] == pytest.approx(0.020)


# ------------------------------------------------------------------ geometry

def _random_poses(model, n, rng, scale=0.6):
    """n poses with every DOF at a random fraction of its soft-limit range (q (n, nq))."""
    q = np.tile(model.q_ref, (n, 1))
    lo = np.where(np.isfinite(model.limit_lo), model.limit_lo, -1.0)
    hi = np.where(np.isfinite(model.limit_hi), model.limit_hi, 1.0)
    step = np.zeros((n, model.nv))
    for k in range(model.nj):
        for slot in range(3):
            v = model.dof_index[k, slot]
            if v >= 0:
                step[:, v] = scale * rng.uniform(lo[k, slot], hi[k, slot], n)
    step[:, :6] = rng.normal(0, 0.3, (n, 6))
    q, _ = integrator.integrate(model, q, step, np.zeros_like(step), 1.0)
    return q


def _lengths_and_arms(model, q):
    kin = kinematics.forward_kinematics(model, q, np.zeros((q.shape[0], model.nv)))
    mm = model.muscles
    paths = muscle_paths(mm, kin)
    return paths.length, generalized_arms(model, mm, kin, crossing_arms(mm, kin, paths))


@pytest.mark.parametrize("name", MUSCLE_SETS)
def test_moment_arm_is_minus_dl_dtheta(name):
    """Moment arm about every DOF = -dl_MTU/dq by central differences, 20 random poses."""
    model = simkit.build(GAIT, muscles=load_muscles(name, GAIT.biped))
    q = _random_poses(model, 20, np.random.default_rng(7))
    _, arms = _lengths_and_arms(model, q)
    eps = 1e-6
    fd = np.zeros_like(arms)
    for v in range(model.nv):
        d = np.zeros((q.shape[0], model.nv))
        d[:, v] = eps
        qp, _ = integrator.integrate(model, q, d, np.zeros_like(d), 1.0)
        qm, _ = integrator.integrate(model, q, -d, np.zeros_like(d), 1.0)
        fd[:, :, v] = -(_lengths_and_arms(model, qp)[0] - _lengths_and_arms(model, qm)[0]) / (2 * eps)
    scale = np.abs(arms).max(axis=2, keepdims=True)
    assert np.abs(arms - fd).max() / scale.min() < 1e-6
    assert np.abs(arms[:, :, :6]).max() < 1e-12          # internal forces move no root DOF


def test_muscle_56_arms_line_up_with_their_dofs_and_keep_their_sign():
    """At the reference pose each muscle's arm lies on one DOF; sweeping that DOF over its range
    (the design range of `simkit.muscle.design`) never flips the arm's sign."""
    from simkit.muscle.design import _design_range
    biped = load_biped("bipV2")
    model = simkit.build(GAIT, muscles=load_muscles("muscle-56", biped))
    _, arms = _lengths_and_arms(model, model.q_ref[None])
    own = np.abs(arms[0]).argmax(1)
    off = np.abs(arms[0]).copy()
    off[np.arange(len(own)), own] = 0
    assert off.max() < 1e-12
    covered = set(own.tolist())
    assert covered == set(range(6, model.nv))            # every one of the 28 DOFs, twice
    assert sorted(np.sign(arms[0, np.arange(56), own]).tolist()).count(1.0) == 28
    for i, v in enumerate(own):
        j, slot = np.argwhere(model.dof_index == v)[0]
        lo, hi = _design_range(biped.joint(model.joint_names[j]), slot)
        steps = np.zeros((41, model.nv))
        steps[:, v] = np.linspace(lo, hi, 41)
        q, _ = integrator.integrate(model, np.tile(model.q_ref, (41, 1)), steps, np.zeros_like(steps), 1.0)
        a = _lengths_and_arms(model, q)[1][:, i, v]
        assert np.all(np.sign(a) == np.sign(arms[0, i, v])), model.muscles.names[i]


def test_shipped_sets_equal_a_fresh_design(tmp_path, monkeypatch):
    """gaits/bipv2/muscles/*.toml are what `python -m simkit.muscle.design` writes."""
    from simkit.muscle import design
    monkeypatch.setattr(design, "OUT", tmp_path)
    design.main()
    for f in tmp_path.glob("*.toml"):
        assert f.read_text() == (design.Path(design.__file__).parents[2] / "gaits" / "bipv2"
                                 / "muscles" / f.name).read_text(), f.name


def test_shipped_h1922_sets_equal_a_fresh_design(tmp_path, monkeypatch):
    """gaits/bipv2/muscles/h1922*.toml are what `python -m simkit.h1922_design` writes; the
    sources it names hold: HAB, HAD, BFSH carry gait2392's summed Fmax (Delp et al. 1990), the
    eight muscles wang2012 has keep its numbers."""
    from simkit import h1922_design
    from simkit.muscle import design
    shipped = design.OUT
    monkeypatch.setattr(design, "OUT", tmp_path)
    h1922_design.main()
    assert sorted(f.name for f in tmp_path.glob("*.toml")) == [
        "h1922-2392-elastic.toml", "h1922-2392.toml", "h1922-elastic.toml", "h1922.toml"]
    for f in tmp_path.glob("*.toml"):
        assert f.read_text() == (shipped / f.name).read_text(), f.name
    h1922 = load_muscles("h1922", GAIT.biped)
    wang = load_muscles("wang2012", GAIT.biped)
    assert len(h1922.muscles) == 22
    for name, fmax in (("HAB", 819 + 573 + 653), ("HAD", 627 + 429 + 381 + 343 + 488), ("BFSH", 804)):
        assert h1922.muscle(f"l{name}").fmax == h1922.muscle(f"r{name}").fmax == fmax
    for m in wang.muscles:
        assert h1922.muscle(m.name) == m


def _knee_sweep(name, degrees):
    """(model, set, l_MTU (T, nm), knee DOF) with the left knee at `degrees` of flexion, the rest
    at the reference pose (hip and ankle at 0, as gait2392's arms were measured)."""
    mset = load_muscles(name, GAIT.biped)
    model = simkit.build(GAIT, muscles=mset, engine="numpy")
    v = model.dof_index[list(model.joint_names).index("lKnee"), 0]
    steps = np.zeros((len(degrees), model.nv))
    steps[:, v] = np.radians(degrees)
    q, _ = integrator.integrate(model, np.tile(model.q_ref, (len(degrees), 1)), steps,
                                np.zeros_like(steps), 1.0)
    return model, mset, _lengths_and_arms(model, q)[0], v


@pytest.mark.parametrize("name", ["h1922-2392", "h1922-2392-elastic"])
def test_h1922_2392_knee_arms_follow_gait2392(name):
    """The knee muscles' flexion moment arm, -dl_MTU/dtheta by central differences of simkit's
    path length, is within 30 % of gait2392's (OpenSim, Delp et al. 1990) at 0-90 deg; h1922's
    flexors were 3-7 x it from 40 deg."""
    from simkit.knee_routes import ANGLES_DEG, GAIT2392_KNEE_ARMS, KNEE_IN_SHANK, KNEE_IN_THIGH
    knee = GAIT.biped.joint("lKnee")                      # the 2D fit's knee is bipV2's
    assert (knee.parent_pos[1], knee.child_pos[1]) == (KNEE_IN_THIGH, KNEE_IN_SHANK)
    h = 1e-5
    for k, deg in enumerate(ANGLES_DEG):
        model, _, length, _ = _knee_sweep(name, np.degrees(np.radians(deg) + np.array([-h, h])))
        for muscle, (_, arms_cm) in GAIT2392_KNEE_ARMS.items():
            i = model.muscles.names.index(f"l{muscle}")
            arm = -(length[1, i] - length[0, i]) / (2 * h)
            assert arm * 100 / arms_cm[k] == pytest.approx(1.0, abs=0.3), (muscle, deg)
    model, _, length, _ = _knee_sweep("h1922", np.degrees(np.radians(40) + np.array([-h, h])))
    ham = -np.diff(length[:, model.muscles.names.index("lHAM")])[0] / (2 * h)
    assert ham * 100 > 3 * GAIT2392_KNEE_ARMS["HAM"][1][2]          # the routes this replaces


def test_h1922_2392_elastic_fibres_work_where_gait_needs_them():
    """The relaxed fibre (tendon at slack; l_f sin(alpha) = l_opt sin(alpha_opt)) of VAS is near
    l_opt with the knee flexed 0.1-0.3 rad (stance), and HAM's, GAS's stay on the working part
    of the force-length curve (>= 0.5 l_opt) to 70 deg; h1922-elastic's VAS sat at 0.51-0.67."""
    degrees = np.degrees([0.1, 0.2, 0.3])
    for name, lo, hi in (("h1922-2392-elastic", 0.85, 1.15), ("h1922-elastic", 0.5, 0.75)):
        model, mset, length, _ = _knee_sweep(name, degrees)
        m = mset.muscle("lVAS")
        width = m.l_opt * np.sin(np.radians(m.pennation_deg))
        fibre = np.hypot(width, length[:, model.muscles.names.index("lVAS")] - m.l_slack) / m.l_opt
        assert np.all((lo < fibre) & (fibre < hi)), (name, fibre)
    model, mset, length, _ = _knee_sweep("h1922-2392-elastic", np.linspace(0, 70, 15))
    for muscle in ("HAM", "GAS"):
        m = mset.muscle(f"l{muscle}")
        width = m.l_opt * np.sin(np.radians(m.pennation_deg))
        along = length[:, model.muscles.names.index(f"l{muscle}")] - m.l_slack
        assert np.hypot(width, along).min() / m.l_opt > 0.5, muscle


@pytest.mark.skipif(__import__("platform").machine() not in ("x86_64", "AMD64"),
                    reason="OPENBLAS_CORETYPE names x86-64 kernels")
@pytest.mark.parametrize("coretype", ["Sandybridge", "Prescott"])
def test_the_design_does_not_depend_on_the_cpus_blas_kernel(tmp_path, coretype):
    """A fresh design under another OpenBLAS kernel (as another CPU gets) writes the shipped
    files byte for byte: before, Prescott's kernel rounded the start state's dot products
    otherwise and the 10 s walk amplified that into 6 Fmax 10 N off."""
    import os
    import subprocess
    import sys
    from simkit.muscle import design
    code = ("import sys; from pathlib import Path; from simkit.muscle import design; "
            "design.OUT = Path(sys.argv[1]); design.main()")
    env = dict(os.environ, OPENBLAS_CORETYPE=coretype)
    subprocess.run([sys.executable, "-c", code, str(tmp_path)], check=True, env=env,
                   capture_output=True, cwd=design.Path(design.__file__).parents[2])
    shipped = design.Path(design.__file__).parents[2] / "gaits" / "bipv2" / "muscles"
    written = sorted(tmp_path.glob("*.toml"))
    assert len(written) == len(MUSCLE_SETS) - 4          # the h1922 sets: simkit.h1922_design
    for f in written:
        assert f.read_text() == (shipped / f.name).read_text(), f"{coretype}: {f.name}"


def test_the_designs_start_state_is_the_rollouts_to_rounding():
    from simkit.muscle.design import _start_state
    from simkit.state import from_gait_state
    model = simkit.build(GAIT)
    ours, theirs = _start_state(model, GAIT), from_gait_state(model, GAIT.controller.start)
    assert np.abs(ours.q - theirs.q).max() < 1e-15 and np.abs(ours.qd - theirs.qd).max() < 1e-15


def test_muscle_params_from_sets_follow_the_model_order():
    mset = load_muscles("elbow-pair", GAIT.biped)
    model = simkit.build(GAIT, muscles=mset)
    import dataclasses
    changed = dataclasses.replace(mset, muscles=tuple(reversed(
        [dataclasses.replace(m, fmax=m.fmax + i) for i, m in enumerate(mset.muscles)])))
    p = MuscleParams.of(model.muscles, [mset, changed])
    assert np.array_equal(p.fmax[0], model.muscles.fmax)
    assert np.array_equal(p.fmax[1], model.muscles.fmax + np.arange(4))


def _state_kin(model, rng, n=8):
    q = _random_poses(model, n, rng, scale=0.3)
    return kinematics.forward_kinematics(model, q, np.zeros((n, model.nv)))


def test_static_distribution_reproduces_the_demanded_dof_torques():
    """wang2012 (distribution = "static"): R F = tau_d with F >= 0 at nearly every DOF; the
    report's rule misses by far more (GLU and HAM both ask for the whole hip torque, biarticular
    muscles push the other joint around)."""
    from simkit.muscle.stage import desired_force, static_forces
    model = simkit.build(GAIT, muscles=load_muscles("wang2012", GAIT.biped))
    mm = model.muscles
    rng = np.random.default_rng(5)
    kin = _state_kin(model, rng)
    arms = crossing_arms(mm, kin, muscle_paths(mm, kin))
    torque = rng.normal(0, 50, (8, model.nj, 3))
    F = static_forces(mm, arms, torque, kin)
    assert F.min() >= 0 and F.max() > 100
    G = generalized_arms(model, mm, kin, arms)                            # (B, nm, nv)
    v = model.dof_index[mm.dof_joint, mm.dof_slot]
    produced = np.einsum("bm,bmv->bv", F, G)[:, v]
    S = kin.S[:, mm.dof_joint, :3, :].transpose(0, 1, 3, 2)[:, np.arange(len(v)), mm.dof_slot]
    demanded = (torque[:, mm.dof_joint] * S).sum(-1)
    close = np.abs(produced - demanded) <= 0.01 * np.abs(demanded) + 0.01
    assert close.mean() > 0.9                    # the active set is a heuristic, not exact NNLS
    report = dataclasses.replace(mm, static=False)
    over = np.einsum("bm,bmv->bv", np.maximum(desired_force(report, arms, torque), 0.0), G)[:, v]
    assert np.linalg.norm(produced - demanded) < 0.2 * np.linalg.norm(over - demanded)


@pytest.mark.parametrize("name", ["wang2012", "muscle-56"])
def test_muscle_step_of_a_batch_equals_single_rows_bit_for_bit(name):
    """Row b of a batch of 12 random states is its single run's, bit for bit: multi-segment
    muscles, the static distribution's active-set passes (they stop once no row changes its set)
    and the path products (BLAS sums a 2-D product's row in an order that depends on the rows)."""
    from simkit.muscle.stage import MuscleParams, MuscleState, muscle_step
    model = simkit.build(GAIT, muscles=load_muscles(name, GAIT.biped))
    mm = model.muscles
    rng = np.random.default_rng(7)
    q = _random_poses(model, 12, rng, scale=0.3)
    kin = kinematics.forward_kinematics(model, q, rng.normal(0, 1, (12, model.nv)))
    torque = rng.normal(0, 50, (12, model.nj, 3))

    def step(rows):
        B = len(rows)
        _, f, out = muscle_step(mm, MuscleParams.defaults(mm, B), MuscleState.initial(mm, B),
                                kin.take(rows), torque[rows], model.dt)
        return f, out.force, out.velocity
    batch = step(np.arange(12))
    for b in range(12):
        for single, rows in zip(step(np.array([b])), batch):
            assert np.array_equal(single[0], rows[b])


def test_static_distribution_equals_the_report_rule_for_aligned_pairs():
    """With one aligned pair per DOF (muscle-56 at the reference pose) the minimum-norm forces
    are the report's F~ = r . tau~ / |r|^2 (clamped at 0)."""
    from simkit.muscle.stage import desired_force, static_forces
    model = simkit.build(GAIT, muscles=load_muscles("muscle-56", GAIT.biped))
    mm = model.muscles
    kin = kinematics.forward_kinematics(model, np.tile(model.q_ref, (4, 1)), np.zeros((4, model.nv)))
    arms = crossing_arms(mm, kin, muscle_paths(mm, kin))
    torque = np.random.default_rng(1).normal(0, 30, (4, model.nj, 3))
    report = np.maximum(desired_force(mm, arms, torque), 0.0)
    # up to the regularization STATIC_EPS = 1e-8 m^2 against |r|^2 >= 2.7e-5 m^2 (the shoulders'
    # ab/adductors, designed around the hanging arm, at the T-pose)
    assert np.allclose(static_forces(mm, arms, torque, kin), report, rtol=1e-3, atol=1e-6)


def test_a_derived_set_takes_every_setting_it_gives(tmp_path):
    """`extends`: the derived file's own joint_damping, distribution, tendon... replace the base's."""
    from gaits.muscles import load_muscles
    path = tmp_path / "soft.toml"
    path.write_text('format = "musclegait-muscles/1"\nextends = "muscle-56"\nname = "soft"\n'
                    'joint_damping = 3.0\ndistribution = "static"\ntendon = "rigid"\n')
    base, soft = load_muscles("muscle-56", GAIT.biped), load_muscles(path, GAIT.biped)
    assert (soft.name, soft.joint_damping, soft.distribution, soft.tendon) == ("soft", 3.0, "static", "rigid")
    assert soft.muscles == base.muscles and base.joint_damping == 10.0
