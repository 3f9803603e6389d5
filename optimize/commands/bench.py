"""`musclegait bench`: biped-steps per second per core of each engine (compiled and NumPy,
`simkit.engine`), side by side with MuJoCo (one thread) on the same biped exported to MJCF
(`optimize.bench.mujoco_peer`).

Rows: `passive` (the biped standing on its contact spheres, joints held by passive springs),
`fwalk` (torque-actuated SimBiCon fWalk, controller included), `muscle56` (fWalk with all 28
DOFs driven by the 56-muscle set) and `muscle56-elastic` (the same on Millard's elastic tendons,
muscle-56-elastic; its `of switching` column is its rate over muscle56's). Every row and the MuJoCo peer time the same start: the
standing second from the reference pose (passive), fWalk's start state (the walking rows), its
first `steps` steps. The walking rows are also compared with MuJoCo stepping one biped under
our controller at B = 1. Rates are per second of process CPU time (so other load on the
machine slows them less than wall time), one BLAS thread. The timings are interleaved: each of
--repeat rounds times MuJoCo, then every row once, and a row reports its median rate and its
ratio to MuJoCo of the same round (median and range over the rounds), with MuJoCo's own spread
over the rounds as the machine's noise."""
from __future__ import annotations

import math
import os
import statistics
import sys
import time
from pathlib import Path

from gaits.errors import MusclegaitError
from optimize.cli_values import at_least, dumps

SPRING_K, SPRING_B = 3000.0, 20.0
WALKING = ("fwalk", "muscle56", "muscle56-elastic")
MUJOCO_STEPS = 2000                  # the standing second at dt = 0.5 ms


def add_arguments(p):
    p.add_argument("--batch", default="1,16,64,256,1024", help="batch sizes (comma-separated)")
    p.add_argument("--steps", type=at_least(0), default=0,
                   help="steps per timing (default: ~1 s of CPU, at most the first second)")
    p.add_argument("--repeat", type=at_least(1), default=5,
                   help="interleaved rounds (MuJoCo, then each row once, per round); medians and "
                        "the ratios' range over the rounds are reported")
    p.add_argument("--kinds", default="passive,fwalk,muscle56",
                   help="rows to run: passive, fwalk, muscle56, muscle56-elastic")
    p.add_argument("--engines", default="compiled,numpy",
                   help="engines to time, comma-separated (compiled, numpy)")
    p.add_argument("--stages", action="store_true",
                   help="instead: microseconds of CPU per step of each stage (fWalk state), per batch size")
    p.add_argument("--json", action="store_true", help="one JSON object per row")


def _steps_for(B: int, requested: int, engine: str = "numpy") -> int:
    if requested:
        return requested
    if engine == "compiled":                 # ~10 µs a biped-step: ~0.5 s of CPU per timing
        return min(MUJOCO_STEPS, max(100, int(50000 / B)))
    return min(MUJOCO_STEPS, max(20, int(4000 / (1 + B / 8))))


def passive_model(engine: str | None = None):
    """The bench's passive biped: bipV2, every joint a spring–damper toward the reference pose
    (the MJCF peer gets the same joint springs)."""
    # import cost: NumPy and the simulator (~0.5 s), not for --help
    from gaits.library import load_biped
    from gaits.schema import JointActuation, MuscleSet
    from simkit import build
    biped = load_biped("bipV2")
    springs = MuscleSet("bench springs", (), tuple(JointActuation(j.name, "passive", SPRING_K)
                                                   for j in biped.joints))
    return build(biped, damping=SPRING_B, muscles=springs, engine=engine)


def spheres_touching(model, kin):
    """(B,) number of contact spheres reaching below the ground plane."""
    b = model.sphere_body
    y = kin.pos[:, b, 1] + (kin.R[:, b, 1, :] * model.sphere_pos).sum(-1)
    return (y < model.sphere_radius).sum(1)


def _timed_steps(model, params, q, qd, steps: int, count: bool = False):
    """(CPU seconds, mean spheres touching per biped or None) of `steps` steps of the model's
    engine (simkit.engine), in one call (count: one call per step, counting contacts)."""
    # import cost: NumPy and the simulator (~0.5 s), not for --help
    import numpy as np
    from simkit import engine
    sim = engine.start(model, params, q, qd)
    touching = []
    t0 = time.process_time()
    if count:
        for _ in range(steps):
            sim.run(1)
            touching.append(spheres_touching(model, sim.data.kin).mean())
    else:
        sim.run(steps)
    cpu = time.process_time() - t0
    assert np.isfinite(sim.data.q).all()
    return cpu, (float(np.mean(touching)) if count else None)


def bench_passive(B: int, steps: int, repeat: int, engine: str) -> dict:
    # import cost: NumPy and the simulator (~0.5 s), not for --help
    from simkit import Params
    from simkit.state import reference_state
    model = passive_model(engine)
    s = reference_state(model, B)
    _timed_steps(model, Params(), s.q, s.qd, 2)                # warm: per-model tables
    rates = [B * steps / _timed_steps(model, Params(), s.q, s.qd, steps)[0] for _ in range(repeat)]
    one = reference_state(model, 1)
    return {"steps_per_s": statistics.median(rates),
            "contacts": _timed_steps(model, Params(), one.q, one.qd, steps, count=True)[1]}


# the experiment whose failure criteria and objective terms a walking row's rollouts run
EXPERIMENTS_DIR = Path(__file__).resolve().parents[2] / "experiments"
EXPERIMENTS = {"torque": "fwalk_pd_cma.toml", "muscle-56": "fwalk_muscle56_cma.toml",
               "muscle-56-elastic": "fwalk_muscle56_cma.toml"}


def bench_walk(B: int, steps: int, repeat: int, engine: str, actuation: str = "torque") -> dict:
    """A `simkit.rollout` of B fWalk bipeds as an optimizer's worker runs it (observations every
    5 ms, the failure monitors and objective terms of the row's experiment in `experiments/`),
    less the time of a rollout of no step (compiling B controllers, the start state: not per
    step)."""
    # import cost: NumPy and the simulator (~0.5 s), not for --help
    from gaits.library import load_gait
    from optimize.actuation import build_model, muscle_set
    from optimize.experiment import load_experiment
    from optimize.failures import make_monitors
    from optimize.objectives import Accumulator
    from simkit import make_params, rollout
    from simkit.rollout import BATCH_LIMIT
    from simkit.state import from_gait_state
    gait = load_gait("fWalk")
    model = build_model(gait, muscle_set(gait, actuation), engine=engine)
    experiment = load_experiment(EXPERIMENTS_DIR / EXPERIMENTS[actuation])
    rollout(model, [gait.controller], 2 * model.dt)            # warm

    def cpu(n):                                    # in the worker's batches (BATCH_LIMIT)
        t0 = time.process_time()
        for s in range(0, B, BATCH_LIMIT):
            b = min(BATCH_LIMIT, B - s)
            rollout(model, [gait.controller] * b, n * model.dt,
                    monitors=make_monitors(experiment.failures, model),
                    accumulators=[Accumulator(experiment.objective, model, b)])
        return time.process_time() - t0
    rates = []
    for _ in range(repeat):
        per_steps = cpu(steps) - cpu(0)
        if per_steps <= 0:                         # within the clock's and the machine's noise
            raise MusclegaitError(f"bench: {steps} steps of fWalk took no measurable time beyond a "
                                  "rollout of no step; give more --steps")
        rates.append(B * steps / per_steps)
    s = from_gait_state(model, gait.controller.start)
    contacts = _timed_steps(model, make_params(model, [gait.controller]), s.q, s.qd, steps, count=True)[1]
    return {"steps_per_s": statistics.median(rates), "contacts": contacts}


ROWS = {"passive": bench_passive, "fwalk": bench_walk,
        "muscle56": lambda B, steps, repeat, engine: bench_walk(B, steps, repeat, engine, "muscle-56"),
        "muscle56-elastic": lambda B, steps, repeat, engine: bench_walk(B, steps, repeat, engine,
                                                                        "muscle-56-elastic")}


def bench_mujoco(repeat: int, walking: bool) -> dict | None:
    """MuJoCo's rows, or None without the mujoco package: bare (the passive biped's standing
    second) and, if `walking`, one fWalk biped under our controller."""
    try:
        import mujoco  # noqa: F401
    except ImportError:
        return None
    # import cost: NumPy and the simulator (~0.5 s), not for --help
    from gaits.library import load_gait
    from optimize.bench import mujoco_peer
    from simkit.state import reference_state
    model = passive_model()
    out = {"bare": mujoco_peer.bare(model, reference_state(model).q[0], MUJOCO_STEPS, repeat,
                                    stiffness=SPRING_K, damping=SPRING_B)}
    if walking:
        out["control"] = mujoco_peer.with_controller(load_gait("fWalk"), MUJOCO_STEPS, repeat)
    return out


def bench_stages(B: int, repeat: int) -> dict:
    """Median-of-`repeat` µs of CPU per call of each stage of a step, on fWalk's start state."""
    # import cost: NumPy and the simulator (~0.5 s), not for --help
    import numpy as np
    from gaits.library import load_gait
    from simkit import build, contact, control, dynamics, integrator, kinematics, passive
    from simkit.actuation import torque_forces
    from simkit.state import from_gait_state
    gait = load_gait("fWalk")
    model = build(gait)
    s = from_gait_state(model, gait.controller.start, B)
    spec, params = control.compile_controllers(model, [gait.controller] * B)
    cstate = control.init_control(spec, params, B)
    kin = kinematics.forward_kinematics(model, s.q, s.qd)
    com, com_vel = kinematics.center_of_mass(model, kin)
    foot = np.zeros((B, 2, 3))
    cin = control.ControlInputs(kin.quat, kin.omega, kin.pos, com, com_vel, foot, kin.R)
    tau, f = np.zeros((B, model.nv)), np.zeros((B, model.nb, 6))
    torque = np.zeros((B, model.nj, 3))
    stages = {
        "kinematics": lambda: kinematics.forward_kinematics(model, s.q, s.qd),
        "controller": lambda: (control.compute_torques(spec, params, cstate, cin, targets=False),
                               control.advance_control(spec, params, cstate, foot, model.dt)),
        "actuation": lambda: torque_forces(model, kin, torque),
        "contact": lambda: contact.contact_forces(model, kin),
        "limits": lambda: passive.joint_limit_forces(model, s.q, s.qd, kin),
        "aba": lambda: dynamics.aba(model, kin, tau, f),
        "integrate": lambda: integrator.integrate(model, s.q, s.qd, tau, model.dt),
    }
    n = max(5, int(300 / (1 + B / 16)))
    out = {"batch": B, "engine": "numpy"}
    return {**out, **_time_calls(stages, n, repeat)}


def _time_calls(calls: dict, n: int, repeat: int) -> dict:
    """{name: median over `repeat` timings of µs of CPU per call} of n calls each (one first, untimed)."""
    out = {}
    for name, fn in calls.items():
        fn()
        times = []
        for _ in range(repeat):
            t0 = time.process_time()
            for _ in range(n):
                fn()
            times.append((time.process_time() - t0) / n * 1e6)
        out[name] = statistics.median(times)
    return out


def blas_kernel() -> dict:
    """The BLAS NumPy runs (threadpoolctl): library, its kernel (OpenBLAS' core type, which
    OPENBLAS_CORETYPE overrides), threads; and the OPENBLAS_* settings of the environment."""
    from threadpoolctl import threadpool_info
    blas = [i for i in threadpool_info() if i.get("user_api") == "blas"]
    env = {k: v for k, v in os.environ.items() if k in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE")}
    info = blas[0] if blas else {}
    return {"blas": info.get("internal_api"), "kernel": info.get("architecture"),
            "threads": info.get("num_threads"), "env": env}


def _print_kernel(show: bool) -> dict:
    k = blas_kernel()
    if show:
        env = ", ".join(f"{n}={v}" for n, v in k["env"].items()) or "OPENBLAS_CORETYPE, OPENBLAS_L2_SIZE unset"
        print(f"BLAS: {k['blas']} kernel {k['kernel']}, {k['threads']} thread(s); {env} "
              "(the compiled engine uses no BLAS)")
    return k


def bench_stages_compiled(B: int, repeat: int) -> dict:
    """Median-of-`repeat` µs of CPU per call of each compiled stage kernel over B bipeds (its
    batch wrapper, called from Python: at small B the call's ~5–20 µs of argument unpacking is
    most of it; the step calls the kernels from compiled code), fWalk's start state; `muscles`:
    the 56-muscle set's stage."""
    # import cost: NumPy, the simulator and Numba (~1.2 s), not for --help
    import numpy as np
    from gaits.library import load_gait
    from optimize.actuation import build_model, muscle_set
    from simkit import control, make_params
    from simkit import dynamics_kernel as aba, kinematics_kernel as kin
    from simkit.control import kernel as simbicon
    from simkit.muscle import kernel as muscles
    from simkit import actuation_kernel as cka, contact_kernel as ckc
    from simkit import integrator_kernel as cki, passive_kernel as ckp
    from simkit.compiled import cache
    from simkit.state import from_gait_state
    cache.enable()                                   # the kernels are called here directly
    gait = load_gait("fWalk")
    model = build_model(gait, muscle_set(gait, "muscle-56"), engine="compiled")
    s = from_gait_state(model, gait.controller.start, B)
    q, qd = s.q.copy(), s.qd.copy()
    params = make_params(model, [gait.controller] * B)
    cstate = control.init_control(params.control_spec, params.control, B)
    KT, CT, CB = kin.kin_tables(model), simbicon.control_tables(params.control_spec), \
        simbicon.control_params(params.control_spec, params.control)
    KB = kin.make_kin_batch(model, B)
    kin.forward_kinematics_batch(KT, q, qd, KB)
    foot, cop, f = np.zeros((B, 2, 3)), np.zeros((B, 2, 3)), np.zeros((B, model.nb, 6))
    tau, qdd, torque = np.zeros((B, model.nv)), np.zeros((B, model.nv)), np.zeros((B, model.nj, 3))
    G0, G1 = np.zeros((B, 3, 3)), np.zeros((B, 3))
    AT, AW, CW = aba.aba_tables(model), aba.make_aba_work(model), simbicon.make_control_work(CT)
    MT = muscles.muscle_tables(model.muscles)
    MU = muscles.muscle_record(MT, params.muscle, B)
    mout = np.zeros((B, muscles.N_OUTPUTS, MT.nm))
    strength = np.ascontiguousarray(cstate.strength)
    st, ph, sn = (np.ascontiguousarray(a) for a in (cstate.state, cstate.phase, cstate.stance))
    CTt, PT, TT, IT = (ckc.contact_tables(model), ckp.passive_tables(model),
                       cka.torque_tables(model), cki.integrate_tables(model))
    qi, qdi = q.copy(), qd.copy()
    stages = {
        "kinematics": lambda: kin.forward_kinematics_batch(KT, q, qd, KB),
        "controller": lambda: simbicon.compute_torques_batch(CT, CB, st, ph, sn, strength, KB, foot, torque,
                                                             np.zeros((B, model.nj, 4)), False, CW),
        "actuation": lambda: cka.torque_forces_batch(TT, KB, torque, tau),
        "muscles": lambda: muscles.muscle_step_batch(MT, MU.P, MU.S, MU.E, KB, torque, model.dt, f, mout, MU.W),
        "contact": lambda: ckc.contact_forces_batch(CTt, KB, False, G0, G1, G1[:, 0], G1[:, 0], f, foot, cop),
        "limits": lambda: ckp.passive_forces_batch(PT, q, qd, KB, tau),
        "aba": lambda: aba.aba_batch(AT, KB, tau, f, AW, qdd),
        "integrate": lambda: cki.integrate_batch(IT, qi, qdi, np.zeros_like(qdd), model.dt),
    }
    n = max(5, int(3000 / (1 + B / 4)))
    out = {"batch": B, "engine": "compiled"}
    return {**out, **_time_calls(stages, n, repeat)}


def run(args) -> int:
    from threadpoolctl import threadpool_limits
    with threadpool_limits(1):                       # per core: one BLAS thread
        return _run(args)


def _run(args) -> int:
    try:
        batches = [int(b) for b in args.batch.split(",")]
    except ValueError:
        raise MusclegaitError(f"--batch {args.batch!r}: expected integers like 1,16,64") from None
    if min(batches) < 1:
        raise MusclegaitError(f"--batch {args.batch!r}: batch sizes must be >= 1")
    kinds = args.kinds.split(",")
    for k in kinds:
        if k not in ROWS:
            raise MusclegaitError(f"--kinds: unknown row {k!r} ({', '.join(ROWS)})")
    # import cost: NumPy and the simulator (~0.5 s), not for --help
    from simkit.engine import check_engine, engine_of
    engines = [check_engine(e) for e in args.engines.split(",")]
    kernel = _print_kernel(not args.json)
    ready = None
    if "compiled" in engines:             # before any timing: compiling is not a step
        ready = engine_of("compiled").warm()
        if "muscle56-elastic" in kinds:       # its own stage combination
            ready = _warm_elastic(ready)
        if not args.json:
            how = "loaded from the cache" if ready["cached"] else "compiled now (cached for next time)"
            print(f"compiled engine: kernels ready in {ready['seconds']:.1f} s, {how}: {ready['cache']}")
    if args.stages:
        for B, eng in ((b, e) for e in engines for b in batches):
            row = (bench_stages_compiled if eng == "compiled" else bench_stages)(B, args.repeat)
            print(dumps(row) if args.json else
                  "  ".join(f"{k} {v:.1f}" if k not in ("batch", "engine") else f"{k}={v}"
                            for k, v in row.items()) + "  (µs)")
        return 0
    cases = [(k, e, b) for k in kinds for e in engines for b in batches]
    rounds = _interleaved(cases, args.repeat, args.steps, any(k in WALKING for k in kinds), not args.json)
    mj_rounds = [mj for mj, _ in rounds]
    mj = _mujoco_summary(mj_rounds)
    if not args.json:
        _print_mujoco(mj)
        print(f"{'kind':8} {'engine':8} {'batch':>6} {'steps/s':>10} {'contacts':>8} "
              f"{'vs mujoco (range)':>21} {'vs mujoco+ctrl':>14} {'of passive':>10} {'of switching':>12}")
    for kind, eng, B in cases:
        per = [results[kind, eng, B] for _, results in rounds]
        rates = [r["steps_per_s"] for r in per]
        row = {"kind": kind, "engine": eng, "batch": B, "steps": _steps_for(B, args.steps, eng),
               "rounds": len(rounds), "steps_per_s": statistics.median(rates),
               "steps_per_s_range": [min(rates), max(rates)], "contacts": per[0]["contacts"],
               "mujoco_steps_per_s": mj["bare"]["steps_per_s"] if mj else None,
               "mujoco_contacts": mj["bare"]["contacts"] if mj else None, "blas_kernel": kernel["kernel"]}
        row.update(_ratios(rates, [m["bare"]["steps_per_s"] for m in mj_rounds] if mj else None, "ratio"))
        if eng == "compiled":
            row["kernels_ready_s"], row["kernels_cached"] = ready["seconds"], ready["cached"]
        if kind in WALKING:
            ctrl = [m["control"]["steps_per_s"] for m in mj_rounds] if mj and "control" in mj else None
            row["mujoco_control_steps_per_s"] = statistics.median(ctrl) if ctrl else None
            row["ratio_control"] = _ratios(rates, ctrl, "r")["r"]
            row["of_passive"] = _ratios(rates, _rates(rounds, "passive", eng, B), "r")["r"]
        if kind == "muscle56-elastic":
            row["of_switching"] = _ratios(rates, _rates(rounds, "muscle56", eng, B), "r")["r"]
        if args.json:
            print(dumps(row), flush=True)
        else:
            lo, hi = row.get("ratio_range") or (None, None)
            span = f"{_fmt(row['ratio'])} ({_fmt(lo, 2)}-{_fmt(hi, 2)})" if lo is not None else "-"
            print(f"{kind:8} {eng:8} {B:6d} {row['steps_per_s']:10.0f} {row['contacts']:8.1f} "
                  f"{span:>21} {_fmt(row.get('ratio_control')):>14} "
                  f"{_fmt(row.get('of_passive')):>10} {_fmt(row.get('of_switching')):>12}", flush=True)
    return 0


def _interleaved(cases, rounds: int, steps: int, walking: bool, talk: bool) -> list:
    """`rounds` rounds of MuJoCo's timing then one timing of every case (ABAB...): a change in
    the machine's speed during the run reaches the peer and our rows alike, so their ratio per
    round holds still where either alone drifts. [(mujoco, {case: row result})] per round."""
    out = []
    for k in range(rounds):
        if talk:
            print(f"round {k + 1}/{rounds}: MuJoCo, then {len(cases)} rows", file=sys.stderr, flush=True)
        mj = bench_mujoco(1, walking)
        out.append((mj, {c: ROWS[c[0]](c[2], _steps_for(c[2], steps, c[1]), 1, c[1]) for c in cases}))
    return out


def _rates(rounds, kind: str, eng: str, B: int) -> list | None:
    """Another row's rate per round, or None when it did not run."""
    if (kind, eng, B) not in rounds[0][1]:
        return None
    return [results[kind, eng, B]["steps_per_s"] for _, results in rounds]


def _ratios(ours, peer, name: str) -> dict:
    """{name: median over the rounds of ours / peer of the same round, name_range: [min, max]}."""
    if not peer:
        return {name: None, f"{name}_range": None}
    r = [a / b for a, b in zip(ours, peer)]
    return {name: statistics.median(r), f"{name}_range": [min(r), max(r)]}


def _mujoco_summary(mj_rounds) -> dict | None:
    """MuJoCo's medians over the rounds, with the spread of its own rounds (the machine's noise)."""
    if not mj_rounds or mj_rounds[0] is None:
        return None
    out = {}
    for key in mj_rounds[0]:
        rates = [m[key]["steps_per_s"] for m in mj_rounds]
        out[key] = {**mj_rounds[0][key], "steps_per_s": statistics.median(rates),
                    "range": [min(rates), max(rates)]}
    return out


def _warm_elastic(ready: dict) -> dict:
    """`ready` with the elastic-tendon walk's kernels made ready too (seconds added)."""
    # import cost: NumPy and the simulator (~0.5 s), not for --help
    from gaits.library import load_gait
    from gaits.muscles import load_muscles
    from simkit.build import build
    from simkit.engine import engine_of
    gait = load_gait("fWalk")
    model = build(gait, muscles=load_muscles("muscle-56-elastic", gait.biped), engine="compiled")
    more = engine_of("compiled").warm(model, [gait.controller])
    return {**ready, "seconds": ready["seconds"] + more["seconds"],
            "cached": ready["cached"] and more["cached"]}


def _fmt(x, digits: int = 3) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def _print_mujoco(mj) -> None:
    if mj is None:
        print("MuJoCo not installed (pip install -e '.[bench]'): no ratios")
        return
    b = mj["bare"]
    print(f"MuJoCo mj_step, passive biped, standing second: {b['steps_per_s']:.0f} steps/s "
          f"(its rounds {b['range'][0]:.0f}-{b['range'][1]:.0f}: the machine's noise), "
          f"{b['contacts']:.1f} contacts")
    if "control" in mj:
        c = mj["control"]
        print(f"MuJoCo + our SimBiCon controller per step (B = 1), fWalk's first second: "
              f"{c['steps_per_s']:.0f} steps/s, {c['contacts']:.1f} contacts, {c['distance']:.2f} m walked")
