"""Per-biped conditions (simkit.conditions): ground planes and friction, phase-triggered pushes,
turns, start-state noise; a batch of mixed conditions equals its single runs bit for bit."""
import numpy as np
import pytest

import simkit
from gaits.library import load_gait
from simkit import Conditions, Params, Push, contact, kinematics, pipeline
from simkit.conditions import realize
from simkit.contact import Ground
from simkit.forces import Pushes, cycle_phase
from simkit.state import from_gait_state

from test_simkit_contact import spring_model, standing_pose


@pytest.fixture(scope="module")
def fwalk():
    gait = load_gait("fWalk")
    return gait, simkit.build(gait)


def random_states(model, gait, B=16, seed=0):
    rng = np.random.default_rng(seed)
    s = from_gait_state(model, gait.controller.start, B=B)
    q = s.q.copy()
    q[:, 1] -= rng.uniform(0.0, 0.03, B)                       # feet into the ground
    return q, s.qd + rng.normal(0.0, 0.5, s.qd.shape)


def flat(B, model):
    mu = model.contact["mu_static"]
    return Ground.tilted(np.zeros(B), np.zeros(B), np.zeros((B, 3)), np.full(B, mu), np.full(B, mu))


def test_a_flat_ground_plane_gives_the_default_contact_forces(fwalk):
    gait, model = fwalk
    q, qd = random_states(model, gait)
    kin = kinematics.forward_kinematics(model, q, qd)
    default = contact.contact_forces(model, kin)
    plane = contact.contact_forces(model, kin, flat(len(q), model))
    for a, b in zip(default, plane):
        assert np.array_equal(a, b)
    assert np.abs(default[1][..., 1]).max() > 100.0             # the states do touch the ground
    touch = contact.ground_touch(model, kin)
    assert np.array_equal(contact.ground_touch(model, kin, flat(len(q), model)), touch) and touch.any()


def test_contact_on_a_tilted_plane_is_the_flat_contact_turned(fwalk):
    """Turn the states and the ground together about a point of the ground: the foot forces and
    centres of pressure turn with them (the law sees only the bodies relative to the plane)."""
    gait, model = fwalk
    B = 16
    q, qd = random_states(model, gait, B)
    rng = np.random.default_rng(1)
    slope, direction = rng.uniform(-0.5, 0.5, B), rng.uniform(-np.pi, np.pi, B)
    pivot = np.column_stack((q[:, 0], np.zeros(B), q[:, 2]))
    mu = model.contact["mu_static"]
    ground = Ground.tilted(slope, direction, pivot, np.full(B, mu), np.full(B, mu))
    from simkit.conditions import _onto
    qt, qdt = _onto(ground, q, qd)
    _, foot, cop = contact.contact_forces(model, kinematics.forward_kinematics(model, q, qd))
    _, foot_t, cop_t = contact.contact_forces(model, kinematics.forward_kinematics(model, qt, qdt), ground)
    R = ground.rotation
    assert np.allclose(foot_t, np.einsum("bij,bfj->bfi", R, foot), atol=1e-7 * np.abs(foot).max())
    loaded = foot[..., 1] > 1.0
    turned = pivot[:, None] + np.einsum("bij,bfj->bfi", R, cop - pivot[:, None])
    assert np.allclose(cop_t[loaded], turned[loaded], atol=1e-9)
    assert np.allclose(ground.height(cop_t)[loaded], 0.0, atol=1e-12)


def test_standing_on_a_slope_friction_holds_or_the_biped_slides():
    """The spring-held biped put on a 2° slope falling away ahead of it: with μ = 0.8 the ground
    holds its weight (the total ground force is about m g, vertical); with μ = 0.02 it slides
    downhill."""
    model = spring_model()
    state = standing_pose(model)
    conds = [Conditions(slope=np.radians(-2.0), friction=0.8), Conditions(slope=np.radians(-2.0), friction=0.02)]
    start, fields, _ = realize(model, conds, simkit.State(q=np.repeat(state.q, 2, 0), qd=np.repeat(state.qd, 2, 0)))
    params = Params(**fields)
    data = pipeline.init(model, params, start.q, start.qd)
    total = []
    for _ in range(int(1.5 / model.dt)):
        data = pipeline.step(model, params, data)
        total.append(data.foot_force.sum(1))
    total = np.array(total)[-400:].mean(0)                       # the last 0.2 s
    weight = model.total_mass * model.gravity
    assert abs(total[0, 1] - weight) < 0.01 * weight and np.abs(total[0, [0, 2]]).max() < 0.03 * weight
    slid = data.q[:, :3] - start.q[:, :3]
    assert np.abs(slid[0]).max() < 0.01                          # held
    assert slid[1, 2] > 0.1 and abs(slid[1, 0]) < 0.01           # down the slope, toward +z


def test_the_start_is_placed_on_the_slope_as_it_stood_on_flat_ground(fwalk):
    gait, model = fwalk
    s = from_gait_state(model, gait.controller.start)
    start, fields, _ = realize(model, [Conditions(slope=np.radians(3.0), slope_direction=0.4)], s)
    ground = fields["ground"]
    b = model.sphere_body
    def sphere_centres(q, qd):
        kin = kinematics.forward_kinematics(model, q, qd)
        return kin.pos[:, b] + (kin.R[:, b] @ model.sphere_pos[..., None])[..., 0]
    assert np.allclose(ground.height(sphere_centres(start.q, start.qd)), sphere_centres(s.q, s.qd)[..., 1], atol=1e-12)
    heading = simkit.spatial.heading_angle(s.q[0, 3:7])
    assert np.isclose(ground.heading(start.q[:, 3:7])[0], heading, atol=1e-12)   # on the plane


def test_start_noise_is_seeded_and_moves_joints_not_the_root(fwalk):
    gait, model = fwalk
    s = from_gait_state(model, gait.controller.start, B=3)
    conds = [Conditions(noise=(0.02, 0.1, 7)), Conditions(noise=(0.02, 0.1, 7)), Conditions(noise=(0.02, 0.1, 8))]
    start, _, _ = realize(model, conds, s)
    assert np.array_equal(start.q[0], start.q[1]) and not np.array_equal(start.q[0], start.q[2])
    # the root's orientation and horizontal position kept; its height only ever raised (so no
    # foot starts below the unnoised lowest point: the next test)
    assert np.array_equal(start.q[:, 3:7], s.q[:, 3:7]) and np.array_equal(start.q[:, [0, 2]], s.q[:, [0, 2]])
    assert (start.q[:, 1] >= s.q[:, 1]).all()
    dqd = start.qd[0] - s.qd[0]
    assert 0.05 < dqd.std() < 0.2                                           # about qd_std
    assert np.abs(start.q[0, 7:] - s.q[0, 7:]).max() > 0.005


def run_steps(model, params, q, qd, seconds):
    """Pipeline steps from (q, qd): times, gait-cycle phases, pushes active (B,) per step."""
    data = pipeline.init(model, params, q, qd)
    log = []
    for _ in range(int(round(seconds / model.dt))):
        data = pipeline.forward(model, params, data)
        phase, t = cycle_phase(data.control), data.t
        data = pipeline.advance(model, params, data)
        log.append((t, phase, data.f_applied is not None and np.abs(data.f_applied).sum() > 0))
    return log


def test_a_phase_push_starts_where_the_gait_cycle_passes_its_phase(fwalk):
    gait, model = fwalk
    params = simkit.make_params(model, [gait.controller])
    push = Push("torso", (5.0, 0.0, 0.0), start=0.4, duration=0.05, phase=0.7)
    params = Params(control=params.control, pushes=Pushes.of(model, [push], 1), control_spec=params.control_spec)
    s = from_gait_state(model, gait.controller.start)
    log = run_steps(model, params, s.q, s.qd, 1.6)
    t = np.array([x[0] for x in log])
    phase = np.array([x[1][0] for x in log])
    on = np.array([x[2] for x in log])
    first = int(np.argmax(on))
    # oracle: the first step at or after `start` whose phase passed 0.7 since the step before
    passed = (phase[:-1] < 0.7) & (phase[1:] >= 0.7)
    expected = 1 + int(np.argmax(passed & (t[1:] >= 0.4)))
    assert first == expected and t[first] >= 0.4
    # 0.05 s once (100 steps; 101 when t's accumulated steps fall short of start + 0.05)
    assert on[first:first + 100].all() and on.sum() in (100, 101) and not on[first + 101:].any()


def test_a_batch_of_mixed_conditions_equals_its_single_runs_bit_for_bit(fwalk):
    gait, model = fwalk
    conds = [Conditions(),
             Conditions(slope=np.radians(2.5), slope_direction=0.3, friction=0.6),
             Conditions(pushes=(Push("torso", (120.0, 0.0, 0.0), 0.1, 0.1, phase=0.3),
                                Push("pelvis", (0.0, 0.0, -60.0), 0.3, 0.1))),
             Conditions(heading=0.1, turn=(0.3, -0.2)),
             Conditions(noise=(0.01, 0.05, 3), friction=0.5)]
    rec = simkit.Record(groups=("q_qd", "contact"), rate_hz=100)
    seen = {}

    class Desired:                     # a monitor that keeps each row's desired heading
        name = "never"
        def __call__(self, model, obs):
            for r, h in zip(obs.rows, obs.desired_heading):
                seen.setdefault(int(r), []).append((obs.t, float(h)))
            return np.zeros(len(obs.rows), bool)

    many = simkit.rollout(model, [gait.controller] * len(conds), 0.6, record=rec, conditions=conds,
                          monitors=[Desired()])
    turn = np.array(seen[3])
    assert np.all(turn[turn[:, 0] < 0.3, 1] == 0.1) and np.all(turn[turn[:, 0] >= 0.3, 1] == -0.2)
    for i, c in enumerate(conds):
        one = simkit.rollout(model, [gait.controller], 0.6, record=rec, conditions=[c])[0]
        for k in one.trajectory:
            assert np.array_equal(many[i].trajectory[k], one.trajectory[k]), (i, k)
    nominal = simkit.rollout(model, [gait.controller], 0.6, record=rec)[0]
    assert np.array_equal(nominal.trajectory["q"], many[0].trajectory["q"])
    for i in range(1, len(conds)):
        assert not np.array_equal(nominal.trajectory["q"], many[i].trajectory["q"])


def test_start_state_noise_never_sinks_a_foot_into_the_ground(fwalk):
    """0.02 rad of joint noise moved a foot up to 1.2 cm into the ground (seeds 3 and 15: the
    contact force diverged within one 5 ms observation); the noised state is lifted to the
    unnoised one's lowest contact point, and every seed starts walking."""
    from optimize.failures import FAILURES, make_monitors
    from simkit.conditions import Conditions, _lowest, realize
    gait, model = fwalk
    start = simkit.state.from_gait_state(model, gait.controller.start)
    conditions = [Conditions(noise=(0.02, 0.0, seed)) for seed in range(1, 25)]
    noised, _, _ = realize(model, conditions, simkit.types.State(np.repeat(start.q, 24, 0),
                                                                 np.repeat(start.qd, 24, 0)))
    low = _lowest(model, start.q[0])
    assert all(_lowest(model, q) >= low - 1e-12 for q in noised.q)
    results = simkit.rollout(model, [gait.controller] * 24, 0.3, conditions=conditions,
                             monitors=make_monitors({"com_drop": {"ratio": 0.9}, "diverged":
                                                     FAILURES["diverged"].settings}, model))
    assert [r.failure for r in results] == [""] * 24
