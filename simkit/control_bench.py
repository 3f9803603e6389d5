"""Per-step cost of the SimBiCon controller alone, on synthetic kinematics.

    python -m simkit.control_bench [--gait fWalk] [--steps 2000] [B ...]      (default B: 1 16 64 256)

One "step" = compute_torques (with the recorded targets, as a recording step) + advance_control.
The time is the best of several repeats of process CPU time, so other load on the machine
inflates it less. No physics is involved: the inputs are random but plausible orientations,
angular velocities and foot loads.
"""
from __future__ import annotations

import argparse
import time
from types import SimpleNamespace

import numpy as np


def synthetic_kinematics(nb: int, B: int, seed: int = 0) -> SimpleNamespace:
    rng = np.random.default_rng(seed)
    rv = rng.normal(scale=0.3, size=(B, nb, 3))
    ang = np.linalg.norm(rv, axis=-1, keepdims=True)
    quat = np.concatenate((np.cos(ang / 2), np.sin(ang / 2) * rv / np.maximum(ang, 1e-12)), -1)
    pos = rng.normal(scale=0.2, size=(B, nb, 3))
    pos[:, 0, 1] = 1.0
    ff = np.zeros((B, 2, 3))
    ff[:, :, 1] = rng.uniform(0, 400, size=(B, 2))
    return SimpleNamespace(body_quat=quat, body_omega=rng.normal(size=(B, nb, 3)), body_pos=pos,
                           com=pos[:, 0].copy(), com_vel=rng.normal(scale=0.5, size=(B, 3)),
                           foot_force=ff)


def bench(gait: str = "fWalk", batch=(1, 16, 64, 256), steps: int = 2000, repeats: int = 7):
    """Returns [(B, seconds per step)]."""
    from gaits.library import load_gait
    from simkit.build import build
    from simkit.control import advance_control, compile_controllers, compute_torques, init_control

    g = load_gait(gait)
    model = build(g)
    out = []
    for B in batch:
        spec, params = compile_controllers(model, [g.controller] * B)
        cs = init_control(spec, params)
        kin = synthetic_kinematics(model.nb, B)
        n = max(20, steps // max(1, B // 16))
        best = float("inf")
        for _ in range(repeats):
            t = time.process_time()
            for _ in range(n):
                compute_torques(spec, params, cs, kin)
                cs, _ = advance_control(spec, params, cs, kin.foot_force, model.dt)
            best = min(best, (time.process_time() - t) / n)
        out.append((B, best))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("batch", nargs="*", type=int, default=[1, 16, 64, 256])
    ap.add_argument("--gait", default="fWalk")
    ap.add_argument("--steps", type=int, default=2000)
    a = ap.parse_args(argv)
    for B, s in bench(a.gait, a.batch, a.steps):
        print(f"B={B:5d}  {s * 1e6:9.1f} us/step  {s * 1e6 / B:8.2f} us/biped-step")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
