"""Failure injection (MAV_CMD_INJECT_FAILURE with PX4's units and types) in lock-step over real
UDP with pymavlink's codec, each failure with the vehicle's reaction and its timing: refused
without SYS_FAILURE_EN and for what is not simulated; GPS off -> no fix at once, the position
estimate invalid after EKF2_NOAID_TOUT, then a level descent (autonomous modes) or altitude
mode (POSCTL); a motor off -> the vehicle falls, the attitude failure is detected and the
crash reported; the gyro or accelerometer off -> no attitude estimate, the flight terminated;
baro and magnetometer off reported unhealthy; the RC and MAVLink signals off
-> the stick-loss and offboard-loss failsafes; type OK clears each."""

from __future__ import annotations

import math

import pytest

from fcu.vehicle.failures import FailureType, FailureUnit
from fcu.vehicle.modes import Mode

from .lockstep import M, Rig

RATES = {"SYS_STATUS": 10.0, "GPS_RAW_INT": 10.0}


@pytest.fixture
def rig():
    r = Rig(rates=RATES)
    r.vehicle.set_param("SYS_FAILURE_EN", 1)
    r.take_off(10.0 + 488.0)
    r.step(3.0)
    yield r
    r.close()


def posctl_with_sticks(rig):
    """Centred sticks for half a second, then POSCTL."""
    for _ in range(10):
        rig.gcs.mav.manual_control_send(1, 0, 0, 500, 0, 0)
        rig.step(0.05)
    assert rig.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3, 0).result == 0


def inject(rig, unit, kind, instance=0):
    return rig.command(M.MAV_CMD_INJECT_FAILURE, int(unit), int(kind), instance).result


def test_refused_without_sys_failure_en_and_for_what_is_not_simulated():
    rig = Rig(rates=RATES)
    try:
        assert inject(rig, FailureUnit.SENSOR_GPS, FailureType.OFF) == M.MAV_RESULT_DENIED
        assert "SYS_FAILURE_EN is 0" in "".join(rig.gcs.texts())
        rig.vehicle.set_param("SYS_FAILURE_EN", 1)
        assert inject(rig, FailureUnit.SENSOR_AIRSPEED, FailureType.OFF) == M.MAV_RESULT_UNSUPPORTED
        assert inject(rig, FailureUnit.SENSOR_GPS, FailureType.DELAYED) == M.MAV_RESULT_UNSUPPORTED
        assert inject(rig, 77, FailureType.OFF) == M.MAV_RESULT_UNSUPPORTED
        assert inject(rig, FailureUnit.SYSTEM_MOTOR, FailureType.OFF, 7) == M.MAV_RESULT_UNSUPPORTED
        text = "".join(rig.gcs.texts())
        assert "SENSOR_AIRSPEED OFF is not simulated" in text and "failure unit 77" in text
        assert "motor instance 7" in text
    finally:
        rig.close()


def test_gps_off_no_fix_then_position_invalid_after_ekf2_noaid_tout_then_a_level_descent(rig):
    assert rig.vehicle.commander.mode is Mode.HOLD
    assert inject(rig, FailureUnit.SENSOR_GPS, FailureType.OFF) == M.MAV_RESULT_ACCEPTED
    t0 = rig.vehicle.t_s
    rig.step(0.3)
    assert rig.gcs.last("GPS_RAW_INT").fix_type == M.GPS_FIX_TYPE_NO_FIX
    assert not rig.gcs.last("SYS_STATUS").onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_GPS
    assert rig.until(lambda: not rig.vehicle.commander.position_valid, 10.0, dt=0.01)
    assert rig.vehicle.t_s - t0 == pytest.approx(rig.vehicle.params["EKF2_NOAID_TOUT"] * 1e-6, abs=0.05)
    assert rig.vehicle.commander.mode is Mode.LAND
    text = "".join(rig.gcs.texts())
    assert "position estimate invalid (no GPS for 5 s)" in text and "descending" in text
    z0 = rig.vehicle.position_m[2]
    rig.step(3.0)  # level, descending at MPC_LAND_SPEED
    assert (z0 - rig.vehicle.position_m[2]) / 3.0 == pytest.approx(rig.vehicle.params["MPC_LAND_SPEED"], abs=0.15)
    assert abs(math.degrees(rig.vehicle.attitude_rad[0])) < 1.0
    assert inject(rig, FailureUnit.SENSOR_GPS, FailureType.OK) == M.MAV_RESULT_ACCEPTED
    rig.step(0.2)
    assert rig.vehicle.commander.position_valid and rig.gcs.last("GPS_RAW_INT").fix_type == M.GPS_FIX_TYPE_3D_FIX
    assert "position estimate valid again" in "".join(rig.gcs.texts())


def test_gps_off_in_posctl_falls_back_to_altitude_mode(rig):
    posctl_with_sticks(rig)
    inject(rig, FailureUnit.SENSOR_GPS, FailureType.OFF)
    for _ in range(120):  # 6 s of centred sticks
        rig.gcs.mav.manual_control_send(1, 0, 0, 500, 0, 0)
        rig.step(0.05)
    assert rig.vehicle.commander.mode is Mode.ALTITUDE
    assert "position control lost, altitude mode" in "".join(rig.gcs.texts())


def test_a_motor_off_makes_the_vehicle_fall_the_failure_detected_and_the_crash_reported(rig):
    assert inject(rig, FailureUnit.SYSTEM_MOTOR, FailureType.OFF, 1) == M.MAV_RESULT_ACCEPTED
    t0 = rig.vehicle.t_s
    rig.step(0.3)
    assert rig.vehicle.rotor_speeds_rad_s[0] < 50.0  # rotor 1 spun down
    assert not rig.gcs.last("SYS_STATUS").onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    said = []
    assert rig.until(lambda: (said.append("".join(rig.gcs.texts())) or True)
                     and "attitude failure" in "".join(said), 5.0, dt=0.01)
    detected = rig.vehicle.t_s - t0
    assert detected < 2.0  # it tumbles within a second or two, detected FD_FAIL_R_TTRI later
    assert rig.until(lambda: not rig.vehicle.armed, 10.0, dt=0.01)
    text = "".join(said) + "".join(rig.gcs.texts())
    assert "crash: hit the ground at" in text
    speed = float(text.split("hit the ground at ")[1].split(" m/s")[0])
    assert speed > 5.0  # fell from 10 m


@pytest.mark.parametrize("unit, name, bit", [
    (FailureUnit.SENSOR_GYRO, "gyro", M.MAV_SYS_STATUS_SENSOR_3D_GYRO),
    (FailureUnit.SENSOR_ACCEL, "accelerometer", M.MAV_SYS_STATUS_SENSOR_3D_ACCEL),
], ids=["gyro", "accel"])
def test_the_imu_off_terminates_the_flight_the_vehicle_falls_and_cannot_arm(rig, unit, name, bit):
    """One IMU, as PX4 SITL's: without its gyro or accelerometer there is no attitude estimate,
    no mode can fly (not even Descend) and PX4's failsafe terminates: motors off at once."""
    rig.gcs.take("HEARTBEAT")
    assert inject(rig, unit, FailureType.OFF) == M.MAV_RESULT_ACCEPTED
    t0 = rig.vehicle.t_s
    assert rig.until(lambda: not rig.vehicle.armed, 1.0, dt=0.01)
    assert rig.vehicle.t_s - t0 <= 0.02  # at the next commander update
    said = "".join(rig.gcs.texts())
    assert f"attitude estimate invalid ({name} off): flight terminated, motors off" in said
    rig.step(0.3)
    assert max(rig.vehicle.rotor_speeds_rad_s) <= rig.vehicle.params["MIX_W_MIN"] + 1.0  # spun down to idle
    hb = rig.gcs.last("HEARTBEAT")
    assert hb.system_status == M.MAV_STATE_FLIGHT_TERMINATION
    health = rig.gcs.last("SYS_STATUS").onboard_control_sensors_health
    assert not health & bit and not health & M.MAV_SYS_STATUS_AHRS
    for _ in range(500):  # 5 s: the fall
        rig.step(0.01)
        said += "".join(rig.gcs.texts())
        if "crash: hit the ground" in said:
            break
    assert "crash: hit the ground at" in said
    speed = float(said.split("hit the ground at ")[1].split(" m/s")[0])
    assert speed > 8.0  # a free fall from 10 m: 14 m/s less the drag
    rig.step(1.0)
    assert rig.gcs.last("HEARTBEAT").system_status == M.MAV_STATE_STANDBY  # on the ground: no longer terminated
    ack = rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == M.MAV_RESULT_DENIED
    assert f"arming refused: no attitude estimate ({name} off)" in "".join(rig.gcs.texts())
    assert inject(rig, unit, FailureType.OK) == M.MAV_RESULT_ACCEPTED
    assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED


def test_baro_and_mag_off_are_reported_and_flown_through(rig):
    inject(rig, FailureUnit.SENSOR_BARO, FailureType.OFF)
    inject(rig, FailureUnit.SENSOR_MAG, FailureType.OFF)
    rig.step(2.0)
    health = rig.gcs.last("SYS_STATUS").onboard_control_sensors_health
    assert not health & M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE and not health & M.MAV_SYS_STATUS_SENSOR_3D_MAG
    assert rig.vehicle.commander.mode is Mode.HOLD and math.hypot(*rig.vehicle.velocity_m_s) < 0.1
    inject(rig, FailureUnit.SENSOR_BARO, FailureType.OK)
    rig.step(0.2)
    assert rig.gcs.last("SYS_STATUS").onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE


def test_rc_and_mavlink_signal_off_trigger_the_stick_and_offboard_loss_failsafes(rig):
    posctl_with_sticks(rig)
    inject(rig, FailureUnit.SYSTEM_RC_SIGNAL, FailureType.OFF)
    t0 = rig.vehicle.commander.sticks.t_s  # the last sticks heard
    while rig.vehicle.commander.mode is Mode.POSITION and rig.vehicle.t_s - t0 < 3.0:
        rig.gcs.mav.manual_control_send(1, 0, 0, 500, 0, 0)  # still sent, no longer heard
        rig.step(0.01)
    assert rig.vehicle.commander.mode is Mode.RTL
    assert rig.vehicle.t_s - t0 == pytest.approx(rig.vehicle.params["COM_RC_LOSS_T"], abs=0.06)
    inject(rig, FailureUnit.SYSTEM_RC_SIGNAL, FailureType.OK)
    # offboard, then the MAVLink signal off: the setpoints go unheard
    for k in range(20):
        rig.gcs.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0b1101_1111_1000, 0, 0, -10,
                                                       0, 0, 0, 0, 0, 0, 0, 0)
        rig.step(0.05)
        if k == 5:
            assert rig.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0).result == 0
    assert rig.vehicle.commander.mode is Mode.OFFBOARD
    rig.gcs.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0b1101_1111_1000, 0, 0, -10,
                                                   0, 0, 0, 0, 0, 0, 0, 0)
    t0 = rig.vehicle.t_s  # the last setpoint heard
    rig.step(0.01)
    inject(rig, FailureUnit.SYSTEM_MAVLINK_SIGNAL, FailureType.OFF)
    while rig.vehicle.commander.mode is Mode.OFFBOARD and rig.vehicle.t_s - t0 < 3.0:
        rig.gcs.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0b1101_1111_1000, 0, 0, -10,
                                                       0, 0, 0, 0, 0, 0, 0, 0)
        rig.step(0.01)
    assert rig.vehicle.commander.mode is Mode.HOLD
    assert rig.vehicle.t_s - t0 == pytest.approx(rig.vehicle.params["COM_OF_LOSS_T"], abs=0.06)


def test_quadgcs_inject():
    from .test_quadgcs import gcs, vehicle

    with vehicle() as (url, _):
        r = gcs("inject", "gps", "--connect", url)
        assert r.rc == 1 and "SYS_FAILURE_EN is 0" in r.stderr
        r = gcs("inject", "gps", "--enable", "--connect", url)
        assert r.rc == 0 and "gps off: injected" in r.stdout, r.stderr
        r = gcs("inject", "motor", "--instance", "2", "--connect", url)
        assert r.rc == 0 and "(instance 2)" in r.stdout
        r = gcs("inject", "airspeed", "--connect", url)
        assert r.rc == 2 and "unknown" in r.stderr
        r = gcs("inject", "SENSOR_AIRSPEED", "--connect", url)
        assert r.rc == 1 and "not simulated" in r.stderr
        r = gcs("inject", "gps", "--type", "ok", "--connect", url)
        assert r.rc == 0


def test_gps_wrong_shifts_the_estimate_and_the_vehicle_flies_to_correct_it(rig):
    rig.gcs.take("LOCAL_POSITION_NED")
    x0, y0, _ = rig.vehicle.position_m
    assert inject(rig, FailureUnit.SENSOR_GPS, FailureType.WRONG) == M.MAV_RESULT_ACCEPTED
    rig.step(15.0)
    x, y, _ = rig.vehicle.position_m  # the truth: 20 m south, where the wrong fix says "the hold point"
    assert x == pytest.approx(x0 - 20.0, abs=0.3) and y == pytest.approx(y0, abs=0.3)
    est = rig.vehicle.estimated_position_m
    assert est[0] == pytest.approx(x0, abs=0.3)  # what the vehicle believes (and reports)
    fix = rig.gcs.last("GPS_RAW_INT")
    lat_truth = rig.server.ctx.lla(rig.vehicle.position_m)[0]
    assert (fix.lat / 1e7 - lat_truth) * 111_195.0 == pytest.approx(20.0, abs=0.5)
    inject(rig, FailureUnit.SENSOR_GPS, FailureType.OK)
    rig.step(15.0)
    assert rig.vehicle.position_m[0] == pytest.approx(x0, abs=0.3)  # back over the hold point


def test_gps_stuck_freezes_the_estimate_and_the_vehicle_flies_blind(rig):
    assert inject(rig, FailureUnit.SENSOR_GPS, FailureType.STUCK) == M.MAV_RESULT_ACCEPTED
    stuck = rig.vehicle.estimated_position_m
    rig.step(0.5)
    fix0 = rig.gcs.last("GPS_RAW_INT")
    # a target 10 m north: the estimate never gets there, so the vehicle keeps going
    lat, lon, alt = rig.server.ctx.lla((stuck[0] + 10.0, stuck[1], stuck[2]))
    rig.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL, -1, 0, 0, math.nan,
                    x=int(lat * 1e7), y=int(lon * 1e7), z=alt)
    rig.step(6.0)
    assert rig.vehicle.position_m[0] > stuck[0] + 15.0  # past the target, still going
    assert rig.vehicle.estimated_position_m[0] == pytest.approx(stuck[0], abs=1e-6)
    fix = rig.gcs.last("GPS_RAW_INT")
    assert (fix.lat, fix.lon) == (fix0.lat, fix0.lon)


def set_param(rig, name: str, value: float, kind: int = M.MAV_PARAM_TYPE_INT8):
    rig.gcs.mav.param_set_send(1, 1, name.encode(), value, kind)
    rig.step(0.05)
    echo = [m for m in rig.gcs.take("PARAM_VALUE") if m.param_id == name]
    return echo[-1] if echo else None


def test_ardupilot_sitl_sim_parameters_inject_the_same_failures():
    """The ArduPilot flavor's SIM_ parameters, as ArduPilot SITL tests set them (no
    SYS_FAILURE_EN): each reads back, makes the failure and its reaction, and 0 clears it."""
    from fcu.vehicle.modes import Flavor

    rig = Rig(Flavor.ARDUPILOT, rates=RATES)
    try:
        rig.take_off(10.0)
        rig.step(3.0)
        assert set_param(rig, "SIM_GPS_DISABLE", 1).param_value == 1
        rig.step(0.3)
        assert rig.gcs.last("GPS_RAW_INT").fix_type == M.GPS_FIX_TYPE_NO_FIX
        assert "failure injected: SENSOR_GPS OFF" in "".join(rig.gcs.texts())
        assert set_param(rig, "SIM_GPS_DISABLE", 0).param_value == 0
        rig.step(0.3)
        assert rig.gcs.last("GPS_RAW_INT").fix_type == M.GPS_FIX_TYPE_3D_FIX
        # a motor: ArduPilot's mask and multiplier, the failure when both say so
        assert set_param(rig, "SIM_ENGINE_FAIL", 0b0100, M.MAV_PARAM_TYPE_INT8).param_value == 4
        rig.step(0.5)
        assert rig.vehicle.commander.failures.motors_off() == []  # SIM_ENGINE_MUL still 1: no failure
        mul = set_param(rig, "SIM_ENGINE_MUL", 0.0, M.MAV_PARAM_TYPE_REAL32)
        assert mul.param_value == 0.0 and mul.param_type == M.MAV_PARAM_TYPE_REAL32
        rig.step(0.3)
        assert rig.vehicle.commander.failures.motors_off() == [3]
        assert rig.vehicle.rotor_speeds_rad_s[2] < 50.0
        assert set_param(rig, "SIM_ENGINE_MUL", 1.0, M.MAV_PARAM_TYPE_REAL32).param_value == 1.0
        assert rig.vehicle.commander.failures.motors_off() == []
        # not simulated: refused, named, the value kept
        rig.gcs.texts()
        assert set_param(rig, "SIM_ENGINE_MUL", 0.5, M.MAV_PARAM_TYPE_REAL32).param_value == 1.0
        assert set_param(rig, "SIM_RC_FAIL", 2).param_value == 0
        assert set_param(rig, "SIM_GYR_FAIL_MSK", 2).param_value == 0
        said = "".join(rig.gcs.texts())
        assert "SIM_ENGINE_MUL 0.5 is not simulated" in said and "SIM_RC_FAIL 2 is not simulated" in said
        assert "SIM_GYR_FAIL_MSK 2 is not simulated: 0 or 1 (bit 0, the one IMU)" in said
        # the gyro: the flight terminated, as by MAV_CMD_INJECT_FAILURE
        assert set_param(rig, "SIM_GYR_FAIL_MSK", 1).param_value == 1
        assert rig.until(lambda: not rig.vehicle.armed, 1.0, dt=0.01)
        assert "flight terminated" in "".join(rig.gcs.texts())
    finally:
        rig.close()
