"""The tuner (fcu.lab.tune, ``quadfcu tune``): a short run with a fixed seed lowers its cost
and repeats itself, the constraints rank a breaking candidate last, and the command writes a
.params file that ``fly --params`` flies to the figures it reported."""

from __future__ import annotations

import json
import math

import pytest

from fcu.control.controller import CONTROLLERS, Status
from fcu.control.params import DEFAULTS, SPEC_BY_NAME
from fcu.lab.tune import FEASIBLE, INFEASIBLE, MISSES, PAPER_REQUIREMENT, PENALTY, SPACES, Cost, tune
from fcu.paramfile import read_params_file
from sim import scenarios
from sim.report import AXES

from .test_cli import run
from .test_quadgcs import gcs, vehicle


def _cases(duration_s: float = 6.0):
    base = scenarios.get("paper-test2").replace(duration_s=duration_s)
    base = base.replace(vehicle=base.vehicle.with_rotor_limits(1.8))
    return [base.replace(uncertainty=u) for u in (-0.3, 0.3)]


def test_every_space_stays_inside_its_parameters_ranges_and_covers_every_controller():
    assert set(SPACES) == set(CONTROLLERS)
    for space in SPACES.values():
        for gain in space:
            for name in gain.names:
                spec = SPEC_BY_NAME[name]
                assert spec.minimum <= gain.lower < gain.upper <= spec.maximum, name
                assert not gain.log or gain.lower > 0


@pytest.mark.parametrize("controller", ["anftsmc", "ismc"])
def test_a_short_run_with_a_fixed_seed_lowers_its_cost_and_repeats(controller):
    cases = _cases()
    base = DEFAULTS.matching(cases[0].vehicle)
    first = tune(controller, cases, base, budget=60, seed=4)
    assert first.best_cost < first.start_cost  # it found better gains than the declared ones
    assert first.history[-1][1] <= first.history[0][1] and first.evaluations >= 50
    assert first.best["CTL_TYPE"] == CONTROLLERS[controller]
    changed = {n: v for n, v in first.tuned_values().items() if v != base[n]}
    assert changed
    again = tune(controller, cases, base, budget=60, seed=4)
    assert again.best_cost == first.best_cost and again.tuned_values() == first.tuned_values()
    other = tune(controller, cases, base, budget=60, seed=5)
    assert other.tuned_values() != first.tuned_values()


def test_a_candidate_that_breaks_a_constraint_ranks_after_every_one_that_does_not():
    cost = Cost()
    good = {"state_finite": True, "max_tilt_rad": 0.3, "max_position_error_after_settle_m": 0.1,
            "time_at_rotor_limit_s": 0.5, "chattering": {"u1": 0.8, "u_phi": 0.2, "u_theta": 0.2, "u_psi": 0.05},
            "ise": dict.fromkeys(("x", "y", "z", "psi"), 50.0), "overshoot": dict.fromkeys(("x", "y", "z", "psi"), 1.0)}
    tilted = {**good, "max_tilt_rad": math.radians(55.0), "ise": dict.fromkeys(("x", "y", "z", "psi"), 0.01)}
    assert cost.flight(tilted, Status.ARMED)[1] == "tilt 55 deg"
    assert cost.flight(good, Status.ARMED | Status.FAILSAFE)[1] == "failsafe"
    slammed = {**good, "time_at_rotor_limit_s": 3.5}  # rotors between their limits on noise
    assert cost.flight(slammed, Status.ARMED)[1] == "rotors at a limit for 3.5 s"
    # a law switching its thrust at the tick rate on a noise-free flight (the tuned 2-SMC's
    # 377 N/s before this bound); on a noisy flight the noise's chattering is not bounded
    chattering = {**good, "chattering": {**good["chattering"], "u1": 377.0}}
    assert cost.flight(chattering, Status.ARMED)[1] == "u1 chatters at 377.0/s"
    assert cost.flight(chattering, Status.ARMED, noise_free=False)[1] == ""
    twitching = {**good, "chattering": {**good["chattering"], "u_theta": 2.5}}
    assert cost.flight(twitching, Status.ARMED)[1] == "u_theta chatters at 2.5/s"
    assert cost.candidate([(good, Status.ARMED), (chattering, Status.ARMED)], scored=1) == cost.candidate(
        [(good, Status.ARMED)])
    assert cost.candidate([(chattering, Status.ARMED), (good, Status.ARMED)], scored=1) > PENALTY
    assert cost.candidate([(good, Status.ARMED)]) == pytest.approx(51.0 * sum(cost.weights))
    # per axis the worst case counts: a better second case changes nothing, a worse one all
    better = {**good, "ise": dict.fromkeys(("x", "y", "z", "psi"), 1.0)}
    assert cost.candidate([(good, Status.ARMED), (better, Status.ARMED)]) == cost.candidate([(good, Status.ARMED)])
    worse_z = {**good, "ise": {**good["ise"], "z": 99.0}}
    assert cost.candidate([(good, Status.ARMED), (worse_z, Status.ARMED)]) == pytest.approx(
        51.0 * sum(cost.weights) + 49.0 * cost.weights[2])
    assert cost.candidate([(tilted, Status.ARMED)]) > PENALTY > cost.candidate([(good, Status.ARMED)] * 3)
    diverged = {**good, "state_finite": False}
    assert cost.candidate([(diverged, Status.ARMED)]) >= PENALTY
    # the noisy flights (after the first ``scored``) are constraints only: their ISE does not count,
    # their breaking a constraint does
    assert cost.candidate([(good, Status.ARMED), (worse_z, Status.ARMED)], scored=1) == cost.candidate(
        [(good, Status.ARMED)])
    assert cost.candidate([(good, Status.ARMED), (tilted, Status.ARMED)], scored=1) > PENALTY


def test_a_requirement_ranks_between_feasible_and_broken_and_leaves_the_cost_the_papers():
    spec = Cost(require=(("z", 0.03), ("psi", 0.07)))
    good = {"state_finite": True, "max_tilt_rad": 0.3, "max_position_error_after_settle_m": 0.1,
            "time_at_rotor_limit_s": 0.5, "chattering": {"u1": 0.8, "u_phi": 0.2, "u_theta": 0.2, "u_psi": 0.05},
            "ise": {"x": 0.06, "y": 0.012, "z": 0.025, "psi": 0.068}, "overshoot": dict.fromkeys(AXES, 0.01)}
    high_z = {**good, "ise": {**good["ise"], "z": 0.031}}
    tilted = {**good, "max_tilt_rad": math.radians(55.0)}
    plain = Cost()
    assert spec.judge([(good, Status.ARMED)]) == (plain.judge([(good, Status.ARMED)])[0], FEASIBLE)
    total, standing = spec.judge([(good, Status.ARMED), (high_z, Status.ARMED)])
    assert standing == MISSES and total == plain.judge([(good, Status.ARMED), (high_z, Status.ARMED)])[0]
    assert spec.judge([(good, Status.ARMED), (high_z, Status.ARMED)], scored=1)[1] == FEASIBLE  # noisy: not scored
    assert spec.judge([(tilted, Status.ARMED)])[1] == INFEASIBLE
    ranked = [spec.candidate([(f, Status.ARMED)]) for f in (good, high_z, tilted)]
    assert ranked[0] < PENALTY < ranked[1] < 2 * PENALTY < ranked[2]
    assert plain.candidate([(high_z, Status.ARMED)]) < PENALTY  # no requirement: it is only worse
    assert dict(PAPER_REQUIREMENT) == {"x": 0.0924, "y": 0.0187, "z": 0.0272, "psi": 0.070}


def test_a_run_that_cannot_meet_its_requirement_says_so_and_reports_the_papers_cost():
    cases = _cases(3.0)
    base = DEFAULTS.matching(cases[0].vehicle)
    free = tune("bs", cases, base, budget=40, seed=3)
    bound = tune("bs", cases, base, budget=40, seed=3, cost=Cost(require=(("z", 1e-6),)))
    assert free.best_standing == FEASIBLE and bound.best_standing == bound.start_standing == MISSES
    assert bound.start_cost == free.start_cost < PENALTY  # the paper's cost, not the search's
    assert bound.best_cost < bound.start_cost


def test_every_case_is_flown_again_with_sensor_noise():
    cases = _cases()
    flown = Cost().cases(cases)
    assert flown[:2] == cases and len(flown) == 4
    for quiet, noisy in zip(cases, flown[2:]):
        assert noisy.vehicle == quiet.vehicle.with_sensor_noise(1.0) and noisy.vehicle.noise_vel_m_s == 0.02
        assert noisy.uncertainty == quiet.uncertainty
    assert Cost(noise=0.0).cases(cases) == cases


def test_quadfcu_tune_writes_params_that_fly_flies_to_its_figures(tmp_path):
    js = tmp_path / "tune.json"
    proc = run("tune", "bs", "paper-test2", "--duration", "5", "--uncertainty=0.3", "--budget", "50", "--seed", "2",
               "--out", str(tmp_path), "--json", str(js))
    assert proc.returncode == 0, proc.stderr
    assert "ISE (eq 79) before and after" in proc.stdout
    params = tmp_path / "bs-paper-test2.params"
    assert (tmp_path / "bs-paper-test2-convergence.png").stat().st_size > 1000
    lines = {p.name: p.value for p in read_params_file(params)}
    assert lines["CTL_TYPE"] == CONTROLLERS["bs"] and "BS_XY_C1" in lines and "BS_YAW_LAM" in lines
    data = json.loads(js.read_text())
    assert data["best_cost"] < data["start_cost"] and data["evaluations"] >= 50
    tuned = next(c for c in data["cases"] if c["gains"] == "tuned")
    fly_js = tmp_path / "fly.json"
    flown = run("fly", "paper-test2", "--duration", "5", "--uncertainty=0.3", "--rotor-limit", "1.8", "--params",
                str(params), "--no-plots", "--no-csv", "--out", str(tmp_path / "fly"), "--json", str(fly_js))
    assert flown.returncode == 0, flown.stderr
    case = json.loads(fly_js.read_text())["cases"][0]
    assert case["controller"] == "bs" and case["ise"] == pytest.approx(tuned["ise"], rel=1e-6)
    # the same file into a running vehicle (quadgcs params load), and as serve --params reads it
    with vehicle() as (url, _):
        loaded = gcs("params", "load", params, "--connect", url)
        assert loaded.rc == 0 and "0 refused" in loaded.stdout, loaded.stderr
        got = gcs("params", "get", "BS_XY_C1", "--connect", url)
        assert float(got.stdout) == pytest.approx(lines["BS_XY_C1"], rel=1e-6)
    with vehicle("--params", params) as (url, _):
        got = gcs("params", "get", "CTL_TYPE", "--connect", url)
        assert got.rc == 0 and got.stdout.strip() == str(CONTROLLERS["bs"]), got.stderr


def test_bad_tuning_input_is_refused_with_what_is_wrong(tmp_path):
    bad = run("tune", "bs", "hover", "--budget", "0", "--out", str(tmp_path))
    assert bad.returncode == 2 and "--budget" in bad.stderr and "at least 1" in bad.stderr
    nope = run("tune", "pid", "hover", "--out", str(tmp_path))
    assert nope.returncode == 2 and "invalid choice: 'pid'" in nope.stderr
    small = run("tune", "bs", "hover", "--budget", "10", "--out", str(tmp_path))
    assert small.returncode == 2 and "does not fill the archive" in small.stderr


@pytest.mark.parametrize("controller", sorted(CONTROLLERS, key=CONTROLLERS.get))
def test_the_shipped_tuned_gains_fly_as_their_tuning_reported(controller):
    """--gains tuned (fcu/presets/tuned) flies flight test 2, rotor limit 1.8, to the figures
    the tuning run wrote (docs/results/tune/*.json), in every case, without failsafe."""
    from fcu.lab.flight import fly_scenario
    from fcu.presets import preset_values

    from .flights import RESULTS

    reported = json.loads((RESULTS / "tune" / f"{controller}-paper-test2.json").read_text())
    base = scenarios.get("paper-test2")
    for case in (c for c in reported["cases"] if c["gains"] == "tuned"):
        scenario = base.replace(uncertainty=case["uncertainty"], vehicle=base.vehicle.with_rotor_limits(1.8))
        params = DEFAULTS.matching(scenario.vehicle).replace(CTL_TYPE=CONTROLLERS[controller],
                                                             **preset_values("tuned", controller))
        result = fly_scenario(scenario, params)
        assert result.ise == pytest.approx(case["ise"], rel=1e-6)
        assert Status.FAILSAFE not in result.status_seen and result.metrics["max_tilt_rad"] <= math.radians(50.0)
    assert reported["improvement"] > 0.0


def test_generations_flown_on_dask_workers_give_the_same_run():
    """The tuner on the campaign engine (a local Dask cluster of two worker processes) finds
    exactly what the in-process batch kernel finds: the same seed, the same costs, the same gains."""
    from fcu.lab.campaign import dask_client
    from fcu.lab.tune import dask_evaluator

    cases = _cases(4.0)
    base = DEFAULTS.matching(cases[0].vehicle)
    here = tune("gftsmc", cases, base, budget=50, seed=1)
    with dask_client(workers=2) as client:
        there = tune("gftsmc", cases, base, budget=50, seed=1, evaluate=dask_evaluator(client, None))
    assert there.history == here.history and there.tuned_values() == here.tuned_values()
    assert there.best_cost == here.best_cost < here.start_cost


def test_the_proposed_controllers_preset_meets_the_papers_requirement_in_every_case():
    """The acceptance of the comparison: the shipped tuned preset of the proposed controller
    (whose flights the test above checks against its report) has x, y, z and psi ISE within
    Table 3's column (psi 0.070) in each uncertainty case of flight test 2, and its run
    lowered the paper's cost by at least 25 % from Table 2's gains."""
    from .flights import RESULTS

    reported = json.loads((RESULTS / "tune" / "anftsmc-paper-test2.json").read_text())
    tuned = [c for c in reported["cases"] if c["gains"] == "tuned"]
    assert sorted(c["uncertainty"] for c in tuned) == [-0.3, 0.0, 0.3]
    for case in tuned:
        for axis, most in PAPER_REQUIREMENT:
            assert case["ise"][axis] <= most, (case["uncertainty"], axis)
    assert reported["standing"] == "feasible" and reported["require"] == dict(PAPER_REQUIREMENT)
    assert reported["improvement"] >= 0.25
