"""DroneKit-Python's published examples, run unchanged against ``quadfcu serve --flavor
ardupilot`` over real UDP (their ``--connect`` the one argument). No package ships them:
skipped unless ``DRONEKIT_EXAMPLES`` points at the examples folder of a checkout of
github.com/dronekit/dronekit-python. Each runs against a vehicle of its own (on a free port,
its flight logged); its sleeps are wall time, so the vehicle runs at a speed-up that keeps
the flight short but the example's timing sensible. Three of the published examples fail
by themselves on current software, as they would against ArduCopter SITL: strict xfails
record why."""

from __future__ import annotations

import csv
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from .mavclient import free_udp_port, stop

pytest.importorskip("dronekit", reason="dronekit2 is a test extra (pip install -e '.[test]')")
EXAMPLES = os.environ.get("DRONEKIT_EXAMPLES")
pytestmark = pytest.mark.skipif(
    not EXAMPLES, reason="no package ships DroneKit's examples; set DRONEKIT_EXAMPLES to the examples folder of a "
                         "checkout of github.com/dronekit/dronekit-python to run them")


def run_example(name: str, tmp_path: Path, speed: float = 5.0, timeout: float = 300.0):
    """``examples/<name>/<name>.py --connect ...`` against a fresh vehicle, in a copy of its folder
    (some write files beside themselves): (the run, the flight log's rows: the true state,
    inside frame)."""
    folder = tmp_path / name
    shutil.copytree(Path(EXAMPLES or ".") / name, folder)
    port = free_udp_port()
    serve = subprocess.Popen([sys.executable, "-m", "fcu.cli", "serve", "--flavor", "ardupilot", "--speed",
                              str(speed), "--no-default-links", "--link", f"udpout:127.0.0.1:{port}",
                              "--log", str(tmp_path / "log")], stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    try:
        run = subprocess.run([sys.executable, f"{name}.py", "--connect", f"udpin:127.0.0.1:{port}"], cwd=folder,
                             capture_output=True, text=True, timeout=timeout)
    finally:
        stop(serve)
    (log,) = (tmp_path / "log").glob("flight-*.csv")
    rows = [{k: float(v) for k, v in row.items()} for row in csv.DictReader(log.open())]
    return run, rows


def show(run) -> str:
    return f"exit {run.returncode}\n--- stdout:\n{run.stdout[-3000:]}\n--- stderr:\n{run.stderr[-2000:]}"


def test_simple_goto(tmp_path):
    """Takeoff to 10 m, two simple_goto to points at 20 m (airspeed 3, then groundspeed 10; the points are
    near ArduPilot SITL's home in Australia, so the vehicle heads off that way), RTL."""
    run, rows = run_example("simple_goto", tmp_path)
    assert run.returncode == 0 and "Reached target altitude" in run.stdout, show(run)
    assert "Returning to Launch" in run.stdout, show(run)
    assert max(r["z_m"] for r in rows) == pytest.approx(20.0, abs=0.5)
    assert max(math.hypot(r["x_m"], r["y_m"]) for r in rows) > 100.0  # it went (30 s at 3, 30 s at up to 10)
    assert max(math.hypot(r["vx_m_per_s"], r["vy_m_per_s"]) for r in rows) <= 10.2


def test_mission_basic(tmp_path):
    """vehicle.commands: a takeoff and four waypoints uploaded, AUTO, `commands.next` set to skip to 5, RTL."""
    run, rows = run_example("mission_basic", tmp_path)
    assert run.returncode == 0, show(run)
    assert "Skipping to Waypoint 5 when reach waypoint 3" in run.stdout, show(run)
    assert "Exit 'standard' mission when start heading to final waypoint (5)" in run.stdout, show(run)
    assert max(r["z_m"] for r in rows) > 12.5  # waypoint 3 is at 13 m


def test_mission_import_export(tmp_path):
    """A mission file read, uploaded through vehicle.commands, downloaded and written back."""
    run, _ = run_example("mission_import_export", tmp_path)
    assert run.returncode == 0, show(run)
    assert "Upload mission from a file" in run.stdout and "Save mission from Vehicle to file" in run.stdout, show(run)


def test_channel_overrides(tmp_path):
    """RC_CHANNELS read back, RC_CHANNELS_OVERRIDE set and cleared, per channel and together."""
    run, _ = run_example("channel_overrides", tmp_path)
    assert run.returncode == 0 and "Completed" in run.stdout, show(run)
    assert " Channel overrides: {}" in run.stdout, show(run)


def test_set_attitude_target(tmp_path):
    """GUIDED_NOGPS: arm, climb on thrust alone (SET_ATTITUDE_TARGET), move by attitude, LAND."""
    run, rows = run_example("set_attitude_target", tmp_path, speed=1.0)
    assert run.returncode == 0 and "Completed" in run.stdout, show(run)
    assert max(r["z_m"] for r in rows) > 2.0  # climbed by thrust


def test_create_attribute(tmp_path):
    """A Vehicle subclass with a RAW_IMU attribute: its callback prints the messages for 5 s."""
    run, _ = run_example("create_attribute", tmp_path, speed=1.0)
    assert run.returncode == 0, show(run)
    assert "RAW_IMU: time_boot_us=" in run.stdout and "zacc=-1000" in run.stdout, show(run)


@pytest.mark.xfail(strict=True, reason="the example, not the emulator: vehicle_state.py reads the parameter "
                   "THR_MIN, which ArduCopter renamed MOT_SPIN_MIN in 3.5 (DroneKit's own test_12 says so); "
                   "every attribute before it reads back")
def test_vehicle_state(tmp_path):
    run, _ = run_example("vehicle_state", tmp_path)
    assert "Set new home location" in run.stdout and "Is Armable?: True" in run.stdout, show(run)
    assert run.returncode == 0, show(run)


@pytest.mark.xfail(strict=True, reason="the example, not the emulator: guided_set_speed_yaw.py packs "
                   "SET_POSITION_TARGET_GLOBAL_INT with float latitudes (Python 2), which Python 3's struct refuses "
                   "before anything is sent")
def test_guided_set_speed_yaw(tmp_path):
    run, _ = run_example("guided_set_speed_yaw", tmp_path)
    assert run.returncode == 0, show(run)


@pytest.mark.xfail(strict=True, reason="the example, not the emulator: play_tune.py passes the tune as bytes, "
                   "which current pymavlink's PLAY_TUNE refuses (it wants str) before anything is sent")
def test_play_tune(tmp_path):
    run, _ = run_example("play_tune", tmp_path)
    assert run.returncode == 0, show(run)
