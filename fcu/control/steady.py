"""Two commander slots in one compiled call, when the commander's update between them would
find nothing to do.

In steady offboard flight (an offboard setpoint of positions flown as it came; nothing
injected, no fence, no speed limit, no calibration, no failsafe under way: see
``Commander.steady_limits``) the commander's update at the end of a slot does nothing but take the
vehicle's new state, unless one of its checks of that state fires: the offboard setpoints
late (COM_OF_LOSS_T, GUID_TIMEOUT), the failure detector's tilt (FD_FAIL_R, FD_FAIL_P), a
new battery level (BAT_LOW_THR, BAT_CRIT_THR, BAT_EMERGEN_THR), the ground link lost
(COM_DL_LOSS_T with NAV_DLL_ACT set), the ground near (a landing, a crash), the controller's
own failsafe. Those checks are written here once (``@jitable``): the commander makes them in
Python at every full update, and :func:`fcu.control.closed_loop.fly_two_slots` makes them
compiled at the end of the first of two slots, from the limits the commander's update left
(the layout :class:`STEADY`). When they are all quiet it flies the second slot in the same call; when
one fires it stops there, and the commander's full update takes over at that slot as it
always does. No Python runs inside the call, so nothing else the update reads can change
there. The server asks for two slots only when nothing of its own falls due between them.
"""

from __future__ import annotations

import enum
import math

from sim.battery import state_of_charge
from sim.jit import jitable
from sim.state import N_R, N_X, X

from .controller import CS

#: degrees per radian, as ``math.degrees`` multiplies by it
_RAD_TO_DEG = 180.0 / math.pi


class STEADY(enum.IntEnum):
    """The limits of steady flight the commander's last full update leaves (the flight stays
    steady while the vehicle's state keeps within them)."""

    LAST_SETPOINT_S = 0  # the last offboard setpoint's time
    SETPOINTS_LATE_S = 1  # COM_OF_LOSS_T (PX4) or GUID_TIMEOUT (ArduPilot)
    FD_ROLL_DEG = 2  # FD_FAIL_R, FD_FAIL_P (0: not looked at)
    FD_PITCH_DEG = 3
    BAT_EMERGENCY = 4  # BAT_EMERGEN_THR, BAT_CRIT_THR, BAT_LOW_THR
    BAT_CRITICAL = 5
    BAT_LOW = 6
    BAT_LEVEL = 7  # the battery level already taken (0..3)
    GROUND_LINK_WATCHED = 8  # 1: armed, a ground heartbeat heard, NAV_DLL_ACT set, not yet lost
    GROUND_LAST_S = 9  # the last ground station heartbeat
    GROUND_LINK_LATE_S = 10  # COM_DL_LOSS_T
    GROUND_Z_M = 11  # the ground's height (the ground "near" 0.2 m above it)


N_STEADY = len(STEADY)
#: the mid-call snapshot :func:`fly_two_slots` leaves: the state and reference at the end of
#: the first slot, then the controller's on-ground and armed flags and the battery's charge
MID_X, MID_REF = 0, N_X
MID_ON_GROUND, MID_ARMED, MID_CHARGE = N_X + N_R, N_X + N_R + 1, N_X + N_R + 2
N_MID = N_X + N_R + 3
_CS_ON_GROUND, _CS_ARMED, _CS_FAILSAFE = int(CS.ON_GROUND), int(CS.ARMED), int(CS.FAILSAFE)


@jitable
def late(now_s: float, last_s: float, limit_s: float) -> bool:
    """More than ``limit_s`` since ``last_s`` by ``now_s``."""
    return now_s - last_s > limit_s


@jitable
def tilted(roll_rad: float, pitch_rad: float, fd_roll_deg: float, fd_pitch_deg: float) -> bool:
    """The failure detector's test: roll past FD_FAIL_R or pitch past FD_FAIL_P (degrees; 0:
    not looked at)."""
    roll = abs(roll_rad * _RAD_TO_DEG)
    pitch = abs(pitch_rad * _RAD_TO_DEG)
    return (fd_roll_deg > 0 and roll > fd_roll_deg) or (fd_pitch_deg > 0 and pitch > fd_pitch_deg)


@jitable
def battery_level(remaining: float, emergency: float, critical: float, low: float) -> int:
    """PX4's battery level of the charge reported: 0 fine, 1 low, 2 critical, 3 emergency."""
    return 3 if remaining < emergency else 2 if remaining < critical else 1 if remaining < low else 0


@jitable
def quiet(x, cs, bat, steady, t_s: float) -> bool:
    """Whether the commander's update at ``t_s`` to this state would find nothing to do."""
    if cs[_CS_ARMED] == 0.0 or cs[_CS_ON_GROUND] != 0.0 or cs[_CS_FAILSAFE] != 0.0:
        return False
    if x[X.PZ] <= steady[STEADY.GROUND_Z_M] + 0.2:  # (the commander's "near the ground")
        return False
    if late(t_s, steady[STEADY.LAST_SETPOINT_S], steady[STEADY.SETPOINTS_LATE_S]):
        return False
    if tilted(x[X.PHI], x[X.THETA], steady[STEADY.FD_ROLL_DEG], steady[STEADY.FD_PITCH_DEG]):
        return False
    level = battery_level(state_of_charge(bat), steady[STEADY.BAT_EMERGENCY], steady[STEADY.BAT_CRITICAL],
                          steady[STEADY.BAT_LOW])
    if level > steady[STEADY.BAT_LEVEL]:
        return False
    return not (steady[STEADY.GROUND_LINK_WATCHED] != 0.0
                and late(t_s, steady[STEADY.GROUND_LAST_S], steady[STEADY.GROUND_LINK_LATE_S]))


__all__ = ["MID_ARMED", "MID_CHARGE", "MID_ON_GROUND", "MID_REF", "MID_X", "N_MID", "N_STEADY", "STEADY",
           "battery_level", "late", "quiet", "tilted"]
