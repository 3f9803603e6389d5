"""Millard et al. 2013's damped equilibrium muscle-tendon unit (OpenSim's
Millard2012EquilibriumMuscle, fiber_damping 0.1), per muscle: the "elastic" tendon (compliant,
the fibre length its state) and the "inextensible" one (OpenSim's ignore_tendon_compliance).

Every function is elementwise over arrays of one shape (B bipeds x k muscles, or any): the
per-muscle parameters broadcast against the states, and no element's arithmetic depends on
another's (iterations stop per element), so a batch equals its single rows bit for bit and a
compiled kernel can mirror each function muscle by muscle.

Per muscle: Fmax (N), l_opt, l_slack (m), the pennation angle at l_opt alpha_opt, the fibre's
constant thickness (parallelogram height) w = l_opt sin(alpha_opt) (MuscleFixedWidthPennationModel:
sin(alpha) = w / l_CE, at most sin(acos 0.1)) and the shortest fibre l_min = max(f_L's first
knot 0.4441 l_opt, w / sin(acos 0.1)). Normalized: l~ = l_CE / l_opt, tendon l_T / l_slack,
fibre velocity v~ = v_CE / (l_opt v_max), forces / Fmax.

Fibre force (Millard 2013 eq. 8, the damped model): F_M = Fmax (a f_L(l~) f_V(v~) + f_PE(l~) +
beta v~); the tendon's force F_T = Fmax f_T(l_T / l_slack) with l_T = l_MTU - l_CE cos(alpha).
Compliant tendon: v~ solves F_M cos(alpha) = F_T (Newton's method in a bracket: the residual
increases with v~ since f_V' >= 0 and beta > 0), and l_CE advances by explicit Euler, l_CE +=
dt v~ l_opt v_max, kept >= l_min. A fibre at l_min that would shorten is clamped (v = 0, no fibre
force), as OpenSim's isFiberStateClamped. The force on the skeleton is F_T. Inextensible tendon:
l_T = l_slack, l_CE from the path, v_CE = v_MTU cos(alpha) (0 while the tendon is slack), and the
force F_M cos(alpha) >= 0."""
from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import numpy as np

from simkit.muscle.millard import DAMPING, FL, FPE, FT, FV, MAX_PENNATION, V_MAX, VELOCITY, evaluate

SIGNIFICANT = np.finfo(float).eps ** 0.875   # SimTK::SignificantReal
MAX_SIN = float(np.sin(MAX_PENNATION))
V_TOL = 1e-10                # |residual| in Fmax: OpenSim's tolerance of its fibre-velocity solve
L_TOL = 1e-12                # |residual| in Fmax of the static equilibrium
ITERATIONS = 100             # bracketed Newton: each step at least halves the bracket after a miss


class Fibre(NamedTuple):
    """What one evaluation gives, arrays of the states' shape."""
    force: np.ndarray           # F_T, the MTU's tension (N)
    fibre_length: np.ndarray    # l_CE (m)
    fibre_velocity: np.ndarray  # v_CE (m/s), negative = shortening
    force_length: np.ndarray    # f_L(l~)
    active_force: np.ndarray    # Fmax a f_L f_V (N), along the fibre
    passive_force: np.ndarray   # Fmax (f_PE + beta v~) (N), along the fibre: elastic + damping
    tendon_strain: np.ndarray   # l_T / l_slack - 1


def fibre_width(l_opt, alpha_opt):
    """w = l_opt sin(alpha_opt): the fibre's constant thickness."""
    return l_opt * np.sin(alpha_opt)


def shortest_fibre(l_opt, width):
    """l_min = max(SignificantReal, f_L's first knot l_opt, w / sin(alpha_max))."""
    return np.maximum(np.maximum(FL.x0 * l_opt, width / MAX_SIN), SIGNIFICANT)


def cos_pennation(l_ce, width):
    """cos(alpha) of a fibre of length l_CE >= l_min: sin(alpha) = w / l_CE, at most
    sin(alpha_max), and cos = sqrt(1 - sin^2) (the step needs only the cosine: no arcsin, no cos)."""
    s = np.minimum(width / l_ce, MAX_SIN)
    return np.sqrt(1.0 - s * s)


def pennation_angle(l_ce, width):
    """alpha (rad) of a fibre of length l_CE: what the record shows (`cos_pennation`'s angle)."""
    return np.arcsin(np.minimum(width / l_ce, MAX_SIN))


def damped_velocity(a, f_l, f_pe, f_t, cos_a):
    """(v~, f_V(v~)) solving (a f_L f_V(v~) + f_PE + beta v~) cos(alpha) = f_T (normalized).
    The residual is bracketed by v~ = (f_T / cos - f_PE - a f_L f_V,max) / beta (<= 0) and
    (f_T / cos - f_PE) / beta (>= 0); Newton from the linearization at v~ = 0 (f_V(0) = 1, slope
    f_V'(0)), a step leaving the bracket replaced by bisection, to |residual| <= V_TOL."""
    target = f_t / cos_a - f_pe
    af = a * f_l
    lo = (target - af * FV.y1) / DAMPING
    hi = target / DAMPING
    v = np.minimum(np.maximum((target - af) / (af * VELOCITY["dydx_iso"] + DAMPING), lo), hi)
    fv = np.ones_like(v)
    active = np.ones(v.shape, bool)
    for _ in range(ITERATIONS):
        fv_now, dfv = evaluate(FV, v)
        fv = np.where(active, fv_now, fv)
        r = (af * fv_now + f_pe + DAMPING * v) * cos_a - f_t
        active &= np.abs(r) > V_TOL
        if not active.any():
            break
        lo = np.where(active & (r < 0), v, lo)
        hi = np.where(active & (r > 0), v, hi)
        step = v - r / ((af * dfv + DAMPING) * cos_a)
        inside = (step > lo) & (step < hi)
        v = np.where(active, np.where(inside, step, 0.5 * (lo + hi)), v)
    return v, fv


def compliant(a, l_ce, l_mtu, fmax, l_opt, l_slack, width, l_min) -> Fibre:
    """The elastic tendon at fibre length l_CE (the state, >= l_min): forces, and the fibre
    velocity that keeps fibre and tendon in (damped) equilibrium."""
    cos_a = cos_pennation(l_ce, width)
    ln = l_ce / l_opt
    f_l = evaluate(FL, ln)[0]
    f_pe = evaluate(FPE, ln)[0]
    tendon = (l_mtu - l_ce * cos_a) / l_slack
    f_t = evaluate(FT, tendon)[0]
    v, fv = damped_velocity(a, f_l, f_pe, f_t, cos_a)
    clamped = (l_ce <= l_min) & (v <= 0)
    v = np.where(clamped, 0.0, v)
    active = np.where(clamped, 0.0, fmax * (a * f_l * fv))
    passive = np.where(clamped, 0.0, fmax * (f_pe + DAMPING * v))
    return Fibre(fmax * f_t, l_ce, v * (l_opt * V_MAX), f_l, active, passive, tendon - 1.0)


def advance(l_ce, v_ce, dt, l_min):
    """Explicit Euler on the fibre length, kept >= l_min."""
    return np.maximum(l_ce + dt * v_ce, l_min)


def inextensible(a, l_mtu, v_mtu, fmax, l_opt, l_slack, width, l_min) -> Fibre:
    """The inextensible tendon (OpenSim's ignore_tendon_compliance): l_CE cos(alpha) = l_MTU -
    l_slack (l_CE >= l_min), v_CE = v_MTU cos(alpha) unless the tendon is slack, F = max(F_M, 0)
    cos(alpha)."""
    l_min_pen = width / MAX_SIN                   # the pennation model's own bound
    along = l_mtu - l_slack
    l_ce = np.where(along >= l_min_pen * np.cos(MAX_PENNATION),
                    np.sqrt(width * width + along * along), l_min_pen)
    l_ce = np.maximum(l_ce, l_min)
    cos_a = cos_pennation(l_ce, width)
    tendon = (l_mtu - l_ce * cos_a) / l_slack
    taut = tendon * l_slack >= l_slack - SIGNIFICANT
    v = np.where(taut, v_mtu * cos_a, 0.0) / (l_opt * V_MAX)
    clamped = (l_ce <= l_min) & (v <= 0)
    v = np.where(clamped, 0.0, v)
    ln = l_ce / l_opt
    f_l = evaluate(FL, ln)[0]
    f_pe = evaluate(FPE, ln)[0]
    fv = np.where(taut & ~clamped, evaluate(FV, v)[0], 1.0)
    active = np.where(clamped, 0.0, fmax * (a * f_l * fv))
    elastic = np.where(clamped, 0.0, fmax * f_pe)
    fibre = np.where(clamped, 0.0, active + (elastic + fmax * (DAMPING * v)))
    passive = np.where(fibre < 0, -active, fibre - active)   # damping saturates: F_M >= 0
    fibre = np.maximum(fibre, 0.0)
    return Fibre(fibre * cos_a, l_ce, v * (l_opt * V_MAX), f_l, active, passive, tendon - 1.0)


def equilibrium(a, l_mtu, l_opt, l_slack, width, l_min):
    """The fibre length where a still MTU's fibre and tendon forces balance (v~ = 0, as
    OpenSim's computeInitialFiberEquilibrium): g(l) = (a f_L + f_PE) cos(alpha) - f_T = 0 on
    [l_min, the length where the tendon is just slack] (g <= 0 at l_min, >= 0 there), by Newton's
    method in that bracket to |g| <= L_TOL; l_min where g(l_min) >= 0 (a slack tendon)."""
    along = l_mtu - l_slack                       # the fibre along the tendon when it is slack
    hi = np.sqrt(width * width + np.maximum(along, 0.0) ** 2)
    hi = np.maximum(hi, l_min)
    lo = np.asarray(l_min, float) * np.ones_like(hi)
    g_lo = _static_residual(a, lo, l_mtu, l_opt, l_slack, width)[0]
    at_min = g_lo >= 0
    l = np.where(at_min, lo, 0.5 * (lo + hi))
    active = ~at_min
    for _ in range(ITERATIONS):
        g, dg = _static_residual(a, l, l_mtu, l_opt, l_slack, width)
        active &= np.abs(g) > L_TOL
        if not active.any():
            break
        lo = np.where(active & (g < 0), l, lo)
        hi = np.where(active & (g > 0), l, hi)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = l - g / dg
        inside = (step > lo) & (step < hi)
        l = np.where(active, np.where(inside, step, 0.5 * (lo + hi)), l)
    return l


def _static_residual(a, l, l_mtu, l_opt, l_slack, width):
    """(g, dg/dl) of `equilibrium`: d/dl of l cos(alpha) = sqrt(l^2 - w^2) is 1 / cos(alpha) and
    of cos(alpha) = sqrt(l^2 - w^2) / l is w^2 / (l^2 sqrt(l^2 - w^2))."""
    cos_a = cos_pennation(l, width)
    ln = l / l_opt
    f_l, df_l = evaluate(FL, ln)
    f_pe, df_pe = evaluate(FPE, ln)
    f_t, df_t = evaluate(FT, (l_mtu - l * cos_a) / l_slack)
    fibre = a * f_l + f_pe
    along = l * cos_a
    g = fibre * cos_a - f_t
    dg = (a * df_l + df_pe) / l_opt * cos_a + fibre * width * width / (l * l * along) \
        + df_t / (l_slack * cos_a)
    return g, dg


def step(a, l_ce, l_mtu, fmax, l_opt, l_slack, alpha_opt, dt):
    """One step of elastic-tendon muscles from their fibre lengths l_CE (None: start at the
    static equilibrium): (Fibre, the next l_CE)."""
    width = fibre_width(l_opt, alpha_opt)
    l_min = shortest_fibre(l_opt, width)
    if l_ce is None:
        l_ce = equilibrium(a, l_mtu, l_opt, l_slack, width, l_min)
    fib = compliant(a, l_ce, l_mtu, fmax, l_opt, l_slack, width, l_min)
    return fib, advance(l_ce, fib.fibre_velocity, dt, l_min)


def rigid_step(a, l_mtu, v_mtu, fmax, l_opt, l_slack, alpha_opt):
    """`inextensible` from the pennation angle at l_opt."""
    width = fibre_width(l_opt, alpha_opt)
    return inextensible(a, l_mtu, v_mtu, fmax, l_opt, l_slack, width, shortest_fibre(l_opt, width))


def passive_tension(l_mtu, l_opt, l_slack, alpha_opt, compliant_tendon):
    """F_T / Fmax of relaxed MTUs (a = 0, at rest) of length l_MTU: the static equilibrium for an
    elastic tendon, the fibre's force along the path for an inextensible one."""
    width = fibre_width(l_opt, alpha_opt)
    l_min = shortest_fibre(l_opt, width)
    zero = np.zeros_like(l_mtu)
    l_ce = equilibrium(zero, l_mtu, l_opt, l_slack, width, l_min)
    elastic_force = compliant(zero, l_ce, l_mtu, 1.0, l_opt, l_slack, width, l_min).force
    rigid_force = inextensible(zero, l_mtu, zero, 1.0, l_opt, l_slack, width, l_min).force
    return np.where(compliant_tendon, elastic_force, rigid_force)


# the stability grid: fibre lengths (from l_min), activations and fibre velocities
_GRID_L, _GRID_A, _GRID_V = 48, 5, 21


@lru_cache(maxsize=512)
def euler_stiffness(opt_over_slack: float, alpha_opt: float, dt: float) -> float:
    """max |lambda| dt of the fibre-length ODE dl/dt = v(l) over the states a muscle of
    l_opt / l_slack `opt_over_slack` and pennation `alpha_opt` can be in: lambda = dv/dl =
    -R_l / R_v of the equilibrium residual R = F_M cos(alpha) - F_T, on a grid of l~ in
    [l_min, 1.8], a in [0, 1] and v~ in [-1, 1] whose tendon force is F_T = max(F_M cos(alpha), 0)
    (the tendon's stiffness at that force). Explicit Euler is stable where this is <= 2. In
    units of l_opt and Fmax:
    -lambda / (v_max l_opt) = [a f_L' f_V + f_PE' + F_M w^2 / (l^2 l cos(alpha) cos(alpha))
    + f_T' (l_opt / l_slack) / cos(alpha)^2] / (a f_L f_V' + beta)."""
    width = float(np.sin(alpha_opt))                  # per l_opt
    l = np.linspace(float(shortest_fibre(1.0, width)), 1.8, _GRID_L)[:, None, None]
    a = np.linspace(0.0, 1.0, _GRID_A)[None, :, None]
    v = np.linspace(-1.0, 1.0, _GRID_V)[None, None, :]
    cos_a = cos_pennation(l, width)
    f_l, df_l = evaluate(FL, l)
    f_pe, df_pe = evaluate(FPE, l)
    f_v, df_v = evaluate(FV, v)
    f_m = a * f_l * f_v + f_pe + DAMPING * v
    k_t = np.interp(np.maximum(f_m * cos_a, 0.0), *_TENDON_STIFFNESS)
    stiffness = (a * df_l * f_v + df_pe) + f_m * width * width / (l * l * l * cos_a * cos_a) \
        + k_t * opt_over_slack / (cos_a * cos_a)
    return float((V_MAX * stiffness / (a * f_l * df_v + DAMPING)).max() * dt)


def _tendon_stiffness_table():
    """(f_T, f_T') along the tendon curve: its stiffness as a function of its force (monotone)."""
    x = np.linspace(1.0, 1.0 + 3 * 0.049, 2001)
    return evaluate(FT, x)


_TENDON_STIFFNESS = _tendon_stiffness_table()
