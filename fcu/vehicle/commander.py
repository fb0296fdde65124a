"""The commander: arming, modes, takeoff, land, hold, return, offboard setpoints and the
failsafes, as PX4 does them. No MAVLink here: the MAVLink edge turns messages into these
calls, and a test or the ground-station library can make the same calls directly.

Frames: world north-west-up, SI units; altitudes are heights above home unless named
``_amsl``. Time is the simulated time handed to :meth:`Commander.update`.

Each call returns an :class:`Outcome`; refusals carry the reason a pilot should read.
What the edge reads back is small and public: :attr:`Commander.mode`, ``armed``,
``landed``, ``home_m``, ``target``, :meth:`Commander.take_events` (armed, mode change,
failsafe, geofence breach, ... to announce, each once) and :attr:`Commander.home_revision`
(counts every change of home, so the edge knows when to send HOME_POSITION).

Geofence (:mod:`fcu.vehicle.fence`: the parameter fence ``GF_MAX_HOR_DIST``,
``GF_MAX_VER_DIST`` around home, both off by default as in PX4, and the uploaded fence
plan's polygons and circles): setpoints, reposition and takeoff targets outside it are
refused, a mission whose items or legs leave it does not start, RTL climbs at most to the
vertical limit. A breach is taken when the vehicle is outside, or, with ``GF_PREDICT``,
when the point where it would come to rest if it braked now is (the reference's
jerk-limited braking distance plus half a metre): then ``GF_ACTION`` (none, warning, hold,
return, terminate, land) is taken once, with a STATUSTEXT. A predicted breach's hold brakes
and holds where the vehicle stops, so a vehicle flying at the fence stops before it; a
vehicle found outside (wind, shaping off) holds at the nearest point just inside. Landing
and RTL are left to finish.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Callable

from .. import frames
from ..control.params import ParamSet
from ..control.shaping import stop_distance
from .attitude_input import AttitudeSetpoint
from .calibration import Calibration, kind_of
from .failures import Failures, FailureUnit
from .fence import Geofence
from .follow import Follow, Report
from .modes import MANUAL_MODES, Flavor, Mode
from .navigator import Handover, MissionState, Navigator
from .orbit import DEFAULT_RADIUS_M, DEFAULT_SPEED_M_S, Orbit, YawBehaviour, limited
from .plans import Plans, PlanType
from .sticks import RcOverrides, Sticks
from .sticks import attitude as stick_attitude
from .sticks import velocity_m_s as stick_velocity
from .sticks import yaw_rate_rad_s as stick_yaw_rate

#: GF_PREDICT: the predicted stop point is pushed this far (m) further along the motion, for
#: the plant's lag behind the reference and the 10 ms between two looks
PREDICT_MARGIN_M = 0.5
GRAVITY_M_S2 = 9.81
#: GF_ACTION values (PX4's)
GF_NONE, GF_WARN, GF_HOLD, GF_RETURN, GF_TERMINATE, GF_LAND = range(6)
#: entering hold faster than this (m/s), the vehicle brakes first and holds where it stops
BRAKE_SPEED_M_S = 0.3
#: a home (DO_SET_HOME, a mission's home item) at most this far (m) above or below the
#: vehicle: beyond it HOME_POSITION's altitude (int32 mm) could not carry it
HOME_RANGE_M = 1.0e6


class Landed(enum.IntEnum):
    """MAV_LANDED_STATE values."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class Refusal(enum.Enum):
    DENIED = "denied"
    UNSUPPORTED = "unsupported"
    TEMPORARILY_REJECTED = "temporarily rejected"
    FAILED = "failed"


@dataclasses.dataclass(frozen=True)
class Outcome:
    accepted: bool
    refusal: Refusal | None = None
    reason: str = ""

    @classmethod
    def ok(cls, reason: str = "") -> Outcome:
        return cls(True, None, reason)

    @classmethod
    def denied(cls, reason: str) -> Outcome:
        return cls(False, Refusal.DENIED, reason)

    @classmethod
    def rejected(cls, reason: str) -> Outcome:
        return cls(False, Refusal.TEMPORARILY_REJECTED, reason)


@dataclasses.dataclass
class VehicleState:
    """What the commander knows of the vehicle (world north-west-up)."""

    t_s: float
    position_m: tuple[float, float, float]
    velocity_m_s: tuple[float, float, float]
    yaw_rad: float
    armed: bool
    on_ground: bool  # the controller's land detector
    #: the shaper's reference (position, velocity, acceleration) the controller flies now
    reference_m: tuple[float, float, float] | None = None
    reference_velocity_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    reference_acceleration_m_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    roll_rad: float = 0.0  # inside Euler angles (the failure detector reads them)
    pitch_rad: float = 0.0
    near_ground: bool = False  # the plant is within 0.2 m of the ground (whatever the land detector says)
    battery_remaining: float = 1.0  # the battery's reported level, 0..1


@dataclasses.dataclass
class Setpoint:
    """A position, velocity, acceleration, yaw or yaw-rate target; None fields are not used.

    Horizontal and vertical parts are independent: a setpoint may hold position in x, y
    and fly a velocity in z, for instance. In a part (x-y or z) with neither a position nor
    a velocity, the acceleration is flown: in offboard it integrates into a velocity (from
    the velocity of the target flown when such a stream begins, 0 after a position target;
    limited to ``MPC_XY_CRUISE`` and ``MPC_Z_VEL_MAX_UP/DN``), which integrates into a
    position on the leash as a velocity setpoint does. Elsewhere the acceleration is a
    feed-forward.
    """

    position_m: tuple[float | None, float | None, float | None] = (None, None, None)
    velocity_m_s: tuple[float | None, float | None, float | None] = (None, None, None)
    acceleration_m_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rad: float | None = None
    yaw_rate_rad_s: float | None = None
    #: speed limits for this target (None: the MPC_* limits)
    max_climb_m_s: float | None = None
    max_descent_m_s: float | None = None
    max_speed_xy_m_s: float | None = None
    #: flown by sticks: the shaper's horizontal speed and yaw-rate limits are the manual ones
    #: (MPC_VEL_MANUAL, MPC_MAN_Y_MAX) instead of MPC_XY_CRUISE and MPC_YAWRAUTO_MAX
    manual: bool = False
    #: an attitude or body-rate target (offboard / guided): flown by the attitude stage in
    #: place of the position stage's output (the fields above are then not used)
    attitude: AttitudeSetpoint | None = None


@dataclasses.dataclass(frozen=True)
class Event:
    """Something to announce: its MAV_SEVERITY (0 emergency .. 7 debug) and the text."""

    severity: int
    text: str


class Commander:
    def __init__(self, params: ParamSet, home_m: tuple[float, float, float], home_yaw_rad: float = 0.0,
                 flavor: Flavor = Flavor.PX4) -> None:
        self.params = params
        self.home_m = home_m
        self.home_yaw_rad = home_yaw_rad
        self.mode = Mode.HOLD
        self.armed = False
        self.landed = Landed.ON_GROUND
        #: DO_CHANGE_SPEED's limits (m/s; None: the parameters'): horizontal, climb, descent,
        #: for the mode it was given in (a mode change ends them, as ArduCopter's and PX4's do)
        self.speed_limits: list[float | None] = [None, None, None]
        #: incremented whenever home is set (arming, DO_SET_HOME): the edge sends HOME_POSITION
        self.home_revision = 0
        self._events: list[Event] = []
        self.target = Setpoint(position_m=home_m, yaw_rad=home_yaw_rad)
        self._state_now: VehicleState | None = None  # the state of the last update (_state)
        #: a quiet update's state, made when first read (steady_update)
        self._state_pending: Callable[[], VehicleState] | None = None
        self._t_s = 0.0  # its time
        self._hold_point: tuple[float, float, float] = home_m
        self._braking = False  # entering hold at speed: stopping before the hold point is taken
        self._hold_yaw = home_yaw_rad
        self._takeoff_alt_m = params["MIS_TAKEOFF_ALT"]
        self._takeoff_pending = False
        self._armed_at = 0.0
        self._has_flown = False
        self._landed_since: float | None = None
        self._offboard: Setpoint | None = None
        self._offboard_times: list[float] = []
        self._setpoint_new = False  # an offboard setpoint arrived since the last update
        #: the simulated time (s) the controller began to fly the latest offboard setpoint
        #: (POSITION_TARGET_LOCAL_NED's time in OFFBOARD: the setpoint-to-controller latency seen from outside)
        self.setpoint_taken_s: float | None = None
        self._stream_start = -math.inf
        self._rtl_phase = "climb"
        self._rtl_dest: tuple[float, float] | None = None  # where the return goes (home or a rally point)
        self._acc_velocity: list[float] | None = None  # an acceleration-only stream's integrated velocity
        self._acc_t: float | None = None
        self._controller_failsafe = False
        #: steady_update's reading of the parameters and the fence, for the set, shapes and flavor it was made of
        self._steady_limits: tuple = (None, None, None)
        self.flavor = flavor
        #: the mission, fence and rally plans in force (replaced whole by the mission protocol)
        self.plans = Plans(flavor)
        self.navigator = Navigator(self.plans, self._say)
        self.fence = Geofence()
        #: the orbit flown in ORBIT mode (None outside it)
        self.orbit_state: Orbit | None = None
        self._fence_revision = -1
        self._breached = False  # a breach whose GF_ACTION was taken, until back inside
        #: the last sticks (MANUAL_CONTROL, RC_CHANNELS_OVERRIDE), None before any came
        self.sticks: Sticks | None = None
        self.rc = RcOverrides()  # RC_CHANNELS_OVERRIDE's channels (ArduPilot)
        self._sticks_lost = False
        #: injected failures (MAV_CMD_INJECT_FAILURE; fcu.vehicle.failures)
        self.failures = Failures()
        self._gps_off_since: float | None = None
        self.position_valid = True  # the position estimate (invalid after EKF2_NOAID_TOUT without GPS)
        self._tilted_since: float | None = None
        self._attitude_failure = False
        #: flight terminated (PX4's last failsafe, when no mode can fly: the attitude estimate
        #: lost): the motors off until the vehicle is on the ground
        self.terminated = False
        self._last_vz = 0.0
        self._battery_level = 0  # 0 fine, 1 low, 2 critical, 3 emergency (each said once)
        #: the sensor calibration in progress (MAV_CMD_PREFLIGHT_CALIBRATION; fcu.vehicle.calibration)
        self.calibration = Calibration()
        #: follow-me: the target's reports and the follow point (fcu.vehicle.follow)
        self.follow = Follow()
        self._target_lost = False
        self._lead_too_far = False  # ArduPilot's FOLLOW: the lead beyond FOLL_DIST_MAX
        self._ground_heartbeat_s: float | None = None  # the last ground station heartbeat
        self._ground_lost = False

    # -- the interface the edge reads ------------------------------------------------
    def set_flavor(self, flavor: Flavor) -> None:
        """Whose semantics to follow where PX4's and ArduPilot's differ. ArduPilot's: GUIDED
        (our offboard) is entered at any time and flies the last target it was given (no
        loss failsafe); a takeoff ends in GUIDED; LAND may be selected on the ground and
        stays after disarming."""
        self.flavor = flavor
        self.plans.flavor = flavor

    @property
    def ardupilot(self) -> bool:
        return self.flavor is Flavor.ARDUPILOT

    def set_geo(self, geo: frames.GeoFrame) -> None:
        """Where the vehicle's local frame lies on the globe (missions give latitudes and longitudes)."""
        self.navigator.geo = geo

    def take_events(self) -> list[Event]:
        """The events since the last call, oldest first (each is handed out once)."""
        events, self._events = self._events, []
        return events

    # -- helpers -------------------------------------------------------------------
    def _say(self, severity: int, text: str) -> None:
        self._events.append(Event(severity, text))

    @property
    def _state(self) -> VehicleState | None:
        """The vehicle's state at the last update (None before the first)."""
        pending = self._state_pending
        if pending is not None:
            self._state_now = pending()
            self._state_pending = None
        return self._state_now

    @_state.setter
    def _state(self, st: VehicleState) -> None:
        self._state_now = st
        self._state_pending = None
        self._t_s = st.t_s

    def _now(self) -> float:
        return self._t_s

    def _here(self) -> tuple[float, float, float]:
        return self._state.position_m if self._state else self.home_m

    def _yaw(self) -> float:
        return self._state.yaw_rad if self._state else self.home_yaw_rad

    def _enter_hold(self) -> None:
        """Hold: in flight with shaping on, brake first (a velocity target of zero under the
        shaper's limits) and hold where the vehicle comes to rest, as PX4 does, rather than
        fly back to where it was when told to stop."""
        self._hold_point = self._here()
        self._hold_yaw = self._yaw()
        st = self._state
        self._braking = bool(st is not None and self.armed and not st.on_ground and self.params["SHP_ENABLE"]
                             and math.hypot(*st.velocity_m_s) > BRAKE_SPEED_M_S)

    def _set_mode(self, mode: Mode) -> None:
        if mode is self.mode:
            return
        if self.mode is Mode.MISSION:
            self.navigator.pause()
        if not (self.ardupilot and {self.mode, mode} == {Mode.TAKEOFF, Mode.OFFBOARD}):  # (both GUIDED there)
            self.speed_limits = [None, None, None]
        self.mode = mode
        self._acc_velocity = None
        self._braking = False
        if mode is Mode.MISSION:
            self.navigator.start()
        if mode is Mode.FOLLOW:  # the follow point starts afresh from the next report
            self.follow.filtered_m = None
            self.follow.angle_rad = None
            self.follow.offset_m = None
            self._target_lost = False
            self._enter_hold()
        if mode is Mode.HOLD or mode is Mode.POSITION:
            self._enter_hold()
        if mode is Mode.RTL:
            self._rtl_phase = "climb"
            self._rtl_dest = None
        self._say(6, f"mode: {mode.value}")

    @property
    def offboard_streaming(self) -> bool:
        """Setpoints are streaming: at least two in the last second (PX4's condition to
        enter offboard). A stream that began less than half a second ago counts from its
        first setpoint, so the usual "send one setpoint, then start offboard" of MAVSDK
        scripts is not refused for the split second before the second one arrives; if the
        stream stops there, the offboard-loss failsafe follows after COM_OF_LOSS_T."""
        now = self._now()
        recent = sum(1 for t in self._offboard_times if now - t <= 1.0)
        return recent >= 2 or (recent >= 1 and now - self._stream_start < 0.5)

    # -- geofence -----------------------------------------------------------------------
    def fence_violation(self, position_m: tuple[float | None, float | None, float | None]) -> str | None:
        """Why ``position_m`` lies outside the geofence (None: inside, or no fence). A None
        coordinate is not checked."""
        self._load_fence()
        return self.fence.violation(position_m, self.home_m, self.params)

    def _load_fence(self) -> None:
        revision = self.plans.revision[PlanType.FENCE]
        if revision != self._fence_revision:
            self._fence_revision = revision
            self.fence.load(self.plans.items(PlanType.FENCE), self.navigator.geo)

    def _stop_point(self, st: VehicleState) -> tuple[float, float, float]:
        """Where the reference comes to rest if the vehicle brakes now (jerk-limited, under
        the shaper's limits), plus the prediction margin along the motion: GF_PREDICT's point."""
        p = self.params
        x, y, z = st.reference_m if st.reference_m is not None else st.position_m
        vx, vy, vz = st.reference_velocity_m_s
        ax, ay, az = st.reference_acceleration_m_s2
        jerk = p["MPC_JERK_AUTO"]
        speed = math.hypot(vx, vy)
        if speed > 1e-6:
            ux, uy = vx / speed, vy / speed
            acc = min(p["MPC_ACC_HOR"], GRAVITY_M_S2 * math.tan(math.radians(p["MPC_TILTMAX_AIR"])))
            d = stop_distance(speed, ax * ux + ay * uy, acc, acc, jerk) + PREDICT_MARGIN_M
            x, y = x + ux * d, y + uy * d
        if abs(vz) > 1e-6:
            sign = 1.0 if vz > 0 else -1.0
            acc = p["MPC_ACC_DOWN_MAX"] if vz > 0 else p["MPC_ACC_UP_MAX"]
            z += sign * (stop_distance(abs(vz), sign * az, acc, acc, jerk) + PREDICT_MARGIN_M)
        return (x, y, z)

    def _geofence_breach(self, st: VehicleState) -> None:
        """The vehicle is out of the fence, or (GF_PREDICT) would be if it braked now: take
        GF_ACTION once per breach and say so. A landing or a return is left to finish; a
        hold inside the fence stays."""
        p = self.params
        self._load_fence()
        if not self.fence.active(p) or not self.armed or st.on_ground or self.mode in (Mode.LAND, Mode.RTL):
            self._breached = False
            return
        where = self.fence_violation(st.position_m)
        predicted = False
        if where is None and p["GF_PREDICT"] and p["SHP_ENABLE"]:
            where = self.fence_violation(self._stop_point(st))
            predicted = where is not None
        if where is None:
            self._breached = False
            return
        if self.mode is Mode.HOLD and (self._braking or self.fence_violation(self._hold_point) is None):
            return  # already stopping, or holding inside
        if self._breached:
            return
        self._breached = True
        action = int(p["GF_ACTION"])
        what = f"geofence {'breach predicted' if predicted else 'breached'}: {where}"
        if action == GF_NONE:
            return
        if action == GF_WARN:
            self._say(2, what)
            return
        if action == GF_RETURN:
            self._set_mode(Mode.RTL)
            self._say(4, f"{what}; returning")
        elif action == GF_LAND:
            self._set_mode(Mode.LAND)
            self._hold_point = self._here()
            self._say(4, f"{what}; landing")
        elif action == GF_TERMINATE:
            self._say(0, f"{what}; flight termination: motors off")
            self.disarm(force=True)
        else:  # hold: brake and hold where it stops (predicted), or at the boundary (outside)
            self._set_mode(Mode.HOLD)
            if not predicted:
                self._hold_point = self.fence.nearest_inside(st.position_m, self.home_m, p)
                self._braking = False
            self._say(4, f"{what}; holding {'where it stops' if predicted else 'at the boundary'}")

    def controller_failsafe(self, active: bool) -> None:
        """The controller's failsafe (invalid sensor samples) is ``active``: said once per entry."""
        if active and not self._controller_failsafe:
            self._say(2, "failsafe: invalid sensor samples, the controller descends and lands")
        self._controller_failsafe = active

    # -- commands --------------------------------------------------------------------
    def arm(self, force: bool = False) -> Outcome:
        if self.armed:
            return Outcome.ok("already armed")
        st = self._state
        if not force:
            if st is None:
                return Outcome.rejected("arming refused: no vehicle state yet")
            if not st.on_ground:
                return Outcome.denied("arming refused: not landed")
            if self.mode is Mode.OFFBOARD and not self.ardupilot and not self.offboard_streaming:
                return Outcome.denied("arming refused: no offboard setpoints")
            if self.mode is Mode.LAND or self.mode is Mode.RTL:
                return Outcome.denied(f"arming refused in {self.mode.value} mode")
            if self.calibration.running:
                return Outcome.denied("arming refused: calibrating")
            imu = self.failures.imu_off()
            if imu is not None:
                return Outcome.denied(f"arming refused: no attitude estimate ({imu} off)")
        self.armed = True
        self._armed_at = self._now()
        self._has_flown = False
        self._landed_since = None
        here = self._here()
        self.home_m = (here[0], here[1], here[2])
        self.home_yaw_rad = self._yaw()
        self.home_revision += 1
        self._enter_hold()
        if self._takeoff_pending:
            self._takeoff_pending = False
            self.mode = Mode.TAKEOFF
            self._say(6, "mode: takeoff")
        self._say(6, "armed" + (" (forced)" if force else ""))
        return Outcome.ok()

    def disarm(self, force: bool = False) -> Outcome:
        if not self.armed:
            return Outcome.ok("already disarmed")
        if not force and self._state is not None and not self._state.on_ground:
            return Outcome.denied("disarming refused: not landed (use force to cut the motors)")
        self.armed = False
        self._takeoff_pending = False
        self._say(6, "disarmed" + (" (forced)" if force else ""))
        return Outcome.ok()

    def set_mode(self, mode: Mode) -> Outcome:
        if mode is Mode.FOLLOW and self.ardupilot and not int(self.params["FOLL_ENABLE"]):
            return Outcome.denied("mode refused: set FOLL_ENABLE = 1 for FOLLOW")
        if mode is Mode.GUIDED_NOGPS:
            if not self.ardupilot:
                return Outcome.denied("mode refused: GUIDED_NOGPS is ArduPilot's")
            if self.mode is not Mode.GUIDED_NOGPS:  # ArduCopter starts it level, with no climb
                self._offboard = Setpoint(attitude=AttitudeSetpoint(attitude_rad=(0.0, 0.0, self._yaw()),
                                                                    climb_m_s=0.0))
                self._offboard_times = [self._now()]
        if mode is Mode.OFFBOARD and not self.ardupilot and not self.offboard_streaming:
            return Outcome.rejected("offboard refused: no setpoints streaming (at least 2 in the last second)")
        if mode is Mode.TAKEOFF:
            return self.takeoff(None)
        if mode is Mode.ORBIT and self.mode is not Mode.ORBIT:
            return self.orbit(None, None, math.nan, math.nan, math.nan)
        if mode is Mode.LAND and not self.armed and not self.ardupilot:
            return Outcome.denied("land refused: disarmed")
        if mode is Mode.MISSION and self.mode is not Mode.MISSION:
            why = self._mission_infeasible()
            if why is not None:
                return Outcome.denied(why)
        if mode is Mode.OFFBOARD:
            if self.ardupilot and (self._offboard is None or not self.offboard_streaming):
                here = self._here()  # GUIDED without a target holds where it is
                self._offboard = Setpoint(position_m=here, yaw_rad=self._yaw())
                self._offboard_times = [self._now()]
        self._set_mode(mode)
        return Outcome.ok()

    def takeoff(self, altitude_m: float | None) -> Outcome:
        """Climb to ``altitude_m`` above home (None or NaN: MIS_TAKEOFF_ALT)."""
        if altitude_m is None or not math.isfinite(altitude_m):
            altitude_m = self.params["MIS_TAKEOFF_ALT"]
        if not 0.2 <= altitude_m <= 10000.0:
            return Outcome.denied(f"takeoff refused: altitude {altitude_m:.1f} m above home is out of range")
        st = self._state
        if st is not None and not st.on_ground and self.armed:
            return Outcome.denied("takeoff refused: already flying")
        if self.mode is Mode.GUIDED_NOGPS:
            return Outcome.denied("takeoff refused: GUIDED_NOGPS flies attitude targets only")
        here = self._here()
        where = self.fence_violation((here[0], here[1], self.home_m[2] + altitude_m))
        if where is not None:
            return Outcome.denied(f"takeoff refused: {altitude_m:.1f} m is {where}")
        self._takeoff_alt_m = altitude_m
        if not self.armed:
            self._takeoff_pending = True  # QGroundControl sends takeoff, then arm
            self._say(6, f"takeoff to {altitude_m:.1f} m at arming")
            return Outcome.ok()
        self._set_mode(Mode.TAKEOFF)
        return Outcome.ok()

    def land(self) -> Outcome:
        if not self.armed:
            return Outcome.denied("land refused: disarmed")
        self._set_mode(Mode.LAND)
        self._hold_point = self._here()
        return Outcome.ok()

    def return_to_launch(self) -> Outcome:
        if not self.armed:
            return Outcome.denied("return refused: disarmed")
        self._set_mode(Mode.RTL)
        return Outcome.ok()

    def reposition(self, position_m: tuple[float | None, float | None, float | None], yaw_rad: float | None) -> Outcome:
        """Go to a point and hold there (DO_REPOSITION); None keeps the current value."""
        if not self.armed or (self._state is not None and self._state.on_ground):
            return Outcome.rejected("reposition refused: not flying")
        here = self._hold_point if self.mode is Mode.HOLD else self._here()
        point = tuple(h if p is None else p for p, h in zip(position_m, here))
        where = self.fence_violation(point)  # type: ignore[arg-type]
        if where is not None:
            return Outcome.denied(f"reposition refused: the target is {where}")
        self._hold_point = point  # type: ignore[assignment]
        self._braking = False
        if yaw_rad is not None:
            self._hold_yaw = yaw_rad
        if self.mode is not Mode.HOLD:
            self.mode = Mode.HOLD
            self._say(6, "mode: hold")
        return Outcome.ok()

    def pause(self) -> Outcome:
        """Hold where the vehicle is now (DO_REPOSITION with every field NaN)."""
        if not self.armed:
            return Outcome.rejected("pause refused: disarmed")
        self._set_mode(Mode.HOLD)
        self._enter_hold()
        return Outcome.ok()

    def orbit(self, center_m: tuple[float, float] | None, altitude_m: float | None, radius_m: float,
              speed_m_s: float, yaw_behaviour: float) -> Outcome:
        """MAV_CMD_DO_ORBIT: circle ``center_m`` (None: here) at ``altitude_m`` (None: the
        current one); NaN radius, speed or yaw behaviour: the default, or the value in force
        when already orbiting. Out-of-range values are capped and said, not refused."""
        st = self._state
        if not self.armed or st is None or st.on_ground:
            return Outcome.rejected("orbit refused: not flying")
        current = self.orbit_state if self.mode is Mode.ORBIT else None
        here = st.position_m
        if center_m is None:
            center_m = current.center_m if current is not None else (here[0], here[1])
        if altitude_m is None:
            altitude_m = current.altitude_m if current is not None else here[2]
        if not math.isfinite(radius_m):
            radius_m = current.radius_m if current is not None else DEFAULT_RADIUS_M
        if not math.isfinite(speed_m_s):
            speed_m_s = current.speed_m_s if current is not None else DEFAULT_SPEED_M_S
        if math.isfinite(yaw_behaviour) and int(yaw_behaviour) in {int(b) for b in YawBehaviour}:
            yaw = YawBehaviour(int(yaw_behaviour))
            if yaw is YawBehaviour.UNCHANGED:
                yaw = current.yaw if current is not None else YawBehaviour.FRONT_TO_CENTER
        elif math.isfinite(yaw_behaviour):
            return Outcome.denied(f"orbit refused: yaw behaviour {yaw_behaviour:g} is not one of 0-5")
        else:
            yaw = current.yaw if current is not None else YawBehaviour.FRONT_TO_CENTER
        if radius_m == 0:
            return Outcome.denied("orbit refused: radius 0 (give a signed radius: > 0 clockwise)")
        radius_m, speed_m_s, notes = limited(radius_m, speed_m_s, self.params)
        cx, cy = center_m
        r = abs(radius_m)
        for k in range(36):  # the circle inside the geofence
            a = k * math.pi / 18
            where = self.fence_violation((cx + r * math.cos(a), cy + r * math.sin(a), altitude_m))
            if where is not None:
                return Outcome.denied(f"orbit refused: the circle is {where}")
        angle = math.atan2(here[1] - cy, here[0] - cx) if math.hypot(here[0] - cx, here[1] - cy) > 0.1 else (
            current.angle_rad if current is not None else 0.0)
        if current is not None and current.center_m == (cx, cy):
            angle = current.angle_rad  # a change of radius or speed keeps the point's bearing
        self.orbit_state = Orbit((cx, cy), altitude_m, radius_m, speed_m_s, yaw,
                                 current.initial_yaw_rad if current is not None else self._yaw(), angle, st.t_s)
        for note in notes:
            self._say(6, f"orbit: {note}")
        self._set_mode(Mode.ORBIT)
        return Outcome.ok()

    def _mission_infeasible(self) -> str | None:
        """Why the mission may not start now (PX4's feasibility checks), None if it may."""
        self._load_fence()
        return self.navigator.feasibility(self._here(), self.params, self.fence_violation, self.home_m,
                                          lambda a, b: self.fence.leg_violation(a, b, self.home_m, self.params))

    def mission_start(self, first: int | None = None) -> Outcome:
        """MAV_CMD_MISSION_START: fly the mission from item ``first`` (None: the current one),
        checked as the mode is, even when already in mission mode; the PX4 flavor also arms,
        as PX4 does."""
        why = self._mission_infeasible()
        if why is not None:
            return Outcome.denied(why)
        if first is not None and first != self.navigator.current:
            why = self.navigator.set_current(first)
            if why is not None:
                return Outcome.denied(why)
        outcome = self.set_mode(Mode.MISSION)
        if outcome.accepted and not self.armed and not self.ardupilot:
            armed = self.arm()
            if not armed.accepted:
                return armed
        return outcome

    def set_mission_current(self, seq: int, reset_jumps: bool = False) -> Outcome:
        """MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT: the item to fly next (in MISSION
        mode at once; otherwise when the mission starts)."""
        why = self.navigator.set_current(seq, reset_jumps)
        return Outcome.denied(why) if why is not None else Outcome.ok()

    def pause_continue(self, go_on: bool) -> Outcome:
        """DO_PAUSE_CONTINUE: hold where the vehicle is (0), or go on with the mission (1)."""
        if not go_on:
            return self.pause()
        if self.navigator.state is not MissionState.PAUSED:
            return Outcome.denied("continue refused: no paused mission")
        return self.set_mode(Mode.MISSION)

    def set_home(self, position_m: tuple[float, float, float] | None, by: str = "command") -> Outcome:
        """MAV_CMD_DO_SET_HOME (and the mission item): home at ``position_m`` (None: here),
        anywhere on the globe; one more than HOME_RANGE_M above or below the vehicle (or not
        finite) is denied."""
        if position_m is not None:
            if not (all(math.isfinite(c) for c in position_m) and abs(position_m[2] - self._here()[2]) <= HOME_RANGE_M):
                return Outcome.denied(f"home refused: more than {HOME_RANGE_M / 1000:g} km above or below the vehicle")
        self.home_m = self._here() if position_m is None else position_m
        self.home_revision += 1
        self._say(6, f"home set by the {by}")
        return Outcome.ok()

    def _set_home(self, position_m: tuple[float, float, float]) -> None:
        self.set_home(position_m, "mission")

    def manual_control(self, sticks: Sticks, joystick: bool = True) -> str | None:
        """Sticks from the ground (``joystick``: MANUAL_CONTROL, else RC_CHANNELS_OVERRIDE):
        flown in the manual modes (:mod:`fcu.vehicle.sticks`). Returns why they are ignored
        (COM_RC_IN_MODE), None when taken."""
        if self.failures.off(FailureUnit.SYSTEM_RC_SIGNAL):
            return None  # (an injected RC failure: as if nothing came)
        source = int(self.params["COM_RC_IN_MODE"])
        if joystick and source in (0, 4):
            return f"MANUAL_CONTROL ignored: COM_RC_IN_MODE {source} takes no joystick"
        self.sticks = sticks
        if self._sticks_lost:
            self._sticks_lost = False
            self._say(6, "sticks back")
        return None

    def rc_override(self, raw: list[int]) -> str | None:
        """RC_CHANNELS_OVERRIDE's channels (1..18): kept per channel; channels 1-4 (roll,
        pitch, throttle, yaw) are the sticks while one of them is overridden. Why it is
        refused (None: taken)."""
        why = self.rc.apply(raw, self._now())
        if why is not None:
            return f"RC_CHANNELS_OVERRIDE refused: {why}"
        if self.rc.sticks_overridden():
            roll, pitch, throttle, yaw = self.rc.channels(self._now(), math.inf)[:4]
            self.manual_control(Sticks.from_pwm(roll, pitch, throttle, yaw, self._now()), joystick=False)
        return None

    def _stick_timeout_s(self) -> float:
        """How old sticks may be: COM_RC_LOSS_T, or ArduPilot's RC_OVERRIDE_TIME."""
        return self.params["RC_OVERRIDE_TIME" if self.ardupilot else "COM_RC_LOSS_T"]

    def _sticks_fresh(self) -> bool:
        return self.sticks is not None and self._now() - self.sticks.t_s <= self._stick_timeout_s()

    def _stick_loss(self) -> None:
        """Sticks lost in a manual mode (or ArduPilot's throttle below FS_THR_VALUE): NAV_RCL_ACT."""
        if self._sticks_lost or self.sticks is None or not self.armed:
            return
        flying_by_sticks = self.mode in MANUAL_MODES or (self.ardupilot and self.mode is Mode.HOLD)
        throttle_us = self.sticks.throttle_us
        low_throttle = self.ardupilot and throttle_us is not None and throttle_us < self.params["FS_THR_VALUE"]
        if not flying_by_sticks or (self._sticks_fresh() and not low_throttle):
            return
        self._sticks_lost = True
        what = "throttle below FS_THR_VALUE" if low_throttle and self._sticks_fresh() else "sticks lost"
        self._failsafe_action(int(self.params["NAV_RCL_ACT"]), what, "NAV_RCL_ACT")

    # -- failure injection ----------------------------------------------------------------
    def inject_failure(self, unit: int, kind: int, instance: int) -> Outcome:
        """MAV_CMD_INJECT_FAILURE (PX4's units and types, :mod:`fcu.vehicle.failures`)."""
        if not self.params["SYS_FAILURE_EN"]:
            return Outcome.denied("failure injection refused: SYS_FAILURE_EN is 0")
        why = self.failures.check(unit, kind, instance)
        if why is not None:
            return Outcome(False, Refusal.UNSUPPORTED, f"failure injection refused: {why}")
        self.apply_failure(unit, kind, instance)
        return Outcome.ok()

    def apply_failure(self, unit: int, kind: int, instance: int) -> None:
        """A checked failure made (or cleared), and said."""
        self._say(4, self.failures.inject(unit, kind, instance))

    def _failure_reactions(self, st: VehicleState) -> None:
        """What PX4 does about the failures: GPS off -> the position estimate invalid after
        EKF2_NOAID_TOUT -> position control given up (POSCTL -> ALTCTL, autonomous modes ->
        a level descent); the attitude failure detector; a crash into the ground."""
        p = self.params
        now = st.t_s
        failing = bool(self.failures.active)  # (none injected: the sensors all work)
        if failing and self.failures.off(FailureUnit.SENSOR_GPS):
            if self._gps_off_since is None:
                self._gps_off_since = now
            if self.position_valid and now - self._gps_off_since >= p["EKF2_NOAID_TOUT"] * 1e-6:
                self.position_valid = False
                self._say(2, f"failsafe: position estimate invalid (no GPS for {p['EKF2_NOAID_TOUT'] * 1e-6:g} s)")
                if self.armed and not st.on_ground:
                    if self.mode is Mode.POSITION:
                        self._set_mode(Mode.ALTITUDE)
                        self._say(4, "failsafe: position control lost, altitude mode")
                    elif self.mode not in (Mode.ALTITUDE, Mode.STABILIZED, Mode.GUIDED_NOGPS):  # (need no position)
                        self._set_mode(Mode.LAND)
                        self._say(4, "failsafe: position control lost, descending")
        elif self._gps_off_since is not None:
            self._gps_off_since = None
            if not self.position_valid:
                self.position_valid = True
                self._say(6, "position estimate valid again")
        # the attitude failure detector (PX4's FD_FAIL_R / FD_FAIL_P over FD_FAIL_R_TTRI): reported
        if not (self.armed and _tilted(st.roll_rad, st.pitch_rad, p["FD_FAIL_R"], p["FD_FAIL_P"])):
            self._tilted_since = None
        elif self._tilted_since is None:
            self._tilted_since = now
        elif now - self._tilted_since >= p["FD_FAIL_R_TTRI"] and not self._attitude_failure:
            self._attitude_failure = True
            roll, pitch = abs(math.degrees(st.roll_rad)), abs(math.degrees(st.pitch_rad))
            self._say(2, f"failure detector: attitude failure (roll {roll:.0f} deg, pitch {pitch:.0f} deg)")
        # the IMU lost (gyro or accelerometer off): no attitude estimate, so no mode can fly, not
        # even a descent; PX4's failsafe then terminates the flight (and disarms on the ground)
        imu = self.failures.imu_off() if failing else None
        if imu is not None and self.armed:
            self.armed = False
            if st.on_ground:
                self._say(2, f"failsafe: attitude estimate invalid ({imu} off), disarmed")
            else:
                self.terminated = True
                self._say(0, f"failsafe: attitude estimate invalid ({imu} off): flight terminated, motors off")
        # a crash: the ground met faster than 2 m/s (the last look's speed, 10 ms before)
        if (self.armed or self.terminated) and _crashing(st.near_ground, self._last_vz):
            self._say(2, f"crash: hit the ground at {-self._last_vz:.1f} m/s; motors stopped")
            self.armed = False
        if self.terminated and st.on_ground:
            self.terminated = False
        self._last_vz = st.velocity_m_s[2]

    def calibrate(self, params: tuple[float, ...]) -> Outcome:
        """MAV_CMD_PREFLIGHT_CALIBRATION: start one (disarmed, none running), or cancel (all 0)."""
        try:
            kind = kind_of(params)
        except ValueError as e:
            return Outcome(False, Refusal.UNSUPPORTED, f"calibration refused: {e}")
        if kind is None:
            for text in self.calibration.cancel():
                self._say(6, text)
            return Outcome.ok()
        if self.armed:
            return Outcome.denied("calibration refused: armed")
        if self.calibration.running:
            return Outcome.rejected(f"calibration refused: the {self.calibration.kind} calibration is running")
        self.calibration.start(kind, self._now())
        return Outcome.ok()

    def _battery_failsafe(self, st: VehicleState) -> None:
        """PX4's battery levels: low (BAT_LOW_THR) warned, critical (BAT_CRIT_THR) takes
        COM_LOW_BAT_ACT, emergency (BAT_EMERGEN_THR) lands (with COM_LOW_BAT_ACT 3, and 1)."""
        p = self.params
        r = st.battery_remaining
        level = _battery_level(r, p["BAT_EMERGEN_THR"], p["BAT_CRIT_THR"], p["BAT_LOW_THR"])
        if level <= self._battery_level:
            return
        self._battery_level = level
        action = int(p["COM_LOW_BAT_ACT"])
        name = ("", "low", "critical", "emergency")[level]
        flying = self.armed and not st.on_ground
        if level == 1 or action == 0 or not flying:
            self._say(4 if level == 1 else 2, f"battery {name}: {r * 100:.0f} % left")
        elif level == 2 and action in (1, 3) and self.mode is not Mode.LAND:
            self._set_mode(Mode.RTL)
            self._say(2, f"battery {name}: {r * 100:.0f} % left, returning")
        elif self.mode is not Mode.LAND:
            self._set_mode(Mode.LAND)
            self._say(2, f"battery {name}: {r * 100:.0f} % left, landing")

    def follow_target(self, report: Report) -> None:
        """FOLLOW_TARGET: where the target is and how it moves (flown in FOLLOW mode)."""
        self.follow.heard(report)
        if self._target_lost:
            self._target_lost = False
            self._say(6, "follow: target back")

    def _follow_setpoint(self, st: VehicleState) -> Setpoint:
        if self.follow.lost(st.t_s):
            return self._follow_hold("_target_lost", "follow: no target (FOLLOW_TARGET), holding")
        if self.ardupilot:
            got = self.follow.target_ardupilot(st.t_s, st.position_m, st.yaw_rad, self.params)
            if got is None:  # the lead farther than FOLL_DIST_MAX: stop and hold
                return self._follow_hold("_lead_too_far", "follow: the lead is farther than FOLL_DIST_MAX, holding")
            if self._lead_too_far:
                self._lead_too_far = False
                self._say(6, "follow: the lead is near enough again")
            point, velocity, yaw = got
        else:
            point, velocity, yaw = self.follow.target(st.t_s, st.position_m, self.home_m, self.params)
        return Setpoint(position_m=point, velocity_m_s=velocity, yaw_rad=yaw)

    def _follow_hold(self, flag: str, text: str) -> Setpoint:
        """No follow point: hold where the vehicle is, said once as ``flag`` goes up."""
        if not getattr(self, flag):
            setattr(self, flag, True)
            self._enter_hold()
            self._say(4, text)
        return Setpoint(position_m=self._hold_point, yaw_rad=self._hold_yaw)

    def ground_heartbeat(self) -> None:
        """A ground station's HEARTBEAT came (the ground-link loss failsafe watches them)."""
        self._ground_heartbeat_s = self._now()
        if self._ground_lost:
            self._ground_lost = False
            self._say(6, "ground link back")

    def _ground_link_loss(self) -> None:
        """No ground station heartbeat for COM_DL_LOSS_T while armed (once one has come): NAV_DLL_ACT."""
        last = self._ground_heartbeat_s
        if self._ground_lost or last is None or not self.armed or not _late(self._now(), last,
                                                                           self.params["COM_DL_LOSS_T"]):
            return
        if int(self.params["NAV_DLL_ACT"]) == 0:
            return  # (off, PX4's default: not even said)
        self._ground_lost = True
        self._failsafe_action(int(self.params["NAV_DLL_ACT"]), "ground link lost", "NAV_DLL_ACT")

    def _failsafe_action(self, action: int, what: str, name: str) -> None:
        """A link failsafe's action, PX4's numbers: 0 none, 1 hold, 2 (and 4) return, 3 land,
        5 terminate, 6 lockdown (the motors stop)."""
        if action == 0:
            self._say(4, f"failsafe: {what} ({name} 0: no action)")
        elif action == 1:
            self._set_mode(Mode.HOLD)
            self._say(4, f"failsafe: {what}, holding position")
        elif action in (2, 4):
            self._set_mode(Mode.RTL)
            self._say(4, f"failsafe: {what}, returning")
        elif action == 3:
            self._set_mode(Mode.LAND)
            self._say(4, f"failsafe: {what}, landing")
        else:
            self.armed = False
            self._say(2, f"failsafe: {what}, motors stopped")

    def _stick_target(self, st: VehicleState) -> Setpoint:
        """The target of the sticks (centred when none came) in the manual mode flown."""
        p = self.params
        sticks = self.sticks if self.sticks is not None else Sticks(0.0, 0.0, 0.5, 0.0, st.t_s)
        self._hold_point = st.position_m  # (a hold after the sticks holds here, not where the mode began)
        self._hold_yaw = st.yaw_rad
        if self.mode is Mode.ALTITUDE or self.mode is Mode.STABILIZED:
            return Setpoint(attitude=stick_attitude(sticks, p, self.mode is Mode.STABILIZED), manual=True)
        vx, vy, vz = stick_velocity(sticks, p, st.yaw_rad)
        return Setpoint(velocity_m_s=(vx, vy, vz), yaw_rate_rad_s=stick_yaw_rate(sticks, p),
                        manual=True)

    def offboard_setpoint(self, setpoint: Setpoint) -> None:
        if self.failures.off(FailureUnit.SYSTEM_MAVLINK_SIGNAL):
            return  # (an injected MAVLink signal failure: setpoints do not arrive)
        if self.mode is Mode.GUIDED_NOGPS and setpoint.attitude is None:
            return  # GUIDED_NOGPS flies attitude targets only: ArduCopter ignores the others
        if self.ardupilot and self.mode is Mode.TAKEOFF and self.armed:
            self._set_mode(Mode.OFFBOARD)  # ArduCopter's guided takeoff gives way to the target at once
        if not _acceleration_only(setpoint) or (self._offboard is not None and not _acceleration_only(self._offboard)):
            self._acc_velocity = None  # a stream of acceleration-only setpoints integrates from its start
        self._offboard = setpoint
        self._setpoint_new = True
        now = self._now()
        if not self._offboard_times or now - self._offboard_times[-1] > 1.0:
            self._stream_start = now  # a new stream
        # the last two are all that streaming asks (two in the last second): a flood stays cheap
        self._offboard_times = [*self._offboard_times[-1:], now]

    # -- the periodic update ------------------------------------------------------------
    def update(self, st: VehicleState) -> Setpoint:
        """Advance the state machines to ``st`` and return the target to fly."""
        self._state = st
        p = self.params
        now = st.t_s
        # landed state
        if not self.armed:
            self.landed = Landed.ON_GROUND if st.on_ground else Landed.IN_AIR
        elif st.on_ground:
            if self.landed in (Landed.IN_AIR, Landed.LANDING, Landed.TAKEOFF) and self._has_flown:
                self._say(6, "landing detected")
            self.landed = Landed.ON_GROUND
        else:
            self._has_flown = True
            mission = self.mode is Mode.MISSION
            if self.mode is Mode.TAKEOFF or (mission and self.navigator.taking_off):
                self.landed = Landed.TAKEOFF
            elif (self.mode is Mode.LAND or (self.mode is Mode.RTL and self._rtl_phase == "land")
                  or (mission and self.navigator.landing)):
                self.landed = Landed.LANDING
            else:
                self.landed = Landed.IN_AIR
        # auto-disarm
        if self.armed and st.on_ground:
            if self._landed_since is None:
                self._landed_since = now
            landed_for = now - self._landed_since
            if self._has_flown and p["COM_DISARM_LAND"] > 0 and landed_for >= p["COM_DISARM_LAND"]:
                self.armed = False
                self._say(6, "disarmed: landed")
                if not self.ardupilot:  # PX4 is back in hold; ArduCopter stays in LAND
                    self._set_mode(Mode.HOLD)
            elif (not self._has_flown and self.mode is not Mode.TAKEOFF and p["COM_DISARM_PRFLT"] > 0
                  and now - self._armed_at >= p["COM_DISARM_PRFLT"]):
                self.armed = False
                self._say(5, "disarmed: no takeoff")
        else:
            self._landed_since = None
        # offboard loss
        if self.mode is Mode.OFFBOARD and self.armed and not self.ardupilot:
            last = self._offboard_times[-1] if self._offboard_times else -math.inf
            if _late(now, last, p["COM_OF_LOSS_T"]):
                self._set_mode(Mode.HOLD)
                self._say(4, "failsafe: offboard setpoints lost, holding position")
        if (self.mode in (Mode.OFFBOARD, Mode.GUIDED_NOGPS) and self.armed and self.ardupilot
                and self._offboard is not None):
            last = self._offboard_times[-1] if self._offboard_times else -math.inf
            if _late(now, last, p["GUID_TIMEOUT"]):
                stopped = _guided_stop(self._offboard, st.yaw_rad)
                if stopped is not None:  # (a position target does not time out)
                    self._offboard = stopped
                    self._acc_velocity = None
                    self._say(6, "guided: no new target for GUID_TIMEOUT, stopping")
        self._failure_reactions(st)
        self._battery_failsafe(st)
        for text in self.calibration.due(now):
            self._say(6, text)
        self._stick_loss()
        self._ground_link_loss()
        self._geofence_breach(st)
        self.target = self._speed_limited(self._target(st))
        if self._setpoint_new and self.mode is Mode.OFFBOARD:
            self.setpoint_taken_s = now  # the controller flies it from this tick on
        self._setpoint_new = False
        return self.target

    @property
    def offboard_flying(self) -> bool:
        """Armed in OFFBOARD with a setpoint: where :meth:`steady_update` may find the flight
        steady (a quick look before the vehicle reads its state for it)."""
        return self.mode is Mode.OFFBOARD and self.armed and self._offboard is not None

    def steady_update(self, t_s: float, on_ground: bool, near_ground: bool, roll_rad: float, pitch_rad: float,
                      vz_m_s: float, battery_remaining: float,
                      state: Callable[[], VehicleState]) -> Setpoint | None:
        """The update to the vehicle's state at ``t_s`` (``state()`` makes it), when in steady
        offboard flight it would find nothing to do but take the state and the setpoint that
        came: returns the target, having done what :meth:`update` does then (the state kept,
        made when first read). None, and nothing changed, when anything is not steady or one
        of the update's checks of this state fires (the setpoints late, the failure
        detector's tilt, a new battery level, the ground link lost, the ground near and met
        fast: the crash check); the caller then makes the full update.

        Steady: armed in the air in OFFBOARD, flying the offboard setpoint as it came (positions
        on every axis, so no acceleration to integrate and no leash; no attitude; no speed
        limit), nothing injected, no fence, no calibration, no failsafe under way. Where
        :meth:`update` acts, it acts in those cases only; they are all looked at here."""
        sp = self._offboard
        if (sp is None or not self.offboard_flying or on_ground  # (sp's None: for the reader of the types)
                or sp.attitude is not None or sp.manual or None in sp.position_m or self._acc_velocity is not None
                or self.landed is not Landed.IN_AIR or not self._has_flown or self._landed_since is not None
                or self.terminated or self.failures.active or self._gps_off_since is not None
                or self._tilted_since is not None or self.calibration.running or self._breached
                or self._controller_failsafe or self.speed_limits != [None, None, None] or not self._offboard_times
                or _crashing(near_ground, self._last_vz)):
            return None
        self._load_fence()  # (as the full update's geofence check does first)
        p = self.params
        limits = self._steady_limits
        if limits[0] is not p or limits[1] is not self.fence.shapes or limits[2] is not self.flavor:
            limits = self._steady_limits = (
                p, self.fence.shapes, self.flavor, self.fence.active(p),
                p["GUID_TIMEOUT" if self.ardupilot else "COM_OF_LOSS_T"],
                p["FD_FAIL_R"], p["FD_FAIL_P"], p["BAT_EMERGEN_THR"], p["BAT_CRIT_THR"], p["BAT_LOW_THR"],
                int(p["NAV_DLL_ACT"]) != 0, p["COM_DL_LOSS_T"])
        _, _, _, fenced, setpoints_late, fd_roll, fd_pitch, emergency, critical, low, link_watched, link_late = limits
        heard = self._ground_heartbeat_s
        if (fenced or _late(t_s, self._offboard_times[-1], setpoints_late)
                or _tilted(roll_rad, pitch_rad, fd_roll, fd_pitch)
                or _battery_level(battery_remaining, emergency, critical, low) > self._battery_level
                or (link_watched and not self._ground_lost and heard is not None and _late(t_s, heard, link_late))):
            return None
        self._state_now = None
        self._state_pending = state
        self._t_s = t_s
        self._last_vz = vz_m_s
        self.target = sp
        if self._setpoint_new:
            self.setpoint_taken_s = t_s  # the controller flies it from this tick on
        self._setpoint_new = False
        return sp

    def change_speed(self, kind: float, speed_m_s: float) -> Outcome:
        """MAV_CMD_DO_CHANGE_SPEED: ``kind`` 0 or 1 (air or ground speed: the horizontal
        speed), 2 the climb, 3 the descent speed; ``speed_m_s`` > 0 the new limit, -1 no
        change, -2 back to the parameter's. It lasts until the mode changes and can only
        lower the parameter's limit (MPC_XY_CRUISE, MPC_Z_VEL_MAX_UP/DN). In a mission it
        sets the mission's cruise speed too, as a DO_CHANGE_SPEED item does."""
        if not (math.isfinite(kind) and kind in (0, 1, 2, 3)):
            return Outcome.denied(f"change speed refused: speed type {kind!r} is not 0, 1, 2 or 3")
        if not math.isfinite(speed_m_s) or not (speed_m_s > 0 or speed_m_s in (-1, -2)):
            return Outcome.denied(f"change speed refused: speed {speed_m_s!r} m/s is not > 0, -1 or -2")
        if speed_m_s == -1:
            return Outcome.ok()
        axis = {0: 0, 1: 0, 2: 1, 3: 2}[int(kind)]
        self.speed_limits[axis] = None if speed_m_s == -2 else float(speed_m_s)
        if axis == 0 and self.mode is Mode.MISSION:
            self.navigator.set_cruise_speed(self.speed_limits[0])
        return Outcome.ok()

    def _speed_limited(self, target: Setpoint) -> Setpoint:
        """``target`` with DO_CHANGE_SPEED's limits (a manual or attitude target has none)."""
        xy, up, down = self.speed_limits
        if target.manual or target.attitude is not None or (xy is None and up is None and down is None):
            return target

        def lower(a: float | None, b: float | None) -> float | None:
            return b if a is None else a if b is None else min(a, b)

        return dataclasses.replace(target, max_speed_xy_m_s=lower(target.max_speed_xy_m_s, xy),
                                   max_climb_m_s=lower(target.max_climb_m_s, up),
                                   max_descent_m_s=lower(target.max_descent_m_s, down))

    def _target(self, st: VehicleState) -> Setpoint:
        p = self.params
        home = self.home_m
        if not self.armed:
            return Setpoint(position_m=st.position_m, yaw_rad=st.yaw_rad)
        if self.mode is Mode.OFFBOARD and self._offboard is not None:  # (first: what a stream of setpoints flies)
            return self._offboard_target(st)
        if self.mode is Mode.TAKEOFF:
            alt = home[2] + self._takeoff_alt_m
            hx, hy, _ = self._hold_point
            if st.position_m[2] >= alt - 0.05 and not st.on_ground:
                self._hold_point = (hx, hy, alt)
                self._say(6, "takeoff complete")
                if self.ardupilot:  # ArduCopter hovers in GUIDED, ready for targets
                    self._offboard = Setpoint(position_m=self._hold_point, yaw_rad=self._hold_yaw)
                    self._offboard_times = [st.t_s]
                    self._set_mode(Mode.OFFBOARD)
                else:
                    self._set_mode(Mode.HOLD)
                    self._hold_point = (hx, hy, alt)
                    self._braking = False
                return Setpoint(position_m=self._hold_point, yaw_rad=self._hold_yaw)
            return Setpoint(position_m=(hx, hy, alt), yaw_rad=self._hold_yaw, max_climb_m_s=p["MPC_TKO_SPEED"])
        if self.mode is Mode.LAND and not self.position_valid:  # no position: a level descent (PX4's Descend)
            return Setpoint(attitude=AttitudeSetpoint(attitude_rad=(0.0, 0.0, self._hold_yaw),
                                                      climb_m_s=-p["MPC_LAND_SPEED"]))
        if self.mode is Mode.LAND:
            hx, hy, _ = self._hold_point
            return Setpoint(position_m=(hx, hy, None), velocity_m_s=(None, None, -p["MPC_LAND_SPEED"]),
                            yaw_rad=self._hold_yaw)
        if self.mode is Mode.RTL:
            return self._rtl(st)
        if self.mode is Mode.ORBIT and self.orbit_state is not None:
            point, velocity, acceleration, yaw = self.orbit_state.target(st.t_s, st.position_m, st.yaw_rad)
            return Setpoint(position_m=point, velocity_m_s=velocity, acceleration_m_s2=acceleration, yaw_rad=yaw)
        if self.mode is Mode.FOLLOW:
            return self._follow_setpoint(st)
        if self.mode in MANUAL_MODES and (self.mode is not Mode.POSITION or self._sticks_fresh()):
            return self._stick_target(st)
        if (self.ardupilot and self.mode is Mode.HOLD and self._sticks_fresh() and self.sticks is not None
                and not self.sticks.centred(p)):  # ArduCopter's LOITER flies the sticks
            self._hold_point = st.position_m
            self._hold_yaw = st.yaw_rad
            self._braking = True  # once the sticks centre: brake, then hold where it stopped
            return self._stick_target(st)
        if self.mode is Mode.MISSION:
            nav = self.navigator.update(st.t_s, st.position_m, st.yaw_rad, st.on_ground, home, p, self._set_home,
                                        st.velocity_m_s)
            if nav is Handover.RETURN:
                self._set_mode(Mode.RTL)
                return self._rtl(st)
            px, py, pz = nav.position_m
            if nav.velocity_m_s is not None:  # a moving target (a loiter's circle)
                return Setpoint(position_m=(px, py, pz), velocity_m_s=nav.velocity_m_s,
                                acceleration_m_s2=nav.acceleration_m_s2, yaw_rad=nav.yaw_rad)
            return Setpoint(position_m=(px, py, pz),
                            velocity_m_s=(None, None, -nav.descend_m_s if nav.descend_m_s is not None else None),
                            yaw_rad=nav.yaw_rad, max_speed_xy_m_s=nav.max_speed_xy_m_s,
                            max_climb_m_s=nav.max_climb_m_s)
        if self.mode in (Mode.OFFBOARD, Mode.GUIDED_NOGPS) and self._offboard is not None:
            return self._offboard_target(st)
        if self._braking:
            if math.hypot(*st.velocity_m_s) > BRAKE_SPEED_M_S / 3:
                return Setpoint(velocity_m_s=(0.0, 0.0, 0.0), yaw_rad=self._hold_yaw)
            self._braking = False
            self._hold_point = st.position_m
        return Setpoint(position_m=self._hold_point, yaw_rad=self._hold_yaw)

    def _offboard_target(self, st: VehicleState) -> Setpoint:
        """The offboard setpoint, its acceleration-only parts integrated into a velocity."""
        sp = self._offboard
        assert sp is not None
        if sp.attitude is not None:
            return sp
        horizontal, vertical = _acceleration_parts(sp)
        if not (horizontal or vertical):
            self._acc_velocity = None
            return sp
        p = self.params
        if self._acc_velocity is None or self._acc_t is None:
            # from the velocity of the target flown so far (0 after a position target): the
            # reference's, not the vehicle's, so a hover's small transients do not become a drift
            self._acc_velocity = [v if v is not None else 0.0 for v in self.target.velocity_m_s]
            self._acc_t = st.t_s
        dt = max(0.0, st.t_s - self._acc_t)
        self._acc_t = st.t_s
        v = self._acc_velocity
        ax, ay, az = sp.acceleration_m_s2
        if horizontal:
            v[0] += ax * dt
            v[1] += ay * dt
            speed = math.hypot(v[0], v[1])
            if speed > p["MPC_XY_CRUISE"]:
                v[0] *= p["MPC_XY_CRUISE"] / speed
                v[1] *= p["MPC_XY_CRUISE"] / speed
        if vertical:
            v[2] = min(max(v[2] + az * dt, -p["MPC_Z_VEL_MAX_DN"]), p["MPC_Z_VEL_MAX_UP"])
        vx, vy, vz = sp.velocity_m_s
        return dataclasses.replace(sp, velocity_m_s=(v[0] if horizontal else vx, v[1] if horizontal else vy,
                                                     v[2] if vertical else vz))

    def _rtl_destination(self, here: tuple[float, float, float]) -> tuple[float, float]:
        """Where a return goes (PX4's RTL_TYPE 0, ArduPilot's rally points): the closest of
        home and the rally points, horizontally; said once per return."""
        hx, hy, _ = self.home_m
        p = self.params
        home = (math.hypot(here[0] - hx, here[1] - hy), hx, hy, "home")
        rally = []
        geo = self.navigator.geo
        if geo is not None:
            limit_m = p["RALLY_LIMIT_KM"] * 1000.0
            for item in self.plans.items(PlanType.RALLY):
                rx, ry, _ = geo.nwu_from_lla(item.lat_deg, item.lon_deg, geo.origin_lla[2])
                d = math.hypot(here[0] - rx, here[1] - ry)
                if limit_m <= 0 or d <= limit_m:
                    rally.append((d, rx, ry, f"rally point {item.seq}"))
        places = [*rally, home] if p["RALLY_INCL_HOME"] or not rally else rally
        best = min(places)
        if best[3] != "home":
            self._say(6, f"return: to {best[3]}, {best[0]:.0f} m away (closer than home)")
        return best[1], best[2]

    def _rtl(self, st: VehicleState) -> Setpoint:
        p = self.params
        if self._rtl_dest is None:
            self._rtl_dest = self._rtl_destination(st.position_m)
        hx, hy = self._rtl_dest
        hz = self.home_m[2]
        x, y, z = st.position_m
        cruise_alt = max(z, hz + p["RTL_RETURN_ALT"])
        ceiling = self.fence.ceiling_m(p)
        if ceiling > 0:  # PX4 returns below the vertical geofence
            cruise_alt = min(cruise_alt, hz + ceiling)
        if self._rtl_phase == "climb":
            if z >= cruise_alt - 0.3 or math.hypot(x - hx, y - hy) < 1.0:
                self._rtl_phase = "return"
                self._rtl_alt = cruise_alt if math.hypot(x - hx, y - hy) >= 1.0 else z
            else:
                return Setpoint(position_m=(x, y, cruise_alt), yaw_rad=self._yaw())
        if self._rtl_phase == "return":
            if math.hypot(x - hx, y - hy) < 0.3:
                self._rtl_phase = "land"
                at_home = math.hypot(hx - self.home_m[0], hy - self.home_m[1]) < 0.01
                self._say(6, "return: landing at home" if at_home else "return: landing at the rally point")
            else:
                heading = math.atan2(hy - y, hx - x)
                return Setpoint(position_m=(hx, hy, self._rtl_alt), yaw_rad=heading)
        return Setpoint(position_m=(hx, hy, None), velocity_m_s=(None, None, -p["MPC_LAND_SPEED"]),
                        yaw_rad=self._yaw())



def _late(now_s: float, last_s: float, limit_s: float) -> bool:
    """More than ``limit_s`` since ``last_s`` by ``now_s``."""
    return now_s - last_s > limit_s


def _tilted(roll_rad: float, pitch_rad: float, fd_roll_deg: float, fd_pitch_deg: float) -> bool:
    """The failure detector's test: roll past FD_FAIL_R or pitch past FD_FAIL_P (degrees; 0 not looked at)."""
    roll, pitch = abs(math.degrees(roll_rad)), abs(math.degrees(pitch_rad))
    return (fd_roll_deg > 0 and roll > fd_roll_deg) or (fd_pitch_deg > 0 and pitch > fd_pitch_deg)


def _crashing(near_ground: bool, last_vz_m_s: float) -> bool:
    """The crash check: the ground met (within 0.2 m of it) faster than 2 m/s down (the last
    look's vertical speed, m/s up)."""
    return near_ground and last_vz_m_s < -2.0


def _battery_level(remaining: float, emergency: float, critical: float, low: float) -> int:
    """PX4's battery level of the charge reported: 0 fine, 1 low, 2 critical, 3 emergency."""
    return 3 if remaining < emergency else 2 if remaining < critical else 1 if remaining < low else 0


def _acceleration_parts(sp: Setpoint) -> tuple[bool, bool]:
    """Which parts (horizontal, vertical) of ``sp`` have neither a position nor a velocity."""
    if sp.attitude is not None:
        return False, False
    horizontal = sp.position_m[0] is None and sp.velocity_m_s[0] is None
    vertical = sp.position_m[2] is None and sp.velocity_m_s[2] is None
    return horizontal, vertical


def _acceleration_only(sp: Setpoint) -> bool:
    return any(_acceleration_parts(sp))


def _guided_stop(sp: Setpoint, yaw_rad: float) -> Setpoint | None:
    """ArduCopter's guided timeout of ``sp`` (None: nothing to stop, a position target): an
    attitude target becomes level with no climb, the heading kept; a velocity or acceleration
    becomes a zero velocity where no position is given, every feed-forward dropped."""
    if sp.attitude is not None:
        return Setpoint(attitude=AttitudeSetpoint(attitude_rad=(0.0, 0.0, yaw_rad), climb_m_s=0.0))
    moving = (any(v is not None for v in sp.velocity_m_s) or any(a != 0.0 for a in sp.acceleration_m_s2)
              or _acceleration_only(sp) or sp.yaw_rate_rad_s is not None)
    if not moving:
        return None
    return Setpoint(position_m=sp.position_m,
                    velocity_m_s=tuple(0.0 if x is None else None for x in sp.position_m),  # type: ignore[arg-type]
                    yaw_rad=sp.yaw_rad if sp.yaw_rad is not None else yaw_rad)
