"""Per-biped conditions of a rollout (a robust-optimization scenario, as the simulator sees it):
pushes, desired heading and a turn, ground slope and friction, noise on the start state.

`realize(model, conditions, start)` turns one Conditions per biped into the Params fields
(pushes, ground, turns, the desired headings) and the start states: noised (seeded, so every
candidate of a scenario starts from the same perturbed state), then placed on the ground plane.
The plane passes through the point of the flat ground below each start pelvis, and the start
state is turned about that point with the plane, so every body stands on the slope as it stood
on flat ground (a 3° plane through the origin would sink one foot of fWalk's start 14 mm)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simkit import spatial
from simkit.contact import Ground
from simkit.forces import Push, Pushes
from simkit.integrator import integrate
from simkit.kinematics import forward_kinematics
from simkit.params import Turns
from simkit.types import Model, State


@dataclass(frozen=True)
class Conditions:
    """One biped's conditions. Angles in rad; heading 0 faces +z."""
    pushes: tuple[Push, ...] = ()
    heading: float = 0.0                      # desired heading from the start
    turn: tuple[float, float] | None = None   # (time s, desired heading from then on)
    slope: float = 0.0                        # angle of the ground plane to the horizontal
    slope_direction: float = 0.0              # the uphill direction about +y (0 = +z)
    friction: float | None = None             # μ, static = dynamic; None: the model's
    noise: tuple[float, float, int] | None = None   # (q std rad, qd std, seed): start state

    @property
    def on_flat_ground(self) -> bool:
        return self.slope == 0.0 and self.friction is None


def realize(model: Model, conditions, start: State) -> tuple[State, dict, np.ndarray]:
    """(start states, Params fields {pushes, ground, turns}, desired headings (B,)) of B bipeds
    under `conditions` (B Conditions) from `start` (B rows)."""
    conditions = list(conditions)
    heading = np.array([c.heading for c in conditions], float)
    turns = None
    if any(c.turn is not None for c in conditions):
        turns = Turns(np.array([np.inf if c.turn is None else c.turn[0] for c in conditions]),
                      np.array([c.heading if c.turn is None else c.turn[1] for c in conditions]))
    q, qd = start.q.copy(), start.qd.copy()
    for b, c in enumerate(conditions):
        if c.noise is not None:
            q[b], qd[b] = _noised(model, q[b], qd[b], *c.noise)
            q[b, 1] += max(0.0, _lowest(model, start.q[b]) - _lowest(model, q[b]))
    ground = None
    if not all(c.on_flat_ground for c in conditions):
        ground = _ground(model, conditions, q)
        q, qd = _onto(ground, q, qd)
    fields = {"pushes": Pushes.per_biped(model, [c.pushes for c in conditions]),
              "ground": ground, "turns": turns}
    return State(q=q, qd=qd, t=start.t), fields, heading


def _noised(model: Model, q, qd, q_std: float, qd_std: float, seed: int):
    """One start state (nq,), (nv,) with Gaussian noise: q_std rad on every joint DOF (not the
    free root, which would lift or sink the feet), qd_std on every velocity; `realize` then
    lifts it so that no foot starts lower than the unnoised state's (`_lowest`)."""
    rng = np.random.default_rng(seed)
    dq = np.zeros(model.nv)
    dq[6:] = rng.normal(0.0, q_std, model.nv - 6)
    dqd = rng.normal(0.0, qd_std, model.nv)
    q, _ = integrate(model, q[None], dq[None], np.zeros((1, model.nv)), 1.0)   # q ⊕ dq
    return q[0], qd + dqd


def _lowest(model: Model, q) -> float:
    """Height (m) of the lowest contact probe of state q (nq,): noise on the joints must not
    push a foot into the ground (0.02 rad sank one 1.2 cm, and the soft contact's force then
    diverged within a step), so the noised state is lifted to the unnoised one's lowest point."""
    kin = forward_kinematics(model, q[None], np.zeros((1, model.nv)))
    b = model.probe_body
    y = kin.pos[0, b, 1] + (kin.R[0, b, 1, :] * model.probe_pos).sum(-1) - model.probe_radius
    return float(y.min())


def _ground(model: Model, conditions, q) -> Ground:
    slope = np.array([c.slope for c in conditions], float)
    direction = np.array([c.slope_direction for c in conditions], float)
    origin = q[:, :3].copy()
    origin[:, 1] = 0.0
    mu_s = np.array([model.contact["mu_static"] if c.friction is None else c.friction for c in conditions])
    mu_d = np.array([model.contact["mu_dynamic"] if c.friction is None else c.friction for c in conditions])
    return Ground.tilted(slope, direction, origin, mu_s, mu_d)


def _onto(ground: Ground, q, qd):
    """Start states turned about each plane's origin with the plane: the root position,
    orientation and world velocity rotate; its body-frame angular velocity and the joints stay."""
    R = ground.rotation
    q, qd = q.copy(), qd.copy()
    arm = q[:, :3] - ground.origin               # p + (R arm - arm): exact for a level plane
    q[:, :3] += np.einsum("bij,bj->bi", R, arm) - arm
    q[:, 3:7] = spatial.quat_mul(ground.quat, q[:, 3:7])
    qd[:, :3] = np.einsum("bij,bj->bi", R, qd[:, :3])
    return q, qd
