"""build(biped) -> Model: checks the tree, orders bodies breadth-first, lays out q/qd and the
padded DOF table, and places contact spheres on the foot boxes' bottom corners and the toes."""
from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np

from gaits.errors import MusclegaitError
from gaits.muscles import joint_actuation
from gaits.schema import (Biped, Gait, JointActuation, MuscleSet, body_order, breadth_first,
                          foot_bodies)
from simkit import contact as contact_law
from simkit import spatial
from simkit.kinematics import forward_kinematics
from simkit.muscle import build_muscles, crossing_arms, generalized_arms, muscle_paths
from simkit.types import (ACTUATION_CODES, BALL, HINGE, JOINT_CODES, MUSCLE, NQ_OF, NV_OF, PASSIVE,
                          ROOT_NQ, ROOT_NV, UNIVERSAL, JointSprings, Model, DEFAULT_ENGINE, check_engine)

CORNER_RADIUS = 0.01        # radius of the spheres placed at the foot boxes' bottom corners
# s: the time steps `build` takes. The step is explicit (semi-implicit Euler), so it must resolve
# the stiffest motion: the foot's contact spheres (Hunt-Crossley, ~1.5e5 N/m and up to 3000 N s/m
# of friction damping each) under the 0.2 kg toes, and SimBiCon's PD damping on light bodies.
# Measured on the seven bipV2 gaits (10 s, compiled engine): all walk up to dt = 0.7 ms, three
# fail at 0.8 ms, fWalk and fJog diverge within 0.2 s from 1 ms on. Below 10 us a 10 s
# rollout is a million steps for no gain in accuracy.
MIN_DT, MAX_DT = 1e-5, 0.001


def _unit(v) -> np.ndarray:
    v = np.asarray(v, float)
    n = np.linalg.norm(v)
    if n == 0:
        raise MusclegaitError("a joint axis has zero length")
    return v / n


def _bfs_joints(biped: Biped):
    """The joints in breadth-first order (gaits.schema.breadth_first) and each body's depth,
    after checking that they form one tree rooted at biped.root."""
    seen_child = set()
    names = {b.name for b in biped.bodies}
    for j in biped.joints:
        for side in (j.parent, j.child):
            if side not in names:
                raise MusclegaitError(f"joint {j.name!r} names a missing body {side!r}")
        if j.child in seen_child:
            raise MusclegaitError(f"body {j.child!r} has two parents")
        if j.child == biped.root:
            raise MusclegaitError(f"the root {biped.root!r} cannot be a joint's child")
        if j.type not in JOINT_CODES:
            raise MusclegaitError(f"joint {j.name!r}: unknown joint type {j.type!r}")
        seen_child.add(j.child)
    order = breadth_first(biped.root, biped.joints)
    depth = {biped.root: 0}
    for j in order:
        depth[j.child] = depth[j.parent] + 1
    if len(order) != len(biped.joints) or len(depth) != len(biped.bodies):
        raise MusclegaitError(f"biped {biped.name!r}: bodies not connected to the root {biped.root!r}")
    return order, depth


def build(source: Biped | Gait, dt: float = 0.0005, *, armature: float | None = None,
          damping: float = 0.0, limit_stiffness: float = 1000.0, limit_damping: float = 10.0,
          contact: dict | None = None, all_body_contact: bool = False,
          muscles: MuscleSet | None = None, muscle_options: dict | None = None,
          engine: str | None = None) -> Model:
    """Build the static Model of a biped (or of a gait's biped).

    armature (kg m^2; default: the biped file's `armature`, 0 for SimBiCon's bipeds) and damping
    (N m s/rad) apply to every internal DOF; soft joint limits
    push back with limit_stiffness (N m/rad) and limit_damping (N m s/rad) beyond their stops.
    muscles: the muscle set whose `mode(joint)` drives each joint (torque | muscle | passive,
    with the passive joints' spring–dampers) and whose muscles act on the muscle-driven joints;
    without one every joint is torque-driven. muscle_options: keywords of
    `simkit.muscle.build_muscles` (delay_scale, activation_rate, tau_act, tau_deact, direct).
    engine: what runs the model's rollouts, "compiled" or "numpy" (`simkit.engine`; default
    `simkit.engine.DEFAULT_ENGINE`).
    """
    engine = check_engine(DEFAULT_ENGINE if engine is None else engine)
    biped = source.biped if isinstance(source, Gait) else source
    _check(biped, dt)
    joints, depth = _bfs_joints(biped)
    body_names = body_order(biped)
    index = {n: i for i, n in enumerate(body_names)}
    bodies = [biped.body(n) for n in body_names]
    body_parent, levels, ancestors = _tree(joints, body_names, depth, index)
    d = _dofs(joints)
    nv = d.nv
    arm = np.full(nv, biped.armature if armature is None else armature)
    arm[:6] = 0.0
    damp = np.full(nv, damping)
    damp[:6] = 0.0
    jtype = d.jtype
    univ, hinge = np.flatnonzero(jtype == UNIVERSAL), np.flatnonzero(jtype == HINGE)
    first_scalar = {k: int(np.flatnonzero(d.scalar_joint == k)[0]) for k in np.concatenate((univ, hinge))}
    joint_mode, springs = _actuation(biped, joints, jtype, d.scalar_joint, np.flatnonzero(jtype == BALL), muscles)
    model = Model(
        biped=biped, dt=dt, body_names=body_names, joint_names=tuple(j.name for j in joints),
        joint_type=jtype, body_parent=body_parent,
        joint_parent=body_parent[1:].copy(), joint_child=np.arange(1, len(bodies)),
        levels=levels, ancestors=ancestors,
        body_mass=np.array([b.mass for b in bodies], float),
        body_inertia=np.array([b.inertia for b in bodies], float),
        parent_pos=np.array([j.parent_pos for j in joints], float),
        child_pos=np.array([j.child_pos for j in joints], float),
        axes_child=d.axes_child, axes_parent=d.axes_parent, dof_index=d.dof_index,
        q_index=d.q_index, ball_q=d.ball_q, ball_v=d.ball_v,
        scalar_q=d.scalar_q, scalar_v=d.scalar_v, scalar_joint=d.scalar_joint,
        scalar_slot=d.scalar_slot, scalar_axis=d.scalar_axis,
        ball_joint=np.flatnonzero(jtype == BALL), hinge_joint=hinge,
        hinge_scalar=np.array([first_scalar[k] for k in hinge], int), univ_joint=univ,
        univ_b=np.array([first_scalar[k] for k in univ], int),
        univ_a=np.array([first_scalar[k] + 1 for k in univ], int),
        armature=arm, damping=damp, limit_lo=d.limit_lo, limit_hi=d.limit_hi, limit_axes=d.limit_axes,
        limit_stiffness=limit_stiffness, limit_damping=limit_damping,
        contact={**contact_law.DEFAULTS, **(contact or {})},
        q_ref=_reference_pose(biped, d), **_contact_spheres(biped, bodies, index, all_body_contact),
        **_shape_probes(bodies), joint_mode=joint_mode, springs=springs, engine=engine,
    )
    if muscles is None or not muscles.muscles:     # a set may only assign joint modes
        driven = [n for n, mode in zip(model.joint_names, joint_mode) if mode == MUSCLE]
        if driven:
            raise MusclegaitError(f"muscle set {muscles.name!r} has no muscles, but joint "
                                  f"{driven[0]!r} is muscle-driven: it would have no actuator")
        return model
    return _with_muscles(model, muscles, muscle_options or {})


def _check(biped: Biped, dt: float) -> None:
    if not MIN_DT <= dt <= MAX_DT:
        raise MusclegaitError(f"dt = {dt:g} s: must be in [{MIN_DT:g}, {MAX_DT:g}] s (the explicit "
                              f"step against the contact's stiffness: the gaits diverge from 1 ms on)")
    for b in biped.bodies:
        if not (b.mass > 0 and all(i > 0 for i in b.inertia)):
            raise MusclegaitError(f"body {b.name!r}: mass and inertia must be positive")


def _tree(joints, body_names, depth, index):
    """(body_parent (nb,), levels: (start, stop) body ranges per depth, ancestors (nb, nb))."""
    nb = len(body_names)
    body_parent = np.array([-1] + [index[j.parent] for j in joints])
    levels, start = [], 1
    for d in range(1, max(depth.values()) + 1):
        stop = start + sum(1 for n in body_names if depth[n] == d)
        levels.append((start, stop))
        start = stop
    ancestors = np.zeros((nb, nb))
    for i in range(nb):
        k = i
        while k >= 0:
            ancestors[i, k] = 1.0
            k = body_parent[k]
    return body_parent, tuple(levels), ancestors


def _dofs(joints) -> SimpleNamespace:
    """Each joint's coordinates, velocities, axes and limits (the Model's fields of the same
    names), nq and nv; refuses limits with lo > hi."""
    nj = len(joints)
    jtype = np.array([JOINT_CODES[j.type] for j in joints])
    axes_child = np.zeros((nj, 3, 3))
    axes_parent = np.zeros((nj, 3, 3))
    dof_index = -np.ones((nj, 3), int)
    limit_lo = np.full((nj, 3), -np.inf)
    limit_hi = np.full((nj, 3), np.inf)
    limit_axes = np.zeros((nj, 3, 3))
    q_index, ball_q, ball_v = [], [], []
    scalar_q, scalar_v, scalar_joint, scalar_slot, scalar_axis = [], [], [], [], []
    iq, iv = ROOT_NQ, ROOT_NV
    for k, j in enumerate(joints):
        t = jtype[k]
        lim = list(j.limits)
        if t == BALL:
            axes_child[k] = np.eye(3)
            swing1, twist = _unit(j.axes[0]), _unit(j.axes[1])
            limit_axes[k] = np.stack((swing1, np.cross(swing1, twist), twist), axis=1)
            if len(lim) == 6:
                # ODE AMotor stops; the second axis's high stop is maxSwing1 (SimBiCon notes §8.1)
                limit_lo[k] = lim[0], lim[2], lim[4]
                limit_hi[k] = lim[1], lim[1], lim[5]
            ball_q.append(iq)
            ball_v.append(iv)
            dof_index[k] = iv, iv + 1, iv + 2
        elif t == HINGE:
            a = _unit(j.axes[0])
            axes_child[k][:, 0] = a
            if len(lim) == 2:
                limit_lo[k, 0], limit_hi[k, 0] = lim
            scalar_q.append(iq), scalar_v.append(iv), scalar_joint.append(k)
            scalar_slot.append(0), scalar_axis.append(a)
            dof_index[k, 0] = iv
        else:                       # universal: slot 0 = b (parent-fixed), slot 1 = a (child-fixed)
            a, b = _unit(j.axes[0]), _unit(j.axes[1])
            axes_parent[k][:, 0] = b
            axes_child[k][:, 1] = a
            if len(lim) == 4:
                limit_lo[k, 0], limit_hi[k, 0] = lim[2], lim[3]
                limit_lo[k, 1], limit_hi[k, 1] = lim[0], lim[1]
            for slot, axis in ((0, b), (1, a)):
                scalar_q.append(iq + slot), scalar_v.append(iv + slot), scalar_joint.append(k)
                scalar_slot.append(slot), scalar_axis.append(axis)
            dof_index[k, :2] = iv, iv + 1
        q_index.append(slice(iq, iq + NQ_OF[t]))
        iq += NQ_OF[t]
        iv += NV_OF[t]
    bad = np.argwhere(limit_lo > limit_hi)
    if len(bad):                    # a ball's second stop pair is (minSwing2, maxSwing1), §8.1
        k, slot = bad[0]
        raise MusclegaitError(f"joint {joints[k].name!r}: its lower limit is above its upper one "
                              f"on DOF {slot} ({limit_lo[k, slot]:g} > {limit_hi[k, slot]:g})")
    return SimpleNamespace(
        jtype=jtype, axes_child=axes_child, axes_parent=axes_parent, dof_index=dof_index,
        limit_lo=limit_lo, limit_hi=limit_hi, limit_axes=limit_axes, q_index=tuple(q_index),
        ball_q=np.array(ball_q, int), ball_v=np.array(ball_v, int),
        scalar_q=np.array(scalar_q, int), scalar_v=np.array(scalar_v, int),
        scalar_joint=np.array(scalar_joint, int), scalar_slot=np.array(scalar_slot, int),
        scalar_axis=np.array(scalar_axis, float).reshape(-1, 3), nq=iq, nv=iv)


def _reference_pose(biped: Biped, d) -> np.ndarray:
    """q_ref: the root at the biped's root position, every joint at identity."""
    q_ref = np.zeros(d.nq)
    q_ref[:3] = biped.root_position
    q_ref[3] = 1.0
    for s in d.ball_q:
        q_ref[s] = 1.0
    return q_ref


def _with_muscles(model: Model, mset: MuscleSet, options: dict) -> Model:
    """The model with the set's MuscleModel, the muscle-driven joints' passive damping and the
    DOFs they leave to the controller (`torque_dofs`)."""
    damping, kept = model.damping.copy(), []
    for k, name in enumerate(model.joint_names):
        act = joint_actuation(mset, name)
        dofs = model.dof_index[k]
        if act.mode == "torque" and act.damping > 0:       # a torque joint's own passive viscosity
            damping[dofs[dofs >= 0]] = act.damping
        if act.mode != "muscle":
            continue
        damping[dofs[dofs >= 0]] = act.damping if act.damping > 0 else mset.joint_damping
        for slot in act.torque_dofs:
            if dofs[slot] < 0:
                raise MusclegaitError(f"muscle set {mset.name!r}: joint {name!r} has no DOF {slot}")
            kept.append(int(dofs[slot]))
    model = dataclasses.replace(model, muscles=build_muscles(model, mset, **options), damping=damping,
                                torque_kept_v=np.array(sorted(kept), int))
    _check_dofs_covered(model, mset.name)
    return model


def _check_dofs_covered(model: Model, set_name: str) -> None:
    """Every DOF of a muscle-driven joint, but its torque_dofs, has a muscle acting on it at the
    reference pose."""
    kin = forward_kinematics(model, model.q_ref[None], np.zeros((1, model.nv)))
    mm = model.muscles
    world = kin.pos[0, mm.point_body] + np.einsum("pij,pj->pi", kin.R[0, mm.point_body],
                                                  mm.point_pos)
    short = np.linalg.norm(world[mm.seg_b] - world[mm.seg_a], axis=1) < 1e-9
    if short.any():                 # e.g. both at one joint centre: no length at any pose
        s = int(np.flatnonzero(short)[0])
        m = mm.names[mm.seg_muscle[s]]
        i = s - int(mm.seg_start[mm.seg_muscle[s]])
        raise MusclegaitError(f"muscle set {set_name!r}: muscle {m!r}: via points {i} and {i + 1} "
                              f"coincide at the reference pose (a segment of no length has no "
                              f"direction)")
    reach = np.abs(generalized_arms(model, mm, kin, crossing_arms(mm, kin, muscle_paths(mm, kin)))[0]).max(0)
    for k, name in enumerate(model.joint_names):
        if model.joint_mode[k] != MUSCLE:
            continue
        for slot in range(3):
            v = model.dof_index[k, slot]
            if v >= 0 and v not in model.torque_kept_v and reach[v] < 1e-6:
                raise MusclegaitError(f"muscle set {set_name!r}: joint {name!r} is muscle-driven but "
                                      f"no muscle acts on its DOF {slot}; add one or list the DOF "
                                      f"in its torque_dofs")


def _actuation(biped, joints, jtype, scalar_joint, ball_joint, muscles: MuscleSet | None):
    """(joint_mode (nj,), JointSprings of the passive joints or None) from a muscle set."""
    nj = len(joints)
    if muscles is None:
        return np.zeros(nj, int), None
    names = [j.name for j in joints]
    where = f"muscle set {muscles.name!r}"
    if muscles.default not in ACTUATION_CODES:
        raise MusclegaitError(f"{where}: default mode {muscles.default!r} is not one of {', '.join(ACTUATION_CODES)}")
    seen = set()
    for a in muscles.actuation:
        if a.joint not in names:
            raise MusclegaitError(f"{where}: joint {a.joint!r} is not a joint of biped {biped.name!r} "
                                  f"(joints: {', '.join(names)})")
        if a.joint in seen:
            raise MusclegaitError(f"{where}: joint {a.joint!r} is listed twice")
        seen.add(a.joint)
        if a.mode not in ACTUATION_CODES:
            raise MusclegaitError(f"{where}: joint {a.joint!r}: mode {a.mode!r} is not one of {', '.join(ACTUATION_CODES)}")
        ndof = NV_OF[jtype[names.index(a.joint)]]
        if len(a.rest) not in (0, ndof):
            raise MusclegaitError(f"{where}: joint {a.joint!r}: rest has {len(a.rest)} values, the joint has {ndof} DOF")
        if not (a.stiffness >= 0 and a.damping >= 0):
            raise MusclegaitError(f"{where}: joint {a.joint!r}: stiffness and damping must be >= 0")
    mode = np.array([ACTUATION_CODES[muscles.mode(n)] for n in names])
    listed = {a.joint: a for a in muscles.actuation}
    passive = [(k, listed.get(n, JointActuation(n, "passive"))) for k, n in enumerate(names) if mode[k] == PASSIVE]
    if not passive:
        return mode, None
    scalar, scalar_k, scalar_b, scalar_rest, ball, ball_k, ball_b, ball_rest = ([] for _ in range(8))
    for k, a in passive:
        rest = np.asarray(a.rest, float) if a.rest else np.zeros(NV_OF[jtype[k]])
        if jtype[k] == BALL:                   # rest: a rotation vector
            angle = float(np.linalg.norm(rest))
            axis = rest / angle if angle > 0 else np.array([1.0, 0.0, 0.0])
            ball.append(int(np.flatnonzero(ball_joint == k)[0]))
            ball_k.append(a.stiffness), ball_b.append(a.damping)
            ball_rest.append(spatial.axis_angle_quat(axis, angle))
        else:                                  # rest per angle, in q's order (universal: b, a)
            for slot, s in enumerate(np.flatnonzero(scalar_joint == k)):
                scalar.append(int(s)), scalar_k.append(a.stiffness), scalar_b.append(a.damping)
                scalar_rest.append(rest[slot])
    return mode, JointSprings(
        scalar=np.array(scalar, int), scalar_k=np.array(scalar_k, float),
        scalar_b=np.array(scalar_b, float), scalar_rest=np.array(scalar_rest, float),
        ball=np.array(ball, int), ball_k=np.array(ball_k, float), ball_b=np.array(ball_b, float),
        ball_rest=np.array(ball_rest, float).reshape(-1, 4))


def _shape_probes(bodies) -> dict:
    """Points whose height tells whether a body touches the ground: sphere centres, capsule
    end centres (with their radius) and box corners."""
    pb, pp, pr = [], [], []
    for i, body in enumerate(bodies):
        for sh in body.shapes:
            if sh.kind == "sphere":
                pts, r = [sh.a], sh.radius
            elif sh.kind == "capsule":
                pts, r = [sh.a, sh.b], sh.radius
            else:
                pts = [(x, y, z) for x in (sh.a[0], sh.b[0]) for y in (sh.a[1], sh.b[1]) for z in (sh.a[2], sh.b[2])]
                r = 0.0
            for p in pts:
                pb.append(i), pp.append(p), pr.append(r)
    return dict(probe_body=np.array(pb, int), probe_pos=np.array(pp, float).reshape(-1, 3),
                probe_radius=np.array(pr, float))


def _contact_spheres(biped: Biped, bodies, index, all_bodies: bool) -> dict:
    """Spheres on the bottom corners of each foot's box shapes and on its toes' spheres (the
    feet: gaits.schema.foot_bodies); with all_bodies, also on every other body's sphere and
    capsule ends (foot index -1)."""
    names = foot_bodies(biped)
    for foot, _ in names:
        if not any(s.kind == "box" for s in biped.body(foot).shapes):
            raise MusclegaitError(f"biped {biped.name!r}: foot {foot!r} has no box shape to put contact spheres on")
    feet = [(index[f], index[t]) for f, t in names]
    sb, sp, sr, sf = [], [], [], []
    for side, (foot, toe) in enumerate(feet):
        for shape in bodies[foot].shapes:
            if shape.kind != "box":
                continue
            lo, hi = np.minimum(shape.a, shape.b), np.maximum(shape.a, shape.b)
            for x in (lo[0], hi[0]):
                for z in (lo[2], hi[2]):
                    sb.append(foot), sp.append((x, lo[1] + CORNER_RADIUS, z))
                    sr.append(CORNER_RADIUS), sf.append(side)
        if toe != foot:
            for shape in bodies[toe].shapes:
                if shape.kind == "sphere":
                    sb.append(toe), sp.append(shape.a), sr.append(shape.radius), sf.append(side)
    if all_bodies:
        used = set(sb)
        for i, body in enumerate(bodies):
            if i in used:
                continue
            for shape in body.shapes:
                ends = [shape.a] if shape.kind == "sphere" else [shape.a, shape.b] if shape.kind == "capsule" else []
                for p in ends:
                    sb.append(i), sp.append(p), sr.append(shape.radius), sf.append(-1)
    sb, sf = np.array(sb), np.array(sf)
    return dict(sphere_body=sb, sphere_pos=np.array(sp, float), sphere_radius=np.array(sr, float),
                sphere_foot=sf, foot_bodies=np.array(feet),
                sphere_to_body=(sb[None, :] == np.arange(len(bodies))[:, None]).astype(float),
                sphere_to_foot=(sf[None, :] == np.arange(2)[:, None]).astype(float))
