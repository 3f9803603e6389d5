"""Millard et al. 2013's damped equilibrium muscle-tendon unit (= simkit.muscle.elastic), compiled,
and its place in the compiled muscle stage.

The functions mirror elastic.py's element by element (the same operations in the same order,
the iterations stopping per element as there); the elastic muscles' fibre-velocity solves of
one biped run in lockstep (`damped_velocities`). The curves: `millard_kernel.curve_value`'s
Hermite tables at every step (within 4e-12 of the Bézier curves, 5x faster), and the Bézier
curves themselves (`exact_value`, NumPy's bit for bit) in the static equilibrium a muscle starts
from.
`fibre_curves`, `damped_velocities`, `inextensible` and `equilibrium` are called, not inlined:
inlining their dozen curve evaluations into the step multiplied its build time (measured: ~500 s
against ~60 s); all but `damped_velocities` take scalars only (no reference counts to pay).

The stage: a muscle set with any Millard muscle (elastic or inextensible tendon) adds an
`ElasticRecord` to its compiled muscle record (`simkit.muscle.kernel.MuscleRecord.E`; None for a
set of only the report's tendons, whose step then compiles without this code). Per biped, before
the muscle stage's `_contract` updates the activations, `millard_columns(E, ...)` computes the
Millard muscles' outputs from the activation at the step's start and advances their fibre lengths
(the first step starts them at the static equilibrium, as simkit.muscle.stage._millard);
`_contract` skips them (`is_millard`), and `tendon_rows(E, ...)` then gives the report's muscles
their tendon strain and tendon force. The pennation angle is not a step's output: the record
derives it from the fibre length (`elastic.pennation_angle`)."""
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
O_LNORM = _ROW["fibre_length_norm"]
O_STRAIN, O_TENDON = _ROW["tendon_strain"], _ROW["tendon_force"]

ElasticRecord = namedtuple("ElasticRecord", [
    "width",           # (B, nm) the fibre's constant thickness w = l_opt sin(alpha_opt) (m)
    "l_min",           # (B, nm) the shortest fibre (m)
    "fibre_length",    # (B, nm) state: l_CE (m) of the elastic-tendon muscles
    "started",         # (B, nm) bool state: fibre_length holds a value
    "solve",           # (B, nm, N_SOLVE) scratch of the fibre-velocity solve (the S_ columns)
])

# the columns of ElasticRecord.solve: one muscle's fibre-velocity solve (`damped_velocities`)
(S_V, S_LO, S_HI, S_AF, S_FPE, S_COS, S_FT, S_FV, S_FL, S_BUSY) = range(10)
N_SOLVE = S_BUSY + 1


def elastic_record(params, B: int) -> ElasticRecord:
    """The record of B bipeds with these per-biped values (a MuscleParams): w and l_min as
    elastic.py computes them, the fibre lengths not started."""
    pen = np.zeros_like(params.l_opt) if params.pennation is None else params.pennation
    width = fibre_width(params.l_opt, pen)
    l_min = shortest_fibre(params.l_opt, width)
    nm = params.l_opt.shape[-1]
    return ElasticRecord(np.array(np.broadcast_to(width, (B, nm)), np.float64, order="C"),
                         np.array(np.broadcast_to(l_min, (B, nm)), np.float64, order="C"),
                         np.full((B, nm), np.nan), np.zeros((B, nm), np.bool_),
                         np.zeros((B, nm, N_SOLVE)))


# ------------------------------------------------------------------ the MTU (= elastic.py)

@kernel(inline="always")
def cos_pennation(l_ce, width):
    """cos(alpha) = sqrt(1 - sin^2), sin(alpha) = w / l_CE at most sin(alpha_max)."""
    s = min(width / l_ce, MAX_SIN)
    return math.sqrt(1.0 - s * s)


@kernel
def fibre_curves(a, l_ce, l_mtu, l_opt, l_slack, width):
    """The first half of elastic.compliant: (cos alpha, f_L, f_PE, l_T / l_slack, f_T) at the
    fibre length l_CE."""
    cos_a = cos_pennation(l_ce, width)
    ln = l_ce / l_opt
    f_l = curve_value(FL, ln)[0]
    f_pe = curve_value(FPE, ln)[0]
    tendon = (l_mtu - l_ce * cos_a) / l_slack
    return cos_a, f_l, f_pe, tendon, curve_value(FT, tendon)[0]


@kernel(inline="always")
def _start_solve(S, m, a, cos_a, f_l, f_pe, f_t):
    """S[m]: the bracket and Newton's start of elastic.damped_velocity."""
    target = f_t / cos_a - f_pe
    af = a * f_l
    lo = (target - af * FV.y1) / DAMPING
    hi = target / DAMPING
    S[m, S_V] = min(max((target - af) / (af * _DYDX_ISO + DAMPING), lo), hi)
    S[m, S_LO], S[m, S_HI], S[m, S_AF], S[m, S_FPE] = lo, hi, af, f_pe
    S[m, S_COS], S[m, S_FT], S[m, S_FL], S[m, S_FV], S[m, S_BUSY] = cos_a, f_t, f_l, 1.0, 1.0


@kernel
def damped_velocities(S):
    """elastic.damped_velocity of every muscle m with S[m, S_BUSY] set, their Newton iterations
    in lockstep (each muscle's own operations in elastic.py's order, stopping on its own): one
    muscle's iterations are a chain of dependent latencies, several muscles' are independent,
    so the processor overlaps them (measured: 30 % less time than muscle by muscle). Leaves
    v~ in S[:, S_V] and f_V(v~) in S[:, S_FV]."""
    for _ in range(ITERATIONS):
        busy = False
        for m in range(S.shape[0]):
            if S[m, S_BUSY] == 0.0:
                continue
            v, af, cos_a, f_t = S[m, S_V], S[m, S_AF], S[m, S_COS], S[m, S_FT]
            fv, dfv = curve_value(FV, v)
            S[m, S_FV] = fv
            r = (af * fv + S[m, S_FPE] + DAMPING * v) * cos_a - f_t
            if not abs(r) > V_TOL:
                S[m, S_BUSY] = 0.0
                continue
            busy = True
            lo, hi = S[m, S_LO], S[m, S_HI]
            if r < 0:
                lo = v
            if r > 0:
                hi = v
            step = v - r / ((af * dfv + DAMPING) * cos_a)
            S[m, S_V] = step if (step > lo and step < hi) else 0.5 * (lo + hi)
            S[m, S_LO], S[m, S_HI] = lo, hi
        if not busy:
            return


@kernel
def inextensible(a, l_mtu, v_mtu, fmax, l_opt, l_slack, width, l_min):
    """elastic.inextensible: (F, l_CE, v_CE, f_L, active, passive, tendon strain)."""
    l_min_pen = width / MAX_SIN
    along = l_mtu - l_slack
    l_ce = math.sqrt(width * width + along * along) if along >= l_min_pen * _COS_MAX_PENNATION else l_min_pen
    l_ce = max(l_ce, l_min)
    cos_a = cos_pennation(l_ce, width)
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
    return fibre * cos_a, l_ce, v * (l_opt * V_MAX), f_l, active, passive, tendon - 1.0


@kernel(inline="always")
def _static_residual(a, l, l_mtu, l_opt, l_slack, width):
    """(g, dg/dl) of `equilibrium` (elastic._static_residual), on the exact curves."""
    cos_a = cos_pennation(l, width)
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

def millard_columns(E, tendons, b, activation, fmax, l_opt, l_slack, dt, out):
    """The Millard muscles of biped b (their TENDON codes in `tendons`): their outputs (out[:, m])
    from their activation at the step's start (activation[b, m], before the stage updates it),
    their fibres advanced. Nothing when E is None. One call per biped, every array taken once:
    an array passed to, or taken from a record in, the per-muscle loop costs an atomic reference
    count each time (measured: a third of the stage's time)."""


def tendon_rows(E, tendons, b, l_slack, out):
    """The report's muscles of biped b in a set with Millard muscles: tendon strain (l_MTU -
    l_CE) / l_slack - 1, tendon force = their force. Nothing when E is None."""


@overload(millard_columns, inline="always")
def _millard_columns(E, tendons, b, activation, fmax, l_opt, l_slack, dt, out):
    if is_none(E):
        return lambda E, tendons, b, activation, fmax, l_opt, l_slack, dt, out: None

    def impl(E, tendons, b, activation, fmax, l_opt, l_slack, dt, out):
        _millard_biped(E.width, E.l_min, E.fibre_length, E.started, E.solve[b], tendons, b, activation,
                       fmax, l_opt, l_slack, dt, out)
    return impl


@kernel
def _millard_biped(width, l_min, fibre_length, started, S, tendons, b, activation, fmax, l_opt, l_slack,
                   dt, out):
    """millard_columns of biped b, its arrays handed over once (a function of its own, not
    inlined: an inlined body with early returns and branch-local values draws Numba's
    NumbaIRAssumptionWarning, and builds slower)."""
    any_elastic = False
    for m in range(tendons.shape[0]):
        code = tendons[m]
        S[m, S_BUSY] = 0.0
        if code == ELASTIC:                        # elastic.compliant's first half
            a, lo, ls = activation[b, m], l_opt[b, m], l_slack[b, m]
            if not started[b, m]:
                fibre_length[b, m] = equilibrium(a, out[O_LENGTH, m], lo, ls, width[b, m], l_min[b, m])
                started[b, m] = True
            cos_a, f_l, f_pe, tendon, f_t = fibre_curves(a, fibre_length[b, m], out[O_LENGTH, m], lo, ls,
                                                         width[b, m])
            _start_solve(S, m, a, cos_a, f_l, f_pe, f_t)
            out[O_STRAIN, m] = tendon - 1.0
            any_elastic = True
        elif code == INEXTENSIBLE:
            lo = l_opt[b, m]
            fib = inextensible(activation[b, m], out[O_LENGTH, m], out[O_VELOCITY, m], fmax[b, m],
                               lo, l_slack[b, m], width[b, m], l_min[b, m])
            _write_column(out, m, lo, fib[0], fib[1], fib[2], fib[3], fib[4], fib[5], fib[6])
    if not any_elastic:
        return
    damped_velocities(S)
    for m in range(tendons.shape[0]):             # its second half, and elastic.advance
        if tendons[m] == ELASTIC:
            fm, lo, shortest, l_ce = fmax[b, m], l_opt[b, m], l_min[b, m], fibre_length[b, m]
            v, fv, f_l = S[m, S_V], S[m, S_FV], S[m, S_FL]
            if l_ce <= shortest and v <= 0:       # clamped
                v, active, passive = 0.0, 0.0, 0.0
            else:
                active = fm * (S[m, S_AF] * fv)
                passive = fm * (S[m, S_FPE] + DAMPING * v)
            v_ce = v * (lo * V_MAX)
            fibre_length[b, m] = max(l_ce + dt * v_ce, shortest)
            _write_column(out, m, lo, fm * S[m, S_FT], l_ce, v_ce, f_l, active, passive,
                          out[O_STRAIN, m])


@kernel(inline="always")
def _write_column(out, m, l_opt, force, l_ce, v_ce, f_l, active, passive, strain):
    out[O_FORCE, m] = force
    out[O_FIBRE_LENGTH, m] = l_ce
    out[O_FIBRE_VELOCITY, m] = v_ce
    out[O_FORCE_LENGTH, m] = f_l
    out[O_ACTIVE, m] = active
    out[O_PASSIVE, m] = passive
    out[O_LNORM, m] = l_ce / l_opt
    out[O_STRAIN, m] = strain
    out[O_TENDON, m] = force


@overload(tendon_rows, inline="always")
def _tendon_rows(E, tendons, b, l_slack, out):
    if is_none(E):
        return lambda E, tendons, b, l_slack, out: None

    def impl(E, tendons, b, l_slack, out):
        _report_tendon_rows(tendons, b, l_slack, out)
    return impl


@kernel
def _report_tendon_rows(tendons, b, l_slack, out):
    """tendon_rows' body (called, not inlined: inlined into the overload it drew Numba's
    NumbaIRAssumptionWarning)."""
    for m in range(tendons.shape[0]):
        if not is_millard(tendons[m]):
            out[O_STRAIN, m] = (out[O_LENGTH, m] - out[O_FIBRE_LENGTH, m]) / l_slack[b, m] - 1.0
            out[O_TENDON, m] = out[O_FORCE, m]


@kernel(inline="always")
def is_millard(code):
    """The TENDON code is Millard et al. 2013's (elastic or inextensible)."""
    return code == ELASTIC or code == INEXTENSIBLE
