"""Sensor calibration (MAV_CMD_PREFLIGHT_CALIBRATION) in lock-step over real UDP with
pymavlink's codec: PX4's ``[cal]`` texts in order and in time for gyro, level, accelerometer
and magnetometer (the six sides walked through), refusals while armed or busy, the cancel,
and a calibration this vehicle does not run."""

from __future__ import annotations

import pytest

from fcu.vehicle.calibration import SIDES

from .lockstep import M, Rig

CAL = M.MAV_CMD_PREFLIGHT_CALIBRATION


@pytest.fixture
def rig():
    r = Rig(rates={"HEARTBEAT": 1.0})
    yield r
    r.close()


def texts_until(rig, done, timeout_s):
    seen = []
    t0 = rig.vehicle.t_s
    while rig.vehicle.t_s - t0 < timeout_s:
        rig.step(0.05)
        seen += [t for t in rig.gcs.texts() if t.startswith("[cal]")]
        if any(done in t for t in seen):
            return seen, rig.vehicle.t_s - t0
    raise AssertionError(f"no {done!r} within {timeout_s} s: {seen}")


@pytest.mark.parametrize("params, kind", [((1, 0, 0, 0, 0, 0, 0), "gyro"), ((0, 0, 0, 0, 2, 0, 0), "level")])
def test_gyro_and_level_run_to_their_end(rig, params, kind):
    assert rig.command(CAL, *params).result == M.MAV_RESULT_ACCEPTED
    seen, took = texts_until(rig, f"calibration done: {kind}", 5.0)
    assert seen[0] == f"[cal] calibration started: 2 {kind}"
    progress = [int(t.split()[-1].strip("<>")) for t in seen if t.startswith("[cal] progress")]
    assert progress == sorted(progress) and progress[-1] == 100
    assert took < 2.0


@pytest.mark.parametrize("params, kind", [((0, 0, 0, 0, 1, 0, 0), "accel"), ((0, 1, 0, 0, 0, 0, 0), "mag")])
def test_accel_and_mag_walk_through_the_six_sides(rig, params, kind):
    assert rig.command(CAL, *params).result == M.MAV_RESULT_ACCEPTED
    seen, took = texts_until(rig, f"calibration done: {kind}", 10.0)
    assert seen[:2] == [f"[cal] calibration started: 2 {kind}", "[cal] pending: back front left right up down"]
    detected = [t.split()[1] for t in seen if t.endswith("orientation detected")]
    done = [t.split()[1] for t in seen if "side done" in t]
    assert detected == list(SIDES) == done
    assert took < 7.0


def test_refused_armed_busy_unknown_and_cancelled(rig):
    assert rig.command(CAL, 0, 0, 1, 0, 0, 0, 0).result == M.MAV_RESULT_UNSUPPORTED  # ground pressure
    assert rig.command(CAL, 1, 0, 0, 0, 0, 0, 0).result == M.MAV_RESULT_ACCEPTED
    assert rig.command(CAL, 0, 0, 0, 0, 1, 0, 0).result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_DENIED  # calibrating
    assert rig.command(CAL, 0, 0, 0, 0, 0, 0, 0).result == M.MAV_RESULT_ACCEPTED  # cancel
    seen, _ = texts_until(rig, "calibration cancelled", 1.0)
    assert not any("calibration done" in t for t in seen)
    assert rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    assert rig.command(CAL, 1, 0, 0, 0, 0, 0, 0).result == M.MAV_RESULT_DENIED  # armed
