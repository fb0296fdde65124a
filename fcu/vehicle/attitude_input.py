"""Attitude and body-rate setpoints (SET_ATTITUDE_TARGET), as the vehicle flies them.

An :class:`AttitudeSetpoint` holds what a ground station sent, already checked and turned
into the inside frame by the edge: an attitude (roll, pitch, yaw; inside Euler angles,
world north-west-up, body forward-left-up) or body rates (MAVLink's FRD p, q, r), and a
thrust, normalised as each autopilot reads it. :func:`command` makes of it what the
controller's attitude input takes (:func:`fcu.control.controller.command_attitude`) and
what the shaper is given for yaw and height:

* attitude: roll and pitch go to the attitude stage (ANFTSMC) in place of the position
  stage's, the yaw to the shaper's yaw channel (its rate limits apply);
* body rates: converted to Euler-angle rates at the attitude being flown (eq 4 inverted),
  integrated by the controller every tick into the roll and pitch it flies (the rates are
  the feed-forward), the yaw rate given to the shaper's yaw channel;
* thrust, PX4: the collective, 0..1 of full scale, ``MPC_THR_HOVER`` being the hover
  (U1 = thrust x weight / MPC_THR_HOVER, the weight of the controller's model);
  ArduPilot: a climb rate, 0.5 holding the height, 0 and 1 the full descent and climb
  speeds (``WPNAV_SPEED_DN``, ``WPNAV_SPEED_UP``), flown by the position stage's vertical
  channel, unless ``GUID_OPTIONS`` bit 3 makes it a thrust as PX4's; ignored: the height
  is held.
"""

from __future__ import annotations

import dataclasses

from .. import frames
from ..control.controller import AttitudeInput
from ..control.params import ParamSet

#: GUID_OPTIONS' bit: SET_ATTITUDE_TARGET's thrust is a thrust (else a climb rate)
GUIDED_THRUST_BIT = 8


@dataclasses.dataclass(frozen=True)
class AttitudeSetpoint:
    """An attitude (inside Euler angles, rad) or body-rate (FRD, rad/s) target, with a
    normalised thrust (None: not given)."""

    attitude_rad: tuple[float, float, float] | None = None
    body_rates_frd: tuple[float, float, float] | None = None
    thrust: float | None = None  # the collective, 0..1 of full scale (MPC_THR_HOVER hovers)
    #: with an attitude: its yaw is not used, the yaw turns at this rate (inside, rad/s; sticks)
    yaw_rate_rad_s: float | None = None
    #: instead of a thrust: the vertical velocity to fly (m/s, up +; ArduPilot's guided thrust, sticks)
    climb_m_s: float | None = None


@dataclasses.dataclass(frozen=True)
class AttitudeCommand:
    """What the controller and the shaper are given for an :class:`AttitudeSetpoint`."""

    mode: int  # fcu.control.controller.AttitudeInput bits
    phi_rad: float
    theta_rad: float
    dphi_rad_s: float
    dtheta_rad_s: float
    u1_n: float
    yaw_rad: float | None  # the yaw to turn to, or ...
    yaw_rate_rad_s: float | None  # ... the yaw rate
    climb_m_s: float | None  # the vertical velocity to fly (None: hold the height)


def full_thrust_n(params: ParamSet) -> float:
    """The collective (N) of thrust 1: the controller model's weight over ``MPC_THR_HOVER``."""
    return params["VEH_MASS"] * params["VEH_G"] / params["MPC_THR_HOVER"]


def guided_thrust(thrust: float, params: ParamSet) -> tuple[float | None, float | None]:
    """ArduPilot's reading of SET_ATTITUDE_TARGET's thrust in GUIDED: (thrust, None) with
    GUID_OPTIONS bit 3, else (None, the climb rate): 0.5 holds, 1 and 0 the full climb and
    descent speeds."""
    if int(params["GUID_OPTIONS"]) & GUIDED_THRUST_BIT:
        return thrust, None
    return None, climb_rate_m_s(2.0 * (thrust - 0.5), params)


def climb_rate_m_s(demand: float, params: ParamSet) -> float:
    """A climb demand in -1..1 (up +) as a vertical speed: full up ``MPC_Z_VEL_MAX_UP``, full
    down ``MPC_Z_VEL_MAX_DN`` (ArduPilot's guided thrust and every throttle stick read it so)."""
    return demand * (params["MPC_Z_VEL_MAX_UP"] if demand > 0 else params["MPC_Z_VEL_MAX_DN"])


def command(sp: AttitudeSetpoint, params: ParamSet, flown_rad: tuple[float, float, float]) -> AttitudeCommand:
    """The controller's attitude input for ``sp``; ``flown_rad`` is the attitude flown now
    (the reference the rates are integrated from: roll, pitch, yaw)."""
    phi, theta, psi = flown_rad
    yaw: float | None = None
    yaw_rate: float | None = None
    dphi = dtheta = 0.0
    if sp.attitude_rad is not None:
        phi, theta, yaw = sp.attitude_rad
        if sp.yaw_rate_rad_s is not None:
            yaw, yaw_rate = None, sp.yaw_rate_rad_s
    else:
        p, q, r = sp.body_rates_frd if sp.body_rates_frd is not None else (0.0, 0.0, 0.0)
        dphi, dtheta, yaw_rate = frames.euler_rates_from_body_frd(phi, theta, psi, p, q, r)
    mode = int(AttitudeInput.ATTITUDE)
    u1 = 0.0
    if sp.thrust is not None:
        mode |= int(AttitudeInput.THRUST)
        u1 = sp.thrust * full_thrust_n(params)
    return AttitudeCommand(mode, phi, theta, dphi, dtheta, u1, yaw, yaw_rate, sp.climb_m_s)


__all__ = ["GUIDED_THRUST_BIT", "AttitudeCommand", "AttitudeSetpoint", "climb_rate_m_s", "command", "full_thrust_n",
           "guided_thrust"]
