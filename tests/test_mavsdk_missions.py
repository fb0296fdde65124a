"""Missions, geofences and rally points through MAVSDK-Python, both APIs (``grpc``: mavsdk-grpc with its
``mavsdk_server``; ``native``: mavsdk 4.x), against ``quadfcu serve``; and MAVSDK's published example scripts
run unchanged.

Each vehicle has a second link with a pymavlink :class:`~tests.mavsdk_helpers.Observer` that records what the
vehicle says (MISSION_ITEM_REACHED, STATUSTEXT, positions) stamped with the vehicle's simulated time, so that
hold times and speeds are measured in simulated time, not on the wall clock.

The published examples
----------------------
MAVSDK-Python's ``examples/`` (mission.py, mission_raw.py, mission_import.py, geofence.py, do_orbit.py ...) are
in its repository only: PyPI has no sdist of ``mavsdk`` (any version) or ``mavsdk-grpc``, and no wheel carries
the examples (checked for mavsdk 4.1.0 and mavsdk-grpc 4.0.5, the versions this project installs). CI, which
reaches package registries only, therefore cannot fetch them, and the project may not copy them. Their tests
run where a checkout is named:

* ``MAVSDK_PYTHON_EXAMPLES=/path/to/MAVSDK-Python/examples`` (github.com/mavlink/MAVSDK-Python): scripts for
  the gRPC API, written when that was PyPI's ``mavsdk`` (``from mavsdk import System``); they run with
  ``mavsdk`` meaning ``mavsdk_grpc``, as MAVSDK's migration guide says (``import mavsdk_grpc as mavsdk``),
  by an import alias in the interpreter that runs them: the files themselves are run as they are.
* ``MAVSDK_NATIVE_EXAMPLES=/path/to/MAVSDK/py/mavsdk/examples`` (github.com/mavlink/MAVSDK): the native
  binding's own examples (they take the connection URL as their argument).

and are skipped otherwise. Each example and its own ``quadfcu serve`` (default links, ``--speed 10``) run in a
private network namespace (``unshare -rn``: a user namespace mapping the caller to root and a network namespace
with only ``lo``, brought up inside), so the fixed port 14540 of the examples cannot collide with another test
or service on the machine.
"""

from __future__ import annotations

import asyncio
import math
import os
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from .mavsdk_helpers import (
    DRONES,
    first,
    grpc_drone,
    healthy,
    private_net_available,
    quadfcu,
    quadfcu_observed,
    run,
    run_example_in_private_net,
    tlog_messages,
)

SPEED = 3.0
MODULES = {"grpc": "mavsdk_grpc", "native": "mavsdk.asyncio"}
HOME = (47.397742, 8.545594)  # quadfcu serve's default, PX4 SITL's
NAN = float("nan")
M = mavutil.mavlink

# mavsdk_grpc finds its mavsdk_server with importlib.resources.path
pytestmark = pytest.mark.filterwarnings("ignore:path is deprecated:DeprecationWarning")


class ClientSideRefusal(AssertionError):
    """A failure inside the client, before anything reached the vehicle (the reason of an xfail)."""


class VehicleSilent(AssertionError):
    """The vehicle announced itself but did not answer (the reason of an xfail)."""


@pytest.fixture(params=sorted(DRONES))
def api(request) -> str:
    pytest.importorskip(MODULES[request.param])
    return request.param


async def ready(drone) -> None:
    """Until the vehicle reports every health flag true (what a careful MAVSDK script waits for)."""
    await drone.next("health", healthy, 60, "health with every flag true")


def offset(north_m: float, east_m: float) -> tuple[float, float]:
    """Latitude and longitude ``north_m``, ``east_m`` from home (the vehicle's own sphere, 6371 km)."""
    r = 6_371_000.0
    return (HOME[0] + math.degrees(north_m / r),
            HOME[1] + math.degrees(east_m / (r * math.cos(math.radians(HOME[0])))))


def metres_from_home(lat: float, lon: float) -> float:
    r = 6_371_000.0
    north = math.radians(lat - HOME[0]) * r
    east = math.radians(lon - HOME[1]) * r * math.cos(math.radians(HOME[0]))
    return math.hypot(north, east)


def same_float(a: float, b: float, tol: float = 1e-6) -> bool:
    return (math.isnan(a) and math.isnan(b)) or abs(a - b) <= tol


# --- a mission: upload, fly, return, land, download, clear --------------------------------------------------

ALT = 6.0
RTL_ALT = 8.0
LEGS = (  # north, east, speed after it, fly-through, acceptance radius, loiter time, camera action
    (12.0, 0.0, 4.0, True, 2.0, NAN, "TAKE_PHOTO"),
    (12.0, 12.0, 2.0, False, 1.0, 3.0, "NONE"),
    (0.0, 12.0, NAN, True, 2.0, NAN, "NONE"),
)
# what MAVSDK's mission plugin makes of LEGS with return-to-launch after the mission: NAV_WAYPOINT (param1 the
# hold: 0 fly-through, 0.5 s otherwise), DO_CHANGE_SPEED after a waypoint with a speed, the camera item, NAV_DELAY
# for a loiter time, NAV_RETURN_TO_LAUNCH at the end
RAW_COMMANDS = [M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_CMD_IMAGE_START_CAPTURE,
                M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_CMD_NAV_DELAY,
                M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_RETURN_TO_LAUNCH]
WP_A, SPEED_A, PHOTO, WP_B, SPEED_B, DELAY_B, WP_C, RTL_ITEM = range(8)


def mission_items(t) -> list:
    items = []
    for north, east, speed, through, radius, loiter, camera in LEGS:
        lat, lon = offset(north, east)
        items.append(t.MissionItem(lat, lon, ALT, speed, through, NAN, NAN, t.MissionItem.CameraAction[camera],
                                   loiter, NAN, radius, NAN, NAN, t.MissionItem.VehicleAction.NONE))
    return items


def test_mission_upload_fly_return_land_download_clear(api):
    async def scenario():
        with quadfcu_observed(speed=SPEED) as (port, obs):
            async with DRONES[api](port) as drone:
                await ready(drone)
                await fly_mission(drone, obs)

    run(scenario(), 120)


async def fly_mission(drone, obs) -> None:
    t = drone.types
    await drone.action.set_return_to_launch_altitude(RTL_ALT)
    assert await drone.action.get_return_to_launch_altitude() == pytest.approx(RTL_ALT)
    await drone.mission.set_return_to_launch_after_mission(True)
    await drone.mission.upload_mission(t.MissionPlan(mission_items(t)))

    # what the vehicle holds, item by item, as MAVSDK assembled it
    raw = await drone.mission_raw.download_mission()
    assert [item.command for item in raw] == RAW_COMMANDS
    assert [item.current for item in raw] == [1] + [0] * (len(RAW_COMMANDS) - 1)
    assert (raw[WP_A].param1, raw[WP_A].param2) == (0.0, 2.0)
    assert (raw[WP_B].param1, raw[WP_B].param2) == (0.5, 1.0)
    assert (raw[SPEED_A].param2, raw[SPEED_B].param2) == (4.0, 2.0)
    assert raw[DELAY_B].param1 == 3.0
    assert (raw[PHOTO].param2, raw[PHOTO].param3) == (0.0, 1.0)  # one picture
    for item, (north, east, *_) in zip([raw[WP_A], raw[WP_B], raw[WP_C]], LEGS):
        lat, lon = offset(north, east)
        # mavsdk_server 4.0.5 sends GLOBAL_RELATIVE_ALT_INT (6), libcmavsdk 4.1.0 GLOBAL_RELATIVE_ALT (3): kept as sent
        assert item.frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
        assert (item.x, item.y, item.z) == (round(lat * 1e7), round(lon * 1e7), ALT)

    progress: list[tuple[int, int]] = []

    async def follow():
        async for p in drone.subscribe(drone.mission, "mission_progress"):
            progress.append((p.current, p.total))

    follower = asyncio.create_task(follow())
    modes: list[str] = []

    async def log_modes():
        async for mode in drone.stream("flight_mode"):
            if not modes or modes[-1] != mode.name:
                modes.append(mode.name)

    mode_logger = asyncio.create_task(log_modes())
    mark = obs.mark()
    try:
        await drone.action.arm()
        await drone.mission.start_mission()
        await drone.next("flight_mode", lambda m: m.name == "MISSION", 10, "flight mode MISSION")
        finished = False
        for _ in range(300):  # at most 60 s of wall time
            if await drone.mission.is_mission_finished():
                finished = True
                break
            await asyncio.sleep(0.2)
        assert finished, f"mission not finished; progress {progress}, modes {modes}, reached " \
                         f"{[m.seq for _, m in obs.messages('MISSION_ITEM_REACHED', mark)]}"
        await drone.next("flight_mode", lambda m: m.name == "RETURN_TO_LAUNCH", 10, "flight mode RETURN_TO_LAUNCH")
        await first(drone.stream("armed"), lambda armed: not armed, 60, "disarmed after the return")
        await asyncio.sleep(0.5)
    finally:
        for task in (follower, mode_logger):
            task.cancel()
    assert progress, "no mission_progress"
    currents = [c for c, _ in progress]
    assert currents == sorted(currents) and progress[-1] == (3, 3), progress
    assert "MISSION" in modes and modes[modes.index("MISSION"):][:2] == ["MISSION", "RETURN_TO_LAUNCH"], modes

    # every item done once, in order; none for the RTL item (PX4 sends none: the mission is complete)
    reached = obs.messages("MISSION_ITEM_REACHED", mark)
    assert [m.seq for _, m in reached] == list(range(RTL_ITEM)), [m.seq for _, m in reached]
    at = {m.seq: t_sim for t_sim, m in reached}
    # waypoint B: reached on arrival, then its 0.5 s hold, the speed item, and the 3 s NAV_DELAY (simulated time)
    assert 3.3 <= at[DELAY_B] - at[WP_B] <= 4.5, at
    texts = obs.texts(mark)
    assert any("IMAGE_START_CAPTURE" in text and "payload" in text for text in texts), texts
    # speeds (simulated time stamps): the leg A-B at most 4 m/s, B-C at 2 m/s
    positions = obs.messages("GLOBAL_POSITION_INT", mark)

    def top_speed(t0: float, t1: float) -> float:
        return max(math.hypot(m.vx, m.vy) / 100.0 for t_sim, m in positions if t0 <= t_sim <= t1)

    assert top_speed(at[SPEED_A] + 1.5, at[WP_B]) <= 4.0 + 0.25
    assert 1.8 <= top_speed(at[DELAY_B], at[WP_C]) <= 2.0 + 0.15
    # the return: at RTL_RETURN_ALT, landed at home
    after = [m for t_sim, m in positions if t_sim > at[WP_C]]
    assert max(m.relative_alt for m in after) / 1000.0 == pytest.approx(RTL_ALT, abs=0.5)
    last = after[-1]
    assert metres_from_home(last.lat * 1e-7, last.lon * 1e-7) < 1.0
    assert abs(last.relative_alt) / 1000.0 < 0.15

    # the download gives back the items, and the RTL after the mission
    plan = await drone.mission.download_mission()
    got = plan.mission_items
    assert len(got) == len(LEGS)
    for item, (north, east, speed, through, radius, loiter, camera) in zip(got, LEGS):
        lat, lon = offset(north, east)
        assert item.latitude_deg == pytest.approx(lat, abs=1.5e-7)
        assert item.longitude_deg == pytest.approx(lon, abs=1.5e-7)
        assert item.relative_altitude_m == pytest.approx(ALT)
        assert same_float(item.speed_m_s, speed), (item.speed_m_s, speed)
        assert item.is_fly_through is through
        assert item.acceptance_radius_m == pytest.approx(radius)
        assert same_float(item.loiter_time_s, loiter), (item.loiter_time_s, loiter)
        assert item.camera_action.name == camera
        assert math.isnan(item.yaw_deg)
    assert await drone.mission.get_return_to_launch_after_mission() is True

    mark = obs.mark()
    await drone.mission.clear_mission()
    assert (await drone.mission.download_mission()).mission_items == []
    assert await drone.mission_raw.download_mission() == []
    assert obs.wait("MISSION_CURRENT", lambda m: m.mission_state == M.MISSION_STATE_NO_MISSION, 5, mark), \
        "MISSION_CURRENT does not say NO_MISSION after the clear"


# --- geofence and rally points ---------------------------------------------------------------------------------

SQUARE = [(-50.0, -50.0), (50.0, -50.0), (50.0, 50.0), (-50.0, 50.0)]


def fence_data(t, circles: list | None = None):
    polygon = t.Polygon([t.Point(*offset(n, e)) for n, e in SQUARE], t.FenceType.INCLUSION)
    if circles is None:
        circles = [t.Circle(t.Point(*offset(20.0, 20.0)), 5.0, t.FenceType.EXCLUSION)]
    return t.GeofenceData([polygon], circles)


def raw_item(t, seq, frame, command, p1, north, east, alt, kind, current=0, autocontinue=0):
    lat, lon = offset(north, east)
    return t.RawItem(seq, frame, command, current, autocontinue, p1, 0.0, 0.0, 0.0, round(lat * 1e7),
                     round(lon * 1e7), alt, kind)


def raw_fields(item) -> tuple:
    return (item.seq, item.frame, item.command, item.param1, item.x, item.y, item.z, item.mission_type)


def test_geofence_and_rally_upload_download_clear(api):
    async def scenario():
        with quadfcu(speed=SPEED) as port:
            async with DRONES[api](port) as drone:
                await ready(drone)
                await check_fence_and_rally(drone)

    run(scenario(), 60)


async def check_fence_and_rally(drone) -> None:
    t = drone.types
    # the geofence plugin: an inclusion polygon and an exclusion circle
    await drone.geofence.upload_geofence(fence_data(t))
    got = await drone.geofence.download_geofence()
    assert len(got.polygons) == 1 and len(got.circles) == 1
    assert got.polygons[0].fence_type.name == "INCLUSION"
    for point, (n, e) in zip(got.polygons[0].points, SQUARE, strict=True):
        lat, lon = offset(n, e)
        assert (point.latitude_deg, point.longitude_deg) == (pytest.approx(lat, abs=1.5e-7),
                                                             pytest.approx(lon, abs=1.5e-7))
    circle = got.circles[0]
    assert circle.fence_type.name == "EXCLUSION" and circle.radius == pytest.approx(5.0)
    assert circle.point.latitude_deg == pytest.approx(offset(20.0, 20.0)[0], abs=1.5e-7)
    fence = await drone.mission_raw.download_geofence()
    assert [(i.command, i.param1) for i in fence] == [(M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 4.0)] * 4 + \
        [(M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 5.0)]
    assert {i.mission_type for i in fence} == {M.MAV_MISSION_TYPE_FENCE}
    # polygons only (the older form of the call: no circles)
    await drone.geofence.upload_geofence(fence_data(t, circles=[]))
    got = await drone.geofence.download_geofence()
    assert (len(got.polygons), len(got.circles)) == (1, 0)

    # mission_raw: a fence of an exclusion triangle, an inclusion circle and a return point, item for item
    kind = M.MAV_MISSION_TYPE_FENCE
    glob = M.MAV_FRAME_GLOBAL
    raw = [raw_item(t, 0, glob, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, 3, 10, 10, 0.0, kind, current=1),
           raw_item(t, 1, glob, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, 3, 20, 10, 0.0, kind),
           raw_item(t, 2, glob, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, 3, 15, 20, 0.0, kind),
           raw_item(t, 3, glob, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 80.0, 0, 0, 0.0, kind),
           raw_item(t, 4, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_FENCE_RETURN_POINT, 0, -5, 0, 10.0, kind)]
    await drone.mission_raw.upload_geofence(raw)
    assert [raw_fields(i) for i in await drone.mission_raw.download_geofence()] == [raw_fields(i) for i in raw]

    # rally points
    rally_kind = M.MAV_MISSION_TYPE_RALLY
    rally = [raw_item(t, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_RALLY_POINT, 0, 30, 0, 10.0,
                      rally_kind, current=1),
             raw_item(t, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_RALLY_POINT, 0, -30, 0, 12.0,
                      rally_kind)]
    await drone.mission_raw.upload_rally_points(rally)
    assert [raw_fields(i) for i in await drone.mission_raw.download_rallypoints()] == [raw_fields(i) for i in rally]

    # the plan types are independent: a mission upload and its clear leave fence and rally points alone
    lat, lon = offset(10.0, 0.0)
    await drone.mission_raw.upload_mission([t.RawItem(0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT,
                                                      1, 1, 0.0, 0.0, 0.0, NAN, round(lat * 1e7), round(lon * 1e7),
                                                      5.0, M.MAV_MISSION_TYPE_MISSION)])
    await drone.mission_raw.clear_mission()
    assert await drone.mission_raw.download_mission() == []
    assert len(await drone.mission_raw.download_geofence()) == len(raw)
    assert len(await drone.mission_raw.download_rallypoints()) == len(rally)

    await drone.geofence.clear_geofence()
    assert await drone.mission_raw.download_geofence() == []
    got = await drone.geofence.download_geofence()
    assert (len(got.polygons), len(got.circles)) == (0, 0)
    assert len(await drone.mission_raw.download_rallypoints()) == len(rally)


@pytest.mark.xfail(
    strict=True, raises=ClientSideRefusal,
    reason="MAVSDK, emulator-independent: MAVSDK-Python's published geofence.py sends its polygon with "
           "Circle(Point(0, 0), 0, INCLUSION) ('necessary in the geofence data'); the geofence plugin of the "
           "MAVSDK C++ library in mavsdk_server 4.0.5 and libcmavsdk 4.1.0 answers upload_geofence() with "
           "INVALID_ARGUMENT before sending anything: the vehicle's tlog has no MISSION_COUNT at all (a radius 5 "
           "circle in the same call uploads). The vehicle takes that circle when it is sent: see "
           "test_raw_fence_with_zero_radius_circle")
def test_geofence_plugin_with_the_published_examples_zero_radius_circle(api, tmp_path):
    async def scenario():
        with quadfcu("--log", str(tmp_path), speed=SPEED) as port:
            async with DRONES[api](port) as drone:
                await ready(drone)
                t = drone.types
                data = fence_data(t, circles=[t.Circle(t.Point(0.0, 0.0), 0.0, t.FenceType.INCLUSION)])
                try:
                    await drone.geofence.upload_geofence(data)
                except Exception as error:  # GeofenceError, of either API
                    return error
                got = await drone.geofence.download_geofence()
                assert (len(got.polygons), len(got.circles)) == (1, 1)
                return None

    error = run(scenario(), 60)
    if error is not None:
        counts = [m for m in tlog_messages(tmp_path, {"MISSION_COUNT"}) if m.get_srcSystem() != 1]
        if "INVALID_ARGUMENT" in str(error) and not counts:
            raise ClientSideRefusal(f"upload_geofence: {error}; no MISSION_COUNT reached the vehicle")
        raise AssertionError(f"upload_geofence: {error}; the vehicle got {[str(m) for m in counts]}")


def test_raw_fence_with_zero_radius_circle(api, tmp_path):
    """The circle MAVSDK-Python's geofence.py uploads (radius 0 at 0, 0), sent item by item: taken and given back,
    as PX4 takes it (mavlink_mission.cpp stores circle_radius = param1 unchecked)."""
    async def scenario():
        with quadfcu("--log", str(tmp_path), speed=SPEED) as port:
            async with DRONES[api](port) as drone:
                await ready(drone)
                t = drone.types
                kind = M.MAV_MISSION_TYPE_FENCE
                items = [raw_item(t, i, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 4,
                                  n, e, 0.0, kind, current=int(i == 0)) for i, (n, e) in enumerate(SQUARE)]
                items.append(t.RawItem(4, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 0, 0, 0.0,
                                       0.0, 0.0, 0.0, 0, 0, 0.0, kind))
                try:
                    await drone.mission_raw.upload_geofence(items)
                except Exception as error:  # MissionRawError, of either API
                    return error
                got = await drone.mission_raw.download_geofence()
                assert [raw_fields(i) for i in got] == [raw_fields(i) for i in items]
                return None

    error = run(scenario(), 60)
    if error is not None:
        acks = [m for m in tlog_messages(tmp_path, {"MISSION_ACK"})
                if m.get_srcSystem() == 1 and m.mission_type == M.MAV_MISSION_TYPE_FENCE]
        raise AssertionError(f"upload_geofence (mission_raw): {error}; the vehicle's MISSION_ACKs: "
                             f"{[str(m) for m in acks]}")


# --- a script that starts with the vehicle ----------------------------------------------------------------------


def test_mission_upload_right_after_connecting_to_a_cold_started_vehicle(tmp_path):
    """Started with a cold kernel cache (the first start after a change of a kernel module, or on a fresh
    machine), quadfcu serve compiles its kernels before it opens a link: MAVSDK takes the first heartbeat as
    "connected" (as the published examples wait for), and an upload sent then is answered. (It used to send
    heartbeats for about 15 s before anything else, and such an upload timed out.)"""
    pytest.importorskip("mavsdk_grpc")

    async def scenario():
        cold = {"QUADFCU_CACHE_DIR": str(tmp_path / "kernels")}
        with quadfcu_observed(speed=SPEED, env=cold) as (port, obs):
            # the cold compile takes 21-56 s alone, by the machine, more beside other tests
            async with grpc_drone(port, timeout=180) as drone:  # returns once MAVSDK says connected
                lat, lon = offset(10.0, 0.0)
                item = drone.types.RawItem(0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT, 1, 1,
                                           0.0, 0.0, 0.0, NAN, round(lat * 1e7), round(lon * 1e7), 5.0,
                                           M.MAV_MISSION_TYPE_MISSION)
                try:
                    await drone.mission_raw.upload_mission([item])
                except Exception as error:  # MissionRawError
                    if "TIMEOUT" not in str(error):
                        raise
                    obs.wait("GLOBAL_POSITION_INT", timeout=60)
                    walls = {}
                    for wall, _, msg in list(obs.log):
                        walls.setdefault(msg.get_type(), wall)
                    gap = walls.get("GLOBAL_POSITION_INT", math.inf) - walls.get("HEARTBEAT", math.inf)
                    raise VehicleSilent(f"upload_mission right after connecting: {error}; the first telemetry "
                                        f"came {gap:.1f} s of wall time after the first heartbeat") from None
                assert len(await drone.mission_raw.download_mission()) == 1

    run(scenario(), 300)


# --- the published examples, unchanged ------------------------------------------------------------------------

GRPC_EXAMPLES = "MAVSDK_PYTHON_EXAMPLES"
NATIVE_EXAMPLES = "MAVSDK_NATIVE_EXAMPLES"
NOT_PUBLISHED = ("PyPI publishes no sdist of mavsdk or mavsdk-grpc and no wheel carries the examples; set {var} "
                 "to the examples folder of a checkout of {repo} to run them")


def example_path(variable: str, repo: str, name: str) -> Path:
    folder = os.environ.get(variable)
    if not folder:
        pytest.skip(NOT_PUBLISHED.format(var=variable, repo=repo))
    path = Path(folder) / name
    if not path.is_file():
        pytest.skip(f"{path} not found")
    why = private_net_available()
    if why:
        pytest.skip(f"no private network namespace for the fixed port 14540: {why}")
    return path


def grpc_example(name: str) -> Path:
    pytest.importorskip("mavsdk_grpc")
    return example_path(GRPC_EXAMPLES, "github.com/mavlink/MAVSDK-Python", name)


def show(summary: dict) -> str:
    return (f"exit {summary['exit']} after {summary['wall_s']} s wall, {summary['sim_s']:.0f} s simulated\n"
            f"--- example:\n{summary['output'][-3000:]}\n--- vehicle said: {summary['texts'][-30:]}\n"
            f"--- quadfcu serve:\n{summary['serve'][-1500:]}")


def test_example_mission(tmp_path):
    """mission.py: three waypoints at 25 m, RTL after the mission (PX4's RTL_RETURN_ALT 60 m), ends landed."""
    summary = run_example_in_private_net(grpc_example("mission.py"), tmp_path, timeout=150)
    assert summary["exit"] == 0, show(summary)
    assert "Mission progress: 3/3" in summary["output"], show(summary)
    # each waypoint is followed by its DO_CHANGE_SPEED (speed 10); no MISSION_ITEM_REACHED for the RTL item
    assert summary["reached"] == list(range(6)), show(summary)
    assert "mode: rtl" in summary["texts"], show(summary)
    assert abs(summary["last_position"][2]) < 0.2, show(summary)


def test_example_mission_raw(tmp_path):
    summary = run_example_in_private_net(grpc_example("mission_raw.py"), tmp_path, timeout=60)
    assert summary["exit"] == 0 and "-- Done" in summary["output"], show(summary)


def test_example_mission_import(tmp_path):
    """mission_import.py: QGroundControl's example-mission.plan, imported and uploaded (mission and rally)."""
    summary = run_example_in_private_net(grpc_example("mission_import.py"), tmp_path, timeout=60)
    assert summary["exit"] == 0 and "Mission uploaded" in summary["output"], show(summary)


@pytest.mark.xfail(
    strict=True, raises=ClientSideRefusal,
    reason="MAVSDK, emulator-independent: geofence.py uploads Circle(Point(0, 0), 0, INCLUSION) beside its "
           "polygon; MAVSDK refuses it (GeofenceError INVALID_ARGUMENT) before any MISSION_COUNT is sent (see "
           "test_geofence_plugin_with_the_published_examples_zero_radius_circle)")
def test_example_geofence(tmp_path):
    summary = run_example_in_private_net(grpc_example("geofence.py"), tmp_path, timeout=15, tlog=True)
    if summary["exit"] != 0 and "GeofenceError: INVALID_ARGUMENT" in summary["output"]:
        counts = [m for m in tlog_messages(tmp_path / "tlog", {"MISSION_COUNT"}) if m.get_srcSystem() != 1]
        if not counts:
            raise ClientSideRefusal("geofence.py: GeofenceError INVALID_ARGUMENT; no MISSION_COUNT reached the "
                                    "vehicle")
    assert summary["exit"] == 0 and "Geofence uploaded!" in summary["output"], show(summary)


def test_example_do_orbit(tmp_path):
    """do_orbit.py: arm, takeoff, 10 s, DO_ORBIT (10 m, 2 m/s) watched for 60 s of wall time, RTL. Its sleeps
    are wall time, so it takes about 75 s whatever the speed-up."""
    summary = run_example_in_private_net(grpc_example("do_orbit.py"), tmp_path, timeout=150)
    assert summary["exit"] == 0 and "--- Landing" in summary["output"], show(summary)
    assert "mode: orbit" in summary["texts"] and summary["orbit_status"] > 0, show(summary)
    assert "mode: rtl" in summary["texts"], show(summary)


def test_native_example_mission(tmp_path):
    """The native binding's mission.py (mavlink/MAVSDK py/mavsdk/examples): six waypoints with camera actions,
    a pause and a continue, RTL, ends disarmed."""
    pytest.importorskip("mavsdk")
    path = example_path(NATIVE_EXAMPLES, "github.com/mavlink/MAVSDK (py/mavsdk/examples)", "mission.py")
    summary = run_example_in_private_net(path, tmp_path, example_args=("udpin://0.0.0.0:14540",),
                                         alias_grpc=False, timeout=150)
    assert summary["exit"] == 0 and "Disarmed, exiting." in summary["output"], show(summary)
    assert "Mission status update: 6 / 6" in summary["output"], show(summary)


# --- orbit ----------------------------------------------------------------------------------------------------

def test_action_do_orbit(api):
    """MAVSDK's action.do_orbit (COMMAND_INT DO_ORBIT, GLOBAL_INT, altitude AMSL): the vehicle circles the
    centre at the radius and speed, and says so in ORBIT_EXECUTION_STATUS."""
    async def scenario():
        with quadfcu_observed(speed=SPEED) as (port, obs):
            async with DRONES[api](port) as drone:
                await ready(drone)
                await drone.action.set_takeoff_altitude(5.0)
                await drone.action.arm()
                await drone.action.takeoff()
                await drone.next("position", lambda p: p.relative_altitude_m > 4.8, 30, "the climb")
                lat, lon = offset(8.0, 0.0)
                module = __import__("mavsdk_grpc.action" if drone.api == "grpc" else "mavsdk.plugins.action",
                                    fromlist=["OrbitYawBehavior"])
                since = obs.mark()
                await drone.action.do_orbit(6.0, 1.5, module.OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER, lat, lon,
                                            488.0 + 5.0)
                found = obs.wait("ORBIT_EXECUTION_STATUS", timeout=10, since=since)
                assert found is not None, "no ORBIT_EXECUTION_STATUS"
                _, status = found
                assert status.radius == pytest.approx(6.0) and status.x == round(lat * 1e7)
                distances = []
                end = time.monotonic() + 12.0  # about 36 s of flight at --speed 3: on the circle in the second half
                while time.monotonic() < end:
                    p = await drone.next("position")
                    north = (p.latitude_deg - lat) * 111_195.0
                    east = (p.longitude_deg - lon) * 111_195.0 * math.cos(math.radians(lat))
                    distances.append(math.hypot(north, east))
                late = distances[len(distances) // 2:]
                assert late and max(abs(d - 6.0) for d in late) < 0.3, late

    run(scenario(), 90)
