"""The reflex controller (gaits.reflex, simkit.reflex): each law against Geyer & Herr 2010's
formula (and Song & Geyer 2015's frontal-plane and BFSH laws, on h1922) written out by hand on a
synthetic sensor history; the frontal sensors against the pose that makes them; delays exact to
the step; stance and swing switched by the foot's contact; a batch with different gains equals
its single runs bit for bit; the `reflex.*` parameter group reads and writes the constants."""

import numpy as np
import pytest

import simkit
from gaits.errors import MusclegaitError
from gaits.library import load_gait
from gaits.muscles import load_muscles
from gaits.reflex import CONSTANTS, OPTIONAL_MUSCLES, REFLEX_MUSCLES, ReflexController
from simkit import reflex as R

rng = np.random.default_rng(7)


@pytest.fixture(scope="module")
def wang():
    gait = load_gait("fWalk")
    mset = load_muscles("wang2012", gait.biped)
    model = simkit.build(gait, muscles=mset, engine="numpy")
    return gait, model


@pytest.fixture(scope="module")
def h1922():
    gait = load_gait("fWalk")
    model = simkit.build(gait, muscles=load_muscles("h1922", gait.biped), engine="numpy")
    return gait, model


def synthetic(spec, values, contact, since, takeoff):
    """A ReflexState whose history holds random signals, with the given legs' state."""
    B = values.gains.shape[0]
    hist = rng.uniform(0.2, 1.4, (spec.history, B, R.N_SIGNALS))
    hist[..., R.LEAN] = rng.uniform(-0.3, 0.3, (spec.history, B))
    hist[..., R.LEAN_RATE] = rng.uniform(-1, 1, (spec.history, B))
    for s in range(2):
        o = s * R.PER_SIDE
        hist[..., o + R._KNEE] = rng.uniform(2.8, 3.14, (spec.history, B))
        hist[..., o + R._KNEE_RATE] = rng.uniform(-1, 1, (spec.history, B))
        hist[..., o + R._THIGH] = rng.uniform(-0.5, 0.5, (spec.history, B))
        hist[..., o + R._THIGH_RATE] = rng.uniform(-3, 3, (spec.history, B))
        hist[..., o + R._AHEAD] = rng.uniform(-0.3, 0.3, (spec.history, B))
        for col, half in ((R._TRUNK_F, 0.3), (R._TRUNK_F_RATE, 1.0), (R._THIGH_F, 0.3),
                          (R._THIGH_F_RATE, 2.0), (R._AHEAD_F, 0.2), (R._SPEED_F, 0.5)):
            hist[..., o + col] = rng.uniform(-half, half, (spec.history, B))
    head = 5
    cs = R.ReflexState(None, hist, head, np.array(contact), np.array(since), np.array(takeoff), 1.0, True)
    return cs


def by_hand(values, state, b, side, muscle):
    """Geyer & Herr 2010's law of `muscle` on `side` for biped b, from the history directly."""
    g = dict(zip(CONSTANTS, values.gains[b]))
    H = state.history.shape[0]

    def at(column, law, muscle_signal):
        d = int(round(g[f"{law}.delay"] / 0.0005))
        age = d - 1 if muscle_signal else d
        return state.history[(state.head - age) % H, b, column]

    o = side * R.PER_SIDE
    F = lambda m, law: at(o + R.force(m), law, True)
    L = lambda m, law: at(o + R.length(m), law, True)
    pos = lambda x: max(x, 0.0)
    s0 = g["prestim.base"]
    lean = at(R.LEAN, "trunk", False)
    pd = g["trunk.gain"] * (lean - g["trunk.offset"]) + g["trunk.rate"] * at(R.LEAN_RATE, "trunk", False)
    load = at(o + R._LOAD, "trunk", False)
    stance = state.contact[b, side]
    trailing = state.contact[b].all() and state.since[b, side] < state.since[b, 1 - side]
    phi, rate = at(o + R._KNEE, "knee", False), at(o + R._KNEE_RATE, "knee", False)
    ta = s0 + g["TA.gain"] * pos(L("TA", "TA") - g["TA.offset"])
    # Song & Geyer 2015's swing-leg placement: a PD toward the target thigh angle
    target = g["place.offset"] + g["place.cd"] * at(o + R._AHEAD, "place", False) \
        + g["place.cv"] * at(R.SPEED, "place", False)
    place = g["place.gain"] * (target - at(o + R._THIGH, "place", False)) \
        - g["place.rate"] * at(o + R._THIGH_RATE, "place", False)
    # Song & Geyer 2015's frontal laws: the trunk's sideways lean toward this leg's side x load
    # in stance, the thigh's sideways angle toward its target in swing
    pd_f = g["trunk_f.gain"] * at(o + R._TRUNK_F, "trunk_f", False) \
        + g["trunk_f.rate"] * at(o + R._TRUNK_F_RATE, "trunk_f", False)
    load_f = at(o + R._LOAD, "trunk_f", False)
    target_f = g["place_f.offset"] + g["place_f.cd"] * at(o + R._AHEAD_F, "place_f", False) \
        + g["place_f.cv"] * at(o + R._SPEED_F, "place_f", False)
    place_f = g["place_f.gain"] * (target_f - at(o + R._THIGH_F, "place_f", False)) \
        - g["place_f.rate"] * at(o + R._THIGH_F_RATE, "place_f", False)
    if stance:
        u = {"SOL": s0 + g["SOL.gain"] * F("SOL", "SOL"),
             "TA": ta - g["SOL_TA.gain"] * F("SOL", "SOL_TA"),
             "GAS": s0 + g["GAS.gain"] * F("GAS", "GAS"),
             "VAS": g["prestim.VAS"] + g["VAS.gain"] * F("VAS", "VAS")
                    - (g["knee.gain"] * pos(phi - g["knee.offset"]) if rate > 0 else 0.0),
             "GLU": g["prestim.trunk"] + pos(pd) * load - (g["swing_init.gain"] if trailing else 0.0),
             "HAM": g["prestim.trunk"] + pos(pd) * load,
             "HFL": g["prestim.trunk"] + pos(-pd) * load + (g["swing_init.gain"] if trailing else 0.0),
             "HAB": s0 + pos(-pd_f) * load_f,
             "HAD": s0 + pos(pd_f) * load_f,
             "BFSH": s0 + g["BFSH.gain"] * pos(phi - g["knee.offset"])}[muscle]
    else:
        u = {"HFL": s0 + g["HFL.gain"] * pos(L("HFL", "HFL") - g["HFL.offset"])
                    - g["HAM_HFL.gain"] * pos(L("HAM", "HAM_HFL") - g["HAM_HFL.offset"])
                    + g["lean.gain"] * (state.takeoff_lean[b, side] - g["trunk.offset"]) + pos(place),
             "GLU": s0 + g["GLU.gain"] * F("GLU", "GLU") + pos(-place),
             "HAM": s0 + g["HAM.gain"] * F("HAM", "HAM"),
             "TA": ta,
             "HAB": s0 + pos(place_f),
             "HAD": s0 + pos(-place_f),
             # Song & Geyer 2015's M7: flex the swing knee toward its target, while it flexes
             "BFSH": s0 + (g["flexion.gain"] * pos(phi - g["flexion.offset"]) if rate < 0 else 0.0)}.get(muscle, s0)
    return min(max(u, 0.0), 1.0)


@pytest.mark.parametrize("mset", ["wang", "h1922"])
def test_every_law_equals_its_formula(mset, request):
    gait, model = request.getfixturevalue(mset)
    cons = [ReflexController(gait.controller),
            ReflexController(gait.controller).with_values({"SOL.gain": 0.7, "trunk.delay": 0.012,
                                                           "TA.offset": 0.9, "knee.offset": 2.9,
                                                           "HFL.delay": 0.0005, "prestim.VAS": 0.2,
                                                           "place.gain": 2.0, "place.rate": 0.3,
                                                           "place.cd": 0.5, "place.cv": -0.4,
                                                           "place.delay": 0.008, "trunk_f.gain": 3.0,
                                                           "trunk_f.rate": 0.5, "trunk_f.delay": 0.011,
                                                           "place_f.rate": 0.2, "place_f.offset": 0.05,
                                                           "place_f.cd": 0.6, "place_f.cv": 0.3,
                                                           "place_f.delay": 0.007, "BFSH.gain": 3.0,
                                                           "flexion.gain": 2.5, "flexion.offset": 2.95})]
    family = simkit.controllers.REFLEX
    spec, values = family.compile(model, cons * 2)
    # biped 0/1: left stance, right swing; 2: double support, left trailing; 3: both in swing
    state = synthetic(spec, values, [[1, 0], [1, 0], [1, 1], [0, 0]],
                      [[0.2, 0.0], [0.3, 0.0], [0.1, 0.6], [0.0, 0.0]], rng.uniform(-0.2, 0.2, (4, 2)))
    u = R.excitations(spec, values, state, model.muscles.nm)
    names = list(model.muscles.names)
    laws = REFLEX_MUSCLES + (OPTIONAL_MUSCLES if mset == "h1922" else ())
    assert all(f"l{m}" in names for m in laws) and ("lHAB" in names) == (mset == "h1922")
    checked = 0
    for b in range(4):
        for side in range(2):
            for m in laws:
                j = names.index("lr"[side] + m)
                assert u[b, j] == pytest.approx(by_hand(values, state, b, side, m), abs=1e-13), (b, side, m)
                checked += 1
    rf = [names.index("lRF"), names.index("rRF")]           # no law names RF: pre-stimulation
    assert (u[:, rf] == values.gains[:, [list(CONSTANTS).index("prestim.base")]]).all()
    assert checked == 8 * len(laws)


def test_frontal_sensors_read_the_pose_that_makes_them(h1922):
    """Toward each leg's own side (bipV2's left is +x at heading 0): the pelvis rolled by theta
    about the forward axis leans theta toward the right, a left hip abducted by a adds a to the
    left thigh's sideways angle, a sideways COM speed reads + on its side and - on the other."""
    from simkit import spatial
    gait, model = h1922
    params = simkit.make_params(model, [ReflexController(gait.controller)])
    theta, a, v = 0.1, 0.2, 0.3
    q, qd = model.q_ref[None].copy(), np.zeros((1, model.nv))
    q[0, 3:7] = spatial.axis_angle_quat(np.array([0.0, 0.0, 1.0]), theta)   # up tilts to -x
    q[0, model.q_index[model.joint_index("lHip")]] = spatial.axis_angle_quat(np.array([0.0, 0.0, 1.0]), a)
    qd[0, 0] = v                                                          # the root moves to +x
    data = simkit.pipeline.forward(model, params, simkit.pipeline.init(model, params, q, qd))
    sig = R.signals(params.control_spec, params, data)[0]
    left, right = 0, R.PER_SIDE
    assert sig[left + R._TRUNK_F] == pytest.approx(-theta) and sig[right + R._TRUNK_F] == pytest.approx(theta)
    assert sig[left + R._THIGH_F] == pytest.approx(theta + a) and sig[right + R._THIGH_F] == pytest.approx(-theta)
    assert sig[left + R._SPEED_F] == pytest.approx(v) and sig[right + R._SPEED_F] == pytest.approx(-v)
    feet = [model.body_index(f"{s}Foot") for s in "lr"]
    apart = data.kin.pos[0, feet[0], 0] - data.kin.pos[0, feet[1], 0]    # the left foot's lead in x
    assert sig[left + R._AHEAD_F] + sig[right + R._AHEAD_F] == pytest.approx(apart)   # (c - r) + (l - c)


def test_the_frontal_laws_right_a_leaning_trunk(h1922):
    """In stance, a trunk leaning away from the leg excites its HAB (whose arm abducts the hip,
    lifting the pelvis' far side), one leaning toward it its HAD; in swing, a thigh short of its
    target angle out to the side excites HAB."""
    gait, model = h1922
    spec, values = simkit.controllers.REFLEX.compile(model, [ReflexController(gait.controller)])
    names = list(model.muscles.names)
    for lean, fires, quiet in ((-0.1, "lHAB", "lHAD"), (0.1, "lHAD", "lHAB")):
        state = synthetic(spec, values, [[1, 0]], [[0.0, 0.0]], [[0.0, 0.0]])
        state.history[..., R._TRUNK_F] = lean
        state.history[..., R._TRUNK_F_RATE] = 0.0
        u = R.excitations(spec, values, state, model.muscles.nm)[0]
        assert u[names.index(fires)] > 0.05 and u[names.index(quiet)] == pytest.approx(0.01)
    state = synthetic(spec, values, [[0, 1]], [[0.0, 0.0]], [[0.0, 0.0]])
    state.history[..., [R._THIGH_F, R._THIGH_F_RATE, R._AHEAD_F, R._SPEED_F]] = [-0.2, 0.0, 0.0, 0.0]
    u = R.excitations(spec, values, state, model.muscles.nm)[0]
    assert u[names.index("lHAB")] == pytest.approx(0.01 + 2.0 * 0.2) and u[names.index("lHAD")] == pytest.approx(0.01)


def test_delays_are_exact_to_the_step(wang):
    """A step in SOL's force that arrived d steps ago reaches SOL's excitation iff d >= the
    law's delay in steps (20 ms = 40 steps; muscle signals are sampled one step old)."""
    gait, model = wang
    spec, values = simkit.controllers.REFLEX.compile(model, [ReflexController(gait.controller)])
    sol = list(model.muscles.names).index("lSOL")
    col = R.force("SOL")
    for age in (38, 39, 40):
        state = synthetic(spec, values, [[1, 0]], [[0.0, 0.0]], [[0.0, 0.0]])
        state.history[..., col] = 0.0
        head = state.head
        for a in range(age + 1):                     # the force was 0.5 for the last age+1 samples
            state.history[(head - a) % spec.history, 0, col] = 0.5
        u = R.excitations(spec, values, state, model.muscles.nm)[0, sol]
        seen = u == pytest.approx(0.01 + 1.2 * 0.5)
        assert seen == (age >= 39), age            # 40 steps of delay, the sample a step old


def test_stance_and_swing_switch_on_contact(wang):
    """sense(): a foot above 20 N is in stance from that step; at take-off the lean is kept."""
    gait, model = wang
    params = simkit.make_params(model, [ReflexController(gait.controller)])
    data = simkit.pipeline.init(model, params, *_start(model, gait))
    data = simkit.pipeline.forward(model, params, data)
    state = data.control
    for fy, expect in (((30.0, 0.0), (True, False)), ((30.0, 19.0), (True, False)),
                       ((30.0, 21.0), (True, True)), ((5.0, 40.0), (False, True))):
        data.foot_force = np.zeros((1, 2, 3))
        data.foot_force[0, :, 1] = fy
        data.t += 0.0005
        before = state
        state = R.sense(params.control_spec, params, state, data)
        assert tuple(state.contact[0]) == expect
    assert state.since[0, 1] == pytest.approx(data.t - 0.0005)          # right touched down then
    # the left foot lifted at the last step: its take-off lean is the trunk lean, trunk-delayed
    delay = params.control.steps[:, list(CONSTANTS).index("trunk.delay")]
    lean = R.read(state.history, state.head, delay, R.LEAN)
    assert state.takeoff_lean[0, 0] == lean[0] and state.takeoff_lean[0, 1] == before.takeoff_lean[0, 1]


def _start(model, gait):
    from simkit.state import from_gait_state
    s = from_gait_state(model, gait.controller.start)
    return s.q, s.qd


def test_a_batch_with_different_gains_equals_its_single_runs(wang):
    gait, model = wang
    cons = [ReflexController(gait.controller),
            ReflexController(gait.controller).with_values({"SOL.gain": 1.5, "trunk.gain": 1.2,
                                                           "VAS.delay": 0.015})]
    rec = simkit.Record(("body_poses", "excitations", "activations"), 200.0)
    both = simkit.rollout(model, cons, 0.4, record=rec)
    for con, got in zip(cons, both):
        one, = simkit.rollout(model, [con], 0.4, record=rec)
        for k in ("body_pos", "excitation", "activation"):
            assert np.array_equal(one.trajectory[k], got.trajectory[k]), k
    assert not np.array_equal(both[0].trajectory["excitation"], both[1].trajectory["excitation"])


def test_the_parameter_group_reads_and_writes_constants(wang):
    from optimize.params import ParamSpace, ParamSpec
    gait, model = wang
    con = ReflexController(gait.controller)
    space = ParamSpace.build(con, [ParamSpec("reflex.[!pf]*.gain", (0.5, 2.0), "factor"),   # not place, flexion = 0
                                   ParamSpec("pd.lKnee.kp", (0.5, 2.0), "factor")])
    assert "reflex.SOL.gain" in space.names and "pd.lKnee.kp" in space.names
    x = space.x0 * 1.1
    out = space.controller(con, x)
    assert np.allclose(space.vector(out), x)
    assert out.value("SOL.gain") == pytest.approx(1.2 * 1.1)
    assert out.base.pd != con.base.pd and out.value("SOL.delay") == con.value("SOL.delay")
    with pytest.raises(MusclegaitError, match="reflex parameters need a reflex controller"):
        ParamSpace.build(gait.controller, [ParamSpec("reflex.*", (0.5, 2.0), "factor")])


def test_bad_constants_and_muscle_sets_are_one_line(wang):
    gait, model = wang
    with pytest.raises(MusclegaitError, match="unknown reflex constant 'SOL.gian'"):
        ReflexController(gait.controller).with_values({"SOL.gian": 1.0})
    with pytest.raises(MusclegaitError, match=r"a delay must be in \[0, 0.1\] s"):
        ReflexController(gait.controller).with_values({"SOL.delay": 1.0})
    m56 = simkit.build(gait, muscles=load_muscles("muscle-56", gait.biped), engine="numpy")
    with pytest.raises(MusclegaitError, match="reflex controller needs the muscles lGLU"):
        simkit.rollout(m56, [ReflexController(gait.controller)], 0.01)


@pytest.mark.parametrize("mset", ["wang", "h1922"])
def test_both_engines_run_it_and_agree(mset, request):
    """The compiled engine's reflexes (simkit/reflex_kernel.py) against the NumPy ones over
    0.6 s of two bipeds with different constants: excitations to 1e-9, poses to 1e-9 m; on
    h1922 with the frontal and BFSH laws, over 0.45 s (the authors' constants collapse there by
    0.55 s, where the engines' last-bit differences grow past 1e-9: chaos, not the laws)."""
    gait, model = request.getfixturevalue(mset)
    compiled = simkit.build(gait, muscles=load_muscles({"wang": "wang2012"}.get(mset, mset), gait.biped),
                            engine="compiled")
    cons = [ReflexController(gait.controller),
            ReflexController(gait.controller).with_values({"SOL.gain": 1.5, "VAS.delay": 0.015,
                                                           "HFL.offset": 0.5, "place.gain": 1.5,
                                                           "place.rate": 0.2, "place.cd": 0.4,
                                                           "place.cv": 0.2, "trunk_f.gain": 4.0,
                                                           "trunk_f.delay": 0.01, "place_f.rate": 0.3,
                                                           "place_f.cd": 0.5, "BFSH.gain": 3.0,
                                                           "flexion.gain": 4.0, "flexion.offset": 3.0})]
    rec = simkit.Record(("body_poses", "excitations", "controller"), 200.0)
    seconds = 0.6 if mset == "wang" else 0.45
    ours = simkit.rollout(model, cons, seconds, record=rec)
    theirs = simkit.rollout(compiled, cons, seconds, record=rec)
    for a, b in zip(ours, theirs):
        assert a.failure == b.failure == ""
        np.testing.assert_allclose(b.trajectory["excitation"], a.trajectory["excitation"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(b.trajectory["body_pos"], a.trajectory["body_pos"], rtol=0, atol=1e-9)
        assert np.array_equal(a.trajectory["stance"], b.trajectory["stance"])
    assert np.abs(ours[0].trajectory["excitation"] - ours[1].trajectory["excitation"]).max() > 0.01


def test_a_gait_file_names_it_and_round_trips(tmp_path):
    """`[controller] kind = "reflex"` with `[controller.reflex]` constants (quoted or as
    sub-tables) reads as a ReflexController around the SimBiCon controller, and writes back."""
    from gaits import toml_io
    from gaits.schema import Gait
    shipped = load_gait("gaits/bipv2/reflex-geyer2010.toml")
    assert isinstance(shipped.controller, ReflexController)
    paper = ReflexController(shipped.controller.base)      # the authors' constants but one, adapted
    assert shipped.controller == paper.with_values({"HAM_HFL.offset": 0.98})
    text = (tmp_path / "g.toml")
    g = Gait("x", shipped.biped, shipped.controller.with_values({"SOL.gain": 1.3, "TA.offset": 0.6}))
    toml_io.write(g, text, biped_ref="bipV2")
    assert toml_io.read_gait(text) == g
    nested = text.read_text().replace('"SOL.gain" = 1.3', "SOL = { gain = 1.4 }")
    text.write_text(nested)
    assert toml_io.read_gait(text).controller.value("SOL.gain") == 1.4
    text.write_text(nested.replace('kind = "reflex"', 'kind = "reflexes"'))
    with pytest.raises(MusclegaitError, match="controller.kind: must be simbicon or reflex"):
        toml_io.read_gait(text)
    text.write_text(nested.replace("SOL = { gain = 1.4 }", "SOL = { gain = 1.4, delay = 3.0 }"))
    with pytest.raises(MusclegaitError, match=r"SOL.delay: a delay must be in \[0, 0.1\] s"):
        toml_io.read_gait(text)


def compose(terms, stance, g):
    """Each named muscle's excitation from its law's terms (gaits.reflex), written out again."""
    T = dict(zip(R.TERMS, terms))
    pos = lambda x: max(x, 0.0)
    s0, sv, st = g["prestim.base"], g["prestim.VAS"], g["prestim.trunk"]
    if stance:
        u = {"SOL": s0 + T["SOL.F"], "TA": s0 + T["TA.L"] - T["SOL_TA"], "GAS": s0 + T["GAS.F"],
             "VAS": sv + T["VAS.F"] - T["knee"], "GLU": st + pos(T["trunk"]) - T["swing_init"],
             "HAM": st + pos(T["trunk"]), "HFL": st + pos(-T["trunk"]) + T["swing_init"],
             "HAB": s0 + pos(-T["trunk_f"]), "HAD": s0 + pos(T["trunk_f"]), "BFSH": s0 + T["BFSH.knee"]}
    else:
        u = {"HFL": s0 + T["HFL.L"] - T["HAM_HFL"] + T["lean"] + pos(T["place"]),
             "GLU": s0 + T["GLU.F"] + pos(-T["place"]), "HAM": s0 + T["HAM.F"], "TA": s0 + T["TA.L"],
             "SOL": s0, "GAS": s0, "VAS": s0, "HAB": s0 + pos(T["place_f"]), "HAD": s0 + pos(-T["place_f"]),
             "BFSH": s0 + T["BFSH.swing"]}
    return {m: min(max(v, 0.0), 1.0) for m, v in u.items()}


@pytest.mark.parametrize("engine, mset", [("numpy", "wang2012"), ("compiled", "wang2012"),
                                          ("numpy", "h1922-elastic"), ("compiled", "h1922")])
def test_logged_terms_compose_the_logged_excitations(engine, mset):
    """The reflex_terms channel (the laws' terms, computed from the engine's sensor buffer)
    rebuilds every named muscle's logged excitation, on the compiled engine whose kernel computes
    the excitations on its own (the elastic set on NumPy: the compiled engine has no elastic
    tendon yet); the placement terms (and on h1922 BFSH's knee flexion) are non-zero in swing."""
    from pathlib import Path
    gait = load_gait(Path(__file__).parents[1] / "experiments" / "reflex" / "start.toml")  # places
    con = gait.controller.with_values({"flexion.gain": 2.0})          # the swing knee flexion on
    model = simkit.build(gait, muscles=load_muscles(mset, gait.biped), engine=engine)
    rec = simkit.Record(("excitations", "reflex_terms", "contact"), 2000.0)        # every step
    r, = simkit.rollout(model, [con], 1.0, record=rec)
    terms, u = r.trajectory["reflex_terms"], r.trajectory["excitation"]
    g = dict(zip(CONSTANTS, con.values))
    names = list(model.muscles.names)
    in_stance = r.trajectory["foot_force"][:, :, 1] > 20.0             # the laws' stance
    for i in range(len(u)):
        for s in range(2):
            want = compose(terms[i, s], in_stance[i, s], g)
            for m, v in want.items():
                if "lr"[s] + m in names:
                    assert u[i, names.index("lr"[s] + m)] == pytest.approx(v, abs=2e-6), (i, s, m)
    assert in_stance.any(axis=0).all() and (~in_stance).any(axis=0).all()   # both phases, both legs
    for term in ("place", "place_f") + (("BFSH.swing",) if "lBFSH" in names else ()):
        place = terms[:, :, R.TERMS.index(term)]
        assert np.abs(place[~in_stance]).max() > 0.05 and not place[in_stance].any(), term


def test_plot_reflexes_draws_each_muscles_terms(tmp_path):
    """`musclegait plot RUN reflexes`: a panel per leg muscle with its excitation and the terms
    of its law as they enter it (HFL gets [place]+, GLU [-place]+); one line for a run without
    the channel."""
    from pathlib import Path
    from optimize.simulation import simulate
    from storage import plots
    from storage.reader import Run
    gait = Path(__file__).parents[1] / "experiments" / "reflex" / "start.toml"
    simulate(str(gait), actuation="wang2012", duration=0.6, out=tmp_path / "r.h5",
             groups=["excitations", "reflex_terms"])
    run = Run(tmp_path / "r.h5")
    fig = plots.reflexes_figure(run, 0)
    assert [p.title for p in fig.panels] == [f"{s}{m}" for s in "lr" for m in
                                             ("GLU", "HFL", "HAM", "VAS", "GAS", "SOL", "TA")]
    rec = run.rollout(0, ["excitation", "reflex_terms"])
    hfl = next(p for p in fig.panels if p.title == "rHFL")
    place = rec.trajectory["reflex_terms"][:, 1, R.TERMS.index("place")]
    assert np.array_equal(next(l.y for l in hfl.lines if l.label == "place"), np.maximum(place, 0))
    glu = next(p for p in fig.panels if p.title == "rGLU")
    assert np.array_equal(next(l.y for l in glu.lines if l.label == "place"), np.maximum(-place, 0))
    names = list(run.geometry()["muscle_names"])
    assert np.array_equal(hfl.lines[0].y, rec.trajectory["excitation"][:, names.index("rHFL")])
    assert "reflexes" in plots.rollout_kinds(run)
    plots.draw(fig, tmp_path / "r.png")
    simulate(str(gait), actuation="wang2012", duration=0.1, out=tmp_path / "e.h5", groups=["excitations"])
    with pytest.raises(MusclegaitError, match="needs the reflex_terms channel group"):
        plots.reflexes_figure(Run(tmp_path / "e.h5"), 0)
