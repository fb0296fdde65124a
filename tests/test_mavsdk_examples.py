"""MAVSDK-Python's published examples for the inputs beyond missions, run unchanged against the
emulator (as tests/test_mavsdk_missions.py runs the mission ones; skipped unless
``MAVSDK_PYTHON_EXAMPLES`` points at the examples folder of a checkout of
github.com/mavlink/MAVSDK-Python, which no package ships): calibration.py, failure_injection.py,
offboard_attitude.py, follow_me_example.py and manual_control.py (which never ends: it is
stopped after 40 s of random sticks)."""

from __future__ import annotations

from .mavsdk_helpers import run_example_in_private_net
from .test_mavsdk_missions import grpc_example, show


def test_example_calibration(tmp_path):
    summary = run_example_in_private_net(grpc_example("calibration.py"), tmp_path, timeout=120)
    assert summary["exit"] == 0, show(summary)
    for what in ("Gyroscope", "Accelerometer", "Magnetometer", "Board level"):
        assert f"-- {what} calibration finished" in summary["output"], show(summary)
    assert "[cal] calibration done: accel" in summary["texts"], show(summary)


def test_example_failure_injection(tmp_path):
    """failure_injection.py: SYS_FAILURE_EN through the param plugin, takeoff, a climb, GPS off, 20 s of wall
    time watched: the vehicle declares its position invalid, descends and lands."""
    summary = run_example_in_private_net(grpc_example("failure_injection.py"), tmp_path, timeout=120)
    assert summary["exit"] == 0, show(summary)
    texts = "\n".join(summary["texts"])
    assert "failure injected: SENSOR_GPS OFF" in texts and "position estimate invalid" in texts, show(summary)
    assert abs(summary["last_position"][2]) < 0.2, show(summary)  # landed


def test_example_offboard_attitude(tmp_path):
    """offboard_attitude.py: 70 % thrust up, roll +-30 deg at 60 %, a hover at 60 %, offboard stopped. Its
    sleeps are wall time: on the wall clock (speed 1), so the flight stays near."""
    summary = run_example_in_private_net(grpc_example("offboard_attitude.py"), tmp_path, speed=1.0, timeout=90)
    assert summary["exit"] == 0 and "-- Stopping offboard" in summary["output"], show(summary)
    assert "mode: offboard" in summary["texts"], show(summary)
    assert summary["max_rel_alt_m"] > 3.0, show(summary)  # 70 % is far above this vehicle's hover thrust


def test_example_follow_me(tmp_path):
    """follow_me_example.py: takeoff, follow-me started, three target locations 2 s apart, stop, land."""
    summary = run_example_in_private_net(grpc_example("follow_me_example.py"), tmp_path, timeout=120)
    assert summary["exit"] == 0 and "-- Landing" in summary["output"], show(summary)
    assert "mode: follow" in summary["texts"], show(summary)


def test_example_manual_control(tmp_path):
    """manual_control.py: position control, random sticks every 0.1 s of wall time (on the wall clock,
    speed 1: at 10x they would come every simulated second, past COM_RC_LOSS_T)."""
    summary = run_example_in_private_net(grpc_example("manual_control.py"), tmp_path, speed=1.0, timeout=40)
    assert summary["exit"] is None, show(summary)  # still flying its random sticks when stopped
    assert "-- Starting manual control" in summary["output"] and "mode: position" in summary["texts"], show(summary)
    assert "failsafe" not in "\n".join(summary["texts"]), show(summary)  # the sticks kept coming
