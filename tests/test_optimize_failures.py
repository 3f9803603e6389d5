"""Failure monitors and objective terms on hand-made Observations of bipV2; fitness; scoring."""
from types import SimpleNamespace

import numpy as np
import pytest

from gaits.library import load_biped
from simkit import build
from optimize.failures import FAILURES, REQUIRED_FAILURES, _segment_distance, make_monitors
from optimize.objectives import OBJECTIVES, Accumulator, fitness
from optimize.worker import RolloutSpec, score


@pytest.fixture(scope="module")
def model():
    return build(load_biped("bipV2"))


def standing(model, n=3):
    """n bipeds in bipV2's reference pose at rest (identity rotations), as an Observation."""
    biped, names = model.biped, list(model.body_names)
    pos = {biped.root: np.array(biped.root_position)}
    for j in biped.joints:
        pos[j.child] = pos[j.parent] + np.array(j.parent_pos) - np.array(j.child_pos)
    nb, nj = len(names), len(biped.joints)
    body_pos = np.array([pos[b] for b in names])
    quat = np.tile([1.0, 0, 0, 0], (n, nj, 1))
    com, heading = np.tile([0.0, 1.11, 0.0], (n, 1)), np.zeros(n)
    weight = float(model.body_mass.sum()) * model.gravity          # on both feet
    return SimpleNamespace(     # on flat ground: com_height is com's y, ground_heading heading
        t=0.0, rows=np.arange(n), alive=np.ones(n, bool), com=com, com_height=com[:, 1],
        com_vel=np.tile([0.0, 0.0, 1.0], (n, 1)), body_pos=np.tile(body_pos, (n, 1, 1)),
        body_quat=np.tile([1.0, 0, 0, 0], (n, nb, 1)), body_vel=np.zeros((n, nb, 3)),
        body_omega=np.zeros((n, nb, 3)), heading=heading, ground_heading=heading,
        desired_heading=np.zeros(n),
        q=np.tile(model.q_ref, (n, 1)), qd=np.zeros((n, model.nv)), torque=np.ones((n, nj, 3)),
        joint_quat=quat, targets=quat.copy(), body_contact=np.zeros((n, nb), bool),
        foot_force=np.tile([[0.0, weight / 2, 0.0]] * 2, (n, 1, 1)), stance=np.zeros(n, np.int64),
        phase=np.zeros(n))


def test_every_failure_with_its_defaults_passes_a_standing_biped(model):
    monitors = make_monitors({name: dict(cls.settings) for name, cls in FAILURES.items()}, model)
    for monitor in monitors:
        failed = monitor(model, standing(model))
        assert failed.shape == (3,) and not failed.any(), monitor.name
    assert set(REQUIRED_FAILURES) <= set(FAILURES)


def test_com_drop_against_each_rows_start_height(model):
    mon = FAILURES["com_drop"](model, ratio=0.9)
    obs = standing(model)
    obs.com[:, 1] = [1.0, 1.2, 1.1]
    assert not mon(model, obs).any()
    later = standing(model, 2)
    later.rows, later.com[:, 1] = np.array([1, 2]), [1.0, 1.0]     # row 0 has stopped
    assert mon(model, later).tolist() == [True, False]            # 1.0 < 0.9 * 1.2; not < 0.99


def test_heading_deviation_wraps_around(model):
    mon = FAILURES["heading"](model, max_deviation_deg=45.0)
    obs = standing(model)
    obs.heading[:] = [2 * np.pi - 0.1, np.radians(50), -np.radians(44)]
    assert mon(model, obs).tolist() == [False, True, False]
    obs.desired_heading[:] = np.radians(90)
    obs.heading[:] = [np.radians(46), np.radians(134), np.radians(136)]
    assert mon(model, obs).tolist() == [False, False, True]


def walking(model, t, com_z, n=3):
    """`standing` at time t with the COM moved com_z metres along +z (the feet with it)."""
    obs = standing(model, n)
    obs.t, obs.com[:, 2] = t, com_z
    obs.body_pos[:, :, 2] += com_z
    return obs


def test_leg_crossing_in_the_frame_of_the_com_travel(model):
    """The feet's lateral order is read across the COM's travel (or the desired heading before
    the COM has moved), not across the pelvis: a pelvis turned half around changes nothing."""
    mon = FAILURES["leg_crossing"](model, **FAILURES["leg_crossing"].settings)
    left, right = model.body_names.index("lFoot"), model.body_names.index("rFoot")
    obs = standing(model)
    obs.heading[:] = [0.0, np.pi, np.pi / 2]
    assert not mon(model, obs).any()                               # left foot at +x: its left
    mon = FAILURES["leg_crossing"](model, **FAILURES["leg_crossing"].settings)
    obs = standing(model)
    obs.desired_heading[:] = [0.0, np.pi, np.pi / 2]    # told to face -z, +x: +x is right, -z
    obs.body_pos[2, left, 2], obs.body_pos[2, right, 2] = 0.2, 0.0   # row 2: left foot at +z
    for t in (0.0, 0.03, 0.06):                                   # crossed for 60 ms on end
        obs.t = t
        flagged = mon(model, obs)
    assert flagged.tolist() == [False, True, True]
    # walking backwards (the COM travels -z), facing +z as told: the travel frame decides
    mon = FAILURES["leg_crossing"](model, **FAILURES["leg_crossing"].settings)
    for k in range(10):
        obs = standing(model)
        obs.t = k * 0.01
        obs.com[:, 2] -= 0.06 * k
        flagged = mon(model, obs)
        assert flagged.all() == (k >= 7)      # crossed once it moved 0.1 m (k = 2), 50 ms on


def test_leg_crossing_is_a_crossing_that_lasts_or_legs_that_meet(model):
    """A scripted walk along +z whose left foot moves 5 cm right of the right foot: flagged
    once that lasted `duration` (50 ms); a 30 ms dip is not; a dip while a shank sinks 3 cm
    into the other leg's (self_collision's depth is 2 cm) is, at once."""
    settings = FAILURES["leg_crossing"].settings
    assert settings["duration"] == 0.05 and settings["margin"] == 0.0
    left, right = model.body_names.index("lFoot"), model.body_names.index("rFoot")
    shank_l, shank_r = model.body_names.index("lLowerleg"), model.body_names.index("rLowerleg")
    mon = FAILURES["leg_crossing"](model, **settings)
    dt, speed, flagged_at = 0.005, 1.2, [None, None, None]
    crossed = {0: (0.50, 0.60), 1: (0.50, 0.53), 2: (0.50, 0.51)}    # row: crossed in [t0, t1)
    for k in range(160):
        t = k * dt
        obs = walking(model, t, speed * t)
        for row, (t0, t1) in crossed.items():
            if t0 <= t < t1:
                lateral = obs.body_pos[row, left, 0] - obs.body_pos[row, right, 0]
                obs.body_pos[row, left, 0] -= lateral + 0.05          # left foot 5 cm right
                if row == 2:                                          # and the shanks 3 cm deep
                    obs.body_pos[row, shank_r] = obs.body_pos[row, shank_l] + [-0.07, 0, 0]
        for row in np.flatnonzero(mon(model, obs)):
            flagged_at[row] = flagged_at[row] or t
    assert flagged_at[0] == pytest.approx(0.55, abs=dt / 2)
    assert flagged_at[1] is None
    assert flagged_at[2] == pytest.approx(0.50, abs=dt / 2)


def test_non_foot_contact(model):
    mon = FAILURES["non_foot_contact"](model)
    obs = standing(model)
    obs.body_contact[0, model.body_names.index("lToes")] = True
    obs.body_contact[1, model.body_names.index("rFoot")] = True
    obs.body_contact[2, model.body_names.index("torso")] = True
    assert mon(model, obs).tolist() == [False, False, True]


def test_segment_distance_against_brute_force():
    rng = np.random.default_rng(3)
    p1, q1, p2, q2 = rng.normal(size=(4, 100, 3))
    q2[:10] = p2[:10] + 0.3 * (q1[:10] - p1[:10])                  # parallel pairs
    s = np.linspace(0, 1, 101)
    a = p1[:, None] + s[None, :, None] * (q1 - p1)[:, None]
    b = p2[:, None] + s[None, :, None] * (q2 - p2)[:, None]
    brute = np.linalg.norm(a[:, :, None] - b[:, None, :], axis=-1).min((1, 2))
    exact = _segment_distance(p1, q1, p2, q2)
    assert np.all(exact <= brute + 1e-12) and np.allclose(exact, brute, atol=0.03)


def test_self_collision_when_a_shank_overlaps_the_other(model):
    mon = FAILURES["self_collision"](model, depth=0.02)
    obs = standing(model)
    left, right = model.body_names.index("lLowerleg"), model.body_names.index("rLowerleg")
    obs.body_pos[1, right] = obs.body_pos[1, left] + [-0.09, 0, 0]   # axes 9 cm apart: 1 cm deep
    obs.body_pos[2, right] = obs.body_pos[2, left] + [-0.07, 0, 0]   # 3 cm deep
    assert mon(model, obs).tolist() == [False, False, True]
    half_turn = np.array([0.0, 0.0, 0.0, 1.0])                       # the capsule rotated about z
    obs.body_quat[0, right] = half_turn
    obs.body_pos[0, right] = obs.body_pos[0, left] + [-0.07, 0.08, 0]
    assert mon(model, obs)[0]


def test_diverged_on_nan_or_absurd_speed(model):
    mon = FAILURES["diverged"](model, max_speed=50.0, max_spin=500.0)
    obs = standing(model)
    obs.q[0, 3] = np.nan
    obs.body_vel[1, 4] = [0, 60.0, 0]
    assert mon(model, obs).tolist() == [True, True, False]


@pytest.fixture(scope="module")
def muscle_model():
    from gaits.library import load_gait
    from gaits.muscles import load_muscles
    import simkit
    gait = load_gait("fWalk")
    return simkit.build(gait, muscles=load_muscles("muscle-56", gait.biped))


def standing_with_muscles(model, n=3):
    """`standing`, with the muscles' outputs of one step at the reference pose under its torques."""
    from simkit import kinematics
    from simkit.muscle import MuscleParams, MuscleState, muscle_step
    obs = standing(model, n)
    kin = kinematics.forward_kinematics(model, np.tile(model.q_ref, (n, 1)), np.zeros((n, model.nv)))
    mm = model.muscles
    _, _, obs.muscle = muscle_step(mm, MuscleParams.defaults(mm, n), MuscleState.initial(mm, n), kin,
                                   100.0 * obs.torque, model.dt)
    return obs


@pytest.mark.parametrize("name", OBJECTIVES)
def test_every_objective_term_is_finite_per_row(model, muscle_model, name):
    from optimize.objectives import MUSCLE_OBJECTIVES
    if name in MUSCLE_OBJECTIVES:
        model, obs = muscle_model, standing_with_muscles(muscle_model)
        assert obs.muscle.activation.max() > 0.1
    else:
        obs = standing(model)
    term = OBJECTIVES[name](model, **OBJECTIVES[name].settings)
    value = term.value(model, obs)
    done = term.finish(value, term.extra(model, obs)) if hasattr(term, "extra") else term.finish(value)
    assert value.shape == (3,) and np.isfinite(done).all()


def test_term_values_on_known_input(model):
    obs = standing(model)
    nj = obs.torque.shape[1]
    assert np.allclose(OBJECTIVES["feedback_torque"](model).value(model, obs), nj * np.sqrt(3))
    assert np.allclose(OBJECTIVES["effort"](model).value(model, obs), nj * 3)
    obs.targets[:, 0] = [np.cos(0.25), np.sin(0.25), 0, 0]          # one joint 0.5 rad off
    assert np.allclose(OBJECTIVES["pose_tracking"](model).value(model, obs), 0.5)
    speed = OBJECTIVES["target_speed"](model, speed=1.2)
    assert np.allclose(speed.finish(speed.value(model, obs)), 0.04)


def test_accumulator_averages_each_row_until_it_stops(model):
    acc = Accumulator({"feedback_torque": {"weight": 2.0}, "effort": {"weight": 0.5}}, model, 3)
    first = standing(model)
    acc.update(model, first)
    second = standing(model, 2)
    second.rows, second.torque = np.array([0, 2]), 3 * second.torque    # row 1 has stopped
    acc.update(model, second)
    nj = first.torque.shape[1]
    result = acc.result()
    assert set(result) == {"feedback_torque", "effort"}
    assert np.allclose(result["feedback_torque"], nj * np.sqrt(3) * np.array([2, 1, 2]))
    assert np.allclose(result["effort"], nj * 3 * np.array([5, 1, 5]))


def test_fitness_weights_terms_and_ranks_survival():
    objective = {"feedback_torque": {"weight": 2.0}, "effort": {"weight": 0.5}}
    assert fitness({"feedback_torque": 3.0, "effort": 4.0}, objective, "", np.nan, 1e6) == 8.0
    early = fitness({}, objective, "com_drop", 1.0, 1e6)
    late = fitness({}, objective, "heading", 7.5, 1e6)
    assert late < early < 1e6 and np.isfinite(fitness({}, objective, "diverged", np.nan, 1e6))


def spec(objective):
    return RolloutSpec("fWalk", "torque", 0.0005, 10.0, None, objective, {}, 1e6, None)


def test_a_nan_rollout_fails_as_diverged():
    s = spec({"feedback_torque": {"weight": 1.0}})
    nan = SimpleNamespace(terms={"feedback_torque": np.nan}, failure="", failure_time=np.nan,
                          duration=3.5, trajectory=None)
    out = score(nan, s, 0.1)
    assert out.failure == "diverged" and out.failure_time == 3.5 and out.fitness == 1e6 - 3.5
    fine = SimpleNamespace(terms={"feedback_torque": 12.5}, failure="", failure_time=np.nan,
                           duration=10.0, trajectory=None)
    assert score(fine, s, 0.1).fitness == 12.5 and score(fine, s, 0.1).failure == ""


def test_fwalks_early_leg_crossing_is_its_swing_leg_passing_through_the_stance_leg():
    """Issue 24 §5: on a 3° slope falling to its left (or under 0.02 rad of start-state noise)
    fWalk's own gains fail `leg_crossing` about 0.3 s in. That is the gait, not the criterion:
    the feet start 10.6 cm apart (CoM to CoM, lateral), and on flat ground the swing foot
    passes the stance foot at 0.32 s only 7 cm apart (the boxes are 5 cm wide: 2 cm of
    clearance). The slope's sideways drift makes SIMBICON's coronal feedback place the swing
    foot further in, so it passes through the stance foot: the leg capsules interpenetrate
    more than self_collision's 2 cm before the feet's order flips (and by 6 cm when it does).
    Without leg-leg contact in the simulator the biped walks on, but not physically."""
    import math
    import simkit
    from gaits.library import load_gait
    from simkit.conditions import Conditions
    gait = load_gait("fWalk")
    model = build(gait)
    (left, _), (right, _) = model.foot_bodies
    record = simkit.Record(groups=("body_poses",), rate_hz=200)

    def run(failure, conditions):
        monitors = make_monitors({failure: FAILURES[failure].settings}, model)
        r = simkit.rollout(model, [gait.controller], 0.5, monitors=monitors, record=record,
                           conditions=[conditions])[0]
        tr = r.trajectory
        heading = 2 * np.arctan2(tr["body_quat"][:, 0, 2], tr["body_quat"][:, 0, 0])
        offset = tr["body_pos"][:, left] - tr["body_pos"][:, right]
        lateral = offset[:, 0] * np.cos(heading) - offset[:, 2] * np.sin(heading)
        return r, tr["time"], lateral

    flat, t, lateral = run("leg_crossing", Conditions())
    assert not flat.failure and lateral[0] == pytest.approx(0.106, abs=1e-3)
    k = int(np.argmin(lateral))
    assert t[k] == pytest.approx(0.325, abs=0.02) and lateral[k] == pytest.approx(0.070, abs=3e-3)
    side = Conditions(slope=math.radians(3.0), slope_direction=math.radians(270.0))
    crossed, t, lateral = run("leg_crossing", side)
    assert lateral[0] > 0.1                                     # not feet that start close
    # across the COM's travel the order flips at 0.26 s (0.3 s across the pelvis, before issue
    # 34), with the capsules already deep: leg_crossing ends it at once, not 50 ms later
    assert crossed.failure == "leg_crossing" and 0.24 <= crossed.failure_time <= 0.3
    collided, _, _ = run("self_collision", side)
    assert collided.failure == "self_collision" and collided.failure_time <= crossed.failure_time


def test_survival_distance_ranks_falls_by_the_metres_walked():
    """`[failures] survival = "distance"`: a fall scores penalty - the distance the rollout's
    COM travelled along the heading (simkit's outcome statistics), not - its time; a fall that
    got further ranks better even when it fell sooner. An unknown survival is one line."""
    import dataclasses
    import simkit
    from gaits.library import load_gait
    from optimize.experiment import parse_experiment
    gait = load_gait("fWalk")
    model = simkit.build(gait)
    monitors = make_monitors({"com_drop": {"ratio": 0.998}}, model)    # fails at once (15 ms)
    result, = simkit.rollout(model, [gait.controller], 1.0, monitors=monitors)
    assert result.failure == "com_drop" and result.stats["distance"] > 0.01
    by_time = spec({"feedback_torque": {"weight": 1.0}})
    by_distance = dataclasses.replace(by_time, survival=("distance", None))
    assert score(result, by_time, 0.0).fitness == 1e6 - result.failure_time
    assert score(result, by_distance, 0.0).fitness == 1e6 - result.stats["distance"]
    sooner_further = SimpleNamespace(terms={}, failure="com_drop", failure_time=0.5, duration=0.5,
                                     trajectory=None, stats={"distance": 2.0})
    later_nearer = SimpleNamespace(terms={}, failure="com_drop", failure_time=3.0, duration=3.0,
                                   trajectory=None, stats={"distance": 0.3})
    assert score(sooner_further, by_distance, 0.0).fitness < score(later_nearer, by_distance, 0.0).fitness
    assert score(sooner_further, by_time, 0.0).fitness > score(later_nearer, by_time, 0.0).fitness
    paced = dataclasses.replace(by_time, survival=("distance", 1.0))   # at most 1 m/s is credited
    assert score(sooner_further, paced, 0.0).fitness == 1e6 - 0.5
    assert score(later_nearer, paced, 0.0).fitness == 1e6 - 0.3
    text = ('gait = "fWalk"\n[objective]\nfeedback_torque = 1.0\n[failures]\nsurvival = "{}"\n'
            '[[parameters]]\nselect = "pd.lKnee.kp"\nbounds = [0.5, 2.0]\nrelative = "factor"\n'
            '[driver]\nkind = "random"\nstop = {{ generations = 1 }}\n')
    assert parse_experiment(text.format("distance")).survival == ("distance", None)
    assert parse_experiment(text.format('distance"\npace = "1.2').replace('"1.2"', "1.2")).survival == ("distance", 1.2)
    with pytest.raises(Exception, match="survival.*must be one of time, distance"):
        parse_experiment(text.format("metres"))
    with pytest.raises(Exception, match="pace.*set survival"):
        parse_experiment(text.format('time"\npace = "1.2').replace('"1.2"', "1.2"))


def test_leg_crossing_passes_a_long_step_the_pelvis_frame_called_crossed():
    """A replayed false positive (issue 34, docs/leg-crossing-cases.png): the reflex gait from
    the first held-out noised start (experiments/scenarios/reflex_heldout_noise.toml, noise-0).
    At 1.12 s the criterion as it was (the feet's order across the pelvis's own heading) called
    its legs crossed and ended it; the feet were a long step apart fore-aft, and on the left foot's
    side across the COM's travel. The criterion as shipped lets it walk on."""
    import tomllib
    import simkit
    from optimize.actuation import actuation_of, build_model, muscle_set
    from optimize.scenarios import parse_scenarios
    from gaits.library import load_gait
    from simkit.spatial import heading_angle
    path = "experiments/scenarios/reflex_heldout_noise.toml"
    with open(path, "rb") as f:
        raw = tomllib.load(f)
    noise0 = parse_scenarios(raw["scenarios"], path, raw["duration"], raw["seed"])[0]
    gait = load_gait("gaits/bipv2/reflex-wang2012-damping-2.toml")
    mset = muscle_set(gait, actuation_of(gait, None))
    model = build_model(gait, mset)
    (left, _), (right, _) = model.foot_bodies
    failures = {n: dict(FAILURES[n].settings) for n in ("com_drop", "heading", "leg_crossing")}
    result, = simkit.rollout(model, [gait.controller], 1.6, muscles=[mset],
                             conditions=[noise0.conditions], monitors=make_monitors(failures, model),
                             record=simkit.Record(groups=("body_poses",), rate_hz=200))
    assert not result.failure
    tr = result.trajectory
    root = model.body_names.index(model.biped.root)
    yaw = heading_angle(tr["body_quat"][:, root])
    offset = tr["body_pos"][:, left] - tr["body_pos"][:, right]
    across_pelvis = offset[:, 0] * np.cos(yaw) - offset[:, 2] * np.sin(yaw)
    k = int(np.argmax(across_pelvis < 0))                  # where the old criterion flagged
    assert across_pelvis[k] < 0 and tr["time"][k] == pytest.approx(1.12, abs=0.01)
    step = tr["body_pos"][k, root] - tr["body_pos"][k - 200, root]      # the pelvis's last 1 s
    travel = np.arctan2(step[0], step[2])
    along = offset[k, 0] * np.sin(travel) + offset[k, 2] * np.cos(travel)
    across = offset[k, 0] * np.cos(travel) - offset[k, 2] * np.sin(travel)
    assert abs(along) > 0.2 and across > 0.02             # a long step, the left foot on the left


def test_the_diverged_criterion_stands_in_for_the_rollouts_own_check():
    """A rollout with the `diverged` criterion runs it once, in place of its own finiteness
    check and before the other monitors: a NaN row fails as diverged even when a monitor
    listed first would claim it, a row too fast fails by the speed limit, and a row that failed
    nothing is left alone; without the criterion the own check still catches the NaN row."""
    from simkit.rollout import RolloutResult, _check
    calls = []

    class Counting(FAILURES["diverged"]):
        def __call__(self, model, obs):
            calls.append(1)
            return super().__call__(model, obs)

    class ClaimsAll:
        name = "claims_all"

        def __call__(self, model, obs):
            return np.ones(len(obs.rows), bool)

    q, qd = np.zeros((3, 4)), np.zeros((3, 4))
    q[0, 2] = np.nan
    vel = np.zeros((3, 2, 3))
    vel[1, 1, 0] = 60.0                                  # > max_speed 50 m/s
    obs = SimpleNamespace(t=0.5, rows=np.array([4, 5, 6]), q=q, qd=qd, com=np.zeros((3, 3)),
                          body_vel=vel, body_omega=np.zeros((3, 2, 3)))
    results = [RolloutResult() for _ in range(7)]
    div = Counting(None, **FAILURES["diverged"].settings)
    failed = _check(None, obs, [ClaimsAll(), div], results)
    assert failed.all() and len(calls) == 1
    assert [results[r].failure for r in (4, 5, 6)] == ["diverged", "diverged", "claims_all"]
    results = [RolloutResult() for _ in range(7)]
    failed = _check(None, obs, [], results)
    assert failed.tolist() == [True, False, False] and results[4].failure == "diverged"
