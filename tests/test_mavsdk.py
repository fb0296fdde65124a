"""MAVSDK-Python flies the emulator, as a published MAVSDK script would fly PX4 SITL, through both of its APIs:
the classic gRPC one (``mavsdk-grpc``, with its bundled ``mavsdk_server``) and the native ``mavsdk`` 4.x.

Needs ``mavsdk-grpc==4.0.5`` and ``mavsdk==4.1.0`` from PyPI; each API's tests are skipped without its package.
The simulation runs at ``SPEED`` times the wall clock: MAVSDK's timers (heartbeat timeout, command retries,
offboard setpoints at 20 Hz) run on the wall clock, and offboard needs a setpoint every COM_OF_LOSS_T = 1 s of
simulated time.
"""

from __future__ import annotations

import asyncio
import math
import time

import pytest

from fcu.control.params import hover_thrust_fraction
from sim.vehicle import PAPER_VEHICLE

from .mavsdk_helpers import DRONES, HEALTH_FIELDS, ModeLog, first, healthy, quadfcu, run

SPEED = 3.0
MODULES = {"grpc": "mavsdk_grpc", "native": "mavsdk.asyncio"}
HOME = (47.397742, 8.545594)  # quadfcu serve's default, PX4 SITL's
TARGET_NORTH, TARGET_YAW = 5.0, 90.0

# mavsdk_grpc finds its mavsdk_server with importlib.resources.path
pytestmark = pytest.mark.filterwarnings("ignore:path is deprecated:DeprecationWarning")


@pytest.fixture(params=sorted(DRONES))
def api(request) -> str:
    pytest.importorskip(MODULES[request.param])
    return request.param


def angle_error(a_deg: float, b_deg: float) -> float:
    return abs((a_deg - b_deg + 180.0) % 360.0 - 180.0)


async def wait_healthy(drone, timeout: float = 15.0):
    health = await drone.next("health", healthy, timeout, "health with every flag true")
    assert all(getattr(health, f) for f in HEALTH_FIELDS)
    return health


async def airborne(drone):
    """Healthy, armed, taken off and in HOLD at the takeoff altitude."""
    await wait_healthy(drone)
    await drone.action.arm()
    await drone.action.takeoff()
    await drone.next("flight_mode", lambda m: m.name == "HOLD", 20, "HOLD after the takeoff")


def test_connect_health_home_and_state(api):
    async def scenario():
        with quadfcu(speed=SPEED) as port:
            async with DRONES[api](port) as drone:
                await wait_healthy(drone)
                assert await drone.next("health_all_ok", bool, 5, "health_all_ok true")
                home = await drone.next("home", lambda h: not math.isnan(h.latitude_deg))
                assert home.latitude_deg == pytest.approx(HOME[0], abs=1e-6)
                assert home.longitude_deg == pytest.approx(HOME[1], abs=1e-6)
                assert home.relative_altitude_m == pytest.approx(0.0, abs=0.1)
                position = await drone.next("position")
                assert position.latitude_deg == pytest.approx(HOME[0], abs=1e-6)
                assert position.relative_altitude_m == pytest.approx(0.0, abs=0.1)
                assert (await drone.next("flight_mode")).name == "HOLD"
                assert (await drone.next("landed_state")).name == "ON_GROUND"
                assert not await drone.next("armed")
                assert not await drone.next("in_air")
                # MAVSDK's takeoff altitude is the vehicle's MIS_TAKEOFF_ALT parameter
                assert await drone.action.get_takeoff_altitude() == pytest.approx(2.5)

    run(scenario(), 45)


def test_takeoff_offboard_point_with_yaw_then_land(api):
    async def scenario():
        with quadfcu(speed=SPEED) as port:
            async with DRONES[api](port) as drone:
                t0 = time.monotonic()
                await wait_healthy(drone)
                modes = ModeLog(drone)
                try:
                    await fly(drone, modes)
                finally:
                    await modes.close()
                    print(f"{api}: flight modes {modes.changes}; flight {time.monotonic() - t0:.1f} s wall")
                assert modes.names[:6] == ["HOLD", "TAKEOFF", "HOLD", "OFFBOARD", "HOLD", "LAND"], modes.changes

    run(scenario(), 60)


async def fly(drone, modes: ModeLog) -> None:
    start = await drone.next("position")
    assert await drone.action.get_takeoff_altitude() == pytest.approx(2.5)

    await drone.action.arm()
    await drone.next("armed", bool, 5, "armed after arm()")
    await drone.action.takeoff()
    await drone.next("flight_mode", lambda m: m.name == "TAKEOFF", 5, "flight mode TAKEOFF")
    await drone.next("flight_mode", lambda m: m.name == "HOLD", 20, "flight mode HOLD after the takeoff")
    position = await drone.next("position")
    assert position.relative_altitude_m == pytest.approx(2.5, abs=0.1)
    ned = await drone.next("position_velocity_ned")
    assert -ned.position.down_m == pytest.approx(2.5, abs=0.1)
    assert await drone.next("in_air")
    assert (await drone.next("landed_state")).name == "IN_AIR"
    assert await drone.next("armed")

    # offboard: a first setpoint where it hovers, then start (PX4 refuses offboard without setpoints), then the target
    heading = (await drone.next("heading")).heading_deg
    here = drone.PositionNedYaw(ned.position.north_m, ned.position.east_m, ned.position.down_m, heading)
    await drone.offboard.set_position_ned(here)
    await drone.offboard.start()
    assert await drone.offboard.is_active()
    await drone.next("flight_mode", lambda m: m.name == "OFFBOARD", 5, "flight mode OFFBOARD")
    await drone.offboard.set_position_ned(drone.PositionNedYaw(TARGET_NORTH, 0.0, -2.5, TARGET_YAW))
    ned = await drone.next(
        "position_velocity_ned",
        lambda p: abs(p.position.north_m - TARGET_NORTH) < 0.05 and abs(p.velocity.north_m_s) < 0.05,
        20, f"offboard reaching {TARGET_NORTH} m north and stopping there")
    assert ned.position.east_m == pytest.approx(0.0, abs=0.1)
    assert ned.position.down_m == pytest.approx(-2.5, abs=0.1)
    heading = await drone.next("heading", lambda h: angle_error(h.heading_deg, TARGET_YAW) < 3.0, 10,
                               f"heading {TARGET_YAW} deg")
    euler = await drone.next("attitude_euler")
    assert angle_error(euler.yaw_deg, TARGET_YAW) < 3.0, euler.yaw_deg
    assert (await drone.next("flight_mode")).name == "OFFBOARD"
    position = await drone.next("position")
    assert position.latitude_deg > start.latitude_deg + 4.0 / 111_320  # 5 m north raised the latitude
    assert position.longitude_deg == pytest.approx(start.longitude_deg, abs=0.1 / 75_000)

    # offboard stop is a switch to HOLD, as MAVSDK does it for PX4
    await drone.offboard.stop()
    await drone.next("flight_mode", lambda m: m.name == "HOLD", 5, "flight mode HOLD after offboard stop")
    assert not await drone.offboard.is_active()

    await drone.action.land()
    await drone.next("flight_mode", lambda m: m.name == "LAND", 5, "flight mode LAND")
    await drone.next("in_air", lambda air: not air, 30, "in_air false after land()")
    await drone.next("landed_state", lambda s: s.name == "ON_GROUND", 10, "landed_state ON_GROUND")
    await first(drone.stream("armed"), lambda armed: not armed, 30, "disarmed after landing")
    position = await drone.next("position")
    assert position.relative_altitude_m == pytest.approx(0.0, abs=0.15)


def test_offboard_attitude_and_attitude_rate(api):
    """MAVSDK's offboard.set_attitude and set_attitude_rate: the roll flown, the thrust read
    against the vehicle's hover thrust (MPC_THR_HOVER), the yaw rate turned."""
    async def scenario():
        with quadfcu(speed=SPEED) as port:
            async with DRONES[api](port) as drone:
                t = drone.types
                await drone.action.set_takeoff_altitude(5.0)
                await airborne(drone)
                await asyncio.sleep(2.0)
                hover = hover_thrust_fraction(PAPER_VEHICLE.with_rotor_limits(1.8))  # serve's vehicle's MPC_THR_HOVER
                heading = (await drone.next("heading")).heading_deg
                await drone.offboard.set_attitude(t.Attitude(0.0, 0.0, heading, hover))
                await drone.offboard.start()
                await drone.next("flight_mode", lambda m: m.name == "OFFBOARD", 5, "OFFBOARD")
                await drone.offboard.set_attitude(t.Attitude(6.0, 0.0, heading, hover))
                euler = await drone.next("attitude_euler", lambda e: abs(e.roll_deg - 6.0) < 0.5, 10,
                                         "roll 6 deg")
                assert abs(euler.pitch_deg) < 1.0
                await drone.offboard.set_attitude(t.Attitude(0.0, 0.0, heading, hover))
                await drone.next("attitude_euler", lambda e: abs(e.roll_deg) < 0.5, 10, "level again")
                start = (await drone.next("heading")).heading_deg
                await drone.offboard.set_attitude_rate(t.AttitudeRate(0.0, 0.0, 30.0, hover))
                turned = await drone.next("heading", lambda h: angle_error(h.heading_deg, start) > 60.0, 15,
                                          "turned 60 deg at 30 deg/s")
                assert (turned.heading_deg - start) % 360.0 < 180.0  # to the right (clockwise)
                await drone.offboard.set_attitude_rate(t.AttitudeRate(0.0, 0.0, 0.0, hover))
                await drone.offboard.stop()
                await drone.next("flight_mode", lambda m: m.name == "HOLD", 5, "HOLD after offboard stop")
                await drone.action.land()
                await drone.next("in_air", lambda air: not air, 40, "landed")

    run(scenario(), 90)


def test_follow_me_behind_a_target_moving_at_3_m_s(api):
    """MAVSDK's follow_me plugin: its config written as the FLW_TGT_* parameters, start() to the
    follow mode, a target moving east at 3 m/s reported with set_target_location."""
    async def scenario():
        with quadfcu(speed=SPEED) as port:
            async with DRONES[api](port) as drone:
                t = drone.types
                await airborne(drone)
                mode = t.FollowConfig.FollowAltitudeMode.CONSTANT
                await drone.follow_me.set_config(t.FollowConfig(10.0, 6.0, 0.1, mode, 5.0, 180.0))
                config = await drone.follow_me.get_config()
                assert config.follow_distance_m == pytest.approx(6.0) and config.follow_height_m == pytest.approx(10)
                home = await drone.next("position")
                m_per_deg_lon = 111_195.0 * math.cos(math.radians(home.latitude_deg))
                t0 = time.monotonic()

                def target(elapsed):  # east at 3 m/s of the vehicle's time, from 10 m east of home
                    east = 10.0 + 3.0 * elapsed * SPEED
                    return t.TargetLocation(home.latitude_deg, home.longitude_deg + east / m_per_deg_lon,
                                            home.absolute_altitude_m, 0.0, 3.0, 0.0)

                await drone.follow_me.start()  # (MAVSDK takes target locations only once started)
                await drone.next("flight_mode", lambda m: m.name == "FOLLOW_ME", 5, "FOLLOW_ME")
                # MAVSDK's follow_me plugin takes target locations once its own heartbeat handler has
                # seen the follow mode (FollowMeImpl::process_heartbeat), which on a loaded machine can
                # be a moment after the telemetry plugin has reported it: NOT_ACTIVE until then
                deadline = time.monotonic() + 2.0
                while True:
                    try:
                        await drone.follow_me.set_target_location(target(time.monotonic() - t0))
                        break
                    except Exception as exc:
                        if "NOT_ACTIVE" not in str(exc) or time.monotonic() > deadline:
                            raise
                        await asyncio.sleep(0.05)
                while (elapsed := time.monotonic() - t0) < 30.0 / SPEED:
                    await drone.follow_me.set_target_location(target(elapsed))
                    await asyncio.sleep(0.1)
                ned = await drone.next("position_velocity_ned")
                east_target = 10.0 + 3.0 * (time.monotonic() - t0) * SPEED
                assert ned.velocity.east_m_s == pytest.approx(3.0, abs=0.6)  # (wall-clock reports, a loaded machine)
                behind = east_target - ned.position.east_m
                # MAVSDK re-sends the last location at its own pace, so a report is up to about a second
                # of wall time old when it arrives (3 s of the vehicle's at 3x, 9 m at 3 m/s): the vehicle
                # keeps FLW_TGT_DST behind what it was told (tests/test_follow.py holds that to 0.2 m)
                assert 5.5 < behind < 6.0 + 3.0 * SPEED * 1.0
                assert abs(ned.position.north_m) < 0.5 and -ned.position.down_m == pytest.approx(10.0, abs=0.5)
                await drone.follow_me.stop()

    run(scenario(), 60)


def test_failure_plugin_gps_off_then_the_vehicle_descends_and_lands(api, tmp_path):
    """MAVSDK's failure plugin: GPS off in hold -> no fix, the position-loss failsafe's descent
    after EKF2_NOAID_TOUT, landed; a failure not simulated is refused (UNSUPPORTED)."""
    params = tmp_path / "failures.params"
    params.write_text("SYS_FAILURE_EN 1\n")

    async def scenario():
        with quadfcu("--params", str(params), speed=SPEED) as port:
            async with DRONES[api](port) as drone:
                t = drone.types
                await airborne(drone)
                await drone.failure.inject(t.FailureUnit.SENSOR_GPS, t.FailureType.OFF, 0)
                gps = await drone.next("gps_info", lambda g: g.fix_type.name == "NO_FIX", 5, "no GPS fix")
                assert gps.num_satellites == 0
                await drone.next("flight_mode", lambda m: m.name == "LAND", 10, "LAND after EKF2_NOAID_TOUT")
                await drone.next("in_air", lambda air: not air, 40, "landed")
                with pytest.raises(Exception, match=r"UNSUPPORTED|Unsupported"):
                    await drone.failure.inject(t.FailureUnit.SENSOR_AIRSPEED, t.FailureType.OFF, 0)

    run(scenario(), 60)


def test_calibration_plugin_runs_each_calibration_to_its_end(api):
    """MAVSDK's calibration plugin parses the vehicle's [cal] texts: gyro, accelerometer (its
    six sides), magnetometer and level horizon each run to their end."""
    async def scenario():
        with quadfcu(speed=SPEED) as port:
            async with DRONES[api](port) as drone:
                await wait_healthy(drone)
                for name in ("calibrate_gyro", "calibrate_accelerometer", "calibrate_magnetometer",
                             "calibrate_level_horizon"):
                    progress = []
                    texts = []
                    async for item in getattr(drone.calibration, name)():
                        data = item[1] if isinstance(item, tuple) else item  # native: (result, data)
                        if data.has_progress:
                            progress.append(data.progress)
                        if data.has_status_text:
                            texts.append(data.status_text)
                    assert progress and progress[-1] == pytest.approx(1.0), (name, progress)
                    if name in ("calibrate_accelerometer", "calibrate_magnetometer"):
                        sides = sum("orientation detected" in t.lower() or "side done" in t.lower() for t in texts)
                        assert sides >= 6, (name, texts)

    run(scenario(), 60)
