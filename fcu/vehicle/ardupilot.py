"""ArduCopter's names for declared parameters: what the ``ardupilot`` flavor's parameter
table shows besides the declared set, so that Mission Planner, MAVProxy and QGroundControl's
ArduPilot pages find the parameters they look for (waypoint speed and radius in cm/s and
cm, the fence, the return altitude). Each alias is a view of one declared parameter, in
Copter's unit: reading it gives the declared value converted, setting it sets the declared
one (its range and checks apply). Nothing is stored twice.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping


@dataclasses.dataclass(frozen=True)
class Alias:
    name: str
    base: str  # the declared parameter
    scale: float = 1.0  # alias value = declared value * scale
    integer: bool = False
    #: for enumerations: declared value -> alias value (and back, by the inverse)
    values: Mapping[int, int] | None = None
    meaning: str = ""

    def shown(self, base_value: float) -> float:
        if self.values is not None:
            return float(self.values.get(int(round(base_value)), 0))
        return base_value * self.scale

    def declared(self, alias_value: float) -> float:
        """The declared parameter's value for ``alias_value`` (ValueError: no such value)."""
        if self.values is not None:
            back = {v: k for k, v in self.values.items()}
            key = int(round(alias_value))
            if key not in back or key != alias_value:
                raise ValueError(f"{self.name} {alias_value:g} is not one of {sorted(back)}")
            return float(back[key])
        return alias_value / self.scale


#: GF_ACTION (PX4's values) as Copter's FENCE_ACTION: 0 report only, 1 RTL, 2 land, 4 brake (hold)
_FENCE_ACTION = {1: 0, 3: 1, 5: 2, 2: 4}

ALIASES = (
    Alias("WPNAV_SPEED", "MPC_XY_CRUISE", 100.0, meaning="cm/s: horizontal speed of missions and targets"),
    Alias("WPNAV_SPEED_UP", "MPC_Z_VEL_MAX_UP", 100.0, meaning="cm/s: climb speed"),
    Alias("WPNAV_SPEED_DN", "MPC_Z_VEL_MAX_DN", 100.0, meaning="cm/s: descent speed"),
    Alias("WPNAV_ACCEL", "MPC_ACC_HOR", 100.0, meaning="cm/s^2: horizontal acceleration"),
    Alias("WPNAV_RADIUS", "NAV_ACC_RAD", 100.0, meaning="cm: waypoint acceptance radius"),
    Alias("LAND_SPEED", "MPC_LAND_SPEED", 100.0, meaning="cm/s: final descent speed"),
    Alias("RTL_ALT", "RTL_RETURN_ALT", 100.0, meaning="cm: return altitude above home"),
    Alias("FENCE_ENABLE", "GF_ENABLE", integer=True, meaning="0: every fence off"),
    Alias("FENCE_RADIUS", "GF_MAX_HOR_DIST", meaning="m: circular fence about home (0: off)"),
    Alias("FENCE_ALT_MAX", "GF_MAX_VER_DIST", meaning="m: fence ceiling above home (0: off)"),
    Alias("LOIT_SPEED", "MPC_VEL_MANUAL", 100.0, meaning="cm/s: loiter speed at full stick"),
    Alias("ANGLE_MAX", "MPC_MAN_TILT_MAX", 100.0, meaning="cdeg: tilt at full stick"),
    Alias("PILOT_Y_RATE", "MPC_MAN_Y_MAX", meaning="deg/s: yaw rate at full stick"),
    Alias("PILOT_SPEED_UP", "MPC_Z_VEL_MAX_UP", 100.0, meaning="cm/s: climb at full throttle"),
    Alias("PILOT_SPEED_DN", "MPC_Z_VEL_MAX_DN", 100.0, meaning="cm/s: descent at zero throttle"),
    Alias("FS_THR_ENABLE", "NAV_RCL_ACT", integer=True, values={0: 0, 2: 1, 3: 3},
          meaning="stick loss: 0 none, 1 RTL, 3 land (NAV_RCL_ACT 0, 2, 3)"),
    Alias("FS_GCS_ENABLE", "NAV_DLL_ACT", integer=True, values={0: 0, 2: 1, 3: 5},
          meaning="ground-link loss: 0 none, 1 RTL, 5 land (NAV_DLL_ACT 0, 2, 3)"),
    Alias("BATT_CAPACITY", "BAT1_CAPACITY", meaning="mAh: battery capacity"),
    Alias("MOT_THST_HOVER", "MPC_THR_HOVER", meaning="hover thrust, fraction of full scale"),
    Alias("FENCE_TYPE", "GF_TYPE", integer=True, meaning="1 ceiling, 2 circle about home, 4 the fence plan"),
    Alias("FENCE_ACTION", "GF_ACTION", integer=True, values=_FENCE_ACTION,
          meaning="0 report, 1 RTL, 2 land, 4 brake (GF_ACTION 1, 3, 5, 2)"),
)
ALIAS_BY_NAME = {a.name: a for a in ALIASES}
