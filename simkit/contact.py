"""Ground contact: smoothed Hunt–Crossley spheres against the plane y = 0 (after Simbody's
SmoothSphereHalfSpaceForce, Sherman et al. 2011; Falisse et al. 2019), with a Stribeck-like friction.

The Hertz term uses max(x, 0)^1.5 instead of sqrt(x² + cf)^1.5 so a stiff ground does not hold
the body up above the plane (the smoothing constant cf alone gives a resting sphere a force).

A batch may instead stand on per-biped ground planes with their own friction (`Ground`, in
`Params.ground`, from a scenario's slope and friction): the same law is evaluated in each
biped's ground frame, where the plane is y = 0, and its forces turned back to the world."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simkit import batch, spatial
from simkit.kinematics import Kinematics
from simkit.types import Model

DEFAULTS = {
    "stiffness": 5e7,      # E (N/m²): ~1 mm penetration per 100 N on a 1 cm sphere
    "dissipation": 2.0,    # c (s/m), Hunt–Crossley
    "mu_static": 0.8,
    "mu_dynamic": 0.8,
    "mu_viscous": 0.0,
    "v_transition": 0.1,   # m/s: slip speed at which friction reaches mu_static
    "max_friction_damping": 3000.0,   # N s/m per sphere: keeps explicit Euler stable on light feet
}


@dataclass(frozen=True, eq=False)
class Ground:
    """Per-biped ground planes and friction (leading axis B). Biped b's ground frame has its
    origin at origin[b] and orientation quat[b] (rotation[b]: columns are the world directions
    of the frame's x, y = plane normal, z), so world = origin + rotation @ local and the plane
    is local y = 0."""
    quat: np.ndarray              # (B, 4) ground frame -> world
    rotation: np.ndarray          # (B, 3, 3) the same rotation
    origin: np.ndarray            # (B, 3) a point of the plane, world
    mu_static: np.ndarray         # (B,)
    mu_dynamic: np.ndarray        # (B,)

    @staticmethod
    def tilted(slope, direction, origin, mu_static, mu_dynamic) -> "Ground":
        """Planes through `origin` (B, 3) rising at `slope` (B,) rad toward the horizontal
        `direction` (B,) (rad about +y, 0 = +z): +y turned about the horizontal axis across
        the uphill direction."""
        direction = np.asarray(direction, float)
        axis = np.stack((np.cos(direction), np.zeros_like(direction), -np.sin(direction)), -1)
        quat = spatial.axis_angle_quat(axis, -np.asarray(slope, float))
        return Ground(quat, spatial.quat_to_mat(quat), np.asarray(origin, float),
                      np.asarray(mu_static, float), np.asarray(mu_dynamic, float))

    @property
    def normal(self) -> np.ndarray:
        """(B, 3) unit normal of each plane, world."""
        return self.rotation[:, :, 1]

    def take(self, rows) -> "Ground":
        return batch.take(self, rows)

    def height(self, x: np.ndarray) -> np.ndarray:
        """(B, n) height of world points x (B, n, 3) above each plane. (n·x − n·origin, not
        n·(x − origin): on a level plane this is x's y exactly, as on the default ground.)"""
        n = self.normal
        return (x * n[:, None]).sum(-1) - (self.origin * n).sum(-1)[:, None]

    def heading(self, quat: np.ndarray) -> np.ndarray:
        """(B,) heading of orientations quat (B, 4) about each plane's normal, in its frame
        (on flat ground: spatial.heading_angle)."""
        return spatial.heading_angle(spatial.quat_mul(spatial.quat_conj(self.quat), quat))


def _law(p, depth, vel, r, mu_static, mu_dynamic):
    """Forces (B, ns, 3) of the plane y = 0 on spheres `depth` deep moving at `vel` (B, ns, 3)."""
    k = 0.5 * p["stiffness"] ** (2.0 / 3.0)
    f_hertz = (4.0 / 3.0) * k * np.sqrt(r * k) * depth ** 1.5
    v_n = -vel[..., 1]
    f_n = np.maximum(f_hertz * (1.0 + 1.5 * p["dissipation"] * v_n), 0.0)
    v_t = vel.copy()
    v_t[..., 1] = 0.0
    v_s = np.sqrt((v_t * v_t).sum(-1) + 1e-12)
    # below the transition speed friction is viscous, mu f_n / v_trans; widen the transition
    # where that damping would exceed what explicit Euler tolerates on a light foot
    v_trans = np.maximum(p["v_transition"], mu_static * f_n / p["max_friction_damping"])
    v_r = v_s / v_trans
    mu = np.minimum(v_r, 1.0) * (mu_dynamic + 2.0 * (mu_static - mu_dynamic) / (1.0 + v_r * v_r)) \
        + p["mu_viscous"] * v_s
    F = -(f_n * mu / v_s)[..., None] * v_t
    F[..., 1] = f_n
    return F


def contact_forces(model: Model, kin: Kinematics, ground: Ground | None = None):
    """Forces of the ground (the plane y = 0, or each biped's `ground`) on the contact spheres.

    Returns f_ext (B, nb, 6) spatial forces at the world origin, foot_force (B, 2, 3) the total
    force on [left, right] foot + toes, foot_cop (B, 2, 3) the centres of pressure (world)."""
    p = model.contact
    b = model.sphere_body
    R = kin.R[:, b]
    centre = kin.pos[:, b] + (R @ model.sphere_pos[..., None])[..., 0]
    r = model.sphere_radius
    V = kin.V[:, b]
    if ground is None:
        depth = np.maximum(r - centre[..., 1], 0.0)             # (B, ns) penetration x
        point = centre.copy()
        point[..., 1] -= r - 0.5 * depth                        # midway in the indentation
        vel = V[..., 3:] + spatial.cross(V[..., :3], point)
        F = _law(p, depth, vel, r, p["mu_static"], p["mu_dynamic"])
        fn = F[..., 1:2]
    else:                  # in world coordinates but along the normal, so a level plane is exact
        depth = np.maximum(r - ground.height(centre), 0.0)
        point = centre - (r - 0.5 * depth)[..., None] * ground.normal[:, None]
        vel = V[..., 3:] + spatial.cross(V[..., :3], point)
        vel = np.einsum("bji,bnj->bni", ground.rotation, vel)   # in the ground frame
        F_local = _law(p, depth, vel, r, ground.mu_static[:, None], ground.mu_dynamic[:, None])
        fn = F_local[..., 1:2]
        F = np.einsum("bij,bnj->bni", ground.rotation, F_local)
    f_sph = np.concatenate((spatial.cross(point, F), F), axis=-1)
    f_ext = model.sphere_to_body @ f_sph
    foot = model.sphere_to_foot
    foot_force = foot @ F
    fy = (foot_force if ground is None else foot @ F_local)[..., 1]     # normal force per foot
    cop = (foot @ (fn * point)) / np.where(fy > 1e-9, fy, 1.0)[..., None]
    if ground is None:
        cop[..., 1] = 0.0
    else:                                                       # onto the plane
        cop = cop - ground.height(cop)[..., None] * ground.normal[:, None]
    return f_ext, foot_force, cop


def ground_touch(model: Model, kin: Kinematics, ground: Ground | None = None) -> np.ndarray:
    """(B, nb) bool: some collision shape of the body reaches below the ground (the plane
    y = 0, or each biped's `ground`)."""
    b = model.probe_body
    if ground is None:                        # the plane y = 0: the probes' heights alone
        y = kin.pos[:, b, 1] + (kin.R[:, b, 1, :] * model.probe_pos).sum(-1) - model.probe_radius
        return (y < 0.0).astype(float) @ model.probe_to_body > 0.0
    point = kin.pos[:, b] + (kin.R[:, b] * model.probe_pos[:, None, :]).sum(-1)
    below = ground.height(point) - model.probe_radius < 0.0
    return below.astype(float) @ model.probe_to_body > 0.0


def stage(model: Model, params, data):
    """Pipeline stage: data.f_contact (B, nb, 6), data.foot_force and data.foot_cop (B, 2, 3),
    against params.ground (None: the plane y = 0 with the model's friction)."""
    ground = None if params is None else params.ground
    data.f_contact, data.foot_force, data.foot_cop = contact_forces(model, data.kin, ground)
    return data
