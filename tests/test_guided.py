"""ArduCopter's GUIDED beyond position targets, in lock-step over real UDP: the guided goto
(a MISSION_ITEM with current = 2, DroneKit's ``simple_goto``), DO_CHANGE_SPEED, the
GUID_TIMEOUT stop of velocity and attitude targets, and GUIDED_NOGPS."""

from __future__ import annotations

import math

import pytest

from fcu.vehicle.failures import FailureType, FailureUnit
from fcu.vehicle.modes import Flavor, Mode
from fcu.vehicle.plans import PlanType

from .lockstep import M, Rig

GUIDED, LOITER, GUIDED_NOGPS = 4, 5, 20
IGN_RATES = 0b0000_0111
POS_ONLY = 0b0000_1101_1111_1000  # position, no velocity, acceleration or yaw rate
VEL_ONLY = 0b0000_1101_1100_0111


def set_mode(rig: Rig, number: int):
    return rig.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number)


@pytest.fixture
def rig():
    rig = Rig(Flavor.ARDUPILOT)
    rig.take_off(10.0)
    rig.step(3.0)
    yield rig
    rig.close()


def lat_lon(rig: Rig, north_m: float, east_m: float) -> tuple[float, float]:
    """The latitude and longitude of a point ``north_m``, ``east_m`` from the vehicle."""
    x, y, z = rig.vehicle.position_m
    lat, lon, _ = rig.server.ctx.lla((x + north_m, y - east_m, z))
    return lat, lon


def goto(rig: Rig, north_m: float, east_m: float, alt_rel_m: float, legacy: bool = True):
    lat, lon = lat_lon(rig, north_m, east_m)
    frame = M.MAV_FRAME_GLOBAL_RELATIVE_ALT
    if legacy:  # DroneKit's own message: MISSION_ITEM, target 0/0, current 2
        rig.gcs.mav.mission_item_send(0, 0, 0, frame, M.MAV_CMD_NAV_WAYPOINT, 2, 0, 0, 0, 0, 0, lat, lon, alt_rel_m)
    else:
        rig.gcs.mav.mission_item_int_send(1, 1, 0, frame + 3, M.MAV_CMD_NAV_WAYPOINT, 2, 0, 0, 0, 0, 0,
                                          int(round(lat * 1e7)), int(round(lon * 1e7)), alt_rel_m)
    rig.step(0.05)
    acks = rig.gcs.take("MISSION_ACK")
    assert len(acks) == 1, acks
    return acks[0]


@pytest.mark.parametrize("legacy", [True, False], ids=["MISSION_ITEM", "MISSION_ITEM_INT"])
def test_a_guided_goto_flies_to_the_point_and_leaves_the_mission_alone(rig, legacy):
    home_z = rig.vehicle.commander.home_m[2]
    start = rig.vehicle.position_m
    ack = goto(rig, 30.0, -20.0, 15.0, legacy)
    assert ack.type == M.MAV_MISSION_ACCEPTED and ack.mission_type == M.MAV_MISSION_TYPE_MISSION
    target = (start[0] + 30.0, start[1] + 20.0, home_z + 15.0)
    assert rig.until(lambda: math.dist(rig.vehicle.position_m, target) < 0.3, 40)
    assert rig.vehicle.commander.mode is Mode.OFFBOARD  # still GUIDED
    assert rig.vehicle.commander.plans.items(PlanType.MISSION) == ()  # nothing was uploaded


def test_a_guided_goto_outside_guided_is_refused(rig):
    assert set_mode(rig, LOITER).result == M.MAV_RESULT_ACCEPTED
    rig.gcs.texts()
    held = rig.vehicle.position_m
    ack = goto(rig, 30.0, 0.0, 15.0)
    assert ack.type == M.MAV_MISSION_ERROR
    assert "guided goto refused: not in GUIDED (in LOITER)" in "".join(rig.gcs.texts())
    rig.step(5.0)
    assert math.dist(rig.vehicle.position_m, held) < 0.5


def test_do_change_speed_limits_a_guided_goto_until_the_mode_changes(rig):
    ack = rig.command(M.MAV_CMD_DO_CHANGE_SPEED, 1, 2.0, -1)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    goto(rig, 40.0, 0.0, 10.0)
    top = 0.0
    for _ in range(200):  # 10 s
        rig.step(0.05)
        top = max(top, math.hypot(*rig.vehicle.velocity_m_s[:2]))
    assert 1.8 < top < 2.15, top
    cruise = rig.vehicle.params["MPC_XY_CRUISE"]
    set_mode(rig, LOITER)
    set_mode(rig, GUIDED)  # a mode change ends the limit
    goto(rig, 40.0, 0.0, 10.0)
    top = 0.0
    for _ in range(300):
        rig.step(0.05)
        top = max(top, math.hypot(*rig.vehicle.velocity_m_s[:2]))
    assert top > 0.9 * cruise, (top, cruise)
    rig.gcs.texts()
    for bad in ((5, 2.0), (1, 0.0), (1, math.nan)):
        assert rig.command(M.MAV_CMD_DO_CHANGE_SPEED, *bad).result == M.MAV_RESULT_DENIED
    said = "".join(rig.gcs.texts())
    assert "speed type 5.0 is not 0, 1, 2 or 3" in said and "speed 0.0 m/s is not > 0, -1 or -2" in said


def test_a_velocity_target_stops_after_guid_timeout_a_position_target_does_not(rig):
    for _ in range(100):  # 2 s at 50 Hz: 3 m/s north
        rig.gcs.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, VEL_ONLY,
                                                       0, 0, 0, 3.0, 0, 0, 0, 0, 0, 0, 0)
        rig.step(0.02)
    last = rig.vehicle.t_s
    timeout = rig.vehicle.params["GUID_TIMEOUT"]
    rig.until(lambda: rig.vehicle.t_s >= last + timeout - 0.3, timeout)
    assert rig.vehicle.velocity_m_s[0] == pytest.approx(3.0, abs=0.2)  # still flying the last target
    rig.step(0.5 + 3.0)
    assert math.hypot(*rig.vehicle.velocity_m_s) < 0.2  # stopped
    assert "no new target for GUID_TIMEOUT" in "".join(rig.gcs.texts())
    x, y, z = rig.vehicle.position_m
    rig.gcs.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, POS_ONLY,
                                                   x + 0.0, -(y - 15.0), -z + 0.0, 0, 0, 0, 0, 0, 0, 0, 0)
    rig.step(15.0)  # one position target, no more: flown to the end
    assert math.dist(rig.vehicle.position_m, (x, y - 15.0, z)) < 0.3


def attitude(rig: Rig, seconds: float, roll_deg: float = 0.0, thrust: float = 0.5) -> None:
    from fcu import frames

    q = frames.quaternion_frd(math.radians(roll_deg), 0.0, 0.0)
    for _ in range(int(round(seconds / 0.02))):
        rig.gcs.mav.set_attitude_target_send(0, 1, 1, IGN_RATES, q, 0, 0, 0, thrust)
        rig.step(0.02)


def test_guided_nogps_flies_attitude_targets_only_and_levels_after_guid_timeout():
    rig = Rig(Flavor.ARDUPILOT)
    try:
        rig.step(0.5)
        assert set_mode(rig, GUIDED_NOGPS).result == M.MAV_RESULT_ACCEPTED
        assert rig.vehicle.commander.mode is Mode.GUIDED_NOGPS
        ack = rig.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0)
        assert ack.result == M.MAV_RESULT_DENIED  # ArduCopter: no takeoff command in GUIDED_NOGPS
        assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        attitude(rig, 4.0, thrust=0.9)  # a climb, by the climb-rate reading of the thrust
        assert rig.vehicle.velocity_m_s[2] > 1.0
        # a GPS loss: the position estimate goes, GUIDED_NOGPS needs none and stays
        rig.vehicle.set_param("SYS_FAILURE_EN", 1)
        ack = rig.command(M.MAV_CMD_INJECT_FAILURE, FailureUnit.SENSOR_GPS, FailureType.OFF, 0)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        attitude(rig, 2.0, roll_deg=8.0, thrust=0.5)
        assert math.degrees(rig.vehicle.attitude_rad[0]) == pytest.approx(8.0, abs=1.0)
        # a position target is ignored
        x, y, z = rig.vehicle.position_m
        rig.gcs.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, POS_ONLY,
                                                       x + 20.0, -y, -z, 0, 0, 0, 0, 0, 0, 0, 0)
        rig.step(1.0)
        assert math.degrees(rig.vehicle.attitude_rad[0]) == pytest.approx(8.0, abs=1.0)  # the last attitude
        rig.step(rig.vehicle.params["GUID_TIMEOUT"] + 2.0 - 1.0)
        assert abs(math.degrees(rig.vehicle.attitude_rad[0])) < 1.0 and abs(rig.vehicle.velocity_m_s[2]) < 0.2
        assert rig.vehicle.commander.mode is Mode.GUIDED_NOGPS
    finally:
        rig.close()


def test_guided_nogps_is_refused_in_the_px4_flavor():
    rig = Rig(Flavor.PX4)
    try:
        ack = set_mode(rig, GUIDED_NOGPS)  # (PX4 reads 20 as main mode 0 ...: no such mode)
        assert ack.result != M.MAV_RESULT_ACCEPTED and rig.vehicle.commander.mode is not Mode.GUIDED_NOGPS
    finally:
        rig.close()


def test_a_target_during_the_guided_takeoff_is_flown_at_once_with_the_speed_set_before():
    """ArduCopter's takeoff is GUIDED's: a DO_CHANGE_SPEED and a guided goto sent while it still
    climbs are taken at once (no wait for the takeoff's end, no limit dropped)."""
    rig = Rig(Flavor.ARDUPILOT)
    try:
        rig.step(0.5)
        set_mode(rig, GUIDED)
        assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        assert rig.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10.0).result == M.MAV_RESULT_ACCEPTED
        rig.step(2.0)
        climbed = rig.vehicle.position_m[2] - rig.vehicle.commander.home_m[2]
        assert rig.vehicle.commander.mode is Mode.TAKEOFF and 1.0 < climbed < 9.0, climbed
        assert rig.command(M.MAV_CMD_DO_CHANGE_SPEED, 1, 2.0, -1).result == M.MAV_RESULT_ACCEPTED
        assert goto(rig, 40.0, 0.0, 10.0).type == M.MAV_MISSION_ACCEPTED
        assert rig.vehicle.commander.mode is Mode.OFFBOARD  # GUIDED all along, to the user
        top = 0.0
        for _ in range(300):
            rig.step(0.05)
            top = max(top, math.hypot(*rig.vehicle.velocity_m_s[:2]))
        assert 1.8 < top < 2.15, top
    finally:
        rig.close()
