"""A sender faster than the vehicle: bounded reads, the kernel's drops counted and reported,
the control loop on time (docs/performance.md, "Under load and faults")."""

from __future__ import annotations

import json
import math
import re
import socket
import subprocess
import sys
import tempfile
import time

from fcu.mavlink import links
from fcu.mavlink.links import UdpOutLink
from fcu.mavlink.server import MavlinkServer
from fcu.vehicle.simvehicle import SimVehicle
from tests.faults import ROOT, flood_command, flood_pool
from tests.lockstep import Gcs, M, Rig
from tests.mavclient import Client, free_udp_port, stop


def _heartbeat(rig: Rig) -> bytes:
    return rig.gcs.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(rig.gcs.mav)


def _send(sock: socket.socket, data: bytes, addr, count: int) -> int:
    sent = 0
    for _ in range(count):
        try:
            sock.sendto(data, addr)
            sent += 1
        except BlockingIOError:
            pass
    return sent


def test_a_receive_reads_at_most_the_read_budget_and_the_rest_waits_for_the_next():
    rig = Rig()
    rig.link.read_budget = links.READ_BUDGET  # a link's own (the lock-step rig lifts it)
    try:
        addr = ("127.0.0.1", rig.link.local_port)
        before = rig.link.stats.received
        sent = _send(rig.gcs.sock, _heartbeat(rig), addr, 3 * links.READ_BUDGET + 5)
        counts = [len(rig.link.receive()) for _ in range(5)]
        assert counts == [links.READ_BUDGET] * 3 + [sent - 3 * links.READ_BUDGET, 0]
        assert rig.link.stats.received - before == sent and rig.link.stats.overflow == 0
    finally:
        rig.close()


def test_what_the_kernel_drops_is_counted_exactly_and_told_once_then_at_close(capsys):
    """Two bursts far bigger than a receive buffer: every datagram is either received or in
    the overflow count; one STATUSTEXT warning (rate-limited), a stderr line for it and the
    total at close."""
    rig = Rig()
    try:
        addr = ("127.0.0.1", rig.link.local_port)
        hb = _heartbeat(rig)
        stats = rig.link.stats
        base = stats.received
        sent = _send(rig.gcs.sock, hb, addr, 5000)
        rig.step(0.5)  # 51 polls read the few hundred the buffer held
        sent += _send(rig.gcs.sock, hb, addr, 1)  # carries the drop count of the end of the burst
        rig.step(0.05)
        assert stats.overflow > 3000
        assert stats.received - base + stats.overflow == sent
        warnings = [t for t in rig.gcs.texts() if t.startswith("link overflow")]
        assert warnings and len(warnings) == 1
        told = int(re.search(r"overflow: (\d+) datagrams dropped", warnings[0]).group(1))
        assert 0 < told <= stats.overflow
        first = stats.overflow
        sent += _send(rig.gcs.sock, hb, addr, 5000)
        rig.step(0.5)
        sent += _send(rig.gcs.sock, hb, addr, 1)
        rig.step(0.05)
        assert stats.overflow > first and stats.received - base + stats.overflow == sent
        assert not [t for t in rig.gcs.texts() if t.startswith("link overflow")]  # within 10 s: not again
    finally:
        rig.close()
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if "datagrams dropped unread" in ln]
    assert len(lines) == 2  # the first report, and the total at close
    assert f"{stats.overflow} datagrams dropped unread" in lines[-1]
    assert f"{stats.overflow} dropped on overflow" in lines[-1]  # the link's counters with it


def test_the_overflow_warning_goes_to_every_link_of_the_vehicle():
    """A STATUSTEXT goes to every ground station (as PX4's do): the operator on the other link
    learns that one link is flooded."""
    flooded, other = Gcs(), Gcs()
    links_ = [UdpOutLink("127.0.0.1", g.port, 1, 1) for g in (flooded, other)]
    server = MavlinkServer(SimVehicle(), [(link, {"HEARTBEAT": 1.0}) for link in links_], system_id=1)
    try:
        server.step(0.05)
        flooded.pump()
        other.pump()
        addr = ("127.0.0.1", links_[0].local_port)
        sent = _send(flooded.sock, flooded.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                                                0).pack(flooded.mav), addr, 5000)
        for _ in range(20):
            server.step(0.05)
            flooded.pump()
            other.pump()
        _send(flooded.sock, flooded.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                                         0).pack(flooded.mav), addr, 1)
        server.step(0.05)
        assert sent > 0 and links_[0].stats.overflow > 0 and links_[1].stats.overflow == 0
        for gcs in (flooded, other):
            gcs.pump()
            assert [t for t in gcs.texts() if t.startswith("link overflow")], "no overflow warning"
    finally:
        server.close()
        flooded.close()
        other.close()


def test_a_flood_from_another_process_leaves_the_flying_vehicle_on_time_and_is_told():
    """``quadfcu serve --speed 1``, flying, flooded on a second link by another process with
    10,000 datagrams a second (valid commands, valid setpoints, garbage) after a burst of
    20,000: the simulated clock keeps up with the wall clock, the ground station's streams
    keep coming, memory does not grow, the overflow is counted and told to the sender, and
    the vehicle still answers and flies afterwards. (Reading every datagram there is, the
    clock fell to 18 % of the wall clock's pace: benchmarks/flood.py --read-budget 100000.)"""
    gcs_port, flood_port = free_udp_port(), free_udp_port()
    gcs = Client(gcs_port)
    log = tempfile.TemporaryFile(mode="w+")
    proc = subprocess.Popen(
        [sys.executable, "-m", "fcu.cli", "serve", "--no-default-links", "--link", f"udpout:127.0.0.1:{gcs_port}",
         "--link", f"udpin:127.0.0.1:{flood_port}", "--speed", "1"],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=log, text=True)
    flooder = None
    try:
        assert gcs.heartbeat(60) is not None, "no heartbeat from quadfcu serve"
        gcs.gcs_heartbeat()
        gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
        ack = gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        assert gcs.recv("GLOBAL_POSITION_INT", 20, lambda m: m.relative_alt > 500) is not None  # flying
        rss_before = _rss_kib(proc.pid)
        flooder = subprocess.Popen(flood_command("127.0.0.1", flood_port, 10_000, 5.0, burst_first=20_000),
                                   cwd=ROOT, stdout=subprocess.PIPE, text=True)
        first = gcs.recv("SYSTEM_TIME", 5)
        t_first = t_last = time.monotonic()
        attitudes = 0
        last = first
        while time.monotonic() - t_first < 4.0:
            msg = gcs.recv(["ATTITUDE", "SYSTEM_TIME"], 2)
            assert msg is not None, "telemetry stopped under the flood"
            if msg.get_type() == "ATTITUDE":
                attitudes += 1
            else:
                last, t_last = msg, time.monotonic()
        out, _ = flooder.communicate(timeout=60)
        flood = json.loads(out.strip().splitlines()[-1])
        rss_after = _rss_kib(proc.pid)
        # the simulated clock kept the wall clock's pace (generous: 80 %)
        pace = (last.time_boot_ms - first.time_boot_ms) / 1000.0 / (t_last - t_first) if last is not first else 0.0
        assert pace > 0.8, f"the simulated clock ran at {pace:.0%} of the wall clock's pace"
        assert attitudes > 0.8 * 15 * 4.0  # ATTITUDE at 15 Hz on the ground station's link
        assert rss_after - rss_before < 20 * 1024  # KiB: nothing queued up
        # the sender was told, with a count
        told = [int(n) for t in flood["overflow"] for n in re.findall(r"overflow: (\d+) datagrams", t)]
        assert told and told[0] > 0, flood
        assert flood["replies"].get("COMMAND_ACK", 0) > 0  # and yet served what it read
        # still answering, still flying
        ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        hb = gcs.recv("HEARTBEAT", 3, lambda m: m.get_srcSystem() == 1)
        assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        assert proc.poll() is None
    finally:
        if flooder is not None and flooder.poll() is None:
            flooder.kill()
            flooder.wait()
        stop(proc)
        gcs.close()
    log.seek(0)
    err = log.read()
    assert "Traceback" not in err
    assert re.search(r"udpin:127\.0\.0\.1:\d+: \d+ datagrams dropped unread", err), err[-2000:]


def test_the_flood_mix_is_what_it_says():
    """A third each: valid COMMAND_LONGs, valid setpoints, garbage (checked with pymavlink)."""
    kinds: dict[str, int] = {}
    pool = flood_pool(3, size=900)
    for data in pool:
        codec = M.MAVLink(None)  # each datagram from a clean parser
        codec.robust_parsing = True
        msgs = [m for m in (codec.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
        kind = msgs[0].get_type() if len(msgs) == 1 and len(msgs[0].get_msgbuf()) == len(data) else "garbage"
        kinds[kind] = kinds.get(kind, 0) + 1
    assert set(kinds) == {"COMMAND_LONG", "SET_POSITION_TARGET_LOCAL_NED", "garbage"}
    assert all(250 < n < 350 for n in kinds.values()), kinds


def _rss_kib(pid: int) -> int:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise AssertionError("no VmRSS")
