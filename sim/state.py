"""Layouts of the plant state and of the sensor sample (z-up world frame, SI units).

The first twelve entries follow the paper's state vector x1..x12 of eq 11:
``(phi, phi', theta, theta', psi, psi', x, x', y, y', z, z')``, Euler angles and their
time derivatives (assumption 5: the paper's plant uses Euler-angle rates), position and
velocity in the world north-west-up frame.
"""

from __future__ import annotations

import enum


class X(enum.IntEnum):
    """Plant state array."""

    PHI = 0
    DPHI = 1
    THETA = 2
    DTHETA = 3
    PSI = 4
    DPSI = 5
    PX = 6
    VX = 7
    PY = 8
    VY = 9
    PZ = 10
    VZ = 11
    W1 = 12  # actual rotor speeds, rad/s (they lag the command when motor_tau_s > 0)
    W2 = 13
    W3 = 14
    W4 = 15
    RNG = 16  # state of the sensor-noise generator (an integer below 2^32)


N_X = len(X)
N_RIGID = 12  # entries integrated by RK4


#: Sensor sample array: what the controller is allowed to see; the first twelve entries of
#: :class:`X`. Angles in rad with yaw wrapped into (-pi, pi] as an attitude estimator
#: reports it; Euler-angle rates in rad/s; position in m and velocity in m/s, world
#: north-west-up.
S = enum.IntEnum("S", [(m.name, int(m)) for m in X if int(m) < N_RIGID])  # type: ignore[misc]
N_S = len(S)


class R(enum.IntEnum):
    """Reference (setpoint) row handed to the controller each tick, world north-west-up.

    Position m, velocity m/s, acceleration m/s^2 (the feed-forward), yaw rad with its
    first and second derivatives.
    """

    X = 0
    Y = 1
    Z = 2
    VX = 3
    VY = 4
    VZ = 5
    AX = 6
    AY = 7
    AZ = 8
    PSI = 9
    DPSI = 10
    DDPSI = 11


N_R = len(R)
