"""Millard et al. 2013's curves (simkit.muscle.millard) for the compiled engine: tables of each
Bézier section, interpolated by cubic Hermite polynomials, one value at a time.

`millard.evaluate` solves x(u) = x for the Bézier parameter u by Newton's method at every call;
the kernels instead read `SAMPLES` + 1 points of each section, uniform in x, with the curve's
value and slope there (`millard.evaluate` at those points), and interpolate between the two
around x by the cubic Hermite polynomial of those values and slopes, whose slope is the
interpolant's derivative (C1 across cells). A section is one smooth quintic in u, so the error
falls as the fourth power of the cell: at 4096 cells a section, at most 4e-12 (FV), 2e-13 (FL)
in value and 1e-8 of the slope's largest (FV: 5e-8 of 5), measured over 400 k points
(`tests/test_compiled_muscles.py` checks it); ~10 ns a call against ~50 ns for the Newton solve. Beyond the domain the curves are linear with their end slopes, as there.
The tables are module constants, frozen into the kernels when they compile (the cache key
covers this file and millard.py).

`exact_value` is `millard.evaluate` itself, bit for bit, for the static equilibrium a muscle
starts from (once): where a relaxed fibre and a slack tendon are both flat, the root moves by a
curve's difference over their near-zero slopes, so the tables' 1e-13 would move it by 1e-10 m."""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from simkit.compiled.cache import kernel
from simkit.muscle import millard
from simkit.muscle.millard import TABLE, U_ITERATIONS, U_TOL

SAMPLES = 4096                    # Hermite cells per Bézier section


class CurveTable(NamedTuple):
    """A curve's sections as tables: section k covers [knots[k], knots[k + 1]] in SAMPLES cells
    of width h[k] (inv_h its reciprocal), with values y[k] and slopes dydx[k] at their SAMPLES + 1
    points; the linear extrapolation beyond [x0, x1]."""
    knots: np.ndarray             # (n + 1,)
    h: np.ndarray                 # (n,)
    inv_h: np.ndarray             # (n,)
    y: np.ndarray                 # (n, SAMPLES + 1)
    dydx: np.ndarray              # (n, SAMPLES + 1)
    x0: float
    x1: float
    y0: float
    y1: float
    dydx0: float
    dydx1: float


def curve_table(c: millard.Curve, samples: int = SAMPLES) -> CurveTable:
    """The table of a millard.Curve."""
    n = len(c.x_poly)
    x = np.array([np.linspace(c.knots[k], c.knots[k + 1], samples + 1) for k in range(n)])
    y, dydx = millard.evaluate(c, x)
    h = (c.knots[1:] - c.knots[:-1]) / samples
    return CurveTable(np.ascontiguousarray(c.knots), h, 1.0 / h, np.ascontiguousarray(y),
                      np.ascontiguousarray(dydx), c.x0, c.x1, c.y0, c.y1, c.dydx0, c.dydx1)


FL, FV, FPE, FT = (curve_table(c) for c in (millard.FL, millard.FV, millard.FPE, millard.FT))
# the Bézier curves themselves, for `exact_value`
EXACT_FL, EXACT_FPE, EXACT_FT = millard.FL, millard.FPE, millard.FT


@kernel(inline="always")
def curve_value(c, x):
    """(y, dy/dx) of the CurveTable c at the scalar x."""
    if x < c.x0:
        return c.y0 + c.dydx0 * (x - c.x0), c.dydx0
    if x > c.x1:
        return c.y1 + c.dydx1 * (x - c.x1), c.dydx1
    n = c.h.shape[0]
    k = 0                                      # the section: knots[k] <= x (the last one's end
    for i in range(1, n):                      # belongs to it)
        if c.knots[i] <= x:
            k = i
    s = (x - c.knots[k]) * c.inv_h[k]
    cells = c.y.shape[1] - 1
    j = min(int(s), cells - 1)
    t = s - j
    h = c.h[k]
    y0, y1 = c.y[k, j], c.y[k, j + 1]
    d0, d1 = c.dydx[k, j] * h, c.dydx[k, j + 1] * h
    t2 = t * t
    t3 = t2 * t
    y = (2.0 * t3 - 3.0 * t2 + 1.0) * y0 + (t3 - 2.0 * t2 + t) * d0 + (3.0 * t2 - 2.0 * t3) * y1 \
        + (t3 - t2) * d1
    dy = ((6.0 * t2 - 6.0 * t) * (y0 - y1) + (3.0 * t2 - 4.0 * t + 1.0) * d0
          + (3.0 * t2 - 2.0 * t) * d1) * c.inv_h[k]
    return y, dy


@kernel(inline="always")
def _horner(c, k, row, u):
    """sum_j c[k, row, j] u^j (millard._horner's order)."""
    out = c[k, row, 5] * u + c[k, row, 4]
    out = out * u + c[k, row, 3]
    out = out * u + c[k, row, 2]
    out = out * u + c[k, row, 1]
    return out * u + c[k, row, 0]


@kernel(inline="always")
def _interp(x, xp, fp, lo, hi):
    """np.interp(x, xp, fp) for x in [xp[lo], xp[hi]], xp strictly increasing: the last j with
    xp[j] <= x, then fp[j] if x is a table point, else slope (x - xp[j]) + fp[j] (NumPy's
    formula). The search starts from the bracket [lo, hi], the x's section (the same j)."""
    if x >= xp[hi]:
        return fp[hi]
    while hi - lo > 1:                    # xp[lo] <= x < xp[hi]
        mid = (lo + hi) >> 1
        if xp[mid] <= x:
            lo = mid
        else:
            hi = mid
    if xp[lo] == x:
        return fp[lo]
    slope = (fp[lo + 1] - fp[lo]) / (xp[lo + 1] - xp[lo])
    return slope * (x - xp[lo]) + fp[lo]


@kernel(inline="always")
def exact_value(c, x):
    """(y, dy/dx) of the millard.Curve c at the scalar x, as millard.evaluate computes it (bit for
    bit): the section, the guess from its x(u) table (np.interp's search and formula), Newton's
    method on x(u) = x to U_TOL."""
    if x < c.x0:
        return c.y0 + c.dydx0 * (x - c.x0), c.dydx0
    if x > c.x1:
        return c.y1 + c.dydx1 * (x - c.x1), c.dydx1
    n = c.x_poly.shape[0]
    k = -1                                # np.searchsorted(knots, x, "right") - 1, at most n - 1
    for i in range(c.knots.shape[0]):
        if c.knots[i] <= x:
            k = i
    if k > n - 1:
        k = n - 1
    u = min(max(_interp(x, c.table_x, c.table_s, k * TABLE, (k + 1) * TABLE) - k, 0.0), 1.0)
    dxdu = 1.0
    for _ in range(U_ITERATIONS):         # millard.bezier_parameter, one element
        dxdu = _horner(c.x_poly, k, 1, u)
        f = _horner(c.x_poly, k, 0, u) - x
        if not abs(f) > U_TOL:
            break
        u = min(max(u - f / dxdu, 0.0), 1.0)
    return _horner(c.y_poly, k, 0, u), _horner(c.y_poly, k, 1, u) / dxdu
