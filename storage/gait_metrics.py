"""Gait measures of a logged rollout: speed, step length, cadence, stance-foot slip, toe clearance.

From the channels `time`, `body_pos`, `body_quat` (body_poses), `stance` (controller) and
`foot_force` (contact), sampled at the logging rate:
* a step is a stance swap; cadence = steps per minute; step length = forward distance / steps;
* slip of one stance: the longest horizontal path that one of the stance foot's contact points
  (the foot box's four bottom corners, the toes sphere's lowest point) slides while it touches
  the ground (lower than 2 mm; the soft contact sinks about 1 mm under load); rolling over the
  toes moves no touching point, sliding does. Its mean over the stances after the first;
* toe clearance of one swing: the lowest height of the swing toes' contact sphere (centre height
  minus radius) over the middle half of the swing (from toe-off, when the swing foot's vertical
  ground force first falls below 1 N, to the next foot strike); its mean over the swings after
  the first.
"""
from __future__ import annotations

import numpy as np

from gaits.schema import FEET
from simkit.spatial import quat_to_mat

TOUCH = 0.002               # m: a contact point at most this high touches the ground


def gait_metrics(traj: dict, geometry: dict, heading: float = 0.0, feet=FEET) -> dict:
    """The measures above (SI units; NaN where the rollout has too few steps); feet: the
    biped's [left, right] foot bodies (`Biped.feet`)."""
    t, pos, stance = traj["time"], traj["body_pos"], traj["stance"].astype(int)
    foot, toes = _feet_and_toes(geometry, feet)
    toe_r, toe_c = _toe_sphere(geometry, toes[0])
    forward = np.array([np.sin(heading), 0.0, np.cos(heading)])
    com = traj["com"] if "com" in traj else pos.mean(1)
    duration = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    swaps = np.flatnonzero(np.diff(stance) != 0) + 1
    bounds = np.r_[0, swaps, len(t)]
    distance = float((com[-1] - com[0]) @ forward) if len(t) else 0.0
    slips, clearances = [], []
    fy = traj["foot_force"][:, :, 1] if "foot_force" in traj else None
    Rt = quat_to_mat(traj["body_quat"][:, toes])                      # (T, 2, 3, 3)
    toe_low = pos[:, toes, 1] + (Rt[..., 1, :] @ toe_c) - toe_r      # (T, 2)
    points = _contact_points(traj, geometry, foot, toes, toe_c, toe_r)   # (T, 2, 5, 3)
    for k, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])):
        if k == 0 or b - a < 4:
            continue                                                  # the first (partial) stance
        s = stance[a]
        slips.append(_longest_slide(points[a:b, s]))
        lifted = np.flatnonzero(fy[a:b, 1 - s] < 1.0) if fy is not None else np.arange(b - a)
        off = a + (lifted[0] if len(lifted) else 0)
        mid = slice(off + (b - off) // 4, max(b - (b - off) // 4, off + (b - off) // 4 + 1))
        clearances.append(float(toe_low[mid, 1 - s].min()))
    steps = len(swaps)
    return {"speed": distance / duration if duration else float("nan"),
            "steps": steps,
            "step_length": distance / steps if steps else float("nan"),
            "cadence": 60.0 * steps / duration if duration else float("nan"),
            "slip": float(np.mean(slips)) if slips else float("nan"),
            "toe_clearance": float(np.mean(clearances)) if clearances else float("nan")}


def _feet_and_toes(geometry: dict, feet) -> tuple[list[int], list[int]]:
    """[left, right] foot and toes body indices: each foot's toes the child of its first joint
    (the foot itself when it has none), as `gaits.schema.foot_bodies`."""
    names = list(geometry["body_names"])
    foot = [names.index(f) for f in feet]
    children = list(zip(geometry["joint_parent"], geometry["joint_child"]))
    toes = [next((int(c) for p, c in children if p == f), f) for f in foot]
    return foot, toes


def _contact_points(traj, geometry, foot, toes, toe_c, toe_r) -> np.ndarray:
    """(T, 2, 5, 3) world positions of each foot's box bottom corners and toes sphere bottom."""
    kinds, owners = list(geometry["shape_kind"]), geometry["shape_body"]
    box = next(i for i, (k, o) in enumerate(zip(kinds, owners)) if k == "box" and o == foot[0])
    lo = np.minimum(geometry["shape_a"][box], geometry["shape_b"][box])
    hi = np.maximum(geometry["shape_a"][box], geometry["shape_b"][box])
    corners = np.array([(x, lo[1], z) for x in (lo[0], hi[0]) for z in (lo[2], hi[2])])
    pos, quat = traj["body_pos"], traj["body_quat"]
    Rf, Rt = quat_to_mat(quat[:, foot]), quat_to_mat(quat[:, toes])          # (T, 2, 3, 3)
    c = pos[:, foot, None] + np.einsum("tsij,pj->tspi", Rf, corners)
    toe = pos[:, toes] + (Rt @ toe_c) - np.array([0.0, toe_r, 0.0])
    return np.concatenate((c, toe[:, :, None]), axis=2)


def _longest_slide(points: np.ndarray) -> float:
    """Longest horizontal path (m) one point slides while touching, points (T, P, 3)."""
    touch = points[..., 1] < TOUCH
    step = np.linalg.norm(np.diff(points[..., [0, 2]], axis=0), axis=-1)   # (T-1, P)
    both = touch[1:] & touch[:-1]
    best, run = 0.0, np.zeros(points.shape[1])
    for k in range(len(step)):
        run = np.where(both[k], run + step[k], 0.0)
        best = max(best, float(run.max()))
    return best


def _toe_sphere(geometry: dict, body: int):
    """(radius, centre in the body frame) of the toes' sphere shape."""
    kinds, owners = list(geometry["shape_kind"]), geometry["shape_body"]
    for i, (kind, owner) in enumerate(zip(kinds, owners)):
        if kind == "sphere" and owner == body:
            return float(geometry["shape_radius"][i]), np.asarray(geometry["shape_a"][i], float)
    return 0.0, np.zeros(3)
