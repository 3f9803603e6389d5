"""The static muscle sub-record of a Model: via points, segments, joint crossings, delays.

Built once from a `gaits.schema.MuscleSet` by `build_muscles(model, muscle_set)`. Via points of
all muscles are flattened to nP points, the segments between consecutive points of a muscle to
nS segments; a *crossing* (nx of them) is one joint c on the tree path spanned by one segment s
(report §4.2): its moment arm is r = σ (p_s − j_c) × ŝ, σ = ±1 so that r is the torque on the
joint's child per newton of tension (the project's sign: torques act on the child)."""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from gaits.errors import MusclegaitError
from gaits.muscles import crossed_joints, joint_actuation, path_joints
from gaits.schema import BIARTICULAR_MODES, MAX_MUSCLE_DELAY, TENDON_MODELS, MuscleSet
from simkit.kinematics import forward_kinematics
from simkit.muscle import elastic
from simkit.muscle.paths import muscle_paths

DELAY_FOOT, DELAY_SHANK, DELAY_OTHER = 0.020, 0.010, 0.005   # Geijtenbeek et al. 2013
# the codes of gaits.schema's names, in their order (one definition: the schema's tuples)
BIARTICULAR = {mode: i for i, mode in enumerate(BIARTICULAR_MODES)}
TENDON = {model: i for i, model in enumerate(TENDON_MODELS)}
MEAN, POSITIVE, CLIP = (BIARTICULAR[m] for m in ("mean", "positive", "clip"))
SWITCHING, RIGID, ELASTIC, INEXTENSIBLE = (TENDON[m] for m in
                                           ("switching", "rigid", "elastic", "inextensible"))
EULER_LIMIT = 2.0           # explicit Euler is stable while |lambda| dt <= 2 (lambda: d v_CE/d l_CE)


@dataclass(frozen=True, eq=False)
class MuscleModel:
    """Static arrays of a muscle set on one biped (nm muscles). See the module docstring."""
    names: tuple[str, ...]
    point_body: np.ndarray      # (nP,) body of each via point
    point_pos: np.ndarray       # (nP, 3) via point in its body's CoM frame
    seg_a: np.ndarray           # (nS,) first point of each segment
    seg_b: np.ndarray           # (nS,) second point
    seg_muscle: np.ndarray      # (nS,) muscle of each segment
    seg_start: np.ndarray       # (nm,) first segment of each muscle (a muscle's are consecutive)
    pose_to_ends: np.ndarray    # (4 nb, 2 nS): [R_b | p_b] rows -> each segment's first point
                                # R_a r_a + p_a, then its second less its first
    body_to_seg: np.ndarray     # (nb, nS): +1 at the second point's body, -1 at the first's
    seg_to_body: np.ndarray     # (nS, nb) = -body_to_seg.T: sums segment wrenches into bodies
                                # (all in C order: BLAS's fast path)
    cross_seg: np.ndarray       # (nx,) segment of each crossing
    cross_joint: np.ndarray     # (nx,) joint crossed
    cross_sign: np.ndarray      # (nx,) sigma: +1 when the segment's first point is on the child side
    cross_muscle: np.ndarray    # (nx,) muscle of each crossing
    cross_start: np.ndarray     # (nm,) first crossing of each muscle (a muscle's are consecutive)
    cross_active: np.ndarray    # (nx,) bool: the crossing is at a muscle-driven joint (desired force)
    n_average: np.ndarray       # (nm,) number of such crossings per muscle
    one_to_one: bool            # muscles, segments and crossings coincide (each muscle a single
                                # segment across one muscle-driven joint): the maps between them
                                # are identities, and the stage skips them
    delay_steps: np.ndarray     # (nm,) neural delay in steps
    delay_rows: np.ndarray      # (H, nm): with the ring buffer's head at h, the row of each
                                # muscle's delayed excitation in the (H nm, B) history
    biarticular: int            # BIARTICULAR code
    static: bool                # distribution "static" (else the report's per-muscle rule)
    dof_joint: np.ndarray       # (nd,) joint of each muscle-driven DOF (not its torque_dofs)
    dof_slot: np.ndarray        # (nd,) its padded slot
    arm_to_dof: np.ndarray      # (3 nx, nd nm): crossing arms about each slot's axis -> R[d, m]
    cross_axes: np.ndarray      # (3 slots, 3, nx) flat index in Kinematics.S of the crossed
                                # joint's slot axes' components
    dof_axes: np.ndarray        # (3, nd) flat index in S of each DOF's axis components
    dof_torque: np.ndarray      # (3, nd) flat index in the (nj, 3) torques of its joint's torque
    tendon: int                 # TENDON code of the set
    fmax: np.ndarray            # (nm,) the set's values (per-biped copies live in MuscleParams)
    l_opt: np.ndarray
    l_slack: np.ndarray
    tendons: np.ndarray = None  # (nm,) TENDON code of each muscle (the set's unless it has its own)
    pennation: np.ndarray = None  # (nm,) alpha_opt (rad), the set's values
    fast_twitch: tuple = ()             # (nm,) fast-twitch fraction or None (energetics' default)
    activation_rate: float = 100.0      # c_a (1/s), report eq. 10
    tau_act: float | None = None        # asymmetric activation (s), Thelen form, if set
    tau_deact: float | None = None
    direct: bool = False                # report §7.1 check: the desired force itself, >= 0, is
                                        # applied (no Fmax, delay, activation or contraction)

    def __post_init__(self):
        if self.tendons is None:                   # every muscle the set's tendon
            object.__setattr__(self, "tendons", np.full(len(self.names), self.tendon, int))
        if self.pennation is None:
            object.__setattr__(self, "pennation", np.zeros(len(self.names)))

    @property
    def nm(self) -> int:
        return len(self.names)

    @cached_property
    def switching(self) -> np.ndarray:
        """(nm,) bool: the muscles with the report's switching tendon."""
        return self.tendons == SWITCHING

    @cached_property
    def mixed(self) -> bool:
        """Some muscle has another tendon model than the set's."""
        return bool((self.tendons != self.tendon).any())

    @cached_property
    def compliant(self) -> np.ndarray:
        """Indices of the muscles with the elastic tendon (a fibre-length state each)."""
        return np.flatnonzero(self.tendons == ELASTIC)

    @cached_property
    def inextensible(self) -> np.ndarray:
        """Indices of the Millard muscles with the inextensible tendon."""
        return np.flatnonzero(self.tendons == INEXTENSIBLE)

    @cached_property
    def millard_muscles(self) -> np.ndarray:
        """Indices of Millard et al. 2013's muscles (elastic or inextensible tendon)."""
        return np.flatnonzero(np.isin(self.tendons, (ELASTIC, INEXTENSIBLE)))

    @cached_property
    def millard(self) -> bool:
        """Any muscle is Millard et al. 2013's (elastic or inextensible tendon)."""
        return len(self.millard_muscles) > 0

    @property
    def history(self) -> int:
        """Length of the excitation ring buffer: the longest delay plus the current step."""
        return int(self.delay_steps.max(initial=0)) + 1

    def index(self, name: str) -> int:
        return self.names.index(name)


def default_delay(biped, muscle) -> float:
    """Geijtenbeek et al. 2013: 20 ms for a muscle attached to a foot (or toes), 10 ms to a lower leg,
    5 ms otherwise. Feet are bodies with a box shape, toes their children, lower legs their
    parents."""
    boxes = {b.name for b in biped.bodies if any(s.kind == "box" for s in b.shapes)}
    feet = boxes | {j.child for j in biped.joints if j.parent in boxes}
    shanks = {j.parent for j in biped.joints if j.child in boxes}
    bodies = {v.body for v in muscle.via}
    if bodies & feet:
        return DELAY_FOOT
    if bodies & shanks:
        return DELAY_SHANK
    return DELAY_OTHER


def build_muscles(model, mset: MuscleSet, *, delay_scale: float = 1.0,
                  activation_rate: float = 100.0, tau_act: float | None = None,
                  tau_deact: float | None = None, direct: bool = False) -> MuscleModel:
    """The MuscleModel of `mset` on the bodies and joints of `model` (a simkit Model).
    delay_scale multiplies every muscle's delay (0 = no neural delay); direct: the report's §7.1
    simplification (the desired forces applied directly)."""
    biped = model.biped
    bidx = {n: i for i, n in enumerate(model.body_names)}
    jidx = {n: i for i, n in enumerate(model.joint_names)}
    child_side = _subtrees(model)
    pb, pp, sa, sb, sm, xs, xj, xsg, xm, xact, delays = [], [], [], [], [], [], [], [], [], [], []
    for m_i, m in enumerate(mset.muscles):
        for v in m.via:
            if v.body not in bidx:
                raise MusclegaitError(f"muscle set {mset.name!r}: muscle {m.name!r}: biped "
                                      f"{biped.name!r} has no body {v.body!r}")
        first = len(pb)
        for v in m.via:
            pb.append(bidx[v.body]), pp.append(v.pos)
        for k in range(len(m.via) - 1):
            s_i = len(sa)
            a, b = first + k, first + k + 1
            sa.append(a), sb.append(b), sm.append(m_i)
            for jname in path_joints(biped, m.via[k].body, m.via[k + 1].body):
                c = jidx[jname]
                a_child = pb[a] in child_side[c]
                xs.append(s_i), xj.append(c), xsg.append(1.0 if a_child else -1.0), xm.append(m_i)
                xact.append(joint_actuation(mset, jname).mode == "muscle")
        if not any(xact[i] for i in range(len(xm)) if xm[i] == m_i):
            raise MusclegaitError(f"muscle set {mset.name!r}: muscle {m.name!r} crosses no "
                                  f"muscle-driven joint ({', '.join(crossed_joints(biped, m))})")
        d = (default_delay(biped, m) if m.delay is None else m.delay) * delay_scale
        if not 0 <= d <= MAX_MUSCLE_DELAY:          # the ring buffer holds d / dt rows per muscle
            raise MusclegaitError(f"muscle set {mset.name!r}: muscle {m.name!r}: a neural delay of "
                                  f"{d:g} s (delay_scale {delay_scale:g}); it must be in "
                                  f"[0, {MAX_MUSCLE_DELAY:g}] s")
        delays.append(int(round(d / model.dt)))
    tendons = _tendon_codes(mset)
    pennation = np.radians([m.pennation_deg for m in mset.muscles])
    nm, nP = len(mset.muscles), len(pb)
    sa, sb, sm = np.array(sa, int), np.array(sb, int), np.array(sm, int)
    point_body = np.array(pb, int)
    point_pos = np.array(pp, float).reshape(-1, 3)
    onehot = (point_body[None, :] == np.arange(model.nb)[:, None]).astype(float)    # (nb, nP)
    pose = np.zeros((model.nb, 4, nP))                   # [R_b | p_b] rows -> R_b r + p_b per point
    pose[:, :3] = onehot[:, None, :] * point_pos.T[None]
    pose[:, 3] = onehot
    pose = pose.reshape(model.nb * 4, nP)
    body_to_seg = np.ascontiguousarray(onehot[:, sb] - onehot[:, sa])
    pose_to_ends = np.ascontiguousarray(np.concatenate((pose[:, sa], pose[:, sb] - pose[:, sa]), axis=1))
    delays = np.array(delays, int)
    H = int(delays.max(initial=0)) + 1
    delay_rows = (np.arange(H)[:, None] - delays) % H * nm + np.arange(nm)
    xm, xact = np.array(xm, int), np.array(xact, bool)
    mm = MuscleModel(
        names=tuple(m.name for m in mset.muscles), point_body=point_body,
        point_pos=point_pos, seg_a=sa, seg_b=sb, seg_muscle=sm,
        seg_start=np.searchsorted(sm, np.arange(nm)),
        pose_to_ends=pose_to_ends, body_to_seg=body_to_seg,
        seg_to_body=(onehot[:, sa] - onehot[:, sb]).T.copy(), cross_seg=np.array(xs, int),
        cross_joint=np.array(xj, int), cross_sign=np.array(xsg),
        cross_muscle=xm, cross_start=np.searchsorted(xm, np.arange(nm)), cross_active=xact,
        n_average=np.bincount(xm[xact], minlength=nm).astype(float),
        one_to_one=len(xm) == len(sa) == nm and bool(xact.all()) and np.array_equal(xs, sm)
        and np.array_equal(sm, np.arange(nm)),
        delay_steps=delays, delay_rows=delay_rows, biarticular=BIARTICULAR[mset.biarticular],
        static=mset.distribution == "static", **_dof_map(model, mset, np.array(xj, int), xm, xact, nm),
        tendon=TENDON[mset.tendon], fmax=np.array([m.fmax for m in mset.muscles], float),
        l_opt=np.array([m.l_opt for m in mset.muscles], float),
        l_slack=np.array([m.l_slack for m in mset.muscles], float),
        fast_twitch=tuple(m.fast_twitch for m in mset.muscles),
        activation_rate=activation_rate, tau_act=tau_act, tau_deact=tau_deact, direct=direct,
        tendons=tendons, pennation=pennation)
    if mm.millard and not direct:
        _check_tendons(model, mm, mset.name)
    return mm


def _tendon_codes(mset: MuscleSet) -> np.ndarray:
    """(nm,) TENDON codes; an unknown tendon model is one line."""
    codes = []
    for m in mset.muscles:
        name = mset.tendon_of(m)
        if name not in TENDON:
            raise MusclegaitError(f"muscle set {mset.name!r}: muscle {m.name!r}: unknown tendon "
                                  f"model {name!r} (known: {', '.join(TENDON_MODELS)})")
        codes.append(TENDON[name])
    return np.array(codes, int)


def _check_tendons(model, mm: MuscleModel, set_name: str) -> None:
    """Each elastic tendon's explicit Euler step is stable at the model's dt
    (`elastic.euler_stiffness`), and no Millard muscle's tendon is too short for its path: at
    the reference pose the relaxed MTU (a = 0) must balance below Fmax."""
    for i in mm.compliant:
        stiff = elastic.euler_stiffness(mm.l_opt[i] / mm.l_slack[i], mm.pennation[i], model.dt)
        if stiff > EULER_LIMIT:
            raise MusclegaitError(
                f"muscle set {set_name!r}: muscle {mm.names[i]!r}: its elastic tendon "
                f"(l_slack/l_opt {mm.l_slack[i] / mm.l_opt[i]:.2f}) is too stiff for explicit Euler "
                f"at dt = {model.dt:g} s (|lambda| dt up to {stiff:.2f} > {EULER_LIMIT:g}): give it "
                f'tendon = "inextensible" (a tendon this short hardly stretches) or a smaller dt')
    kin = forward_kinematics(model, model.q_ref[None], np.zeros((1, model.nv)))
    length = muscle_paths(mm, kin).length[0]
    millard = mm.millard_muscles
    force = elastic.passive_tension(length[millard], mm.l_opt[millard], mm.l_slack[millard],
                                    mm.pennation[millard], mm.tendons[millard] == ELASTIC)
    for k in np.flatnonzero(force >= 1.0):
        i = millard[k]
        raise MusclegaitError(
            f"muscle set {set_name!r}: muscle {mm.names[i]!r}: its tendon (l_slack "
            f"{mm.l_slack[i]:g} m) is too short for its path ({length[i]:.4g} m at the reference "
            f"pose): the relaxed fibre and tendon balance only at {force[k]:.2f} Fmax")


def _dof_map(model, mset, cross_joint, cross_muscle, active, nm) -> dict:
    """The muscle-driven DOFs, the map from crossing arms (per slot) to the (nd, nm) DOF moment
    arms, and where the slots' rotation axes and the DOFs' torques lie in a flat row of the
    kinematics' S (nj, 6, 3) and of the torques (nj, 3)."""
    dofs = []
    for k, name in enumerate(model.joint_names):
        act = joint_actuation(mset, name)
        if act.mode == "muscle":
            dofs += [(k, s) for s in range(3) if model.dof_index[k, s] >= 0 and s not in act.torque_dofs]
    index = {d: i for i, d in enumerate(dofs)}
    nx = len(cross_joint)
    arm_to_dof = np.zeros((3 * nx, len(dofs) * nm))
    for x, (c, m) in enumerate(zip(cross_joint, cross_muscle)):
        for s in range(3):
            if active[x] and (c, s) in index:
                arm_to_dof[s * nx + x, index[(c, s)] * nm + m] = 1.0
    dof_joint = np.array([c for c, _ in dofs], int)
    dof_slot = np.array([s for _, s in dofs], int)
    comp = np.arange(3)
    flat_S = lambda joint, row, slot: np.ravel_multi_index((joint, row, slot), (model.nj, 6, 3))
    return dict(dof_joint=dof_joint, dof_slot=dof_slot, arm_to_dof=arm_to_dof,
                cross_axes=flat_S(cross_joint, comp[None, :, None], comp[:, None, None]),
                dof_axes=flat_S(dof_joint, comp[:, None], dof_slot),
                dof_torque=dof_joint * 3 + comp[:, None])


def _subtrees(model) -> list[set[int]]:
    """Per joint, the bodies on its child side (the child's subtree)."""
    out = []
    for j in range(model.nj):
        child = model.joint_child[j]
        out.append({b for b in range(model.nb) if model.ancestors[b, child] > 0})
    return out
