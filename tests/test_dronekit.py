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
``test_locations``. Not yet passing: ``test_capability_and_version`` (it asks for the MAVLink
FTP capability). The rest checks ArduPilot internals: calibrations, reboot.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from .mavclient import free_udp_port, stop

pytest.importorskip("dronekit", reason="dronekit2 is a test extra (pip install -e '.[test]')")


MODULES = ("test_waypoints", "test_channels", "test_parameters", "test_simpledemo", "test_state",
           "test_mode_settings", "test_earlyattrs", "test_modeavailable", "test_goto", "test_locations")
PASSING = 17  # their tests


def test_dronekits_own_sitl_tests_pass_unchanged(tmp_path):
    port = free_udp_port()
    serve = subprocess.Popen([sys.executable, "-m", "fcu.cli", "serve", "--flavor", "ardupilot", "--speed", "2",
                              "--no-default-links", "--link", f"udpout:127.0.0.1:{port}"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    try:
        run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:quadfcu",
                              "--pyargs", *(f"dronekit.test.sitl.{m}" for m in MODULES)],
                             env={**os.environ, "DRONEKIT_TEST_CONNECTION": f"udpin:127.0.0.1:{port}"},
                             capture_output=True, text=True, timeout=300, cwd=tmp_path)
    finally:
        stop(serve)
    summary = run.stdout.strip().splitlines()[-1] if run.stdout.strip() else ""
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-2000:]
    assert f"{PASSING} passed" in summary and "skipped" not in summary, summary
