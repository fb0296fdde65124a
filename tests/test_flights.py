"""Closed-loop flights that end in a measured verdict against the documented figures."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fcu.control import controller
from fcu.control.closed_loop import L
from fcu.control.controller import CONTROLLERS, CS, Status
from fcu.control.params import DEFAULTS
from fcu.lab.flight import fly_scenario
from sim import scenarios
from sim.reference import Axis, Const, Exp, Linear, Reference, steps
from sim.scenarios import Scenario

from .flights import documented_ise, ground_then_climb, verdict

CASES = (-0.3, 0.0, 0.3)


def _limited(s):
    return s.replace(vehicle=s.vehicle.with_rotor_limits(1.8))


@pytest.mark.parametrize("uncertainty", CASES)
def test_paper_test2_matches_documented_figures(uncertainty):
    scenario = scenarios.get("paper-test2").replace(uncertainty=uncertainty)
    result = fly_scenario(scenario)
    assert verdict(result, documented_ise("paper-test2", uncertainty)) == []
    assert result.metrics["max_tilt_rad"] < math.radians(45.0)


@pytest.mark.parametrize("uncertainty", CASES)
def test_paper_test2_with_rotor_limits_is_stable(uncertainty):
    scenario = _limited(scenarios.get("paper-test2").replace(uncertainty=uncertainty))
    result = fly_scenario(scenario, DEFAULTS.matching(scenario.vehicle))
    assert verdict(result, documented_ise("paper-test2-limited", uncertainty)) == []
    assert result.metrics["peak_rotor_speed_rad_s"] <= scenario.vehicle.omega_max_rad_s
    assert result.metrics["time_at_rotor_limit_s"] > 0.0  # the limit was really hit


@pytest.mark.parametrize("name", ["paper-test1", "hover", "yaw"])
def test_other_scenarios_match_documented_figures(name):
    result = fly_scenario(scenarios.get(name))
    late = 0.1 if name == "hover" else None  # the steps of test 1 make late errors by design
    assert verdict(result, documented_ise(name, 0.0), max_late_error_m=late) == []


def test_setpoint_stream_at_50hz_matches_documented_figures():
    result = fly_scenario(scenarios.get("paper-test2"), setpoint_rate_hz=50.0)
    assert verdict(result, documented_ise("paper-test2-setpoints-50hz", 0.0)) == []


def test_flipped_eq66_sign_fails_the_flight_verdict():
    expected = documented_ise("paper-test2", 0.0)
    result = fly_scenario(scenarios.get("paper-test2"), DEFAULTS.replace(CTL_EQ66_LIT=1))
    problems = verdict(result, expected)
    assert any(p.startswith("ISE z") for p in problems)
    assert result.final_state[10] == 0.0  # it never leaves the ground


def test_removing_the_command_filter_fails_the_flight_verdict():
    expected = documented_ise("paper-test2", 0.0)
    result = fly_scenario(scenarios.get("paper-test2"), DEFAULTS.replace(CF_ENABLE=0))
    problems = verdict(result, expected)
    assert any(p.startswith("ISE x") or p.startswith("ISE y") for p in problems), problems


def test_paper_literal_safety_off_diverges_at_the_z_slope_jump():
    """Documented finding: without the nabla_z floor eqs 15-16 flip the tilt at t = 45 s."""
    result = fly_scenario(scenarios.get("paper-test2"), DEFAULTS.replace(SAF_ENABLE=0))
    err = np.abs(result.log[:, L.X] - result.log[:, L.REF_X])
    first = result.log[np.argmax(err > 0.5), L.T]
    assert err.max() > 0.5 and 45.0 < first < 46.0


def test_hover_equilibrium_in_closed_loop():
    result = fly_scenario(scenarios.get("hover"))
    last = result.log[-1]
    m = DEFAULTS["VEH_MASS"]
    g = DEFAULTS["VEH_G"]
    hover_w = math.sqrt(m * g / (4.0 * DEFAULTS["VEH_B"]))
    assert last[L.U1] == pytest.approx(m * g, rel=1e-6)
    for i in range(4):
        assert last[L.W1 + i] == pytest.approx(hover_w, rel=1e-6)
    assert abs(last[L.Z] - 1.0) < 1e-6


def test_yaw_from_179_to_minus_179_takes_the_short_way():
    d = math.radians
    scenario = Scenario(
        name="yaw-wrap",
        description="yaw 179 -> -179 deg",
        duration_s=8.0,
        reference=Reference(
            x=Axis((Const(0.0),)), y=Axis((Const(0.0),)), z=Axis((Const(1.0),)),
            psi=steps((d(179.0), d(-179.0)), (4.0,)),
        ),
        initial_attitude_rad=(0.0, 0.0, d(179.0)),
    )
    result = fly_scenario(scenario)
    psi = result.log[:, L.PSI]  # the plant's yaw, not wrapped
    after = result.log[:, L.T] >= 4.0
    assert psi[after].max() - d(179.0) < d(2.5)  # turned about +2 deg ...
    assert psi[after].min() > d(178.0)  # ... never the long way round
    assert psi[-1] == pytest.approx(d(181.0), abs=d(0.2))
    # a_hat of yaw did not wind up on a 358 deg error
    assert result.log[-1, L.A2_PSI] < 0.01


def test_thirty_seconds_armed_on_the_ground_leave_no_trace():
    wait = 30.0
    waited = fly_scenario(ground_then_climb(wait, wait + 10.0))
    fresh = fly_scenario(ground_then_climb(0.0, 10.0))
    log = waited.log
    on_ground = log[:, L.T] <= wait  # the reference piece holds up to and including t = wait
    a_hat = log[:, L.A1_PHI : L.A3_PSI + 1]
    initial = np.array([DEFAULTS[f"ATT_{a}_A{k}_0"] for a in "RPY" for k in (1, 2, 3)])
    assert np.all(a_hat[on_ground] == initial)
    assert np.all(log[on_ground, L.Z] == 0.0)
    assert np.all(log[on_ground, L.PHI] == 0.0) and np.all(log[on_ground, L.THETA] == 0.0)
    assert np.all((log[on_ground, L.STATUS].astype(int) & int(Status.ON_GROUND)) != 0)
    # lift-off: the flight after the wait is the flight of a vehicle armed at that moment
    after = log[~on_ground]
    n = min(len(after), len(fresh.log))
    for col in (L.X, L.Y, L.Z, L.PHI, L.THETA, L.PSI, L.U1, L.W1, L.W2, L.W3, L.W4):
        np.testing.assert_allclose(after[:n, col], fresh.log[:n, col], atol=1e-9)


def test_landing_ends_on_the_ground_level_and_idle():
    scenario = Scenario(
        name="land",
        description="take off, hover, descend into the ground",
        duration_s=20.0,
        reference=Reference(
            x=Axis((Const(0.0),)), y=Axis((Const(0.0),)),
            z=Axis((Const(1.0), Exp(-0.5, 2.5), Linear(0.3, -0.02)), (5.0, 10.0)),
            psi=Axis((Const(0.0),)),
        ),
    )
    result = fly_scenario(scenario)
    log = result.log
    assert log[:, L.Z].min() >= 0.0
    assert result.final_state[10] == 0.0
    assert result.final_state[0] == 0.0 and result.final_state[2] == 0.0
    assert int(log[-1, L.STATUS]) & int(Status.ON_GROUND)
    idle = DEFAULTS["MIX_W_IDLE"]
    assert np.all(log[-1, L.W1 : L.W4 + 1] == idle)


def test_slower_position_loop_still_flies_and_u1_follows_the_attitude():
    params = DEFAULTS.replace(POS_RATE_HZ=100.0)
    result = fly_scenario(scenarios.get("paper-test2"), params)
    assert result.metrics["max_position_error_after_settle_m"] < 0.1
    log = result.log
    # between position ticks the virtual control is held but U1 is recomputed
    window = log[20000:20010]
    assert np.all(window[:, L.PHI_D] == window[0, L.PHI_D])
    assert len(set(window[:, L.U1])) > 1


def _hover_then(sample_fn, n_ticks):
    """Hover the compiled controller tick by tick; ``sample_fn(k, sample)`` may spoil samples."""
    from sim import dynamics

    scenario = scenarios.get("hover")
    cp = DEFAULTS.to_array()
    vp = scenario.vehicle.to_array()
    dp = scenario.disturbance.to_array()
    x = dynamics.initial_state(position_m=(0.0, 0.0, 1.0))
    cs = controller.new_state()
    sample = np.empty(12)
    dynamics.sense(x, vp, sample)
    controller.arm(cp, cs, sample, 0.0, False)
    ref = np.zeros(12)
    ref[2] = 1.0
    w = np.zeros(4)
    work = np.empty(12)
    out = []
    for k in range(n_ticks):
        dynamics.sense(x, vp, sample)
        sample_fn(k, sample)
        status = controller.tick(cp, cs, sample, ref, 1e-3, w)
        out.append((status, w.copy(), x.copy()))
        dynamics.plant_step(x, k * 1e-3, 1e-3, w, vp, dp, work)
    return out


def test_invalid_samples_hold_then_failsafe_then_land():
    bad_from, bad_to = 2000, 2600  # 0.6 s of NaN attitude

    def spoil(k, sample):
        if bad_from <= k < bad_to:
            sample[3] = math.nan
            sample[7] = math.inf

    out = _hover_then(spoil, 12000)
    statuses = [s for s, _, _ in out]
    hold_s = DEFAULTS["FS_HOLD_T"]
    n_hold = int(round(hold_s / 1e-3))
    last_good_w = out[bad_from - 1][1]
    for k in range(bad_from, bad_from + n_hold):
        assert statuses[k] & int(Status.HOLDING_OUTPUT)
        np.testing.assert_array_equal(out[k][1], last_good_w)
    for k in range(bad_from + n_hold + 1, bad_to):
        assert statuses[k] & int(Status.FAILSAFE) and statuses[k] & int(Status.SAMPLE_INVALID)
        w = out[k][1]
        assert np.all(np.isfinite(w)) and np.all(w == w[0])
    # valid again: the failsafe stays latched and lands the vehicle
    assert all(s & int(Status.FAILSAFE) for s in statuses[bad_to:])
    final_x = out[-1][2]
    assert final_x[10] == 0.0
    assert statuses[-1] & int(Status.ON_GROUND)
    assert all(np.all(np.isfinite(w)) for _, w, _ in out)


def test_disarmed_controller_commands_zero():
    cs = controller.new_state()
    w = np.ones(4)
    status = controller.tick(DEFAULTS.to_array(), cs, np.zeros(12), np.zeros(12), 1e-3, w)
    assert status == 0 and np.all(w == 0.0)
    assert cs[CS.ARMED] == 0.0


@pytest.mark.parametrize("uncertainty", CASES)
def test_the_px4_cascade_flies_paper_test2_as_documented(uncertainty):
    """The PX4-style cascade (CTL_TYPE 1) with its default gains: no failsafe, the documented
    figures (docs/results/paper-test2-px4.json); +30 % mass leaves it 0.25 m behind at worst, as
    its integrals take up the thrust the controller's model lacks."""
    scenario = scenarios.get("paper-test2").replace(uncertainty=uncertainty)
    result = fly_scenario(scenario, DEFAULTS.matching(scenario.vehicle).replace(CTL_TYPE=1))
    assert verdict(result, documented_ise("paper-test2-px4", uncertainty), max_late_error_m=0.3) == []
    assert Status.FAILSAFE not in result.status_seen
    assert result.metrics["max_tilt_rad"] < math.radians(15.0)


def test_the_px4_cascade_hovers_as_documented():
    result = fly_scenario(scenarios.get("hover"), DEFAULTS.replace(CTL_TYPE=1))
    assert verdict(result, documented_ise("hover-px4", 0.0), max_late_error_m=0.05) == []


@pytest.mark.parametrize("name", ["bs", "ismc", "2smc", "gftsmc"])
def test_each_law_of_the_comparison_flies_as_documented(name):
    """BS, ISMC, 2-SMC and GFTSMC (fcu.control.laws) with their declared gains, rotor limit
    1.8x hover: hover and flight test 2 in the three uncertainty cases without failsafe, the
    figures of docs/results/compare-*.json."""
    for scenario_name in ("hover", "paper-test2"):
        base = scenarios.get(scenario_name)
        for uncertainty in CASES:
            scenario = base.replace(uncertainty=uncertainty, vehicle=base.vehicle.with_rotor_limits(1.8))
            result = fly_scenario(scenario, DEFAULTS.matching(scenario.vehicle).replace(CTL_TYPE=CONTROLLERS[name]))
            expected = documented_ise(f"compare-{scenario_name}", uncertainty, name)
            assert verdict(result, expected, max_late_error_m=None) == [], (scenario_name, uncertainty)
            assert Status.FAILSAFE not in result.status_seen
