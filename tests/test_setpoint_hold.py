"""Streamed setpoints held to first order: the shaper (shaping off) gives, tick by tick,
the reference ``quadfcu fly --setpoint-rate`` flies, so a MAVLink flight and a headless
one see the same reference."""

from __future__ import annotations

import numpy as np
import pytest

from fcu.control import shaping
from sim import scenarios
from sim.reference import tick_table
from sim.state import R

DT = 1e-3


def test_pass_through_holds_streamed_setpoints_like_the_headless_setpoint_rate():
    s = scenarios.paper_test2()
    rate = 50.0
    expected = tick_table(s.reference, 20.0, DT, setpoint_rate_hz=rate)
    samples = s.reference.sample(np.arange(0, 20.0 + 1e-9, 1.0 / rate))
    lim = shaping.default_limits(SHAPING=0.0)
    state = shaping.new_state()
    shaping.reset(state, *samples[0][:3], 0.0, 0.0, 0.0, 0.0)
    target = np.zeros(shaping.N_TG)
    out = np.zeros(len(R))
    rows = []
    per_sample = int(round(1.0 / (rate * DT)))
    for k in range(len(expected)):
        if k % per_sample == 0:  # a new setpoint arrives: position, velocity, acceleration, yaw, yaw rate
            row = samples[k // per_sample]
            target[:] = 0.0
            for flag in (shaping.TG.POS_XY, shaping.TG.POS_Z, shaping.TG.VEL_XY, shaping.TG.VEL_Z, shaping.TG.YAW):
                target[flag] = 1.0
            target[shaping.TG.X : shaping.TG.DDPSI + 1] = row  # TG.X .. TG.DDPSI are laid out as R
        shaping.step(state, target, lim, DT, out)
        rows.append(out.copy())
    got = np.array(rows)
    for col in (R.X, R.Y, R.Z, R.VX, R.VY, R.VZ, R.AX, R.AY, R.AZ):
        np.testing.assert_allclose(got[:, col], expected[:, col], rtol=0, atol=1e-12, err_msg=col.name)
    # between samples the hold really extrapolates (it is not a staircase)
    assert np.max(np.abs(np.diff(got[:40, R.X]))) > 0.0 and len(set(got[1:20, R.X])) == 19


def test_a_mavlink_setpoint_with_feed_forward_is_held_to_first_order():
    """Through the MAVLink edge: a LOCAL_NED setpoint with position and velocity, shaping
    off, makes the reference move on with the velocity between setpoints."""
    from tests.lockstep import M, Rig

    rig = Rig()
    try:
        rig.take_off()
        rig.vehicle.set_param("SHP_ENABLE", 0)
        mask = 0b1100_0000_0000 | 0b1_1100_0000  # use position and velocity; no acceleration, yaw, yaw rate
        for _ in range(5):
            rig.gcs.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask,
                                                           0.0, 0.0, -2.5, 0, 0, 0, 0, 0, 0, 0, 0)
            rig.step(0.05)
        ack = rig.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        for _ in range(10):
            rig.gcs.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask,
                                                           0.0, 0.0, -2.5, 0, 0, 0, 0, 0, 0, 0, 0)
            rig.step(0.05)
        rig.gcs.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask,
                                                       1.0, 0.0, -2.5, 0.5, 0, 0, 0, 0, 0, 0, 0)
        rig.step(0.02)  # the setpoint is in use from the next 10 ms boundary
        ref0 = rig.vehicle.ref[R.X]
        rig.step(0.2)
        ref1 = rig.vehicle.ref[R.X]
        assert ref1 - ref0 == pytest.approx(0.5 * 0.2, abs=1e-9)  # moved on at 0.5 m/s, north
        assert rig.vehicle.ref[R.VX] == pytest.approx(0.5)
        assert rig.vehicle.commander.mode.value == "offboard"
    finally:
        rig.close()


def _stream_circle(state, lim, seconds, rate, radius=3.0, speed=1.5, start=(0.0, 0.0)):
    """Stream a circle (position, velocity, acceleration) at ``rate`` Hz through the shaper;
    returns the times, the reference rows and the moving target at each tick."""
    w = speed / radius
    target = np.zeros(shaping.N_TG)
    out = np.zeros(len(R))
    per = int(round(1.0 / (rate * DT)))
    ts, rows, goals = [], [], []
    for k in range(int(seconds / DT)):
        t = k * DT
        if k % per == 0:
            t0 = t
            c, s_ = np.cos(w * t0), np.sin(w * t0)
            target[:] = 0.0
            for flag in (shaping.TG.POS_XY, shaping.TG.POS_Z, shaping.TG.VEL_XY, shaping.TG.VEL_Z, shaping.TG.YAW):
                target[flag] = 1.0
            target[shaping.TG.X] = start[0] + radius * c
            target[shaping.TG.Y] = start[1] + radius * s_
            target[shaping.TG.Z] = 2.0
            target[shaping.TG.VX], target[shaping.TG.VY] = -speed * s_, speed * c
            target[shaping.TG.AX], target[shaping.TG.AY] = -speed * w * c, -speed * w * s_
        shaping.step(state, target, lim, DT, out)
        tau = t + DT - t0  # the row is the reference at the end of the tick
        goal_x = target[shaping.TG.X] + target[shaping.TG.VX] * tau + 0.5 * target[shaping.TG.AX] * tau**2
        goal_y = target[shaping.TG.Y] + target[shaping.TG.VY] * tau + 0.5 * target[shaping.TG.AY] * tau**2
        ts.append(t)
        rows.append(out.copy())
        goals.append((goal_x, goal_y))
    return np.array(ts), np.array(rows), np.array(goals)


def test_shaping_tracks_a_moving_setpoint_instead_of_chasing_it():
    lim = shaping.default_limits()
    state = shaping.new_state(3.0, 0.0, 2.0)  # start on the circle, at rest
    t, rows, goals = _stream_circle(state, lim, 20.0, 20.0)
    err = np.hypot(rows[:, R.X] - goals[:, 0], rows[:, R.Y] - goals[:, 1])
    late = t > 8.0
    assert err[late].max() < 1e-3  # caught up: on the moving target (it used to trail by about 1 m)
    speed = np.hypot(rows[:, R.VX], rows[:, R.VY])
    assert abs(speed[late].mean() - 1.5) < 1e-3
    # the catch-up from rest stayed smooth: velocity continuous, acceleration bounded
    assert np.max(np.abs(np.diff(rows[:, R.VX]))) < 5e-3
    assert np.max(np.hypot(rows[:, R.AX], rows[:, R.AY])) < 3.0 + 0.75 + 0.05  # offset limit + the circle's own


def test_a_jump_of_a_moving_setpoint_is_still_flown_within_the_limits():
    lim = shaping.default_limits()
    state = shaping.new_state(-7.0, 0.0, 2.0)  # 10 m from the circle
    t, rows, goals = _stream_circle(state, lim, 20.0, 20.0)
    err = np.hypot(rows[:, R.X] - goals[:, 0], rows[:, R.Y] - goals[:, 1])
    assert err[0] > 9.0 and err[t > 12.0].max() < 1e-3
    jerk = np.diff(rows[:, R.AX]) / DT
    assert np.max(np.abs(jerk)) < 4.0 + 0.5 + 0.2  # the offset's jerk limit plus the circle's own jerk
