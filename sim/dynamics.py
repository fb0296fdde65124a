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
_W1 = int(X.W1)


@kernel
def wrap_pi(angle_rad):
    """``angle_rad`` wrapped into (-pi, pi]."""
    two_pi = 2.0 * math.pi
    wrapped = angle_rad - two_pi * math.floor((angle_rad + math.pi) / two_pi)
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
def euler_drift(dphi, dtheta, dpsi, w_tilde, jx, jy, jz, jr):
    """Eq 12, rows 2, 4, 6 without input and disturbance (rad/s^2).

    ``w_tilde = w2 + w4 - w1 - w3`` (rad/s) is the rotors' net speed.
    """
    f_phi = (jy - jz) / jx * dtheta * dpsi - jr / jx * dtheta * w_tilde
    f_theta = (jz - jx) / jy * dphi * dpsi + jr / jy * dphi * w_tilde
    f_psi = (jx - jy) / jz * dphi * dtheta
    return f_phi, f_theta, f_psi


@kernel
def disturbance_accel(dp, t, vx, vy, vz):
    """The disturbance accelerations at time t (s) for world velocity (vx, vy, vz) m/s.

    Returns (D_x, D_y, D_z) m/s^2 and (D_phi, D_theta, D_psi) rad/s^2.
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
    k = dp[DP.DRAG]
    if k != 0.0:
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
        dx += k * (wx - vx)
        dy += k * (wy - vy)
        dz += k * (wz - vz)
    return dx, dy, dz, dphi, dtheta, dpsi


@kernel
def derivative(x, w1, w2, w3, w4, vp, dp, t, out):
    """Eq 12: the time derivative of the 12 rigid-body states, written into ``out``."""
    phi = x[X.PHI]
    dphi = x[X.DPHI]
    theta = x[X.THETA]
    dtheta = x[X.DTHETA]
    psi = x[X.PSI]
    dpsi = x[X.DPSI]
    u1, u_phi, u_theta, u_psi = wrench_from_squares(
        w1 * w1, w2 * w2, w3 * w3, w4 * w4, vp[VP.B], vp[VP.D], vp[VP.L]
    )
    w_tilde = w2 + w4 - w1 - w3
    f_phi, f_theta, f_psi = euler_drift(
        dphi, dtheta, dpsi, w_tilde, vp[VP.JX], vp[VP.JY], vp[VP.JZ], vp[VP.JR]
    )
    d_x, d_y, d_z, d_phi, d_theta, d_psi = disturbance_accel(
        dp, t, x[X.VX], x[X.VY], x[X.VZ]
    )
    cphi = math.cos(phi)
    sphi = math.sin(phi)
    cth = math.cos(theta)
    sth = math.sin(theta)
    cpsi = math.cos(psi)
    spsi = math.sin(psi)
    a = u1 / vp[VP.M]
    out[X.PHI] = dphi
    out[X.DPHI] = f_phi + u_phi / vp[VP.JX] + d_phi
    out[X.THETA] = dtheta
    out[X.DTHETA] = f_theta + u_theta / vp[VP.JY] + d_theta
    out[X.PSI] = dpsi
    out[X.DPSI] = f_psi + u_psi / vp[VP.JZ] + d_psi
    out[X.PX] = x[X.VX]
    out[X.VX] = a * (cphi * sth * cpsi + sphi * spsi) + d_x
    out[X.PY] = x[X.VY]
    out[X.VY] = a * (cphi * sth * spsi - sphi * cpsi) + d_y
    out[X.PZ] = x[X.VZ]
    out[X.VZ] = a * (cphi * cth) - vp[VP.G] + d_z


@kernel
def _lift_exceeds_weight(x, w1, w2, w3, w4, vp, dp, t):
    """True when the vertical acceleration from thrust and disturbance beats gravity."""
    u1 = vp[VP.B] * (w1 * w1 + w2 * w2 + w3 * w3 + w4 * w4)
    d_z = disturbance_accel(dp, t, x[X.VX], x[X.VY], x[X.VZ])[2]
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

    ``wa``, ``wb``, ``wc`` are the four rotor speeds (rad/s) at t, t + h/2 and t + h.
    ``work`` is a (5, 12) scratch array. Only the 12 rigid-body states are touched.
    """
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    tmp = work[4]
    derivative(x, wa[0], wa[1], wa[2], wa[3], vp, dp, t, k1)
    for i in range(N_RIGID):
        tmp[i] = x[i] + 0.5 * h * k1[i]
    derivative(tmp, wb[0], wb[1], wb[2], wb[3], vp, dp, t + 0.5 * h, k2)
    for i in range(N_RIGID):
        tmp[i] = x[i] + 0.5 * h * k2[i]
    derivative(tmp, wb[0], wb[1], wb[2], wb[3], vp, dp, t + 0.5 * h, k3)
    for i in range(N_RIGID):
        tmp[i] = x[i] + h * k3[i]
    derivative(tmp, wc[0], wc[1], wc[2], wc[3], vp, dp, t + h, k4)
    for i in range(N_RIGID):
        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@kernel
def plant_step(x, t, h, w_cmd, vp, dp, work, speeds):
    """Advance the plant state ``x`` (layout X) from t to t + h under rotor command ``w_cmd``.

    ``work``: (5, 12) scratch; ``speeds``: (3, 4) scratch for the stage rotor speeds.
    """
    w_min = vp[VP.W_MIN]
    w_max = vp[VP.W_MAX]
    tau = vp[VP.TAU_MOTOR]
    decay_half = 0.0
    decay_full = 0.0
    if tau > 0.0:
        decay_half = math.exp(-0.5 * h / tau)
        decay_full = math.exp(-h / tau)
    for i in range(4):
        c = w_cmd[i]
        if not (c >= w_min):  # also catches NaN: a rotor cannot spin at NaN
            c = w_min
        if c > w_max:
            c = w_max
        if tau > 0.0:
            w0 = x[_W1 + i]
            speeds[0, i] = w0
            speeds[1, i] = c + (w0 - c) * decay_half
            speeds[2, i] = c + (w0 - c) * decay_full
        else:
            speeds[0, i] = c
            speeds[1, i] = c
            speeds[2, i] = c
    zg = vp[VP.GROUND_Z]
    wa = speeds[0]
    resting = (
        x[X.PZ] <= zg
        and x[X.VZ] <= 0.0
        and not _lift_exceeds_weight(x, wa[0], wa[1], wa[2], wa[3], vp, dp, t)
    )
    if resting:
        _settle_on_ground(x, zg)
    else:
        rk4_step(x, t, h, speeds[0], speeds[1], speeds[2], vp, dp, work)
        if x[X.PZ] < zg:
            wc = speeds[2]
            x[X.PZ] = zg
            x[X.VZ] = 0.0
            if not _lift_exceeds_weight(x, wc[0], wc[1], wc[2], wc[3], vp, dp, t + h):
                _settle_on_ground(x, zg)
    for i in range(4):
        x[_W1 + i] = speeds[2, i]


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
