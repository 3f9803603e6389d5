"""The static structure of a batch's controllers (a ControlSpec), from controller 0: per FSM
state the trajectories resolved per stance (SWING_/STANCE_ names), component axes, reverse
signs, feedback axes, index maps from trajectories to PD "rows" (the nj joints, then the
root), and the layout of every spline in one padded table (SimBiCon notes §2.2, §4)."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from gaits.errors import MusclegaitError
from gaits.schema import STANCES, Controller, resolve_joint
from simkit.control.spec import LEFT, RIGHT, STANCE_CODES, TRANSITIONS, ControlSpec, StateSpec
from simkit.control.splines import SplineTable, controller_splines
from simkit.spatial import quat_mul


def _unit(v, what: str) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    n = float(np.linalg.norm(a))
    if a.shape != (3,) or not np.isfinite(n) or n == 0.0:
        raise MusclegaitError(f"{what}: axis {tuple(v)!r} is not a non-zero 3-vector")
    return a / n


def _resolve(name: str, stance: int, jindex: dict) -> int:
    """Trajectory name -> joint index (-1 for root), SimBiCon notes §2.2 (gaits.schema.resolve_joint)."""
    if name == "root":
        return -1
    res = resolve_joint(name, STANCES[stance])
    if res not in jindex:
        raise MusclegaitError(f"trajectory {name!r}: the biped has no joint {res!r}")
    return jindex[res]


def compile_spec(model, ref: Controller) -> ControlSpec:
    """The ControlSpec of controller `ref` on `model` (body_names, joint_names, joint_parent,
    joint_child, foot_bodies, nb, nj), in three passes: each FSM state's structure with its
    values in canonical columns (`_state_spec`), those columns mapped onto the spline table's
    order once every state is known (`_table_columns`), and the per-row tables of the PD batch."""
    if not ref.states:
        raise MusclegaitError(f"controller {ref.name!r} has no state")
    jnames = tuple(model.joint_names)
    nj, nb = len(jnames), len(model.body_names)
    jindex = {n: i for i, n in enumerate(jnames)}
    jparent = np.asarray(model.joint_parent, dtype=np.int64)
    jchild = np.asarray(model.joint_child, dtype=np.int64)
    root, hips = _root_and_hips(model, jparent, jchild)
    col = fcol = 0
    state_specs, signs = [], []                      # signs per state: (2, its splines) ±1
    for si, st in enumerate(ref.states):
        spec, sign, col, fcol = _state_spec(ref, si, st, col, fcol, hips, jindex, nj)
        state_specs.append(spec)
        signs.append(sign)
    starting, start_state = _start(ref)
    table, order, state_specs, sign, E, canon_labels, fb_labels = _table_columns(ref, state_specs, signs)
    S = table.S
    R = nj + 1
    bodies = np.concatenate([jchild, [root]])
    first = np.cumsum([0] + [s.n_traj + 1 for s in state_specs])
    row_traj = np.concatenate([s.row_map + f for s, f in zip(state_specs, first)])      # (2 ns, R)
    char = np.concatenate([s.char_frame for s in state_specs])
    traj_strength = np.concatenate([s.strength_cols for s in state_specs])[row_traj]
    has = np.concatenate([s.has_traj for s in state_specs])
    row_strength = np.concatenate([np.where(has, traj_strength[:, :nj], E + np.arange(nj)),
                                   np.full((len(has), 1), S + 1), traj_strength[:, nj:]], axis=1)
    parent = np.concatenate([jparent, [nb + 1]])                    # the root row: root frame
    return ControlSpec(
        nj=nj, nb=nb, joint_names=jnames, root_body=root, hips=hips,
        hip_child=jchild[hips], feet=np.asarray(model.foot_bodies)[:, 0],
        root_children=np.flatnonzero(jparent == root),
        joint_parent=jparent, row_child=bodies, row_traj=row_traj, row_strength=row_strength,
        row_frame=np.where(char, nb, parent) * 4,
        row_parent_w=np.where(char | (np.arange(R) == nj), 0.0, 1.0),
        states=tuple(state_specs),
        next_state=np.array([s.next_state for s in state_specs]),
        foot_down=np.array([s.foot_down for s in state_specs]),
        stance_rule=np.array([s.stance_rule for s in state_specs]),
        start_state=start_state, starting_stance=starting,
        splines=table, spline_sign=sign, n_values=E + nj, batch_tables={},
        spline_order=order, spline_labels=tuple(canon_labels[i] for i in order),
        fb_labels=tuple(fb_labels), row_labels=jnames + ("root",))


def _root_and_hips(model, jparent, jchild):
    """(the root body, [left, right] hip joint indices): SimBiController's hips are the joints
    that join each foot's leg to the root (lHip and rHip on bipV2, hip_l and hip_r on an
    imported OpenSim model), found by walking from the foot bodies up to the root."""
    nb = len(model.body_names)
    roots = sorted(set(range(nb)) - set(jchild.tolist()))
    if len(roots) != 1:
        raise MusclegaitError(f"the biped must have exactly one root body, found {roots}")
    root = roots[0]
    joint_of = {int(c): j for j, c in enumerate(jchild)}          # child body -> its joint
    hips = []
    for foot in np.asarray(model.foot_bodies)[:, 0]:
        body, joint = int(foot), None
        while body != root:
            joint = joint_of[body]
            body = int(jparent[joint])
        if joint is None:
            raise MusclegaitError(f"a SimBiCon biped's foot {model.body_names[foot]!r} may not "
                                  f"be its root")
        hips.append(joint)
    if hips[0] == hips[1]:
        raise MusclegaitError(f"a SimBiCon biped needs a hip for each foot; both feet hang from "
                              f"joint {model.joint_names[hips[0]]!r}")
    return root, np.array(hips)


def _state_spec(ref, si, st, col, fcol, hips, jindex, nj):
    """(StateSpec of FSM state si with canonical value columns from `col` (feedback columns from
    `fcol`), its spline signs (2, n), the next col, the next fcol)."""
    R = nj + 1
    n_states = len(ref.states)
    if st.index != si:
        raise MusclegaitError(f"controller {ref.name!r}: state {si} has index {st.index} "
                              f"(states must be numbered 0, 1, 2, ... in order)")
    if st.transition not in TRANSITIONS:
        raise MusclegaitError(f"controller {ref.name!r}: state {si}: transition "
                              f"{st.transition!r} is not one of {TRANSITIONS}")
    if st.stance not in STANCE_CODES:
        raise MusclegaitError(f"controller {ref.name!r}: state {si}: stance {st.stance!r} "
                              f"is not one of {tuple(STANCE_CODES)}")
    trajs = st.trajectories
    T = len(trajs)
    comps = [(ti, ci, co) for ti, tr in enumerate(trajs) for ci, co in enumerate(tr.components)]
    Nc = len(comps)
    cmax = max([len(tr.components) for tr in trajs] + [1])
    comp_sign = np.ones((2, Nc))
    comp_pad = np.full((T + 1, cmax), Nc, dtype=np.int64)
    comp_axes = np.zeros((T + 1, cmax, 3))
    comp_axes[..., 0] = 1.0
    fb_pos, fb_axis = [], []                      # flat (component slot, trajectory)
    for k, (ti, ci, co) in enumerate(comps):
        what = f"state {si} trajectory {trajs[ti].joint!r} component {ci}"
        comp_pad[ti, ci] = k
        comp_axes[ti, ci] = _unit(co.axis, what)
        if co.reverse_on == "left":
            comp_sign[LEFT, k] = -1.0
        elif co.reverse_on == "right":
            comp_sign[RIGHT, k] = -1.0
        elif co.reverse_on is not None:
            raise MusclegaitError(f"{what}: reverse_on {co.reverse_on!r} must be 'left', 'right' or None")
        if co.feedback is not None:
            fb_pos.append(ci * (T + 1) + ti)
            fb_axis.append(_unit(co.feedback.axis, f"{what} feedback"))
    Nf = len(fb_pos)
    comp_cols = np.arange(col, col + Nc + 1)          # the last: _table_columns makes it the 0
    strength_cols = np.arange(col + Nc, col + Nc + T + 1)   # idem, the 1
    dv_cols = tuple(range(col + Nc + T, col + Nc + T + 4))
    sign = np.ones((2, Nc + T + 4))
    sign[:, :Nc] = comp_sign
    sign[RIGHT, [Nc + T, Nc + T + 2]] = -1.0           # x of d0, v0 (SimBiCon notes §4.2)
    col += Nc + T + 4
    fb_slice = slice(fcol, fcol + Nf)
    fcol += Nf

    row_map = np.full((2, R), T, dtype=np.int64)
    has_traj = np.zeros((2, nj), dtype=bool)
    char_frame = np.zeros((2, R), dtype=bool)
    for stance in (LEFT, RIGHT):
        swing_hip = hips[RIGHT] if stance == LEFT else hips[LEFT]
        for ti, tr in enumerate(trajs):
            j = _resolve(tr.joint, stance, jindex)
            if j < 0:
                row_map[stance, nj] = ti
                continue
            row_map[stance, j] = ti
            has_traj[stance, j] = True
            if tr.character_frame or j == swing_hip:
                char_frame[stance, j] = True
    nxt = st.next_state if 0 <= st.next_state < n_states else 0
    spec = StateSpec(
        index=si, duration_col=si, next_state=nxt, foot_down=st.transition == "footDown",
        stance_rule=STANCE_CODES[st.stance], traj_names=tuple(tr.joint for tr in trajs),
        n_traj=T, theta_cols=comp_cols[comp_pad.T], mono=_monomials(comp_axes)[..., None],
        mono_pick=(np.arange(2 ** cmax) >> (cmax - 1 - np.arange(cmax))[:, None] & 1) * cmax
        + np.arange(cmax)[:, None],
        strength_cols=strength_cols,
        fb_axis=np.ascontiguousarray(np.array(fb_axis).reshape(Nf, 3).T)[:, None, None, :],
        fb_slice=fb_slice, fb_out=fb_slice, fb_cols=np.array(fb_pos, dtype=np.int64),   # mapped by _table_columns
        fb_off=np.array([[dv_cols[0], dv_cols[2]], [-1, -1], [dv_cols[1], dv_cols[3]]]),
        row_map=row_map, has_traj=has_traj, char_frame=char_frame)
    return spec, sign, col, fcol


def _start(ref):
    """(starting stance: LEFT, RIGHT or -1 for none, start state)."""
    if ref.starting_stance is None:
        starting = -1
    elif ref.starting_stance in ("left", "right"):
        starting = LEFT if ref.starting_stance == "left" else RIGHT
    else:
        raise MusclegaitError(f"controller {ref.name!r}: starting_stance "
                              f"{ref.starting_stance!r} must be 'left' or 'right'")
    return starting, ref.start_state if 0 <= ref.start_state < len(ref.states) else 0


def _table_columns(ref, state_specs, signs):
    """One table of every spline, the multi-knot ones first, and the states' canonical columns
    mapped onto it: (SplineTable, its order, the StateSpecs, spline signs (2, S + 2), E the
    first strength column, canonical labels, feedback labels)."""
    knots, canon_labels, _, fb_labels = controller_splines(ref)
    n_canon = np.array([len(k) for k in knots])
    order = SplineTable.order_multi_first(n_canon)        # table column c holds canonical order[c]
    table = SplineTable(n_canon[order], int(n_canon.max()))
    S = table.S
    E = S + 2 + len(fb_labels)             # value columns: splines, 0, 1, components with
    column = np.append(np.argsort(order), [S, S + 1])   # feedback, persisted strengths (nj)
    for i, s in enumerate(state_specs):
        # canonical index -> value column; past the state's components the constant 0, past
        # its strengths the constant 1, the missing y of d0 and v0 the 0; the components with
        # feedback take their feedback-adjusted columns
        theta = np.ascontiguousarray(np.where(s.theta_cols == s.strength_cols[0], S, column[s.theta_cols]))
        fb_cols = theta.reshape(-1)[s.fb_cols]
        fb_out = slice(S + 2 + s.fb_slice.start, S + 2 + s.fb_slice.stop)
        theta.reshape(-1)[s.fb_cols] = np.arange(fb_out.start, fb_out.stop)
        strength = column[s.strength_cols]
        strength[-1] = S + 1
        state_specs[i] = replace(s, theta_cols=theta, strength_cols=strength, fb_cols=fb_cols, fb_out=fb_out,
                                 fb_off=np.where(s.fb_off < 0, S, column[s.fb_off]))
    sign = np.ones((2, S + 2))
    sign[:, :S] = np.concatenate(signs, axis=1)[:, order]
    return table, order, state_specs, sign, E, canon_labels, fb_labels


def _monomials(axes: np.ndarray) -> np.ndarray:
    """(T, C, 3) component axes -> (2^C, 4, T): the product q_C-1 ⊗ ... ⊗ q_0 of rotations
    q_c = cos_c + sin_c (0, a_c) is sum_m mono[m] x_0[b_0] ... x_C-1[b_C-1] with x = (cos, sin)
    and m = the bits b_0 ... b_C-1 (b_0 the highest): mono[m] = e_C-1 ⊗ ... ⊗ e_0, e_c = 1 or
    (0, a_c) by b_c."""
    T, C, _ = axes.shape
    out = np.zeros((2 ** C, 4, T))
    for m in range(2 ** C):
        for t in range(T):
            q = np.array([1.0, 0.0, 0.0, 0.0])
            for c in range(C):
                if m >> (C - 1 - c) & 1:
                    q = quat_mul(np.concatenate([[0.0], axes[t, c]]), q)
            out[m, :, t] = q
    return out


