"""Muscles in motion: the report's §7.1 identity, raw-activation elbow (fig. 9), muscle forces are
internal, batch invariance, and running every shipped set (issue 8 §4–5)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import simkit
from gaits.errors import MusclegaitError
from gaits.library import load_gait
from gaits.muscles import MUSCLE_SETS, load_muscles
from gaits.schema import JointActuation, Muscle, MuscleSet, ViaPoint
from simkit import dynamics, kinematics, pipeline
from simkit.params import Params
from simkit.integrator import integrate
from simkit.muscle import muscle_paths, path_wrenches
from simkit.muscle.stage import MuscleParams, fibre, hill_force
from simkit.state import reference_state

GAIT = load_gait("fWalk")


def _elbow_angles(model, seconds=2.0):
    res = simkit.rollout(model, [GAIT.controller], seconds,
                         record=simkit.Record(groups=("q_qd",), rate_hz=200))[0]
    k = [model.joint_index("lElbow"), model.joint_index("rElbow")]
    return res.trajectory["q"][:, [model.q_index[j].start for j in k]]


def test_aligned_elbow_pair_with_direct_forces_equals_torque_actuation():
    """Report §7.1: arms aligned with the hinge, desired forces applied directly: the elbows move
    as with torques (to 1e-8 over 2 s of walking: the two differ by rounding alone, < 1e-10 up to
    1.75 s, which the gait then amplifies — equivalent orderings of the path arithmetic end at
    0.6–4e-9)."""
    torque = _elbow_angles(simkit.build(GAIT))
    muscle = _elbow_angles(simkit.build(GAIT, muscles=load_muscles("elbow-pair", GAIT.biped),
                                        muscle_options={"direct": True}))
    assert np.abs(torque).max() > 0.05                   # the elbows do move
    assert np.abs(muscle - torque).max() < 1e-8


def _free_flight(model):
    """A model with no gravity, the biped 3 m up: no contact, nothing but the muscles acts."""
    model = dataclasses.replace(model, gravity=0.0)
    state = reference_state(model)
    state.q[:, 1] += 3.0
    return model, state


def _muscle_step(model, data, activation):
    """One step with the muscles' activation given (no controller): their Hill forces along the
    paths, then the physics."""
    data = kinematics.stage(model, data)
    mm = model.muscles
    params = MuscleParams.defaults(mm, data.B)
    paths = muscle_paths(mm, data.kin)
    l_ce, v_ce = fibre(mm, params, paths.length, paths.velocity)
    data.f_muscle = path_wrenches(mm, paths, hill_force(params, activation, l_ce, v_ce))
    return pipeline.advance(model, Params(), data)


def test_elbow_driven_by_raw_linear_activation_folds_and_unfolds():
    """Report §7 fig. 9: biceps and triceps heads fed linear activations with different offsets
    (biceps rising while triceps fall, then the reverse) fold the elbow and unfold it again."""
    model = simkit.build(GAIT, muscles=load_muscles("elbow-6", GAIT.biped))
    model, state = _free_flight(model)
    data = pipeline.init(model, Params(), state.q, state.qd)
    biceps = np.array(["biceps" in n for n in model.muscles.names])
    elbow = model.q_index[model.joint_index("rElbow")].start
    angles = []
    n = int(1.2 / model.dt)
    for i in range(n):
        ramp = min(i / (0.4 / model.dt), 1.0) if i < n // 2 else max(1.0 - (i - n // 2) / (0.4 / model.dt), 0.0)
        a = np.where(biceps, 0.05 + 0.25 * ramp, 0.3 - 0.25 * ramp)[None]
        data = _muscle_step(model, data, a)
        angles.append(data.q[0, elbow])
    angles = np.array(angles)
    folded = angles.min()
    assert folded < -1.0                                  # folds (flexion is negative)
    assert angles[-1] > folded + 0.8                      # and unfolds again
    assert np.argmin(angles) in range(n // 3, 5 * n // 6)


def test_muscle_forces_are_internal():
    """In free flight the muscles (all 56, strongly active, random pose and rates) change no total
    momentum: their wrenches sum to zero, and the momentum rate is that of the passive biped."""
    model = simkit.build(GAIT, muscles=load_muscles("muscle-56", GAIT.biped))
    model, state = _free_flight(model)
    rng = np.random.default_rng(2)
    state.qd[:] = rng.normal(0, 0.5, state.qd.shape)
    kin = kinematics.forward_kinematics(model, state.q, state.qd)
    mm = model.muscles
    params = MuscleParams.defaults(mm, 1)
    paths = muscle_paths(mm, kin)
    tension = hill_force(params, rng.uniform(0.2, 1.0, (1, mm.nm)), *fibre(mm, params, paths.length, paths.velocity))
    f = path_wrenches(mm, paths, tension)
    assert tension.min() > 10.0 and np.abs(f).max() > 100.0
    assert np.abs(f.sum(1)).max() < 1e-9 * np.abs(f).max()

    def momentum(q, qd):
        k = kinematics.forward_kinematics(model, q, qd)
        return (dynamics.spatial_inertias(model, k) @ k.V[..., None])[..., 0].sum(1)[0]

    h = 1e-6
    rates = []
    for f_ext in (np.zeros_like(f), f):
        qdd = dynamics.aba(model, kin, np.zeros((1, model.nv)), f_ext, model.armature)
        q1, qd1 = integrate(model, state.q, state.qd, qdd, h)
        rates.append((momentum(q1, qd1) - momentum(state.q, state.qd)) / h)
    assert np.abs(rates[1] - rates[0]).max() < 1e-4 * np.abs(f).max()


def test_batch_with_muscles_equals_single_runs_bit_for_bit():
    mset = load_muscles("muscle-56", GAIT.biped)
    model = simkit.build(GAIT, muscles=mset, muscle_options={"delay_scale": 0.0})
    sets = [dataclasses.replace(mset, muscles=tuple(dataclasses.replace(m, fmax=m.fmax * f)
                                                    for m in mset.muscles)) for f in (1.0, 1.3, 0.7)]
    rec = simkit.Record(groups=("q_qd", "activations", "muscle_forces"), rate_hz=100)
    batch = simkit.rollout(model, [GAIT.controller] * 3, 0.5, record=rec, muscles=sets)
    for b, mset_b in enumerate(sets):
        single = simkit.rollout(model, [GAIT.controller], 0.5, record=rec, muscles=[mset_b])[0]
        for name, values in single.trajectory.items():
            assert np.array_equal(values, batch[b].trajectory[name]), (b, name)
    assert not np.array_equal(batch[0].trajectory["q"], batch[1].trajectory["q"])


@pytest.mark.parametrize("name", MUSCLE_SETS)
def test_every_shipped_set_runs(name):
    """simulate fWalk --actuation SET runs and reports how long it survived and why it stopped."""
    from optimize.simulation import simulate
    out = simulate("fWalk", duration=0.3, actuation=name,      # elastic tendons: NumPy only, for now
                   engine="numpy" if "elastic" in name else None)
    assert out["actuation"] == name and out["simulated"] > 0.05
    assert out["survived"] or out["failure"] in ("com_drop", "heading", "diverged")


def test_bad_muscle_sets_are_one_clear_error(tmp_path):
    def build(**kw):
        m = dict(name="m", via=(ViaPoint("lUpperleg", (0, 0, 0.05)), ViaPoint("lLowerleg", (0, 0.1, 0.05))),
                 fmax=100.0, l_opt=0.1, l_slack=0.1)
        m.update(kw)
        return simkit.build(GAIT, muscles=MuscleSet("s", (Muscle(**m),), (JointActuation("lKnee", "muscle"),)))

    with pytest.raises(MusclegaitError, match="no body 'lWing'"):
        build(via=(ViaPoint("lWing", (0, 0, 0)), ViaPoint("lLowerleg", (0, 0, 0))))
    with pytest.raises(MusclegaitError, match="crosses no muscle-driven joint"):
        build(via=(ViaPoint("lLowerleg", (0, 0, 0.05)), ViaPoint("lFoot", (0, 0, 0.05))))
    with pytest.raises(MusclegaitError, match="no muscle acts on its DOF"):
        simkit.build(GAIT, muscles=MuscleSet("s", (Muscle("m", (ViaPoint("pelvis", (0.1, 0, 0.05)),
                                                                ViaPoint("lUpperleg", (0, 0.1, 0.05))), 100, 0.1, 0.1),),
                                             (JointActuation("lHip", "muscle"),)))
    f = tmp_path / "bad.toml"
    f.write_text('format = "musclegait-muscles/1"\nname = "x"\n[[muscles]]\nname = "a"\nfmax = -1.0\n'
                 'l_opt = 0.1\nl_slack = 0.1\nvia = [{body = "pelvis", pos = [0, 0, 0]}, '
                 '{body = "lUpperleg", pos = [0, 0, 0]}]\n')
    with pytest.raises(MusclegaitError, match="bad.toml: muscles\\[0\\].fmax: muscle 'a': must be > 0"):
        load_muscles(f, GAIT.biped)
    f.write_text(f.read_text().replace("fmax = -1.0", "fmax = 1.0").replace(
        ', {body = "lUpperleg", pos = [0, 0, 0]}', ""))
    with pytest.raises(MusclegaitError, match="needs at least 2 via points"):
        load_muscles(f, GAIT.biped)
