"""The PX4-style cascade (``CTL_TYPE`` 1): the baseline everyone knows, beside the paper's
BSMC-ANFTSMC, behind the same stages (safety layer, decoupling eqs 15-17, command filter,
mixer and its desaturation, the anti-windup freeze).

As PX4's multicopter controllers arrange it (``mc_pos_control``, ``mc_att_control``,
``mc_rate_control``), in this emulator's Euler angles:

* position P: ``v_sp = MPC_XY_P (p_d - p) + v_d`` (z: ``MPC_Z_P``), the horizontal speed
  limited to ``MPC_XY_VEL_MAX`` and the vertical to ``MPC_Z_VEL_MAX_UP/DN``;
* velocity PID: ``a_sp = P (v_sp - v) + I integral(v_sp - v) - D v' + a_d`` with
  ``MPC_XY_VEL_P/I/D_ACC`` and ``MPC_Z_VEL_P/I/D_ACC`` (PX4's units: m/s^2 per m/s, per m,
  per m/s^2); ``a_sp`` (plus g on z) is the virtual control the decoupling turns into the
  desired roll, pitch and U1, as the BSMC's is;
* attitude P: ``rate_sp = MC_ROLL_P (phi_c - phi) + phi_c'`` (pitch, yaw alike), limited to
  ``MC_ROLLRATE_MAX`` (deg/s), ...;
* rate PID: ``U = J (P e + I integral(e) - D rate')`` with ``MC_ROLLRATE_P/I/D`` ... for
  ``e = rate_sp - rate``. One departure: PX4's rate gains act on a torque normalised by
  what the actuators can give; here they act on angular acceleration (``J`` times them is
  the torque), so the gains are this airframe's, not PX4's defaults.

The derivatives are of the measurement (no kick on a reference step), the integrals are
frozen while the mixer cuts the axis (as the ANFTSMC's adaptation is) and reset at arming
and on the ground. Rates are Euler rates, as the attitude stage's are.
"""

from __future__ import annotations

import math

from sim.jit import jit_for

from .params import P

kernel = jit_for(globals())


@kernel
def velocity_pid(v_sp, v, v_prev, integral, a_ref, kp, ki, kd, dt):
    """One axis of the velocity PID: the acceleration demand (m/s^2) and the error."""
    e = v_sp - v
    d = -(v - v_prev) / dt if dt > 0.0 else 0.0
    return kp * e + ki * integral + kd * d + a_ref, e


@kernel
def limit_horizontal(vx, vy, limit):
    speed = math.sqrt(vx * vx + vy * vy)
    if speed > limit > 0.0:
        k = limit / speed
        return vx * k, vy * k
    return vx, vy


@kernel
def rate_pid(e_att, rate_ff, rate, rate_prev, integral, att_p, rate_max, kp, ki, kd, inertia, dt):
    """One axis of attitude P and rate PID: the torque (N m) and the rate error."""
    rate_sp = min(max(att_p * e_att + rate_ff, -rate_max), rate_max)
    e = rate_sp - rate
    d = -(rate - rate_prev) / dt if dt > 0.0 else 0.0
    return inertia * (kp * e + ki * integral + kd * d), e


@kernel
def rate_limits(cp):
    """MC_ROLLRATE_MAX, MC_PITCHRATE_MAX, MC_YAWRATE_MAX in rad/s."""
    return (math.radians(cp[P.MC_ROLLRATE_MAX]), math.radians(cp[P.MC_PITCHRATE_MAX]),
            math.radians(cp[P.MC_YAWRATE_MAX]))
