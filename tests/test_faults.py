"""Faults: fuzzed packets against a flying vehicle, ``kill -9`` of a logging vehicle, and a
vehicle restarted under a connected ground station (docs/performance.md, "Under load and
faults"; the flood is in tests/test_flood.py)."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time

import pytest
from pymavlink import mavutil

from fcu.mavlink import flightlog
from groundstation.client import Client, Setpoint
from tests.faults import ROOT, Fuzzer, FuzzRig
from tests.lockstep import M
from tests.mavclient import free_udp_port, stop


def _fuzz(key: bytes | None, packets: int, seed: int):
    rig = FuzzRig(key=key)
    try:
        rig.take_off()
        assert rig.vehicle.armed and not rig.vehicle.on_ground
        fuzzer = Fuzzer(seed, key=key)
        rig.feed(fuzzer.packet()[1] for _ in range(packets))
        errors = rig.errors
        assert not errors, errors[0].traceback + "\n" + "\n".join(d.hex() for d in errors[0].datagrams)
        assert rig.nonfinite_steps == 0 and rig.finite()  # no NaN or infinity into or out of the mixer
        assert rig.airborne_ticks > 0.3 * rig.ticks  # it was fuzzed in flight
        stats = rig.rig.link.stats
        # every datagram was looked at: some taken, the rest refused and counted
        assert stats.received > 0 and stats.bad > 0 and stats.unknown > 0
        # still answering: a command gets its ACK, heartbeats come
        rig.rig.gcs.take("HEARTBEAT")
        ack = rig.rig.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        rig.rig.step(2.0)
        assert len(rig.rig.gcs.take("HEARTBEAT")) >= 2
        return fuzzer, stats
    finally:
        rig.close()


def test_fuzzed_packets_do_not_crash_a_flying_vehicle_nor_reach_its_mixer_as_nan():
    fuzzer, stats = _fuzz(None, 5000, seed=5)  # (seed 5 met the absurd home altitude, now denied)
    assert set(fuzzer.counts) >= {"mutated", "random_payload", "bad_crc", "truncated", "random_bytes", "several"}
    assert stats.dropped_foreign > 0


def test_fuzz_on_a_signing_link_with_bad_signatures():
    fuzzer, stats = _fuzz(bytes(range(32)), 3000, seed=2)
    assert fuzzer.counts["bad_signature"] > 100 and fuzzer.counts["signed"] > 100
    assert stats.bad > fuzzer.counts["bad_signature"]  # those, and every unsigned packet


def test_a_home_altitude_beyond_what_home_position_carries_is_refused_not_a_crash():
    from tests.mavclient import served

    with served() as (gcs, proc):
        ack = gcs.command(M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 47.3977, 8.5456, 3e6)
        assert proc.poll() is None and gcs.heartbeat(3) is not None
        assert ack is not None and ack.result == M.MAV_RESULT_DENIED


def _serve(port: int, *args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "fcu.cli", "serve", "--no-default-links", "--link", f"udpout:127.0.0.1:{port}",
         "--speed", "1", *args],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _newest_boot_ms(tlog) -> int:
    """The newest time_boot_ms the vehicle (system 1) sent in a tlog's records."""
    codec = M.MAVLink(None)
    codec.robust_parsing = True
    newest = -1
    for _, packet in flightlog.read_tlog(tlog).records:
        for msg in codec.parse_buffer(packet) or []:
            if msg.get_srcSystem() == 1 and hasattr(msg, "time_boot_ms"):
                newest = max(newest, msg.time_boot_ms)
    return newest


def _report(tlog) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "groundstation.cli", "report", str(tlog)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


def test_kill_9_mid_flight_loses_at_most_the_last_second_and_the_logs_still_read(tmp_path):
    port = free_udp_port()
    client = Client(f"udpin:127.0.0.1:{port}")
    proc = _serve(port, "--log", str(tmp_path / "logs"))
    try:
        client.wait_heartbeat(60)
        client.set_message_rate("LOCAL_POSITION_NED", 20)
        client.takeoff(2.0)
        client.arm()
        client.advance_until(lambda: client.telemetry.position is not None
                             and client.telemetry.position.altitude_m > 1.5, 20, "the climb")
        client.start_offboard(lambda t: Setpoint(0.5 * min(t, 3.0), 0.0, -2.0), 50)
        client.advance(2.5)  # flying north
        seen_ms = max(client.latest[k].time_boot_ms for k in ("ATTITUDE", "LOCAL_POSITION_NED", "SYSTEM_TIME"))
        t_kill = time.time()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        assert proc.returncode == -signal.SIGKILL
    finally:
        client.close()
        if proc.poll() is None:
            stop(proc)
    (tlog,) = (tmp_path / "logs").glob("*.tlog")
    (csv,) = (tmp_path / "logs").glob("*.csv")
    # at most the last second is lost: what the vehicle had sent is in the tlog, its state in the CSV
    log = flightlog.read_tlog(tlog)
    assert _newest_boot_ms(tlog) >= seen_ms - 1000
    assert log.records[-1][0] >= t_kill - 1.0
    state = flightlog.read_state_csv(csv)
    assert state.rows[-1][0] >= seen_ms / 1000.0 - 1.0  # t_s
    assert state.rows[-1][-1] >= t_kill - 1.0  # wall_time_s
    assert state.rows[-1][state.columns.index("armed")] == 1.0 and state.rows[-1][3] > 1.0  # flying when killed
    # pymavlink reads it to the end, and so does quadgcs report
    conn = mavutil.mavlink_connection(str(tlog))
    kinds = set()
    while (msg := conn.recv_match()) is not None:
        kinds.add(msg.get_type())
    conn.close()
    assert {"HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED", "SET_POSITION_TARGET_LOCAL_NED"} <= kinds
    report = _report(tlog)
    assert report.returncode == 0 and "ISE" in report.stdout, report.stdout + report.stderr
    # a record torn in the middle (a kill inside a write) is left out by every reader
    torn = tmp_path / "torn.tlog"
    data = tlog.read_bytes()
    torn.write_bytes(data[: len(data) - len(log.records[-1][1]) // 2])
    assert flightlog.read_tlog(torn).records == log.records[:-1] and flightlog.read_tlog(torn).torn_bytes > 0
    conn = mavutil.mavlink_connection(str(torn))
    n = 0
    while conn.recv_match() is not None:
        n += 1
    conn.close()
    assert n >= len(log.records) - 2
    report = _report(torn)
    assert report.returncode == 0 and "ISE" in report.stdout, report.stdout + report.stderr
    torn_csv = tmp_path / "torn.csv"
    text = csv.read_text()
    torn_csv.write_text(text[: len(text) - 20])
    cut = flightlog.read_state_csv(torn_csv)
    assert cut.torn and cut.rows == state.rows[:-1]


def test_a_vehicle_restarted_under_the_client_is_a_new_boot_and_its_parameters_are_read_again(tmp_path):
    port = free_udp_port()
    (tmp_path / "a.params").write_text("MPC_XY_CRUISE 3.5\n")
    (tmp_path / "b.params").write_text("MPC_XY_CRUISE 4.5\n")
    client = Client(f"udpin:127.0.0.1:{port}")
    reboots: list[tuple[float, float]] = []
    client.on_reboot(lambda before, after: reboots.append((before, after)))
    first = _serve(port, "--params", str(tmp_path / "a.params"))
    second = None
    try:
        client.wait_heartbeat(60)
        assert client.get_param("MPC_XY_CRUISE") == pytest.approx(3.5)
        client.advance_until(lambda: _boot_ms(client) > 1500, 20, "1.5 s since boot")
        assert client.reboots == 0 and not client.params_refreshing  # a running vehicle is not seen rebooting
        stop(first)
        second = _serve(port, "--params", str(tmp_path / "b.params"))  # the same port
        client.advance_until(lambda: client.reboots == 1, 60, "the reboot seen")
        before, after = reboots[0]
        assert before > 1.5 and after < before
        assert any("vehicle rebooted" in t for t in client.recent_texts(0.0))
        client.advance_until(lambda: not client.params_refreshing, 30, "the parameters read again")
        cached = client.cached_params()
        assert cached["MPC_XY_CRUISE"] == pytest.approx(4.5)  # the new boot's value, not the old one
        assert set(cached) == set(client.params())  # the whole list
        assert client.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == M.MAV_RESULT_ACCEPTED
        assert client.reboots == 1
    finally:
        client.close()
        for proc in (first, second):
            if proc is not None:
                stop(proc)


def test_time_since_boot_stepping_back_a_little_is_not_a_reboot():
    """Datagrams reordered by a network step back by milliseconds; a reboot steps back by more
    than REBOOT_BACKSTEP_S (lock-step client, the vehicle's SYSTEM_TIME forged)."""
    from groundstation.sitl import Sitl

    with Sitl() as sitl:
        client = sitl.client
        client.advance(2.0)
        codec = M.MAVLink(None, srcSystem=1, srcComponent=1)

        def system_time(boot_ms: int):
            msg = codec.system_time_encode(0, boot_ms)
            msg.pack(codec)
            client._handle(msg)

        now_ms = _boot_ms(client)
        system_time(now_ms - 100)
        system_time(now_ms + 5)
        assert client.reboots == 0 and not client.params_refreshing
        system_time(50)  # a new boot
        assert client.reboots == 1 and client.params_refreshing
        client.advance_until(lambda: not client.params_refreshing, 5, "the parameters read again")
        assert len(client.cached_params()) > 100


def _boot_ms(client: Client) -> int:
    """The newest time since boot the client has seen."""
    return max((getattr(m, "time_boot_ms", -1) for m in list(client.latest.values())), default=-1)


def test_the_fuzzer_builds_what_pymavlink_accepts():
    """Its well-formed kinds decode with pymavlink (framing, CRC extra, signature), its broken
    ones do not."""
    key = bytes(range(32))
    fuzzer = Fuzzer(4, key=key)
    ok: dict[str, int] = {}
    for kind in ("mutated", "random_payload", "signed", "bad_crc", "truncated", "bad_signature"):
        for _ in range(60):
            data = fuzzer._make(kind)
            codec = M.MAVLink(None)
            codec.robust_parsing = True
            codec.signing.secret_key = key
            if kind not in ("signed", "bad_signature"):  # (the callback lets bad signatures through too)
                codec.signing.allow_unsigned_callback = lambda *_: True
            msgs = [m for m in (codec.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
            ok[kind] = ok.get(kind, 0) + (len(msgs) == 1)
    assert ok["mutated"] == ok["random_payload"] == ok["signed"] == 60, ok
    assert ok["bad_crc"] == ok["truncated"] == ok["bad_signature"] == 0, ok


def test_read_state_csv_refuses_what_is_not_a_state_log(tmp_path):
    bad = tmp_path / "x.csv"
    bad.write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="not a state log"):
        flightlog.read_state_csv(bad)
    good = tmp_path / "y.csv"
    good.write_text(flightlog.HEADER + "\n" + ",".join(["1"] * 5) + "\n" + ",".join(["1"] * len(flightlog.COLUMNS))
                    + "\n")
    with pytest.raises(ValueError, match="line 2"):
        flightlog.read_state_csv(good)


def test_a_sped_up_vehicle_that_stalls_a_moment_is_not_a_lost_link():
    """A vehicle at 4x real time heard by a client whose clock runs at the vehicle's rate (as
    ``quadgcs fly`` has it): stopped for 1.2 s of wall time (4.8 s of the client's clock), its
    own clock stopped too, it is not lost; stopped for 4 s (past LINK_TIMEOUT_S of the wall
    clock as well), it is, and comes back."""
    from groundstation.cli import VehicleRateClock

    port = free_udp_port()
    clock = VehicleRateClock()
    client = Client(f"udpin:127.0.0.1:{port}", clock=clock)
    client.subscribe(None, clock.observe)
    changes: list[bool] = []
    client.on_link_change(changes.append)
    vehicle = _serve(port, "--speed", "4")
    try:
        client.wait_heartbeat(60)
        deadline = time.monotonic() + 10.0
        while not clock.measured and time.monotonic() < deadline:
            time.sleep(0.05)
        assert clock.measured and clock.rate == pytest.approx(4.0, rel=0.05)
        changes.clear()
        vehicle.send_signal(signal.SIGSTOP)
        time.sleep(1.2)
        vehicle.send_signal(signal.SIGCONT)
        time.sleep(1.0)
        assert changes == [] and client.link_ok  # a stall, not a loss
        vehicle.send_signal(signal.SIGSTOP)
        time.sleep(4.0)
        assert changes == [False] and not client.link_ok
        vehicle.send_signal(signal.SIGCONT)
        deadline = time.monotonic() + 5.0
        while not client.link_ok and time.monotonic() < deadline:
            time.sleep(0.05)
        assert changes == [False, True]
    finally:
        vehicle.send_signal(signal.SIGCONT)
        client.close()
        stop(vehicle)


def test_setpoint_masks_from_the_wire_do_not_grow_the_vehicles_memory():
    """Every SET_POSITION_TARGET's type_mask picks the fields checked for NaN (one getter per
    mask, kept): all 65,536 masks keep at most one getter per combination of the 11 bits that
    choose fields, not one per mask."""
    from fcu.mavlink import server

    msg = M.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, 0, 1.0, 2.0, 3.0, 0.1, 0.2, 0.3,
                                                          0.0, 0.0, 0.0, 0.5, 0.0)
    for mask in range(1 << 16):
        assert server._used_fields_finite(msg, mask, server._LOCAL_FIELDS)
    relevant, getters = server._USED_GETTERS[id(server._LOCAL_FIELDS)]
    assert bin(relevant).count("1") == 11 and len(getters) <= 1 << 11
    msg.vx = math.nan
    assert not server._used_fields_finite(msg, 0, server._LOCAL_FIELDS)  # velocity used: refused
    assert server._used_fields_finite(msg, 0b111000, server._LOCAL_FIELDS)  # velocity ignored
