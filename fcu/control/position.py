"""Position stage: backstepping sliding-mode control (BSMC, eqs 57-66) and decoupling.

Per axis h in {x, y, z}:  e = h_d - h (eq 57),  S = h' - h_d' - K1 e (eq 59), and the
virtual control of eqs 64-66

    nabla_h = e + h_d'' - K1 (S + K1 e) - K2 S - xi tanh(S / eps)      (+ g for z)

``nabla_z`` is the vertical acceleration demand of eq 17 (``U1 C_phi C_theta / m``).
Eq 66 is printed with a leading minus that contradicts eqs 62-63 and would make the
thrust negative; the sign is fixed here (``CTL_EQ66_LIT`` restores the printed one for
the test that shows it cannot fly), and eq 63's switching term takes the same sign, so
that eq 70 follows. ``sign`` is replaced by ``tanh(S / eps)`` with ``eps = 1`` by
default (the paper's literal ``tanh(S)``).

Large-error safety (``SAF_ENABLE``, on by default): the BSMC acts as a stiff PD near its
surface, and because ``xi_z = 10 > g`` a 0.2 m error below the reference already makes
``nabla_z`` negative, which flips the tilt in eqs 15-16. So ``nabla_z`` is floored at
``SAF_NZ_MIN``; ``(nabla_x, nabla_y)`` is scaled down to the tilt limit while the
vertical demand keeps priority; eqs 15-16 use ``atan2``; and the division by
``C_phi C_theta`` in eq 66 is guarded.
"""

from __future__ import annotations

import math
from collections import namedtuple

from sim.jit import jit_for

from .params import P

kernel = jit_for(globals())

#: Output of the position stage: virtual controls (m/s^2) and desired roll/pitch (rad).
PositionDemand = namedtuple(
    "PositionDemand", "nabla_x_m_s2 nabla_y_m_s2 nabla_z_m_s2 phi_d_rad theta_d_rad"
)


@kernel
def bsmc_virtual(p_ref, v_ref, a_ref, p, v, k1, k2, xi, inv_eps):
    """Eqs 57, 59, 64-66 for one axis: the virtual control (m/s^2, without g) and S.

    ``inv_eps`` is 1 / eps, the inverse boundary-layer width (s/m).
    """
    e = p_ref - p
    s = v - v_ref - k1 * e
    nabla = e + a_ref - k1 * (s + k1 * e) - k2 * s - xi * math.tanh(s * inv_eps)
    return nabla, s


@kernel
def decouple(nabla_x, nabla_y, nabla_z, psi, use_atan2):
    """Eqs 15-16: desired pitch and roll (rad) that point the thrust along nabla."""
    c = math.cos(psi)
    s = math.sin(psi)
    forward = nabla_x * c + nabla_y * s
    lateral = nabla_x * s - nabla_y * c
    if use_atan2:
        theta_d = math.atan2(forward, nabla_z)
        phi_d = math.atan2(math.cos(theta_d) * lateral, nabla_z)
    else:
        theta_d = math.atan(forward / nabla_z)
        phi_d = math.atan(math.cos(theta_d) * lateral / nabla_z)
    return phi_d, theta_d


@kernel
def position_demand(cp, ref_x, ref_y, ref_z, ref_vx, ref_vy, ref_vz, ref_ax, ref_ay, ref_az,
                    px, vx, py, vy, pz, vz, psi, z_integral, acc_max):
    """The whole position stage: BSMC, safety, decoupling. ``psi`` (rad) is the heading
    the decoupling uses (psi_d as in the paper, or the measured one); ``z_integral`` (m s)
    the integral of the z error, which ``POS_Z_KI`` adds to nabla_z (0: the paper's law);
    ``acc_max`` (m/s^2) the most the rotors' thrust gives the vehicle (:func:`demand_from_nabla`)."""
    inv_eps = 1.0 / cp[P.POS_EPS]
    nabla_x, _ = bsmc_virtual(ref_x, ref_vx, ref_ax, px, vx,
                              cp[P.POS_X_K1], cp[P.POS_X_K2], cp[P.POS_X_XI], inv_eps)
    nabla_y, _ = bsmc_virtual(ref_y, ref_vy, ref_ay, py, vy,
                              cp[P.POS_Y_K1], cp[P.POS_Y_K2], cp[P.POS_Y_XI], inv_eps)
    nabla_z, _ = bsmc_virtual(ref_z, ref_vz, ref_az, pz, vz,
                              cp[P.POS_Z_K1], cp[P.POS_Z_K2], cp[P.POS_Z_XI], inv_eps)
    return demand_from_nabla(cp, nabla_x, nabla_y, nabla_z + cp[P.VEH_G] + cp[P.POS_Z_KI] * z_integral, psi,
                             acc_max)


@kernel
def demand_from_nabla(cp, nabla_x, nabla_y, nabla_z, psi, acc_max):
    """What every position law shares after its virtual controls (m/s^2, ``nabla_z`` with
    g): the safety layer and the decoupling of eqs 15-16. With ``SAF_THR_PRIO`` the
    horizontal demand gets only what the rotors' most thrust (``acc_max``, m/s^2, per unit
    mass) leaves after the vertical one."""
    safe = cp[P.SAF_ENABLE] != 0.0
    if safe:
        if nabla_z < cp[P.SAF_NZ_MIN]:
            nabla_z = cp[P.SAF_NZ_MIN]
        horizontal = math.sqrt(nabla_x * nabla_x + nabla_y * nabla_y)
        limit = nabla_z * math.tan(cp[P.SAF_TILT_MAX])
        if cp[P.SAF_THR_PRIO] != 0.0:
            left = acc_max * acc_max - nabla_z * nabla_z
            limit = min(limit, math.sqrt(left) if left > 0.0 else 0.0)
        if horizontal > limit:
            k = limit / horizontal
            nabla_x *= k
            nabla_y *= k
    phi_d, theta_d = decouple(nabla_x, nabla_y, nabla_z, psi, safe)
    return PositionDemand(nabla_x, nabla_y, nabla_z, phi_d, theta_d)


@kernel
def collective_thrust(cp, mass, nabla_z, phi, theta):
    """Eq 66: U1 (N) from the vertical demand and the current roll and pitch, for a vehicle
    of ``mass`` (kg: VEH_MASS, or the hover-thrust estimator's)."""
    cc = math.cos(phi) * math.cos(theta)
    if cp[P.SAF_ENABLE] != 0.0 and cc < cp[P.SAF_COS_MIN]:
        cc = cp[P.SAF_COS_MIN]
    u1 = mass * nabla_z / cc
    if cp[P.CTL_EQ66_LIT] != 0.0:
        u1 = -u1
    return u1


#: The hover-thrust estimator keeps its thrust gain (VEH_MASS over the vehicle's mass) in
#: this range, a projection: a mass from half to twice the model's
HTE_GAIN_MIN = 0.5
HTE_GAIN_MAX = 2.0


@kernel
def hover_thrust_step(v_hat, gain, vz, accel_model, wn, zeta, g, dt):
    """One step of the hover-thrust estimator: an adaptive observer of the vertical
    velocity (world z-up, m/s) for the model ``vz' = gain accel_model - g``, where
    ``accel_model = U1_ach cos(phi) cos(theta) / VEH_MASS`` (m/s^2) is the upward
    acceleration the delivered collective gives the model and ``gain`` = VEH_MASS / m is
    the unknown. With e = vz - v_hat,

        v_hat' = gain_hat accel_model - g + 2 zeta wn e,   gain_hat' = (wn / g)^2 accel_model e

    so that near hover (accel_model about g) the error dynamics are a second-order system
    of natural frequency ``wn`` (rad/s) and damping ``zeta``; V = e^2 / 2 + (g / wn)^2
    (gain - gain_hat)^2 / 2 decreases as -2 zeta wn e^2. Returns (v_hat, gain_hat)."""
    e = vz - v_hat
    k = wn / g
    gain = min(max(gain + k * k * accel_model * e * dt, HTE_GAIN_MIN), HTE_GAIN_MAX)
    v_hat += (gain * accel_model - g + 2.0 * zeta * wn * e) * dt
    return v_hat, gain
