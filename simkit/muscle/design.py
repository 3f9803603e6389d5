"""How the bipV2 muscle sets in `gaits/bipv2/muscles/` were made: `python -m simkit.muscle.design`
writes them (a test checks the shipped files equal a fresh run).

muscle-56 (report §7.5, fig. 16): one uniarticular agonist/antagonist pair per DOF of the 28.
Each route has two via points, P on the parent and C on the child, in the plane through the joint
centre J normal to its DOF's axis e (at the reference pose, where every frame is aligned with the
world), so its moment arm lies along e (report §5 step 2). In that plane, with angles measured from
a reference direction u (the limb, or any normal direction for a twist) towards d = e x u, the
torque on the child per newton of tension is -|P||C| sin(phi_C - phi_P)/|C - P|: the arm keeps its
sign while phi_C - phi_P stays within (-pi, 0) (agonist of +e) or (0, pi) (antagonist) — no
segment passes to the wrong side of the joint (report §7.1). Rotating the DOF by theta turns
phi_C by theta, so the route holds over a DOF range [lo, hi] narrower than pi; phi_C - phi_P is
set at the middle of its admissible interval at the reference pose, P at distance r_p a little
off -u towards the muscle's side, and |C| so that the arm at the reference pose (at the held pose
for the DOFs `POSE` lists) is rho. Ranges
wider than pi (hips, shoulders) are designed over [-1.3, 1.3] rad of their range, the span of
gait and far beyond; a via-point route cannot hold over more than pi. The shoulders' ab/adduction
is designed around the hanging arm instead (`POSE`): bipV2's arms are horizontal at the reference
pose.
Fmax gives each muscle twice the 99th-percentile feedback torque of torque-actuated fWalk about
its DOF (10 s) at its arm, with OpenSim-like floors (gait2392 / Rajagopal; bipV2M.rbs); l_opt
is OpenSim-like; l_slack = mean l_MTU over that gait − l_opt, so the fibre sits near l_opt.

The elastic variants (muscle-56-elastic, wang2012-elastic; `elastic_variant`) give the leg
muscles Millard et al. 2013's muscle with gait2392's pennation and tendon slack to optimal fibre
length ratio r (Delp et al. 1990, as OpenSim's gait2392_millard2012muscle.osim; `GAIT2392`,
Fmax-weighted over the gait2392 muscles of each action, `LEG_GROUPS`), fitted to our routes over
that torque-driven fWalk: l_opt cos(alpha_opt) + l_slack = the stride's longest l_MTU (the relaxed
fibre reaches l_opt there, and a loaded tendon only shortens it: the fibres work on the ascending
limb and plateau of f_L), with l_slack = r l_opt unless the stride's l_MTU range is more than
half of l_opt cos(alpha_opt) (the relaxed fibre would then go below 0.5 l_opt): there l_opt is
twice that range and l_slack the rest, a shorter tendon than gait2392's. A muscle whose elastic
tendon would be too stiff for explicit Euler at bipV2's dt (`simkit.muscle.elastic.
euler_stiffness` > 2: l_slack below ~0.8 l_opt) gets the inextensible tendon, as OpenSim's
ignore_tendon_compliance. The trunk, neck, shoulder and elbow muscles keep the switching tendon
(gait2392 has no arm or neck muscles).
"""
from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from gaits import toml_io
from gaits.library import load_gait
from gaits.schema import Joint, JointActuation, Muscle, MuscleSet, ViaPoint
import simkit
from simkit import spatial
from simkit.compiled import cache
from simkit.compiled.engine import kernels
from simkit.muscle.elastic import euler_stiffness
from simkit.state import from_gait_state
from simkit.types import BALL, HINGE, State

OUT = Path(__file__).parents[2] / "gaits" / "bipv2" / "muscles"

# per joint (left-side name without the l/r prefix): limb direction u (left side), arm rho (m),
# parent point distance r_p (m) and its angle beta (rad) off -u, l_opt (m)
ROUTES = {
    "pelvis_torso": dict(u=(0, 1, 0), rho=0.08, r_p=0.15, beta=0.5, l_opt=0.10),
    "torso_head": dict(u=(0, 1, 0), rho=0.04, r_p=0.10, beta=0.5, l_opt=0.06),
    "Shoulder": dict(u=(1, 0, 0), rho=0.04, r_p=0.10, beta=0.5, l_opt=0.10),
    "Elbow": dict(u=(1, 0, 0), rho=0.03, r_p=0.20, beta=0.2, l_opt=0.10),
    "Hip": dict(u=(0, -1, 0), rho=0.06, r_p=0.15, beta=0.5, l_opt=0.12),
    "Knee": dict(u=(0, -1, 0), rho=0.045, r_p=0.25, beta=0.2, l_opt=0.09),
    "Ankle": dict(u=(0, -1, 0), rho=0.05, r_p=0.25, beta=0.2, l_opt=0.05),
    "ToeJoint": dict(u=(0, 0, 1), rho=0.02, r_p=0.06, beta=0.3, l_opt=0.03),
}
# passive viscosity of the muscle-driven joints, N m s/rad: it damps with no neural delay, which
# the delayed PD loop cannot (measured: a delayed PD term cannot damp); measured on fWalk with
# fWalk's own gains and the 20/10/5 ms delays (20 s, every failure criterion): 0 falls at 0.6 s,
# 10, 15 and 20 walk (1.05, 1.08, 1.11 m/s)
JOINT_DAMPING = 10.0
# the person-like calibration's damper (experiments/fwalk_muscle56_person_cma.toml)
PERSON_DAMPING = 2.0
LOW_DAMPING = "muscle-56-damping-2"
REFLEX_SET = "wang2012-damping-2"     # wang2012 at PERSON_DAMPING: the reflex gait's set
DESIGN_SPAN = 1.3           # ranges wider than pi are designed over [-1.3, 1.3]
# DOFs whose gait pose is far from the reference pose, (joint, slot) -> left-side angle (rad;
# the right side mirrors): bipV2's arms are modelled horizontal (a T-pose) and hang at -pi/2
# about the shoulder's z axis in every gait; a route designed around the T-pose has no moment
# arm there (0.1 mm), so its muscles saturate to hold the arm (measured: lShoulder_add 0.70 and
# lShoulder_abd 0.40 mean activation in the muscle-56 fWalk). Designed over [pose +- 1.3], the
# pose 1.4 rad rather than pi / 2: then the route still holds, with a small arm, at the T-pose
# (every muscle must act at the reference pose, simkit.build checks), and has 0.99 of its arm
# where the arm hangs.
POSE = {("Shoulder", 2): -1.4}
MARGIN = 0.05               # rad kept from the admissible interval's ends

# Fmax floors (N) per joint, from OpenSim-like values
FMAX_FLOOR = {"pelvis_torso": 1500, "torso_head": 300, "Shoulder": 500, "Elbow": 400,
              "Hip": 2000, "Knee": 2500, "Ankle": 1500, "ToeJoint": 300}
# names of the + and - direction of each DOF slot, left side (right ball joints mirror y and z)
DOF_NAMES = {
    "pelvis_torso": (("flex", "ext"), ("rotL", "rotR"), ("bendR", "bendL")),
    "torso_head": (("flex", "ext"), ("rotL", "rotR"), ("bendR", "bendL")),
    "Shoulder": (("rotF", "rotB"), ("hext", "hflex"), ("abd", "add")),
    "Elbow": (("ext", "flex"),),
    "Hip": (("ext", "flex"), ("exrot", "inrot"), ("abd", "add")),
    "Knee": (("flex", "ext"),),
    "Ankle": (("ev", "inv"), ("pf", "df")),
    "ToeJoint": (("flex", "ext"),),
}


def _base(name: str) -> str:
    return name[1:] if name[0] in "lr" and name[1:] in ROUTES else name


def _mirror(u, side):
    return (-u[0], u[1], u[2]) if side == "r" else tuple(u)


def _dof_axes(j: Joint):
    """World axes (at the reference pose) of the joint's DOFs, in qd order."""
    if j.type == "ball":
        return [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)]
    if j.type == "hinge":
        return [j.axes[0]]
    return [j.axes[1], j.axes[0]]          # universal: b (parent-fixed) then a (child-fixed)


def _v(*c):
    return tuple(float(x) for x in c)


def _add(a, b, s=1.0):
    return tuple(x + s * y for x, y in zip(a, b))


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _unit(a):
    n = math.sqrt(sum(x * x for x in a))
    return tuple(x / n for x in a)


def _pose(j: Joint, slot: int) -> float:
    """The gait's pose of the DOF where `POSE` lists it (mirrored on the right), else 0."""
    return POSE.get((_base(j.name), slot), 0.0) * (-1.0 if j.name[0] == "r" else 1.0)


def _design_range(j: Joint, slot: int):
    lo, hi = _limits(j)[slot]
    if _pose(j, slot):                             # centred on the pose the gait holds
        return _pose(j, slot) - DESIGN_SPAN, _pose(j, slot) + DESIGN_SPAN
    if hi - lo > math.pi - 2 * MARGIN:
        lo, hi = max(lo, -DESIGN_SPAN), min(hi, DESIGN_SPAN)
    return lo, hi


def _limits(j: Joint):
    """(lo, hi) per DOF slot, qd order. Ball limits are (swing1, swing2, twist) about the axes
    (swing1, swing1 x twist, twist) (SimBiCon notes §8.1); each qd axis is one of them, up to sign."""
    L = j.limits
    if j.type == "hinge":
        return [(L[0], L[1])] if L else [(-1.0, 1.0)]
    if j.type == "universal":
        return [(L[2], L[3]), (L[0], L[1])] if L else [(-1.0, 1.0)] * 2
    if not L:
        return [(-1.0, 1.0)] * 3
    swing1, twist = j.axes
    named = [(swing1, (L[0], L[1])), (_cross(swing1, twist), (L[2], L[3])), (twist, (L[4], L[5]))]
    out = []
    for e in _dof_axes(j):
        for axis, (lo, hi) in named:
            dot = sum(a * b for a, b in zip(axis, e))
            if abs(dot) > 0.99:
                out.append((lo, hi) if dot > 0 else (-hi, -lo))
    return out


def _route(j: Joint, slot: int, e, sign: float, r: dict, side: str):
    """Via points (P parent-local, C child-local) of the muscle whose arm is sign * rho * e."""
    u = _mirror(r["u"], side)
    if abs(sum(a * b for a, b in zip(u, e))) > 0.5:          # a twist: any normal direction
        u = (0.0, 0.0, 1.0) if abs(e[2]) < 0.5 else (1.0, 0.0, 0.0)
    d = _unit(_cross(e, u))
    lo, hi = _design_range(j, slot)
    if sign > 0:                                   # phi_C - phi_P + theta in (-pi, 0)
        delta = (-math.pi - lo - hi) / 2
    else:                                          # ... in (0, pi)
        delta = (math.pi - lo - hi) / 2
    phi_p = math.pi - r["beta"] if sign > 0 else math.pi + r["beta"]
    phi_c = phi_p + delta
    r_p = r["r_p"]
    at = delta + _pose(j, slot)                    # the angle between them at the sized pose
    s, c = abs(math.sin(at)), math.cos(at)
    arm = lambda rc: r_p * rc * s / math.sqrt(r_p * r_p + rc * rc - 2 * r_p * rc * c)
    rho = min(r["rho"], 0.9 * r_p * s)
    lo_c, hi_c = 1e-4, 2.0
    for _ in range(60):                            # bisection: arm(rc) increases with rc
        mid = 0.5 * (lo_c + hi_c)
        lo_c, hi_c = (mid, hi_c) if arm(mid) < rho else (lo_c, mid)
    r_c = 0.5 * (lo_c + hi_c)
    point = lambda radius, phi: tuple(radius * (math.cos(phi) * a + math.sin(phi) * b)
                                      for a, b in zip(u, d))
    to_local = lambda origin, w: tuple(round(x + y, 6) + 0.0 for x, y in zip(origin, w))
    return [ViaPoint(j.parent, to_local(j.parent_pos, point(r_p, phi_p))),
            ViaPoint(j.child, to_local(j.child_pos, point(r_c, phi_c)))]


# gait2392 (OpenSim's gait2392_millard2012muscle.osim, Delp et al. 1990), right side: muscle ->
# (Fmax N, l_opt m, l_slack m, pennation at l_opt deg)
GAIT2392 = {
    "glut_max1": (573, 0.142, 0.125, 5.0), "glut_max2": (819, 0.147, 0.127, 0.0),
    "glut_max3": (552, 0.144, 0.145, 5.0), "iliacus": (1073, 0.100, 0.100, 7.0),
    "psoas": (1113, 0.100, 0.160, 8.0), "glut_med1": (819, 0.0535, 0.078, 8.0),
    "glut_med2": (573, 0.0845, 0.053, 0.0), "glut_med3": (653, 0.0646, 0.053, 19.0),
    "glut_min1": (270, 0.068, 0.016, 10.0), "glut_min2": (285, 0.056, 0.026, 0.0),
    "glut_min3": (323, 0.038, 0.051, 1.0), "add_long": (627, 0.138, 0.110, 6.0),
    "add_brev": (429, 0.133, 0.020, 0.0), "add_mag1": (381, 0.087, 0.060, 5.0),
    "add_mag2": (343, 0.121, 0.120, 3.0), "add_mag3": (488, 0.131, 0.249, 5.0),
    "peri": (444, 0.026, 0.115, 10.0), "gem": (164, 0.024, 0.039, 0.0),
    "quad_fem": (381, 0.054, 0.024, 0.0), "semimem": (1288, 0.080, 0.359, 15.0),
    "semiten": (410, 0.201, 0.2555, 5.0), "bifemlh": (896, 0.109, 0.326, 0.0),
    "bifemsh": (804, 0.173, 0.089, 23.0), "rect_fem": (1169, 0.114, 0.310, 5.0),
    "vas_med": (1294, 0.089, 0.126, 5.0), "vas_int": (1365, 0.087, 0.136, 3.0),
    "vas_lat": (1871, 0.084, 0.157, 5.0), "med_gas": (1558, 0.060, 0.390, 17.0),
    "lat_gas": (683, 0.064, 0.380, 8.0), "soleus": (3549, 0.050, 0.250, 25.0),
    "tib_post": (1588, 0.031, 0.310, 12.0), "tib_ant": (905, 0.098, 0.223, 5.0),
    "per_brev": (435, 0.050, 0.161, 5.0), "per_long": (943, 0.049, 0.345, 10.0),
    "flex_dig": (310, 0.034, 0.400, 7.0), "flex_hal": (322, 0.043, 0.380, 10.0),
    "ext_dig": (512, 0.102, 0.345, 8.0), "ext_hal": (162, 0.111, 0.305, 6.0),
}
# the gait2392 muscles of each leg muscle's action (the 56 set's by joint and action, wang2012's
# by name)
LEG_GROUPS = {
    "Hip_ext": ("glut_max1", "glut_max2", "glut_max3"), "Hip_flex": ("iliacus", "psoas"),
    "Hip_abd": ("glut_med1", "glut_med2", "glut_med3"),
    "Hip_add": ("add_long", "add_brev", "add_mag1", "add_mag2", "add_mag3"),
    "Hip_exrot": ("peri", "gem", "quad_fem"), "Hip_inrot": ("glut_min1", "glut_min2", "glut_min3"),
    "Knee_ext": ("vas_med", "vas_int", "vas_lat"), "Knee_flex": ("bifemsh",),
    "Ankle_pf": ("soleus",), "Ankle_df": ("tib_ant",), "Ankle_ev": ("per_brev", "per_long"),
    "Ankle_inv": ("tib_post",), "ToeJoint_flex": ("flex_dig", "flex_hal"),
    "ToeJoint_ext": ("ext_dig", "ext_hal"),
    "GLU": ("glut_max1", "glut_max2", "glut_max3"), "HFL": ("iliacus", "psoas"),
    "HAM": ("semimem", "semiten", "bifemlh"), "RF": ("rect_fem",),
    "VAS": ("vas_med", "vas_int", "vas_lat"), "GAS": ("med_gas", "lat_gas"),
    "SOL": ("soleus",), "TA": ("tib_ant",),
}
ELASTIC_SETS = {"muscle-56": "muscle-56-elastic", "wang2012": "wang2012-elastic"}


def gait2392_tendon(group) -> tuple[float, float]:
    """(l_slack / l_opt, pennation deg) of a LEG_GROUPS entry: Fmax-weighted over its muscles."""
    rows = [GAIT2392[m] for m in LEG_GROUPS[group]]
    weight = sum(f for f, *_ in rows)
    ratio = sum(f * ls / lo for f, lo, ls, _ in rows) / weight
    return ratio, sum(f * pen for f, _, _, pen in rows) / weight


FIBRE_SPAN = 0.5            # of l_opt: the relaxed fibre's range over the stride, at most


def elastic_variant(mset: MuscleSet, length_range, dt: float = 0.0005) -> MuscleSet:
    """`mset` with Millard muscles in the legs (see the module docstring); length_range(muscle)
    -> its (shortest, longest) l_MTU over torque-driven fWalk (m)."""
    out = []
    for m in mset.muscles:
        key = m.name[1:] if m.name[0] in "lr" else m.name      # its action: "lHip_ext" -> "Hip_ext"
        if key not in LEG_GROUPS:
            out.append(m)                                       # the set's (switching) tendon
            continue
        ratio, pen = gait2392_tendon(key)
        ratio, pen = round(ratio, 3), round(pen, 1)
        cos_a = math.cos(math.radians(pen))
        shortest, longest = length_range(m)
        l_opt = round(max(longest / (ratio + cos_a), (longest - shortest) / (FIBRE_SPAN * cos_a)), 4)
        l_slack = round(longest - l_opt * cos_a, 4)
        stiff = euler_stiffness(l_opt / l_slack, math.radians(pen), dt) > 2.0
        out.append(replace(m, l_opt=l_opt, l_slack=l_slack, pennation_deg=pen,
                           tendon="inextensible" if stiff else "elastic"))
    return replace(mset, name=ELASTIC_SETS[mset.name], muscles=tuple(out))


def muscle_56(biped, torque_p99: dict, mean_length) -> MuscleSet:
    """The 56-muscle set. torque_p99[(joint, slot)] = (p99 of +, |p1| of -) feedback torque (N m);
    mean_length(muscle) -> its mean l_MTU over torque-driven fWalk (m)."""
    muscles = []
    for j in biped.joints:
        base = _base(j.name)
        side = j.name[0] if base != j.name else ""
        r = ROUTES[base]
        for slot, e in enumerate(_dof_axes(j)):
            names = DOF_NAMES[base][slot]
            if side == "r" and j.type == "ball" and slot > 0:
                names = names[::-1]                      # mirrored meaning of +y, +z
            for sign, label, k in ((1.0, names[0], 0), (-1.0, names[1], 1)):
                via = _route(j, slot, e, sign, r, side)
                need = 2.0 * torque_p99.get((j.name, slot), (0.0, 0.0))[k] / r["rho"]
                fmax = float(round(max(FMAX_FLOOR[base], need), -1))
                muscles.append(Muscle(f"{j.name}_{label}", tuple(via), fmax, r["l_opt"], 1.0))
    out = []
    for m in muscles:
        length = mean_length(m)
        l_opt = min(m.l_opt, 0.6 * length)
        out.append(replace(m, l_opt=round(l_opt, 4), l_slack=round(length - l_opt, 4)))
    return MuscleSet("muscle-56", tuple(out), default="muscle", joint_damping=JOINT_DAMPING)


def _gait_statistics(biped_gait, seconds=10.0):
    """(torque percentiles per DOF, functions of a muscle giving its mean and (shortest,
    longest) MTU length) from a torque-driven rollout.

    The files this writes are data shipped with the project, so every number here must have the
    same bits on every CPU. A 10 s walk is chaotic: a last-bit difference in its start grows to
    1e-3 rad and moves a percentile by a few N m (measured: OpenBLAS's Prescott kernel against
    its Haswell one moved 6 of the 56 Fmax by 10 N). So nothing here goes through BLAS, whose
    kernels (chosen per CPU) sum in their own order: the start state is `_start_state`'s, the
    rollout the compiled engine's, the kinematics after it the compiled engine's, and the sums
    over components are written out elementwise."""
    gait = biped_gait
    model = simkit.build(gait, engine="compiled")
    res = simkit.rollout(model, [gait.controller], seconds, initial=_start_state(model, gait),
                         record=simkit.Record(groups=("feedback_torques", "q_qd"), rate_hz=100))
    tr = res[0].trajectory
    kin = kernels().kin
    cache.enable([kin.forward_kinematics_batch])          # called here, not through the engine
    K = kin.make_kin_batch(model, len(tr["q"]))
    kin.forward_kinematics_batch(kin.kin_tables(model), np.ascontiguousarray(tr["q"]),
                                 np.ascontiguousarray(tr["qd"]), K)
    tau, S = tr["torque"], K.S[:, :, :3, :]             # (T, nj, 3) world; (T, nj, 3, 3) DOF axes
    per = (tau[:, :, 0, None] * S[:, :, 0] + tau[:, :, 1, None] * S[:, :, 1]) \
        + tau[:, :, 2, None] * S[:, :, 2]                # (T, nj, 3) per DOF slot, elementwise
    p99 = {}
    for k, name in enumerate(model.joint_names):
        for slot in range(3):
            if model.dof_index[k, slot] >= 0:
                x = per[:, k, slot]
                p99[(name, slot)] = (float(np.percentile(x, 99)), float(-np.percentile(x, 1)))
    index = {n: i for i, n in enumerate(model.body_names)}

    def point(v):                                        # (T, 3) world position of a via point
        R, p = K.R[:, index[v.body]], K.pos[:, index[v.body]]
        r = v.pos
        return p + (R[:, :, 0] * r[0] + R[:, :, 1] * r[1] + R[:, :, 2] * r[2])

    def lengths(m):
        """l_MTU (the via-point segments' lengths summed) over the rollout, (T,)."""
        ends = [point(v) for v in m.via]
        length = 0.0
        for a, b in zip(ends, ends[1:]):
            d = b - a
            length = length + np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2])
        return length

    def mean_length(m):
        """Mean l_MTU over the rollout; math.fsum: the correctly rounded sum, whatever the order."""
        length = lengths(m)
        return math.fsum(length) / len(length)

    return p99, mean_length, lambda m: (float(lengths(m).min()), float(lengths(m).max()))


def _dot3(a, b) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _mat_t_vec(q, v):
    """R(q)^T v for a unit quaternion q (w, x, y, z), written out."""
    R = spatial.quat_to_mat(np.asarray(q, float))
    return tuple(_dot3(R[:, i], v) for i in range(3))


def _start_state(model, gait):
    """`simkit.state.from_gait_state` of the gait's start state, with the dot products and
    norms written out (that function's `@` and `np.linalg.norm` go through BLAS); the design's
    test checks the two agree to rounding."""
    gs = gait.controller.start
    ref = from_gait_state(model, gs)                     # checks the joints; q_ref for the rest
    q, qd = ref.q[0].copy(), np.zeros(model.nv)
    joints = dict(gs.joints)
    unit = lambda v: np.asarray(v, float) / math.sqrt(sum(c * c for c in v))
    root_q = np.array(gs.root_quat, float)
    h_old = spatial.heading_angle(root_q)
    turn = spatial.axis_angle_quat(np.array([0.0, 1.0, 0.0]), gs.heading - h_old)
    root_q = unit(spatial.quat_mul(turn, root_q))
    q[:3], q[3:7] = gs.root_pos, root_q
    qd[:3] = spatial.quat_rotate(turn, np.array(gs.root_vel, float))
    qd[3:6] = _mat_t_vec(root_q, spatial.quat_rotate(turn, np.array(gs.root_omega, float)))
    for k, name in enumerate(model.joint_names):
        js = joints[name]
        qr, w_par = unit(js.quat), np.array(js.omega, float)
        sl, dof = model.q_index[k], model.dof_index[k]
        if model.joint_type[k] == BALL:
            q[sl] = qr
            qd[dof] = _mat_t_vec(qr, w_par)
        elif model.joint_type[k] == HINGE:
            axis = model.axes_child[k][:, 0]
            q[sl] = 2.0 * np.arctan2(_dot3(qr[1:], axis), qr[0])
            qd[dof[0]] = _dot3(w_par, axis)
        else:                                       # q_rel = R_b(beta) R_a(alpha), SimBiCon notes §8.2
            b, a = model.axes_parent[k][:, 0], model.axes_child[k][:, 1]
            R = spatial.quat_to_mat(qr)
            Ra = np.array([_dot3(R[i], a) for i in range(3)])
            beta = np.arctan2(_dot3(np.cross(b, a), Ra), _dot3(a, Ra))
            Rm = spatial.quat_to_mat(spatial.axis_angle_quat(b, -beta))
            M = np.array([[_dot3(Rm[i], R[:, j]) for j in range(3)] for i in range(3)])
            Mb = np.array([_dot3(M[i], b) for i in range(3)])
            alpha = np.arctan2(_dot3(np.cross(a, b), Mb), _dot3(b, Mb))
            q[sl] = beta, alpha
            a_now = spatial.quat_rotate(spatial.axis_angle_quat(b, beta), a)
            qd[dof[0]], qd[dof[1]] = _dot3(w_par, b), _dot3(w_par, a_now)
    return State(q=q[None], qd=qd[None])


def main():
    gait = load_gait("fWalk")
    p99, mean_length, length_range = _gait_statistics(gait)
    m56 = muscle_56(gait.biped, p99, mean_length)
    OUT.mkdir(exist_ok=True)
    header = "Generated by `python -m simkit.muscle.design` (see its docstring for the routes)."
    pair, six = elbow_sets(m56)
    wang = wang2012(m56, mean_length)
    elastic = [elastic_variant(m, length_range) for m in (m56, wang)]
    for mset in (m56, wang, pair, six, *elastic):
        toml_io.write(mset, OUT / f"{mset.name}.toml", header=header)
        print(f"wrote {OUT / mset.name}.toml: {len(mset.muscles)} muscles")
    for base in ELASTIC_SETS.values():         # at the person-like joint damper, as the gaits'
        name = f"{base}-damping-2"
        (OUT / f"{name}.toml").write_text(
            f'# {name}: {base} with a joint damper of {PERSON_DAMPING:g} N m s/rad (as '
            f'{"muscle-56" if "56" in base else "wang2012"}-damping-2).\n'
            f'format = "musclegait-muscles/1"\nname = "{name}"\nextends = "{base}"\n'
            f'joint_damping = {PERSON_DAMPING}\n' + ("" if "56" in base else "\n" + _damped_rows(wang)))
        print(f"wrote {OUT / name}.toml")
    for name, joints in (("muscle-56-but-hips", ("lHip", "rHip")),
                         ("muscle-56-but-back", ("pelvis_torso",))):
        (OUT / f"{name}.toml").write_text(derived("muscle-56", name, joints))
        print(f"wrote {OUT / name}.toml")
    (OUT / f"{LOW_DAMPING}.toml").write_text(
        f'# {LOW_DAMPING}: muscle-56 with a joint damper of {PERSON_DAMPING:g} N m s/rad, near a human\n'
        f'# joint\'s passive damping (of the order of 0.1-1 N m s/rad); fWalk\'s calibration for it,\n'
        f'# fitted to recorded walking, is gaits/bipv2/fwalk-{LOW_DAMPING}.toml.\n'
        f'format = "musclegait-muscles/1"\nname = "{LOW_DAMPING}"\nextends = "muscle-56"\n'
        f'joint_damping = {PERSON_DAMPING}\n')
    print(f"wrote {OUT / LOW_DAMPING}.toml")
    (OUT / f"{REFLEX_SET}.toml").write_text(
        f'# {REFLEX_SET}: wang2012 with a joint damper of {PERSON_DAMPING:g} N m s/rad; the calibrated\n'
        f'# reflex gait (Geyer & Herr 2010) for it is gaits/bipv2/reflex-{REFLEX_SET}.toml.\n'
        f'format = "musclegait-muscles/1"\nname = "{REFLEX_SET}"\nextends = "wang2012"\n'
        f'joint_damping = {PERSON_DAMPING}\n\n{_damped_rows(wang)}')
    print(f"wrote {OUT / REFLEX_SET}.toml")


def _damped_rows(wang: MuscleSet) -> str:
    """wang2012's actuation entries at PERSON_DAMPING (its entries carry their own damping: a
    derived set replaces each)."""
    return "\n".join(f'[[actuation]]\njoint = "{a.joint}"\nmode = "muscle"\ndamping = {PERSON_DAMPING}\n'
                     + (f"torque_dofs = {list(a.torque_dofs)}\n" if a.torque_dofs else "")
                     for a in wang.actuation)


def derived(base_name: str, name: str, torque_joints) -> str:
    """TOML of a derived set: `base_name` with `torque_joints` torque-driven, keeping the passive
    joint damping of the base set's joints."""
    rows = "\n".join(f'[[actuation]]\njoint = "{j}"\nmode = "torque"\ndamping = {JOINT_DAMPING}\n'
                     for j in torque_joints)
    return (f'# {name}: {base_name} with {", ".join(torque_joints)} torque-driven (report §7.5).\n'
            f'format = "musclegait-muscles/1"\nname = "{name}"\nextends = "{base_name}"\n\n{rows}')


def elbow_sets(m56: MuscleSet) -> tuple[MuscleSet, MuscleSet]:
    """elbow-pair (report §7.1): the 56 set's elbow flexor/extensor pair, the rest torque-driven;
    elbow-6 (report §7, fig. 9): per elbow three biceps and three triceps heads, the pair's routes
    with their child points moved along the forearm (same plane, so still aligned) and Fmax split."""
    pair = tuple(m for m in m56.muscles if "Elbow" in m.name)
    act = tuple(JointActuation(j, "muscle") for j in ("lElbow", "rElbow"))   # undamped: §7.1
    heads = []
    for m in pair:
        p, c = m.via
        for k, scale in enumerate((0.9, 1.0, 1.2)):
            moved = ViaPoint(c.body, tuple(round(x * scale, 6) + 0.0 for x in c.pos))
            kind = "biceps" if m.name.endswith("flex") else "triceps"
            heads.append(replace(m, name=f"{m.name[0]}{kind}{k + 1}", via=(p, moved),
                                 fmax=round(m.fmax / 3, 1)))
    return (MuscleSet("elbow-pair", pair, act), MuscleSet("elbow-6", tuple(heads), act))


# Wang et al. 2012 leg muscles as routes over the 56 set's uniarticular ones: (name, [(muscle of
# the 56 set, via point index), ...], Fmax N, l_opt m) — Fmax and l_opt from SCONE's H0918 legs
# (OpenSim-like values, Delp et al. 1990), biarticular routes joined from the uniarticular ones' points.
WANG2012 = (
    ("GLU", [("Hip_ext", 0), ("Hip_ext", 1)], 1944, 0.147),
    ("HFL", [("Hip_flex", 0), ("Hip_flex", 1)], 2342, 0.100),
    ("HAM", [("Hip_ext", 0), ("Hip_ext", 1), ("Knee_flex", 1)], 2594, 0.109),
    ("RF", [("Hip_flex", 0), ("Hip_flex", 1), ("Knee_ext", 0), ("Knee_ext", 1)], 1169, 0.114),
    ("VAS", [("Knee_ext", 0), ("Knee_ext", 1)], 4530, 0.087),
    ("GAS", [("Knee_flex", 0), ("Knee_flex", 1), ("Ankle_pf", 0), ("Ankle_pf", 1)], 2241, 0.060),
    ("SOL", [("Ankle_pf", 0), ("Ankle_pf", 1)], 3549, 0.050),
    ("TA", [("Ankle_df", 0), ("Ankle_df", 1)], 1759, 0.098),
)


def wang2012(m56: MuscleSet, mean_length) -> MuscleSet:
    """Per leg GLU, HFL, VAS, TA, SOL and the biarticular HAM, RF, GAS (Wang et al. 2012); the
    muscles drive the sagittal DOFs of hips, knees and ankles, every other DOF keeps its torque."""
    muscles = []
    for side in "lr":
        for name, points, fmax, l_opt in WANG2012:
            via = tuple(m56.muscle(f"{side}{m}").via[k] for m, k in points)
            m = Muscle(f"{side}{name}", via, float(fmax), l_opt, 1.0)
            length = mean_length(m)
            l_opt = round(min(l_opt, 0.6 * length), 4)      # rounded: the file is data, not a float dump
            muscles.append(replace(m, l_opt=l_opt, l_slack=round(length - l_opt, 4)))
    act = []
    for side in "lr":
        act += [JointActuation(f"{side}Hip", "muscle", torque_dofs=(1, 2), damping=JOINT_DAMPING),
                JointActuation(f"{side}Knee", "muscle", damping=JOINT_DAMPING),
                JointActuation(f"{side}Ankle", "muscle", torque_dofs=(0,), damping=JOINT_DAMPING)]
    return MuscleSet("wang2012", tuple(muscles), tuple(act), distribution="static")


if __name__ == "__main__":
    main()
