"""DroneKit's own mission tests, unchanged, against the emulator's ArduPilot flavor.

dronekit2 ships its SITL test suite in the package (``dronekit.test.sitl``); its fixtures
connect to whatever ``DRONEKIT_TEST_CONNECTION`` names. Here that is ``quadfcu serve
--flavor ardupilot`` on a free UDP port, and the suite's mission module
(``test_waypoints``: upload and download through DroneKit's command sequence, the home
item, setting home, ``commands.next`` by MISSION_SET_CURRENT, an empty upload) runs in a
pytest of its own. (The rest of that suite checks ArduPilot internals this emulator does
not have: calibrations, reboot, Copter's motor parameters.)
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from .mavclient import free_udp_port, stop

pytest.importorskip("dronekit", reason="dronekit2 is a test extra (pip install -e '.[test]')")


def test_dronekits_own_waypoint_tests_pass_unchanged(tmp_path):
    port = free_udp_port()
    serve = subprocess.Popen([sys.executable, "-m", "fcu.cli", "serve", "--flavor", "ardupilot", "--speed", "2",
                              "--no-default-links", "--link", f"udpout:127.0.0.1:{port}"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    try:
        run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:quadfcu",
                              "--pyargs", "dronekit.test.sitl.test_waypoints"],
                             env={**os.environ, "DRONEKIT_TEST_CONNECTION": f"udpin:127.0.0.1:{port}"},
                             capture_output=True, text=True, timeout=300, cwd=tmp_path)
    finally:
        stop(serve)
    summary = run.stdout.strip().splitlines()[-1] if run.stdout.strip() else ""
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-2000:]
    assert "4 passed" in summary and "skipped" not in summary, summary
