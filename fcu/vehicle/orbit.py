"""Orbit (MAV_CMD_DO_ORBIT), as PX4's orbit mode flies it: a circle about a centre at a
tangential speed, the nose by the yaw behaviour. Plain Python on simulated time; the
commander asks :meth:`Orbit.target` every update.

The target is a point moving on the circle with its velocity and centripetal acceleration
as feed-forward, so the shaper tracks it (it shapes the vehicle's offset from the moving
point to zero): entering from anywhere is smooth, and once on the circle it is followed
exactly. The point starts at the vehicle's bearing from the centre.

Signs and limits (PX4's): radius > 0 flies clockwise seen from above, < 0 counter-
clockwise; ``|radius|`` is capped to [``ORBIT_RAD_MIN_M``, ``MC_ORBIT_RAD_MAX``] and the speed
to ``MPC_XY_CRUISE`` and to ``sqrt(MPC_ACC_HOR * r)`` (the centripetal limit), capped, not
refused. NaN: the default (``DEFAULT_RADIUS_M``, ``DEFAULT_SPEED_M_S``, yaw towards the
centre), or, already orbiting, the value in force ("keep").
"""

from __future__ import annotations

import dataclasses
import enum
import math

from ..control.params import ParamSet

ORBIT_RAD_MIN_M = 1.0
DEFAULT_RADIUS_M = 10.0
DEFAULT_SPEED_M_S = 1.0


class YawBehaviour(enum.IntEnum):
    """MAVLink's ORBIT_YAW_BEHAVIOUR."""

    FRONT_TO_CENTER = 0
    INITIAL_HEADING = 1
    UNCONTROLLED = 2
    FRONT_TANGENT = 3
    RC_CONTROLLED = 4
    UNCHANGED = 5


@dataclasses.dataclass
class Orbit:
    """One orbit in progress (world NWU, SI units)."""

    center_m: tuple[float, float]
    altitude_m: float
    radius_m: float  # signed: > 0 clockwise from above
    speed_m_s: float
    yaw: YawBehaviour
    initial_yaw_rad: float
    angle_rad: float  # the target point's bearing from the centre (NWU, atan2(y, x))
    t_s: float  # when the point was last advanced

    @property
    def clockwise(self) -> bool:
        return self.radius_m > 0

    def target(self, now_s: float, position_m: tuple[float, float, float], yaw_rad: float):
        """The moving point: position, velocity and acceleration (NWU) and the yaw (None:
        leave it)."""
        r = abs(self.radius_m)
        omega = (-1.0 if self.clockwise else 1.0) * self.speed_m_s / r  # clockwise seen from above: y (west) turns
        self.angle_rad += omega * max(0.0, now_s - self.t_s)
        self.t_s = now_s
        c, s = math.cos(self.angle_rad), math.sin(self.angle_rad)
        cx, cy = self.center_m
        point = (cx + r * c, cy + r * s, self.altitude_m)
        velocity = (-r * omega * s, r * omega * c, 0.0)
        acceleration = (-r * omega * omega * c, -r * omega * omega * s, 0.0)
        x, y, _ = position_m
        if self.yaw is YawBehaviour.FRONT_TO_CENTER:
            yaw = math.atan2(cy - y, cx - x) if math.hypot(cx - x, cy - y) > 0.5 else yaw_rad
        elif self.yaw is YawBehaviour.INITIAL_HEADING:
            yaw = self.initial_yaw_rad
        elif self.yaw is YawBehaviour.FRONT_TANGENT:
            yaw = math.atan2(velocity[1], velocity[0])
        else:
            yaw = None
        return point, velocity, acceleration, yaw


def limited(radius_m: float, speed_m_s: float, params: ParamSet) -> tuple[float, float, list[str]]:
    """The radius and speed capped to the limits, and what was capped (to say so)."""
    notes = []
    sign = -1.0 if radius_m < 0 else 1.0
    r = abs(radius_m)
    r_max = params["MC_ORBIT_RAD_MAX"]
    if r < ORBIT_RAD_MIN_M or r > r_max:
        capped = min(max(r, ORBIT_RAD_MIN_M), r_max)
        notes.append(f"radius {r:g} m capped to {capped:g} m")
        r = capped
    v_max = min(params["MPC_XY_CRUISE"], math.sqrt(params["MPC_ACC_HOR"] * r))
    v = abs(speed_m_s)
    if v > v_max:
        notes.append(f"speed {v:g} m/s capped to {v_max:.2f} m/s")
        v = v_max
    return sign * r, v, notes
