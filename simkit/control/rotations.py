"""Batched rotation helpers for the controller, in component-first ("SoA") layout.

Quaternions are (4, ...) arrays (w, x, y, z), vectors (3, ...), rotation matrices (3, 3, ...):
the component axis comes FIRST, so every component is a contiguous array. (The rest of simkit,
and the controller's inputs and outputs, use the usual trailing-component layout; `simkit.spatial`
has those helpers.) Hamilton product, quaternions map local to world. Each formula is a handful
of NumPy calls whatever the batch (gathers of the factors, one product, sums of contiguous
halves), and every output element depends only on its own inputs, so a row of a batch gives the
same bits as the same row computed alone.
"""
from __future__ import annotations

import numpy as np

# a ⊗ b: out_i = sum_j s_ij a_j b_k(i,j); laid out [term j, output i] so the sums over j add
# contiguous halves
_MUL_K = np.array([[0, 1, 2, 3], [1, 0, 3, 2], [2, 3, 0, 1], [3, 2, 1, 0]])
_MUL_S = np.array([[1.0, 1.0, 1.0, 1.0], [-1.0, 1.0, -1.0, 1.0],
                   [-1.0, 1.0, 1.0, -1.0], [-1.0, -1.0, 1.0, 1.0]])
_CMUL_S = _MUL_S * np.array([1.0, -1.0, -1.0, -1.0])[:, None]        # a* ⊗ b


def _trailing(c: np.ndarray, ndim: int) -> np.ndarray:
    """The module constant c with ndim - 1 trailing unit axes (to broadcast over the batch
    axes), made once."""
    key = (id(c), ndim)
    out = _SHAPED.get(key)
    if out is None:
        out = _SHAPED[key] = c.reshape(c.shape + (1,) * (ndim - 1))
    return out


_SHAPED = {}


def _product(a: np.ndarray, b: np.ndarray, sign: np.ndarray) -> np.ndarray:
    g = (a[:, None] * _trailing(sign, a.ndim)) * b.take(_MUL_K, axis=0)   # (4, 4, ...)
    h = g[:2] + g[2:]
    return h[0] + h[1]


def qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b of (4, ...) arrays of one shape."""
    return _product(a, b, _MUL_S)


def qconj_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a* ⊗ b of (4, ...) arrays of one shape."""
    return _product(a, b, _CMUL_S)


# R_ij = δ_ij + sum of two ±p[k] with p = flattened q_a (2 q_b) (the usual 1 - 2(y² + z²), ...)
_R_IDX = np.array([[10, 6, 7, 6, 5, 11, 7, 11, 5], [15, 3, 2, 3, 15, 1, 2, 1, 10]])
_R_SGN = np.array([[-1, 1, 1, 1, -1, 1, 1, 1, -1], [-1, -1, 1, 1, -1, -1, -1, 1, -1]], dtype=float)
_R_EYE = np.eye(3).reshape(9)


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    """(4, ...) unit quaternions -> (3, 3, ...) rotation matrices, m[i, j] = R_ij."""
    p = (q[:, None] * (2.0 * q)[None]).reshape((16,) + q.shape[1:])     # p[4i + j] = 2 q_i q_j
    g = p.take(_R_IDX, axis=0) * _trailing(_R_SGN, q.ndim)             # (2, 9, ...)
    return ((_trailing(_R_EYE, q.ndim) + g[0]) + g[1]).reshape((3, 3) + q.shape[1:])


def mat_vec(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R v for m (3, 3, ...) and v (3, ...) -> (3, ...)."""
    p = m * v[None]
    return p[:, 0] + p[:, 1] + p[:, 2]


def mat_t_vec(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R^T v for m (3, 3, ...) and v (3, ...) -> (3, ...)."""
    p = m * v[:, None]
    return p[0] + p[1] + p[2]
