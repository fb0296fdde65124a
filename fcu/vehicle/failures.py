"""Failure injection (MAV_CMD_INJECT_FAILURE), with PX4's units and types: which failures are
active, and which of them this vehicle can simulate. Plain Python.

PX4 takes the command only with ``SYS_FAILURE_EN`` 1 (else DENIED). Simulated here:

* ``SENSOR_GPS`` OFF: no fix (GPS_RAW_INT), the GPS unhealthy (SYS_STATUS); after
  ``EKF2_NOAID_TOUT`` without it the position estimate is invalid and the commander reacts
  as PX4 does (:meth:`fcu.vehicle.commander.Commander`'s position-loss failsafe);
* ``SENSOR_GPS`` STUCK and WRONG: the fix freezes (position and velocity as they were) or
  moves 20 m north of the truth, and the estimate follows it (the controller, the commander
  and the telemetry see it; no consistency check rejects it): a vehicle holding over a
  wrong fix flies 20 m south, one on a stuck fix flies blind;
* ``SENSOR_BARO`` and ``SENSOR_MAG`` OFF: reported unhealthy; PX4 flies on (the GPS height,
  the GPS course), and so does this vehicle;
* ``SYSTEM_MOTOR`` OFF, instance 1-4 (0: every motor): the rotor gives no thrust and no
  torque (the plant's rotor spins down);
* ``SYSTEM_BATTERY`` WRONG: the battery reads just below ``BAT_CRIT_THR`` (its low-battery
  failsafe follows, ``COM_LOW_BAT_ACT``);
* beyond PX4, which answers UNSUPPORTED for them: ``SYSTEM_RC_SIGNAL`` OFF (sticks are
  ignored: the stick-loss failsafe follows) and ``SYSTEM_MAVLINK_SIGNAL`` OFF (setpoints are
  ignored: the offboard-loss failsafe follows).

Type OK ends a failure. Any other unit or type: UNSUPPORTED, with the reason.
"""

from __future__ import annotations

import dataclasses
import enum
import math


class FailureUnit(enum.IntEnum):
    """MAVLink's FAILURE_UNIT."""

    SENSOR_GYRO = 0
    SENSOR_ACCEL = 1
    SENSOR_MAG = 2
    SENSOR_BARO = 3
    SENSOR_GPS = 4
    SENSOR_OPTICAL_FLOW = 5
    SENSOR_VIO = 6
    SENSOR_DISTANCE_SENSOR = 7
    SENSOR_AIRSPEED = 8
    SYSTEM_BATTERY = 100
    SYSTEM_MOTOR = 101
    SYSTEM_SERVO = 102
    SYSTEM_AVOIDANCE = 103
    SYSTEM_RC_SIGNAL = 104
    SYSTEM_MAVLINK_SIGNAL = 105


class FailureType(enum.IntEnum):
    """MAVLink's FAILURE_TYPE."""

    OK = 0
    OFF = 1
    STUCK = 2
    GARBAGE = 3
    WRONG = 4
    SLOW = 5
    DELAYED = 6
    INTERMITTENT = 7


#: unit -> the types simulated (besides OK)
SIMULATED = {
    FailureUnit.SENSOR_GYRO: {FailureType.OFF},
    FailureUnit.SENSOR_ACCEL: {FailureType.OFF},
    FailureUnit.SENSOR_GPS: {FailureType.OFF, FailureType.STUCK, FailureType.WRONG},
    FailureUnit.SENSOR_BARO: {FailureType.OFF},
    FailureUnit.SENSOR_MAG: {FailureType.OFF},
    FailureUnit.SYSTEM_MOTOR: {FailureType.OFF},
    FailureUnit.SYSTEM_BATTERY: {FailureType.WRONG},
    FailureUnit.SYSTEM_RC_SIGNAL: {FailureType.OFF},
    FailureUnit.SYSTEM_MAVLINK_SIGNAL: {FailureType.OFF},
}
MOTORS = 4


class Failures:
    """The active failures: (unit, instance) -> type; instance 0 for the units that have one."""

    def __init__(self) -> None:
        self.active: dict[tuple[FailureUnit, int], FailureType] = {}
        self.revision = 0  # counts changes (the plant's motors follow them)

    def check(self, unit: int, kind: int, instance: int) -> str | None:
        """Why this injection cannot be simulated (None: it can)."""
        try:
            u = FailureUnit(unit)
        except ValueError:
            return f"failure unit {unit} is not a MAVLink FAILURE_UNIT"
        try:
            t = FailureType(kind)
        except ValueError:
            return f"failure type {kind} is not a MAVLink FAILURE_TYPE"
        if t is not FailureType.OK and t not in SIMULATED.get(u, set()):
            return f"{u.name} {t.name} is not simulated"
        if u is FailureUnit.SYSTEM_MOTOR and not 0 <= instance <= MOTORS:
            return f"motor instance {instance}: 1-{MOTORS}, or 0 for every motor"
        return None

    def inject(self, unit: int, kind: int, instance: int) -> str:
        """Apply a checked injection; returns what it did, to say."""
        u, t = FailureUnit(unit), FailureType(kind)
        keys = [(u, i) for i in range(1, MOTORS + 1)] if u is FailureUnit.SYSTEM_MOTOR and instance == 0 else \
            [(u, instance if u is FailureUnit.SYSTEM_MOTOR else 0)]
        for key in keys:
            if t is FailureType.OK:
                self.active.pop(key, None)
            else:
                self.active[key] = t
        self.revision += 1
        which = f" {instance}" if u is FailureUnit.SYSTEM_MOTOR else ""
        return f"failure injected: {u.name}{which} {t.name}" if t is not FailureType.OK else \
            f"failure cleared: {u.name}{which}"

    def off(self, unit: FailureUnit, instance: int = 0) -> bool:
        return self.active.get((unit, instance)) is FailureType.OFF

    def imu_off(self) -> str | None:
        """The IMU sensor that is off ("gyro", "accelerometer"; None: both work). The vehicle
        has one IMU, as PX4 SITL's: without either the attitude cannot be estimated."""
        if self.off(FailureUnit.SENSOR_GYRO):
            return "gyro"
        if self.off(FailureUnit.SENSOR_ACCEL):
            return "accelerometer"
        return None

    def motors_off(self) -> list[int]:
        """The motors (1-4) that are off."""
        return [i for i in range(1, MOTORS + 1) if self.off(FailureUnit.SYSTEM_MOTOR, i)]


@dataclasses.dataclass(frozen=True)
class SimParam:
    """One of ArduPilot SITL's failure parameters (SIM_*), in the ardupilot flavor's table: a
    view of the failures above, so that a SIM_ set and a MAV_CMD_INJECT_FAILURE change the
    same state (the last one counts)."""

    name: str
    unit: FailureUnit | None  # None: SIM_ENGINE_MUL (with SIM_ENGINE_FAIL, the motors)
    mask: bool  # a bitmask of instances (bit 0 the first), else 0 or 1
    meaning: str


SIM_PARAMS = (
    SimParam("SIM_GPS_DISABLE", FailureUnit.SENSOR_GPS, False, "1: the GPS off (no fix)"),
    SimParam("SIM_BARO_DISABLE", FailureUnit.SENSOR_BARO, False, "1: the barometer off"),
    SimParam("SIM_MAG1_FAIL", FailureUnit.SENSOR_MAG, False, "1: the compass off"),
    SimParam("SIM_GYR_FAIL_MSK", FailureUnit.SENSOR_GYRO, True, "bit 0: the gyro off (the one IMU)"),
    SimParam("SIM_ACC_FAIL_MSK", FailureUnit.SENSOR_ACCEL, True, "bit 0: the accelerometer off (the one IMU)"),
    SimParam("SIM_RC_FAIL", FailureUnit.SYSTEM_RC_SIGNAL, False, "1: no RC (the sticks' signal lost)"),
    SimParam("SIM_ENGINE_FAIL", FailureUnit.SYSTEM_MOTOR, True,
             "bitmask of motors (bit 0 motor 1, as SERVO_OUTPUT_RAW numbers them) that SIM_ENGINE_MUL scales"),
    SimParam("SIM_ENGINE_MUL", None, False, "the thrust of SIM_ENGINE_FAIL's motors: 0 off, 1 no failure"),
)
SIM_BY_NAME = {p.name: p for p in SIM_PARAMS}


class SimFailures:
    """The SIM_ parameters over a :class:`Failures`: what each reads, and the injections a
    value means. SIM_ENGINE_FAIL and SIM_ENGINE_MUL are kept here (ArduPilot's two numbers
    for one failure: the motors of the mask at the multiplier; only 0 and 1 are simulated)."""

    def __init__(self, failures: Failures) -> None:
        self.failures = failures
        self.engine_mask = 0
        self.engine_mul = 1.0

    def value(self, name: str) -> float:
        p = SIM_BY_NAME[name]
        if p.unit is None:
            return self.engine_mul
        if p.unit is FailureUnit.SYSTEM_MOTOR:
            return float(self.engine_mask)
        return 1.0 if self.failures.off(p.unit) else 0.0

    def injections(self, name: str, value: float) -> list[tuple[FailureUnit, FailureType, int]]:
        """The injections that ``name`` = ``value`` means (ValueError: a value not simulated)."""
        p = SIM_BY_NAME[name]
        if not (math.isfinite(value) and value == int(value)) and p.unit is not None:
            raise ValueError(f"{name} must be a whole number, got {value:g}")
        if p.unit is None or p.unit is FailureUnit.SYSTEM_MOTOR:
            mask, mul = self.engine_mask, self.engine_mul
            if p.unit is None:
                if value not in (0.0, 1.0):
                    raise ValueError(f"{name} {value:g} is not simulated: 0 (the motors off) or 1 (no failure)")
                mul = value
            else:
                if not 0 <= value < 2**MOTORS:
                    raise ValueError(f"{name} {value:g}: a bitmask of motors 1-{MOTORS} (0 to {2**MOTORS - 1})")
                mask = int(value)
            self.engine_mask, self.engine_mul = mask, mul
            return [(FailureUnit.SYSTEM_MOTOR, FailureType.OFF if mask >> (i - 1) & 1 and mul == 0 else FailureType.OK,
                     i) for i in range(1, MOTORS + 1)]
        allowed = (0, 1)
        if int(value) not in allowed:
            raise ValueError(f"{name} {value:g} is not simulated: 0 or 1" +
                             (" (bit 0, the one IMU)" if p.mask else ""))
        return [(p.unit, FailureType.OFF if value else FailureType.OK, 0)]


__all__ = ["SIMULATED", "SIM_PARAMS", "FailureType", "FailureUnit", "Failures", "SimFailures", "SimParam"]
