"""OpenSim's one-variable functions (the joints' transform functions, the moving path points'
locations), read from their XML and evaluated with NumPy: Constant, LinearFunction,
PolynomialFunction, PiecewiseLinearFunction, SimmSpline and MultiplierFunction (a scaled
function, what OpenSim's scale tool writes around a spline).

SimmSpline is the cubic spline of Forsythe, Malcolm & Moler (1977, "Computer Methods for
Mathematical Computations", SPLINE/SEVAL), as OpenSim's SimmSpline.cpp: each end's third
derivative matches that of the cubic through the four points nearest it (n > 3; a quadratic end
for n = 3, a line for n = 2), and outside its knots it continues as the straight line of its
end slope. tests/test_import_osim.py checks it against OpenSim's own.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from gaits.errors import MusclegaitError

TINY = 1e-5           # SimmSpline.cpp's TINY_NUMBER: the smallest knot spacing it divides by


def floats(text: str | None, where: str) -> np.ndarray:
    """The numbers of an XML text ("1 0 0"); MusclegaitError naming `where` if it has none."""
    try:
        return np.array([float(v) for v in (text or "").split()], float)
    except ValueError:
        raise MusclegaitError(f"{where}: expected numbers, got {text!r}") from None


@dataclass(frozen=True)
class Function:
    """f(x): kind one of KINDS; `a`, `b` the kind's numbers (see `evaluate`)."""
    kind: str
    a: tuple = ()
    b: tuple = ()
    scale: float = 1.0
    inner: "Function | None" = None

    def __call__(self, x):
        return evaluate(self, x)

    @property
    def is_zero(self) -> bool:
        return self.kind == "Constant" and self.a[0] == 0.0 or \
            self.kind == "MultiplierFunction" and (self.scale == 0.0 or self.inner.is_zero)

    @property
    def identity_slope(self) -> float | None:
        """s when f(x) = s x with s = +-1 (a coordinate driving its axis directly), else None."""
        if self.kind == "LinearFunction" and self.a[1] == 0.0 and abs(self.a[0]) == 1.0:
            return float(self.a[0])
        if self.kind == "MultiplierFunction" and abs(self.scale) == 1.0:
            inner = self.inner.identity_slope
            return None if inner is None else inner * self.scale
        return None


KINDS = ("Constant", "LinearFunction", "PolynomialFunction", "PiecewiseLinearFunction",
         "SimmSpline", "MultiplierFunction")


def read_function(element, where: str) -> Function:
    """The Function of an XML element (one of KINDS, or a <function> wrapper holding one)."""
    if element is not None and element.tag == "function":
        element = next(iter(element), None)
    if element is None:
        raise MusclegaitError(f"{where}: no function")
    kind = element.tag
    if kind == "Constant":
        return Function(kind, (float(floats(element.findtext("value"), where)[0]),))
    if kind == "LinearFunction":
        c = floats(element.findtext("coefficients"), where)
        if len(c) != 2:
            raise MusclegaitError(f"{where}: a LinearFunction has 2 coefficients, got {len(c)}")
        return Function(kind, tuple(c))
    if kind == "PolynomialFunction":
        return Function(kind, tuple(floats(element.findtext("coefficients"), where)))
    if kind in ("PiecewiseLinearFunction", "SimmSpline"):
        x, y = floats(element.findtext("x"), where), floats(element.findtext("y"), where)
        if len(x) != len(y) or len(x) < 2 or np.any(np.diff(x) <= 0):
            raise MusclegaitError(f"{where}: a {kind} needs 2 or more increasing x with one y each")
        return Function(kind, tuple(x), tuple(y))
    if kind == "MultiplierFunction":
        scale = element.findtext("scale")
        return Function(kind, scale=float(floats(scale, where)[0]) if scale else 1.0,
                        inner=read_function(element.find("function"), where))
    raise MusclegaitError(f"{where}: unsupported function type {kind} (supported: {', '.join(KINDS)})")


def evaluate(f: Function, x):
    """f at x (an array or a number)."""
    x = np.asarray(x, float)
    if f.kind == "Constant":
        return np.full(x.shape, f.a[0])
    if f.kind == "LinearFunction":
        return f.a[0] * x + f.a[1]
    if f.kind == "PolynomialFunction":            # coefficients from the highest power down
        return np.polyval(np.array(f.a), x)
    if f.kind == "MultiplierFunction":
        return f.scale * evaluate(f.inner, x)
    knots, values = np.array(f.a), np.array(f.b)
    if f.kind == "PiecewiseLinearFunction":       # its end segments continue outside the knots
        k = np.clip(np.searchsorted(knots, x) - 1, 0, len(knots) - 2)
        slope = (values[k + 1] - values[k]) / (knots[k + 1] - knots[k])
        return values[k] + slope * (x - knots[k])
    b, c, d = spline_coefficients(f.a, f.b)
    k = np.clip(np.searchsorted(knots, x, side="right") - 1, 0, len(knots) - 1)
    dx = x - knots[k]
    inside = dx * (b[k] + dx * (c[k] + dx * d[k]))
    below = b[0] * (x - knots[0])
    above = b[-1] * (x - knots[-1])
    return np.where(x < knots[0], values[0] + below,
                    np.where(x > knots[-1], values[-1] + above, values[k] + inside))


@functools.lru_cache(maxsize=1024)
def spline_coefficients(x: tuple, y: tuple):
    """(b, c, d): y_i + b_i t + c_i t^2 + d_i t^3 on [x_i, x_i+1], t = x - x_i (FMM SPLINE, the
    module's docstring)."""
    x, y = np.array(x), np.array(y)
    n = len(x)
    b, c, d = np.zeros(n), np.zeros(n), np.zeros(n)
    if n == 2:
        b[:] = (y[1] - y[0]) / max(TINY, x[1] - x[0])
        return b, c, d
    # the tridiagonal system: b the diagonal, d the off-diagonal, c the right-hand side
    d[0] = max(TINY, x[1] - x[0])
    c[1] = (y[1] - y[0]) / d[0]
    for i in range(1, n - 1):
        d[i] = max(TINY, x[i + 1] - x[i])
        b[i] = 2.0 * (d[i - 1] + d[i])
        c[i + 1] = (y[i + 1] - y[i]) / d[i]
        c[i] = c[i + 1] - c[i]
    b[0], b[-1] = -d[0], -d[n - 2]
    c[0] = c[-1] = 0.0
    if n > 3:              # the ends' third derivatives from divided differences
        c[0] = c[2] / max(TINY, x[3] - x[1]) - c[1] / max(TINY, x[2] - x[0])
        c[-1] = c[n - 2] / max(TINY, x[-1] - x[n - 3]) - c[n - 3] / max(TINY, x[n - 2] - x[n - 4])
        c[0] = c[0] * d[0] ** 2 / max(TINY, x[3] - x[0])
        c[-1] = -c[-1] * d[n - 2] ** 2 / max(TINY, x[-1] - x[n - 4])
    for i in range(1, n):                        # forward elimination
        t = d[i - 1] / b[i - 1]
        b[i] -= t * d[i - 1]
        c[i] -= t * c[i - 1]
    c[-1] /= b[-1]                               # back substitution
    for i in range(n - 2, -1, -1):
        c[i] = (c[i] - d[i] * c[i + 1]) / b[i]
    b[-1] = (y[-1] - y[n - 2]) / d[n - 2] + d[n - 2] * (c[n - 2] + 2.0 * c[-1])
    for i in range(n - 1):
        b[i] = (y[i + 1] - y[i]) / d[i] - d[i] * (c[i + 1] + 2.0 * c[i])
        d[i] = (c[i + 1] - c[i]) / d[i]
        c[i] *= 3.0
    c[-1] *= 3.0
    d[-1] = d[n - 2]
    return b, c, d
