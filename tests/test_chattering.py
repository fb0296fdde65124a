"""The chattering measure (sim.metrics): the commanded wrench's total variation per second,
accumulated in the kernel, against the same sum taken over the flight's log."""

from __future__ import annotations

import numpy as np
import pytest

from fcu.control.closed_loop import L
from fcu.control.params import DEFAULTS
from fcu.lab.flight import fly_scenario
from sim import metrics, scenarios
from sim.dynamics import wrench_from_squares
from sim.vehicle import PAPER_VEHICLE


def test_the_kernels_total_variation_is_the_logs_and_a_switching_law_chatters_more():
    scenario = scenarios.get("hover").replace(duration_s=6.0)
    result = fly_scenario(scenario, log_every=1)
    v = PAPER_VEHICLE
    w = np.clip(result.log[:, L.W1 : L.W4 + 1], v.omega_min_rad_s, v.omega_max_rad_s)
    u = np.array([wrench_from_squares(*(w[k] ** 2), v.thrust_coeff_n_s2, v.drag_coeff_n_m_s2, v.arm_m)
                  for k in range(len(w))])
    tv = np.abs(np.diff(u, axis=0)).sum(axis=0) / scenario.duration_s
    got = result.metrics["chattering"]
    assert (got["u1"], got["u_phi"], got["u_theta"], got["u_psi"]) == pytest.approx(tuple(tv), rel=1e-6, abs=1e-9)
    # a thinner boundary layer of the BSMC (eps 1 -> 0.01) makes its switching term chatter
    sharp = fly_scenario(scenarios.get("paper-test2").replace(duration_s=20.0), DEFAULTS.replace(POS_EPS=0.01))
    smooth = fly_scenario(scenarios.get("paper-test2").replace(duration_s=20.0))
    assert sharp.metrics["chattering"]["u1"] > 2 * smooth.metrics["chattering"]["u1"]


def test_a_flight_of_no_time_reports_no_chattering():
    assert metrics.summary(metrics.new_metrics())["chattering"] == {"u1": 0.0, "u_phi": 0.0, "u_theta": 0.0,
                                                                   "u_psi": 0.0}
