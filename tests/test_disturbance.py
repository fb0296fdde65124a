"""Disturbance models: seeded, of the declared size, and flown through."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fcu.lab.flight import fly_scenario
from sim import dynamics, scenarios
from sim.disturbance import DP, Disturbance
from sim.errors import ConfigError


def _wind_at(dp, t):
    out = dynamics.disturbance_at(dp, t)
    return np.array(out[6:9])


def test_gusts_are_seeded_and_of_the_declared_rms():
    a = Disturbance(kind="gusts", seed=3).to_array()
    b = Disturbance(kind="gusts", seed=3).to_array()
    c = Disturbance(kind="gusts", seed=4).to_array()
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    t = np.arange(0.0, 2000.0, 0.05)
    wind = np.array([_wind_at(a, ti) for ti in t])
    rms = np.sqrt(np.mean(wind**2, axis=0))
    assert rms[0] == pytest.approx(1.0, rel=0.15)
    assert rms[1] == pytest.approx(1.0, rel=0.15)
    assert rms[2] == pytest.approx(0.5, rel=0.15)


def test_paper_disturbance_is_eqs_77_78():
    dp = Disturbance(kind="paper").to_array()
    for t in (0.0, 0.3, 1.0, 7.25):
        d = dynamics.disturbance_at(dp, t)
        c = math.cos(math.pi * t)
        assert d[:3] == pytest.approx((0.01 * c,) * 3)
        assert d[3:6] == pytest.approx((1.5 * c,) * 3)
    assert dp[DP.DRAG] == 0.0  # no drag unless there is wind


def test_constant_wind_pushes_a_hovering_vehicle_downwind_but_it_holds():
    base = scenarios.get("hover")
    calm = fly_scenario(base)
    windy = fly_scenario(base.replace(disturbance=Disturbance(kind="wind", wind_m_s=(3.0, 0.0, 0.0))))
    x_calm = calm.final_state[6]
    x_windy = windy.final_state[6]
    assert abs(x_calm) < 1e-9
    assert 0.005 < x_windy < 0.1  # downwind (+x), a steady offset: the BSMC has no integrator
    assert windy.metrics["max_position_error_after_settle_m"] < 0.1


def test_gusty_flight_test_2_stays_on_track():
    s = scenarios.get("paper-test2").replace(disturbance=Disturbance(kind="gusts", seed=1))
    r = fly_scenario(s)
    assert r.metrics["state_finite"]
    assert r.metrics["max_position_error_after_settle_m"] < 0.2


def test_bad_disturbances_are_refused():
    with pytest.raises(ConfigError, match=r"disturbance\.kind"):
        Disturbance(kind="storm")
    with pytest.raises(ConfigError, match="wind_m_s"):
        Disturbance(kind="wind", wind_m_s=(math.nan, 0.0, 0.0))
    with pytest.raises(ConfigError, match="drag_per_s"):
        Disturbance(kind="wind", drag_per_s=-1.0)
