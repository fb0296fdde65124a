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

import math
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fcu.frames import EARTH_RADIUS_M

from .mavclient import Client, free_udp_port, stop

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
    ``simple_goto`` 33 m north at groundspeed 3; an observer sees the vehicle on its way."""
    script = guide_example()
    port, watch = free_udp_port(), free_udp_port()
    assert "udpin:0.0.0.0:14550" in script
    (tmp_path / "example.py").write_text(script.replace("udpin:0.0.0.0:14550", f"udpin:127.0.0.1:{port}"))
    serve = subprocess.Popen([sys.executable, "-m", "fcu.cli", "serve", "--flavor", "ardupilot", "--speed", "2",
                              "--no-default-links", "--link", f"udpout:127.0.0.1:{port}",
                              "--link", f"udpout:127.0.0.1:{watch}"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    observer = Client(watch)
    try:
        run = subprocess.run([sys.executable, str(tmp_path / "example.py")], capture_output=True, text=True,
                             timeout=120, cwd=tmp_path)
        assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
        while observer.conn.recv_match(blocking=False) is not None:
            pass  # what queued up while the script ran
        start = observer.recv("GLOBAL_POSITION_INT", 10.0)
        assert start is not None and start.relative_alt == pytest.approx(10000, abs=500)
        time.sleep(2.0)  # 4 s of the vehicle's time at --speed 2
        later = observer.recv("GLOBAL_POSITION_INT", 10.0, lambda m: m.time_boot_ms > start.time_boot_ms + 3000)
        assert later is not None
        dt_s = (later.time_boot_ms - start.time_boot_ms) / 1000.0
        north_m_s = math.radians((later.lat - start.lat) * 1e-7) * EARTH_RADIUS_M / dt_s
        assert 1.5 < north_m_s <= 3.2, north_m_s  # on its way north, at most the groundspeed asked for
    finally:
        observer.close()
        stop(serve)
