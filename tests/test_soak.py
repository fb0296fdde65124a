"""The soak script (benchmarks/soak.py) on a short flight: it flies, samples from outside
and summarises; the long run and its plots are in docs/performance.md ("A soak")."""

from __future__ import annotations

import json
import subprocess
import sys

from tests.faults import ROOT


def test_the_soak_script_flies_samples_and_plots(tmp_path):
    out = tmp_path / "soak.jsonl"
    done = subprocess.run([sys.executable, "benchmarks/soak.py", "--hours", "0.015", "--speed", "10", "--sample-s",
                           "1", "--out", str(out), "--plot", str(tmp_path), "--json"],
                          cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads(done.stdout.strip().splitlines()[-1])
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(rows) == result["samples"] >= 4
    assert result["hours_simulated"] > 0.01
    assert 50 < result["rss_mib_end"] < 2000 and result["fds_min_max"][0] > 0
    assert abs(result["drift_s_max"]) < 5.0 and abs(result["drift_s_min"]) < 5.0
    # it flew the circle: streams at their rates, the vehicle near its setpoint
    rates = result["stream_rate_hz_min_max"]
    assert 10.0 < rates["ATTITUDE"][1] < 20.0  # 15 Hz at the ground link's rates
    assert result["track_err_mean_m_max"] is not None and result["track_err_mean_m_max"] < 15.0
    assert all(r["sim_s"] > 0 for r in rows)
    assert {p.split("/")[-1] for p in result["plots"]} == {"soak-memory.png", "soak-drift.png"}
    assert all((tmp_path / name).stat().st_size > 1000 for name in ("soak-memory.png", "soak-drift.png"))


def test_the_soak_script_refuses_bad_options():
    done = subprocess.run([sys.executable, "benchmarks/soak.py", "--hours", "-1"], cwd=ROOT, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 2
    assert "--hours must be a number > 0" in done.stderr
    assert "Traceback" not in done.stderr
