"""Flying by sticks: MANUAL_CONTROL (both flavors) and RC_CHANNELS_OVERRIDE (ArduPilot)
turned into the target of the manual modes, scaled by the parameters PX4 and ArduPilot use.

Sticks are normalised here (:class:`Sticks`): pitch forward, roll right and yaw right in
-1..1 (a pilot's frame, not the inside one), throttle 0..1. Each axis has a dead zone of
``MPC_HOLD_DZ`` about its centre (the throttle's about 0.5), outside which it is rescaled to
the full range, as PX4 does.

* position (PX4 POSCTL, ArduPilot POSHOLD, and LOITER while a stick is out): the horizontal
  sticks are a velocity in the heading's frame, full stick ``MPC_VEL_MANUAL``
  (``LOIT_SPEED``), which is then also the shaper's cruise limit; the throttle is a climb
  rate, full up ``MPC_Z_VEL_MAX_UP``, full down ``MPC_Z_VEL_MAX_DN``; centred, the vehicle
  holds (a velocity of zero: it brakes and stays).
* altitude (PX4 ALTCTL, ArduPilot ALT_HOLD): the horizontal sticks are roll and pitch
  angles, full stick ``MPC_MAN_TILT_MAX`` (``ANGLE_MAX``); the throttle a climb rate as
  above.
* stabilized (PX4 STABILIZED, ArduPilot STABILIZE): angles as in altitude; the throttle is
  the thrust, rescaled so that mid stick is the hover thrust ``MPC_THR_HOVER``
  (``MOT_THST_HOVER``), as PX4's default thrust curve does.
* yaw, in every manual mode: a rate, full stick ``MPC_MAN_Y_MAX`` (``PILOT_Y_RATE``).
"""

from __future__ import annotations

import dataclasses
import math

from ..control.params import ParamSet
from .attitude_input import AttitudeSetpoint, climb_rate_m_s


@dataclasses.dataclass(frozen=True)
class Sticks:
    """Normalised sticks: pitch (forward +), roll (right +), yaw (right +) in -1..1,
    throttle 0..1; ``t_s`` when they came."""

    pitch: float
    roll: float
    throttle: float
    yaw: float
    t_s: float
    #: the throttle channel as it came (us; RC_CHANNELS_OVERRIDE only): ArduPilot's failsafe reads it
    throttle_us: float | None = None

    @classmethod
    def from_manual_control(cls, x: float, y: float, z: float, r: float, t_s: float) -> Sticks:
        """MANUAL_CONTROL's x (forward), y (right), z (throttle 0..1000), r (yaw right), each
        -1000..1000, clipped."""
        return cls(_clip(x / 1000.0), _clip(y / 1000.0), _clip(z / 1000.0, 0.0), _clip(r / 1000.0), t_s)

    @classmethod
    def from_pwm(cls, roll: float, pitch: float, throttle: float, yaw: float, t_s: float) -> Sticks:
        """RC channels 1-4 (ArduPilot's default map: roll, pitch, throttle, yaw) in us, 1000..2000;
        pitch low is forward, as ArduCopter reads it."""
        return cls(_clip((1500.0 - pitch) / 500.0), _clip((roll - 1500.0) / 500.0),
                   _clip((throttle - 1000.0) / 1000.0, 0.0), _clip((yaw - 1500.0) / 500.0), t_s, throttle)

    def pwm(self) -> tuple[int, int, int, int]:
        """The sticks as RC channels 1-4 (us), for RC_CHANNELS."""
        return (int(round(1500 + 500 * self.roll)), int(round(1500 - 500 * self.pitch)),
                int(round(1000 + 1000 * self.throttle)), int(round(1500 + 500 * self.yaw)))

    def centred(self, params: ParamSet) -> bool:
        dz = params["MPC_HOLD_DZ"]
        return all(abs(v) <= dz for v in (self.pitch, self.roll, self.yaw, 2.0 * (self.throttle - 0.5)))


def _clip(v: float, lo: float = -1.0, hi: float = 1.0) -> float:
    return min(max(v, lo), hi) if math.isfinite(v) else 0.0


def _dead(v: float, dz: float) -> float:
    """A stick past its dead zone, rescaled to the full range."""
    if abs(v) <= dz:
        return 0.0
    return math.copysign((abs(v) - dz) / (1.0 - dz), v)


def climb_m_s(sticks: Sticks, params: ParamSet) -> float:
    return climb_rate_m_s(_dead(2.0 * (sticks.throttle - 0.5), params["MPC_HOLD_DZ"]), params)


def yaw_rate_rad_s(sticks: Sticks, params: ParamSet) -> float:
    """The inside yaw rate (counter-clockwise +) of the yaw stick (right +)."""
    return -_dead(sticks.yaw, params["MPC_HOLD_DZ"]) * math.radians(params["MPC_MAN_Y_MAX"])


def velocity_m_s(sticks: Sticks, params: ParamSet, yaw_rad: float) -> tuple[float, float, float]:
    """Position mode: the world NWU velocity of the sticks at heading ``yaw_rad``."""
    dz = params["MPC_HOLD_DZ"]
    forward = _dead(sticks.pitch, dz) * params["MPC_VEL_MANUAL"]
    right = _dead(sticks.roll, dz) * params["MPC_VEL_MANUAL"]
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return (forward * c + right * s, forward * s - right * c, climb_m_s(sticks, params))


def attitude(sticks: Sticks, params: ParamSet, stabilized: bool) -> AttitudeSetpoint:
    """Altitude (``stabilized`` False) or stabilized mode: the angles of the sticks (inside
    Euler angles: pitch forward is a positive theta), the yaw rate, and the climb rate or
    the thrust."""
    dz = params["MPC_HOLD_DZ"]
    tilt = math.radians(params["MPC_MAN_TILT_MAX"])
    phi = _dead(sticks.roll, dz) * tilt
    theta = _dead(sticks.pitch, dz) * tilt
    yaw_rate = yaw_rate_rad_s(sticks, params)
    if not stabilized:
        return AttitudeSetpoint(attitude_rad=(phi, theta, 0.0), yaw_rate_rad_s=yaw_rate,
                                climb_m_s=climb_m_s(sticks, params))
    hover = params["MPC_THR_HOVER"]
    t = sticks.throttle
    thrust = 2.0 * t * hover if t <= 0.5 else hover + 2.0 * (t - 0.5) * (1.0 - hover)
    return AttitudeSetpoint(attitude_rad=(phi, theta, 0.0), yaw_rate_rad_s=yaw_rate, thrust=thrust)


#: RC channels, and their values with nothing overridden (ArduPilot SITL's radio: sticks
#: centred, the throttle down)
RC_CHANNELS = 18
RC_IDLE_US = (1500, 1500, 1000, 1500) + (1500,) * (RC_CHANNELS - 4)
_IGNORE = 65535


class RcOverrides:
    """RC_CHANNELS_OVERRIDE, per channel, as MAVLink defines it: channels 1-8 UINT16_MAX
    ignored (unchanged), 0 released; channels 9-18 0 or UINT16_MAX ignored, UINT16_MAX - 1
    released; any other value (us) overrides the channel, kept as it came (as ArduPilot keeps
    it; the sticks clip it to 1000..2000). Overrides older than the
    timeout (ArduPilot's RC_OVERRIDE_TIME) lapse."""

    def __init__(self) -> None:
        self.values: dict[int, int] = {}  # channel (1-based) -> us
        self.t_s = -math.inf

    def apply(self, raw: list[int], now_s: float) -> str | None:
        """One RC_CHANNELS_OVERRIDE's channels (1..n in order); why it is refused (None: taken)."""
        changes: dict[int, int | None] = {}
        for i, value in enumerate(raw, start=1):
            if value == _IGNORE or (i > 8 and value == 0):
                continue
            if (i <= 8 and value == 0) or (i > 8 and value == _IGNORE - 1):
                changes[i] = None
            elif 0 < value < _IGNORE:
                changes[i] = value  # (any value is kept, as ArduPilot keeps it; flying clips it)
            else:
                return f"channel {i} is {value} us (0 to release, 65535 to leave it)"
        for i, value in changes.items():
            if value is None:
                self.values.pop(i, None)
            else:
                self.values[i] = value
        self.t_s = now_s
        return None

    def active(self, now_s: float, timeout_s: float) -> bool:
        return bool(self.values) and now_s - self.t_s <= timeout_s

    def channels(self, now_s: float, timeout_s: float) -> list[int]:
        """The 18 channels now: overridden ones while fresh, the rest as with nothing overridden."""
        fresh = self.active(now_s, timeout_s)
        return [self.values.get(i + 1, idle) if fresh else idle for i, idle in enumerate(RC_IDLE_US)]

    def sticks_overridden(self) -> bool:
        return any(i in self.values for i in range(1, 5))


__all__ = ["RC_CHANNELS", "RcOverrides", "Sticks", "attitude", "climb_m_s", "velocity_m_s", "yaw_rate_rad_s"]
