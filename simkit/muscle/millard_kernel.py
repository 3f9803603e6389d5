"""Millard et al. 2013's curves (= simkit.muscle.millard.evaluate), compiled, one value at a time.

`curve_value(curve, x)` is `millard.evaluate` for a scalar: the section holding x, the guess from
the x(u) table by linear interpolation (NumPy's np.interp: the same search and formula), Newton's
method on x(u) = x with u kept in [0, 1] to |x(u) - x| <= U_TOL, then y(u) and y'(u) / x'(u); linear
beyond the domain. The curves (millard.FL, FV, FPE, FT) are module constants of millard.py, frozen
into the kernels when they compile (the cache key covers millard.py)."""
from __future__ import annotations

from simkit.compiled.cache import kernel
from simkit.muscle.millard import FL, FPE, FT, FV, TABLE, U_ITERATIONS, U_TOL

__all__ = ["FL", "FPE", "FT", "FV", "curve_value"]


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
def curve_value(c, x):
    """(y, dy/dx) of the Curve c at the scalar x."""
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
