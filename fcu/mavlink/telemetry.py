"""Telemetry messages built from the simulated vehicle (the frames convert here, through
:mod:`fcu.frames`, and nowhere else on the way out)."""

from __future__ import annotations

import dataclasses
import math
import struct
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega
from pymavlink.dialects.v20 import common as mavlink

from sim.state import R, X

from .. import frames
from ..control.controller import CS
from ..control.params import full_scale_rotor_speed_rad_s
from ..vehicle.attitude_input import full_thrust_n
from ..vehicle.commander import Landed
from ..vehicle.failures import FailureUnit
from ..vehicle.modes import Flavor, Mode, custom_mode
from ..vehicle.navigator import MissionState
from ..vehicle.plans import PlanType
from ..vehicle.simvehicle import SimVehicle
from . import statestreams
from .extensions import MissionCurrent
from .statestreams import MAG_GAUSS, TEMPERATURE_C
from .statestreams import cdeg as _cdeg
from .statestreams import clip16 as _clip16
from .wire import KINDS as K
from .wire import Packed

M = mavlink
#: what a builder makes: a payload packed once for every link (fcu.mavlink.wire), or a
#: pymavlink message where one carries extension fields the dialect lacks (MISSION_CURRENT)
Message = Packed | mavlink.MAVLink_message
# sensor bits PX4 reports (present, enabled, healthy)
SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | M.MAV_SYS_STATUS_AHRS
    | M.MAV_SYS_STATUS_SENSOR_BATTERY
    | M.MAV_SYS_STATUS_PREARM_CHECK
    | M.MAV_SYS_STATUS_GEOFENCE  # healthy: nothing is breached (MAVProxy warns otherwise)
)

#: The version word (major, minor, patch, FIRMWARE_VERSION_TYPE) each flavor reports: PX4's
#: of a development build of 1.15.0, ArduPilot's of the ArduCopter release it follows
#: (tools such as MAVProxy and DroneKit pick behaviour by it)
FLIGHT_SW_VERSION = {Flavor.PX4: (1 << 24) | (15 << 16) | (0 << 8) | M.FIRMWARE_VERSION_TYPE_DEV,
                     Flavor.ARDUPILOT: (4 << 24) | (5 << 16) | (7 << 8) | M.FIRMWARE_VERSION_TYPE_OFFICIAL}


def version_text(flavor: Flavor) -> str:
    """The firmware's name and version as its banner says it ("ArduCopter V4.5.7")."""
    sw = FLIGHT_SW_VERSION[flavor]
    name = "PX4" if flavor is Flavor.PX4 else "ArduCopter"
    return f"{name} V{sw >> 24}.{(sw >> 16) & 0xFF}.{(sw >> 8) & 0xFF}"


class Context:
    """What the builders need beyond the vehicle."""

    def __init__(
        self,
        vehicle: SimVehicle,
        flavor: Flavor,
        home_lla: tuple[float, float, float],
        unix_clock: Callable[[], float] = time.time,
    ) -> None:
        self.vehicle = vehicle
        self.unix_clock = unix_clock  # SYSTEM_TIME's UNIX time (s): the wall clock, or derived from simulated time
        self.flavor = flavor
        self.home_lla = home_lla  # latitude deg, longitude deg, altitude m AMSL of the spawn point
        self.origin_nwu = vehicle.position_m  # the local frame's origin (MAVLink LOCAL_NED 0,0,0)
        self.geo = frames.GeoFrame(home_lla, self.origin_nwu, vehicle.vehicle.ground_z_m)
        #: while a slot's streams are built (the server sets it, then None): what several of
        #: them share, worked out once (the state streams' payloads, the estimate, its place
        #: on the globe, the attitude in FRD)
        self.shared: dict[str, Any] | None = None
        # what the compiled state streams read and write (fcu.mavlink.statestreams)
        G = statestreams.G
        self._work = np.zeros(statestreams.N_WORK)
        self._work[[G.OX, G.OY, G.OZ]] = self.origin_nwu
        self._work[[G.LAT, G.LON, G.ALT]] = home_lla
        self._payloads = np.zeros(statestreams.PAYLOAD_BYTES, dtype=np.uint8)
        self._frames = np.zeros(statestreams.FRAMES_BYTES, dtype=np.uint8)

    @property
    def time_boot_ms(self) -> int:
        return statestreams.time_boot_ms(self.vehicle.t_s)

    @property
    def time_usec(self) -> int:
        return statestreams.time_usec(self.vehicle.t_s)

    def ned(self, nwu: tuple[float, float, float]) -> tuple[float, float, float]:
        return self.geo.ned(nwu)

    def nwu(self, ned: tuple[float, float, float]) -> tuple[float, float, float]:
        return self.geo.nwu(ned)

    def lla(self, nwu: tuple[float, float, float]) -> tuple[float, float, float]:
        return self.geo.lla(nwu)

    def nwu_from_lla(self, lat: float, lon: float, alt: float) -> tuple[float, float, float]:
        return self.geo.nwu_from_lla(lat, lon, alt)

    def _shared_value(self, key: str, compute: Callable[[], Any]) -> Any:
        """``compute()``, once per slot while the slot's streams are built (:attr:`shared`)."""
        shared = self.shared
        if shared is None:
            return compute()
        out = shared.get(key)
        if out is None:
            out = shared[key] = compute()
        return out

    def state(self) -> list[float]:
        """The vehicle's state now as Python floats, laid out as :class:`sim.state.X` (inside
        frame: world NWU, body FLU), read once per slot while the slot's streams are built."""
        return self._shared_value("state", self.vehicle.x.tolist)

    def reference(self) -> list[float]:
        """The controller's reference row now as Python floats, laid out as :class:`sim.state.R`
        (world NWU), read once per slot while the slot's streams are built."""
        return self._shared_value("reference", self.vehicle.ref.tolist)

    def attitude_frd(self) -> tuple[float, float, float, float, float, float]:
        """Roll, pitch, yaw (rad, FRD to NED) and the body rates p, q, r (rad/s, FRD) now."""
        return self._shared_value("attitude_frd", self._attitude_frd)

    def _attitude_frd(self) -> tuple[float, float, float, float, float, float]:
        x = self.state()
        return frames.attitude_frd(x[_PHI], x[_THETA], x[_PSI], x[_DPHI], x[_DTHETA], x[_DPSI])

    def state_payloads(self) -> bytes:
        """The payloads of the state streams now (:mod:`fcu.mavlink.statestreams`: one
        compiled call), untruncated, one after the other; once per slot."""
        return self._shared_value("state_payloads", self._state_payloads)

    def _state_payloads(self) -> bytes:
        v = self.vehicle
        self._work[statestreams.G.HOME_Z] = v.commander.home_m[2]
        statestreams.payloads(v.x, v.last_v, v.vp, self._work, v.t_s, self._payloads)
        return self._payloads.tobytes()

    def state_frames(self, mask: int, seq: int, system: int, component: int) -> bytes:
        """The state streams in ``mask`` (bit k: ``statestreams.NAMES[k]``) now, framed as
        unsigned MAVLink 2 packets from ``system``/``component`` with sequence numbers from
        ``seq`` (:func:`fcu.mavlink.statestreams.frame`), one after the other."""
        self.state_payloads()  # (the slot's, worked out once for every link)
        n = statestreams.frame(self._payloads, mask, seq, system, component, self._frames)
        return self._frames[:n].tobytes()

    def estimate(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """The estimated position and velocity now (inside frame: world NWU, m and m/s)."""
        return self._shared_value("estimate", self.vehicle.estimated_position_velocity)

    def estimated_lla(self) -> tuple[float, float, float]:
        """The estimated position now, on the globe (latitude, longitude deg, altitude m AMSL)."""
        return self._shared_value("estimated_lla", lambda: self.geo.lla(self.estimate()[0]))

    def estimated_velocity_ned(self) -> tuple[float, float, float]:
        """The estimated velocity now, NED (m/s)."""
        return self._shared_value("estimated_velocity_ned", lambda: frames.ned_from_nwu(*self.estimate()[1]))


_PHI, _THETA, _PSI, _DPHI, _DTHETA, _DPSI, _VX, _VY, _VZ, _PZ = (
    int(i) for i in (X.PHI, X.THETA, X.PSI, X.DPHI, X.DTHETA, X.DPSI, X.VX, X.VY, X.VZ, X.PZ))
# (plain ints: a list or ndarray.item is read with one, an IntEnum costs a conversion per read)
_R_X, _R_Y, _R_Z, _R_VX, _R_VY, _R_VZ, _R_AX, _R_AY, _R_AZ, _R_PSI, _R_DPSI = (
    int(i) for i in (R.X, R.Y, R.Z, R.VX, R.VY, R.VZ, R.AX, R.AY, R.AZ, R.PSI, R.DPSI))
_CS_U1, _CS_CF_PHI, _CS_CF_THETA, _CS_PSI_D, _CS_CF_DPHI, _CS_CF_DTHETA = (
    int(i) for i in (CS.U1, CS.CF_PHI, CS.CF_THETA, CS.PSI_D, CS.CF_DPHI, CS.CF_DTHETA))


def base_mode(ctx: Context) -> int:
    v = ctx.vehicle
    mode = v.commander.mode
    bits = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
    if mode in (Mode.HOLD, Mode.TAKEOFF, Mode.LAND, Mode.RTL, Mode.MISSION):
        bits |= M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED
    elif mode is Mode.OFFBOARD or mode is Mode.GUIDED_NOGPS:
        bits |= M.MAV_MODE_FLAG_GUIDED_ENABLED
    else:
        bits |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED
    if v.commander.armed:
        bits |= M.MAV_MODE_FLAG_SAFETY_ARMED
    return bits


def heartbeat(ctx: Context) -> Message:
    v = ctx.vehicle
    autopilot = M.MAV_AUTOPILOT_PX4 if ctx.flavor is Flavor.PX4 else M.MAV_AUTOPILOT_ARDUPILOTMEGA
    if v.commander.terminated:
        status = M.MAV_STATE_FLIGHT_TERMINATION
    elif v.failsafe:
        status = M.MAV_STATE_CRITICAL
    elif v.commander.armed:
        status = M.MAV_STATE_ACTIVE
    else:
        status = M.MAV_STATE_STANDBY
    return K.HEARTBEAT(
        M.MAV_TYPE_QUADROTOR, autopilot, base_mode(ctx), custom_mode(ctx.flavor, v.commander.mode), status, 3
    )


def gps_raw_int(ctx: Context) -> Message:
    v = ctx.vehicle
    lat, lon, alt = ctx.estimated_lla()
    vn, ve, _ = ctx.estimated_velocity_ned()
    speed = math.hypot(vn, ve)
    cog = int(round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100)) % 36000 if speed > 0.2 else 65535
    if v.commander.failures.off(FailureUnit.SENSOR_GPS):  # an injected GPS failure: no fix
        return K.GPS_RAW_INT(ctx.time_usec, M.GPS_FIX_TYPE_NO_FIX, 0, 0, 0, 65535, 65535, 0,
                                             65535, 0, 0, 0, 0, 0, 0, 0)
    return K.GPS_RAW_INT(
        ctx.time_usec, M.GPS_FIX_TYPE_3D_FIX, _cdeg(lat), _cdeg(lon), int(round(alt * 1000)),
        80, 120, int(round(speed * 100)), cog, 12, int(round(alt * 1000)), 500, 800, 100, 0, 0,
    )


_UINT16_MAX = 0xFFFF
_INT16_MAX = 0x7FFF


def _centiamps(current_a: float) -> int:
    """A current in SYS_STATUS's and BATTERY_STATUS's int16 field (10 mA), held at its largest
    (327.67 A: a pack driven past it, rotors at their limit, reads full scale, not an error)."""
    return min(int(current_a * 100), _INT16_MAX)


def sys_status(ctx: Context) -> Message:
    b = ctx.vehicle.battery
    health = SENSORS if not ctx.vehicle.failsafe else SENSORS & ~M.MAV_SYS_STATUS_AHRS
    failures = ctx.vehicle.commander.failures
    if failures.imu_off() is not None:
        health &= ~M.MAV_SYS_STATUS_AHRS
    for unit, bit in ((FailureUnit.SENSOR_GYRO, M.MAV_SYS_STATUS_SENSOR_3D_GYRO),
                      (FailureUnit.SENSOR_ACCEL, M.MAV_SYS_STATUS_SENSOR_3D_ACCEL),
                      (FailureUnit.SENSOR_GPS, M.MAV_SYS_STATUS_SENSOR_GPS),
                      (FailureUnit.SENSOR_BARO, M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE),
                      (FailureUnit.SENSOR_MAG, M.MAV_SYS_STATUS_SENSOR_3D_MAG)):
        if failures.off(unit):
            health &= ~bit
    if failures.motors_off():
        health &= ~M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    return K.SYS_STATUS(
        SENSORS, SENSORS, health, 200, min(int(b.voltage_v * 1000), _UINT16_MAX), _centiamps(b.current_a),
        int(round(b.remaining * 100)), 0, 0, 0, 0, 0, 0, 0, 0, 0,
    )


def extended_sys_state(ctx: Context) -> Message:
    landed: Landed = ctx.vehicle.commander.landed
    return K.EXTENDED_SYS_STATE(M.MAV_VTOL_STATE_UNDEFINED, int(landed))


def home_position(ctx: Context) -> Message:
    home = ctx.vehicle.commander.home_m
    lat, lon, alt = ctx.lla(home)
    n, e, d = ctx.ned(home)
    q = frames.quaternion_frd(0.0, 0.0, -ctx.vehicle.commander.home_yaw_rad)
    return K.HOME_POSITION(
        _cdeg(lat), _cdeg(lon), int(round(alt * 1000)), n, e, d, list(q), 0.0, 0.0, 0.0, ctx.time_usec
    )


def battery_status(ctx: Context) -> Message:
    b = ctx.vehicle.battery
    n = int(ctx.vehicle.params["BAT1_N_CELLS"])
    cell_mv = min(int(b.voltage_v * 1000 / n), _UINT16_MAX - 1)
    cells = [cell_mv if i < n else _UINT16_MAX for i in range(10)]  # (UINT16_MAX: no such cell)
    return K.BATTERY_STATUS(
        0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 2500, cells, _centiamps(b.current_a),
        int(b.consumed_mah), -1, int(round(b.remaining * 100)), 0, M.MAV_BATTERY_CHARGE_STATE_OK, [0, 0, 0, 0],
        0, 0,
    )


def _imu(ctx: Context) -> tuple[tuple[float, float, float], tuple[float, float, float], float, float]:
    """The IMU's specific force (m/s^2, FRD: -g on z at rest) and body rates (rad/s, FRD),
    the altitude (m AMSL) and the static pressure there (hPa, the standard atmosphere)."""
    v = ctx.vehicle
    x = ctx.state()
    alt = ctx.geo.amsl_from_z(x[_PZ])
    fx, fy, fz, p, q, r, pressure = statestreams.imu(x[_PHI], x[_THETA], x[_PSI], x[_DPHI], x[_DTHETA], x[_DPSI],
                                                     x[_VX], x[_VY], x[_VZ], *v.last_v.tolist(),
                                                     v.vehicle.gravity_m_s2, alt)
    return (fx, fy, fz), (p, q, r), alt, pressure


def _state_stream(name: str) -> Callable[[Context], Message]:
    """The builder of one of the state streams: its payload cut from the slot's
    (:meth:`Context.state_payloads`)."""
    kind = getattr(K, name)
    start, end = statestreams.SPANS[statestreams.NAMES.index(name)]

    def build(ctx: Context) -> Message:
        return Packed(kind, ctx.state_payloads()[start:end])

    build.__name__ = name.lower()
    build.__doc__ = f"{name}, from the slot's state payloads (fcu.mavlink.statestreams)."
    return build


attitude, attitude_quaternion, local_position_ned, global_position_int, highres_imu = (
    _state_stream(name) for name in statestreams.NAMES)


def raw_imu(ctx: Context) -> Message:
    """RAW_IMU as ArduPilot fills it: the specific force in milli-g, the body rates in mrad/s,
    the magnetometer in milligauss (FRD)."""
    force, rates, _, _ = _imu(ctx)
    g = ctx.vehicle.vehicle.gravity_m_s2
    acc = [_clip16(f / g * 1000.0) for f in force]
    gyro = [_clip16(w * 1000.0) for w in rates]
    mag = [_clip16(b * 1000.0) for b in MAG_GAUSS]
    return K.RAW_IMU(ctx.time_usec, *acc, *gyro, *mag, 0, int(TEMPERATURE_C * 100))


def scaled_pressure(ctx: Context) -> Message:
    """SCALED_PRESSURE: the barometer's static pressure (hPa) and temperature (cdegC)."""
    _, _, _, pressure_hpa = _imu(ctx)
    return K.SCALED_PRESSURE(ctx.time_boot_ms, pressure_hpa, 0.0, int(TEMPERATURE_C * 100), 0)


def vfr_hud(ctx: Context) -> Message:
    v = ctx.vehicle
    vn, ve, vd = frames.ned_from_nwu(*v.velocity_m_s)
    alt = ctx.geo.amsl_from_z(v.position_m[2])
    u1 = v.cs.item(_CS_U1)  # the commanded thrust, N: as a fraction of full scale, as attitude setpoints give it
    throttle = int(round(100 * max(0.0, min(1.0, u1 / full_thrust_n(v.params))))) if v.armed else 0
    heading = int(round(frames.heading_ned_deg(v.attitude_rad[2]))) % 360
    return K.VFR_HUD(math.hypot(vn, ve), math.hypot(vn, ve), heading, throttle, alt, -vd)


def servo_output_raw(ctx: Context) -> Message:
    """Rotor outputs as PWM (1000 us at rest, 2000 us at full scale), motor order
    1 front, 2 left, 3 rear, 4 right (the paper's)."""
    v = ctx.vehicle
    w_full = full_scale_rotor_speed_rad_s(v.vehicle)
    pwm = [1000 + int(round(1000 * max(0.0, min(1.0, w / w_full)))) for w in v.rotor_speeds_rad_s]
    return K.SERVO_OUTPUT_RAW(ctx.time_usec & 0xFFFFFFFF, 0, *pwm, *([0] * 12))


def position_target_local_ned(ctx: Context) -> Message:
    v = ctx.vehicle
    ref = ctx.reference()  # laid out as sim.state.R, world NWU
    n, e, d = ctx.ned((ref[_R_X], ref[_R_Y], ref[_R_Z]))
    vn, ve, vd = frames.ned_from_nwu(ref[_R_VX], ref[_R_VY], ref[_R_VZ])
    an, ae, ad = frames.ned_from_nwu(ref[_R_AX], ref[_R_AY], ref[_R_AZ])
    yaw = frames.frd_euler_from_flu(0.0, 0.0, ref[_R_PSI])[2]
    # in OFFBOARD the time the controller began to fly the current setpoint (PX4 gives its
    # position controller's cycle time): how late a setpoint took effect, seen from outside
    taken = v.commander.setpoint_taken_s
    t_ms = ctx.time_boot_ms
    if taken is not None and v.commander.mode is Mode.OFFBOARD:
        t_ms = int(taken * 1000.0) & 0xFFFFFFFF
    return K.POSITION_TARGET_LOCAL_NED(
        t_ms, M.MAV_FRAME_LOCAL_NED, 0, n, e, d, vn, ve, vd, an, ae, ad, yaw,
        frames.yaw_flu_from_ned(ref[_R_DPSI]),  # the flip is its own inverse
    )


def position_target_global_int(ctx: Context) -> Message:
    """POSITION_TARGET_GLOBAL_INT: the same reference as POSITION_TARGET_LOCAL_NED, its point
    as latitude, longitude (1e-7 deg) and altitude AMSL (MAV_FRAME_GLOBAL_INT)."""
    ref = ctx.reference()
    lat, lon, alt = ctx.lla((ref[_R_X], ref[_R_Y], ref[_R_Z]))
    vn, ve, vd = frames.ned_from_nwu(ref[_R_VX], ref[_R_VY], ref[_R_VZ])
    an, ae, ad = frames.ned_from_nwu(ref[_R_AX], ref[_R_AY], ref[_R_AZ])
    yaw = frames.frd_euler_from_flu(0.0, 0.0, ref[_R_PSI])[2]
    return K.POSITION_TARGET_GLOBAL_INT(
        ctx.time_boot_ms, M.MAV_FRAME_GLOBAL_INT, 0, _cdeg(lat), _cdeg(lon), alt, vn, ve, vd, an, ae, ad, yaw,
        frames.yaw_flu_from_ned(ref[_R_DPSI]),
    )


def attitude_target(ctx: Context) -> Message:
    """ATTITUDE_TARGET: the attitude the attitude stage tracks, whichever input is active
    (the command filter's roll and pitch and the desired yaw, as a FRD-to-NED quaternion),
    its body rates, and the collective as a fraction of full scale."""
    v = ctx.vehicle
    cs = v.cs
    phi, theta, psi = cs.item(_CS_CF_PHI), cs.item(_CS_CF_THETA), cs.item(_CS_PSI_D)
    q = frames.quaternion_frd(*frames.frd_euler_from_flu(phi, theta, psi))
    p, q_rate, r = frames.body_rates_frd(phi, theta, psi, cs.item(_CS_CF_DPHI), cs.item(_CS_CF_DTHETA),
                                         ctx.reference()[_R_DPSI])
    thrust = max(0.0, min(1.0, cs.item(_CS_U1) / full_thrust_n(v.params))) if v.armed else 0.0
    return K.ATTITUDE_TARGET(ctx.time_boot_ms, 0, q, p, q_rate, r, thrust)


#: EKF_STATUS_REPORT's flags (ArduPilot's EKF_STATUS_FLAGS): attitude, velocities, relative and
#: absolute positions, the predicted ones; without the position ones when the GPS is off
_EKF_ALL = 1 | 2 | 4 | 8 | 16 | 32 | 64 | 256 | 512
_EKF_POSITION = 8 | 16 | 256 | 512


def ahrs(ctx: Context) -> Message | None:
    """AHRS (ArduPilot's dialect): the DCM estimator's state. The simulated vehicle's
    attitude is known exactly: no gyro drift estimate, full accelerometer weight, no
    renormalisation and no error."""
    if not ctx.vehicle.commander.ardupilot:
        return None
    return K.AHRS(0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)


def ahrs2(ctx: Context) -> Message | None:
    """AHRS2 (ArduPilot's dialect): the second estimator's attitude (rad, FRD/NED) and
    position (m AMSL; degE7), here the same estimate as ATTITUDE and GLOBAL_POSITION_INT."""
    if not ctx.vehicle.commander.ardupilot:
        return None
    roll, pitch, yaw, _p, _q, _r = ctx.attitude_frd()
    lat, lon, alt = ctx.estimated_lla()
    return K.AHRS2(roll, pitch, yaw, alt, _cdeg(lat), _cdeg(lon))


def ekf_status_report(ctx: Context) -> Message | None:
    """EKF_STATUS_REPORT (ArduPilot's dialect; DroneKit's ``ekf_ok`` and ``is_armable`` read it):
    every estimate healthy, or, with the position estimate invalid (an injected GPS loss),
    none of the horizontal position ones."""
    if not ctx.vehicle.commander.ardupilot:
        return None
    flags = _EKF_ALL if ctx.vehicle.commander.position_valid else _EKF_ALL & ~_EKF_POSITION
    return K.EKF_STATUS_REPORT(flags, 0.02, 0.02, 0.02, 0.02, 0.0, 0.0)


def rc_channels(ctx: Context) -> Message:
    """RC_CHANNELS: the last sticks as channels 1-4 (roll, pitch, throttle, yaw, us); none
    yet: no channels (count 0, every channel UINT16_MAX)."""
    cmd = ctx.vehicle.commander
    sticks = cmd.sticks
    unused = 65535
    if cmd.ardupilot:  # the radio's 18 channels as overridden (ArduPilot SITL's idle radio otherwise)
        channels = cmd.rc.channels(ctx.vehicle.t_s, ctx.vehicle.params["RC_OVERRIDE_TIME"])
        return K.RC_CHANNELS(ctx.time_boot_ms, len(channels), *channels, 255)
    if sticks is None:
        return K.RC_CHANNELS(ctx.time_boot_ms, 0, *([unused] * 18), 0)
    return K.RC_CHANNELS(ctx.time_boot_ms, 4, *sticks.pwm(), *([unused] * 14), 255)


def mission_current(ctx: Context) -> Message:
    """MISSION_CURRENT with its MAVLink 2 extensions: the item flown, the total (ArduPilot:
    without home), the mission's state and mode, and the three plan ids (PX4 flavor)."""
    cmd = ctx.vehicle.commander
    nav = cmd.navigator
    plans = cmd.plans
    in_mission = cmd.mode is Mode.MISSION
    mode = 0 if nav.state is MissionState.NO_MISSION else (1 if in_mission else 2)  # MAVLink's MISSION_MODE
    seq = min(nav.current, max(0, len(nav.items) - 1))
    return MissionCurrent(seq, nav.total, int(nav.state), mode, plans.opaque_id(PlanType.MISSION),
                          plans.opaque_id(PlanType.FENCE), plans.opaque_id(PlanType.RALLY))


def orbit_execution_status(ctx: Context) -> Message | None:
    """ORBIT_EXECUTION_STATUS while orbiting (None otherwise: nothing is sent): the signed
    radius (m, > 0 clockwise) and the centre (1e-7 deg, altitude AMSL)."""
    cmd = ctx.vehicle.commander
    orbit = cmd.orbit_state
    if cmd.mode is not Mode.ORBIT or orbit is None:
        return None
    lat, lon, alt = ctx.lla((orbit.center_m[0], orbit.center_m[1], orbit.altitude_m))
    return K.ORBIT_EXECUTION_STATUS(ctx.time_usec, orbit.radius_m, M.MAV_FRAME_GLOBAL,
                                                    int(round(lat * 1e7)), int(round(lon * 1e7)), alt)


def system_time(ctx: Context) -> Message:
    return K.SYSTEM_TIME(int(ctx.unix_clock() * 1e6), ctx.time_boot_ms)


def autopilot_version(ctx: Context) -> Message:
    caps = (
        M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE  # QGroundControl shows its fence and rally editors only with
        | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY  # these two
        | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
        | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
        | (M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE if ctx.flavor is Flavor.PX4
           # ArduPilot's: C-cast integers, the float mission protocol (MISSION_ITEM) and
           # parameters, MAVLink FTP (its packed parameter file, fcu.mavlink.ftp)
           else M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST | M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
           | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | M.MAV_PROTOCOL_CAPABILITY_FTP)
    )
    uid = struct.unpack("<Q", b"quadfcu1")[0]
    return K.AUTOPILOT_VERSION(
        caps, FLIGHT_SW_VERSION[ctx.flavor], 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, uid, [0] * 18
    )


#: a builder returns None when its message has nothing to say now (ORBIT_EXECUTION_STATUS outside an orbit)
BUILDERS: dict[str, Callable[[Context], Message | None]] = {
    "HEARTBEAT": heartbeat,
    "ATTITUDE": attitude,
    "ATTITUDE_QUATERNION": attitude_quaternion,
    "LOCAL_POSITION_NED": local_position_ned,
    "GLOBAL_POSITION_INT": global_position_int,
    "GPS_RAW_INT": gps_raw_int,
    "SYS_STATUS": sys_status,
    "EXTENDED_SYS_STATE": extended_sys_state,
    "HOME_POSITION": home_position,
    "BATTERY_STATUS": battery_status,
    "HIGHRES_IMU": highres_imu,
    "RAW_IMU": raw_imu,
    "SCALED_PRESSURE": scaled_pressure,
    "VFR_HUD": vfr_hud,
    "SERVO_OUTPUT_RAW": servo_output_raw,
    "POSITION_TARGET_LOCAL_NED": position_target_local_ned,
    "POSITION_TARGET_GLOBAL_INT": position_target_global_int,
    "ATTITUDE_TARGET": attitude_target,
    "RC_CHANNELS": rc_channels,
    "EKF_STATUS_REPORT": ekf_status_report,
    "AHRS": ahrs,
    "AHRS2": ahrs2,
    "SYSTEM_TIME": system_time,
    "MISSION_CURRENT": mission_current,
    "ORBIT_EXECUTION_STATUS": orbit_execution_status,
    "AUTOPILOT_VERSION": autopilot_version,
}

#: message id -> name of every message a builder makes
BUILDER_IDS = {getattr(M, f"MAVLINK_MSG_ID_{name}", None) or getattr(ardupilotmega, f"MAVLINK_MSG_ID_{name}"): name
               for name in BUILDERS}

#: the shortest stream interval (s of simulated time): no stream goes faster than 100 Hz
STREAM_TICK_S = 0.01
#: PX4's "unlimited" rate (a message for every new sample): here every STREAM_TICK_S, or
#: every new sample of the sensor behind it (PX4_SAMPLE_INTERVAL_S)
UNLIMITED = math.inf
#: how often PX4 SITL's simulated sensors give a new sample (s), for the messages that carry
#: them: PX4 sends such a message only with a new sample, whatever its rate asks. GPS_RAW_INT:
#: PX4's simulated GNSS receiver (the sensor_gps_sim module) publishes at 8 Hz.
PX4_SAMPLE_INTERVAL_S = {"GPS_RAW_INT": 0.125}

#: PX4's default stream rates (Hz; src/modules/mavlink/mavlink_main.cpp, configure_streams_to_default,
#: v1.15 to v1.16) for a ground-station link (MAVLINK_MODE_NORMAL) and an API link (MAVLINK_MODE_ONBOARD).
#: One departure: PX4 does not stream HIGHRES_IMU and SYSTEM_TIME on a normal link; here they go at 1 Hz.
RATES_NORMAL = {
    "ATTITUDE": 15.0, "ATTITUDE_QUATERNION": 10.0, "LOCAL_POSITION_NED": 1.0, "GLOBAL_POSITION_INT": 5.0,
    "GPS_RAW_INT": 5.0, "SYS_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0, "HOME_POSITION": 0.5,
    "BATTERY_STATUS": 0.5, "HIGHRES_IMU": 1.0, "VFR_HUD": 4.0, "SERVO_OUTPUT_RAW": 1.0,
    "POSITION_TARGET_LOCAL_NED": 1.5, "SYSTEM_TIME": 1.0, "MISSION_CURRENT": 1.0, "ORBIT_EXECUTION_STATUS": 5.0,
    "ATTITUDE_TARGET": 2.0, "RC_CHANNELS": 5.0, "EKF_STATUS_REPORT": 1.0, "AHRS": 0.0, "AHRS2": 0.0,
    "POSITION_TARGET_GLOBAL_INT": 1.0, "RAW_IMU": 0.0, "SCALED_PRESSURE": 0.0,
}
RATES_ONBOARD = {
    "ATTITUDE": 100.0, "ATTITUDE_QUATERNION": 50.0, "LOCAL_POSITION_NED": 30.0, "GLOBAL_POSITION_INT": 50.0,
    "GPS_RAW_INT": UNLIMITED, "SYS_STATUS": 5.0, "EXTENDED_SYS_STATE": 5.0, "HOME_POSITION": 0.5,
    "BATTERY_STATUS": 0.5, "HIGHRES_IMU": 50.0, "VFR_HUD": 10.0, "SERVO_OUTPUT_RAW": 10.0,
    "POSITION_TARGET_LOCAL_NED": 10.0, "SYSTEM_TIME": 1.0, "MISSION_CURRENT": 1.0, "ORBIT_EXECUTION_STATUS": 5.0,
    "ATTITUDE_TARGET": 10.0, "RC_CHANNELS": 20.0, "EKF_STATUS_REPORT": 1.0, "AHRS": 0.0, "AHRS2": 0.0,
    "POSITION_TARGET_GLOBAL_INT": 10.0, "RAW_IMU": 0.0, "SCALED_PRESSURE": 0.0,
}


@dataclasses.dataclass(frozen=True)
class StreamGroup:
    """One of ArduPilot's stream groups: the messages its SRn_ parameter (and
    REQUEST_DATA_STREAM's stream id) sets the rate of, together."""

    name: str  # the SRn_ parameter's suffix
    stream_id: int  # MAV_DATA_STREAM_*
    default_hz: float
    messages: tuple[str, ...]


#: ArduCopter's stream groups (GCS_Mavlink.cpp), with the messages of them this emulator
#: makes. One departure: ArduCopter's SRn_ defaults are all 0, so that a listener hears
#: only HEARTBEAT until it asks (MAVProxy, Mission Planner and DroneKit ask with
#: REQUEST_DATA_STREAM at once); here every group starts at a rate, so a pymavlink script
#: that only listens sees the vehicle. SRn_ 0 gives ArduPilot's silence.
ARDUPILOT_GROUPS = (
    StreamGroup("RAW_SENS", M.MAV_DATA_STREAM_RAW_SENSORS, 1.0, ("RAW_IMU", "SCALED_PRESSURE", "HIGHRES_IMU")),
    StreamGroup("EXT_STAT", M.MAV_DATA_STREAM_EXTENDED_STATUS, 2.0,
                ("SYS_STATUS", "EXTENDED_SYS_STATE", "GPS_RAW_INT", "MISSION_CURRENT", "POSITION_TARGET_LOCAL_NED",
                 "POSITION_TARGET_GLOBAL_INT")),
    StreamGroup("RC_CHAN", M.MAV_DATA_STREAM_RC_CHANNELS, 4.0, ("SERVO_OUTPUT_RAW", "RC_CHANNELS")),
    StreamGroup("POSITION", M.MAV_DATA_STREAM_POSITION, 5.0, ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED")),
    StreamGroup("EXTRA1", M.MAV_DATA_STREAM_EXTRA1, 10.0, ("ATTITUDE", "AHRS2")),
    StreamGroup("EXTRA2", M.MAV_DATA_STREAM_EXTRA2, 4.0, ("VFR_HUD",)),
    StreamGroup("EXTRA3", M.MAV_DATA_STREAM_EXTRA3, 2.0,
                ("AHRS", "SYSTEM_TIME", "BATTERY_STATUS", "EKF_STATUS_REPORT")),
)

def flavor_rates(rates_hz: dict[str, float], flavor: Flavor) -> dict[str, float]:
    """A link's default stream table as the flavor's autopilot has it: PX4's ``rates_hz``
    (its link mode's table); ArduPilot's by its stream groups, whatever the link (it has no
    link modes), every other message off: HOME_POSITION among them (ArduPilot sends it when
    home changes and on request; DroneKit's tests count on knowing no home before they ask)."""
    if flavor is Flavor.ARDUPILOT:
        table = dict.fromkeys(rates_hz, 0.0)
        table.update({name: group.default_hz for group in ARDUPILOT_GROUPS for name in group.messages})
        return table
    return dict(rates_hz)


#: the messages that can be streamed (SET_MESSAGE_INTERVAL); the rest of BUILDERS are sent
#: on request only (AUTOPILOT_VERSION) or at a fixed rate (HEARTBEAT)
STREAMS = frozenset(RATES_NORMAL)
assert STREAMS == frozenset(RATES_ONBOARD) and STREAMS <= frozenset(BUILDERS)
assert all(name in STREAMS for group in ARDUPILOT_GROUPS for name in group.messages)


def interval_s(rate_hz: float) -> float | None:
    """A stream's interval (s) at ``rate_hz`` (None: off), never shorter than STREAM_TICK_S."""
    if not rate_hz > 0:
        return None
    return max(1.0 / rate_hz, STREAM_TICK_S)
