"""Batched rotation helpers for the controller, in component-first ("SoA") layout.

Quaternions are (4, ...) arrays (w, x, y, z), vectors (3, ...), rotation matrices (3, 3, ...):
the component axis comes FIRST, so every component is a contiguous array and each formula is
a few contiguous ufunc calls. (The rest of simkit, and the controller's inputs and outputs, use
the usual trailing-component layout; `simkit.spatial` has those helpers.) Hamilton product,
quaternions map local to world. Every output element depends only on its own inputs, so a row
of a batch gives the same bits as the same row computed alone.
"""
from __future__ import annotations

import numpy as np


def qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b of (4, ...) arrays (broadcasting over the trailing axes)."""
    a0, a1, a2, a3 = a
    b0, b1, b2, b3 = b
    return np.stack((a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
                     a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
                     a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
                     a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0))


def qconj_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a* ⊗ b of (4, ...) arrays."""
    a0, a1, a2, a3 = a
    b0, b1, b2, b3 = b
    return np.stack((a0 * b0 + a1 * b1 + a2 * b2 + a3 * b3,
                     a0 * b1 - a1 * b0 - a2 * b3 + a3 * b2,
                     a0 * b2 + a1 * b3 - a2 * b0 - a3 * b1,
                     a0 * b3 - a1 * b2 + a2 * b1 - a3 * b0))


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    """(4, ...) unit quaternions -> (3, 3, ...) rotation matrices, m[i, j] = R_ij."""
    p = q[:, None] * (2.0 * q)[None, :]          # p[i, j] = 2 q_i q_j
    one = 1.0
    return np.stack((
        np.stack((one - p[2, 2] - p[3, 3], p[1, 2] - p[0, 3], p[1, 3] + p[0, 2])),
        np.stack((p[1, 2] + p[0, 3], one - p[1, 1] - p[3, 3], p[2, 3] - p[0, 1])),
        np.stack((p[1, 3] - p[0, 2], p[2, 3] + p[0, 1], one - p[1, 1] - p[2, 2]))))


def mat_vec(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R v for m (3, 3, ...) and v (3, ...) -> (3, ...)."""
    p = m * v[None]
    return p[:, 0] + p[:, 1] + p[:, 2]


def mat_t_vec(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R^T v for m (3, 3, ...) and v (3, ...) -> (3, ...)."""
    p = m * v[:, None]
    return p[0] + p[1] + p[2]


def axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """rot(angle, axis) = (cos(angle/2), sin(angle/2)·axis); axis (3, ...), angle (...) -> (4, ...)."""
    half = 0.5 * angle
    return np.concatenate((np.cos(half)[None], np.sin(half)[None] * axis))


def heading_quat(q: np.ndarray) -> np.ndarray:
    """Heading (yaw about world +y) of orientations q (4, ...): q = q_heading ⊗ q_tilt with q_tilt
    about a horizontal axis (SimBiCon `computeHeading`, README §4.2) — the normalised
    (w, 0, y, 0). A degenerate q (w = y = 0: upside down) gives the identity."""
    hw, hy = q[0], q[2]
    n = np.sqrt(hw * hw + hy * hy)
    ok = n > 1e-12
    n = np.where(ok, n, 1.0)
    z = np.zeros_like(hw)
    return np.stack((np.where(ok, hw / n, 1.0), z, np.where(ok, hy / n, 0.0), z))


def soa(a: np.ndarray) -> np.ndarray:
    """Trailing-component (..., k) -> component-first (k, ...) view."""
    return np.moveaxis(a, -1, 0)


def aos(a: np.ndarray) -> np.ndarray:
    """Component-first (k, ...) -> contiguous trailing-component (..., k)."""
    return np.ascontiguousarray(np.moveaxis(a, 0, -1))
