"""DroneKit's own SITL tests, unchanged, against the emulator's ArduPilot flavor.

dronekit2 ships its SITL test suite in the package (``dronekit.test.sitl``); its fixtures
connect to whatever ``DRONEKIT_TEST_CONNECTION`` names. Here that is ``quadfcu serve
--flavor ardupilot`` on a free UDP port, and these modules of it run in a pytest of their own:
``test_waypoints`` (upload and download through DroneKit's command sequence, the home item,
setting home, ``commands.next`` by MISSION_SET_CURRENT, an empty upload), ``test_channels``
(RC_CHANNELS read back, RC_CHANNELS_OVERRIDE per channel), ``test_parameters`` (get, set,
iterate, an unknown name), ``test_simpledemo``, ``test_state``, ``test_mode_settings``,
``test_earlyattrs``, ``test_modeavailable``, ``test_goto`` (``is_armable`` from the GPS fix and
EKF_STATUS_REPORT, GUIDED arm, ``simple_takeoff``, two ``simple_goto``, RTL) and
``test_locations``; and the connection's: ``test_capability_and_version`` (MAVLink FTP and the
float mission protocol advertised, the version word), ``test_errprinter`` (the banner on
MAV_CMD_DO_SEND_BANNER), ``test_110`` and ``test_115`` (attribute and message listeners),
``test_12`` (a parameter set within a second), ``test_mavlink`` (a second DroneKit through
DroneKit's own MAVLink pipe), ``test_timeout`` and ``test_vehicleclass``. The two left out
check ArduPilot internals: ``test_zz_sensor_calibration`` and ``test_reboot``.
"""

from __future__ import annotations

import csv as csv_module
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fcu.frames import EARTH_RADIUS_M

from .mavclient import free_udp_port, stop

pytest.importorskip("dronekit", reason="dronekit2 is a test extra (pip install -e '.[test]')")


#: DroneKit's SITL test modules in two groups, each against a vehicle of its own, side by side
#: under pytest-xdist; and how many tests each group has
GROUPS = {
    "flight": (("test_waypoints", "test_channels", "test_parameters", "test_simpledemo", "test_state",
                "test_mode_settings", "test_earlyattrs", "test_modeavailable", "test_goto", "test_locations"), 17),
    "connection": (("test_capability_and_version", "test_errprinter", "test_110", "test_115", "test_12",
                    "test_mavlink", "test_timeout", "test_vehicleclass"), 9),
}


@pytest.mark.parametrize("group", GROUPS)
def test_dronekits_own_sitl_tests_pass_unchanged(tmp_path, group):
    modules, passing = GROUPS[group]
    port = free_udp_port()
    serve = subprocess.Popen([sys.executable, "-m", "fcu.cli", "serve", "--flavor", "ardupilot", "--speed", "2",
                              "--no-default-links", "--link", f"udpout:127.0.0.1:{port}"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    try:
        run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:quadfcu",
                              "--pyargs", *(f"dronekit.test.sitl.{m}" for m in modules)],
                             env={**os.environ, "DRONEKIT_TEST_CONNECTION": f"udpin:127.0.0.1:{port}"},
                             capture_output=True, text=True, timeout=300, cwd=tmp_path)
    finally:
        stop(serve)
    summary = run.stdout.strip().splitlines()[-1] if run.stdout.strip() else ""
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-2000:]
    assert f"{passing} passed" in summary and "skipped" not in summary, summary


def guide_example() -> str:
    """The DroneKit script of docs/guide.md ("The ArduPilot flavor with DroneKit and MAVProxy")."""
    text = (Path(__file__).resolve().parents[1] / "docs" / "guide.md").read_text()
    section = text.split("### The ArduPilot flavor with DroneKit and MAVProxy", 1)[1]
    return section.split("```python\n", 1)[1].split("```", 1)[0]


def test_the_guides_dronekit_script_takes_off_and_goes_north_at_its_groundspeed(tmp_path):
    """The guide's script, its port the only change: armable, GUIDED, takeoff to 10 m, then
    ``simple_goto`` 33 m north at groundspeed 3 until it is there. The flight log's true
    state shows the climb, the leg flown at most at the groundspeed, and the end point."""
    script = guide_example()
    port = free_udp_port()
    assert "udpin:0.0.0.0:14550" in script
    (tmp_path / "example.py").write_text(script.replace("udpin:0.0.0.0:14550", f"udpin:127.0.0.1:{port}"))
    serve = subprocess.Popen([sys.executable, "-m", "fcu.cli", "serve", "--flavor", "ardupilot", "--speed", "2",
                              "--no-default-links", "--link", f"udpout:127.0.0.1:{port}", "--log", str(tmp_path)],
                             stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    try:
        run = subprocess.run([sys.executable, str(tmp_path / "example.py")], capture_output=True, text=True,
                             timeout=120, cwd=tmp_path)
    finally:
        stop(serve)
    assert run.returncode == 0 and "there:" in run.stdout, run.stdout[-2000:] + run.stderr[-2000:]
    (csv,) = tmp_path.glob("flight-*.csv")
    rows = list(csv_module.DictReader(csv.open()))
    x = [float(r["x_m"]) for r in rows]
    z = [float(r["z_m"]) for r in rows]
    speed = [math.hypot(float(r["vx_m_per_s"]), float(r["vy_m_per_s"])) for r in rows]
    assert max(z) == pytest.approx(10.0, abs=0.3)
    assert 32.0 < x[-1] < 34.5, x[-1]  # 0.0003 deg of latitude north: 33.4 m (the loop ends at 32.2)
    assert 2.7 < max(speed) <= 3.0 + 0.1, max(speed)  # the leg at the groundspeed asked for


def test_dronekit_uploads_a_mission_with_vehicle_commands_flies_it_in_auto_and_returns_with_rtl():
    """In-process DroneKit, as its mission_basic example: `vehicle.commands` cleared, a takeoff
    and two waypoints added and uploaded (the legacy MISSION_ITEM protocol, home as item 0),
    GUIDED takeoff, AUTO until `commands.next` passes the last waypoint (the vehicle there),
    then RTL until it has landed and disarmed."""
    from dronekit import Command, VehicleMode, connect
    from pymavlink import mavutil

    mav = mavutil.mavlink
    port = free_udp_port()
    serve = subprocess.Popen([sys.executable, "-m", "fcu.cli", "serve", "--flavor", "ardupilot", "--speed", "5",
                              "--no-default-links", "--link", f"udpout:127.0.0.1:{port}"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    vehicle = connect(f"udpin:127.0.0.1:{port}", wait_ready=True, heartbeat_timeout=30)
    try:
        cmds = vehicle.commands
        cmds.download()
        cmds.wait_ready()
        cmds.clear()
        home = vehicle.location.global_frame
        north = 30.0 / (math.radians(1.0) * EARTH_RADIUS_M)  # 30 m as degrees of latitude
        frame = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT
        cmds.add(Command(0, 0, 0, frame, mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 0, 8))
        cmds.add(Command(0, 0, 0, frame, mav.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, 0, 0, home.lat + north, home.lon, 8))
        cmds.add(Command(0, 0, 0, frame, mav.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, 0, 0, home.lat + north, home.lon
                         + north / math.cos(math.radians(home.lat)), 12))
        cmds.upload()
        cmds.download()
        cmds.wait_ready()
        assert cmds.count == 3 and cmds[2].z == 12
        end = time.monotonic() + 30
        while not vehicle.is_armable and time.monotonic() < end:
            time.sleep(0.2)
        vehicle.mode = VehicleMode("GUIDED")
        vehicle.armed = True
        while not vehicle.armed and time.monotonic() < end:
            time.sleep(0.1)
        vehicle.simple_takeoff(8)
        while vehicle.location.global_relative_frame.alt < 7.5 and time.monotonic() < end:
            time.sleep(0.1)
        vehicle.commands.next = 0
        vehicle.mode = VehicleMode("AUTO")
        end = time.monotonic() + 40
        seen = set()
        def from_home() -> tuple[float, float, float]:
            here = vehicle.location.global_relative_frame
            return (math.radians(here.lat - home.lat) * EARTH_RADIUS_M,
                    math.radians(here.lon - home.lon) * EARTH_RADIUS_M * math.cos(math.radians(home.lat)), here.alt)

        while time.monotonic() < end:
            seen.add(vehicle.commands.next)
            dn, de, up = from_home()
            if vehicle.commands.next == 3 and math.hypot(dn - 30.0, de - 30.0) < 1.0 and abs(up - 12) < 0.5:
                break  # at the last waypoint
            time.sleep(0.1)
        assert {2, 3} <= seen, seen
        dn, de, up = from_home()
        assert math.hypot(dn - 30.0, de - 30.0) < 1.0 and abs(up - 12) < 0.5, (dn, de, up)
        vehicle.mode = VehicleMode("RTL")
        end = time.monotonic() + 60
        while vehicle.armed and time.monotonic() < end:
            time.sleep(0.2)
        assert not vehicle.armed
        back = vehicle.location.global_frame
        assert math.radians(abs(back.lat - home.lat)) * EARTH_RADIUS_M < 1.0
    finally:
        vehicle.close()
        stop(serve)

