"""The navigator: flies the uploaded mission, item by item, as PX4's AUTO.MISSION (and
ArduCopter's AUTO) do. Plain Python on simulated time; the commander asks it for the
target to fly whenever the vehicle is in :attr:`Mode.MISSION`.

How a mission is flown:

1. Position items (takeoff, waypoint, loiter, land) become a position target; between
   them the reference is the shaper's jerk-limited profile under the MPC_* limits (the
   cruise speed lowered by DO_CHANGE_SPEED). An item is *reached* when the vehicle is
   within its acceptance radius horizontally (the item's param2, else ``NAV_ACC_RAD``) and
   within ``NAV_MC_ALT_RAD`` vertically; then it holds for the item's time (waypoint
   param1, loiter time param1) at the item's point, and the next item is flown.
   **Cornering rule:** with autocontinue, the target switches to the next waypoint the
   moment the acceptance circle is entered; the shaper then turns the velocity from its
   current value towards the new target under the acceleration and jerk limits, so the
   corner is cut inside the circle's reach and the overshoot past the leg is the braking
   of the old leg's speed (bounded in tests/test_navigator.py). Without autocontinue the
   vehicle stays at the reached item until MISSION_SET_CURRENT moves it on.
2. Commands without a position (DO_*, CONDITION_*, NAV_DELAY) are done on the spot, in
   order: DO_JUMP jumps back with its repeat count (counted per jump item, reset when the
   mission restarts), DO_CHANGE_SPEED sets the cruise speed, DO_SET_HOME moves home,
   DO_SET_ROI_LOCATION / DO_SET_ROI (location mode) turn the nose to a point until
   DO_SET_ROI_NONE, NAV_DELAY and CONDITION_DELAY hold where the vehicle is for their
   time, and payload items (camera, gimbal, gripper, servos) are announced as events.
3. Yaw: a waypoint's param4 (deg, NED heading) when given, else towards the waypoint
   (PX4's MPC_YAW_MODE 0), else towards the region of interest when one is set.
4. On the ground, armed, with a mission whose current item is not a takeoff, the vehicle
   first climbs straight up to ``MIS_TAKEOFF_ALT`` (or the item's height, if higher), as PX4
   inserts a takeoff.
5. After the last item the mission is complete and the vehicle holds at its last
   position, still in MISSION mode; a NAV_RETURN_TO_LAUNCH item hands over to RTL mode and
   NAV_LAND lands (and the landing disarms, as any landing does).

Every item done is reported once (MISSION_ITEM_REACHED at the edge) except a final
NAV_RETURN_TO_LAUNCH, as PX4 does, which is what MAVSDK's "mission finished" counts on.

Frames: latitude and longitude go through the vehicle's :class:`fcu.frames.GeoFrame`; a
relative altitude counts from home, an AMSL one is converted, a terrain altitude counts
from the ground, which is flat. Latitude and longitude both 0 on a takeoff, land or
loiter mean "here" (as QGroundControl and MAVSDK send them).
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Callable

from .. import frames
from ..control.params import ParamSet
from .modes import Flavor
from .orbit import Orbit, YawBehaviour, limited
from .plans import (
    PAYLOAD_COMMANDS,
    POSITION_COMMANDS,
    Cmd,
    PlanItem,
    Plans,
    PlanType,
    height_m,
)
from .spline import Spline, end_tangents

#: the items flown to a position (the rest of POSITION_COMMANDS name a place but are done on the spot)
FLOWN_COMMANDS = frozenset({Cmd.NAV_WAYPOINT, Cmd.NAV_TAKEOFF, Cmd.NAV_LAND, Cmd.NAV_LOITER_UNLIM, Cmd.NAV_LOITER_TIME,
                            Cmd.NAV_LOITER_TURNS, Cmd.NAV_LOITER_TO_ALT, Cmd.NAV_SPLINE_WAYPOINT,
                            Cmd.NAV_PAYLOAD_PLACE})
assert FLOWN_COMMANDS <= POSITION_COMMANDS

#: ArduCopter's CIRCLE_RATE default (deg/s): how fast NAV_LOITER_TURNS goes round
CIRCLE_RATE_DEG_S = 20.0

#: at most this many items without a position are done in one update (a DO_JUMP loop
#: among them with no position item would otherwise never end)
MAX_INSTANT_ITEMS = 200


class MissionState(enum.IntEnum):
    """MAVLink's MISSION_STATE."""

    UNKNOWN = 0
    NO_MISSION = 1
    NOT_STARTED = 2
    ACTIVE = 3
    PAUSED = 4
    COMPLETE = 5


class Handover(enum.Enum):
    """What the navigator asks the commander to do instead of flying a target."""

    RETURN = "return"


@dataclasses.dataclass(frozen=True)
class NavTarget:
    """Where the mission wants the vehicle (world NWU, m; None: free)."""

    position_m: tuple[float | None, float | None, float | None]
    yaw_rad: float | None
    max_speed_xy_m_s: float | None
    max_climb_m_s: float | None = None
    descend_m_s: float | None = None  # landing: descend at this speed, the position's z is None
    #: a moving target's velocity and acceleration (NAV_LOITER_TURNS' circle), the shaper tracks it
    velocity_m_s: tuple[float, float, float] | None = None
    acceleration_m_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)


class Navigator:
    def __init__(self, plans: Plans, say: Callable[[int, str], None]) -> None:
        self.plans = plans
        self.say = say
        self.geo: frames.GeoFrame | None = None
        self.current = 0  # (ArduPilot flavor: home, until the mission starts, as ArduPilot reports it)
        self.state = MissionState.NO_MISSION
        self._revision = plans.revision[PlanType.MISSION]
        self._jumps: dict[int, int] = {}  # DO_JUMP seq -> jumps done
        self._phase = "idle"  # idle, takeoff, goto, hold, land, done
        self._hold_until: float | None = None
        self._hold_point: tuple[float, float, float] | None = None
        self._speed_xy: float | None = None
        self._roi: tuple[float, float, float] | None = None
        self._yaw: float | None = None
        self._reached: list[int] = []
        self._landed = False  # the last item flown was a landing
        self._circle: Orbit | None = None  # NAV_LOITER_TURNS' circle, while it is flown
        self._circle_swept = 0.0
        self._spline: Spline | None = None  # NAV_SPLINE_WAYPOINT's curve, while it is flown
        self._spline_tangent: tuple[float, float, float] | None = None  # the last spline's, flown through
        self._spline_handover: tuple[float, float] | None = None  # ... and its target's speed, acceleration
        self._last_point: tuple[float, float, float] | None = None  # the last position item's point
        #: counts every change of (current, state), so the edge sends MISSION_CURRENT at once
        self.revision = 0
        self._refresh_state()

    # -- what the edge reads ----------------------------------------------------------------
    @property
    def first(self) -> int:
        """The first item flown: 1 in the ArduPilot flavor (item 0 is home), else 0."""
        return 1 if self.plans.flavor is Flavor.ARDUPILOT else 0

    @property
    def items(self) -> tuple[PlanItem, ...]:
        return self.plans.items(PlanType.MISSION)

    @property
    def total(self) -> int:
        """Items a ground station counts (ArduPilot: without home)."""
        return max(0, len(self.items) - self.first)

    @property
    def landing(self) -> bool:
        """Descending on a NAV_LAND item (MAV_LANDED_STATE_LANDING)."""
        return self.state is MissionState.ACTIVE and self._phase == "land"

    @property
    def taking_off(self) -> bool:
        """Climbing on a NAV_TAKEOFF item or the takeoff put before a mission (LANDED_STATE_TAKEOFF)."""
        if self.state is not MissionState.ACTIVE or self.current >= len(self.items):
            return False
        return self._phase == "climb" or self.items[self.current].command == Cmd.NAV_TAKEOFF

    def take_reached(self) -> list[int]:
        out, self._reached = self._reached, []
        return out

    # -- control ------------------------------------------------------------------------------
    def _changed(self) -> None:
        self.revision += 1

    def _refresh_state(self) -> None:
        if len(self.items) <= self.first:
            new = MissionState.NO_MISSION
        elif self.state in (MissionState.NO_MISSION, MissionState.UNKNOWN):
            new = MissionState.NOT_STARTED
        else:
            new = self.state
        if new is not self.state:
            self.state = new
            self._changed()

    def check_plan_change(self) -> bool:
        """A new mission was uploaded (or cleared): start it over. True if it changed."""
        revision = self.plans.revision[PlanType.MISSION]
        if revision == self._revision:
            return False
        self._revision = revision
        active = self.state in (MissionState.ACTIVE, MissionState.PAUSED)
        # PX4 starts a new plan at the item uploaded as current; ArduPilot ignores the flag
        marked = [it.seq for it in self.items if it.current] if self.plans.flavor is Flavor.PX4 else []
        self.current = marked[0] if marked else 0
        self._jumps.clear()
        self._phase = "idle"
        self.state = MissionState.NOT_STARTED if len(self.items) > self.first else MissionState.NO_MISSION
        if active and self.state is MissionState.NOT_STARTED:
            self.state = MissionState.ACTIVE
            self.say(5, f"mission: new plan of {self.total} items, flying it from item {self.current}")
        self._changed()
        return True

    def set_current(self, seq: int, reset_jumps: bool = False) -> str | None:
        """Fly item ``seq`` next (MISSION_SET_CURRENT, DO_SET_MISSION_CURRENT); the reason when refused."""
        self.check_plan_change()
        if not 0 <= seq < len(self.items) or len(self.items) <= self.first:
            return (f"mission: no item {seq} to fly (items {self.first}-{len(self.items) - 1})"
                    if len(self.items) > self.first else "mission: no mission uploaded")
        self.current = seq
        self._phase = "idle"
        self._circle = None
        if reset_jumps:
            self._jumps.clear()
        if self.state is MissionState.COMPLETE:
            self.state = MissionState.NOT_STARTED
        self._changed()
        return None

    def feasibility(self, here_m: tuple[float, float, float], params: ParamSet,
                    fence_violation: Callable[[tuple[float, float, float]], str | None],
                    home_m: tuple[float, float, float],
                    leg_violation: Callable[[tuple[float, float, float], tuple[float, float, float]], str | None]
                    | None = None) -> str | None:
        """Why the mission may not start now (None: it may): PX4's feasibility checks."""
        self.check_plan_change()
        if len(self.items) <= self.first:
            return "mission refused: no mission uploaded"
        if self.geo is None:
            return "mission refused: the vehicle has no global position"
        positions = [(it, self._point(it, here_m, home_m)) for it in self.items[self.first:]
                     if it.command in FLOWN_COMMANDS]
        limit = params["MIS_DIST_1WP"]
        waypoints = [(it, p) for it, p in positions if it.command != Cmd.NAV_TAKEOFF]
        if limit > 0 and waypoints:
            it, p = waypoints[0]
            d = math.hypot(p[0] - here_m[0], p[1] - here_m[1])
            if d > limit:
                return (f"mission refused: its first waypoint (item {it.seq}) is {d:.0f} m away, more than "
                        f"MIS_DIST_1WP {limit:g} m")
        previous: tuple[float, float, float] | None = None
        for it, p in positions:
            point = (p[0], p[1], p[2] if p[2] is not None else home_m[2])
            where = fence_violation(point)
            if where is not None:
                return f"mission refused: item {it.seq} ({Cmd(it.command).name}) is {where}"
            if previous is not None and leg_violation is not None:
                where = leg_violation(previous, point)
                if where is not None:
                    return (f"mission refused: the leg to item {it.seq} ({Cmd(it.command).name}) crosses the "
                            f"geofence: {where}")
            previous = point
        return None

    def start(self) -> None:
        """Entering MISSION mode: fly from the current item (a finished mission from its start)."""
        self.check_plan_change()
        self._landed = False
        if self.state is MissionState.COMPLETE:
            self.current = self.first
            self._jumps.clear()
        if self.current < self.first:  # ArduPilot's item 0 (home) is not flown
            self.current = self.first
        if self.state is not MissionState.ACTIVE:
            self.state = MissionState.ACTIVE
            self._changed()
        self._phase = "idle"

    def set_cruise_speed(self, speed_m_s: float | None) -> None:
        """The mission's horizontal speed from here on (m/s; None: MPC_XY_CRUISE), as a
        DO_CHANGE_SPEED item or command sets it."""
        self._speed_xy = speed_m_s

    def pause(self) -> None:
        """Leaving MISSION mode mid-mission (HOLD, a failsafe): resumed by :meth:`start`."""
        if self.state is MissionState.ACTIVE:
            self.state = MissionState.PAUSED
            self._changed()

    # -- flying ----------------------------------------------------------------------------------
    def _height(self, item: PlanItem, home_m: tuple[float, float, float]) -> float:
        assert self.geo is not None
        z = height_m(item.z, item.frame, home_m[2], self.geo)
        assert z is not None  # (position items are in global frames: checked at upload)
        return z

    def _point(self, item: PlanItem, here_m: tuple[float, float, float],
               home_m: tuple[float, float, float]) -> tuple[float, float, float | None]:
        """The item's position (world NWU); "here" for a takeoff, land or loiter at 0, 0."""
        assert self.geo is not None
        if item.x == 0 and item.y == 0 and item.command in (Cmd.NAV_TAKEOFF, Cmd.NAV_LAND, Cmd.NAV_LOITER_UNLIM,
                                                            Cmd.NAV_LOITER_TIME, Cmd.NAV_LOITER_TURNS):
            x, y = here_m[0], here_m[1]
        else:
            x, y, _ = self.geo.nwu_from_lla(item.lat_deg, item.lon_deg, self.geo.origin_lla[2])
        z = None if item.command == Cmd.NAV_LAND else self._height(item, home_m)
        return (x, y, z)

    def _advance(self, report: bool = True) -> None:
        """The current item is done: report it (MISSION_ITEM_REACHED), go to the next one."""
        if report:
            self._reached.append(self.current)
        self.current += 1
        self._phase = "idle"
        self._hold_until = None
        self._hold_point = None
        self._circle = None
        spline, self._spline = self._spline, None
        through = spline is not None and not spline.stop_at_end
        self._spline_tangent = spline.end_direction() if through else None
        self._spline_handover = (spline.speed_m_s, spline.accel_along_m_s2) if through else None
        self._changed()

    def _instant(self, item: PlanItem, st_position: tuple[float, float, float], now: float,
                 set_home: Callable[[tuple[float, float, float]], None], home_m: tuple[float, float, float]) -> bool:
        """Do an item without a position; False when it takes time (a delay) and is not done yet."""
        command = item.command
        if command == Cmd.DO_JUMP:
            done = self._jumps.get(item.seq, 0)
            repeats = int(item.param2)
            if repeats < 0 or done < repeats:
                self._jumps[item.seq] = done + 1
                self._reached.append(item.seq)
                self.current = int(item.param1)
                self._phase = "idle"
                self._hold_until = None
                self._changed()
                return True
        elif command == Cmd.DO_CHANGE_SPEED:
            if item.param2 > 0:
                self.set_cruise_speed(item.param2)
            elif item.param2 == -2:
                self.set_cruise_speed(None)
        elif command == Cmd.DO_SET_HOME:
            if item.param1 == 1 or self.geo is None:
                set_home(st_position)
            else:
                x, y, _ = self.geo.nwu_from_lla(item.lat_deg, item.lon_deg, self.geo.origin_lla[2])
                set_home((x, y, self._height(item, home_m)))
        elif command == Cmd.DO_SET_ROI_LOCATION or (command == Cmd.DO_SET_ROI and int(item.param1) == 3):
            if self.geo is not None:
                x, y, _ = self.geo.nwu_from_lla(item.lat_deg, item.lon_deg, self.geo.origin_lla[2])
                self._roi = (x, y, self._height(item, home_m))
        elif command == Cmd.DO_SET_ROI_NONE or (command == Cmd.DO_SET_ROI and int(item.param1) == 0):
            self._roi = None
        elif command in (Cmd.NAV_DELAY, Cmd.CONDITION_DELAY):
            if self._hold_until is None:
                self._hold_until = now + max(0.0, item.param1)
                self._hold_point = st_position
            if now < self._hold_until:
                return False
        elif command == Cmd.CONDITION_YAW:  # ArduCopter: param1 the heading (deg), param4 1 = relative
            turn = math.radians(item.param1)
            self._yaw = (self._steady_yaw(0.0) - turn * (1 if item.param3 >= 0 else -1) if item.param4 == 1
                         else frames.yaw_flu_from_ned(turn))
        elif command in PAYLOAD_COMMANDS:
            self.say(6, f"mission: item {item.seq} {Cmd(command).name} "
                     f"({', '.join(f'{p:g}' for p in item.params)}) passed to the payload")
        self._advance()
        return True

    def update(self, now: float, position_m: tuple[float, float, float], yaw_rad: float, on_ground: bool,
               home_m: tuple[float, float, float], params: ParamSet,
               set_home: Callable[[tuple[float, float, float]], None],
               velocity_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> NavTarget | Handover:
        """The target of the current item at ``now`` (the vehicle is armed, in MISSION mode)."""
        self.check_plan_change()
        if self.state is MissionState.COMPLETE:
            return self._complete(position_m, yaw_rad, params)
        if self.state is not MissionState.ACTIVE:
            self.start()
        if self.current < self.first:
            self.current = self.first
            self._changed()
        for _ in range(MAX_INSTANT_ITEMS):
            if self.current >= len(self.items):
                return self._complete(position_m, yaw_rad, params)
            item = self.items[self.current]
            if item.command == Cmd.NAV_RETURN_TO_LAUNCH:
                self._advance(report=False)  # as PX4: no MISSION_ITEM_REACHED for the return
                self._finish()
                return Handover.RETURN
            if item.command in FLOWN_COMMANDS:
                return self._fly(item, now, position_m, velocity_m_s, yaw_rad, on_ground, home_m, params)
            if not self._instant(item, position_m, now, set_home, home_m):
                return NavTarget(self._hold_point or position_m, self._steady_yaw(yaw_rad), self._speed_xy)
        self.say(4, f"mission: more than {MAX_INSTANT_ITEMS} items without a position in a row (a DO_JUMP loop?); "
                 "holding")
        self._finish()
        return NavTarget(position_m, yaw_rad, None)

    def _finish(self) -> None:
        if self.state is not MissionState.COMPLETE:
            self.state = MissionState.COMPLETE
            self._changed()
            self.say(6, "mission: complete")

    def _complete(self, position_m: tuple[float, float, float], yaw_rad: float, params: ParamSet) -> NavTarget:
        """After the last item: hold where the vehicle is; after a landing, stay landed."""
        if self.state is not MissionState.COMPLETE or self._hold_point is None:
            self._finish()
            self._hold_point = self._last_point or position_m  # the last item's point: no flying back
        if self._landed:
            x, y, _ = self._hold_point
            return NavTarget((x, y, None), self._steady_yaw(yaw_rad), None, descend_m_s=params["MPC_LAND_SPEED"])
        return NavTarget(self._hold_point, self._steady_yaw(yaw_rad), None)

    def _steady_yaw(self, yaw_rad: float) -> float:
        """The yaw last flown (the vehicle's, at first): holding, the nose stays where it was."""
        if self._yaw is None:
            self._yaw = yaw_rad
        return self._yaw

    def _fly(self, item: PlanItem, now: float, here: tuple[float, float, float], velocity: tuple[float, float, float],
             yaw_rad: float, on_ground: bool, home_m: tuple[float, float, float], params: ParamSet) -> NavTarget:
        x, y, z = self._point(item, here, home_m)
        if self._phase == "idle":
            self._phase = "climb" if on_ground and item.command != Cmd.NAV_TAKEOFF else "goto"
            self._hold_point = here  # where the item began (a landing keeps this height on its way)
        if self._phase == "climb":  # PX4 inserts a takeoff
            climb_to = max(home_m[2] + params["MIS_TAKEOFF_ALT"], z if z is not None else -math.inf)
            if on_ground or here[2] < climb_to - params["NAV_MC_ALT_RAD"]:
                return NavTarget((here[0], here[1], climb_to), self._steady_yaw(yaw_rad), None,
                                 params["MPC_TKO_SPEED"])
            self._phase = "goto"
        yaw = self._heading(item, here, x, y, yaw_rad)
        if item.command == Cmd.NAV_TAKEOFF:
            target_z = z if z is not None else home_m[2] + params["MIS_TAKEOFF_ALT"]
            if not on_ground and here[2] >= target_z - params["NAV_MC_ALT_RAD"]:
                self._advance()
            return NavTarget((x, y, target_z), yaw, None, params["MPC_TKO_SPEED"])
        if item.command == Cmd.NAV_LAND:
            if self._phase == "goto":
                if math.hypot(x - here[0], y - here[1]) > self._acceptance(item, params):
                    start_z = self._hold_point[2] if self._hold_point is not None else here[2]
                    return NavTarget((x, y, start_z), yaw, self._speed_xy)
                self._phase = "land"
            if on_ground:
                self._advance()
                self._landed = True
                self._hold_point = (x, y, here[2])
            return NavTarget((x, y, None), yaw, None, descend_m_s=params["MPC_LAND_SPEED"])
        assert z is not None
        target = (x, y, z)
        if item.command == Cmd.NAV_SPLINE_WAYPOINT and self._phase == "goto":
            curve = self._curve(item, now, here, velocity, home_m, params, target)
            if not curve.done:
                point, feed_velocity, feed_acceleration = curve.target(now)
                yaw = self._along(here, feed_velocity, yaw_rad)
                if curve.done and not curve.stop_at_end:  # flown through: the next item takes over
                    self._last_point = target
                    self._advance()
                return NavTarget(point, yaw, None, velocity_m_s=feed_velocity, acceleration_m_s2=feed_acceleration)
        self._last_point = target
        if self._phase == "goto":
            close_xy = math.hypot(x - here[0], y - here[1]) <= self._acceptance(item, params)
            if not (close_xy and abs(z - here[2]) <= params["NAV_MC_ALT_RAD"]):
                return NavTarget(target, yaw, self._speed_xy)
            self._reached.append(self.current)  # reached; its hold time (if any) follows
            self._changed()
            self._phase = "hold"
            self._hold_until = now + self._hold_time(item)
        if item.command == Cmd.NAV_LOITER_TURNS:
            return self._turns(item, now, here, yaw_rad, params, target)
        if item.command == Cmd.NAV_PAYLOAD_PLACE:
            return self._place(item, here, on_ground, params, target, yaw)
        if item.command == Cmd.NAV_LOITER_UNLIM or not item.autocontinue:
            return NavTarget(target, yaw, self._speed_xy)  # stays until told otherwise
        if self._hold_until is not None and now + 1e-9 >= self._hold_until:
            self._advance(report=False)  # (reported on arrival)
        return NavTarget(target, yaw, self._speed_xy)

    def _turns(self, item: PlanItem, now: float, here: tuple[float, float, float], yaw_rad: float,
               params: ParamSet, center: tuple[float, float, float]) -> NavTarget:
        """NAV_LOITER_TURNS (ArduCopter): param1 turns of a circle of radius param3 (m; < 0
        counter-clockwise; 0: ``NAV_ACC_RAD``) about the item, at ArduCopter's CIRCLE_RATE of 20
        deg/s (capped like an orbit), the nose to the centre; then the next item."""
        if self._circle is None:
            radius = item.param3 if math.isfinite(item.param3) and item.param3 != 0 else params["NAV_ACC_RAD"]
            radius, speed, _ = limited(radius, abs(radius) * math.radians(CIRCLE_RATE_DEG_S), params)
            self._circle = Orbit((center[0], center[1]), center[2], radius, speed, YawBehaviour.FRONT_TO_CENTER,
                                 yaw_rad, math.atan2(here[1] - center[1], here[0] - center[0]), now)
            self._circle_swept = 0.0
        circle = self._circle
        before = circle.angle_rad
        point, velocity, acceleration, yaw = circle.target(now, here, yaw_rad)
        self._circle_swept += abs(circle.angle_rad - before)
        if self._circle_swept >= 2.0 * math.pi * max(0.0, item.param1):
            self._circle = None
            self._advance(report=False)  # (reported on arrival at the centre)
        return NavTarget(point, yaw, None, velocity_m_s=velocity, acceleration_m_s2=acceleration)

    def _curve(self, item: PlanItem, now: float, here: tuple[float, float, float],
               velocity: tuple[float, float, float], home_m: tuple[float, float, float], params: ParamSet,
               destination: tuple[float, float, float]) -> Spline:
        """NAV_SPLINE_WAYPOINT's curve (:mod:`fcu.vehicle.spline`), made when the item begins:
        from the last waypoint (or here), towards the next one; a spline flown through hands
        its target's speed on."""
        if self._spline is None:
            origin = self._last_point if self._last_point is not None else here
            self._spline = self._segment(item, origin, destination, self._spline_tangent, here, home_m, params)
            if self._spline_tangent is not None and self._spline_handover is not None:
                self._spline.continue_from(now, *self._spline_handover)
            else:
                self._spline.join(now, here, velocity)
        return self._spline

    def _segment(self, item: PlanItem, origin: tuple[float, float, float], destination: tuple[float, float, float],
                 previous_tangent: tuple[float, float, float] | None, here: tuple[float, float, float],
                 home_m: tuple[float, float, float], params: ParamSet, lookahead: bool = True) -> Spline:
        following = self._following(item, here, home_m)
        next_point, next_is_spline = following if following is not None else (None, False)
        start, end = end_tangents(origin, destination, previous_tangent, next_point, next_is_spline)
        cruise = min(self._speed_xy or params["MPC_XY_CRUISE"], params["MPC_XY_CRUISE"])
        end_speed = cruise if next_point is not None else 0.0
        curve = Spline(origin, destination, start, end, cruise, params["MPC_ACC_HOR"], params["MPC_JERK_AUTO"],
                       end_speed)
        if next_is_spline and lookahead and next_point is not None:  # pass the destination at the next one's speed
            after = self.items[self._following_seq(item)]
            curve.end_speed_m_s = self._segment(after, destination, next_point, curve.end_direction(), here, home_m,
                                                params, lookahead=False).top_speed_m_s
        return curve

    def _following_seq(self, item: PlanItem) -> int | None:
        """The waypoint flown through after ``item``; None where the vehicle stops at
        ``item`` (a hold time, no autocontinue, no waypoint next)."""
        if not item.autocontinue or self._hold_time(item) > 0:
            return None
        for later in self.items[item.seq + 1:]:
            if later.command in (Cmd.NAV_WAYPOINT, Cmd.NAV_SPLINE_WAYPOINT):
                return later.seq
            if later.command in FLOWN_COMMANDS or later.command in (Cmd.NAV_RETURN_TO_LAUNCH, Cmd.DO_JUMP):
                return None
        return None

    def _following(self, item: PlanItem, here: tuple[float, float, float],
                   home_m: tuple[float, float, float]) -> tuple[tuple[float, float, float], bool] | None:
        """The point of :meth:`_following_seq` and whether it is a spline."""
        seq = self._following_seq(item)
        if seq is None:
            return None
        later = self.items[seq]
        x, y, z = self._point(later, here, home_m)
        assert z is not None
        return (x, y, z), later.command == Cmd.NAV_SPLINE_WAYPOINT

    def _along(self, here: tuple[float, float, float], velocity: tuple[float, float, float], yaw_rad: float) -> float:
        """On a spline: the nose towards the region of interest, else along the curve."""
        if self._roi is not None and math.hypot(self._roi[0] - here[0], self._roi[1] - here[1]) > 0.5:
            self._yaw = math.atan2(self._roi[1] - here[1], self._roi[0] - here[0])
        elif math.hypot(velocity[0], velocity[1]) > 0.5:
            self._yaw = math.atan2(velocity[1], velocity[0])
        return self._steady_yaw(yaw_rad)

    def _place(self, item: PlanItem, here: tuple[float, float, float], on_ground: bool, params: ParamSet,
               point: tuple[float, float, float], yaw: float) -> NavTarget:
        """NAV_PAYLOAD_PLACE (ArduCopter), once at the item's point: descend at
        ``MPC_LAND_SPEED`` until the payload touches down, or at most param1 m (0: no limit),
        release it (announced), climb back to the item's altitude, go on. The plant carries
        no hanging payload, so the touchdown is the vehicle's own."""
        if self._phase == "hold":
            self._phase = "place"
        if self._phase == "place":
            limit = item.param1 if math.isfinite(item.param1) else 0.0
            if on_ground:
                self.say(6, f"mission: item {item.seq} payload placed and released")
                self._phase = "place-climb"
            elif limit > 0 and point[2] - here[2] >= limit:
                self.say(4, f"mission: item {item.seq} payload place: {limit:g} m descended without a "
                         "touchdown; not released")
                self._phase = "place-climb"
            else:
                return NavTarget((point[0], point[1], None), yaw, None, descend_m_s=params["MPC_LAND_SPEED"])
        if here[2] < point[2] - params["NAV_MC_ALT_RAD"]:
            return NavTarget(point, yaw, None, params["MPC_TKO_SPEED"])
        self._advance(report=False)  # (reported on arrival above the place)
        return NavTarget(point, yaw, None)

    def _acceptance(self, item: PlanItem, params: ParamSet) -> float:
        if item.command == Cmd.NAV_WAYPOINT and math.isfinite(item.param2) and item.param2 > 0:
            return item.param2
        return params["NAV_ACC_RAD"]

    @staticmethod
    def _hold_time(item: PlanItem) -> float:
        if item.command in (Cmd.NAV_WAYPOINT, Cmd.NAV_LOITER_TIME, Cmd.NAV_SPLINE_WAYPOINT) and \
                math.isfinite(item.param1):
            return max(0.0, item.param1)
        return 0.0

    def _heading(self, item: PlanItem, here: tuple[float, float, float], x: float, y: float,
                 yaw_rad: float) -> float:
        """The yaw to fly: towards the region of interest, the item's own heading, towards
        the item while more than a metre from it, else the yaw last flown."""
        yaw: float | None = None
        if self._roi is not None and math.hypot(self._roi[0] - here[0], self._roi[1] - here[1]) > 0.5:
            yaw = math.atan2(self._roi[1] - here[1], self._roi[0] - here[0])
        elif item.command in (Cmd.NAV_WAYPOINT, Cmd.NAV_TAKEOFF, Cmd.NAV_LAND) and math.isfinite(item.param4):
            yaw = frames.yaw_flu_from_ned(math.radians(item.param4))
        elif math.hypot(x - here[0], y - here[1]) > 1.0:
            yaw = math.atan2(y - here[1], x - here[0])
        if yaw is None:
            return self._steady_yaw(yaw_rad)
        self._yaw = yaw
        return yaw


__all__ = ["FLOWN_COMMANDS", "Handover", "MissionState", "NavTarget", "Navigator"]
