"""SimBiCon's Catmull-Rom trajectories (SimBiCon notes §4.3, `GenericTrajectory::evaluate_catmull_rom`).

A trajectory is a list of knots (t_k, p_k) sorted by t. At φ <= t_0 it returns p_0, at
φ >= t_last it returns p_last (values are held constant outside the knot range, SimBiCon notes §8.8).
Otherwise it finds the segment [t1, t2] that holds φ (t1 <= φ < t2), takes the neighbours p0,
p3 (an end knot is its own neighbour), u = (φ - t1)/(t2 - t1), and the tangents
m1 = (p2 - p0)/2, m2 = (p3 - p1)/2 — NOT scaled by the uneven knot spacing — and returns

    p1 (2u³ - 3u² + 1) + m1 (u³ - 2u² + u) + p2 (-2u³ + 3u²) + m2 (u³ - u²).

`catmull_rom` is the scalar reference; `eval_splines` evaluates S padded splines for B bipeds
at once (each biped has its own φ, knot phases and knot values); `controller_splines` lists a
controller's splines in the canonical order the compiler lays out.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gaits.errors import MusclegaitError
from gaits.schema import Controller


def catmull_rom(knots, phi: float) -> float:
    """Scalar reference: knots = [(t, value), ...] sorted by t (at least one)."""
    ts = [float(k[0]) for k in knots]
    ps = [float(k[1]) for k in knots]
    n = len(ts)
    if n == 0:
        raise ValueError("a trajectory needs at least one knot")
    if phi <= ts[0]:
        return ps[0]
    if phi >= ts[-1]:
        return ps[-1]
    i = next(k for k in range(n) if phi < ts[k])      # first knot after phi
    p0 = ps[i - 2] if i - 2 >= 0 else ps[i - 1]
    p1, p2 = ps[i - 1], ps[i]
    p3 = ps[i + 1] if i + 1 < n else ps[i]
    u = (phi - ts[i - 1]) / (ts[i] - ts[i - 1])
    m1 = 0.5 * (p2 - p0)
    m2 = 0.5 * (p3 - p1)
    u2 = u * u
    u3 = u2 * u
    return p1 * (2 * u3 - 3 * u2 + 1) + m1 * (u3 - 2 * u2 + u) + p2 * (-2 * u3 + 3 * u2) + m2 * (u3 - u2)


class SplineTable:
    """Static layout of S splines padded to K knots: spline s uses columns 0..n[s]-1.

    The splines with several knots come first (columns 0..Sm-1), the constants (one knot)
    after them: `order_multi_first` gives that order. Padding (made by `pad_knots`): phases
    continue past the last knot (t_last + 1, + 2, ...) and values repeat the last value."""

    def __init__(self, n_knots: np.ndarray, k_max: int):
        self.n = np.asarray(n_knots, dtype=np.int64)                 # (S,)
        if np.any(self.n < 1):
            raise ValueError("every spline needs at least one knot")
        self.S = len(self.n)
        self.K = int(k_max)
        self.Sm = int(np.sum(self.n > 1))
        if np.any(self.n[:self.Sm] < 2):
            raise ValueError("splines with several knots must come first")
        self.Km = int(self.n[:self.Sm].max()) if self.Sm else 1     # knots used by multi splines
        self._base = {}

    @staticmethod
    def order_multi_first(n_knots) -> np.ndarray:
        """A stable permutation putting the splines with several knots first."""
        n = np.asarray(n_knots)
        return np.concatenate([np.flatnonzero(n > 1), np.flatnonzero(n <= 1)])

    def base(self, B: int) -> np.ndarray:
        """(B, Sm) offsets of each (biped, multi spline) in the flat segment table."""
        b = self._base.get(B)
        if b is None:
            b = (np.arange(B)[:, None] * self.Sm + np.arange(self.Sm)[None, :]) * (self.Km + 1)
            self._base[B] = b
        return b

    def pad_knots(self, knots_per_spline) -> tuple[np.ndarray, np.ndarray]:
        """[(t, v), ...] per spline -> padded (S, K) phase and value arrays."""
        t = np.zeros((self.S, self.K))
        v = np.zeros((self.S, self.K))
        for s, knots in enumerate(knots_per_spline):
            n = len(knots)
            assert n == self.n[s]
            t[s, :n] = [k[0] for k in knots]
            v[s, :n] = [k[1] for k in knots]
            t[s, n:] = t[s, n - 1] + np.arange(1, self.K - n + 1)
            v[s, n:] = v[s, n - 1]
        return t, v

    def segments(self, t: np.ndarray, v: np.ndarray) -> "Segments":
        """The per-biped segment table of padded knots t, v (B, S, K) (see `Segments`)."""
        B, Sm, Km = t.shape[0], self.Sm, self.Km
        const = np.zeros((B, self.S - Sm + 2))
        const[:, :self.S - Sm] = v[:, Sm:, 0]
        const[:, -1] = 1.0
        tm, vm = t[:, :Sm, :Km], v[:, :Sm, :Km]
        n = self.n[:Sm, None]                                        # (Sm, 1)
        c = np.arange(Km + 1)                                        # knots at or before phi
        s = np.arange(Sm)[:, None]
        i1, i2 = np.maximum(c - 1, 0), np.minimum(c, Km - 1)         # segment [i1, i2]
        p0, p1 = vm[:, s, np.maximum(c - 2, 0)], vm[:, s, i1]        # (B, Sm, Km+1)
        p2, p3 = vm[:, s, i2], vm[:, s, np.minimum(c + 1, n - 1)]
        t1 = tm[:, s, i1]
        den = tm[:, s, i2] - t1
        m1, m2 = 0.5 * (p2 - p0), 0.5 * (p3 - p1)
        # the Hermite form p1 h00 + m1 h10 + p2 h01 + m2 h11 as a cubic in u, for Horner
        seg = np.stack([2.0 * p1 + m1 - 2.0 * p2 + m2, -3.0 * p1 - 2.0 * m1 + 3.0 * p2 - m2,
                        m1, p1, t1, den])                              # (6, B, Sm, Km+1)
        # outside the knots and on a zero-length segment (reached only at phi = t_0 when t_0
        # is repeated): a constant, u = 0 (den = inf)
        end = (c == 0) | (c >= n)
        flat = end | (den <= 0.0)
        seg[:3] = np.where(flat, 0.0, seg[:3])
        seg[3] = np.where(c >= n, vm[..., -1:], np.where(flat, vm[..., :1], p1))   # padding repeats p_last
        seg[4] = np.where(flat, 0.0, t1)
        seg[5] = np.where(flat, np.inf, den)
        # count t_0 only once phi is past it: SimBiCon returns p_0 at phi <= t_0
        tc = tm.copy()
        tc[..., 0] = np.nextafter(tc[..., 0], np.inf)
        return Segments(tc, np.ascontiguousarray(seg.reshape(6, -1).T), const)


@dataclass(frozen=True, eq=False)
class Segments:
    """What `eval_segments` reads, built once per batch by `SplineTable.segments`.

    tc (B, Sm, Km): the multi splines' knot phases, t_0 replaced by the next float up, so that
    c = #(tc <= phi) is 0 for phi <= t_0, k for t_(k-1) <= phi < t_k and n at or past the last
    knot; seg (B*Sm*(Km+1), 6): per count c the cubic a u³ + b u² + m1 u + p1 of the segment it
    selects and its t1, t2 - t1 (a, b, m1, p1, t1, t2 - t1), constants at the ends; const
    (B, S - Sm + 2): the one-knot splines' values, then the constants 0 and 1."""
    tc: np.ndarray
    seg: np.ndarray
    const: np.ndarray


def eval_segments(table: SplineTable, segs: Segments, phi: np.ndarray, width: int = 0) -> np.ndarray:
    """All splines at phi (B,) -> (B, max(S + 2, width)): columns in table order, then the
    constants 0, 1 (further columns left for the caller).

    u = (phi - t1)/(t2 - t1) as `catmull_rom`, its Hermite polynomial by Horner's rule
    (the same cubic, rounded differently: ~1e-16); every element depends on its own biped only."""
    B = phi.shape[0]
    Sm = table.Sm
    out = np.empty((B, max(table.S + 2, width)))
    out[:, Sm:table.S + 2] = segs.const
    if not Sm:
        return out
    c = segs.tc <= phi[:, None, None]                                # (B, Sm, Km)
    if B * table.Km <= 64:                    # few rows: one reduction is cheapest
        cnt = c.sum(-1)
    else:                                     # many rows: slice adds beat a short-axis reduce
        c = c.view(np.int8)
        cnt = c[..., 0] + c[..., 1]
        for k in range(2, table.Km):
            cnt = cnt + c[..., k]
    g = segs.seg.take(cnt + table.base(B), axis=0)                   # (B, Sm, 6): one row a read
    u = (phi[:, None] - g[..., 4]) / g[..., 5]
    np.add(((g[..., 0] * u + g[..., 1]) * u + g[..., 2]) * u, g[..., 3], out=out[:, :Sm])
    return out


def eval_splines(table: SplineTable, t: np.ndarray, v: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Evaluate all splines of padded knots t, v (B, S, K) at phi (B,) -> (B, S + 2), the two
    extra columns being the constants 0 (column S) and 1 (column S + 1). As in SimBiCon the
    end tests come first: phi <= t_0 gives p_0, phi >= t_last gives p_last."""
    return eval_segments(table, table.segments(t, v), phi)


def _sorted_knots(knots, default: float, what: str):
    """Knots sorted by phase (stable, as SimBiCon's addKnot); [] -> one constant knot."""
    if len(knots) == 0:
        return [(0.0, float(default))]
    ks = []
    for k in knots:
        if len(k) != 2 or not all(np.isfinite(np.asarray(k, dtype=float))):
            raise MusclegaitError(f"{what}: knot {k!r} is not a finite (phase, value) pair")
        ks.append((float(k[0]), float(k[1])))
    return sorted(ks, key=lambda k: k[0])


def controller_splines(c: Controller):
    """Every spline of controller c in the canonical order (per state: components, strengths,
    dTrajX/Z, vTrajX/Z) as sorted knot lists, their labels, its feedback terms and their labels."""
    splines, labels, fbs, fb_labels = [], [], [], []
    for si, st in enumerate(c.states):
        for tr in st.trajectories:
            for ci, co in enumerate(tr.components):
                what = f"{c.name}: state {si} {tr.joint} component {ci}"
                splines.append(_sorted_knots(co.knots, 0.0, what))
                labels.append(f"state{si}/{tr.joint}/component{ci}")
                if co.feedback is not None:
                    fbs.append(co.feedback)
                    fb_labels.append(f"state{si}/{tr.joint}/component{ci}")
        for tr in st.trajectories:
            splines.append(_sorted_knots(tr.strength, 1.0, f"{c.name}: state {si} {tr.joint} strength"))
            labels.append(f"state{si}/{tr.joint}/strength")
        for nm in ("d_traj_x", "d_traj_z", "v_traj_x", "v_traj_z"):
            splines.append(_sorted_knots(getattr(st, nm), 0.0, f"{c.name}: state {si} {nm}"))
            labels.append(f"state{si}/{nm}")
    return splines, labels, fbs, fb_labels
