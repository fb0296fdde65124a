"""The main job end to end: flight test 2 over MAVLink (lock-step, real UDP), scored from its
tlog, against the headless flight with setpoints held the same way."""

from __future__ import annotations

import json

import pytest

from fcu.lab.flight import fly_scenario
from groundstation import analysis
from groundstation.demo import main
from sim import scenarios


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    assert main(["--out", str(out), "--json", str(out / "demo.json")]) == 0
    return out, json.loads((out / "demo.json").read_text())


def test_demo_ise_agrees_with_the_headless_flight_to_a_tenth_of_a_percent(demo):
    _, summary = demo
    scenario = scenarios.paper_test2()
    assert [c["uncertainty"] for c in summary["cases"]] == [-0.3, 0.0, 0.3]
    for case in summary["cases"]:
        headless = fly_scenario(scenario.replace(uncertainty=case["uncertainty"]), setpoint_rate_hz=50)
        for axis in ("x", "y", "z", "psi"):
            assert case["ise"][axis] == pytest.approx(headless.ise[axis], rel=1e-3), (case["uncertainty"], axis)
        assert case["state_finite"]


def test_demo_json_has_the_shape_of_quadfcu_fly(demo):
    _, summary = demo
    for key in ("scenario", "description", "duration_s", "setpoint_rate_hz", "paper_table3", "cases", "timing_s",
                "params_changed"):
        assert key in summary
    assert summary["paper_table3"] == scenarios.PAPER_TABLE3
    assert summary["setpoint_rate_hz"] == 50.0
    for key in ("ise", "iae", "max_tilt_rad", "time_at_rotor_limit_s", "max_position_error_after_settle_m"):
        assert key in summary["cases"][0]


def test_demo_writes_logs_that_score_again_and_plots(demo):
    out, summary = demo
    tlogs = sorted(out.glob("*.tlog"))
    assert len(tlogs) == 3 and len(list(out.glob("*.csv"))) == 3
    assert {p.name for p in out.glob("*.png")} >= {"paper-test2_position.png", "paper-test2_path_3d.png"}
    rescored = analysis.report(out / "paper-test2_-30pct.tlog", window_s=(0.0, 60.0))
    case = next(c for c in summary["cases"] if c["uncertainty"] == -0.3)
    assert rescored["ise"] == pytest.approx(case["ise"], rel=1e-9)
    header = (out / "paper-test2_nominal.csv").read_text().splitlines()[0]
    assert header.startswith("t_s,mode,armed") and "err_north_m" in header


def test_quadgcs_demo_runs_as_a_command(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "out"
    done = subprocess.run([sys.executable, "-m", "groundstation.cli", "demo", "--uncertainty", "0", "--no-plots",
                           "--out", str(out), "--json", str(tmp_path / "d.json")],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "paper Table 3" in done.stdout and "real time" in done.stdout
    summary = json.loads((tmp_path / "d.json").read_text())
    assert [c["uncertainty"] for c in summary["cases"]] == [0.0]
    assert (out / "paper-test2_nominal.tlog").stat().st_size > 100_000
    bad = subprocess.run([sys.executable, "-m", "groundstation.cli", "demo", "--uncertainty", "lots"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--uncertainty" in bad.stderr and "Traceback" not in bad.stderr
