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

import enum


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

    def motors_off(self) -> list[int]:
        """The motors (1-4) that are off."""
        return [i for i in range(1, MOTORS + 1) if self.off(FailureUnit.SYSTEM_MOTOR, i)]


__all__ = ["SIMULATED", "FailureType", "FailureUnit", "Failures"]
