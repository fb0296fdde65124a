"""The plant: eq 12 of the paper, integrated by a fixed-step RK4 (compiled kernels).

* Eq 9 (rotor speeds to thrust and torques) is :func:`wrench_from_squares`; the
  controller's mixer inverts this very function.
* The rotational drift of eq 12 (rows 2, 4, 6 without input and disturbance) is
  :func:`euler_drift`; the attitude controller cancels it with the same function fed its
  nominal airframe. Eq 10 prints ``J_x/J_x`` and ``J_x/J_y`` where eq 12 has ``J_r/J_x``
  and ``J_r/J_y``; eq 12 is used, with its sign of the rotor gyroscopic term
  (``w~ = w2 + w4 - w1 - w3``).
* Disturbances are accelerations added to eq 12 (see :mod:`sim.disturbance`).
* Rotors: the command is clipped to [omega_min, omega_max]; with a motor time constant
  tau > 0 each rotor follows ``w' = (w_cmd - w) / tau``, solved exactly over the step
  and sampled at the RK4 stage times, so any tau is stable.
* Ground: a plane at ``ground_z``. While the vehicle touches it and the vertical
  thrust is below its weight it rests there, level, held by friction (no sliding, no
  yawing, no tipping). A descent through the plane ends on it: the vertical speed is
  removed and, if the thrust is below the weight, the vehicle settles level.
"""

from __future__ import annotations

import math

import numpy as np

from .disturbance import DP, N_GUST
from .jit import jit_for
from .state import N_RIGID, S, X
from .vehicle import VP

kernel = jit_for(globals())

_XORSHIFT_MASK = 0xFFFFFFFF
_GUST0 = int(DP.GUST0)
_INV_TWO_PI = 1.0 / (2.0 * math.pi)
_W1 = int(X.W1)


@kernel
def wrap_pi(angle_rad):
    """``angle_rad`` wrapped into (-pi, pi]."""
    two_pi = 2.0 * math.pi
    wrapped = angle_rad - two_pi * math.floor((angle_rad + math.pi) * _INV_TWO_PI)
    if wrapped <= -math.pi:
        wrapped += two_pi
    elif wrapped > math.pi:
        wrapped -= two_pi
    return wrapped


@kernel
def wrench_from_squares(s1, s2, s3, s4, b, d, arm):
    """Eq 9: squared rotor speeds (rad^2/s^2) to (U1 N, U_phi N m, U_theta N m, U_psi N m)."""
    u1 = b * (s1 + s2 + s3 + s4)
    u_phi = b * arm * (s2 - s4)
    u_theta = b * arm * (s3 - s1)
    u_psi = d * (s2 + s4 - s1 - s3)
    return u1, u_phi, u_theta, u_psi


@kernel
def rho_coefficients(jx, jy, jz, jr, m):
    """The coefficients of eq 12 from the inertias (kg m^2) and the mass (kg):
    (rho_1phi, rho_2phi, rho_3phi, rho_1theta, rho_2theta, rho_3theta, rho_1psi, rho_2psi, 1/m)."""
    return (
        (jy - jz) / jx, jr / jx, 1.0 / jx,
        (jz - jx) / jy, jr / jy, 1.0 / jy,
        (jx - jy) / jz, 1.0 / jz, 1.0 / m,
    )


@kernel
def euler_drift(dphi, dtheta, dpsi, w_tilde, rho):
    """Eq 12, rows 2, 4, 6 without input and disturbance (rad/s^2).

    ``w_tilde = w2 + w4 - w1 - w3`` (rad/s) is the rotors' net speed and ``rho`` the
    tuple of :func:`rho_coefficients`.
    """
    f_phi = rho[0] * dtheta * dpsi - rho[1] * dtheta * w_tilde
    f_theta = rho[3] * dphi * dpsi + rho[4] * dphi * w_tilde
    f_psi = rho[6] * dphi * dtheta
    return f_phi, f_theta, f_psi


@kernel
def disturbance_at(dp, t):
    """The time-dependent part of the disturbance at t (s).

    Returns the accelerations (D_x, D_y, D_z) m/s^2 and (D_phi, D_theta, D_psi) rad/s^2,
    then the wind velocity (m/s, world) and the drag rate k (1/s); the drag
    ``k (wind - v)`` depends on the vehicle's velocity and is added by the caller.
    """
    dx = 0.0
    dy = 0.0
    dz = 0.0
    dphi = 0.0
    dtheta = 0.0
    dpsi = 0.0
    if dp[DP.PAPER_ON] != 0.0:
        c = math.cos(dp[DP.PAPER_OMEGA] * t)
        tr = dp[DP.PAPER_TRANS] * c
        rot = dp[DP.PAPER_ROT] * c
        dx = tr
        dy = tr
        dz = tr
        dphi = rot
        dtheta = rot
        dpsi = rot
    wx = dp[DP.WIND_X]
    wy = dp[DP.WIND_Y]
    wz = dp[DP.WIND_Z]
    if dp[DP.GUST_ON] != 0.0:
        base = _GUST0
        for j in range(N_GUST):
            i = base + 3 * j
            wx += dp[i] * math.sin(dp[i + 1] * t + dp[i + 2])
            i = base + 3 * (N_GUST + j)
            wy += dp[i] * math.sin(dp[i + 1] * t + dp[i + 2])
            i = base + 3 * (2 * N_GUST + j)
            wz += dp[i] * math.sin(dp[i + 1] * t + dp[i + 2])
    return dx, dy, dz, dphi, dtheta, dpsi, wx, wy, wz, dp[DP.DRAG]


@kernel
def sincos_near(angle, base, sin_base, cos_base):
    """(sin, cos) of ``angle``, given those of a nearby ``base``.

    Within 0.01 rad the angle-addition formula with the Taylor series of the small
    increment (exact to double precision there) replaces two library calls; the RK4
    stages of one step always lie this close unless the vehicle spins above 10 rad/s.
    """
    d = angle - base
    if abs(d) > 0.01:
        return math.sin(angle), math.cos(angle)
    d2 = d * d
    sd = d * (1.0 - d2 / 6.0 * (1.0 - d2 / 20.0 * (1.0 - d2 / 42.0)))
    cd = 1.0 - d2 / 2.0 * (1.0 - d2 / 12.0 * (1.0 - d2 / 30.0))
    return sin_base * cd + cos_base * sd, cos_base * cd - sin_base * sd


@kernel
def derivative(x, w1, w2, w3, w4, vp, rho, dist, trig):
    """Eq 12: the time derivative of the 12 rigid-body states, as a 12-tuple.

    ``rho`` is :func:`rho_coefficients` of the airframe, ``dist`` is
    :func:`disturbance_at` at this time and ``trig`` holds
    (sin phi, cos phi, sin theta, cos theta, sin psi, cos psi) of ``x``.
    """
    dphi = x[X.DPHI]
    dtheta = x[X.DTHETA]
    dpsi = x[X.DPSI]
    u1, u_phi, u_theta, u_psi = wrench_from_squares(
        w1 * w1, w2 * w2, w3 * w3, w4 * w4, vp[VP.B], vp[VP.D], vp[VP.L]
    )
    f_phi, f_theta, f_psi = euler_drift(dphi, dtheta, dpsi, w2 + w4 - w1 - w3, rho)
    d_x, d_y, d_z, d_phi, d_theta, d_psi, wind_x, wind_y, wind_z, drag = dist
    vx = x[X.VX]
    vy = x[X.VY]
    vz = x[X.VZ]
    if drag != 0.0:
        d_x += drag * (wind_x - vx)
        d_y += drag * (wind_y - vy)
        d_z += drag * (wind_z - vz)
    sphi, cphi, sth, cth, spsi, cpsi = trig
    a = u1 * rho[8]
    return (
        dphi,
        f_phi + rho[2] * u_phi + d_phi,
        dtheta,
        f_theta + rho[5] * u_theta + d_theta,
        dpsi,
        f_psi + rho[7] * u_psi + d_psi,
        vx,
        a * (cphi * sth * cpsi + sphi * spsi) + d_x,
        vy,
        a * (cphi * sth * spsi - sphi * cpsi) + d_y,
        vz,
        a * (cphi * cth) - vp[VP.G] + d_z,
    )


@kernel
def state_trig(x):
    """(sin phi, cos phi, sin theta, cos theta, sin psi, cos psi) of state ``x``."""
    phi = x[X.PHI]
    theta = x[X.THETA]
    psi = x[X.PSI]
    return math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta), math.sin(psi), math.cos(psi)


@kernel
def _stage_trig(tmp, x, trig):
    s1, c1 = sincos_near(tmp[X.PHI], x[X.PHI], trig[0], trig[1])
    s2, c2 = sincos_near(tmp[X.THETA], x[X.THETA], trig[2], trig[3])
    s3, c3 = sincos_near(tmp[X.PSI], x[X.PSI], trig[4], trig[5])
    return s1, c1, s2, c2, s3, c3


@kernel
def state_derivative(x, w1, w2, w3, w4, vp, dp, t):
    """Eq 12 at state ``x`` and time t, all inputs explicit (for reference integrators)."""
    rho = rho_coefficients(vp[VP.JX], vp[VP.JY], vp[VP.JZ], vp[VP.JR], vp[VP.M])
    return derivative(x, w1, w2, w3, w4, vp, rho, disturbance_at(dp, t), state_trig(x))


@kernel
def _lift_exceeds_weight(x, w1, w2, w3, w4, vp, dp, t):
    """True when the vertical acceleration from thrust and disturbance beats gravity."""
    u1 = vp[VP.B] * (w1 * w1 + w2 * w2 + w3 * w3 + w4 * w4)
    d_z = disturbance_at(dp, t)[2]
    vertical = u1 / vp[VP.M] * math.cos(x[X.PHI]) * math.cos(x[X.THETA]) + d_z
    return vertical > vp[VP.G]


@kernel
def _settle_on_ground(x, zg):
    x[X.PZ] = zg
    x[X.VZ] = 0.0
    x[X.VX] = 0.0
    x[X.VY] = 0.0
    x[X.PHI] = 0.0
    x[X.THETA] = 0.0
    x[X.DPHI] = 0.0
    x[X.DTHETA] = 0.0
    x[X.DPSI] = 0.0


@kernel
def rk4_step(x, t, h, wa, wb, wc, vp, dp, work):
    """One classical RK4 step of eq 12 over [t, t + h].

    ``wa``, ``wb``, ``wc`` are 4-tuples of rotor speeds (rad/s) at t, t + h/2 and t + h.
    ``work`` is a scratch array of 12 for the stage states. Only the 12 rigid-body
    states of ``x`` are touched.
    """
    d_a = disturbance_at(dp, t)
    d_b = disturbance_at(dp, t + 0.5 * h)
    d_c = disturbance_at(dp, t + h)
    trig = state_trig(x)
    rho = rho_coefficients(vp[VP.JX], vp[VP.JY], vp[VP.JZ], vp[VP.JR], vp[VP.M])
    k1 = derivative(x, wa[0], wa[1], wa[2], wa[3], vp, rho, d_a, trig)
    for i in range(N_RIGID):
        work[i] = x[i] + 0.5 * h * k1[i]
    k2 = derivative(work, wb[0], wb[1], wb[2], wb[3], vp, rho, d_b, _stage_trig(work, x, trig))
    for i in range(N_RIGID):
        work[i] = x[i] + 0.5 * h * k2[i]
    k3 = derivative(work, wb[0], wb[1], wb[2], wb[3], vp, rho, d_b, _stage_trig(work, x, trig))
    for i in range(N_RIGID):
        work[i] = x[i] + h * k3[i]
    k4 = derivative(work, wc[0], wc[1], wc[2], wc[3], vp, rho, d_c, _stage_trig(work, x, trig))
    for i in range(N_RIGID):
        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@kernel
def _motor(x, i, w_cmd, w_min, w_max, tau, decay_half, decay_full, ok):
    """Rotor i's speed (rad/s) at t, t + h/2, t + h under its clipped command (a failed
    rotor, ``ok`` 0: under none, spinning down to rest)."""
    c = w_cmd[i]
    if not (c >= w_min):  # also catches NaN: a rotor cannot spin at NaN
        c = w_min
    if c > w_max:
        c = w_max
    if ok == 0.0:
        c = 0.0
    if tau > 0.0:
        w0 = x[_W1 + i]
        return w0, c + (w0 - c) * decay_half, c + (w0 - c) * decay_full
    return c, c, c


@kernel
def plant_step(x, t, h, w_cmd, vp, dp, work):
    """Advance the plant state ``x`` (layout X) from t to t + h under rotor command ``w_cmd``.

    ``work``: a scratch array of 12.
    """
    w_min = vp[VP.W_MIN]
    w_max = vp[VP.W_MAX]
    tau = vp[VP.TAU_MOTOR]
    decay_half = 0.0
    decay_full = 0.0
    if tau > 0.0:
        decay_half = math.exp(-0.5 * h / tau)
        decay_full = math.exp(-h / tau)
    a1, b1, c1 = _motor(x, 0, w_cmd, w_min, w_max, tau, decay_half, decay_full, vp[VP.MOTOR_OK1])
    a2, b2, c2 = _motor(x, 1, w_cmd, w_min, w_max, tau, decay_half, decay_full, vp[VP.MOTOR_OK2])
    a3, b3, c3 = _motor(x, 2, w_cmd, w_min, w_max, tau, decay_half, decay_full, vp[VP.MOTOR_OK3])
    a4, b4, c4 = _motor(x, 3, w_cmd, w_min, w_max, tau, decay_half, decay_full, vp[VP.MOTOR_OK4])
    zg = vp[VP.GROUND_Z]
    resting = (
        x[X.PZ] <= zg
        and x[X.VZ] <= 0.0
        and not _lift_exceeds_weight(x, a1, a2, a3, a4, vp, dp, t)
    )
    if resting:
        _settle_on_ground(x, zg)
    else:
        rk4_step(x, t, h, (a1, a2, a3, a4), (b1, b2, b3, b4), (c1, c2, c3, c4), vp, dp, work)
        if x[X.PZ] < zg:
            x[X.PZ] = zg
            x[X.VZ] = 0.0
            if not _lift_exceeds_weight(x, c1, c2, c3, c4, vp, dp, t + h):
                _settle_on_ground(x, zg)
    x[X.W1] = c1
    x[X.W2] = c2
    x[X.W3] = c3
    x[X.W4] = c4


@kernel
def _xorshift32(state):
    state ^= (state << 13) & _XORSHIFT_MASK
    state ^= state >> 17
    state ^= (state << 5) & _XORSHIFT_MASK
    return state


@kernel
def _gaussian(state):
    """A standard normal deviate (Box-Muller) and the next generator state."""
    state = _xorshift32(state)
    u1 = (state + 1.0) / 4294967297.0
    state = _xorshift32(state)
    u2 = state / 4294967296.0
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2), state


@kernel
def sense(x, vp, sample):
    """Write the sensor sample (layout S) for plant state ``x``: the true state, plus
    seeded Gaussian noise where the vehicle declares some. Yaw is wrapped into (-pi, pi]."""
    for i in range(12):
        sample[i] = x[i]
    sample[S.PSI] = wrap_pi(x[X.PSI])
    n_pos = vp[VP.NOISE_POS]
    n_vel = vp[VP.NOISE_VEL]
    n_att = vp[VP.NOISE_ATT]
    n_rate = vp[VP.NOISE_RATE]
    if n_pos > 0.0 or n_vel > 0.0 or n_att > 0.0 or n_rate > 0.0:
        state = int(x[X.RNG])
        if state == 0:
            state = 2463534242
        for i in range(12):
            g, state = _gaussian(state)
            if i < 6:
                sigma = n_att if i % 2 == 0 else n_rate
            else:
                sigma = n_pos if i % 2 == 0 else n_vel
            sample[i] += sigma * g
        x[X.RNG] = float(state)
    gps_fault(vp, sample)


@kernel
def gps_fault(vp, sample):
    """An injected GPS fault on the horizontal position and velocity of a sample (or of a
    state laid out alike): stuck at the values in ``vp``, or off by them (the estimate
    follows the GPS: height and attitude come from the other sensors)."""
    fault = vp[VP.GPS_FAULT]
    if fault == 1.0:
        sample[S.PX] = vp[VP.GPS_X]
        sample[S.PY] = vp[VP.GPS_Y]
        sample[S.VX] = vp[VP.GPS_VX]
        sample[S.VY] = vp[VP.GPS_VY]
    elif fault == 2.0:
        sample[S.PX] += vp[VP.GPS_X]
        sample[S.PY] += vp[VP.GPS_Y]


def initial_state(
    position_m=(0.0, 0.0, 0.0),
    attitude_rad=(0.0, 0.0, 0.0),
    velocity_m_s=(0.0, 0.0, 0.0),
    rates_rad_s=(0.0, 0.0, 0.0),
    rotor_rad_s=0.0,
    noise_seed=0,
):
    """A plant state array (layout X) from named parts (z-up world frame)."""
    x = np.zeros(len(X))
    x[X.PHI], x[X.THETA], x[X.PSI] = attitude_rad
    x[X.DPHI], x[X.DTHETA], x[X.DPSI] = rates_rad_s
    x[X.PX], x[X.PY], x[X.PZ] = position_m
    x[X.VX], x[X.VY], x[X.VZ] = velocity_m_s
    x[X.W1 : X.W4 + 1] = rotor_rad_s
    x[X.RNG] = float((int(noise_seed) * 2654435761 + 1) & _XORSHIFT_MASK)
    return x
