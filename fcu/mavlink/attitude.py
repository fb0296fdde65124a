"""SET_ATTITUDE_TARGET read as PX4 and ArduPilot read it: the type_mask, the quaternion
(body FRD to NED), the body rates and the thrust, checked and turned into the vehicle's
:class:`fcu.vehicle.attitude_input.AttitudeSetpoint` (inside frame).

* attitude given (ATTITUDE_IGNORE clear): the quaternion must be finite and of unit length
  (|q|^2 within 1e-3 of 1); its body rates are then not used;
* attitude ignored: the body rates not ignored are flown (an ignored one is 0); all three
  ignored: the attitude flown now is held;
* thrust: ``thrust`` in 0..1, or with the THRUST_BODY_SET bit (32) ``-thrust_body[2]`` (the
  FRD z component, up being negative), as PX4 multicopters read it; THROTTLE_IGNORE: none.

A setpoint that fails a check is refused with the field named. The ArduPilot flavor holds
where the vehicle is instead on the two inputs ArduCopter holds on: a quaternion that is not
of unit length and a partial rate mask (some body rates given, not all three).
"""

from __future__ import annotations

import dataclasses
import math

from pymavlink.dialects.v20 import common as mavlink

from .. import frames
from ..control.params import ParamSet
from ..vehicle.attitude_input import AttitudeSetpoint, guided_thrust
from .extensions import THRUST_BODY_SET, thrust_body

M = mavlink
_IGN_ROLL = M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
_IGN_PITCH = M.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
_IGN_YAW = M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
_IGN_RATES = _IGN_ROLL | _IGN_PITCH | _IGN_YAW
_IGN_THROTTLE = M.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
_IGN_ATTITUDE = M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
#: |q|^2 this close to 1 is a unit quaternion (ArduPilot's test)
UNIT_TOLERANCE = 1e-3


@dataclasses.dataclass(frozen=True)
class Refused:
    """Why a setpoint was not taken; ``hold``: the vehicle holds where it is instead."""

    reason: str
    hold: bool = False


def attitude_setpoint(msg: M.MAVLink_set_attitude_target_message, ardupilot: bool,
                      params: ParamSet) -> AttitudeSetpoint | Refused:
    mask = int(msg.type_mask)
    attitude: tuple[float, float, float] | None = None
    rates: tuple[float, float, float] | None = None
    if not mask & _IGN_ATTITUDE:
        q = tuple(float(c) for c in msg.q)
        if not all(math.isfinite(c) for c in q):
            return Refused("q has a NaN or infinite component")
        norm2 = sum(c * c for c in q)
        if abs(norm2 - 1.0) > UNIT_TOLERANCE:
            return Refused(f"q is not a unit quaternion (|q| = {math.sqrt(norm2):.4g})", hold=ardupilot)
        attitude = frames.flu_euler_from_frd(*frames.euler_from_quaternion_frd(q))
    else:
        given = [(name, float(getattr(msg, name))) for bit, name in
                 ((_IGN_ROLL, "body_roll_rate"), (_IGN_PITCH, "body_pitch_rate"), (_IGN_YAW, "body_yaw_rate"))
                 if not mask & bit]
        for name, value in given:
            if not math.isfinite(value):
                return Refused(f"{name} is NaN or infinite")
        if ardupilot and 0 < len(given) < 3:
            return Refused("some body rates are ignored and some are not (type_mask "
                           f"{mask}): give all three, or an attitude", hold=True)
        values = dict(given)
        rates = (values.get("body_roll_rate", 0.0), values.get("body_pitch_rate", 0.0),
                 values.get("body_yaw_rate", 0.0))
    thrust: float | None = None
    if not mask & _IGN_THROTTLE:
        name = "thrust_body[2]" if mask & THRUST_BODY_SET else "thrust"
        thrust = -thrust_body(msg)[2] if mask & THRUST_BODY_SET else float(msg.thrust)
        if not math.isfinite(thrust) or not 0.0 <= thrust <= 1.0:
            shown = -thrust if mask & THRUST_BODY_SET else thrust
            return Refused(f"{name} {shown:g} is outside {'-1..0' if mask & THRUST_BODY_SET else '0..1'}")
    climb: float | None = None
    if ardupilot and thrust is not None:
        thrust, climb = guided_thrust(thrust, params)
    return AttitudeSetpoint(attitude_rad=attitude, body_rates_frd=rates, thrust=thrust, climb_m_s=climb)


__all__ = ["Refused", "attitude_setpoint"]
