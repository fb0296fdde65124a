"""Monte Carlo campaigns (fcu.lab.campaign, ``quadfcu campaign``) on real Dask clusters: the
same spec and seed give the same rows whatever the chunks and the number of workers, a
worker killed mid-campaign loses no flight and duplicates none, a campaign runs on a
scheduler and workers started with ``dask scheduler`` / ``dask worker``, and a bad spec is
refused with what is wrong named."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time

import pyarrow.parquet as pq
import pytest

from fcu.lab import campaign as camp
from sim.errors import ConfigError

from .test_cli import run

SPEC = {
    "flights": 12, "seed": 7, "chunk": 3, "duration_s": 2.0,
    "draw": {"controller": ["anftsmc", "px4", "ismc"], "mass": {"dist": "uniform", "low": -0.3, "high": 0.3},
             "inertia": {"dist": "normal", "mean": 0.0, "sd": 0.1}, "disturbance": ["paper", "gusts", "none"],
             "wind_m_s": {"dist": "uniform", "low": 0.0, "high": 3.0},
             "initial_offset_m": {"dist": "uniform", "low": 0.0, "high": 0.3},
             "motor_tau_s": {"dist": "choice", "values": [0.0, 0.02], "weights": [3, 1]}},
}


def _rows(table):
    return sorted(table.to_pylist(), key=lambda r: r["flight"])


def test_a_flights_row_depends_on_the_spec_and_its_number_alone():
    spec = camp.spec_from(SPEC)
    assert camp.draw_flight(spec, 5) == camp.draw_flight(spec, 5)
    assert camp.draw_flight(spec, 5) != camp.draw_flight(spec, 6)
    whole = camp.fly_chunk(spec.to_dict(), list(range(6)))
    parts = camp.fly_chunk(spec.to_dict(), [3, 4, 5]) + camp.fly_chunk(spec.to_dict(), [0, 1, 2])
    assert sorted(parts, key=lambda r: r["flight"]) == whole
    drawn = {r["controller"] for r in whole} | {r["disturbance"] for r in whole}
    assert len(drawn) >= 4  # the draws really vary
    assert all(r["ise_x"] > 0 and -0.3 <= r["mass"] <= 0.3 for r in whole)


def test_the_same_campaign_on_one_worker_and_on_two_gives_the_same_table(tmp_path):
    spec = camp.spec_from(SPEC)
    one = camp.run_campaign(spec, tmp_path / "one", workers=1)
    two = camp.run_campaign(spec, tmp_path / "two", workers=2)
    assert _rows(one.table) == _rows(two.table)
    assert [r["flight"] for r in _rows(one.table)] == list(range(12))
    again = camp.run_campaign(spec, tmp_path / "two", workers=2)  # all on disk: nothing flown again
    assert again.flown_now == 0 and _rows(again.table) == _rows(two.table)
    other = camp.run_campaign(camp.spec_from({**SPEC, "seed": 8}), tmp_path / "other", workers=1)
    assert _rows(other.table) != _rows(one.table)
    with pytest.raises(ConfigError, match="another spec"):
        camp.run_campaign(camp.spec_from({**SPEC, "seed": 8}), tmp_path / "one", workers=1)


def test_a_worker_killed_mid_campaign_loses_no_flight_and_duplicates_none(tmp_path):
    spec = camp.spec_from({**SPEC, "flights": 24, "chunk": 2, "duration_s": 4.0})
    reference = camp.run_campaign(spec, tmp_path / "reference", workers=1)
    pids: dict[str, int] = {}
    killed: list[int] = []

    def grab(client) -> None:
        pids.update(client.run(os.getpid))

    def kill_one(done: int, total: int) -> None:
        if done == 3 and not killed:  # chunks still queued and in flight on both workers
            pid = sorted(pids.values())[0]
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    result = camp.run_campaign(spec, tmp_path / "killed", workers=2, on_cluster=grab, progress=kill_one)
    assert killed and len(pids) == 2
    with pytest.raises(ProcessLookupError):
        os.kill(killed[0], 0)  # it is gone
    flights = [r["flight"] for r in result.table.to_pylist()]
    assert sorted(flights) == list(range(24)) and len(flights) == len(set(flights))
    assert _rows(result.table) == _rows(reference.table)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_quadfcu_campaign_on_a_dask_scheduler_and_two_workers_started_by_hand(tmp_path):
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    procs = [subprocess.Popen([*dask, "--host", "127.0.0.1", "--port", str(port), "--dashboard-address", ":0"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        time.sleep(2.0)
        env = dict(os.environ, NUMBA_NUM_THREADS="1")
        for _ in range(2):
            procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address,
                                           "--nthreads", "1", "--nworkers", "1", "--no-dashboard"],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env))
        spec_file = tmp_path / "spec.toml"
        spec_file.write_text('flights = 12\nseed = 7\nchunk = 3\nduration_s = 2.0\n\n[draw]\n'
                             'controller = ["anftsmc", "px4", "ismc"]\nmass = {dist = "uniform", low = -0.3, '
                             'high = 0.3}\ninertia = {dist = "normal", mean = 0.0, sd = 0.1}\n'
                             'disturbance = ["paper", "gusts", "none"]\nwind_m_s = {dist = "uniform", low = 0.0, '
                             'high = 3.0}\ninitial_offset_m = {dist = "uniform", low = 0.0, high = 0.3}\n'
                             'motor_tau_s = {dist = "choice", values = [0.0, 0.02], weights = [3, 1]}\n')
        proc = run("campaign", str(spec_file), "--scheduler", address, "--out", str(tmp_path / "out"), timeout=240)
        assert proc.returncode == 0, proc.stderr
        assert "median ISE" in proc.stdout
        table = pq.read_table(tmp_path / "out" / "flights.parquet")
        local = camp.run_campaign(camp.spec_from(SPEC), tmp_path / "local", workers=1)
        assert _rows(table) == _rows(local.table)
        summary = json.loads((tmp_path / "out" / "summary.json").read_text())
        assert summary["flights"] == 12 and set(summary["controllers"]) == {"anftsmc", "px4", "ismc"}
        assert (tmp_path / "out" / "ise_by_controller.png").stat().st_size > 1000
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()


@pytest.mark.parametrize(("change", "message"), [
    ({"flights": 0}, "flights: must be a whole number of at least 1"),
    ({"draw": {"controller": "pid"}}, "draw.controller: 'pid' is not one of"),
    ({"draw": {"mass": {"dist": "beta"}}}, "draw.mass: dist must be uniform, normal or choice"),
    ({"draw": {"mass": {"dist": "uniform", "low": 0.3, "high": -0.3}}}, "draw.mass: low must not exceed high"),
    ({"draw": {"wind": 3}}, "draw.wind: unknown"),
    ({"speed": 3}, "speed: unknown key"),
])
def test_a_bad_spec_is_refused_with_what_is_wrong(change, message):
    with pytest.raises(ConfigError, match=message):
        camp.spec_from({**SPEC, **change})


def test_the_command_refuses_bad_input_without_a_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("flights = [\n")
    proc = run("campaign", str(bad), "--out", str(tmp_path / "x"))
    assert proc.returncode == 2 and "not TOML" in proc.stderr and "Traceback" not in proc.stderr
    proc = run("campaign", "--out", str(tmp_path / "y"))
    assert proc.returncode == 2 and "how many flights" in proc.stderr


def test_the_documented_example_spec_flies():
    from pathlib import Path

    data = camp.read_spec_file(Path(__file__).resolve().parents[1] / "docs" / "campaign.toml")
    spec = camp.spec_from({**data, "flights": 6, "duration_s": 1.0})
    rows = camp.fly_chunk(spec.to_dict(), list(range(6)))
    assert len(rows) == 6 and all(r["state_finite"] for r in rows)
