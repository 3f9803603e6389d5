"""Ground contact of one biped, compiled (= simkit.contact.contact_forces, to rounding): the
contact spheres' Hunt–Crossley normal force and regularised Coulomb friction, on the plane y = 0
or on a ground frame. `contact_tables(model)` is its compiled model; `contact_forces_batch` is for
tests and benchmarks."""
from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from simkit.compiled.cache import kernel
from simkit.kinematics_kernel import kin_row


_f = lambda a: np.ascontiguousarray(a, dtype=np.float64)
_i = lambda a: np.ascontiguousarray(a, dtype=np.int64)

ContactTables = namedtuple("ContactTables", [
    "sphere_body",     # (ns,) int64 body of each contact sphere
    "sphere_pos",      # (ns, 3) its centre in the body frame
    "sphere_radius",   # (ns,)
    "sphere_foot",     # (ns,) int64 0 left, 1 right, -1 not a foot
    "hertz",           # (ns,) (4/3) k sqrt(r k), k = E^(2/3) / 2: f_hertz = hertz depth^1.5
    "diss15",          # float 1.5 * dissipation
    "mu_static",       # float the model's friction (the default ground)
    "mu_dynamic",      # float
    "mu_viscous",      # float
    "v_transition",    # float
    "max_friction_damping",   # float
])


def contact_tables(model) -> ContactTables:
    """The compiled model of `contact_forces` (model.sphere_*, model.contact)."""
    p = model.contact
    k = 0.5 * p["stiffness"] ** (2.0 / 3.0)
    r = _f(model.sphere_radius)
    return ContactTables(
        sphere_body=_i(model.sphere_body), sphere_pos=_f(model.sphere_pos), sphere_radius=r,
        sphere_foot=_i(model.sphere_foot), hertz=_f((4.0 / 3.0) * k * np.sqrt(r * k)),
        diss15=float(1.5 * p["dissipation"]), mu_static=float(p["mu_static"]),
        mu_dynamic=float(p["mu_dynamic"]), mu_viscous=float(p["mu_viscous"]),
        v_transition=float(p["v_transition"]), max_friction_damping=float(p["max_friction_damping"]))


@kernel
def _law(T, n, depth, v0, v1, v2, mu_s, mu_d):
    """(F0, F1, F2): force of the plane y = 0 on sphere n, `depth` deep, moving at v (local
    frame). = simkit.contact._law."""
    fh = T.hertz[n] * depth ** 1.5
    fn = fh * (1.0 + T.diss15 * (-v1))
    if fn < 0.0:                                 # max(., 0), nan kept
        fn = 0.0
    vs = math.sqrt(((v0 * v0 + 0.0) + v2 * v2) + 1e-12)
    vtr = mu_s * fn / T.max_friction_damping
    if vtr < T.v_transition:
        vtr = T.v_transition
    vr = vs / vtr
    m = 1.0 if vr > 1.0 else vr
    mu = m * (mu_d + 2.0 * (mu_s - mu_d) / (1.0 + vr * vr)) + T.mu_viscous * vs
    g = -(fn * mu / vs)
    return g * v0, fn, g * v2


@kernel(inline="always")
def _plane(T, has_ground, g_rot, g_origin, mu_s, mu_d):
    """(n0, n1, n2, h0, mu_s, mu_d): the ground plane's normal and height along it, and its
    friction (without a ground frame: the plane y = 0, unused normal, the model's friction)."""
    if has_ground:
        n0, n1, n2 = g_rot[0, 1], g_rot[1, 1], g_rot[2, 1]
        return n0, n1, n2, (g_origin[0] * n0 + g_origin[1] * n1) + g_origin[2] * n2, mu_s, mu_d
    return 0.0, 0.0, 0.0, 0.0, T.mu_static, T.mu_dynamic


@kernel(inline="always")
def _sphere_centre(T, n, K):
    """Sphere n's centre in the world: pos_b + R_b l."""
    b = T.sphere_body[n]
    R, pos = K.R, K.pos
    l0, l1, l2 = T.sphere_pos[n, 0], T.sphere_pos[n, 1], T.sphere_pos[n, 2]
    return (pos[b, 0] + (R[b, 0, 0] * l0 + R[b, 0, 1] * l1 + R[b, 0, 2] * l2),
            pos[b, 1] + (R[b, 1, 0] * l0 + R[b, 1, 1] * l1 + R[b, 1, 2] * l2),
            pos[b, 2] + (R[b, 2, 0] * l0 + R[b, 2, 1] * l1 + R[b, 2, 2] * l2))


@kernel(inline="always")
def _force_in_ground_frame(T, n, depth, u0, u1, u2, g_rot, mu_s, mu_d):
    """The law in the ground frame: the velocity rotated in (R^T u), the force out (R L);
    returns the world force and the normal force."""
    a0 = g_rot[0, 0] * u0 + g_rot[1, 0] * u1 + g_rot[2, 0] * u2
    a1 = g_rot[0, 1] * u0 + g_rot[1, 1] * u1 + g_rot[2, 1] * u2
    a2 = g_rot[0, 2] * u0 + g_rot[1, 2] * u1 + g_rot[2, 2] * u2
    L0, L1, L2 = _law(T, n, depth, a0, a1, a2, mu_s, mu_d)
    return (g_rot[0, 0] * L0 + g_rot[0, 1] * L1 + g_rot[0, 2] * L2,
            g_rot[1, 0] * L0 + g_rot[1, 1] * L1 + g_rot[1, 2] * L2,
            g_rot[2, 0] * L0 + g_rot[2, 1] * L1 + g_rot[2, 2] * L2, L1)


@kernel(inline="always")
def add_wrench(f_ext, b, x0, x1, x2, F0, F1, F2):
    """f_ext[b] += [x x F, F] (the force F at the world point x)."""
    f_ext[b, 0] += x1 * F2 - x2 * F1
    f_ext[b, 1] += x2 * F0 - x0 * F2
    f_ext[b, 2] += x0 * F1 - x1 * F0
    f_ext[b, 3] += F0
    f_ext[b, 4] += F1
    f_ext[b, 5] += F2


@kernel(inline="always")
def _centres_of_pressure(has_ground, n0, n1, n2, h0, fy0, fy1, foot_cop):
    """foot_cop (2, 3) from its normal-force-weighted sums: divided by each foot's normal force
    (1 when unloaded) and put on the ground plane."""
    for k in range(2):
        fy = fy0 if k == 0 else fy1
        d = fy if fy > 1e-9 else 1.0
        c0, c1, c2 = foot_cop[k, 0] / d, foot_cop[k, 1] / d, foot_cop[k, 2] / d
        if has_ground:                           # onto the plane
            h = ((c0 * n0 + c1 * n1) + c2 * n2) - h0
            foot_cop[k, 0], foot_cop[k, 1], foot_cop[k, 2] = c0 - h * n0, c1 - h * n1, c2 - h * n2
        else:
            foot_cop[k, 0], foot_cop[k, 1], foot_cop[k, 2] = c0, 0.0, c2


@kernel
def contact_forces(T, K, has_ground, g_rot, g_origin, mu_s, mu_d, f_ext, foot_force, foot_cop):
    """Ground forces on one biped's contact spheres. K: its Kin; has_ground False: the plane
    y = 0 with the model's friction (g_rot, g_origin, mu_s, mu_d unused); True: the plane of
    the ground frame g_rot (3, 3) (columns: world x, normal, z), g_origin (3,), friction mu_s,
    mu_d (floats). Writes f_ext (nb, 6) spatial forces at the world origin [moment, force],
    foot_force (2, 3) total force on [left, right] foot + toes, foot_cop (2, 3) centres of
    pressure (world). = simkit.contact.contact_forces (Ground | None). Spheres not touching
    (depth exactly 0) are skipped: they add exact zeros there (on a diverged state with finite
    positions but non-finite velocities NumPy gets nan on every body instead: its one-hot
    matmul spreads a sphere's nan)."""
    f_ext[:] = 0.0
    foot_force[:] = 0.0
    foot_cop[:] = 0.0
    fy0 = 0.0
    fy1 = 0.0
    n0, n1, n2, h0, mu_s, mu_d = _plane(T, has_ground, g_rot, g_origin, mu_s, mu_d)
    V = K.V
    for n in range(T.sphere_body.shape[0]):
        b = T.sphere_body[n]
        r = T.sphere_radius[n]
        x0, x1, x2 = _sphere_centre(T, n, K)
        if has_ground:
            depth = r - (((x0 * n0 + x1 * n1) + x2 * n2) - h0)
        else:
            depth = r - x1
        if depth < 0.0:                          # max(., 0), nan kept
            depth = 0.0
        if depth == 0.0:
            continue
        if has_ground:                           # the contact point, halfway into the overlap
            e = r - 0.5 * depth
            x0, x1, x2 = x0 - e * n0, x1 - e * n1, x2 - e * n2
        else:
            x1 = x1 - (r - 0.5 * depth)
        w0, w1, w2 = V[b, 0], V[b, 1], V[b, 2]
        u0 = V[b, 3] + (w1 * x2 - w2 * x1)       # its velocity
        u1 = V[b, 4] + (w2 * x0 - w0 * x2)
        u2 = V[b, 5] + (w0 * x1 - w1 * x0)
        if has_ground:
            F0, F1, F2, fn = _force_in_ground_frame(T, n, depth, u0, u1, u2, g_rot, mu_s, mu_d)
        else:
            F0, F1, F2 = _law(T, n, depth, u0, u1, u2, mu_s, mu_d)
            fn = F1
        add_wrench(f_ext, b, x0, x1, x2, F0, F1, F2)
        ft = T.sphere_foot[n]
        if ft >= 0:
            foot_force[ft, 0] += F0
            foot_force[ft, 1] += F1
            foot_force[ft, 2] += F2
            foot_cop[ft, 0] += fn * x0
            foot_cop[ft, 1] += fn * x1
            foot_cop[ft, 2] += fn * x2
            if ft == 0:
                fy0 += fn
            else:
                fy1 += fn
    _centres_of_pressure(has_ground, n0, n1, n2, h0, fy0, fy1, foot_cop)


@kernel
def contact_forces_batch(T, KB, has_ground, g_rot, g_origin, mu_s, mu_d, f_ext, foot_force, foot_cop):
    """contact_forces of every biped: KB a batched Kin; g_rot (B, 3, 3), g_origin (B, 3),
    mu_s, mu_d (B,) (unused without ground); f_ext (B, nb, 6), foot_force, foot_cop (B, 2, 3)."""
    for b in range(f_ext.shape[0]):
        contact_forces(T, kin_row(KB, b), has_ground, g_rot[b], g_origin[b], mu_s[b], mu_d[b],
                       f_ext[b], foot_force[b], foot_cop[b])
