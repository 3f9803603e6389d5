"""The push-off measure (optimize.bench.push_off): the ankle power of the muscles' generalized
forces, and subject01's from his inverse dynamics."""
import numpy as np

import simkit
from gaits.library import load_gait
from gaits.muscles import load_muscles
from optimize.bench import push_off
from simkit import kinematics
from simkit.muscle import crossing_arms, generalized_arms, muscle_paths


def _walk(duration=0.4):
    gait = load_gait("fWalk")
    model = simkit.build(gait, muscles=load_muscles("muscle-56-elastic-damping-2", gait.biped))
    rec = simkit.Record(groups=("q_qd", "muscle_forces"), rate_hz=400.0)
    tr = simkit.rollout(model, [gait.controller], duration, record=rec)[0].trajectory
    return model, *(tr[k].astype(float) for k in ("q", "qd", "muscle_force"))


def test_the_muscles_power_over_every_dof_is_minus_force_times_mtu_rate():
    """Virtual work: sum_v tau_v qd_v = sum_m F_m r_m . qd = -sum_m F_m dl_m/dt, with dl_m/dt
    the path's own rate (simkit.muscle.muscle_paths): the generalized arms the ankle power is
    built from are the paths' -dl/dq."""
    model, q, qd, force = _walk()
    mm = model.muscles
    kin = kinematics.forward_kinematics(model, q, qd)
    paths = muscle_paths(mm, kin)
    arms = generalized_arms(model, mm, kin, crossing_arms(mm, kin, paths))
    total = np.einsum("tmv,tm,tv->t", arms, force, qd)
    expected = -(force * paths.velocity).sum(1)
    np.testing.assert_allclose(total, expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())
    ankles = push_off.ankle_power(model, q, qd, force)
    assert ankles.shape == (len(q), 2) and np.abs(ankles).max() > 1.0      # W: the ankles work


def test_the_flexion_dof_is_the_one_the_plantarflexors_turn():
    model, q, qd, force = _walk(0.05)
    mm = model.muscles
    kin = kinematics.forward_kinematics(model, q[:1], qd[:1])
    arms = generalized_arms(model, mm, kin, crossing_arms(mm, kin, muscle_paths(mm, kin)))[0]
    for side in "lr":
        j = model.joint_names.index(f"{side}Ankle")
        dofs = [d for d in model.dof_index[j] if d >= 0]
        flex = push_off.flexion_dof(model, f"{side}Ankle")
        other = [d for d in dofs if d != flex][0]
        pf = mm.names.index(f"{side}Ankle_pf")
        assert abs(arms[pf, flex]) > 3 * abs(arms[pf, other]) > 0


def test_subject01_pushes_off_in_late_stance():
    """Winter 1991: the ankle generates its largest power at push-off, ~50-60 % of the cycle,
    after absorbing through mid-stance."""
    curve = push_off.subject01()
    peak = push_off.push_off(curve)
    assert 50 <= peak["peak_phase_pct"] <= 65 and 1.0 < peak["peak_w_per_kg"] < 5.0
    assert peak["min_w_per_kg"] < -0.3 and 20 <= peak["min_phase_pct"] < peak["peak_phase_pct"]
    assert np.isnan(curve[-1]) and np.isfinite(curve[:79]).all()     # the ID ends at 1.6 s
