"""The commander: arming, modes, takeoff, land, hold, return, offboard setpoints and the
failsafes, as PX4 does them. No MAVLink here: the MAVLink edge turns messages into these
calls, and a test or the ground-station library can make the same calls directly.

Frames: world north-west-up, SI units; altitudes are heights above home unless named
``_amsl``. Time is the simulated time handed to :meth:`Commander.update`.

Each call returns an :class:`Outcome`; refusals carry the reason a pilot should read.
Events (armed, mode change, failsafe, ...) queue up in :attr:`Commander.events` for the
edge to announce.
"""

from __future__ import annotations

import dataclasses
import enum
import math

from .modes import Mode
from .params import ParamSet


class Landed(enum.IntEnum):
    """MAV_LANDED_STATE values."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class Refusal(enum.Enum):
    DENIED = "denied"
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


@dataclasses.dataclass
class Setpoint:
    """A position, velocity, yaw or yaw-rate target; None fields are not used.

    Horizontal and vertical parts are independent: a setpoint may hold position in x, y
    and fly a velocity in z, for instance.
    """

    position_m: tuple[float | None, float | None, float | None] = (None, None, None)
    velocity_m_s: tuple[float | None, float | None, float | None] = (None, None, None)
    acceleration_m_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rad: float | None = None
    yaw_rate_rad_s: float | None = None
    #: climb / descent speed limits for this target (None: the MPC_* limits)
    max_climb_m_s: float | None = None
    max_descent_m_s: float | None = None


class Commander:
    def __init__(self, params: ParamSet, home_m: tuple[float, float, float], home_yaw_rad: float = 0.0) -> None:
        self.params = params
        self.home_m = home_m
        self.home_yaw_rad = home_yaw_rad
        self.mode = Mode.HOLD
        self.armed = False
        self.landed = Landed.ON_GROUND
        self.events: list[tuple[int, str]] = []  # (MAV_SEVERITY, text)
        self.target = Setpoint(position_m=home_m, yaw_rad=home_yaw_rad)
        self._state: VehicleState | None = None
        self._hold_point: tuple[float, float, float] = home_m
        self._hold_yaw = home_yaw_rad
        self._takeoff_alt_m = params["MIS_TAKEOFF_ALT"]
        self._takeoff_pending = False
        self._armed_at = 0.0
        self._has_flown = False
        self._landed_since: float | None = None
        self._offboard: Setpoint | None = None
        self._offboard_times: list[float] = []
        self._stream_start = -math.inf
        self._rtl_phase = "climb"
        self.home_changed = False
        #: ArduPilot's semantics where they differ from PX4's: GUIDED (our offboard) is
        #: entered at any time and flies the last target it was given (no loss failsafe); a
        #: takeoff ends in GUIDED; LAND may be selected on the ground and stays after disarming.
        self.ardupilot = False

    # -- helpers -------------------------------------------------------------------
    def _say(self, severity: int, text: str) -> None:
        self.events.append((severity, text))

    def _now(self) -> float:
        return self._state.t_s if self._state else 0.0

    def _here(self) -> tuple[float, float, float]:
        return self._state.position_m if self._state else self.home_m

    def _yaw(self) -> float:
        return self._state.yaw_rad if self._state else self.home_yaw_rad

    def _enter_hold(self) -> None:
        self._hold_point = self._here()
        self._hold_yaw = self._yaw()

    def _set_mode(self, mode: Mode) -> None:
        if mode is self.mode:
            return
        self.mode = mode
        if mode is Mode.HOLD or mode is Mode.POSITION:
            self._enter_hold()
        if mode is Mode.RTL:
            self._rtl_phase = "climb"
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
        self.armed = True
        self._armed_at = self._now()
        self._has_flown = False
        self._landed_since = None
        here = self._here()
        self.home_m = (here[0], here[1], here[2])
        self.home_yaw_rad = self._yaw()
        self.home_changed = True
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
        if mode is Mode.OFFBOARD and not self.ardupilot and not self.offboard_streaming:
            return Outcome.rejected("offboard refused: no setpoints streaming (at least 2 in the last second)")
        if mode is Mode.TAKEOFF:
            return self.takeoff(None)
        if mode is Mode.LAND and not self.armed and not self.ardupilot:
            return Outcome.denied("land refused: disarmed")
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
        self._hold_point = tuple(h if p is None else p for p, h in zip(position_m, here))  # type: ignore[assignment]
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

    def offboard_setpoint(self, setpoint: Setpoint) -> None:
        self._offboard = setpoint
        now = self._now()
        if not self._offboard_times or now - self._offboard_times[-1] > 1.0:
            self._stream_start = now  # a new stream
        self._offboard_times = [t for t in self._offboard_times if now - t <= 1.0] + [now]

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
            if self.mode is Mode.TAKEOFF:
                self.landed = Landed.TAKEOFF
            elif self.mode is Mode.LAND or (self.mode is Mode.RTL and self._rtl_phase == "land"):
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
                    self.mode = Mode.HOLD
            elif (not self._has_flown and self.mode is not Mode.TAKEOFF and p["COM_DISARM_PRFLT"] > 0
                  and now - self._armed_at >= p["COM_DISARM_PRFLT"]):
                self.armed = False
                self._say(5, "disarmed: no takeoff")
        else:
            self._landed_since = None
        # offboard loss
        if self.mode is Mode.OFFBOARD and self.armed and not self.ardupilot:
            last = self._offboard_times[-1] if self._offboard_times else -math.inf
            if now - last > p["COM_OF_LOSS_T"]:
                self._set_mode(Mode.HOLD)
                self._say(4, "failsafe: offboard setpoints lost, holding position")
        self.target = self._target(st)
        return self.target

    def _target(self, st: VehicleState) -> Setpoint:
        p = self.params
        home = self.home_m
        if not self.armed:
            return Setpoint(position_m=st.position_m, yaw_rad=st.yaw_rad)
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
                return Setpoint(position_m=self._hold_point, yaw_rad=self._hold_yaw)
            return Setpoint(position_m=(hx, hy, alt), yaw_rad=self._hold_yaw, max_climb_m_s=p["MPC_TKO_SPEED"])
        if self.mode is Mode.LAND:
            hx, hy, _ = self._hold_point
            return Setpoint(position_m=(hx, hy, None), velocity_m_s=(None, None, -p["MPC_LAND_SPEED"]),
                            yaw_rad=self._hold_yaw)
        if self.mode is Mode.RTL:
            return self._rtl(st)
        if self.mode is Mode.OFFBOARD and self._offboard is not None:
            return self._offboard
        return Setpoint(position_m=self._hold_point, yaw_rad=self._hold_yaw)

    def _rtl(self, st: VehicleState) -> Setpoint:
        p = self.params
        hx, hy, hz = self.home_m
        x, y, z = st.position_m
        cruise_alt = max(z, hz + p["RTL_RETURN_ALT"])
        if self._rtl_phase == "climb":
            if z >= cruise_alt - 0.3 or math.hypot(x - hx, y - hy) < 1.0:
                self._rtl_phase = "return"
                self._rtl_alt = cruise_alt if math.hypot(x - hx, y - hy) >= 1.0 else z
            else:
                return Setpoint(position_m=(x, y, cruise_alt), yaw_rad=self._yaw())
        if self._rtl_phase == "return":
            if math.hypot(x - hx, y - hy) < 0.3:
                self._rtl_phase = "land"
                self._say(6, "return: landing at home")
            else:
                heading = math.atan2(hy - y, hx - x)
                return Setpoint(position_m=(hx, hy, self._rtl_alt), yaw_rad=heading)
        return Setpoint(position_m=(hx, hy, None), velocity_m_s=(None, None, -p["MPC_LAND_SPEED"]),
                        yaw_rad=self._yaw())

