"""``--log DIR``: the .tlog read back as mavlogdump reads it, the state CSV, and a SIGKILLed logger
that still leaves data up to its last second on disk."""

from __future__ import annotations

import csv
import math
import select
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import types

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M

from fcu.mavlink import flightlog, signing
from fcu.mavlink.flightlog import COLUMNS, FlightLog, attach
from fcu.mavlink.links import UdpInLink, UdpOutLink
from sim.errors import ConfigError


def receive_until(link, n: int, timeout_s: float = 2.0) -> list[M.MAVLink_message]:
    got: list[M.MAVLink_message] = []
    end = time.monotonic() + timeout_s
    while len(got) < n and time.monotonic() < end:
        select.select([link.fileno()], [], [], 0.05)
        got += link.receive()
    assert len(got) == n, f"expected {n} messages, got {[m.get_type() for m in got]}"
    return got


def fields(msg) -> dict:
    d = msg.to_dict()
    d.pop("mavpackettype")
    return d


def read_tlog(path) -> list[M.MAVLink_message]:
    """Every message of a tlog, the way mavlogdump.py reads it."""
    mlog = mavutil.mavlink_connection(str(path))
    out = []
    while True:
        m = mlog.recv_match()
        if m is None:
            break
        out.append(m)
    mlog.close()
    return out


@pytest.fixture(scope="module")
def traffic(tmp_path_factory):
    """A vehicle's udpout link to a ground station's udpin link, logged; returns the log and the
    (direction, type, fields) expected in the tlog, in order, taken from the decoded copies."""
    gcs = UdpInLink("127.0.0.1", 0, 255, 190)
    vehicle = UdpOutLink("127.0.0.1", gcs.local_port, 1, 1)
    log = FlightLog(tmp_path_factory.mktemp("log"))
    attach(vehicle, log)
    expected = []
    t0 = time.time()

    def out(msg):
        vehicle.send(msg)
        (copy,) = receive_until(gcs, 1)
        expected.append(("out", copy.get_type(), fields(copy)))

    def inc(msg):
        gcs.send(msg)
        (copy,) = receive_until(vehicle, 1)
        expected.append(("in", copy.get_type(), fields(copy)))

    try:
        out(M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, M.MAV_STATE_STANDBY, 3))
        inc(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
        inc(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
        out(M.MAVLink_command_ack_message(M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_RESULT_ACCEPTED, 0, 0, 255, 190))
        out(M.MAVLink_statustext_message(M.MAV_SEVERITY_INFO, b"logged hello", 0, 0))
        out(M.MAVLink_attitude_message(1234, 0.125, -0.25, 1.5, 0.01, 0.02, 0.03))
        inc(M.MAVLink_param_set_message(1, 1, b"MPC_XY_CRUISE", 7.5, M.MAV_PARAM_TYPE_REAL32))
        out(M.MAVLink_param_value_message(b"MPC_XY_CRUISE", 7.5, M.MAV_PARAM_TYPE_REAL32, 100, 42))
    finally:
        log.close()
        gcs.close()
        vehicle.close()
    return types.SimpleNamespace(log=log, expected=expected, t0=t0, t1=time.time())


def test_tlog_reads_back_with_mavutil_same_messages_in_order(traffic):
    msgs = read_tlog(traffic.log.tlog_path)
    assert [(m.get_type(), fields(m)) for m in msgs] == [(kind, f) for _, kind, f in traffic.expected]
    assert traffic.log.packets_out == 5 and traffic.log.packets_in == 3
    stamps = [m._timestamp for m in msgs]
    assert stamps == sorted(stamps)
    assert traffic.t0 - 0.01 <= stamps[0] and stamps[-1] <= traffic.t1 + 0.01
    assert [m.get_srcSystem() for m in msgs] == [1 if d == "out" else 255 for d, _, _ in traffic.expected]


def test_tlog_layout_is_timestamp_then_packet(traffic):
    data = traffic.log.tlog_path.read_bytes()
    usec = int.from_bytes(data[:8], "big")
    assert abs(usec / 1e6 - traffic.t0) < 5.0
    assert data[8] == M.PROTOCOL_MARKER_V2
    length = data[9]
    second = 8 + 10 + length + 2  # unsigned MAVLink 2: header 10, CRC 2
    assert abs(int.from_bytes(data[second : second + 8], "big") / 1e6 - traffic.t0) < 5.0
    assert data[second + 8] == M.PROTOCOL_MARKER_V2


def test_mavlogdump_prints_the_messages(traffic):
    script = shutil.which("mavlogdump.py")
    if script is None:
        pytest.skip("mavlogdump.py is not installed")
    proc = subprocess.run([sys.executable, script, str(traffic.log.tlog_path)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    lines = [ln for ln in proc.stdout.splitlines() if "{" in ln]
    kinds = [ln.split("{")[0].split()[-1] for ln in lines]
    assert kinds == [kind for _, kind, _ in traffic.expected]
    text = proc.stdout
    assert "logged hello" in text and "MPC_XY_CRUISE" in text
    assert "param_value : 7.5" in text and "rollspeed : 0.0" in text and "roll : 0.125" in text


def test_signed_traffic_logs_with_its_signatures_and_reads_back(tmp_path):
    key = signing.load_key("log me")
    gcs = UdpInLink("127.0.0.1", 0, 255, 190)
    vehicle = UdpOutLink("127.0.0.1", gcs.local_port, 1, 1)
    signing.enable(vehicle, key, 0)
    with FlightLog(tmp_path) as log:
        attach(vehicle, log)
        msg = M.MAVLink_statustext_message(M.MAV_SEVERITY_INFO, b"signed", 0, 0)
        vehicle.send(msg)
        gcs.close()
        vehicle.close()
    data = log.tlog_path.read_bytes()
    assert data[8 + 2] & M.MAVLINK_IFLAG_SIGNED
    assert data[8:] == bytes(msg.get_msgbuf())
    (back,) = read_tlog(log.tlog_path)
    assert back.get_type() == "STATUSTEXT" and back.text == "signed"


def test_attach_records_only_what_was_really_sent_and_detach_stops(tmp_path):
    link = UdpInLink("127.0.0.1", 0, 1, 1)  # no peer yet: sends go nowhere
    try:
        with FlightLog(tmp_path) as log:
            attach(link, log)
            with pytest.raises(ValueError, match="already attached"):
                attach(link, log)
            link.send(M.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3))
            assert log.packets_out == 0 and link.stats.sent == 0
            flightlog.detach(link)
            assert "send" not in vars(link) and "receive" not in vars(link)
        assert log.tlog_path.read_bytes() == b""
    finally:
        link.close()


def test_record_refuses_nonsense(tmp_path):
    with FlightLog(tmp_path) as log:
        with pytest.raises(ValueError, match="direction"):
            log.record("sideways", b"\xfd\x00", 1.0)
        with pytest.raises(ValueError, match="never packed"):
            log.record("out", M.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3), 1.0)
        with pytest.raises(ValueError, match="empty"):
            log.record("in", b"", 1.0)
        with pytest.raises(ValueError, match="t_wall"):
            log.record("in", b"\xfd", math.nan)
        log.record("in", b"\xfd\x01", 1.5)
    assert log.tlog_path.read_bytes() == (1_500_000).to_bytes(8, "big") + b"\xfd\x01"


def test_log_directory_problems_are_config_errors(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    with pytest.raises(ConfigError, match="not a directory"):
        FlightLog(blocker)
    with pytest.raises(ConfigError, match="cannot make the directory"):
        FlightLog(blocker / "sub")
    made = tmp_path / "new" / "deeper"
    same_second = 1_700_000_000.0
    with FlightLog(made, clock=lambda: same_second) as first, FlightLog(made, clock=lambda: same_second) as second:
        pass
    assert first.tlog_path.name == "flight-20231114-221320.tlog"
    assert second.tlog_path.name == "flight-20231114-221320-2.tlog"
    assert second.csv_path.name == "flight-20231114-221320-2.csv"


# -- the state CSV ----------------------------------------------------------------------------------
def test_csv_has_the_header_and_the_true_state_rows(tmp_path):
    from fcu.vehicle.simvehicle import SimVehicle

    v = SimVehicle()
    expected = []
    with FlightLog(tmp_path) as log:
        for step in range(3):
            if step == 1:
                assert v.commander.arm(False).accepted  # effective from the next advance
            v.advance(0.05)
            log.state(v, t_wall=1_700_000_000.25 + step)
            expected.append((v.t_s, *v.position_m, *v.velocity_m_s, *v.attitude_rad, *v.euler_rates_rad_s,
                             *v.rotor_speeds_rad_s, v.armed))
        assert log.rows == 3
    lines = log.csv_path.read_text().splitlines()
    assert lines[0] == ",".join(COLUMNS)
    assert lines[0].startswith("t_s,x_m,y_m,z_m,vx_m_per_s") and "w4_rad_per_s,armed" in lines[0]
    rows = list(csv.DictReader(lines))
    assert len(rows) == 3
    for row, values in zip(rows, expected):
        numbers = [float(row[c]) for c in COLUMNS[:17]]
        assert numbers == [float(x) for x in values[:17]]  # exact: repr round-trips
        assert row["armed"] == ("1" if values[17] else "0")
    assert [r["armed"] for r in rows] == ["0", "1", "1"]
    assert float(rows[0]["t_s"]) == pytest.approx(0.05) and float(rows[2]["t_s"]) == pytest.approx(0.15)
    assert float(rows[2]["wall_time_s"]) == 1_700_000_002.25
    assert float(rows[2]["w1_rad_per_s"]) > 0.0


# -- a killed logger ----------------------------------------------------------------------------------
KILLED_LOGGER = textwrap.dedent(
    """
    import sys, time, types
    from pymavlink.dialects.v20 import common as M
    from fcu.mavlink.flightlog import FlightLog

    class Sink:
        def write(self, data):
            pass

    log = FlightLog(sys.argv[1])
    codec = M.MAVLink(Sink(), 1, 1)
    t0 = time.monotonic()
    v = types.SimpleNamespace(position_m=(1.0, 2.0, 3.0), velocity_m_s=(0.0, 0.0, 0.0),
                              attitude_rad=(0.0, 0.0, 0.5), euler_rates_rad_s=(0.0, 0.0, 0.0),
                              rotor_speeds_rad_s=(400.0, 400.0, 400.0, 400.0), armed=True)
    n = 0
    while True:  # 10 Hz, told on stdout after each write
        v.t_s = time.monotonic() - t0
        log.state(v)
        msg = M.MAVLink_system_time_message(int(time.time() * 1e6), n)
        codec.send(msg)
        log.record("out", msg)
        n += 1
        print(n, flush=True)  # what is on disk now: n rows, n records
        time.sleep(0.1)
    """
)


def test_sigkilled_logger_leaves_everything_it_wrote_on_disk(tmp_path):
    """Killed after it said it had written 15 rows and records: all of them are on disk, whole
    (counted in the logger's own writes, not in wall-clock time, so a loaded machine cannot fail it)."""
    proc = subprocess.Popen([sys.executable, "-c", KILLED_LOGGER, str(tmp_path)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    written = 0
    try:
        end = time.monotonic() + 60.0
        while written < 15 and time.monotonic() < end:
            ready, _, _ = select.select([proc.stdout], [], [], 1.0)
            if ready:
                line = proc.stdout.readline()
                assert line, proc.stderr.read()
                written = int(line)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert written >= 15
    assert proc.returncode == -signal.SIGKILL
    (csv_path,) = tmp_path.glob("*.csv")
    (tlog_path,) = tmp_path.glob("*.tlog")
    lines = csv_path.read_text().splitlines()
    assert lines[0] == ",".join(COLUMNS)
    assert all(len(ln.split(",")) == len(COLUMNS) for ln in lines[1:])  # no torn rows
    assert len(lines) - 1 >= written
    msgs = read_tlog(tlog_path)
    assert [m.get_type() for m in msgs] == ["SYSTEM_TIME"] * len(msgs)
    assert [m.time_boot_ms for m in msgs] == list(range(len(msgs)))
    assert len(msgs) >= written
