"""The curves of Millard et al. 2013's damped equilibrium muscle (OpenSim's
Millard2012EquilibriumMuscle, its default curve parameters), elementwise.

Millard M, Uchida T, Seth A, Delp SL (2013) Flexing computational muscle: modeling and simulation
of musculotendon dynamics. J Biomech Eng 135(2):021005.

Each curve is a chain of quintic Bezier "corner" sections built as OpenSim's
SmoothSegmentedFunctionFactory builds them (the control points of
SegmentedQuinticBezierToolkit::calcQuinticBezierCornerControlPoints), extrapolated linearly outside
its domain with its end slopes. A value at x solves x(u) = x for the Bezier parameter u of the
section holding x (x(u) increases on [0, 1]) to |x(u) - x| <= 100 eps by Newton's method with u
kept in [0, 1], as OpenSim does (SegmentedQuinticBezierToolkit::calcU), from a guess interpolated
in a table of x(u) (OpenSim: a spline of u(x)), then evaluates y(u) and dy/dx = y'(u)/x'(u). The
sections are stored in the power basis (coefficients of u^0..u^5), evaluated by Horner's rule.

The damped model's settings (OpenSim's Millard2012EquilibriumMuscle::extendFinalizeFromProperties
with fiber_damping > 0): the active force-length curve's minimum value 0 and the force-velocity
curve's slopes at +-v_max 0. Lengths are normalized by l_opt (fibre) or l_slack (tendon),
velocities by l_opt v_max (v_max = 10 l_opt/s), forces by Fmax.

The functions take and return NumPy arrays and keep every element's arithmetic independent of
the others (a compiled kernel can mirror them element by element)."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

EPS = np.finfo(float).eps
U_TOL = 100 * EPS                 # OpenSim's UTOL on |x(u) - x|
U_ITERATIONS = 20                 # OpenSim's MAXITER (from the table's guess: 2-3 are needed)
TABLE = 64                        # samples of x(u) per section for the guess
V_MAX = 10.0                      # l_opt/s, OpenSim's max_contraction_velocity default
DAMPING = 0.1                     # beta, OpenSim's fiber_damping default (normalized)
MAX_PENNATION = float(np.arccos(0.1))  # rad, OpenSim's maximum_pennation_angle default

# OpenSim's default curve parameters (ActiveForceLengthCurve, ForceVelocityCurve,
# FiberForceLengthCurve, TendonForceLengthCurve), the damped model's changes applied
ACTIVE = dict(x0=0.47 - 0.0259, x1=0.73, x2=1.0, x3=1.8123, ylow=0.0, dydx=0.8616, curviness=1.0)
VELOCITY = dict(fmax_e=1.4, dydx_c=0.0, dydx_near_c=0.25, dydx_iso=5.0, dydx_e=0.0,
                dydx_near_e=0.15, conc_curviness=0.6, ecc_curviness=0.9)
PASSIVE = dict(e_zero=0.0, e_iso=0.7, k_low=0.2, k_iso=2.0 / 0.7, curviness=0.75)
TENDON = dict(e_iso=0.049, k_iso=1.375 / 0.049, f_toe=2.0 / 3.0, curviness=0.5)


class Curve(NamedTuple):
    """A smooth segmented curve: n sections, their x-range starts `knots` (n + 1, the last the
    domain's end), power-basis coefficients of x(u), y(u) and their u-derivatives,
    the linear extrapolation beyond [x0, x1], and the guess table: x(u) at TABLE + 1 values of u
    per section, s = section + u."""
    knots: np.ndarray
    x_poly: np.ndarray          # (n, 2, 6): x(u) and x'(u)
    y_poly: np.ndarray          # (n, 2, 6): y(u) and y'(u)
    x0: float
    x1: float
    y0: float
    y1: float
    dydx0: float
    dydx1: float
    table_x: np.ndarray
    table_s: np.ndarray


def _horner(c: np.ndarray, u: np.ndarray) -> np.ndarray:
    """sum_j c[..., j] u^j."""
    out = c[..., 5] * u + c[..., 4]
    for j in (3, 2, 1, 0):
        out = out * u + c[..., j]
    return out


# ------------------------------------------------------------------ construction (OpenSim's)

def _scale_curviness(c: float) -> float:
    return 0.1 + 0.8 * c


def _corner(x0, y0, dydx0, x1, y1, dydx1, curviness):
    """Control points (x (6,), y (6,)) of a quintic Bezier corner from (x0, y0) with slope dydx0
    to (x1, y1) with slope dydx1 (calcQuinticBezierCornerControlPoints)."""
    if abs(dydx0 - dydx1) > np.sqrt(EPS):
        xc = (y1 - y0 - x1 * dydx1 + x0 * dydx0) / (dydx0 - dydx1)
    else:
        xc = (x1 + x0) / 2
    yc = (xc - x1) * dydx1 + y1
    x0m, y0m = x0 + curviness * (xc - x0), y0 + curviness * (yc - y0)
    x1m, y1m = x1 + curviness * (xc - x1), y1 + curviness * (yc - y1)
    return np.array([x0, x0m, x0m, x1m, x1m, x1]), np.array([y0, y0m, y0m, y1m, y1m, y1])


# power basis of the degree-5 Bernstein polynomials: B_i(u) = sum_j _BERNSTEIN[i, j] u^j
_BERNSTEIN = np.array([[1, -5, 10, -10, 5, -1],
                       [0, 5, -20, 30, -20, 5],
                       [0, 0, 10, -30, 30, -10],
                       [0, 0, 0, 10, -20, 10],
                       [0, 0, 0, 0, 5, -5],
                       [0, 0, 0, 0, 0, 1]], float)
_DERIVE = np.diag(np.arange(1.0, 6.0), -1)     # c (.., 6) @ _DERIVE: coefficients of d/du


def _curve(corners, x0, x1, y0, y1, dydx0, dydx1) -> Curve:
    px = np.array([c[0] for c in corners])
    py = np.array([c[1] for c in corners])
    cx, cy = px @ _BERNSTEIN, py @ _BERNSTEIN
    u = np.linspace(0.0, 1.0, TABLE + 1)
    table_x = np.concatenate([_horner(c, u[:-1]) for c in cx] + [px[-1, 5:]])
    table_s = np.concatenate([k + u[:-1] for k in range(len(cx))] + [[float(len(cx))]])
    return Curve(np.append(px[:, 0], px[-1, 5]), np.stack((cx, cx @ _DERIVE), 1),
                 np.stack((cy, cy @ _DERIVE), 1), float(x0), float(x1), float(y0), float(y1), float(dydx0), float(dydx1),
                 table_x, table_s)


def active_force_length_curve(x0, x1, x2, x3, ylow, dydx, curviness) -> Curve:
    """createFiberActiveForceLengthCurve: five corners through the ascending limb, the shallow
    plateau, the peak (x2, 1) and the descending limb."""
    c = _scale_curviness(curviness)
    dx = 0.05 * x2
    xs = x2 - dx
    y0, y1 = 0.0, 1 - dydx * (xs - x1)
    dydx01 = 1.25 * (y1 - y0) / (x1 - x0)
    x01, y01 = x0 + 0.5 * (x1 - x0), y0 + 0.5 * (y1 - y0)
    x1s, y1s = x1 + 0.5 * (xs - x1), y1 + 0.5 * (1 - y1)
    y2, y3 = 1.0, 0.0
    x23, y23 = (x2 + dx) + 0.5 * (x3 - (x2 + dx)), y2 + 0.5 * (y3 - y2)
    dydx23 = (y3 - y2) / ((x3 - dx) - (x2 + dx))
    corners = [_corner(x0, ylow, 0.0, x01, y01, dydx01, c),
               _corner(x01, y01, dydx01, x1s, y1s, dydx, c),
               _corner(x1s, y1s, dydx, x2, y2, 0.0, c),
               _corner(x2, y2, 0.0, x23, y23, dydx23, c),
               _corner(x23, y23, dydx23, x3, ylow, 0.0, c)]
    return _curve(corners, x0, x3, ylow, ylow, 0.0, 0.0)


def force_velocity_curve(fmax_e, dydx_c, dydx_near_c, dydx_iso, dydx_e, dydx_near_e,
                         conc_curviness, ecc_curviness) -> Curve:
    """createFiberForceVelocityCurve: f_v over the normalized velocity [-1, 1]."""
    cc, ce = _scale_curviness(conc_curviness), _scale_curviness(ecc_curviness)
    xc, yc, x_near_c = -1.0, 0.0, -0.9
    y_near_c = yc + 0.5 * dydx_near_c * (x_near_c - xc) + 0.5 * dydx_c * (x_near_c - xc)
    xe, ye, x_near_e = 1.0, fmax_e, 0.9
    y_near_e = ye + 0.5 * dydx_near_e * (x_near_e - xe) + 0.5 * dydx_e * (x_near_e - xe)
    corners = [_corner(xc, yc, dydx_c, x_near_c, y_near_c, dydx_near_c, cc),
               _corner(x_near_c, y_near_c, dydx_near_c, 0.0, 1.0, dydx_iso, cc),
               _corner(0.0, 1.0, dydx_iso, x_near_e, y_near_e, dydx_near_e, ce),
               _corner(x_near_e, y_near_e, dydx_near_e, xe, ye, dydx_e, ce)]
    return _curve(corners, xc, xe, yc, ye, dydx_c, dydx_e)


def passive_force_length_curve(e_zero, e_iso, k_low, k_iso, curviness) -> Curve:
    """createFiberForceLengthCurve: 0 below 1 + e_zero, 1 at 1 + e_iso, linear (k_iso) beyond."""
    c = _scale_curviness(curviness)
    x_zero, x_iso = 1 + e_zero, 1 + e_iso
    dx = min(0.1 * (1.0 / k_iso), 0.1 * (x_iso - x_zero))
    x_low = x_zero + dx
    x_foot = x_zero + 0.5 * (x_low - x_zero)
    y_low = k_low * (x_low - x_foot)
    corners = [_corner(x_zero, 0.0, 0.0, x_low, y_low, k_low, c),
               _corner(x_low, y_low, k_low, x_iso, 1.0, k_iso, c)]
    return _curve(corners, x_zero, x_iso, 0.0, 1.0, 0.0, k_iso)


def tendon_force_length_curve(e_iso, k_iso, f_toe, curviness) -> Curve:
    """createTendonForceLengthCurve: 0 at slack (x = l_T/l_slack = 1), a toe up to f_toe, then
    linear with slope k_iso through (1 + e_iso, 1)."""
    c = _scale_curviness(curviness)
    x_iso = 1.0 + e_iso
    x_toe = (f_toe - 1) / k_iso + x_iso
    x_foot = 1.0 + (x_toe - 1.0) / 10.0
    y_toe_mid = f_toe * 0.5
    x_toe_mid = (y_toe_mid - 1.0) / k_iso + x_iso
    dydx_toe_mid = y_toe_mid / (x_toe_mid - x_foot)
    x_toe_ctrl = x_foot + 0.5 * (x_toe_mid - x_foot)
    y_toe_ctrl = dydx_toe_mid * (x_toe_ctrl - x_foot)
    corners = [_corner(1.0, 0.0, 0.0, x_toe_ctrl, y_toe_ctrl, dydx_toe_mid, c),
               _corner(x_toe_ctrl, y_toe_ctrl, dydx_toe_mid, x_toe, f_toe, k_iso, c)]
    return _curve(corners, 1.0, x_toe, 0.0, f_toe, 0.0, k_iso)


FL = active_force_length_curve(**ACTIVE)
FV = force_velocity_curve(**VELOCITY)
FPE = passive_force_length_curve(**PASSIVE)
FT = tendon_force_length_curve(**TENDON)


# ------------------------------------------------------------------ evaluation

def bezier_parameter(x_poly: np.ndarray, x: np.ndarray, u: np.ndarray):
    """(u, x'(u)): u in [0, 1] with x(u) = x (|x(u) - x| <= U_TOL), x_poly (..., 2, 6) the
    coefficients of x(u) and x'(u), by Newton's method from the guess u, kept in [0, 1]; an
    element stops at its own convergence."""
    active = np.ones(u.shape, bool)
    for _ in range(U_ITERATIONS):
        xd = _horner(x_poly, u[..., None])
        f = xd[..., 0] - x
        active &= np.abs(f) > U_TOL
        if not active.any():
            break
        u = np.where(active, np.minimum(np.maximum(u - f / xd[..., 1], 0.0), 1.0), u)
    return u, xd[..., 1]


def evaluate(curve: Curve, x):
    """(y, dy/dx) of `curve` at x (an array; linear beyond the domain)."""
    x = np.asarray(x, float)
    xs = np.minimum(np.maximum(x, curve.x0), curve.x1)
    n = len(curve.x_poly)
    k = np.minimum(np.searchsorted(curve.knots, xs, side="right") - 1, n - 1)
    guess = np.minimum(np.maximum(np.interp(xs, curve.table_x, curve.table_s) - k, 0.0), 1.0)
    u, dxdu = bezier_parameter(curve.x_poly[k], xs, guess)
    yd = _horner(curve.y_poly[k], u[..., None])
    y, dydx = yd[..., 0], yd[..., 1] / dxdu
    below, above = x < curve.x0, x > curve.x1
    y = np.where(below, curve.y0 + curve.dydx0 * (x - curve.x0),
                 np.where(above, curve.y1 + curve.dydx1 * (x - curve.x1), y))
    dydx = np.where(below, curve.dydx0, np.where(above, curve.dydx1, dydx))
    return y, dydx


def integral(curve: Curve, x0: float, x1: float, n: int = 2001) -> float:
    """The integral of `curve` from x0 to x1 by Simpson's rule on n points (odd): the elastic
    energy of a tendon or fibre curve (tests)."""
    x = np.linspace(x0, x1, n)
    y = evaluate(curve, x)[0]
    h = (x1 - x0) / (n - 1)
    return float(h / 3 * (y[0] + y[-1] + 4 * y[1:-1:2].sum() + 2 * y[2:-1:2].sum()))
