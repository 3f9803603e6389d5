"""Millard et al. 2013's damped equilibrium muscle-tendon unit (= simkit.muscle.elastic), compiled,
one muscle at a time, and its place in the compiled muscle stage.

The functions mirror elastic.py's element by element (the same operations in the same order,
the iterations stopping per element as there). The curves: `millard_kernel.curve_value`'s
Hermite tables at every step (within 4e-12 of the Bézier curves, 5x faster), and the Bézier
curves themselves (`exact_value`, NumPy's bit for bit) in the static equilibrium a muscle starts
from.
`compliant`, `inextensible` and `equilibrium` are called, not inlined: they take scalars only (no
reference counts to pay), and inlining their dozen curve evaluations into the step multiplied
its build time (measured: ~500 s against ~60 s).

The stage: a muscle set with any Millard muscle (elastic or inextensible tendon) adds an
`ElasticRecord` to its compiled muscle record (`simkit.muscle.kernel.MuscleRecord.E`; None for a
set of only the report's tendons, whose step then compiles without this code). Per muscle of
the muscle stage's `_contract`, `millard_column(E, ...)` computes a Millard muscle's outputs from
the activation at the step's start and advances its fibre length (the first step starts it at the
static equilibrium, as simkit.muscle.stage._millard), returning False for the report's muscles;
`tendon_rows(E, ...)` then gives those their pennation (0), tendon strain and tendon force."""
from __future__ import annotations

import dataclasses
import math
from collections import namedtuple

import numpy as np
from numba.extending import overload

from simkit.compiled.cache import kernel
from simkit.compiled.optional import is_none
from simkit.muscle.elastic import (ITERATIONS, L_TOL, MAX_SIN, SIGNIFICANT, V_TOL, fibre_width,
                                   shortest_fibre)
from simkit.muscle.millard import DAMPING, MAX_PENNATION, V_MAX, VELOCITY
from simkit.muscle.millard_kernel import (EXACT_FL, EXACT_FPE, EXACT_FT, FL, FPE, FT, FV, curve_value,
                                          exact_value)
from simkit.muscle.model import ELASTIC, INEXTENSIBLE
from simkit.muscle.stage import MuscleOutputs

_COS_MAX_PENNATION = float(np.cos(MAX_PENNATION))
_DYDX_ISO = float(VELOCITY["dydx_iso"])

# the rows of the compiled muscle outputs written here (simkit.muscle.kernel.OUTPUT_FIELDS)
_ROW = {f.name: i for i, f in enumerate(dataclasses.fields(MuscleOutputs))}
O_FORCE, O_LENGTH, O_VELOCITY = _ROW["force"], _ROW["length"], _ROW["velocity"]
O_FIBRE_LENGTH, O_FIBRE_VELOCITY = _ROW["fibre_length"], _ROW["fibre_velocity"]
O_FORCE_LENGTH, O_ACTIVE, O_PASSIVE = _ROW["force_length"], _ROW["active_force"], _ROW["passive_force"]
O_LNORM, O_PENNATION = _ROW["fibre_length_norm"], _ROW["pennation"]
O_STRAIN, O_TENDON = _ROW["tendon_strain"], _ROW["tendon_force"]

ElasticRecord = namedtuple("ElasticRecord", [
    "width",           # (B, nm) the fibre's constant thickness w = l_opt sin(alpha_opt) (m)
    "l_min",           # (B, nm) the shortest fibre (m)
    "fibre_length",    # (B, nm) state: l_CE (m) of the elastic-tendon muscles
    "started",         # (B, nm) bool state: fibre_length holds a value
])


def elastic_record(params, B: int) -> ElasticRecord:
    """The record of B bipeds with these per-biped values (a MuscleParams): w and l_min as
    elastic.py computes them, the fibre lengths not started."""
    pen = np.zeros_like(params.l_opt) if params.pennation is None else params.pennation
    width = fibre_width(params.l_opt, pen)
    l_min = shortest_fibre(params.l_opt, width)
    nm = params.l_opt.shape[-1]
    return ElasticRecord(np.array(np.broadcast_to(width, (B, nm)), np.float64, order="C"),
                         np.array(np.broadcast_to(l_min, (B, nm)), np.float64, order="C"),
                         np.full((B, nm), np.nan), np.zeros((B, nm), np.bool_))


# ------------------------------------------------------------------ the MTU (= elastic.py)

@kernel(inline="always")
def pennation(l_ce, width):
    """(alpha, cos alpha): sin(alpha) = w / l_CE, at most sin(alpha_max)."""
    s = width / l_ce
    alpha = math.asin(min(s, MAX_SIN)) if s < MAX_SIN else MAX_PENNATION
    return alpha, math.cos(alpha)


@kernel(inline="always")
def damped_velocity(a, f_l, f_pe, f_t, cos_a):
    """(v~, f_V(v~)) solving (a f_L f_V(v~) + f_PE + beta v~) cos(alpha) = f_T by Newton's method
    in its bracket (elastic.damped_velocity)."""
    target = f_t / cos_a - f_pe
    af = a * f_l
    lo = (target - af * FV.y1) / DAMPING
    hi = target / DAMPING
    v = min(max((target - af) / (af * _DYDX_ISO + DAMPING), lo), hi)
    fv = 1.0
    for _ in range(ITERATIONS):
        fv, dfv = curve_value(FV, v)
        r = (af * fv + f_pe + DAMPING * v) * cos_a - f_t
        if not abs(r) > V_TOL:
            break
        if r < 0:
            lo = v
        if r > 0:
            hi = v
        step = v - r / ((af * dfv + DAMPING) * cos_a)
        v = step if (step > lo and step < hi) else 0.5 * (lo + hi)
    return v, fv


@kernel
def compliant(a, l_ce, l_mtu, fmax, l_opt, l_slack, width, l_min):
    """elastic.compliant: (F_T, v_CE, f_L, active, passive, alpha, tendon strain)."""
    alpha, cos_a = pennation(l_ce, width)
    ln = l_ce / l_opt
    f_l = curve_value(FL, ln)[0]
    f_pe = curve_value(FPE, ln)[0]
    tendon = (l_mtu - l_ce * cos_a) / l_slack
    f_t = curve_value(FT, tendon)[0]
    v, fv = damped_velocity(a, f_l, f_pe, f_t, cos_a)
    if l_ce <= l_min and v <= 0:                       # clamped
        v, active, passive = 0.0, 0.0, 0.0
    else:
        active = fmax * (a * f_l * fv)
        passive = fmax * (f_pe + DAMPING * v)
    return fmax * f_t, v * (l_opt * V_MAX), f_l, active, passive, alpha, tendon - 1.0


@kernel
def inextensible(a, l_mtu, v_mtu, fmax, l_opt, l_slack, width, l_min):
    """elastic.inextensible: (F, l_CE, v_CE, f_L, active, passive, alpha, tendon strain)."""
    l_min_pen = width / MAX_SIN
    along = l_mtu - l_slack
    l_ce = math.sqrt(width * width + along * along) if along >= l_min_pen * _COS_MAX_PENNATION else l_min_pen
    l_ce = max(l_ce, l_min)
    alpha, cos_a = pennation(l_ce, width)
    tendon = (l_mtu - l_ce * cos_a) / l_slack
    taut = tendon * l_slack >= l_slack - SIGNIFICANT
    v = (v_mtu * cos_a if taut else 0.0) / (l_opt * V_MAX)
    clamped = l_ce <= l_min and v <= 0
    if clamped:
        v = 0.0
    ln = l_ce / l_opt
    f_l = curve_value(FL, ln)[0]
    f_pe = curve_value(FPE, ln)[0]
    fv = curve_value(FV, v)[0] if (taut and not clamped) else 1.0
    if clamped:
        active, fibre = 0.0, 0.0
    else:
        active = fmax * (a * f_l * fv)
        fibre = active + (fmax * f_pe + fmax * (DAMPING * v))
    passive = -active if fibre < 0 else fibre - active     # damping saturates: F_M >= 0
    fibre = max(fibre, 0.0)
    return fibre * cos_a, l_ce, v * (l_opt * V_MAX), f_l, active, passive, alpha, tendon - 1.0


@kernel(inline="always")
def _static_residual(a, l, l_mtu, l_opt, l_slack, width):
    """(g, dg/dl) of `equilibrium` (elastic._static_residual), on the exact curves."""
    cos_a = pennation(l, width)[1]
    ln = l / l_opt
    f_l, df_l = exact_value(EXACT_FL, ln)
    f_pe, df_pe = exact_value(EXACT_FPE, ln)
    f_t, df_t = exact_value(EXACT_FT, (l_mtu - l * cos_a) / l_slack)
    fibre = a * f_l + f_pe
    along = l * cos_a
    g = fibre * cos_a - f_t
    dg = (a * df_l + df_pe) / l_opt * cos_a + fibre * width * width / (l * l * along) \
        + df_t / (l_slack * cos_a)
    return g, dg


@kernel
def equilibrium(a, l_mtu, l_opt, l_slack, width, l_min):
    """The still MTU's fibre length where fibre and tendon forces balance (elastic.equilibrium)."""
    along = max(l_mtu - l_slack, 0.0)
    hi = max(math.sqrt(width * width + along * along), l_min)
    lo = l_min
    if _static_residual(a, lo, l_mtu, l_opt, l_slack, width)[0] >= 0:
        return lo                                      # a slack tendon
    l = 0.5 * (lo + hi)
    for _ in range(ITERATIONS):
        g, dg = _static_residual(a, l, l_mtu, l_opt, l_slack, width)
        if not abs(g) > L_TOL:
            break
        if g < 0:
            lo = l
        if g > 0:
            hi = l
        step = l - g / dg
        l = step if (step > lo and step < hi) else 0.5 * (lo + hi)
    return l


# ------------------------------------------------------------------ the stage's entry points

def millard_column(E, code, b, m, a, fmax, l_opt, l_slack, dt, out):
    """Muscle m (TENDON code `code`) of biped b, if it is a Millard muscle: its outputs (out[:, m]) from the activation
    a at the step's start, its fibre advanced; True. False for the report's muscles (and every
    muscle when E is None)."""


def tendon_rows(E, m, l_slack, out):
    """The report's muscle m in a set with Millard muscles: pennation 0, tendon strain (l_MTU -
    l_CE) / l_slack - 1, tendon force = its force. Nothing when E is None."""


@overload(millard_column, inline="always")
def _millard_column(E, code, b, m, a, fmax, l_opt, l_slack, dt, out):
    if is_none(E):
        return lambda E, code, b, m, a, fmax, l_opt, l_slack, dt, out: False

    def impl(E, code, b, m, a, fmax, l_opt, l_slack, dt, out):
        if code == ELASTIC:
            if not E.started[b, m]:
                E.fibre_length[b, m] = equilibrium(a, out[O_LENGTH, m], l_opt, l_slack, E.width[b, m],
                                                   E.l_min[b, m])
                E.started[b, m] = True
            l_ce = E.fibre_length[b, m]
            fib = compliant(a, l_ce, out[O_LENGTH, m], fmax, l_opt, l_slack, E.width[b, m], E.l_min[b, m])
            E.fibre_length[b, m] = max(l_ce + dt * fib[1], E.l_min[b, m])     # elastic.advance
            _write_column(out, m, l_opt, fib[0], l_ce, fib[1], fib[2], fib[3], fib[4], fib[5], fib[6])
            return True
        if code == INEXTENSIBLE:
            fib = inextensible(a, out[O_LENGTH, m], out[O_VELOCITY, m], fmax, l_opt, l_slack,
                               E.width[b, m], E.l_min[b, m])
            _write_column(out, m, l_opt, fib[0], fib[1], fib[2], fib[3], fib[4], fib[5], fib[6], fib[7])
            return True
        return False
    return impl


@kernel(inline="always")
def _write_column(out, m, l_opt, force, l_ce, v_ce, f_l, active, passive, alpha, strain):
    out[O_FORCE, m] = force
    out[O_FIBRE_LENGTH, m] = l_ce
    out[O_FIBRE_VELOCITY, m] = v_ce
    out[O_FORCE_LENGTH, m] = f_l
    out[O_ACTIVE, m] = active
    out[O_PASSIVE, m] = passive
    out[O_LNORM, m] = l_ce / l_opt
    out[O_PENNATION, m] = alpha
    out[O_STRAIN, m] = strain
    out[O_TENDON, m] = force


@overload(tendon_rows, inline="always")
def _tendon_rows(E, m, l_slack, out):
    if is_none(E):
        return lambda E, m, l_slack, out: None

    def impl(E, m, l_slack, out):
        out[O_PENNATION, m] = 0.0
        out[O_STRAIN, m] = (out[O_LENGTH, m] - out[O_FIBRE_LENGTH, m]) / l_slack - 1.0
        out[O_TENDON, m] = out[O_FORCE, m]
    return impl
