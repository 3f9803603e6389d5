"""Hill-type muscle curves of Lee et al. 2014 (report eq. 4–6; §5 step 7), elementwise.

The constants are OpenSim's Thelen2003Muscle_Deprecated defaults (Thelen 2003).
Lengths are normalized by l_opt, velocities in l_opt/s (negative = shortening)."""
from __future__ import annotations

import numpy as np

GAMMA = 0.5          # active force–length width
K_PE = 4.0           # passive exponential shape
EPS0 = 0.6           # passive strain at Fmax
A_F = 0.3            # force–velocity shape factor
F_LEN = 1.8          # maximum eccentric force multiplier
V_MAX = 10.0         # maximum shortening velocity, l_opt/s


# In-place (augmented) operations where an array is ours: fewer temporaries per step; on scalars
# they fall back to plain ones.

def active_force_length(l_norm):
    """f_al(l~) = exp(-(l~ - 1)^2 / gamma)   (report eq. 4)."""
    d = l_norm - 1.0
    d *= d
    d /= -GAMMA
    return np.exp(d)


def force_velocity(v_norm):
    """f_v(v~) (report eq. 5): (v~ + vmax)/(vmax - v~/Af) when shortening (v~ <= 0), clamped at 0
    below -vmax; (f_len v~ (2 + 2/Af) + vmax (f_len - 1)) / (v~ (2 + 2/Af) + vmax (f_len - 1))
    when lengthening, which tends to f_len. Evaluated as the product of the two branches, each
    at min(v~, 0) and max(v~, 0) respectively: the other branch is then exactly 1."""
    c = 2.0 + 2.0 / A_F
    s = np.minimum(v_norm, 0.0)
    short = np.maximum(s + V_MAX, 0.0)
    short /= V_MAX - s / A_F
    vl = np.maximum(v_norm, 0.0)
    lengthen = F_LEN * vl
    lengthen *= c
    lengthen += V_MAX * (F_LEN - 1.0)
    vl *= c
    vl += V_MAX * (F_LEN - 1.0)
    lengthen /= vl
    short *= lengthen
    return short


def passive_force_length(l_norm):
    """f_pl(l~) = (exp(k_pe (l~ - 1)/eps0) - 1)/(exp(k_pe) - 1) for l~ > 1, else 0 (report eq. 6)."""
    d = np.maximum(l_norm - 1.0, 0.0)
    d *= K_PE
    d /= EPS0
    f = np.expm1(d)
    f /= np.expm1(K_PE)
    return f
