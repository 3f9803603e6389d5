"""Knee routes with gait2392's moment arms, for the h1922-2392 sets (`simkit.h1922_design`).

The 56 set's knee routes put the flexors' shank points 0.32 m below the knee, so their lines cut
across the flexed knee: 3-7 x gait2392's moment arms from 40 deg (docs/controllers.md, "Why the
knee stays short"). Here each knee-crossing muscle keeps its points away from the knee and gets
one point near it, placed so that its flexion moment arm -dl/dtheta follows gait2392's over
0-90 deg of flexion (`GAIT2392_KNEE_ARMS`):

* HAM and BFSH: an insertion on the shank, behind and below the knee (the tibia's and the fibular
  head's, Delp et al. 1990), from HAM's thigh point and BFSH's mid-thigh origin;
* GAS: an origin on the thigh, behind and above the knee (the femoral condyles), to the calf
  point and the heel SOL uses (so GAS keeps SOL's ankle arm);
* VAS and RF: a patella-like point fixed on the shank, in front of and a little above the knee
  centre, which both reach from their anterior thigh point: a straight line to it gives the
  extensors' arm that falls with flexion, as the patellar tendon's does.

The point is the one on a 1 mm grid that minimizes the summed squared relative error against
gait2392's arms at the table's angles. The knee segment lies in the sagittal plane (every knee
point has x = 0), so its arm is the 2D one below; pure Python, so the same bits on every CPU.
"""
from __future__ import annotations

import math

# bipV2's knee (gaits/bipv2/biped.toml): its y in the thigh's and in the shank's frame
KNEE_IN_THIGH, KNEE_IN_SHANK = -0.26, 0.21
ANGLES_DEG = (0, 20, 40, 60, 90)
# flexion (+) / extension (-) moment arm about the knee, cm, at ANGLES_DEG of flexion (hip and
# ankle at 0): OpenSim's gait2392 (gait2392_millard2012muscle.osim, Delp et al. 1990),
# Muscle.computeMomentArm, as docs/controllers.md lists them; the muscle whose arm each takes
GAIT2392_KNEE_ARMS = {
    "HAM": ("semimem", (3.2, 3.8, 4.0, 4.0, 3.1)),
    "BFSH": ("bifemsh", (2.0, 3.1, 3.3, 3.3, 2.4)),
    "GAS": ("med_gas", (2.1, 2.3, 1.9, 1.8, 1.4)),
    "VAS": ("vas_int", (-4.9, -4.6, -4.3, -3.7, -2.8)),
    "RF": ("rect_fem", (-5.0, -5.0, -4.7, -4.0, -2.7)),
}
# the grid each point is searched on, mm from the knee centre: (y range, z range) in the frame of
# the body it is fixed to (z forward, y up)
BEHIND_BELOW = ((-100, 0), (-80, 0))
BEHIND_ABOVE = ((0, 100), (-80, 0))
IN_FRONT = ((-100, 30), (0, 80))


def knee_arm(thigh, shank, deg: float) -> float:
    """Flexion moment arm (m) of the segment from a thigh point to a shank point, each (y, z)
    from the knee centre in its body's frame, at `deg` of flexion: -dl/dtheta, with the shank
    point w = R(theta) c turning at dw/dtheta = (-w_z, w_y) about the knee's +x axis."""
    t = math.radians(deg)
    cos_t, sin_t = math.cos(t), math.sin(t)
    wy, wz = shank[0] * cos_t - shank[1] * sin_t, shank[0] * sin_t + shank[1] * cos_t
    dy, dz = wy - thigh[0], wz - thigh[1]
    return -(dy * -wz + dz * wy) / math.hypot(dy, dz)


def fit_point(fixed, names, free_on_shank: bool, grid) -> tuple[float, float]:
    """The grid point (y, z) from the knee whose segment to `fixed` (the other body's point, from
    the knee) best follows the gait2392 arms of `names` (muscles sharing the segment)."""
    (y0, y1), (z0, z1) = grid
    best, where = math.inf, None
    for iy in range(y0, y1 + 1):
        for iz in range(z0, z1 + 1):
            point = (iy / 1000, iz / 1000)
            thigh, shank = (fixed, point) if free_on_shank else (point, fixed)
            err = 0.0
            for name in names:
                for deg, ref in zip(ANGLES_DEG, GAIT2392_KNEE_ARMS[name][1]):
                    err += (100 * knee_arm(thigh, shank, deg) / ref - 1) ** 2
            if err < best:
                best, where = err, point
    return where


def thigh_local(point):
    """A knee-relative (y, z) as a point of the thigh's frame (x, y, z)."""
    return (0.0, round(point[0] + KNEE_IN_THIGH, 6) + 0.0, point[1])


def shank_local(point):
    return (0.0, round(point[0] + KNEE_IN_SHANK, 6) + 0.0, point[1])


def from_knee(pos, in_thigh: bool):
    return (pos[1] - (KNEE_IN_THIGH if in_thigh else KNEE_IN_SHANK), pos[2])
