"""Flight metrics, accumulated tick by tick inside the compiled loop.

ISE (eq 79) is ``sum e^2 dt`` over the flight for e = reference - true state, per axis
x, y, z and psi (psi on the error wrapped into (-pi, pi]); IAE likewise with |e|. Also
the largest tilt (the angle between body z and world z, rad), the time with any rotor
at a limit (s), the peak rotor speed (rad/s) and the largest position error after a
settling time (m).

Overshoot, per axis: at the start and after every reference step larger than ``OS_STEP``
(5 cm or 0.05 rad), the sign of the error says from which side the vehicle approaches the
reference; the furthest it then goes past the reference (an error of the other sign) is
its overshoot, and the flight's is the largest (m; rad for psi). On a reference without
steps it is the furthest the vehicle strays to the other side of the reference from where
it started. The paper's tuner minimises ISE plus this (``fcu.lab.tune``).

Chattering: the total variation of the wrench the rotors are commanded to give (eq 9 on
the commanded speeds within the rotor limits), ``sum |U(t) - U(t - dt)|`` per component
(U1 in N, the torques in N m), over the flight's duration: per second, so flights of
different lengths compare. A smooth control spends its variation on the manoeuvres; a
chattering one adds it every tick.
"""

from __future__ import annotations

import enum
import math

import numpy as np

from . import dynamics
from .jit import dependency, jit_for
from .report import WRENCH
from .state import R, X
from .vehicle import VP

kernel = jit_for(globals())
_dyn = dependency(globals(), dynamics)
wrap_pi = _dyn.wrap_pi


class M(enum.IntEnum):
    ISE_X = 0
    ISE_Y = 1
    ISE_Z = 2
    ISE_PSI = 3
    IAE_X = 4
    IAE_Y = 5
    IAE_Z = 6
    IAE_PSI = 7
    MIN_COS_TILT = 8  # the largest tilt is its arccos
    T_AT_LIMIT = 9
    PEAK_W = 10
    MAX_ERR_LATE = 11
    T_LATE = 12  # input: the settling time after which MAX_ERR_LATE counts
    NONFINITE = 13  # 1 once the state stopped being finite
    T_FLOWN = 14  # the duration accumulated (s)
    HAVE_PREV = 15  # 1 once a previous tick is held: its wrench and reference (below)
    U1_PREV = 16  # the previous commanded wrench: U1, U_phi, U_theta, U_psi
    UPHI_PREV = 17
    UTHETA_PREV = 18
    UPSI_PREV = 19
    TV_U1 = 20  # their total variations
    TV_UPHI = 21
    TV_UTHETA = 22
    TV_UPSI = 23
    OS_STEP = 24  # input: a reference step larger than this (m or rad) re-arms the overshoot
    REF_PREV_X = 25  # the previous reference: x, y, z, psi
    REF_PREV_Y = 26
    REF_PREV_Z = 27
    REF_PREV_PSI = 28
    OS_SIGN_X = 29  # the sign of the error the vehicle approaches from (0: none yet)
    OS_SIGN_Y = 30
    OS_SIGN_Z = 31
    OS_SIGN_PSI = 32
    OS_X = 33  # the overshoot: the furthest past the reference, against that sign
    OS_Y = 34
    OS_Z = 35
    OS_PSI = 36


N_M = len(M)
_W1 = int(X.W1)
_U1_PREV = int(M.U1_PREV)
_TV_U1 = int(M.TV_U1)
_REF_PREV = int(M.REF_PREV_X)
_OS_SIGN = int(M.OS_SIGN_X)
_OS = int(M.OS_X)
wrench_from_squares = _dyn.wrench_from_squares


@kernel
def accumulate(m, x, ref, w_cmd, vp, t, dt):
    """Add tick (t, dt) of plant state ``x`` against reference row ``ref``."""
    ex = ref[R.X] - x[X.PX]
    ey = ref[R.Y] - x[X.PY]
    ez = ref[R.Z] - x[X.PZ]
    epsi = wrap_pi(ref[R.PSI] - x[X.PSI])
    if not (math.isfinite(ex) and math.isfinite(ey) and math.isfinite(ez) and math.isfinite(epsi)):
        m[M.NONFINITE] = 1.0
        return
    m[M.ISE_X] += ex * ex * dt
    m[M.ISE_Y] += ey * ey * dt
    m[M.ISE_Z] += ez * ez * dt
    m[M.ISE_PSI] += epsi * epsi * dt
    m[M.IAE_X] += abs(ex) * dt
    m[M.IAE_Y] += abs(ey) * dt
    m[M.IAE_Z] += abs(ez) * dt
    m[M.IAE_PSI] += abs(epsi) * dt
    c = math.cos(x[X.PHI]) * math.cos(x[X.THETA])  # cosine of the tilt
    if c < m[M.MIN_COS_TILT]:
        m[M.MIN_COS_TILT] = c
    w_min = vp[VP.W_MIN]
    w_max = vp[VP.W_MAX]
    at_limit = False
    for i in range(4):
        w = w_cmd[i]
        if w >= w_max or w <= w_min:
            at_limit = True
        w = min(max(w, w_min), w_max)
        if w > m[M.PEAK_W]:
            m[M.PEAK_W] = w
    if at_limit:
        m[M.T_AT_LIMIT] += dt
    w1 = min(max(w_cmd[0], w_min), w_max)
    w2 = min(max(w_cmd[1], w_min), w_max)
    w3 = min(max(w_cmd[2], w_min), w_max)
    w4 = min(max(w_cmd[3], w_min), w_max)
    u = wrench_from_squares(w1 * w1, w2 * w2, w3 * w3, w4 * w4, vp[VP.B], vp[VP.D], vp[VP.L])
    if m[M.HAVE_PREV] != 0.0:
        for i in range(4):
            m[_TV_U1 + i] += abs(u[i] - m[_U1_PREV + i])
    for i in range(4):
        m[_U1_PREV + i] = u[i]
    _overshoot(m, 0, ref[R.X], ex, False)
    _overshoot(m, 1, ref[R.Y], ey, False)
    _overshoot(m, 2, ref[R.Z], ez, False)
    _overshoot(m, 3, ref[R.PSI], epsi, True)
    m[M.HAVE_PREV] = 1.0
    m[M.T_FLOWN] += dt
    if t >= m[M.T_LATE]:
        err = math.sqrt(ex * ex + ey * ey + ez * ez)
        if err > m[M.MAX_ERR_LATE]:
            m[M.MAX_ERR_LATE] = err


@kernel
def _overshoot(m, axis, r, e, angle):
    """The overshoot of one axis: at the start and after every reference step larger than
    OS_STEP, the error's sign is the side the vehicle approaches from; the furthest it then
    goes past the reference (the error of the other sign) is the overshoot, the largest over
    the flight."""
    step = r - m[_REF_PREV + axis]
    if angle:
        step = wrap_pi(step)
    if (m[M.HAVE_PREV] == 0.0 or abs(step) > m[M.OS_STEP]) and abs(e) > m[M.OS_STEP]:
        m[_OS_SIGN + axis] = 1.0 if e > 0.0 else -1.0
    m[_REF_PREV + axis] = r
    past = -m[_OS_SIGN + axis] * e
    if past > m[_OS + axis]:
        m[_OS + axis] = past


@kernel
def accumulate_series(m, xs, refs, ws, vp, t0, dt):
    """:func:`accumulate` for every row of a series sampled every ``dt`` from ``t0``
    (plant-layout states ``xs``, reference rows ``refs``, rotor commands ``ws``), as a
    recorded flight is scored."""
    for k in range(xs.shape[0]):
        accumulate(m, xs[k], refs[k], ws[k], vp, t0 + k * dt, dt)


def new_metrics(settle_s: float = 5.0, overshoot_step: float = 0.05) -> np.ndarray:
    m = np.zeros(N_M)
    m[M.T_LATE] = settle_s
    m[M.OS_STEP] = overshoot_step
    m[M.MIN_COS_TILT] = 1.0
    return m


def summary(m: np.ndarray) -> dict[str, object]:
    """The metrics as a plain dict (SI units; angles in rad)."""
    return {
        "ise": {"x": float(m[M.ISE_X]), "y": float(m[M.ISE_Y]), "z": float(m[M.ISE_Z]), "psi": float(m[M.ISE_PSI])},
        "iae": {"x": float(m[M.IAE_X]), "y": float(m[M.IAE_Y]), "z": float(m[M.IAE_Z]), "psi": float(m[M.IAE_PSI])},
        "max_tilt_rad": float(np.arccos(np.clip(m[M.MIN_COS_TILT], -1.0, 1.0))),
        "time_at_rotor_limit_s": float(m[M.T_AT_LIMIT]),
        "peak_rotor_speed_rad_s": float(m[M.PEAK_W]),
        "max_position_error_after_settle_m": float(m[M.MAX_ERR_LATE]),
        "settle_time_s": float(m[M.T_LATE]),
        "state_finite": bool(m[M.NONFINITE] == 0.0),
        # the furthest past the reference after the start and each step (m, rad): _overshoot
        "overshoot": {a: float(m[_OS + i]) for i, a in enumerate(("x", "y", "z", "psi"))},
        # total variation of the commanded wrench per second (N/s, N m/s)
        "chattering": {name: float(m[_TV_U1 + i] / m[M.T_FLOWN]) if m[M.T_FLOWN] > 0 else 0.0
                       for i, name in enumerate(WRENCH)},
    }
