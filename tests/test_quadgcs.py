"""``quadgcs`` as a user runs it: a subprocess talking real MAVLink over real UDP sockets to
``quadfcu serve`` (another subprocess, at 5x real time), its output and exit codes checked."""

from __future__ import annotations

import contextlib
import json
import math
import os
import queue
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from groundstation import analysis

from .mavclient import free_udp_port, stop

SPEED = 5.0
HOP_CSV = """\
t_s,north_m,east_m,down_m,yaw_deg
0,0,0,0,0
2,0,0,-1,0
4,1,0,-1,0
6,1,1,-1.2,0
"""
LONG_CSV = """\
t_s,north_m,east_m,down_m
0,0,0,0
3,0,0,-1
30,2,0,-1
"""


# As from an interactive shell: Ctrl-C (SIGINT) reaches the child even when this test runs in
# a background job, where it would be ignored. The child sets this itself rather than through
# a preexec_fn: that makes subprocess fork() instead of vfork(), and a fork after the MAVSDK
# tests have started gRPC's threads runs gRPC's fork handlers, whose poller can abort the
# child before it reaches exec.
LAUNCH = ("import runpy, signal; signal.signal(signal.SIGINT, signal.default_int_handler); "
          "runpy.run_module('groundstation.cli', run_name='__main__', alter_sys=True)")


class Proc:
    """A subprocess whose output lines are collected as they come."""

    def __init__(self, args: list[str], stdin: int | None = None) -> None:
        self.popen = subprocess.Popen(args, stdin=stdin, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.out: list[str] = []
        self.err: list[str] = []
        self._lines: queue.Queue[str] = queue.Queue()
        self._readers = [threading.Thread(target=self._read, args=(stream, sink), daemon=True)
                         for stream, sink in ((self.popen.stdout, self.out), (self.popen.stderr, self.err))]
        for reader in self._readers:
            reader.start()

    def _read(self, stream, sink: list[str]) -> None:
        for line in stream:
            sink.append(line)
            self._lines.put(line)

    def wait_for(self, text: str, timeout: float = 20.0) -> str:
        """The next output line (stdout or stderr) containing ``text``."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                line = self._lines.get(timeout=0.05)
            except queue.Empty:
                if self.popen.poll() is not None and self._lines.empty():
                    break
                continue
            if text in line:
                return line
        raise AssertionError(f"no line with {text!r} within {timeout} s;\nstdout:\n{self.stdout}\n"
                             f"stderr:\n{self.stderr}")

    def finish(self, timeout: float = 30.0) -> Proc:
        try:
            self.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait()
            raise AssertionError(f"still running after {timeout} s;\nstdout:\n{self.stdout}\n"
                                 f"stderr:\n{self.stderr}") from None
        for reader in self._readers:
            reader.join(timeout=5)
        return self

    @property
    def rc(self) -> int | None:
        return self.popen.returncode

    @property
    def stdout(self) -> str:
        return "".join(self.out)

    @property
    def stderr(self) -> str:
        return "".join(self.err)

    def check_clean(self) -> None:
        assert "Traceback" not in self.stderr, self.stderr


def gcs_start(*args: object, stdin: int | None = None) -> Proc:
    return Proc([sys.executable, "-c", LAUNCH, *map(str, args)], stdin=stdin)


def gcs(*args: object, timeout: float = 60.0) -> Proc:
    """Run ``quadgcs ARGS`` to its end."""
    proc = gcs_start(*args).finish(timeout)
    proc.check_clean()
    return proc


def serve(port: int, *extra: object) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "fcu.cli", "serve", "--speed", str(SPEED), "--no-default-links",
         "--link", f"udpout:127.0.0.1:{port}", *map(str, extra)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


@contextlib.contextmanager
def vehicle(*extra: object) -> Iterator[tuple[str, subprocess.Popen]]:
    """``quadfcu serve`` sending to a fresh port; yields the --connect URL for quadgcs."""
    port = free_udp_port()
    proc = serve(port, *extra)
    try:
        yield f"udpin:127.0.0.1:{port}", proc
    finally:
        stop(proc)


# ------------------------------------------------------------------------------ bad input, no link


def test_no_vehicle_taken_port_bad_file_and_help(tmp_path):
    """Started together (no vehicle is needed): each fails as documented, without a traceback."""
    nobody = f"udpin:127.0.0.1:{free_udp_port()}"
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", 0))
    taken_url = f"udpin:127.0.0.1:{taken.getsockname()[1]}"
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,north_m,east_m,down_m\n0,0,0,0\n# a comment\n2,x1,0,-1\n")
    params_bad = tmp_path / "bad.params"
    params_bad.write_text("# header\n1\t1\tMPC_XY_CRUISE\n")
    try:
        runs = {
            "no vehicle": gcs_start("arm", "--connect", nobody, "--timeout", "0.5"),
            "taken": gcs_start("monitor", "--once", "--connect", taken_url, "--timeout", "0.5"),
            "bad csv": gcs_start("fly", bad, "--connect", nobody, "--timeout", "0.5", "--out", tmp_path / "o"),
            "bad name": gcs_start("fly", "no-such-thing", "--connect", nobody, "--timeout", "0.5"),
            "bad params": gcs_start("params", "load", params_bad, "--connect", nobody, "--timeout", "0.5"),
            "no log": gcs_start("report", tmp_path / "missing.tlog"),
            "usage": gcs_start("goto", "1", "2", "--connect", nobody),
            "help": gcs_start("fly", "--help"),
        }
        for proc in runs.values():
            proc.finish(30)
            proc.check_clean()
    finally:
        taken.close()
    r = runs["no vehicle"]
    assert r.rc == 3, r.stderr
    assert nobody in r.stderr and "no heartbeat" in r.stderr and r.stderr.startswith("quadgcs: error:")
    assert "within 0.5 s" in r.stderr  # it gave up after its --timeout
    r = runs["taken"]
    assert r.rc == 3 and "already in use" in r.stderr, r.stderr
    r = runs["bad csv"]
    assert r.rc == 2, r.stderr
    assert "line 4" in r.stderr and "north_m" in r.stderr and "'x1'" in r.stderr
    assert "no heartbeat" not in r.stderr  # the file is refused before connecting
    r = runs["bad name"]
    assert r.rc == 2 and "no-such-thing" in r.stderr and "square" in r.stderr, r.stderr
    r = runs["bad params"]
    assert r.rc == 2 and "line 2" in r.stderr, r.stderr
    r = runs["no log"]
    assert r.rc == 2 and "missing.tlog" in r.stderr, r.stderr
    r = runs["usage"]
    assert r.rc == 2 and "usage:" in r.stderr, r.stderr
    r = runs["help"]
    assert r.rc == 0 and "exit codes" in r.stdout and "130" in r.stdout and "--no-shaping" in r.stdout


# ------------------------------------------------------------------------------ commands


def test_arm_takeoff_goto_refusals_land(tmp_path):
    prflt = tmp_path / "prflt.params"
    prflt.write_text("COM_DISARM_PRFLT 0\n")  # no auto-disarm between two commands
    with vehicle("--params", prflt) as (url, _):
        r = gcs("arm", "--connect", url)
        assert r.rc == 0 and "armed" in r.stdout, r.stderr
        r = gcs("takeoff", "--altitude", "2", "--wait", "--connect", url)
        assert r.rc == 0, r.stderr
        at = re.fullmatch(r"at (\S+) m above home", r.stdout.splitlines()[-1])
        assert at is not None and abs(float(at.group(1)) - 2.0) < 0.1, r.stdout
        r = gcs("goto", "2", "1", "-2", "--yaw", "90", "--wait", "--connect", url)
        assert r.rc == 0, r.stderr
        arrived = re.search(r"arrived: north (\S+)  east (\S+)  down (\S+) \((\S+) m off\)", r.stdout)
        assert arrived is not None, r.stdout
        # within quadgcs's 0.2 m arrival radius, the printed coordinates rounded to the centimetre
        assert math.dist([float(v) for v in arrived.groups()[:3]], (2, 1, -2)) < 0.2 + 0.01
        # refused by the vehicle: exit 1 with its reason
        r = gcs("disarm", "--connect", url)
        assert r.rc == 1 and "DENIED" in r.stderr and "disarming refused: not landed" in r.stderr, r.stderr
        assert "th; e" not in r.stderr  # a two-chunk STATUSTEXT comes back as one text
        r = gcs("mode", "OFFBOARD", "--connect", url)
        assert r.rc == 1 and "offboard refused: no setpoints" in r.stderr, r.stderr
        r = gcs("mode", "NOSUCH", "--connect", url)
        assert r.rc == 2 and "LOITER" in r.stderr, r.stderr
        r = gcs("land", "--wait", "--connect", url)
        assert r.rc == 0 and "landed and disarmed" in r.stdout, r.stderr


def test_monitor_once_record_then_link_lost_and_back(tmp_path):
    port = free_udp_port()
    url = f"udpin:127.0.0.1:{port}"
    first = serve(port)
    second = None
    try:
        r = gcs("monitor", "--once", "--connect", url)
        assert r.rc == 0, r.stderr
        out = r.stdout
        assert "mode: LOITER" in out and "armed: no" in out and "landed state: ON_GROUND" in out
        assert "position NED [m]: north 0.00" in out and "attitude [deg]: roll" in out
        assert "HEARTBEAT" in out and "link: OK" in out
        r = gcs("record", tmp_path / "rec", "--duration", "1", "--name", "idle", "--connect", url)
        assert r.rc == 0 and str(tmp_path / "rec" / "idle.tlog") in r.stdout, r.stderr
        rec = analysis.read_tlog(tmp_path / "rec" / "idle.tlog")
        assert rec.modes == [(rec.modes[0][0], "LOITER")] and len(rec.attitude) > 20  # 15 Hz at 5x for 1 s
        rows = (tmp_path / "rec" / "idle.csv").read_text().splitlines()
        assert rows[0].startswith("t_s,mode,armed") and len(rows) > 3
        # a recording ended by Ctrl-C: exit 0, and the log is complete up to then
        rec2 = gcs_start("record", tmp_path / "rec2", "--name", "cut", "--connect", url)
        rec2.wait_for("Ctrl-C to stop")
        time.sleep(1.0)
        rec2.popen.send_signal(signal.SIGINT)
        rec2.finish(20)
        rec2.check_clean()
        assert rec2.rc == 0, rec2.stderr
        assert len(analysis.read_tlog(tmp_path / "rec2" / "cut.tlog").attitude) > 20
        # the live view, as on a terminal (rich draws it; FORCE_COLOR makes it think so)
        live = subprocess.run([sys.executable, "-m", "groundstation.cli", "monitor", "--duration", "2", "--connect",
                               url], capture_output=True, text=True, timeout=60,
                              env={**os.environ, "FORCE_COLOR": "1", "COLUMNS": "120"})
        assert live.returncode == 0 and "Traceback" not in live.stderr, live.stderr
        assert "quadgcs monitor" in live.stdout and "message rates" in live.stdout and "\x1b[" in live.stdout
        # not on a terminal: a line per second, and the link's changes said as they happen
        mon = gcs_start("monitor", "--duration", "30", "--connect", url)
        mon.wait_for("link up")
        mon.wait_for("| mode LOITER")
        stop(first)
        mon.wait_for("LINK LOST", timeout=10)
        mon.wait_for("link LOST")  # the snapshots say so too
        second = serve(port)
        mon.wait_for("link BACK", timeout=10)
        mon.wait_for("link OK", timeout=5)  # and the snapshots go on
        mon.popen.send_signal(signal.SIGINT)  # Ctrl-C ends the monitor cleanly
        mon.finish(10)
        mon.check_clean()
        assert mon.rc == 0
        lines = mon.out
        lost = next(i for i, line in enumerate(lines) if "LINK LOST" in line)
        back = next(i for i, line in enumerate(lines) if "link BACK" in line)
        assert lost < back
    finally:
        stop(first)
        if second is not None:
            stop(second)


# ------------------------------------------------------------------------------ parameters


def test_params_get_set_save_load(tmp_path):
    saved = tmp_path / "vehicle.params"
    with vehicle() as (url, _):
        r = gcs("params", "get", "MPC_XY_CRUISE", "--connect", url)
        assert r.rc == 0 and r.stdout.strip() == "5", (r.stdout, r.stderr)
        r = gcs("params", "set", "MPC_XY_CRUISE", "3", "--connect", url)
        assert r.rc == 0 and "MPC_XY_CRUISE: 5 -> 3" in r.stdout, r.stderr
        r = gcs("params", "set", "MPC_XY_CRUISE", "-5", "--connect", url)
        assert r.rc == 1 and "outside its range" in r.stderr, r.stderr
        # load: one refused (out of range, with the vehicle's reason), one taken
        change = tmp_path / "change.params"
        change.write_text("# Vehicle-Id Component-Id Name Value Type\n1\t1\tMPC_XY_CRUISE\t99\t9\n"
                          "1\t1\tMPC_XY_ERR_MAX\t1.5\t9\n")
        r = gcs("params", "load", change, "--connect", url)
        assert r.rc == 1, r.stderr
        assert "line 2" in r.stderr and "MPC_XY_CRUISE" in r.stderr and "outside its range" in r.stderr
        assert "1 set, 0 already so, 1 refused" in r.stdout
        r = gcs("params", "save", saved, "--connect", url)
        assert r.rc == 0 and str(saved) in r.stdout, r.stderr
    text = saved.read_text()
    assert text.startswith("# Onboard parameters for Vehicle 1\n")
    assert "# Vehicle-Id Component-Id Name Value Type\n" in text
    assert "1\t1\tMPC_XY_CRUISE\t3\t9\n" in text and "1\t1\tMPC_XY_ERR_MAX\t1.5\t9\n" in text
    assert "1\t1\tCF_ENABLE\t1\t6\n" in text  # an integer parameter: type INT32
    # the saved file, as QGroundControl writes it, is what quadfcu serve --params reads
    with vehicle("--params", saved) as (url, _):
        r = gcs("params", "list", "--filter", "mpc_xy_", "--connect", url)
        assert r.rc == 0, r.stderr
        listed = dict(line.split() for line in r.stdout.splitlines())
        assert (listed["MPC_XY_CRUISE"], listed["MPC_XY_ERR_MAX"]) == ("3", "1.5")
        assert listed and all(name.startswith("MPC_XY_") for name in listed)  # the filter
        r = gcs("params", "load", saved, "--connect", url)
        assert r.rc == 0 and "0 set" in r.stdout and "0 refused" in r.stdout, r.stderr


# ------------------------------------------------------------------------------ flying


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """A 6 s waypoint file flown over MAVLink (about 1.2 s of wall time at 5x)."""
    d = tmp_path_factory.mktemp("fly")
    (d / "hop.csv").write_text(HOP_CSV)
    with vehicle() as (url, _):
        r = gcs("fly", d / "hop.csv", "--no-shaping", "--out", d / "out", "--json", d / "hop.json", "--connect", url)
    return d, r


def test_fly_a_waypoint_file_prints_the_ise_and_writes_the_logs(flown):
    d, r = flown
    assert r.rc == 0, r.stderr
    out = r.stdout
    assert "ISE - hop" in out and "ours hop" in out and "psi" in out and "IAE x/y/z [m s]" in out
    rate = re.search(r"the vehicle's clock runs at (\S+)x real time", out)
    assert rate is not None
    # the rate it paced by is the one the vehicle ran at, as its tlog shows (the vehicle's boot
    # time against the ground's reception time, measured in the same run: a loaded machine slows both)
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(d / "out" / "hop.tlog"))
    stamps = []
    while (msg := log.recv_match(type="ATTITUDE")) is not None:
        stamps.append((msg._timestamp, msg.time_boot_ms / 1000.0))
    log.close()
    (wall0, boot0), (wall1, boot1) = stamps[0], stamps[-1]
    assert float(rate.group(1)) == pytest.approx((boot1 - boot0) / (wall1 - wall0), rel=0.1)
    assert "t =   6.0 / 6.0 s" in out
    tlog = d / "out" / "hop.tlog"
    assert str(tlog) in out and tlog.stat().st_size > 10_000 and (d / "out" / "hop.csv").is_file()
    summary = json.loads((d / "hop.json").read_text())
    assert summary["scenario"] == "hop" and summary["duration_s"] == 6.0 and summary["setpoint_rate_hz"] == 50.0
    assert summary["paper_table3"] is None and summary["params_changed"] == {"SHP_ENABLE": 0}
    case = summary["cases"][0]
    assert case["uncertainty"] == 0.0 and set(case["ise"]) == {"x", "y", "z", "psi"}
    # streamed in the vehicle's time, the 6 s hop is flown closely (by the wall clock it
    # would be stretched 5x against its own velocity feed-forward: ISE x of order 100)
    assert max(case["ise"].values()) < 0.2, case["ise"]
    assert abs(case["duration_s"] - 6.0) < 0.01
    stamps = analysis.read_tlog(tlog).setpoints[:, 0]  # the vehicle's time of each setpoint sent
    assert stamps[-1] - stamps[0] == pytest.approx(6.0, abs=0.5)


def test_report_and_plot_of_the_recorded_log(flown, tmp_path):
    d, r = flown
    assert r.rc == 0, r.stderr
    tlog = d / "out" / "hop.tlog"
    report = gcs_start("report", tlog, "--json", tmp_path / "report.json")
    plot = gcs_start("plot", tlog, "--out", tmp_path / "plots")
    for proc in (report, plot):
        proc.finish(60)
        proc.check_clean()
    assert report.rc == 0, report.stderr
    assert "ISE - hop.tlog" in report.stdout and "max tilt [deg]" in report.stdout
    assert "modes: LOITER -> OFFBOARD -> LOITER" in report.stdout
    ise = json.loads((tmp_path / "report.json").read_text())["cases"][0]["ise"]
    flown_ise = json.loads((d / "hop.json").read_text())["cases"][0]["ise"]
    assert set(ise) == {"x", "y", "z", "psi"} and max(ise.values()) < 0.2
    assert ise["z"] == pytest.approx(flown_ise["z"], abs=0.05)
    assert plot.rc == 0, plot.stderr
    pngs = sorted(p.name for p in (tmp_path / "plots").glob("*.png"))
    assert "hop_position.png" in pngs and "hop_attitude.png" in pngs, pngs
    assert all((tmp_path / "plots" / name).stat().st_size > 5_000 for name in pngs)


def _fly_long(tmp_path: Path, url: str) -> tuple[Proc, Path]:
    (tmp_path / "long.csv").write_text(LONG_CSV)
    proc = gcs_start("fly", tmp_path / "long.csv", "--out", tmp_path / "out", "--connect", url)
    # At least a second into the flight: the progress lines come once a second of flight time, at
    # whatever setpoint first passes the second (t = 1.4 when the ground process was held up).
    end = time.monotonic() + 20.0
    while True:
        line = proc.wait_for(" / 30.0 s", timeout=max(end - time.monotonic(), 0.1))
        progress = re.search(r"t = +([0-9.]+) / 30\.0 s", line)
        if progress is not None and float(progress.group(1)) >= 1.0:
            return proc, tmp_path / "out" / "long.tlog"


def test_fly_link_lost_stops_streaming_and_exits_3(tmp_path):
    with vehicle() as (url, emulator):
        proc, tlog = _fly_long(tmp_path, url)
        emulator.kill()  # the vehicle goes silent mid-flight
        proc.finish(20)
    proc.check_clean()
    assert proc.rc == 3, (proc.stdout, proc.stderr)
    assert "link lost" in proc.stderr and "stopped streaming" in proc.stderr and "failsafe hold" in proc.stderr
    assert str(tlog) in proc.stderr
    assert "ISE" not in proc.stdout
    rec = analysis.read_tlog(tlog)
    assert len(rec.setpoints) > 20 and len(rec.position) > 20
    assert rec.modes[-1][1] == "OFFBOARD"  # nothing after the link went


def test_fly_ctrl_c_holds_and_leaves_a_complete_log(tmp_path):
    with vehicle() as (url, _):
        proc, tlog = _fly_long(tmp_path, url)
        proc.popen.send_signal(signal.SIGINT)
        proc.finish(20)
    proc.check_clean()
    assert proc.rc == 130, (proc.stdout, proc.stderr)
    assert "interrupted" in proc.stderr and "asked to hold" in proc.stderr and str(tlog) in proc.stderr
    rec = analysis.read_tlog(tlog)  # the log is complete: every record whole
    assert len(rec.setpoints) > 20
    assert rec.modes[-1][1] == "LOITER"  # the hold was asked for, and the vehicle's answer is in the log
    assert rec.setpoints[-1, 0] < rec.modes[-1][0] + 0.5  # no setpoint after the hold
