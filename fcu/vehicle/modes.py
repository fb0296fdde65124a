"""Flight modes, and how each MAVLink dialect numbers them.

Inside there is one set of modes (:class:`Mode`); the PX4 and ArduPilot flavors only
differ in how ``custom_mode`` encodes them:

* PX4: main mode in bits 16-23, sub mode in bits 24-31 of ``custom_mode``
  (main: MANUAL 1, ALTCTL 2, POSCTL 3, AUTO 4, ACRO 5, OFFBOARD 6, STABILIZED 7;
  AUTO sub modes: READY 1, TAKEOFF 2, LOITER 3, MISSION 4, RTL 5, LAND 6).
* ArduPilot (ArduCopter): ``custom_mode`` is the mode number (STABILIZE 0, ALT_HOLD 2,
  AUTO 3, GUIDED 4, LOITER 5, RTL 6, CIRCLE 7, LAND 9, POSHOLD 16, GUIDED_NOGPS 20,
  FOLLOW 23). GUIDED_NOGPS is ArduPilot's alone: the PX4 flavor does not enter it.
"""

from __future__ import annotations

import enum


class Mode(enum.Enum):
    HOLD = "hold"  # PX4 AUTO.LOITER, ArduPilot LOITER
    TAKEOFF = "takeoff"  # PX4 AUTO.TAKEOFF (ArduPilot: GUIDED while taking off)
    LAND = "land"  # PX4 AUTO.LAND, ArduPilot LAND
    RTL = "rtl"  # PX4 AUTO.RTL, ArduPilot RTL
    OFFBOARD = "offboard"  # PX4 OFFBOARD, ArduPilot GUIDED
    POSITION = "position"  # PX4 POSCTL, ArduPilot POSHOLD: holds position without sticks
    MISSION = "mission"  # PX4 AUTO.MISSION, ArduPilot AUTO: flies the uploaded mission
    ORBIT = "orbit"  # PX4 POSCTL.ORBIT (MAV_CMD_DO_ORBIT), ArduPilot CIRCLE
    ALTITUDE = "altitude"  # PX4 ALTCTL, ArduPilot ALT_HOLD: sticks tilt, the throttle climbs
    STABILIZED = "stabilized"  # PX4 STABILIZED, ArduPilot STABILIZE: sticks tilt, the throttle is thrust
    FOLLOW = "follow"  # PX4 AUTO.FOLLOW_TARGET, ArduPilot FOLLOW: follow-me (FOLLOW_TARGET)
    GUIDED_NOGPS = "guided_nogps"  # ArduPilot GUIDED_NOGPS: attitude targets only, no position needed


#: the modes flown by sticks (fcu.vehicle.sticks)
MANUAL_MODES = frozenset({Mode.POSITION, Mode.ALTITUDE, Mode.STABILIZED})


class Flavor(enum.Enum):
    PX4 = "px4"
    ARDUPILOT = "ardupilot"


PX4_MAIN = {"MANUAL": 1, "ALTCTL": 2, "POSCTL": 3, "AUTO": 4, "ACRO": 5, "OFFBOARD": 6, "STABILIZED": 7}
PX4_AUTO_SUB = {"READY": 1, "TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5, "LAND": 6, "FOLLOW_TARGET": 8}
PX4_POSCTL_SUB = {"POSCTL": 0, "ORBIT": 1}

_PX4_OF_MODE = {
    Mode.HOLD: (PX4_MAIN["AUTO"], PX4_AUTO_SUB["LOITER"]),
    Mode.TAKEOFF: (PX4_MAIN["AUTO"], PX4_AUTO_SUB["TAKEOFF"]),
    Mode.LAND: (PX4_MAIN["AUTO"], PX4_AUTO_SUB["LAND"]),
    Mode.RTL: (PX4_MAIN["AUTO"], PX4_AUTO_SUB["RTL"]),
    Mode.OFFBOARD: (PX4_MAIN["OFFBOARD"], 0),
    Mode.POSITION: (PX4_MAIN["POSCTL"], 0),
    Mode.MISSION: (PX4_MAIN["AUTO"], PX4_AUTO_SUB["MISSION"]),
    Mode.ORBIT: (PX4_MAIN["POSCTL"], PX4_POSCTL_SUB["ORBIT"]),
    Mode.ALTITUDE: (PX4_MAIN["ALTCTL"], 0),
    Mode.STABILIZED: (PX4_MAIN["STABILIZED"], 0),
    Mode.FOLLOW: (PX4_MAIN["AUTO"], PX4_AUTO_SUB["FOLLOW_TARGET"]),
}
_MODE_OF_PX4 = {v: k for k, v in _PX4_OF_MODE.items()}

ARDUPILOT_NUMBERS = {"STABILIZE": 0, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "CIRCLE": 7,
                     "LAND": 9, "POSHOLD": 16, "GUIDED_NOGPS": 20, "FOLLOW": 23}
_AP_OF_MODE = {
    Mode.HOLD: ARDUPILOT_NUMBERS["LOITER"],
    Mode.TAKEOFF: ARDUPILOT_NUMBERS["GUIDED"],
    Mode.LAND: ARDUPILOT_NUMBERS["LAND"],
    Mode.RTL: ARDUPILOT_NUMBERS["RTL"],
    Mode.OFFBOARD: ARDUPILOT_NUMBERS["GUIDED"],
    Mode.POSITION: ARDUPILOT_NUMBERS["POSHOLD"],
    Mode.MISSION: ARDUPILOT_NUMBERS["AUTO"],
    Mode.ORBIT: ARDUPILOT_NUMBERS["CIRCLE"],
    Mode.ALTITUDE: ARDUPILOT_NUMBERS["ALT_HOLD"],
    Mode.STABILIZED: ARDUPILOT_NUMBERS["STABILIZE"],
    Mode.FOLLOW: ARDUPILOT_NUMBERS["FOLLOW"],
    Mode.GUIDED_NOGPS: ARDUPILOT_NUMBERS["GUIDED_NOGPS"],
}
_MODE_OF_AP = {
    ARDUPILOT_NUMBERS["LOITER"]: Mode.HOLD,
    ARDUPILOT_NUMBERS["LAND"]: Mode.LAND,
    ARDUPILOT_NUMBERS["RTL"]: Mode.RTL,
    ARDUPILOT_NUMBERS["GUIDED"]: Mode.OFFBOARD,
    ARDUPILOT_NUMBERS["POSHOLD"]: Mode.POSITION,
    ARDUPILOT_NUMBERS["AUTO"]: Mode.MISSION,
    ARDUPILOT_NUMBERS["ALT_HOLD"]: Mode.ALTITUDE,
    ARDUPILOT_NUMBERS["STABILIZE"]: Mode.STABILIZED,
    ARDUPILOT_NUMBERS["FOLLOW"]: Mode.FOLLOW,
    ARDUPILOT_NUMBERS["GUIDED_NOGPS"]: Mode.GUIDED_NOGPS,
}


def custom_mode(flavor: Flavor, mode: Mode) -> int:
    """HEARTBEAT.custom_mode for ``mode``."""
    if flavor is Flavor.PX4:
        main, sub = _PX4_OF_MODE[mode]
        return (main << 16) | (sub << 24)
    return _AP_OF_MODE[mode]


def px4_mode(main: int, sub: int) -> Mode | None:
    """The mode of a PX4 main/sub pair, None when this emulator does not fly it."""
    if main == PX4_MAIN["AUTO"] and sub == 0:
        sub = PX4_AUTO_SUB["LOITER"]
    if main != PX4_MAIN["AUTO"] and not (main == PX4_MAIN["POSCTL"] and sub == PX4_POSCTL_SUB["ORBIT"]):
        sub = 0
    return _MODE_OF_PX4.get((main, sub))


def mode_from_custom(flavor: Flavor, value: int) -> Mode | None:
    """The mode a SET_MODE / DO_SET_MODE custom mode asks for, None when unsupported."""
    if not 0 <= value < 2**32:
        return None
    if flavor is Flavor.PX4:
        return px4_mode((value >> 16) & 0xFF, (value >> 24) & 0xFF)
    return _MODE_OF_AP.get(value)


def mode_name(flavor: Flavor, mode: Mode) -> str:
    if flavor is Flavor.PX4:
        main, sub = _PX4_OF_MODE[mode]
        if main == PX4_MAIN["AUTO"]:
            return "AUTO." + next(k for k, v in PX4_AUTO_SUB.items() if v == sub)
        return next(k for k, v in PX4_MAIN.items() if v == main)
    return next(k for k, v in ARDUPILOT_NUMBERS.items() if v == _AP_OF_MODE[mode])
