"""The vehicle's plans: the mission, the geofence and the rally points, as a ground station
uploads them, and the checks an upload must pass before it replaces the plan in force.

A plan is a tuple of :class:`PlanItem`, each the fields of a MAVLink MISSION_ITEM_INT
(the MAVLink edge converts messages to and from it; nothing here knows pymavlink). The
command and frame numbers are MAVLink's (MAV_CMD, MAV_FRAME: :class:`Cmd`, :class:`Frame`),
because a mission item is defined by them; a test holds them equal to pymavlink's.

:meth:`Plans.replace` is atomic: a plan is checked whole (:func:`check_plan`) and either
replaces the old one entirely or leaves it in force; nobody ever sees half a plan. Each
kind keeps an opaque id (PX4's ``mission_id``, ``fence_id``, ``rally_points_id``: a CRC-32 of
the plan's items, so the same plan uploaded twice keeps its id and a ground station can
tell whether its copy is current) and a revision counter the navigator watches.

Flavors: each accepts what its autopilot accepts (PX4 v1.15's multicopter mission items,
ArduCopter 4.5's) and refuses the rest with UNSUPPORTED; camera, gimbal, gripper and
servo items that planners put in survey plans are accepted (the navigator passes them on
as events). In the ArduPilot flavor item 0 of a mission is home, as ArduPilot keeps it: it
is stored but not flown, and not counted in MISSION_CURRENT's total.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import struct
import zlib
from collections.abc import Sequence

from .. import frames
from .modes import Flavor


class PlanType(enum.IntEnum):
    """MAV_MISSION_TYPE: which plan a transfer is about."""

    MISSION = 0
    FENCE = 1
    RALLY = 2


class Frame(enum.IntEnum):
    """MAV_FRAME values a plan item may use."""

    GLOBAL = 0
    LOCAL_NED = 1
    MISSION = 2
    GLOBAL_RELATIVE_ALT = 3
    LOCAL_ENU = 4
    GLOBAL_INT = 5
    GLOBAL_RELATIVE_ALT_INT = 6
    LOCAL_OFFSET_NED = 7
    GLOBAL_TERRAIN_ALT = 10
    GLOBAL_TERRAIN_ALT_INT = 11


#: frames whose x, y are latitude and longitude (1e-7 deg in MISSION_ITEM_INT)
GLOBAL_FRAMES = frozenset({Frame.GLOBAL, Frame.GLOBAL_INT, Frame.GLOBAL_RELATIVE_ALT, Frame.GLOBAL_RELATIVE_ALT_INT,
                           Frame.GLOBAL_TERRAIN_ALT, Frame.GLOBAL_TERRAIN_ALT_INT})
RELATIVE_FRAMES = frozenset({Frame.GLOBAL_RELATIVE_ALT, Frame.GLOBAL_RELATIVE_ALT_INT})
TERRAIN_FRAMES = frozenset({Frame.GLOBAL_TERRAIN_ALT, Frame.GLOBAL_TERRAIN_ALT_INT})


def height_m(alt_m: float, frame: int, home_z_m: float, geo: frames.GeoFrame) -> float | None:
    """The inside height (world NWU z, m) of an altitude given in the global MAVLink ``frame``
    (None: not a global frame): AMSL, above home, or above the ground below, which is flat."""
    if frame in RELATIVE_FRAMES:
        return home_z_m + alt_m
    if frame in TERRAIN_FRAMES:
        return geo.ground_z_m + alt_m
    if frame in GLOBAL_FRAMES:
        return geo.z_from_amsl(alt_m)
    return None


class Cmd(enum.IntEnum):
    """MAV_CMD values of plan items (and the mission commands of COMMAND_LONG)."""

    NAV_WAYPOINT = 16
    NAV_LOITER_UNLIM = 17
    NAV_LOITER_TURNS = 18
    NAV_LOITER_TIME = 19
    NAV_RETURN_TO_LAUNCH = 20
    NAV_LAND = 21
    NAV_TAKEOFF = 22
    NAV_LOITER_TO_ALT = 31
    DO_ORBIT = 34
    NAV_SPLINE_WAYPOINT = 82
    NAV_GUIDED_ENABLE = 92
    NAV_DELAY = 93
    NAV_PAYLOAD_PLACE = 94
    CONDITION_DELAY = 112
    CONDITION_CHANGE_ALT = 113
    CONDITION_DISTANCE = 114
    CONDITION_YAW = 115
    DO_SET_MODE = 176
    DO_JUMP = 177
    DO_CHANGE_SPEED = 178
    DO_SET_HOME = 179
    DO_SET_RELAY = 181
    DO_REPEAT_RELAY = 182
    DO_SET_SERVO = 183
    DO_REPEAT_SERVO = 184
    DO_CHANGE_ALTITUDE = 186
    DO_SET_ACTUATOR = 187
    DO_LAND_START = 189
    DO_REPOSITION = 192
    DO_PAUSE_CONTINUE = 193
    DO_SET_ROI_LOCATION = 195
    DO_SET_ROI_WPNEXT_OFFSET = 196
    DO_SET_ROI_NONE = 197
    DO_CONTROL_VIDEO = 200
    DO_SET_ROI = 201
    DO_DIGICAM_CONFIGURE = 202
    DO_DIGICAM_CONTROL = 203
    DO_MOUNT_CONFIGURE = 204
    DO_MOUNT_CONTROL = 205
    DO_SET_CAM_TRIGG_DIST = 206
    DO_FENCE_ENABLE = 207
    DO_PARACHUTE = 208
    DO_GRIPPER = 211
    DO_AUTOTUNE_ENABLE = 212
    DO_SET_CAM_TRIGG_INTERVAL = 214
    DO_GUIDED_LIMITS = 222
    DO_SET_MISSION_CURRENT = 224
    MISSION_START = 300
    SET_CAMERA_MODE = 530
    SET_CAMERA_ZOOM = 531
    SET_CAMERA_FOCUS = 532
    DO_GIMBAL_MANAGER_PITCHYAW = 1000
    DO_GIMBAL_MANAGER_CONFIGURE = 1001
    IMAGE_START_CAPTURE = 2000
    IMAGE_STOP_CAPTURE = 2001
    DO_TRIGGER_CONTROL = 2003
    VIDEO_START_CAPTURE = 2500
    VIDEO_STOP_CAPTURE = 2501
    NAV_FENCE_RETURN_POINT = 5000
    NAV_FENCE_POLYGON_VERTEX_INCLUSION = 5001
    NAV_FENCE_POLYGON_VERTEX_EXCLUSION = 5002
    NAV_FENCE_CIRCLE_INCLUSION = 5003
    NAV_FENCE_CIRCLE_EXCLUSION = 5004
    NAV_RALLY_POINT = 5100
    DO_WINCH = 42600


#: commands that fly to (or at) a position: x, y, z must be a place (global frames only)
POSITION_COMMANDS = frozenset({
    Cmd.NAV_WAYPOINT, Cmd.NAV_LOITER_UNLIM, Cmd.NAV_LOITER_TURNS, Cmd.NAV_LOITER_TIME, Cmd.NAV_LAND,
    Cmd.NAV_TAKEOFF, Cmd.NAV_LOITER_TO_ALT, Cmd.NAV_SPLINE_WAYPOINT, Cmd.NAV_PAYLOAD_PLACE,
    Cmd.DO_SET_ROI_LOCATION, Cmd.DO_SET_HOME, Cmd.NAV_FENCE_RETURN_POINT, Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    Cmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION, Cmd.NAV_FENCE_CIRCLE_INCLUSION, Cmd.NAV_FENCE_CIRCLE_EXCLUSION,
    Cmd.NAV_RALLY_POINT,
})
#: payload items a planner puts in a plan (camera, gimbal, gripper, servos): accepted and passed on as events
PAYLOAD_COMMANDS = frozenset({
    Cmd.DO_SET_SERVO, Cmd.DO_REPEAT_SERVO, Cmd.DO_SET_RELAY, Cmd.DO_REPEAT_RELAY, Cmd.DO_SET_ACTUATOR,
    Cmd.DO_CONTROL_VIDEO, Cmd.DO_DIGICAM_CONFIGURE, Cmd.DO_DIGICAM_CONTROL, Cmd.DO_MOUNT_CONFIGURE,
    Cmd.DO_MOUNT_CONTROL, Cmd.DO_SET_CAM_TRIGG_DIST, Cmd.DO_SET_CAM_TRIGG_INTERVAL, Cmd.DO_GRIPPER, Cmd.DO_WINCH,
    Cmd.SET_CAMERA_MODE, Cmd.SET_CAMERA_ZOOM, Cmd.SET_CAMERA_FOCUS, Cmd.DO_GIMBAL_MANAGER_PITCHYAW,
    Cmd.DO_GIMBAL_MANAGER_CONFIGURE, Cmd.IMAGE_START_CAPTURE, Cmd.IMAGE_STOP_CAPTURE, Cmd.DO_TRIGGER_CONTROL,
    Cmd.VIDEO_START_CAPTURE, Cmd.VIDEO_STOP_CAPTURE,
})
_SHARED_MISSION = frozenset({
    Cmd.NAV_WAYPOINT, Cmd.NAV_LOITER_UNLIM, Cmd.NAV_LOITER_TIME, Cmd.NAV_RETURN_TO_LAUNCH, Cmd.NAV_LAND,
    Cmd.NAV_TAKEOFF, Cmd.NAV_DELAY, Cmd.CONDITION_DELAY, Cmd.DO_JUMP, Cmd.DO_CHANGE_SPEED, Cmd.DO_SET_HOME,
    Cmd.DO_LAND_START, Cmd.DO_SET_ROI_LOCATION, Cmd.DO_SET_ROI_NONE, Cmd.DO_SET_ROI,
})
#: the mission items each flavor takes (PX4 v1.15 multicopter; ArduCopter 4.5)
MISSION_COMMANDS = {
    Flavor.PX4: _SHARED_MISSION | PAYLOAD_COMMANDS | {Cmd.NAV_LOITER_TO_ALT, Cmd.DO_SET_ROI_WPNEXT_OFFSET,
                                                      Cmd.DO_CHANGE_ALTITUDE},
    Flavor.ARDUPILOT: _SHARED_MISSION | PAYLOAD_COMMANDS | {
        Cmd.NAV_LOITER_TURNS, Cmd.NAV_SPLINE_WAYPOINT, Cmd.NAV_GUIDED_ENABLE, Cmd.NAV_PAYLOAD_PLACE,
        Cmd.CONDITION_DISTANCE, Cmd.CONDITION_YAW, Cmd.DO_PARACHUTE, Cmd.DO_GUIDED_LIMITS, Cmd.DO_FENCE_ENABLE,
        Cmd.DO_AUTOTUNE_ENABLE},
}
FENCE_VERTEX_COMMANDS = frozenset({Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION, Cmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION})
FENCE_COMMANDS = FENCE_VERTEX_COMMANDS | {Cmd.NAV_FENCE_CIRCLE_INCLUSION, Cmd.NAV_FENCE_CIRCLE_EXCLUSION,
                                          Cmd.NAV_FENCE_RETURN_POINT}
RALLY_COMMANDS = frozenset({Cmd.NAV_RALLY_POINT})

#: how many items each plan may hold (PX4 keeps 2000 mission items in its dataman; fences
#: and rally points get less room, as there)
CAPACITY = {PlanType.MISSION: 2000, PlanType.FENCE: 256, PlanType.RALLY: 32}


@dataclasses.dataclass(frozen=True)
class PlanItem:
    """One item of a plan: the fields of MISSION_ITEM_INT. ``x``, ``y``: latitude and
    longitude in 1e-7 deg in global frames; ``z``: altitude (m) in the frame's sense."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float

    @property
    def lat_deg(self) -> float:
        return self.x * 1e-7

    @property
    def lon_deg(self) -> float:
        return self.y * 1e-7

    @property
    def params(self) -> tuple[float, float, float, float]:
        return (self.param1, self.param2, self.param3, self.param4)

    def packed(self) -> bytes:
        """The item's bytes (NaN-stable), for the plan's opaque id."""
        return struct.pack("<HHHBB4fiif", self.seq, self.frame, self.command, self.current, self.autocontinue,
                           *self.params, self.x, self.y, self.z)


class Problem(enum.Enum):
    """Why a plan is refused: the MAV_MISSION_RESULT the edge answers with."""

    ERROR = "error"
    UNSUPPORTED_FRAME = "unsupported frame"
    UNSUPPORTED = "unsupported command"
    NO_SPACE = "no space"
    INVALID = "invalid"
    INVALID_PARAM1 = "invalid param1"
    INVALID_PARAM2 = "invalid param2"
    INVALID_PARAM3 = "invalid param3"
    INVALID_PARAM4 = "invalid param4"
    INVALID_PARAM5_X = "invalid x (latitude)"
    INVALID_PARAM6_Y = "invalid y (longitude)"
    INVALID_PARAM7 = "invalid z (altitude)"
    INVALID_SEQUENCE = "invalid sequence"
    DENIED = "denied"
    OPERATION_CANCELLED = "cancelled"


@dataclasses.dataclass(frozen=True)
class PlanError:
    """A refusal: what is wrong (:class:`Problem`), with which item (None: the plan as a
    whole), and the sentence a pilot reads."""

    problem: Problem
    seq: int | None
    reason: str


def _name(command: int) -> str:
    try:
        return Cmd(command).name
    except ValueError:
        return f"command {command}"


def _item_error(kind: PlanType, item: PlanItem, problem: Problem, why: str) -> PlanError:
    return PlanError(problem, item.seq, f"{kind.name.lower()} item {item.seq} ({_name(item.command)}): {why}")


def allowed_commands(kind: PlanType, flavor: Flavor) -> frozenset[int]:
    if kind is PlanType.FENCE:
        return FENCE_COMMANDS
    if kind is PlanType.RALLY:
        return RALLY_COMMANDS
    return frozenset(MISSION_COMMANDS[flavor])


def check_item(kind: PlanType, item: PlanItem, flavor: Flavor, count: int) -> PlanError | None:
    """What is wrong with one item of a plan of ``count`` items (None: nothing)."""
    home_item = flavor is Flavor.ARDUPILOT and kind is PlanType.MISSION and item.seq == 0
    if not home_item and item.command not in allowed_commands(kind, flavor):
        where = {PlanType.FENCE: "a fence", PlanType.RALLY: "a rally plan"}.get(kind, "a mission")
        return _item_error(kind, item, Problem.UNSUPPORTED, f"not supported in {where} by this vehicle")
    try:
        frame = Frame(item.frame)
    except ValueError:
        return _item_error(kind, item, Problem.UNSUPPORTED_FRAME, f"frame {item.frame} is not supported")
    if item.command in POSITION_COMMANDS or home_item:
        if frame not in GLOBAL_FRAMES:
            return _item_error(kind, item, Problem.UNSUPPORTED_FRAME,
                               f"frame {frame.name} is not supported (a position needs a global frame)")
        if not -900_000_000 <= item.x <= 900_000_000:
            return _item_error(kind, item, Problem.INVALID_PARAM5_X, f"latitude {item.x * 1e-7:g} deg out of range")
        if not -1_800_000_000 <= item.y <= 1_800_000_000:
            return _item_error(kind, item, Problem.INVALID_PARAM6_Y, f"longitude {item.y * 1e-7:g} deg out of range")
        if not math.isfinite(item.z) or abs(item.z) > 100_000.0:
            return _item_error(kind, item, Problem.INVALID_PARAM7, f"altitude {item.z!r} m is not usable")
    elif frame in (Frame.LOCAL_NED, Frame.LOCAL_ENU, Frame.LOCAL_OFFSET_NED):
        return _item_error(kind, item, Problem.UNSUPPORTED_FRAME, f"frame {frame.name} is not supported")
    p1, p2 = item.param1, item.param2
    command = item.command
    if command == Cmd.DO_JUMP:
        first = 1 if flavor is Flavor.ARDUPILOT else 0
        if not (math.isfinite(p1) and p1 == int(p1) and first <= p1 < count and int(p1) != item.seq):
            return _item_error(kind, item, Problem.INVALID_PARAM1,
                               f"jump target {p1:g} is not another item of the mission (0-{count - 1})")
        if not (math.isfinite(p2) and p2 == int(p2) and p2 >= -1):
            return _item_error(kind, item, Problem.INVALID_PARAM2, f"repeat count {p2:g} (give >= 0, or -1: forever)")
    elif command in (Cmd.NAV_LOITER_TIME, Cmd.NAV_DELAY, Cmd.CONDITION_DELAY):
        if not math.isfinite(p1) or (p1 < 0 and not (command == Cmd.NAV_DELAY and p1 == -1)):
            return _item_error(kind, item, Problem.INVALID_PARAM1, f"time {p1:g} s must be >= 0")
    elif command == Cmd.NAV_LOITER_TURNS:
        if not (math.isfinite(p1) and p1 > 0):
            return _item_error(kind, item, Problem.INVALID_PARAM1, f"turns {p1:g} must be > 0")
    elif command == Cmd.DO_CHANGE_SPEED:
        if not math.isfinite(p2) or p2 < -2.0 or p2 > 100.0:
            return _item_error(kind, item, Problem.INVALID_PARAM2,
                               f"speed {p2:g} m/s (give 0-100, or -1: no change, -2: the default)")
    elif command in (Cmd.NAV_FENCE_CIRCLE_INCLUSION, Cmd.NAV_FENCE_CIRCLE_EXCLUSION):
        # (a radius of 0 is taken, as PX4 takes it: MAVSDK-Python's geofence example sends one)
        if not (math.isfinite(p1) and p1 >= 0):
            return _item_error(kind, item, Problem.INVALID_PARAM1, f"circle radius {p1:g} m must be >= 0")
    elif command in FENCE_VERTEX_COMMANDS:
        if not (math.isfinite(p1) and p1 == int(p1) and p1 >= 3):
            return _item_error(kind, item, Problem.INVALID_PARAM1,
                               f"a polygon needs at least 3 vertices, this one declares {p1:g}")
    return None


def _check_polygons(items: Sequence[PlanItem]) -> PlanError | None:
    """Fence vertices come in runs of the declared length, of one kind."""
    i = 0
    while i < len(items):
        item = items[i]
        if item.command not in FENCE_VERTEX_COMMANDS:
            i += 1
            continue
        n = int(item.param1)
        run = items[i : i + n]
        if len(run) < n or any(v.command != item.command or int(v.param1) != n for v in run):
            return PlanError(Problem.INVALID, item.seq,
                             f"fence item {item.seq}: the polygon declares {n} vertices but the next "
                             f"{len(run)} items are not all its vertices")
        i += n
    return None


def check_plan(kind: PlanType, items: Sequence[PlanItem], flavor: Flavor) -> PlanError | None:
    """What keeps ``items`` from being the new plan of ``kind`` (None: it may be)."""
    if len(items) > CAPACITY[kind]:
        return PlanError(Problem.NO_SPACE, None,
                         f"{kind.name.lower()} of {len(items)} items: this vehicle holds at most {CAPACITY[kind]}")
    for i, item in enumerate(items):
        if item.seq != i:
            return PlanError(Problem.INVALID_SEQUENCE, item.seq, f"item {item.seq} where item {i} was expected")
        error = check_item(kind, item, flavor, len(items))
        if error is not None:
            return error
    return _check_polygons(items) if kind is PlanType.FENCE else None


def opaque_id(items: Sequence[PlanItem]) -> int:
    """A plan's id: a CRC-32 of its items (0 for an empty plan)."""
    if not items:
        return 0
    return zlib.crc32(b"".join(item.packed() for item in items)) or 1


class Plans:
    """The three plans in force. Replaced whole or not at all."""

    def __init__(self, flavor: Flavor = Flavor.PX4) -> None:
        self.flavor = flavor
        self._items: dict[PlanType, tuple[PlanItem, ...]] = {kind: () for kind in PlanType}
        self._ids: dict[PlanType, int] = {kind: 0 for kind in PlanType}
        #: counts every change of each plan (the navigator restarts its mission on a new one)
        self.revision: dict[PlanType, int] = {kind: 0 for kind in PlanType}

    def items(self, kind: PlanType) -> tuple[PlanItem, ...]:
        return self._items[kind]

    def opaque_id(self, kind: PlanType) -> int:
        """The id a PX4-flavored vehicle sends for the plan (0 in the ArduPilot flavor, as ArduPilot)."""
        return self._ids[kind] if self.flavor is Flavor.PX4 else 0

    def replace(self, kind: PlanType, items: Sequence[PlanItem]) -> PlanError | None:
        """Make ``items`` the plan of ``kind`` if it passes :func:`check_plan`; else keep the
        old one and say why."""
        error = check_plan(kind, items, self.flavor)
        if error is not None:
            return error
        self._items[kind] = tuple(items)
        self._ids[kind] = opaque_id(items)
        self.revision[kind] += 1
        return None

    def clear(self, kind: PlanType) -> None:
        self._items[kind] = ()
        self._ids[kind] = 0
        self.revision[kind] += 1
