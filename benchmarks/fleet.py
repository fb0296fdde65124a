"""A fleet in real time: ``quadfcu serve --count N`` measured from another process.

    python benchmarks/fleet.py [--counts 25,50,75,100] [--seconds 60] [--workers auto|N] [--json]

For each N, one ``quadfcu serve --count N`` (speed 1, every link at PX4's normal-link
stream rates: the ground link and each vehicle's own API link; its worker processes as
``--workers`` says) serves N vehicles; this
process is the ground side. It arms every vehicle in OFFBOARD and streams a 20 Hz
position setpoint to each (a hover 2 m over its spawn point), waits 5 s, then measures
over ``--seconds``:

* clock: each vehicle's simulated time (time_boot_ms of its ATTITUDE) against the wall
  clock; the worst vehicle's drift, target at most 0.5 %;
* streams: every stream of every vehicle on both links, its measured rate against its
  configured one; the worst, target within 5 %;
* setpoint-to-controller latency: from the moment a setpoint leaves this process to the
  tick at which the vehicle's controller began to fly it (POSITION_TARGET_LOCAL_NED's
  time in OFFBOARD, put on the wall clock by the time-stamped messages of the vehicles
  served by the same worker process, which share its clock); the 99th percentile over all
  vehicles, target at most 5 ms. A setpoint is matched to the tick that took it when sent
  at most 10 ms after the tick's estimated time (so an estimate up to 10 ms early does not
  match the setpoint before, 50 ms earlier; one that early counts as 0 ms).

The setpoints of the N vehicles are spread evenly over the 50 ms period, each on its own
phase. It prints a row per N and the largest N that held all three. The packets are parsed
only as far as their headers (and a few fields), so that this side keeps up.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import selectors
import socket
import struct
import subprocess
import sys
import time
from collections import defaultdict

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as M

from fcu import serve
from fcu.mavlink.telemetry import RATES_NORMAL, flavor_rates
from fcu.vehicle.modes import Flavor

MAGIC_V2 = 0xFD
HEARTBEAT, ATTITUDE, POSITION_TARGET = 0, 30, 85
#: messages whose first field is time_boot_ms, stamped when sent (ATTITUDE, ATTITUDE_QUATERNION,
#: LOCAL_POSITION_NED, GLOBAL_POSITION_INT): they tell when the simulation reached that time
CLOCKED = (30, 31, 32, 33)
PX4_OFFBOARD = 6 << 16  # custom mode of PX4 OFFBOARD: main mode 6 in bits 16-23
DRIFT_MAX = 0.005
RATE_TOLERANCE = 0.05
LATENCY_P99_MAX_S = 0.005
SETPOINT_HZ = 20.0
#: a setpoint is matched to the tick that took it if sent at most this long after the tick's estimated
#: wall time: the estimate's error, up to this, cannot then match the setpoint before (50 ms earlier)
RESOLUTION_S = 0.010
CLOCK_GAP_MS = 50  # a taken setpoint is timed by a message sent at most this much later (simulated ms)
SO_TIMESTAMP = getattr(socket, "SO_TIMESTAMP", 29)  # Linux: each datagram's arrival time


def _free_block(count: int, start: int) -> int:
    """The first port >= ``start`` with ``count`` free UDP ports from it on."""
    base = start
    while base + count < 65000:
        socks = []
        try:
            for i in range(count):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", base + i))
            return base
        except OSError:
            base += count
        finally:
            for s in socks:
                s.close()
    raise SystemExit(f"no {count} free UDP ports in a row")


def _instances_free(first: int, count: int) -> bool:
    for base in (18570, 14580):
        for i in range(count):
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                try:
                    s.bind(("0.0.0.0", base + first + i))
                except OSError:
                    return False
    return True


class Ground:
    """The ground side of one run: a socket for the ground links and one per API link."""

    def __init__(self, count: int) -> None:
        self.count = count
        self.gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.gcs.bind(("127.0.0.1", 0))
        self.api_base = _free_block(count, 30000)
        self.api = []
        for i in range(count):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", self.api_base + i))
            self.api.append(s)
        self.selector = selectors.DefaultSelector()
        for link, s in enumerate([self.gcs, *self.api]):
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
            s.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMP, 1)
            s.setblocking(False)
            self.selector.register(s, selectors.EVENT_READ, 0 if link == 0 else 1)
        self.peer: dict[int, tuple[str, int]] = {}  # system id -> its ground link's address
        self.codec = M.MAVLink(None, srcSystem=255, srcComponent=190)
        self.codec.robust_parsing = True
        self.measuring = False
        self.counts: dict[tuple[int, int, int], int] = defaultdict(int)  # (link, system, msgid) -> packets
        self.attitude: dict[int, list[tuple[float, int]]] = defaultdict(list)  # system -> (wall, boot ms)
        self.sent: dict[int, list[float]] = defaultdict(list)  # system -> unix times of its setpoints
        self.taken: list[tuple[int, int]] = []  # (system, boot ms its controller took a setpoint at)
        self.mode: dict[int, tuple[int, int]] = {}  # system -> (base mode, custom mode)

    def receive(self, timeout: float) -> None:
        for key, _ in self.selector.select(timeout):
            s = key.fileobj
            while True:
                try:
                    data, ancillary, _, peer = s.recvmsg(65535, 64)  # type: ignore[union-attr]
                except BlockingIOError:
                    break
                # the kernel's arrival time, not when this side got round to reading it
                arrived = time.time()
                for level, kind, value in ancillary:
                    if level == socket.SOL_SOCKET and kind == SO_TIMESTAMP and len(value) >= 16:
                        sec, usec = struct.unpack_from("qq", value)
                        arrived = sec + usec * 1e-6
                self._datagram(key.data, data, peer, arrived)

    def _datagram(self, link: int, data: bytes, peer: tuple[str, int], now: float) -> None:
        i = 0
        while i + 12 <= len(data):
            if data[i] != MAGIC_V2:
                return
            length, incompat = data[i + 1], data[i + 2]
            system = data[i + 5]
            msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
            payload = data[i + 10 : i + 10 + length] + bytes(64)  # zeros truncated away come back
            i += 12 + length + (13 if incompat & 1 else 0)
            if link == 0:
                self.peer.setdefault(system, peer)
            if msgid == HEARTBEAT:
                custom, _, _, base = struct.unpack_from("<IBBB", payload)
                self.mode[system] = (base, custom)
            if not self.measuring:
                continue
            self.counts[(link, system, msgid)] += 1
            if msgid in CLOCKED and link == 0:
                self.attitude[system].append((now, struct.unpack_from("<I", payload)[0]))
            elif msgid == POSITION_TARGET and link == 0:
                self.taken.append((system, struct.unpack_from("<I", payload)[0]))

    def send(self, system: int, msg) -> None:
        peer = self.peer.get(system)
        if peer is not None:
            self.gcs.sendto(msg.pack(self.codec), peer)

    def setpoint(self, system: int) -> None:
        msg = M.MAVLink_set_position_target_local_ned_message(
            0, system, 1, M.MAV_FRAME_LOCAL_NED, 0x0DF8, 0.0, 0.0, -2.0, 0, 0, 0, 0, 0, 0, 0.0, 0.0)
        self.send(system, msg)
        if self.measuring:
            self.sent[system].append(time.time())

    def close(self) -> None:
        self.selector.close()
        for s in [self.gcs, *self.api]:
            s.close()


def run(count: int, seconds: float, instance: int, workers: str = "auto") -> dict[str, object]:
    ground = Ground(count)
    cmd = [sys.executable, "-m", "fcu.cli", "serve", "--count", str(count), "--instance", str(instance),
           "--gcs-port", str(ground.gcs.getsockname()[1]), "--api-port", str(ground.api_base),
           "--api-mode", "normal", "--workers", workers]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    systems = list(range(1 + instance, 1 + instance + count))
    period = 1.0 / SETPOINT_HZ
    try:
        deadline = time.monotonic() + 300.0
        while len(ground.peer) < count:  # every vehicle heard (a cold start compiles first)
            if proc.poll() is not None or time.monotonic() > deadline:
                raise SystemExit(f"quadfcu serve --count {count} did not come up: {proc.stderr.read()[-2000:]}")
            ground.receive(0.1)
        # each vehicle's setpoints on its own phase of the period, spread evenly over it (from
        # here: the wait for a cold start would leave them all overdue); one late keeps its phase
        first = time.monotonic()
        next_sp = {s: first + period * i / count for i, s in enumerate(systems)}
        phases = [(3.0, "stream"), (5.0, "arm"), (5.0, "settle"), (seconds, "measure")]
        for duration, phase in phases:
            end = time.monotonic() + duration
            if phase == "measure":
                ground.measuring = True
                start_wall = time.time()
            last_ask = 0.0
            while time.monotonic() < end:
                now = time.monotonic()
                for s in systems:
                    if now >= next_sp[s]:
                        ground.setpoint(s)
                        next_sp[s] += period
                        if next_sp[s] < now:  # this side fell behind: the next on the same phase
                            next_sp[s] += period * math.ceil((now - next_sp[s]) / period)
                if phase == "arm" and now - last_ask > 1.0:  # OFFBOARD and armed (asked again until they are)
                    last_ask = now
                    for s in systems:
                        base, custom = ground.mode.get(s, (0, 0))
                        if custom != PX4_OFFBOARD:
                            ground.send(s, M.MAVLink_command_long_message(s, 1, M.MAV_CMD_DO_SET_MODE, 0,
                                        M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0, 0, 0, 0, 0))
                        elif not base & M.MAV_MODE_FLAG_SAFETY_ARMED:
                            ground.send(s, M.MAVLink_command_long_message(s, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                        1, 0, 0, 0, 0, 0, 0))
                ground.receive(max(0.0, min(0.002, min(next_sp.values()) - time.monotonic())))
        elapsed = time.time() - start_wall
        flying = sum(1 for s in systems if ground.mode.get(s, (0, 0))[1] == PX4_OFFBOARD
                     and ground.mode[s][0] & M.MAV_MODE_FLAG_SAFETY_ARMED)
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
        ground.close()
    # clock drift, per vehicle: simulated time over wall time, least squares
    drifts = []
    for s in systems:
        rows = np.array(ground.attitude.get(s, []), dtype=float)
        if len(rows) > 10:
            slope = np.polyfit(rows[:, 0] - rows[0, 0], (rows[:, 1] - rows[0, 1]) * 1e-3, 1)[0]
            drifts.append(slope - 1.0)
    # stream rates: every configured stream of every vehicle on both links
    worst_rate = 0.0
    worst_stream = ""
    missing: set[int] = set()
    expected = {getattr(M, f"MAVLINK_MSG_ID_{name}"): hz for name, hz in flavor_rates(RATES_NORMAL, Flavor.PX4).items()
                if hz > 0}
    expected[HEARTBEAT] = 1.0
    for link in (0, 1):
        for s in systems:
            for msgid, hz in expected.items():
                n = ground.counts.get((link, s, msgid), 0)
                if n == 0:  # (a stream with nothing to say: ORBIT_EXECUTION_STATUS while not orbiting)
                    missing.add(msgid)
                    continue
                error = abs(n / elapsed / hz - 1.0)
                # a count is an integer: a stream may be off by one message in the window
                error = max(0.0, error - 1.0 / (hz * elapsed))
                if error > worst_rate:
                    worst_rate = error
                    name = M.mavlink_map[msgid].msgname
                    worst_stream = f"system {s} {'gcs' if link == 0 else 'api'} {name}: {n / elapsed:.2f} Hz of {hz}"
    # latency: the vehicles of one worker process share its clock, so each of their CLOCKED
    # messages tells when (the kernel's arrival time on this machine's clock) that worker's
    # simulation reached its time_boot_ms. The end of the first tick that flew a setpoint is put
    # on the wall clock by the first of them from a vehicle of the same worker at or after it
    # (less the simulated time between) and compared with the last setpoint sent before it. (The
    # workers keep one simulated time, but each its own lag: one may be behind for a moment while
    # another is not.)
    n_workers = serve.workers_for(argparse.Namespace(workers=workers), count)
    clocks = {}
    for share in serve.worker_shares(count, n_workers):
        samples = sorted((boot, wall) for i in share for wall, boot in ground.attitude.get(systems[i], []))
        timing = (np.array([b for b, _ in samples], dtype=float), np.array([w for _, w in samples]))
        clocks.update({systems[i]: timing for i in share})
    latencies = []

    def since_sent(sent: list[float], taken: float) -> float | None:
        # the estimate of the tick's wall time may be early (time_boot_ms is whole milliseconds,
        # the clock runs up to half a tick ahead, the loop's lag changes): a setpoint taken
        # up to RESOLUTION_S "before" it was sent is that one, at 0 ms
        k = int(np.searchsorted(sent, taken + RESOLUTION_S)) - 1
        return max(0.0, taken - sent[k]) if k >= 0 else None

    for s, taken_ms in ground.taken:
        sent = ground.sent.get(s)
        boots, walls = clocks[s]
        taken_ms += 1  # the first tick that flies it has been flown when the clock reads one tick on
        j = int(np.searchsorted(boots, taken_ms))
        if not sent or j >= len(boots) or boots[j] - taken_ms > CLOCK_GAP_MS:
            continue
        latency = since_sent(sent, walls[j] - (boots[j] - taken_ms) * 1e-3)
        if latency is not None:
            latencies.append(latency)
    lat = np.array(latencies) if latencies else np.array([np.nan])
    result = {
        "count": count,
        "workers": workers,
        "flying": flying,
        "seconds": elapsed,
        "drift_worst": float(max(abs(d) for d in drifts)) if drifts else float("nan"),
        "rate_error_worst": worst_rate,
        "rate_worst_stream": worst_stream,
        "streams_missing": sorted(M.mavlink_map[m].msgname for m in missing),
        "latency_p50_s": float(np.percentile(lat, 50)),
        "latency_p99_s": float(np.percentile(lat, 99)),
        "latency_samples": len(latencies),
    }
    result["holds"] = bool(
        flying == count and result["drift_worst"] <= DRIFT_MAX and worst_rate <= RATE_TOLERANCE
        and result["latency_p99_s"] <= LATENCY_P99_MAX_S)
    return result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--counts", default="25,50,75,100", help="the fleet sizes to run, comma-separated")
    parser.add_argument("--seconds", type=float, default=60.0, help="the measured window (s)")
    parser.add_argument("--workers", default="auto", help="quadfcu serve --workers (default auto: one process per "
                        "40 vehicles, at most one per core)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    try:
        counts = [int(c) for c in args.counts.split(",")]
    except ValueError:
        parser.error(f"--counts {args.counts!r}: expected fleet sizes separated by commas, as 100,150")
    if not all(1 <= c <= serve.MAX_COUNT for c in counts):
        parser.error(f"--counts {args.counts!r}: each fleet size must be within 1-{serve.MAX_COUNT} "
                     "(what quadfcu serve --count takes)")
    from ab import reference_us  # (the machine's state, read as ab.py reads it: the script's folder is on the path)

    before = reference_us()
    print(f"{os.cpu_count()} cores; {args.seconds:g} s measured per fleet; serve --workers {args.workers}", flush=True)
    print(f"{'N':>4} {'flying':>6} {'drift %':>8} {'worst stream %':>15} {'latency p50 ms':>15} "
          f"{'p99 ms':>7} {'holds':>5}", flush=True)
    results = []
    for count in counts:
        instance = next((i for i in range(0, serve.MAX_COUNT + 1 - count + 1) if _instances_free(i, count)), None)
        if instance is None:
            print(f"{count:>4}: no {count} consecutive instances with their ports free; skipped", flush=True)
            continue
        r = run(count, args.seconds, instance, args.workers)
        results.append(r)
        print(f"{count:>4} {r['flying']:>6} {100 * r['drift_worst']:>8.3f} {100 * r['rate_error_worst']:>15.2f} "
              f"{1000 * r['latency_p50_s']:>15.2f} {1000 * r['latency_p99_s']:>7.2f} "
              f"{'yes' if r['holds'] else 'no':>5}", flush=True)
        print(f"     worst stream: {r['rate_worst_stream'] or '-'}; silent (nothing to send): "
              f"{', '.join(r['streams_missing']) or '-'}; {r['latency_samples']} latency samples", flush=True)
    held = [r["count"] for r in results if r["holds"]]
    print(f"largest N that holds all three: {max(held) if held else 'none'}; reference loop {before:.0f} us "
          f"before, {reference_us():.0f} us after")
    if args.json:
        print(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
