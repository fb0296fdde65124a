"""The pytest plugin: its fixtures used directly, the example of docs/testing.md run as a
user would run it, and teardown after a failing test."""

from __future__ import annotations

import re
import socket
from pathlib import Path

import pytest

from sim.jit import cache_dir

pytest_plugins = ["pytester"]

_CACHE_ROOT = str(cache_dir().parent)  # taken before pytester moves HOME
DOC = Path(__file__).resolve().parents[1] / "docs" / "testing.md"


@pytest.fixture(autouse=True)
def _kernel_cache(monkeypatch):
    """pytester gives its runs a HOME of their own: keep them on this run's kernel cache
    rather than compiling again."""
    monkeypatch.setenv("QUADFCU_CACHE_DIR", _CACHE_ROOT)


def _example(name: str = "test_square_mission.py") -> str:
    blocks = re.findall(rf"```python\n(# {re.escape(name)}\n.*?)```", DOC.read_text(), re.S)
    assert len(blocks) == 1, f"docs/testing.md must hold exactly one '# {name}' example"
    return blocks[0]


@pytest.mark.sitl("hover", rates={"LOCAL_POSITION_NED": 20, "HEARTBEAT": 1}, params={"MIS_TAKEOFF_ALT": 1.5})
def test_the_marker_sets_scenario_rates_and_params(sitl, sitl_client):
    assert sitl_client is sitl.client
    assert sitl.scenario is not None and sitl.scenario.name == "hover"
    assert sitl_client.get_param("MIS_TAKEOFF_ALT") == pytest.approx(1.5)
    sitl_client.takeoff()  # the vehicle's default altitude: the parameter set by the marker
    sitl_client.arm()
    sitl_client.advance(8.0)
    assert sitl_client.telemetry.position.altitude_m == pytest.approx(1.5, abs=0.1)


def test_the_fleet_fixture_gives_separate_vehicles(sitl_fleet):
    vehicles = sitl_fleet(3)
    assert [v.client.target_system for v in vehicles] == [1, 2, 3]
    assert len({v.client.local_port for v in vehicles}) == 3


def test_the_docs_example_passes_as_a_user_runs_it(pytester):
    pytester.makepyfile(test_square_mission=_example())
    result = pytester.runpytest_subprocess("-q", "-p", "no:cacheprovider")
    result.assert_outcomes(passed=4)


def test_the_docs_failure_injection_example_passes(pytester):
    pytester.makepyfile(test_gps_loss=_example("test_gps_loss.py"))
    result = pytester.runpytest_subprocess("-q", "-p", "no:cacheprovider")
    result.assert_outcomes(passed=1)


def test_a_failing_test_still_tears_the_vehicle_down(pytester, tmp_path):
    port_file = tmp_path / "port"
    pytester.makepyfile(test_fails=f"""
        def test_fails(sitl_client):
            open({str(port_file)!r}, "w").write(str(sitl_client.local_port))
            sitl_client.arm()
            assert False, "the user's test failed"
        """)
    result = pytester.runpytest_subprocess("-q", "-p", "no:cacheprovider")
    result.assert_outcomes(failed=1)
    result.stdout.fnmatch_lines(["*the user's test failed*"])
    port = int(port_file.read_text())
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.bind(("127.0.0.1", port))  # the client's port is free again
    finally:
        probe.close()


def test_speed_option_switches_to_the_wall_clock(pytester):
    pytester.makepyfile(test_speed="""
        def test_speed(sitl):
            assert not sitl.lockstep and sitl.speed == 4.0
            sitl.client.takeoff(1.0)
            sitl.client.arm()
            sitl.client.advance_until(lambda: sitl.vehicle.position_m[2] > 0.9, 10.0, "climb")
        """)
    result = pytester.runpytest_subprocess("-q", "-p", "no:cacheprovider", "--sitl-speed", "4")
    result.assert_outcomes(passed=1)


def test_unused_plugin_imports_nothing_of_the_emulator(pytester):
    pytester.makepyfile(test_plain="""
        import sys
        def test_plain():
            assert "fcu.vehicle.simvehicle" not in sys.modules and "groundstation.client" not in sys.modules
        """)
    result = pytester.runpytest_subprocess("-q", "-p", "no:cacheprovider")
    result.assert_outcomes(passed=1)
