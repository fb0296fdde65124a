"""The hover-thrust estimator (HTE_WN > 0), the mass eq 66 uses estimated in flight, and the
vertical priority under the thrust limit (SAF_THR_PRIO)."""

from __future__ import annotations

import numpy as np
import pytest

from fcu.control.closed_loop import L
from fcu.control.controller import CS, Status
from fcu.control.params import DEFAULTS
from fcu.lab.flight import fly_scenario
from sim import scenarios

from .flights import ground_then_climb


def _hover(uncertainty: float, noise: float = 0.0):
    s = scenarios.get("hover").replace(uncertainty=uncertainty, duration_s=8.0)
    return s.replace(vehicle=s.vehicle.with_sensor_noise(noise))


def _offset_m(result) -> float:
    """The altitude error over the last second (m, reference minus altitude)."""
    last = result.log[result.log[:, L.T] >= result.log[-1, L.T] - 1.0]
    return float(np.mean(last[:, L.REF_Z] - last[:, L.Z]))


@pytest.mark.parametrize("uncertainty", (-0.3, 0.3))
def test_it_finds_the_mass_and_takes_away_the_paper_laws_offset(uncertainty):
    """Table 2's gains hold a steady altitude offset under a mass error (the BSMC has no
    integral); with the estimator the thrust is for the real mass, and the offset goes."""
    scenario = _hover(uncertainty)
    without = fly_scenario(scenario)
    with_hte = fly_scenario(scenario, DEFAULTS.replace(HTE_WN=10.0))
    assert abs(_offset_m(without)) > 5e-3  # the offset is there without it
    assert abs(_offset_m(with_hte)) < 2e-4
    gain = with_hte.final_controller[CS.HTE_GAIN]  # VEH_MASS over the vehicle's mass
    assert gain == pytest.approx(1.0 / (1.0 + uncertainty), rel=2e-3)
    assert without.final_controller[CS.HTE_GAIN] == 1.0  # off: it never moves


def test_with_sensor_noise_it_stays_near_the_mass():
    result = fly_scenario(_hover(0.3, noise=1.0), DEFAULTS.replace(HTE_WN=10.0))
    u1 = result.log[result.log[:, L.T] >= 4.0, L.U1]  # the collective carries the estimate
    weight = 1.3 * DEFAULTS["VEH_MASS"] * DEFAULTS["VEH_G"]
    assert np.mean(u1) == pytest.approx(weight, rel=0.01)
    assert result.final_controller[CS.HTE_GAIN] == pytest.approx(1.0 / 1.3, rel=0.03)
    assert Status.FAILSAFE not in result.status_seen


def test_on_the_ground_it_holds_and_the_climb_is_a_fresh_vehicles():
    """Armed on the ground the rotors idle and the ground carries the weight: the estimate
    must not read that as a heavy vehicle. The climb after 5 s on the ground is the climb
    of a vehicle armed at that moment."""
    params = DEFAULTS.replace(HTE_WN=30.0)
    waited = fly_scenario(ground_then_climb(5.0, 12.0), params)
    fresh = fly_scenario(ground_then_climb(0.0, 7.0), params)
    on_ground = waited.log[:, L.T] <= 5.0
    assert np.all((waited.log[on_ground, L.STATUS].astype(int) & int(Status.ON_GROUND)) != 0)
    after = waited.log[~on_ground]
    n = min(len(after), len(fresh.log))
    for col in (L.Z, L.U1, L.W1):
        np.testing.assert_allclose(after[:n, col], fresh.log[:n, col], atol=1e-9)
    assert waited.final_controller[CS.HTE_GAIN] == pytest.approx(1.0, abs=1e-3)  # the true mass


def test_under_the_thrust_limit_the_climb_comes_first():
    """SAF_THR_PRIO (on by default): while the vertical demand alone takes all the thrust the
    rotors have, the horizontal demand gets nothing (no tilt asked); without it the take-off
    of flight test 2 tilts at once and climbs slower."""
    s = scenarios.get("paper-test2").replace(uncertainty=0.3, duration_s=1.0)
    s = s.replace(vehicle=s.vehicle.with_rotor_limits(1.8))
    p = DEFAULTS.matching(s.vehicle).replace(POS_Z_K1=20.0, POS_Z_K2=3.4, POS_Z_XI=8.6, HTE_WN=30.0)
    assert p["SAF_THR_PRIO"] == 1
    first, without = fly_scenario(s, p), fly_scenario(s, p.replace(SAF_THR_PRIO=0))
    t = first.log[:, L.T]
    tilt = [np.hypot(r.log[:, L.PHI_D], r.log[:, L.THETA_D]) for r in (first, without)]
    assert np.all(tilt[0][t <= 0.04] == 0.0) and np.all(tilt[1][t <= 0.04] > 0.1)
    assert np.any(tilt[0][t <= 0.2] > 0.2)  # then it moves across
    z_at = [r.log[t <= 0.1][-1, L.Z] for r in (first, without)]
    assert z_at[0] > z_at[1] + 2e-3
    assert first.ise["z"] < without.ise["z"]


def test_it_learns_from_the_moment_the_vehicle_leaves_the_ground():
    """The ground carries weight only while the vehicle touches it: a take-off climbing off
    the ground at once (flight test 2 at +30 % mass, rotors at their limit) is estimated
    from its first centimetre, not only above the land detector's LND_ALT_MAX (5 cm), the
    first 0.1 s of a climb whose z ISE is mostly spent there."""
    s = scenarios.get("paper-test2").replace(uncertainty=0.3, duration_s=0.03)
    s = s.replace(vehicle=s.vehicle.with_rotor_limits(1.8))
    p = DEFAULTS.matching(s.vehicle).replace(HTE_WN=60.0)
    early = fly_scenario(s, p)
    height = early.log[-1, L.Z] - s.initial_position_m[2]
    assert 0.002 < height < p["LND_ALT_MAX"]  # off the ground, still below 5 cm
    assert early.final_controller[CS.HTE_GAIN] < 0.99  # moving towards 1 / 1.3 already
