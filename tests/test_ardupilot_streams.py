"""The ArduPilot flavor's telemetry as ArduCopter streams it: stream groups set by the
link's SRn_ parameters and by REQUEST_DATA_STREAM, and the ArduPilot-dialect messages
AHRS and AHRS2; in lock-step, over real UDP, read with pymavlink's ardupilotmega codec."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega

from fcu.mavlink.telemetry import ARDUPILOT_GROUPS, RATES_NORMAL, flavor_rates
from fcu.vehicle.modes import Flavor

from .lockstep import M, Rig

GROUP = {g.name: g for g in ARDUPILOT_GROUPS}


@pytest.fixture
def rig():
    rig = Rig(Flavor.ARDUPILOT, rates=flavor_rates(RATES_NORMAL, Flavor.ARDUPILOT))
    rig.gcs.mav = ardupilotmega.MAVLink(rig.gcs, srcSystem=255, srcComponent=190)
    rig.gcs.mav.robust_parsing = True
    yield rig
    rig.close()


def count(rig: Rig, kind: str, seconds: float) -> int:
    rig.gcs.take(kind)
    rig.step(seconds)
    return len(rig.gcs.take(kind))


def param(rig: Rig, name: str):
    rig.gcs.mav.param_request_read_send(1, 1, name.encode(), -1)
    rig.step(0.02)
    got = [m for m in rig.gcs.take("PARAM_VALUE") if m.param_id == name]
    return got[-1] if got else None


def test_every_group_streams_at_its_srn_default_and_ahrs_with_it(rig):
    for group in ARDUPILOT_GROUPS:
        shown = param(rig, f"SR0_{group.name}")
        assert shown is not None and shown.param_value == group.default_hz, group.name
        assert shown.param_type == M.MAV_PARAM_TYPE_INT16
    rig.gcs.pump()
    rig.gcs.inbox.clear()
    rig.step(4.0)
    counts: dict[str, int] = {}
    for m in rig.gcs.inbox:
        counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
    for group in ARDUPILOT_GROUPS:
        for name in group.messages:
            if name == "POSITION_TARGET_LOCAL_NED":
                continue  # sent only while a setpoint is tracked
            assert counts.get(name, 0) == pytest.approx(4.0 * group.default_hz, abs=1), (group.name, name, counts)
    assert {"ATTITUDE_QUATERNION", "HOME_POSITION", "ATTITUDE_TARGET"}.isdisjoint(counts)  # in no group: off


def test_setting_srn_sets_the_whole_group_and_is_read_back(rig):
    rig.gcs.mav.param_set_send(1, 1, b"SR0_EXTRA1", 20, M.MAV_PARAM_TYPE_INT16)
    rig.step(0.05)
    echo = [m for m in rig.gcs.take("PARAM_VALUE") if m.param_id == "SR0_EXTRA1"]
    assert echo and echo[-1].param_value == 20
    assert count(rig, "ATTITUDE", 2.0) == pytest.approx(40, abs=1)
    assert count(rig, "AHRS2", 2.0) == pytest.approx(40, abs=1)
    rig.gcs.mav.param_set_send(1, 1, b"SR0_EXTRA1", 0, M.MAV_PARAM_TYPE_INT16)
    rig.step(0.05)
    assert count(rig, "ATTITUDE", 1.0) == 0 and count(rig, "AHRS2", 1.0) == 0
    assert count(rig, "VFR_HUD", 1.0) == pytest.approx(GROUP["EXTRA2"].default_hz, abs=1)  # the others go on


@pytest.mark.parametrize("bad", [-1.0, 51.0, 2.5, math.nan])
def test_a_bad_stream_rate_is_refused_with_the_parameter_named(rig, bad):
    rig.gcs.mav.param_set_send(1, 1, b"SR0_POSITION", bad, M.MAV_PARAM_TYPE_INT16)
    rig.step(0.05)
    said = "".join(rig.gcs.texts())  # (one STATUSTEXT in 50-character chunks)
    assert "param set refused: SR0_POSITION must be a whole number of Hz from 0 to 50" in said, said
    assert param(rig, "SR0_POSITION").param_value == GROUP["POSITION"].default_hz  # kept


def test_request_data_stream_sets_the_groups_and_their_srn(rig):
    rig.gcs.mav.request_data_stream_send(1, 1, M.MAV_DATA_STREAM_ALL, 0, 0)  # every group stopped
    rig.step(0.05)
    rig.gcs.inbox.clear()
    rig.step(1.0)
    rig.gcs.pump()
    assert {m.get_type() for m in rig.gcs.inbox} <= {"HEARTBEAT", "TIMESYNC"}  # ArduCopter's silence
    rig.gcs.mav.request_data_stream_send(1, 1, M.MAV_DATA_STREAM_EXTRA3, 8, 1)
    rig.step(0.05)
    assert param(rig, "SR0_EXTRA3").param_value == 8 and param(rig, "SR0_EXTRA1").param_value == 0
    assert count(rig, "AHRS", 2.0) == pytest.approx(16, abs=1)
    assert count(rig, "EKF_STATUS_REPORT", 1.0) == pytest.approx(8, abs=1)
    assert count(rig, "ATTITUDE", 1.0) == 0


def test_ahrs2_is_the_vehicles_attitude_and_position(rig):
    rig.take_off(5.0)
    rig.step(3.0)
    ahrs2 = rig.gcs.last("AHRS2")
    att = rig.gcs.last("ATTITUDE")
    pos = rig.gcs.last("GLOBAL_POSITION_INT")
    assert ahrs2 is not None and att is not None and pos is not None
    assert ahrs2.roll == pytest.approx(att.roll, abs=0.02) and ahrs2.yaw == pytest.approx(att.yaw, abs=0.02)
    assert ahrs2.altitude == pytest.approx(pos.alt / 1000.0, abs=0.3)
    assert (ahrs2.lat, ahrs2.lng) == pytest.approx((pos.lat, pos.lon), abs=30)  # degE7: a few cm
    ahrs = rig.gcs.last("AHRS")
    assert ahrs is not None and ahrs.accel_weight == 1.0 and ahrs.error_rp == 0.0


def test_the_px4_flavor_has_no_srn_and_no_ahrs():
    rig = Rig(Flavor.PX4)
    try:
        rig.gcs.mav = ardupilotmega.MAVLink(rig.gcs, srcSystem=255, srcComponent=190)
        rig.step(1.0)
        assert rig.gcs.take("AHRS") == [] and rig.gcs.take("AHRS2") == []
        rig.gcs.mav.param_request_read_send(1, 1, b"SR0_EXTRA1", -1)
        rig.step(0.05)
        assert any("unknown parameter 'SR0_EXTRA1'" in t for t in rig.gcs.texts())
    finally:
        rig.close()


def test_raw_imu_and_scaled_pressure_as_ardupilot_fills_them(rig):
    rig.step(1.5)
    imu = rig.gcs.last("RAW_IMU")
    baro = rig.gcs.last("SCALED_PRESSURE")
    assert imu is not None and baro is not None
    assert (imu.xacc, imu.yacc, imu.zacc) == (0, 0, -1000)  # at rest: -1 g on z (FRD), in milli-g
    assert (imu.xgyro, imu.ygyro, imu.zgyro) == (0, 0, 0)
    # the standard atmosphere at the home altitude (488 m AMSL)
    assert baro.press_abs == pytest.approx(1013.25 * (1 - 2.25577e-5 * 488.0) ** 5.25588, abs=0.01)
    assert baro.temperature == 2500
