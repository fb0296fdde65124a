"""The simulated vehicle: plant, controller, reference shaper and commander in one object.

It advances in lock-step (:meth:`SimVehicle.advance`); a clock (real time, scaled, or a
caller) decides when. Everything is in the inside frame (world north-west-up, SI units);
the MAVLink edge converts.
"""

from __future__ import annotations

import math

import numpy as np

from sim import dynamics
from sim.disturbance import NONE
from sim.errors import ConfigError
from sim.scenarios import Scenario
from sim.state import N_R, N_S, R, X
from sim.vehicle import PAPER_VEHICLE, VP, Vehicle

from ..control import closed_loop, controller, shaping
from ..control.controller import CS, Status
from ..control.params import DEFAULTS, SPEC_BY_NAME, ParamSet
from . import attitude_input
from .attitude_input import AttitudeSetpoint
from .battery import Battery
from .commander import Commander, Outcome, Setpoint, VehicleState
from .failures import FailureType, FailureUnit, SimFailures

DT_S = closed_loop.DT_S
#: an injected "GPS wrong" fault puts the fix this far north (m) of the truth
GPS_WRONG_OFFSET_M = 20.0
#: the arrays the compiled loop (:func:`fcu.control.closed_loop.fly_target`) flies, in its order
KERNEL_ARRAYS = ("x", "vp", "dp", "cp", "cs", "sh", "target", "lim", "ref", "last_v", "status", "bat")


#: the target array's slots as plain ints (an IntEnum member costs a lookup per use)
(_TG_POS_XY, _TG_POS_Z, _TG_VEL_XY, _TG_VEL_Z, _TG_YAW, _TG_YAW_RATE, _TG_X, _TG_Y, _TG_Z, _TG_VX, _TG_VY, _TG_VZ,
 _TG_AX, _TG_AY, _TG_AZ, _TG_PSI, _TG_DPSI) = (int(shaping.TG[n]) for n in (
    "POS_XY", "POS_Z", "VEL_XY", "VEL_Z", "YAW", "YAW_RATE", "X", "Y", "Z", "VX", "VY", "VZ", "AX", "AY", "AZ", "PSI",
    "DPSI"))

#: the slots read every 10 ms, as plain ints
(_X_PX, _X_PY, _X_PZ, _X_VX, _X_VY, _X_VZ, _X_PHI, _X_THETA, _X_PSI, _X_DPHI, _X_DTHETA, _X_DPSI) = (
    int(X[n]) for n in ("PX", "PY", "PZ", "VX", "VY", "VZ", "PHI", "THETA", "PSI", "DPHI", "DTHETA", "DPSI"))
(_R_X, _R_Y, _R_Z, _R_VX, _R_VY, _R_VZ, _R_AX, _R_AY, _R_AZ) = (int(R[n]) for n in (
    "X", "Y", "Z", "VX", "VY", "VZ", "AX", "AY", "AZ"))
_X_W1, _X_W4 = int(X.W1), int(X.W4)
_CS_ARMED, _CS_ON_GROUND, _CS_ATT_MODE = int(CS.ARMED), int(CS.ON_GROUND), int(CS.ATT_MODE)
_CS_FAILSAFE = int(CS.FAILSAFE)
_VP_GPS_FAULT = int(VP.GPS_FAULT)


class Clock:
    """The simulated clock, in 1 ms ticks: a vehicle's own, or the one a fleet's share.

    ``poked``: the vehicles on this clock poked since the fleet last looked (a fleet
    updates only those between their slots, rather than asking every vehicle each tick)."""

    __slots__ = ("poked", "ticks")

    def __init__(self, ticks: int = 0) -> None:
        self.ticks = ticks
        self.poked: list[SimVehicle] = []

    @property
    def t_s(self) -> float:
        """Simulated time since the start (s)."""
        return self.ticks * DT_S


class SimVehicle:
    """One simulated quadrotor with its flight controller."""

    #: in steady offboard flight, the commander's update of a slot made as
    #: :meth:`Commander.steady_update` makes it, without its full pass (a test turns it off to compare)
    steady_slots = True

    def __init__(
        self,
        scenario: Scenario | None = None,
        params: ParamSet = DEFAULTS,
        vehicle: Vehicle | None = None,
        yaw_rad: float = 0.0,
    ) -> None:
        """``yaw_rad``: the heading at spawn, without a scenario (a scenario gives its own)."""
        if scenario is not None:
            self.vehicle = scenario.plant_vehicle
            position = scenario.initial_position_m
            attitude = scenario.initial_attitude_rad
            self.dp = scenario.disturbance.to_array()
            nominal = scenario.vehicle
        else:
            self.vehicle = vehicle or PAPER_VEHICLE.with_rotor_limits(1.8)
            position = (0.0, 0.0, self.vehicle.ground_z_m)
            attitude = (0.0, 0.0, dynamics.wrap_pi(yaw_rad))
            self.dp = NONE.to_array()
            nominal = self.vehicle
        untouched = all(params[k] == DEFAULTS[k] for k in ("MIX_W_MIN", "MIX_W_MAX"))
        self.params = params.matching(nominal) if untouched else params  # the mixer knows the rotors
        self.vp = self.vehicle.to_array()
        self.x = dynamics.initial_state(position_m=position, attitude_rad=attitude)
        self.cp = self.params.to_array()
        self.cs = controller.new_state()
        self.sh = np.zeros(shaping.N_SH)
        self.target = np.zeros(shaping.N_TG)
        self.lim = np.zeros(shaping.N_LIM)
        self._limits_for: tuple[ParamSet, tuple | None] | None = None  # what self.lim was written for
        self._target_for: Setpoint | None = None  # the position setpoint self.target holds (None: none yet)
        self.ref = np.zeros(N_R)
        self.last_v = np.zeros(3)
        self.status = np.zeros(2, dtype=np.int64)
        self.clock = Clock()  # a fleet's vehicles share one (:meth:`bind`)
        self._booked_ticks = 0  # the tick the battery and the failsafe were last booked at
        self.poked = False  # the commander updates at the next tick, not at the next 10 ms
        #: where the vehicle's 10 ms grid lies (0-9 ticks after each 10 ms of the clock): a
        #: real-time fleet spreads its vehicles' work over the 10 ms (:class:`fcu.vehicle.fleet.VehicleFleet`)
        self.phase_ticks = 0
        #: the commander's period in ticks: 10 (100 Hz); a fleet may run its commanders at 50 Hz (20)
        self.slot_ticks = 10
        self.battery = Battery()
        self._configure_battery()
        self.battery.update((0.0, 0.0, 0.0, 0.0), 0.0)  # its voltage at rest
        self.commander = Commander(self.params, home_m=position, home_yaw_rad=attitude[2])
        self.sim_failures = SimFailures(self.commander.failures)  # ArduPilot's SIM_ view of them
        self._sample = np.empty(N_S)
        self._estimated = np.empty(N_S)
        shaping.reset(self.sh, *position, 0.0, 0.0, 0.0, attitude[2])
        self.ref[:] = self.sh[:N_R]
        self._set_limits()
        self.commander.update(self.vehicle_state())  # the commander knows the vehicle from t = 0

    # -- parameters ---------------------------------------------------------------
    def set_param(self, name: str, value: float) -> ParamSet:
        """Set one parameter (validated; effective at the next tick)."""
        if name not in SPEC_BY_NAME:
            raise ConfigError(f"unknown parameter {name!r}")
        if name == "CTL_TYPE" and self.armed and value != self.params[name]:
            raise ConfigError("CTL_TYPE (the controller) changes only while disarmed")
        params = self.params.replace(**{name: value})
        self.params = params
        self.cp[:] = params.to_array()
        self.commander.params = params
        self._set_limits()
        self._configure_battery()
        return params

    def _configure_battery(self) -> None:
        self.battery.configure(self.params, self.vehicle.mass_kg * self.vehicle.gravity_m_s2,
                               self.vehicle.thrust_coeff_n_s2)

    @property
    def bat(self) -> np.ndarray:
        """The battery's array (:mod:`sim.battery`), which the compiled loop drains."""
        return self.battery.state

    @bat.setter
    def bat(self, state: np.ndarray) -> None:
        self.battery.state = state

    def _set_limits(self, target: Setpoint | None = None) -> None:
        p = self.params
        # the limits change with the parameters (a new ParamSet) and the target's own limits
        # only: written again then, not every 10 ms
        key = None if target is None else (
            target.max_climb_m_s, target.max_descent_m_s, target.manual, target.max_speed_xy_m_s)
        if self._limits_for is not None and self._limits_for[0] is p and self._limits_for[1] == key:
            return
        self._limits_for = (p, key)
        lim = self.lim
        up = p["MPC_Z_VEL_MAX_UP"]
        down = p["MPC_Z_VEL_MAX_DN"]
        if target is not None and target.max_climb_m_s is not None:
            up = min(up, target.max_climb_m_s)
        if target is not None and target.max_descent_m_s is not None:
            down = min(down, target.max_descent_m_s)
        cruise = p["MPC_XY_CRUISE"]
        manual = target is not None and target.manual
        if manual:
            cruise = p["MPC_VEL_MANUAL"]
        if target is not None and target.max_speed_xy_m_s is not None:
            cruise = min(cruise, target.max_speed_xy_m_s)
        lim[shaping.LIM.CRUISE_XY] = cruise
        lim[shaping.LIM.VEL_UP] = up
        lim[shaping.LIM.VEL_DN] = down
        lim[shaping.LIM.ACC_XY] = p["MPC_ACC_HOR"]
        lim[shaping.LIM.ACC_UP] = p["MPC_ACC_UP_MAX"]
        lim[shaping.LIM.ACC_DN] = p["MPC_ACC_DOWN_MAX"]
        lim[shaping.LIM.JERK] = p["MPC_JERK_AUTO"]
        lim[shaping.LIM.TILT] = math.radians(p["MPC_TILTMAX_AIR"])
        lim[shaping.LIM.YAW_RATE] = math.radians(p["MPC_MAN_Y_MAX"] if manual else p["MPC_YAWRAUTO_MAX"])
        lim[shaping.LIM.YAW_ACC] = math.radians(p["MPC_YAWRAUTO_ACC"])
        lim[shaping.LIM.YAW_JERK] = math.radians(p["SHP_YAW_JERK"])
        lim[shaping.LIM.SHAPING] = p["SHP_ENABLE"]

    # -- state -----------------------------------------------------------------------
    @property
    def position_m(self) -> tuple[float, float, float]:
        x = self.x
        return (x.item(_X_PX), x.item(_X_PY), x.item(_X_PZ))

    @property
    def velocity_m_s(self) -> tuple[float, float, float]:
        x = self.x
        return (x.item(_X_VX), x.item(_X_VY), x.item(_X_VZ))

    def _estimate(self) -> list[float]:
        """The state as the vehicle estimates it (a sample without noise, as Python floats):
        the truth, but with an injected GPS fault (stuck, wrong) on the horizontal position
        and velocity."""
        if self.vp.item(_VP_GPS_FAULT) == 0.0:  # no fault: the truth (no kernel call per read)
            return self.x[:N_S].tolist()
        s = self._estimated
        s[:] = self.x[:N_S]
        dynamics.gps_fault(self.vp, s)
        return s.tolist()

    @property
    def estimated_position_m(self) -> tuple[float, float, float]:
        return self.estimated_position_velocity()[0]

    @property
    def estimated_velocity_m_s(self) -> tuple[float, float, float]:
        return self.estimated_position_velocity()[1]

    def estimated_position_velocity(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """:attr:`estimated_position_m` and :attr:`estimated_velocity_m_s` from one estimate."""
        s = self._estimate()
        return (s[_X_PX], s[_X_PY], s[_X_PZ]), (s[_X_VX], s[_X_VY], s[_X_VZ])

    @property
    def attitude_rad(self) -> tuple[float, float, float]:
        x = self.x
        return (x.item(_X_PHI), x.item(_X_THETA), x.item(_X_PSI))

    @property
    def euler_rates_rad_s(self) -> tuple[float, float, float]:
        x = self.x
        return (x.item(_X_DPHI), x.item(_X_DTHETA), x.item(_X_DPSI))

    @property
    def rotor_speeds_rad_s(self) -> tuple[float, float, float, float]:
        return tuple(self.x[_X_W1 : _X_W4 + 1].tolist())  # type: ignore[return-value]

    @property
    def on_ground(self) -> bool:
        return self.cs.item(_CS_ON_GROUND) != 0.0 or not self.armed

    @property
    def armed(self) -> bool:
        return self.cs.item(_CS_ARMED) != 0.0

    @property
    def failsafe(self) -> bool:
        return self.cs.item(_CS_FAILSAFE) != 0.0

    def vehicle_state(self) -> VehicleState:
        x = self.x.tolist()  # Python floats: one conversion, not one per field
        # the commander knows what the estimate says (without a GPS fault: the truth)
        s = x if self.vp.item(_VP_GPS_FAULT) == 0.0 else self._estimate()
        cs = self.cs
        return self._state_of(x, s, self.ref.tolist(), cs.item(_CS_ARMED), cs.item(_CS_ON_GROUND),
                              self.battery.remaining, self.clock.ticks)

    def _state_of(self, x: list[float], s: list[float], ref: list[float], armed_flag: float, on_ground_flag: float,
                  remaining: float, ticks: int) -> VehicleState:
        """The commander's view of plant state ``x`` (``s`` its estimate), reference ``ref``,
        the controller's armed and on-ground flags and the battery's level, at ``ticks``."""
        on_ground, near_ground = self._ground_of(x, armed_flag, on_ground_flag)
        return VehicleState(
            t_s=ticks * DT_S,
            position_m=(s[_X_PX], s[_X_PY], s[_X_PZ]),
            velocity_m_s=(s[_X_VX], s[_X_VY], s[_X_VZ]),
            yaw_rad=x[_X_PSI],
            armed=armed_flag != 0.0,
            on_ground=on_ground,
            reference_m=(ref[_R_X], ref[_R_Y], ref[_R_Z]),
            reference_velocity_m_s=(ref[_R_VX], ref[_R_VY], ref[_R_VZ]),
            reference_acceleration_m_s2=(ref[_R_AX], ref[_R_AY], ref[_R_AZ]),
            roll_rad=x[_X_PHI],
            pitch_rad=x[_X_THETA],
            near_ground=near_ground,
            battery_remaining=remaining,
        )

    def _ground_of(self, x: list[float], armed_flag: float, on_ground_flag: float) -> tuple[bool, bool]:
        """Whether plant state ``x`` is on the ground (armed: the controller's flag; else at rest
        on it) and near it (within 0.2 m: a crash's and a landing's test)."""
        ground = self.vehicle.ground_z_m
        pz = x[_X_PZ]
        on_ground = on_ground_flag != 0.0 if armed_flag != 0.0 else pz <= ground + 1e-9 and abs(x[_X_VZ]) < 1e-6
        return on_ground, pz <= ground + 0.2

    def inject_failure(self, unit: int, kind: int, instance: int) -> Outcome:
        """MAV_CMD_INJECT_FAILURE: the commander's record, and the plant's rotors (a motor off
        gives no thrust and no torque)."""
        outcome = self.commander.inject_failure(unit, kind, instance)
        self._sync_failures()
        return outcome

    def set_sim_failure(self, name: str, value: float) -> None:
        """An ArduPilot SITL SIM_ failure parameter (:class:`fcu.vehicle.failures.SimFailures`;
        no SYS_FAILURE_EN needed, as SITL's are always there). ValueError: not simulated."""
        changes = self.sim_failures.injections(name, value)
        failures = self.commander.failures
        for unit, kind, instance in changes:
            if failures.active.get((unit, instance), FailureType.OK) is not kind:
                self.commander.apply_failure(unit, kind, instance)
        self._sync_failures()

    def _sync_failures(self) -> None:
        """The plant's side of the failures: the rotors, the GPS fault, the battery's reading."""
        failures = self.commander.failures
        off = failures.motors_off()
        for i in range(4):
            self.vp[VP.MOTOR_OK1 + i] = 0.0 if i + 1 in off else 1.0
        gps = failures.active.get((FailureUnit.SENSOR_GPS, 0))
        fault = {FailureType.STUCK: 1.0, FailureType.WRONG: 2.0}.get(gps, 0.0)  # type: ignore[arg-type]
        if fault != self.vp[VP.GPS_FAULT]:
            x, y, _ = self.position_m
            vx, vy, _ = self.velocity_m_s
            # stuck at what it said last; wrong by GPS_WRONG_OFFSET_M to the north
            values = (x, y, vx, vy) if fault == 1.0 else (GPS_WRONG_OFFSET_M, 0.0, 0.0, 0.0)
            self.vp[VP.GPS_FAULT] = fault
            self.vp[VP.GPS_X : VP.GPS_VY + 1] = values
        wrong = failures.active.get((FailureUnit.SYSTEM_BATTERY, 0)) is FailureType.WRONG
        # a wrong battery reads just below the critical level (PX4's simulated battery failure)
        self.battery.reported_override = self.params["BAT_CRIT_THR"] - 0.01 if wrong else None

    # -- time --------------------------------------------------------------------------
    def advance(self, seconds: float) -> None:
        """Fly ``seconds`` of simulated time (whole 1 ms ticks). The commander updates on the
        10 ms grid of simulated time, and at the next tick after :meth:`poke`."""
        n_total = int(round(seconds / DT_S))
        clock = self.clock
        clock.poked.clear()  # (its own clock: the poke is in self.poked)
        while n_total > 0:
            n = min(n_total, self.ticks_to_slot_end())  # chunks end on the 10 ms grid
            self.before_ticks()
            closed_loop.fly_target(
                self.x, self.vp, self.dp, self.cp, self.cs, self.sh, self.target, self.lim,
                clock.t_s, DT_S, n, self.ref, self.last_v, self.status, self.battery.state, self.booking_s(n),
            )
            clock.ticks += n
            self.after_ticks()
            n_total -= n

    def ticks_to_slot_end(self) -> int:
        """Ticks from now to the end of the commander's slot (10 ms, or what
        :attr:`slot_ticks` says) on the vehicle's grid."""
        return self.slot_ticks - (self.clock.ticks - self.phase_ticks) % self.slot_ticks

    def poke(self) -> None:
        """Something changed what the commander decides (a setpoint, a command arrived):
        it updates at the next tick rather than at the next 10 ms."""
        if not self.poked:  # (so each vehicle is on its clock's list once)
            self.poked = True
            self.clock.poked.append(self)

    def kernel_arrays(self) -> dict[str, np.ndarray]:
        """The arrays the compiled loop flies, by attribute name (a fleet stacks them into
        rows of its own arrays and gives each vehicle its rows back: :meth:`bind`)."""
        return {name: getattr(self, name) for name in KERNEL_ARRAYS}

    def bind(self, rows: dict[str, np.ndarray], clock: Clock) -> None:
        """Fly from ``rows`` from now on: views with the same shape, filled with this
        vehicle's values here (every write of the vehicle is in place, so the views stay);
        keep the time of ``clock``, which must be at this vehicle's tick."""
        if clock.ticks != self.ticks:
            raise ValueError(f"bind: the clock is at tick {clock.ticks}, the vehicle at {self.ticks}")
        self.clock = clock
        if self.poked:
            clock.poked.append(self)
        for name, row in rows.items():
            own = getattr(self, name)
            if row.shape != own.shape:
                raise ValueError(f"bind: {name} has shape {row.shape}, not {own.shape}")
            row[...] = own
            setattr(self, name, row)

    def before_ticks(self) -> None:
        """The work before the compiled loop flies ticks: on the 10 ms grid, or when poked,
        the commander's update and the target it gives."""
        if (self.clock.ticks - self.phase_ticks) % self.slot_ticks == 0 or self.poked:
            self.poked = False
            self._update_commander()

    def booking_s(self, n: int) -> float:
        """How long the compiled loop drains the battery at the end of the next ``n`` ticks:
        the time since the last booking when they end a commander slot (10 ms, or what
        :attr:`slot_ticks` says), else -1 (no booking)."""
        end = self.clock.ticks + n
        if (end - self.phase_ticks) % self.slot_ticks:
            return -1.0
        return (end - self._booked_ticks) * DT_S

    def after_ticks(self) -> None:
        """The work after the compiled loop flew (and the clock moved on): at the end of a
        commander slot, the controller's failsafe told to the commander (the loop has drained
        the battery: :meth:`booking_s`)."""
        ticks = self.clock.ticks
        if (ticks - self.phase_ticks) % self.slot_ticks == 0:
            self.commander.controller_failsafe(self.failsafe)
            self._booked_ticks = ticks

    @property
    def ticks(self) -> int:
        """1 ms ticks flown since the start."""
        return self.clock.ticks

    @property
    def t_s(self) -> float:
        """Simulated time since the start (s)."""
        return self.clock.t_s

    def _update_commander(self) -> None:
        cmd = self.commander
        if (self.steady_slots and cmd.offboard_flying and self.vp.item(_VP_GPS_FAULT) == 0.0
                and self.cs.item(_CS_ATT_MODE) == 0.0):
            target = self._steady_update()
            if target is not None:
                self._write_target(target)  # (a position on every axis: no leash to keep)
                return
        was_armed = self.armed
        target = cmd.update(self.vehicle_state())
        if cmd.armed and not was_armed:
            dynamics.sense(self.x, self.vp, self._sample)
            controller.arm(self.cp, self.cs, self._sample, cmd.home_m[2], True)
            shaping.reset(self.sh, *self.position_m, 0.0, 0.0, 0.0, float(self.x[X.PSI]))
        elif was_armed and not cmd.armed:
            controller.disarm(self.cs)
        if not cmd.armed:
            shaping.reset(self.sh, *self.position_m, *self.velocity_m_s, float(self.x[X.PSI]))
        self._write_target(target)
        self._leash()

    def _steady_update(self) -> Setpoint | None:
        """The commander's update as :meth:`Commander.steady_update` makes it in steady
        offboard flight (the state of this moment given as it is read, made only if the
        commander asks for it); None: not steady, the full update to be made."""
        x = self.x.tolist()
        cs = self.cs
        armed_flag, on_ground_flag = cs.item(_CS_ARMED), cs.item(_CS_ON_GROUND)
        on_ground, near_ground = self._ground_of(x, armed_flag, on_ground_flag)
        remaining = self.battery.remaining
        ticks = self.clock.ticks
        ref = self.ref.tolist()
        return self.commander.steady_update(
            ticks * DT_S, on_ground, near_ground, x[_X_PHI], x[_X_THETA], x[_X_VZ], remaining,
            lambda: self._state_of(x, x, ref, armed_flag, on_ground_flag, remaining, ticks))

    def _leash(self) -> None:
        """A velocity setpoint's integrated reference may not run away from the vehicle (held
        back by wind, a limit, a slow climb): it is kept within MPC_XY_ERR_MAX horizontally
        and SHP_Z_LEASH vertically of the vehicle."""
        tg = self.target.tolist()
        velocity_xy = tg[_TG_VEL_XY] != 0.0 and tg[_TG_POS_XY] == 0.0
        velocity_z = tg[_TG_VEL_Z] != 0.0 and tg[_TG_POS_Z] == 0.0
        if not (velocity_xy or velocity_z):
            return
        sh = self.sh  # its first entries are the reference, laid out as R
        x, y, z = self.position_m
        if velocity_xy:
            dx = sh[R.X] - x
            dy = sh[R.Y] - y
            d = math.hypot(dx, dy)
            leash = self.params["MPC_XY_ERR_MAX"]
            if d > leash:
                sh[R.X] = x + dx * leash / d
                sh[R.Y] = y + dy * leash / d
        if velocity_z:
            dz = sh[R.Z] - z
            leash = self.params["SHP_Z_LEASH"]
            if abs(dz) > leash:
                sh[R.Z] = z + math.copysign(leash, dz)

    def _write_target(self, sp: Setpoint) -> None:
        if sp.attitude is not None:
            sp = self._attitude_input(sp.attitude, sp.manual)
            self._target_for = None
        elif self.cs.item(_CS_ATT_MODE) != 0.0:  # back from the attitude input: position control from here
            controller.command_attitude(self.cp, self.cs, 0, 0.0, 0.0, 0.0, 0.0, 0.0)
            shaping.reset(self.sh, *self.position_m, *self.velocity_m_s, float(self.x[X.PSI]))
        elif sp is self._target_for or sp == self._target_for:
            # the target the array holds already (only this method writes it): its limits may
            # still change with the parameters
            self._set_limits(sp)
            return
        else:
            self._target_for = sp
        tg = [0.0] * shaping.N_TG  # built as a list, written to the array at once
        px, py, pz = sp.position_m
        vx, vy, vz = sp.velocity_m_s
        # position and velocity may both be given: the velocity is then the feed-forward
        # (the shaper holds the position to first order with it when shaping is off)
        if px is not None and py is not None:
            tg[_TG_POS_XY] = 1.0
            tg[_TG_X] = px
            tg[_TG_Y] = py
        if vx is not None and vy is not None:
            tg[_TG_VEL_XY] = 1.0
            tg[_TG_VX] = vx
            tg[_TG_VY] = vy
        if pz is not None:
            tg[_TG_POS_Z] = 1.0
            tg[_TG_Z] = pz
        if vz is not None:
            tg[_TG_VEL_Z] = 1.0
            tg[_TG_VZ] = vz
        tg[_TG_AX], tg[_TG_AY], tg[_TG_AZ] = sp.acceleration_m_s2
        if sp.yaw_rad is not None:
            tg[_TG_YAW] = 1.0
            tg[_TG_PSI] = sp.yaw_rad
        elif sp.yaw_rate_rad_s is not None:
            tg[_TG_YAW_RATE] = 1.0
            tg[_TG_DPSI] = sp.yaw_rate_rad_s
        self.target[:] = tg
        self._set_limits(sp)

    def _attitude_input(self, sp: AttitudeSetpoint, manual: bool) -> Setpoint:
        """Give the controller an attitude setpoint (:mod:`fcu.vehicle.attitude_input`); the
        shaper's target that goes with it: the yaw, and the height or climb rate."""
        cs = self.cs
        flying = cs[CS.ATT_MODE] != 0.0
        flown = (float(cs[CS.ATT_PHI]) if flying else float(self.x[X.PHI]),
                 float(cs[CS.ATT_THETA]) if flying else float(self.x[X.THETA]), float(self.sh[R.PSI]))
        cmd = attitude_input.command(sp, self.params, flown)
        controller.command_attitude(self.cp, cs, cmd.mode, cmd.phi_rad, cmd.theta_rad, cmd.dphi_rad_s,
                                    cmd.dtheta_rad_s, cmd.u1_n)
        x, y, _ = self.position_m
        climb = cmd.climb_m_s if cmd.climb_m_s is not None else 0.0
        return Setpoint(position_m=(x, y, None), velocity_m_s=(None, None, climb), yaw_rad=cmd.yaw_rad,
                        yaw_rate_rad_s=cmd.yaw_rate_rad_s if cmd.yaw_rad is None else None, manual=manual)

    @property
    def controller_status(self) -> Status:
        return Status(int(self.status[0]))


def warm_up(params: ParamSet = DEFAULTS) -> None:
    """Compile (or load from the cache) every kernel a vehicle runs, on a scratch vehicle, so
    that a vehicle served afterwards answers from its first heartbeat on (a cold cache takes
    about 15 s on a 2-core machine; a ground tool that sees heartbeats would time out)."""
    scratch = SimVehicle(params=params)
    scratch.advance(10 * DT_S)
    shaping.stop_distance(1.0, 0.0, 1.0, 1.0, 1.0)  # the geofence's prediction
    dynamics.wrap_pi(0.0)  # the spawn heading's wrap

