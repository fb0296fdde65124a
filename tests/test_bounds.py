"""The yaw-step ISE bound (fcu.lab.bounds): its closed forms against a numerical
integration, the rotors' largest yaw torque against a linear program over rotor speeds,
and the figure for flight test 2's two 0.5 rad steps."""

from __future__ import annotations

import numpy as np
import pytest

from fcu.lab.bounds import (
    bang_bang_step_ise,
    climb_ise_lower_bound,
    max_yaw_torque_nm,
    step_ise_lower_bound,
    yaw_ise_bounds,
)
from sim.vehicle import PAPER_VEHICLE


def integrate(errors: np.ndarray, dt: float) -> float:
    return float(np.sum(errors ** 2) * dt)


def test_the_closed_forms_agree_with_the_integrals():
    theta, a, dt = 0.5, 20.0, 1e-6
    t_star = np.sqrt(2 * theta / a)
    t = np.arange(0.0, t_star, dt)
    assert step_ise_lower_bound(theta, a) == pytest.approx(integrate(theta - a * t ** 2 / 2, dt), rel=1e-4)
    half = np.sqrt(theta / a)  # full torque to half way, then full reverse torque
    t = np.arange(0.0, 2 * half, dt)
    psi = np.where(t < half, a * t ** 2 / 2, theta - a * (2 * half - t) ** 2 / 2)
    assert bang_bang_step_ise(theta, a) == pytest.approx(integrate(theta - psi, dt), rel=1e-4)
    assert 1.0 < bang_bang_step_ise(theta, a) / step_ise_lower_bound(theta, a) < 1.02


def test_the_largest_yaw_torque_is_the_linear_programs_optimum():
    """Over w_i^2 (each within the rotor limits, their sum the weight's), maximise the yaw torque:
    a linear program, solved here by scipy as the independent check."""
    from scipy.optimize import linprog

    vehicle = PAPER_VEHICLE.with_rotor_limits(1.8)
    b, d = vehicle.thrust_coeff_n_s2, vehicle.drag_coeff_n_m_s2
    total = vehicle.mass_kg * vehicle.gravity_m_s2 / b
    lo, hi = vehicle.omega_min_rad_s ** 2, vehicle.omega_max_rad_s ** 2
    lp = linprog(c=[-d, d, -d, d], A_eq=[[1, 1, 1, 1]], b_eq=[total], bounds=[(lo, hi)] * 4)
    assert lp.success and max_yaw_torque_nm(vehicle) == pytest.approx(-lp.fun, rel=1e-9)
    unlimited = max_yaw_torque_nm(PAPER_VEHICLE)
    assert unlimited == pytest.approx(d * vehicle.mass_kg * vehicle.gravity_m_s2 / b)


def test_flight_test_2s_two_half_radian_steps_cost_at_least_0_058():
    low, optimal = yaw_ise_bounds(PAPER_VEHICLE.with_rotor_limits(1.8), (0.5, -0.5))
    assert low == pytest.approx(0.0584, abs=5e-4) and optimal == pytest.approx(0.0594, abs=5e-4)
    # +-30 %: mass and J_z scale together, the torque with the weight: the bound hardly moves
    for k in (-0.3, 0.3):
        scaled, _ = yaw_ise_bounds(PAPER_VEHICLE.with_rotor_limits(1.8).with_uncertainty(k), (0.5, -0.5))
        assert scaled == pytest.approx(low, rel=0.02)


def test_flight_test_2s_climb_costs_at_least_what_the_rotors_thrust_allows():
    """The take-off of flight test 2 (0.4 m from rest, the reference rising above it): at +30 %
    the rotors (1.8x hover) give 14.6 m/s^2 of climb, and no flight of the proposed
    controller, whatever its gains, costs less than the bound."""
    from fcu.control.params import DEFAULTS
    from fcu.lab.flight import fly_scenario
    from fcu.presets import preset_values
    from sim import scenarios

    limited = PAPER_VEHICLE.with_rotor_limits(1.8)
    bounds = [climb_ise_lower_bound(limited.with_uncertainty(k), 0.4) for k in (-0.3, 0.0, 0.3)]
    assert bounds == pytest.approx([0.0128, 0.0163, 0.0199], abs=1e-4)
    assert climb_ise_lower_bound(PAPER_VEHICLE, 0.4) == 0.0  # unlimited rotors
    base = scenarios.get("paper-test2").replace(vehicle=limited, duration_s=2.0)
    for k, bound in zip((-0.3, 0.3), bounds[::2]):
        scenario = base.replace(uncertainty=k)
        for params in (DEFAULTS.matching(limited), DEFAULTS.matching(limited).replace(**preset_values("tuned",
                                                                                                      "anftsmc"))):
            assert bound < fly_scenario(scenario, params).ise["z"] < 3 * bound
