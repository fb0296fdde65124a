"""Streamed setpoints held to first order: the shaper (shaping off) gives, tick by tick,
the reference ``quadfcu fly --setpoint-rate`` flies, so a MAVLink flight and a headless
one see the same reference."""

from __future__ import annotations

import numpy as np

from fcu import shaping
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
