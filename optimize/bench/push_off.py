"""The ankle's push-off: sagittal ankle power over the gait cycle, a muscle-driven gait against
subject01's trial.

    python -m optimize.bench.push_off [--gait fWalk --actuation muscle-56-elastic-damping-2 ...]
                                      [--duration 20] [--engine compiled] [--out FIG.png] [--json]

(--gait and --actuation may repeat, pairwise: one curve per gait, the mean of its two sides.)

Ours: the muscles' generalized force about each ankle's flexion DOF, tau = sum_m r_m F_m with
r_m = -dl_m/dq the moment arm (`simkit.muscle.generalized_arms` at the logged poses), times the
DOF's velocity, per kg of the biped's mass; the strides cut at the heel strikes of the logged
ground forces after `SETTLE` s (`storage.analysis`), each foot its own strides. subject01: the
ankle moment of OpenSim's inverse dynamics of the trial (`gaits/reference/subject01_walk1_id.sto`)
times the rate of its IK ankle angle, per kg of his body weight (the mean vertical ground force
over the stride / g), over his right stride (0.618-1.853 s; the inverse dynamics end at 1.6 s,
79 % of it, so the rest is not drawn). Both with dorsiflexion positive, so
the push-off is the positive peak of late stance (Winter 1991: ~3 W/kg at 50-55 % of the cycle in
normal walking)."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

import simkit
from gaits.library import load_gait
from gaits.muscles import load_muscles
from simkit import kinematics
from simkit.muscle import crossing_arms, generalized_arms, muscle_paths
from simkit.state import reference_state
from storage import analysis
from storage.interop import mot

SETTLE = 2.0
REFERENCE_ID = analysis.REFERENCE_DIR / "subject01_walk1_id.sto"
RIGHT_STRIDE = (0.618, 1.853)          # s: subject01's right heel strikes (gaits/reference/README.md)
ANKLES = ("lAnkle", "rAnkle")


def ankle_power(model, q, qd, force) -> np.ndarray:
    """(T, 2) the muscles' sagittal power at [left, right] ankle (W) at T samples of q, qd and
    the muscle forces (T, nm)."""
    mm = model.muscles
    kin = kinematics.forward_kinematics(model, q, qd)
    arms = generalized_arms(model, mm, kin, crossing_arms(mm, kin, muscle_paths(mm, kin)))
    tau = np.einsum("tmv,tm->tv", arms, force)                    # generalized forces (T, nv)
    dofs = [flexion_dof(model, n) for n in ANKLES]
    return tau[:, dofs] * qd[:, dofs]


def flexion_dof(model, joint: str) -> int:
    """The velocity index of a joint's flexion: its DOF whose axis is the lateral one (world x,
    bipV2's) at the reference pose."""
    s = reference_state(model, 1)
    kin = kinematics.forward_kinematics(model, s.q, s.qd)
    j = model.joint_names.index(joint)
    slots = [k for k in range(3) if model.dof_index[j, k] >= 0]
    return int(model.dof_index[j, max(slots, key=lambda k: abs(kin.S[0, j, 0, k]))])


def ours(gait_name: str, actuation: str, duration: float, engine: str) -> dict:
    """Mean ankle power curves (W/kg, 0-100 % of the cycle) per side of a rollout, and its
    distance and strides."""
    gait = load_gait(gait_name)
    model = simkit.build(gait, muscles=load_muscles(actuation, gait.biped), engine=engine)
    rec = simkit.Record(groups=("q_qd", "contact", "muscle_forces"), rate_hz=200.0)
    res = simkit.rollout(model, [gait.controller], duration, record=rec)[0]
    tr = res.trajectory
    t = tr["time"].astype(float)
    power = ankle_power(model, tr["q"].astype(float), tr["qd"].astype(float),
                        tr["muscle_force"].astype(float)) / float(model.body_mass.sum())
    events = analysis.force_events(t, tr["foot_force"][:, :, 1].astype(float))
    curves = {}
    for side, name in enumerate(("left", "right")):
        spans = analysis.strides(events, side, t, SETTLE)
        if spans:
            curves[name] = analysis.normalise(t, power[:, side], spans).mean(0)
    return {"curves": curves, "failure": res.failure or None, "distance_m": float(res.stats["distance"])}


def subject01() -> np.ndarray:
    """subject01's right ankle power over his right stride (W/kg, 0-100 %)."""
    ik, idyn, grf = (mot.read(p) for p in (analysis.REFERENCE_IK, REFERENCE_ID, analysis.REFERENCE_GRF))
    t_ik = ik.time
    rate = np.gradient(np.radians(ik.column("ankle_angle_r")), t_ik)
    t = idyn.time
    power = idyn.column("ankle_angle_r_moment") * np.interp(t, t_ik, rate)
    t_grf = grf.time
    a, b = RIGHT_STRIDE
    over = (t_grf >= a) & (t_grf <= b)
    fy = grf.column("ground_force_vy") + grf.column("1_ground_force_vy")
    mass = float(fy[over].mean()) / analysis.GRAVITY
    at = a + np.linspace(0.0, 1.0, analysis.POINTS) * (b - a)
    return np.where(at <= t[-1], np.interp(at, t, power), np.nan) / mass


def push_off(curve) -> dict:
    """The positive peak of late stance (30-75 % of the cycle) and the curve's lowest value (the
    absorption): W/kg and % of the cycle."""
    c = np.asarray(curve)
    window = slice(30, 76)
    k = int(np.nanargmax(c[window])) + 30
    return {"peak_w_per_kg": round(float(c[k]), 2), "peak_phase_pct": k,
            "min_w_per_kg": round(float(np.nanmin(c)), 2), "min_phase_pct": int(np.nanargmin(c))}


def plot(results: list, reference, out) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7.5, 4))
    p = np.arange(analysis.POINTS)
    ax.plot(p, reference, "k", lw=2.2, label="subject01 (ID x IK, right stride)")
    for r in results:
        curves = list(r["ours"]["curves"].values())
        ax.plot(p, np.mean(curves, 0), lw=1.5,
                label=f"{Path(r['gait']).stem} on {r['actuation']} (mean of both sides)")
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.set_xlabel("% of the gait cycle (0 = heel strike)")
    ax.set_ylabel("ankle power (W/kg), + = generation")
    ax.set_title("sagittal ankle power over the cycle")
    ax.legend(fontsize=7.5, loc="upper left")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gait", action="append", help="a gait name or file (default fWalk)")
    ap.add_argument("--actuation", action="append",
                    help="its muscle set (default muscle-56-elastic-damping-2)")
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--engine", default="compiled")
    ap.add_argument("--out", help="the figure (PNG)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    gaits = args.gait or ["fWalk"]
    sets = args.actuation or ["muscle-56-elastic-damping-2"] * len(gaits)
    if len(sets) != len(gaits):
        ap.error("give one --actuation per --gait")
    reference = subject01()
    results = [{"gait": g, "actuation": a, "ours": ours(g, a, args.duration, args.engine)}
               for g, a in zip(gaits, sets)]
    for r in results:
        summary = {"gait": r["gait"], "actuation": r["actuation"], "distance_m": r["ours"]["distance_m"],
                   "failure": r["ours"]["failure"], "subject01": push_off(reference),
                   **{side: push_off(c) for side, c in r["ours"]["curves"].items()}}
        print(json.dumps(summary) if args.json else "\n".join(f"{k}: {v}" for k, v in summary.items()))
    if args.out:
        plot(results, reference, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
