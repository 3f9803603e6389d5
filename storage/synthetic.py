"""Synthetic run data for tests and size measurements (no simulator needed).

`fake_geometry()` is a small chain of bodies (bipV2-sized when asked); `trajectory()` makes
smooth, gait-like signals (sinusoids plus a random walk) for any channel groups and geometry.
"""
from __future__ import annotations

import numpy as np

from simkit.types import coordinate_sizes
from storage.geometry import check, dims
from storage.schema import GROUPS, RolloutRecord, channels_of, resolve_shape
from storage.writer import RunWriter


def fake_geometry(n_bodies: int = 4, n_muscles: int = 3) -> dict:
    """A chain of n_bodies (a sphere root, then capsules and boxes; joints cycling through
    ball, hinge, universal) with n_muscles two-point muscles from the root to another body."""
    kinds = ["sphere"] + ["capsule", "box"] * n_bodies
    types = ["ball", "hinge", "universal"] * n_bodies
    nj = n_bodies - 1
    half = {"sphere": (0, 0, 0), "capsule": (0, 0.15, 0), "box": (0.03, 0.02, 0.08)}
    nq, nv = coordinate_sizes(types[:nj])
    return check({
        "name": f"fake{n_bodies}", "body_names": [f"body{i}" for i in range(n_bodies)],
        "body_parent": np.arange(n_bodies) - 1, "body_mass": np.linspace(10.0, 1.0, n_bodies),
        "shape_body": np.arange(n_bodies), "shape_kind": kinds[:n_bodies],
        "shape_a": [np.negative(half[k]) for k in kinds[:n_bodies]],
        "shape_b": [half[k] for k in kinds[:n_bodies]],
        "shape_radius": [0.12 if k == "sphere" else 0.06 if k == "capsule" else 0.0
                         for k in kinds[:n_bodies]],
        "joint_names": [f"joint{i}" for i in range(nj)], "joint_type": types[:nj],
        "joint_parent": np.arange(nj), "joint_child": np.arange(nj) + 1,
        "muscle_names": [f"muscle{i}" for i in range(n_muscles)],
        "muscle_via_start": np.arange(n_muscles) * 2, "muscle_via_count": [2] * n_muscles,
        "via_body": [b for m in range(n_muscles) for b in (0, 1 + m % max(nj, 1))],
        "via_offset": [(0.05 * (m % 3 - 1), -0.05, 0.04 * (m % 2)) for m in range(n_muscles)
                       for _ in range(2)],
        "nq": nq, "nv": nv,
    })


def trajectory(geometry: dict, groups, seconds: float, rate_hz: float, seed: int = 0,
               rest: np.ndarray | None = None) -> dict:
    """{channel: (T, *shape)} for `groups`, T = seconds * rate_hz samples, plus "time" (T,).
    rest: (nb, 3) body rest positions (default: bodies stacked 0.1 m apart)."""
    rng = np.random.default_rng(seed)
    d = dims(geometry)
    n = max(1, int(round(seconds * rate_hz)))
    t = np.arange(n) / rate_hz

    def smooth(*shape, scale=1.0):
        """(n, *shape) sinusoids of gait frequency plus an integrated random walk."""
        k = int(np.prod(shape))
        phase, amp = rng.uniform(0, 2 * np.pi, k), rng.uniform(0.2, 1.0, k)
        walk = np.cumsum(rng.normal(0, 0.01, (n, k)), axis=0)
        wave = amp * np.sin(2 * np.pi * 1.8 * t[:, None] + phase)
        return (scale * (wave + walk)).reshape(n, *shape)

    if rest is None:
        rest = np.c_[np.zeros(d["nb"]), 1.0 - 0.06 * np.arange(d["nb"]), np.zeros(d["nb"])]
    forward = np.c_[np.zeros(n), np.zeros(n), 1.0 * t]
    act = 0.5 + 0.5 * np.tanh(smooth(d["nm"]))
    make = {
        "body_pos": lambda: rest + forward[:, None] + smooth(d["nb"], 3, scale=0.03),
        "body_quat": lambda: _quat(smooth(d["nb"], 3, scale=0.2)),
        "q": lambda: smooth(d["nq"], scale=0.3), "qd": lambda: smooth(d["nv"], scale=2.0),
        "com": lambda: rest.mean(0) + forward + smooth(3, scale=0.02),
        "com_vel": lambda: np.array([0.0, 0.0, 1.0]) + smooth(3, scale=0.1),
        "torque": lambda: smooth(d["nj"], 3, scale=40.0),
        "phase": lambda: (t % 0.6) / 0.6, "stance": lambda: ((t // 0.6) % 2).astype(np.int8),
        "joint_quat": lambda: _quat(smooth(d["nj"], 3, scale=0.3)),
        "target_quat": lambda: _quat(smooth(d["nj"], 3, scale=0.3)),
        "foot_force": lambda: np.array([0.0, 350.0, 0.0]) + smooth(2, 3, scale=80.0),
        "foot_cop": lambda: rest[-2:] * [1, 0, 1] + forward[:, None] + smooth(2, 3, scale=0.02),
        "excitation": lambda: act, "activation": lambda: act,
        "desired_activation": lambda: act,
        "muscle_force": lambda: 1000.0 * act,
        "muscle_length": lambda: 0.3 + smooth(d["nm"], scale=0.02),
        "fibre_length": lambda: 0.08 + smooth(d["nm"], scale=0.01),
        "fibre_length_norm": lambda: 0.9 + smooth(d["nm"], scale=0.1),
        "fibre_velocity": lambda: smooth(d["nm"], scale=0.2),
        "pennation": lambda: 0.2 + smooth(d["nm"], scale=0.02),
        "tendon_strain": lambda: 0.02 + smooth(d["nm"], scale=0.01),
        "tendon_force": lambda: 1000.0 * act,
        "metabolic_power": lambda: 5.0 + 60.0 * act ** 2,
    }
    out = {}
    for c in channels_of(groups):                 # a family's channels: smooth signals of their shape
        signal = make.get(c.name, lambda: smooth(*resolve_shape(c.shape, d), scale=0.3))
        out[c.name] = t if c.name == "time" else signal().astype(c.dtype)
        assert out[c.name].shape == (n, *resolve_shape(c.shape, d)), c.name
    return out


def records(generation: int, n: int, geometry: dict, groups, rate_hz: float, *, n_params: int,
            term_names, first_id: int = 0, seconds: float = 1.0, seed: int = 0) -> list:
    """n RolloutRecords of one generation; every third fails half-way (a shorter trajectory)."""
    rng = np.random.default_rng([seed, generation])
    out = []
    for i in range(n):
        failed = i % 3 == 2
        dur = seconds / 2 if failed else seconds
        terms = {k: float(rng.uniform()) for k in term_names}
        out.append(RolloutRecord(
            id=first_id + i, generation=generation, index=i, params=rng.normal(size=n_params),
            fitness=sum(terms.values()) + (100.0 if failed else 0.0), terms=terms,
            failure="com_drop" if failed else "", failure_time=dur if failed else np.nan,
            duration=dur, wall_time=0.01 * dur,
            trajectory=trajectory(geometry, groups, dur, rate_hz, seed=int(rng.integers(1 << 31)))
            if list(groups) else None))
    return out


def _quat(rotvec: np.ndarray) -> np.ndarray:
    """(..., 3) rotation vectors -> (..., 4) unit quaternions (w, x, y, z)."""
    angle = np.linalg.norm(rotvec, axis=-1, keepdims=True)
    axis = rotvec / np.where(angle > 0, angle, 1.0)
    return np.concatenate([np.cos(angle / 2), np.sin(angle / 2) * axis], axis=-1)


def write_run(path, *, generations: int = 2, per_generation: int = 3, groups=None,
              rate_hz: float = 100.0, seconds: float = 1.0, geometry: dict | None = None,
              term_names=("effort", "tracking")) -> list:
    """A complete run file of synthetic rollouts (all channel groups by default); its records."""
    geometry = geometry or fake_geometry()
    groups = list(GROUPS) if groups is None else list(groups)
    out = []
    with RunWriter.create(path, experiment_text="[synthetic]\n", seed=7, geometry=geometry,
                          param_names=["kp", "kd"], term_names=list(term_names), groups=groups,
                          rate_hz=rate_hz, meta={"source": "storage.synthetic"}) as w:
        for g in range(generations):
            recs = records(g, per_generation, geometry, groups, rate_hz, n_params=2,
                           term_names=term_names, first_id=g * per_generation, seconds=seconds)
            w.write_generation(g, recs, checkpoint=({"x": np.full(2, float(g))}, {"generation": g}))
            out += recs
    return out
