"""Fixed via points standing in for OpenSim's conditional and moving path points.

A muscle whose path has ConditionalPathPoints (present only while a coordinate lies in a range:
a wrap around a joint, crudely) or MovingPathPoints (whose location follows a coordinate:
gait2392's quadriceps insertions, standing in for the patella) has, along that coordinate c, an
MTU length L_os(c) no path of fixed points has exactly. Here each such point becomes a fixed
via point on its body, placed where our path's length (on our imported skeleton, its knee a
fitted hinge) best matches L_os: least squares over FIT_SAMPLES values of c across its range
clipped to FIT_RANGE (the other coordinates at 0), lengths and their slopes (moment arms) both,
by Levenberg-Marquardt from the point's own location (a moving point's at the default pose; it
gets a second, "groove" point on the joint's parent body, so that a fixed point on each side of
the joint stands in for the patella); a conditional point may instead
be dropped, whichever of keeping and dropping (each combination, for a muscle with several)
fits better. L_os is computed here from the model's own joint functions (`osim_poses`), not
by OpenSim.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np

from storage.interop.opensim_coords import rotation
from storage.interop.osim_import.document import GROUND, Document
from storage.interop.osim_import.coordinates import q_of
from storage.interop.osim_import.skeleton import ours
from simkit.kinematics import forward_kinematics

FIT_RANGE = (math.radians(-90), math.radians(40))    # the poses of walking: knee to -90 deg, hip flexion to 40
ARM_WEIGHT = 0.5          # rad: a moment-arm error counts as much as this times a length error
FIT_SAMPLES = 60
ITERATIONS = 40
GROOVE = 0.01             # m: a groove point starts this far up its body from the moving point
PRIOR = 1e-3              # weight pulling each point toward its start (keeps LM well posed)


def osim_poses(doc: Document, values: dict) -> dict:
    """{body: (R (N, 3, 3), p (N, 3))}: each body's frame in the root body's frame, OpenSim's
    axes, at coordinate values {name: (N,)} (the others at 0, as `coordinates.q_of`), from the
    joints' own transform functions."""
    n = len(next(iter(values.values())))
    value = lambda name: np.broadcast_to(values.get(name, 0.0), (n,))
    root = next(j.child for j in doc.joints if j.parent == GROUND)
    poses = {root: (np.broadcast_to(np.eye(3), (n, 3, 3)), np.zeros((n, 3)))}
    pending = [j for j in doc.joints if j.parent != GROUND]
    while pending:
        for j in [j for j in pending if j.parent in poses]:
            R = np.broadcast_to(np.eye(3), (n, 3, 3))
            for r in j.rotations:
                angle = r.function(value(r.coordinate)) if r.coordinate else r.function(np.zeros(n))
                R = R @ rotation([r.axis], np.asarray(angle)[:, None])
            t = sum((np.asarray(a.function(value(a.coordinate) if a.coordinate else np.zeros(n)))[:, None]
                     * a.axis for a in j.translations), np.zeros((n, 3)))
            Rp, pp = poses[j.parent]
            origin = j.parent_offset + t - np.einsum("nij,j->ni", R, j.child_offset)
            poses[j.child] = (Rp @ R, pp + np.einsum("nij,nj->ni", Rp, origin))
            pending.remove(j)
    return poses


def osim_length(doc: Document, muscle, poses, values: dict) -> np.ndarray:
    """(N,) the muscle's length in OpenSim at `poses` (osim_poses of `values`)."""
    n = len(next(iter(values.values())))
    points = []
    for p in muscle.points:
        local = np.broadcast_to(p.location, (n, 3))
        if p.type == "MovingPathPoint":
            local = np.stack([np.broadcast_to(f(values.get(c, 0.0)), (n,)) for c, f in p.moving], 1)
        R, pos = poses[p.body]
        world = pos + np.einsum("nij,nj->ni", R, local)
        if p.type == "ConditionalPathPoint":
            c = np.broadcast_to(values.get(p.coordinate, 0.0), (n,))
            active = (p.range[0] <= c) & (c <= p.range[1])
            points.append((world, active))
        else:
            points.append((world, np.ones(n, bool)))
    total = np.zeros(n)
    for k in range(n):                        # the active points of pose k, in order
        pts = np.array([w[k] for w, on in points if on[k]])
        total[k] = np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()
    return total


def fit_points(doc: Document, sim, maps, muscle, coms) -> tuple[list, float, str] | None:
    """(via [(body, our pos)], rms error (m), what was done) for a muscle with conditional or
    moving points depending on one coordinate; None when it has none (or several coordinates)."""
    coords = {p.coordinate for p in muscle.points if p.type == "ConditionalPathPoint"} | \
             {c for p in muscle.points if p.type == "MovingPathPoint" for c, _ in p.moving}
    if len(coords) != 1:
        return None
    name = coords.pop()
    coord = next(c for j in doc.joints for c in j.coordinates if c.name == name)
    lo, hi = max(coord.range[0], FIT_RANGE[0]), min(coord.range[1], FIT_RANGE[1])
    c = np.linspace(lo, hi, FIT_SAMPLES)
    target = osim_length(doc, muscle, osim_poses(doc, {name: c}), {name: c})
    q = q_of(sim, maps, [name], c[:, None])
    kin = forward_kinematics(sim, q, np.zeros((len(c), sim.nv)))
    body = {n: i for i, n in enumerate(sim.body_names)}
    points, start, free = _with_grooves(doc, muscle, coms)
    conditional = [i for i in free if points[i].type == "ConditionalPathPoint"]
    best = None
    for drop in itertools.chain.from_iterable(itertools.combinations(conditional, k)
                                              for k in range(len(conditional) + 1)):
        kept = [i for i in range(len(points)) if i not in drop]
        bodies = [body[points[i].body] for i in kept]
        R, pos = kin.R[:, bodies], kin.pos[:, bodies]               # (N, P, 3, 3), (N, P, 3)
        movable = [k for k, i in enumerate(kept) if i in free]
        local = np.array([start[i] for i in kept])
        local, rms = _levenberg_marquardt(R, pos, local, movable, target, c[1] - c[0])
        if best is None or rms < best[1] - 1e-12:
            best = ([(points[i].body, tuple(float(v) + 0.0 for v in local[k]))
                     for k, i in enumerate(kept)], rms, drop)
    via, rms, drop = best
    dropped = ", ".join(points[i].name for i in drop)
    note = (f"muscle {muscle.name}: {', '.join(points[i].name for i in free if i not in drop)}"
            f"{' fitted' if len(free) > len(drop) else ''}{'; ' if drop and len(free) > len(drop) else ''}"
            f"{(dropped + ' dropped') if drop else ''} along {name} "
            f"({math.degrees(lo):.0f}..{math.degrees(hi):.0f} deg): MTU length "
            f"{1000 * rms:.1f} mm rms off OpenSim's")
    return via, rms, note


def _with_grooves(doc, muscle, coms):
    """(points, our start positions, the free ones' indices): the muscle's points with a groove
    point on the parent body before each moving point (a fixed point on each side of the joint
    stands in for the patella), starting GROOVE proximal of the moving point's default place."""
    poses = osim_poses(doc, {"": np.zeros(1)})
    parent = {j.child: j.parent for j in doc.joints}
    points, start, free = [], [], []
    for p in muscle.points:
        loc = p.location
        if p.type == "MovingPathPoint":
            loc = np.array([f(0.0) for _, f in p.moving])
            (Rb, pb), (Rp, pp) = poses[p.body], poses[parent[p.body]]
            groove = Rp[0].T @ (pb[0] + Rb[0] @ loc - pp[0]) + np.array([0.0, GROOVE, 0.0])
            free.append(len(points))
            points.append(replace(p, name=f"{p.name}-groove", body=parent[p.body], type="PathPoint"))
            start.append(ours(groove - coms[parent[p.body]]))
        if p.type != "PathPoint":
            free.append(len(points))
        points.append(p)
        start.append(ours(loc - coms[p.body]))
    return points, start, free


def _residual(L, target, dc):
    """Length errors and moment-arm errors (differences along the samples over their step)."""
    return np.concatenate((L - target, ARM_WEIGHT * np.diff(L - target) / dc))


def _lengths(R, pos, local):
    world = pos + np.einsum("npij,pj->npi", R, local)
    d = np.diff(world, axis=1)
    seg = np.linalg.norm(d, axis=2)
    return d / seg[..., None], seg.sum(1)


def _levenberg_marquardt(R, pos, local, movable, target, dc):
    """Move the `movable` points (body-frame positions `local` (P, 3)) so that the path's
    lengths and their slopes fit target's (N,); returns (local, rms length error)."""
    local = local.copy()
    e, L = _lengths(R, pos, local)
    if movable:
        start = local[movable].copy()
        lam = 1e-3
        cost = np.sum(_residual(L, target, dc) ** 2)
        for _ in range(ITERATIONS):
            J = []
            for k in movable:                      # dL/dx_k = e_in - e_out, dx_k/dr_k = R_k
                g = np.zeros((len(target), 3))
                if k > 0:
                    g += e[:, k - 1]
                if k < local.shape[0] - 1:
                    g -= e[:, k]
                J.append(np.einsum("ni,nij->nj", g, R[:, k]))
            J = np.concatenate(J, axis=1)                                  # (N, 3 m)
            J = np.concatenate((J, ARM_WEIGHT * np.diff(J, axis=0) / dc))
            prior = (local[movable] - start).ravel()
            H = J.T @ J + PRIOR * np.eye(J.shape[1])
            grad = J.T @ _residual(L, target, dc) + PRIOR * prior
            step = np.linalg.solve(H + lam * np.diag(np.diag(H)), -grad)
            trial = local.copy()
            trial[movable] += step.reshape(-1, 3)
            e_t, L_t = _lengths(R, pos, trial)
            cost_t = np.sum(_residual(L_t, target, dc) ** 2) + \
                PRIOR * np.sum((trial[movable] - start) ** 2)
            if np.isfinite(cost_t) and cost_t < cost:
                local, e, L, cost, lam = trial, e_t, L_t, cost_t, lam / 3
            else:
                lam *= 10
            if np.abs(step).max() < 1e-9:
                break
    return local, float(np.sqrt(np.mean(_residual(L, target, dc) ** 2)))
