"""The SITL speed script (benchmarks/sitl.py) runs as a user runs it and reports its figures
with the machine's reference loop, the state a flight's time follows on a shared machine."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_the_sitl_script_reports_its_factor_with_the_reference_loop():
    done = subprocess.run([sys.executable, "benchmarks/sitl.py", "--runs", "1", "--json"], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.strip().splitlines()
    figures = json.loads(lines[-1])
    assert figures["realtime_factor"] > 1.0 and figures["setpoints_sent"] == 3001
    before, after = figures["reference_us"]
    assert 0.0 < before < 1e5 and 0.0 < after < 1e5
    assert f"reference loop {before:.0f} us before, {after:.0f} us after" in lines[-2]
