"""Mixer: the exact inverse of eq 9, with desaturation in omega-squared space.

Motor order and spin directions are the paper's "+" layout (see :mod:`sim.vehicle`):
1 front (CCW), 2 left (CW), 3 rear (CCW), 4 right (CW). With s_i = w_i^2,

    s1 = U1/(4b) - U_psi/(4d) - U_theta/(2bl)
    s2 = U1/(4b) + U_psi/(4d) + U_phi/(2bl)
    s3 = U1/(4b) - U_psi/(4d) + U_theta/(2bl)
    s4 = U1/(4b) + U_psi/(4d) - U_phi/(2bl)

which :func:`sim.dynamics.wrench_from_squares` (eq 9) maps back exactly.

When some s_i falls outside [w_min^2, w_max^2], authority is given up in a fixed order:
first yaw (scaled down until it fits at the commanded collective), then the collective
is shifted within the range that roll and pitch leave, and only when roll and pitch
alone span more than the whole range are they scaled down together (direction kept).
The torques actually achieved, from the forward map of the final speeds, are returned
so that the adaptation can see which axes were cut.
"""

from __future__ import annotations

import math
from collections import namedtuple

from sim import dynamics
from sim.jit import dependency, jit_for

kernel = jit_for(globals())
_dyn = dependency(globals(), dynamics)
wrench_from_squares = _dyn.wrench_from_squares

#: Mixer result: rotor speeds (rad/s), achieved wrench (N, N m) and what was cut.
MixerOutput = namedtuple(
    "MixerOutput",
    "w1_rad_s w2_rad_s w3_rad_s w4_rad_s u1_n u_phi_nm u_theta_nm u_psi_nm "
    "yaw_scale rp_scale collective_shifted",
)


@kernel
def inverse(u1, u_phi, u_theta, u_psi, b, d, arm):
    """Eq 9 inverted: squared rotor speeds (rad^2/s^2) for a wrench, no limits."""
    c = u1 / (4.0 * b)
    y = u_psi / (4.0 * d)
    rp = 1.0 / (2.0 * b * arm)
    return (c - y - u_theta * rp, c + y + u_phi * rp, c - y + u_theta * rp, c + y - u_phi * rp)


@kernel
def _yaw_room(c, r, y, s_min, s_max):
    """Largest k in [0, 1] with c + r_i + k y_i inside [s_min, s_max] for every rotor,
    or -1 when no such k exists at this collective."""
    k_lo = 0.0
    k_hi = 1.0
    for i in range(4):
        base = c + r[i]
        if y[i] > 0.0:
            k_lo = max(k_lo, (s_min - base) / y[i])
            k_hi = min(k_hi, (s_max - base) / y[i])
        elif y[i] < 0.0:
            k_lo = max(k_lo, (s_max - base) / y[i])
            k_hi = min(k_hi, (s_min - base) / y[i])
        elif base < s_min or base > s_max:
            return -1.0
    if k_lo > k_hi:
        return -1.0
    return k_hi


@kernel
def mix(u1, u_phi, u_theta, u_psi, b, d, arm, w_min, w_max):
    """Rotor speeds for the wrench, desaturated within [w_min, w_max] (rad/s)."""
    s_min = w_min * w_min
    s_max = w_max * w_max
    c = u1 / (4.0 * b)
    rp = 1.0 / (2.0 * b * arm)
    yv = u_psi / (4.0 * d)
    r = (-u_theta * rp, u_phi * rp, u_theta * rp, -u_phi * rp)
    y = (-yv, yv, -yv, yv)
    r_max = max(max(r[0], r[1]), max(r[2], r[3]))
    r_min = min(min(r[0], r[1]), min(r[2], r[3]))
    span = r_max - r_min
    room = s_max - s_min
    rp_scale = 1.0
    yaw_scale = 1.0
    shifted = False
    if span > room:
        rp_scale = room / span
        r = (r[0] * rp_scale, r[1] * rp_scale, r[2] * rp_scale, r[3] * rp_scale)
        r_min *= rp_scale
        c_new = s_min - r_min
        shifted = c_new != c
        c = c_new
        yaw_scale = 0.0
    else:
        yaw_scale = _yaw_room(c, r, y, s_min, s_max)
        if yaw_scale < 0.0:
            # no yaw fits at the commanded collective: shift it into the range roll and
            # pitch leave (where zero yaw fits), then keep what yaw still fits there
            c = min(max(c, s_min - r_min), s_max - r_max)
            shifted = True
            yaw_scale = max(_yaw_room(c, r, y, s_min, s_max), 0.0)
    s1 = c + r[0] + yaw_scale * y[0]
    s2 = c + r[1] + yaw_scale * y[1]
    s3 = c + r[2] + yaw_scale * y[2]
    s4 = c + r[3] + yaw_scale * y[3]
    # rounding can leave a hair outside the range
    s1 = min(max(s1, s_min), s_max)
    s2 = min(max(s2, s_min), s_max)
    s3 = min(max(s3, s_min), s_max)
    s4 = min(max(s4, s_min), s_max)
    a1, a_phi, a_theta, a_psi = wrench_from_squares(s1, s2, s3, s4, b, d, arm)
    return MixerOutput(
        math.sqrt(s1), math.sqrt(s2), math.sqrt(s3), math.sqrt(s4),
        a1, a_phi, a_theta, a_psi, yaw_scale, rp_scale, shifted,
    )
