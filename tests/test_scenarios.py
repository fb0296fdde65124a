"""Scenarios as data: the references, their derivatives and the setpoint hold."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim import scenarios
from sim.errors import ConfigError
from sim.reference import tick_table
from sim.state import R

BREAKS = (15.0, 25.0, 35.0, 45.0)


def _at(scenario, t):
    return scenario.reference.sample(np.array([t]))[0]


def test_flight_test_2_is_continuous_with_the_fixed_fourth_piece():
    s = scenarios.paper_test2()
    for t in BREAKS:
        before, after = _at(s, t - 1e-9), _at(s, t + 1e-9)
        for col in (R.X, R.Y, R.Z):
            assert before[col] == pytest.approx(after[col], abs=1e-6), (t, col.name)
    assert _at(s, 40.0)[R.X] == pytest.approx(0.5)
    assert _at(s, 60.0)[R.X] == pytest.approx(-3.0015 + 0.0667 * 60.0)


def test_literal_fourth_piece_jumps_at_35_s():
    s = scenarios.paper_test2(literal=True)
    assert _at(s, 35.0)[R.X] == pytest.approx(1.0)
    assert _at(s, 35.0 + 1e-9)[R.X] == pytest.approx(-6.0, abs=1e-6)


def test_flight_test_2_details():
    s = scenarios.paper_test2()
    assert s.initial_position_m == (-0.2, -0.2, 0.0)
    assert s.starts_landed and s.disturbance.kind == "paper"
    assert _at(s, 10.0)[R.PSI] == 0.0  # eq 75 leaves t <= 15 s undefined: 0
    assert _at(s, 20.0)[R.PSI] == 0.5  # in rad
    assert _at(s, 40.0)[R.PSI] == 0.0
    row = _at(s, 5.0)
    w = 2.0 * math.pi / 15.0
    assert row[R.X] == pytest.approx(0.25 * math.cos(w * 5.0))
    assert row[R.VX] == pytest.approx(-0.25 * w * math.sin(w * 5.0))
    assert row[R.AY] == pytest.approx(-0.25 * w * w * math.sin(w * 5.0))
    assert row[R.VZ] == pytest.approx(0.04)
    late = _at(s, 50.0)
    assert late[R.Z] == pytest.approx(math.exp(-0.2 * 50.0 + 9.0))
    assert late[R.VZ] == pytest.approx(-0.2 * math.exp(-0.2 * 50.0 + 9.0))


def test_derivatives_match_finite_differences():
    for name in scenarios.SCENARIOS:
        s = scenarios.get(name)
        t = np.linspace(0.5, s.duration_s - 0.5, 37)
        t = t[np.all(np.abs(t[:, None] - np.array(BREAKS)[None, :]) > 0.01, axis=1)]
        h = 1e-5
        rows, up, down = (s.reference.sample(t + d) for d in (0.0, h, -h))
        for p, v in ((R.X, R.VX), (R.Y, R.VY), (R.Z, R.VZ), (R.VX, R.AX), (R.VZ, R.AZ), (R.PSI, R.DPSI)):
            np.testing.assert_allclose((up[:, p] - down[:, p]) / (2 * h), rows[:, v], atol=1e-6)


def test_setpoint_stream_holds_to_first_order():
    s = scenarios.paper_test2()
    dt = 1e-3
    full = tick_table(s.reference, 60.0, dt)
    held = tick_table(s.reference, 60.0, dt, setpoint_rate_hz=50.0)
    at_samples = np.arange(0, 60000, 20)
    np.testing.assert_array_equal(held[at_samples], full[at_samples])
    k = 5 * 20 + 7  # 7 ticks after the sample at t = 0.1 s
    base = full[5 * 20]
    tau = 7 * dt
    assert held[k, R.X] == pytest.approx(base[R.X] + base[R.VX] * tau + 0.5 * base[R.AX] * tau**2)
    assert held[k, R.VX] == pytest.approx(base[R.VX] + base[R.AX] * tau)
    assert held[k, R.AX] == base[R.AX]
    # away from the slope jumps the hold is within a micrometre; across one (at most 20 ms
    # of the old slope, slopes change by up to 0.175 m/s) within 3.5 mm
    gap = np.abs(held[:, R.X] - full[:, R.X])
    t = np.arange(60000) * dt
    near_jump = np.any(np.abs(t[:, None] - np.array(BREAKS)[None, :]) < 0.021, axis=1)
    assert gap[~near_jump].max() < 1e-6
    assert 1e-3 < gap[near_jump].max() < 3.5e-3


def test_unknown_scenario_and_bad_uncertainty_are_refused():
    with pytest.raises(ConfigError, match="unknown scenario 'nope'"):
        scenarios.get("nope")
    s = scenarios.get("hover")
    for bad in (-1.0, -2.0, math.nan):
        with pytest.raises(ConfigError, match="uncertainty"):
            s.replace(uncertainty=bad)
    with pytest.raises(ConfigError, match="duration_s"):
        s.replace(duration_s=-1.0)
    with pytest.raises(ConfigError, match="initial_position_m"):
        s.replace(initial_position_m=(0.0, 0.0, -1.0))
