"""Real-time behaviour of ``quadfcu serve`` (speed 1): clock drift, stream rates and
setpoint latency, measured from a ground station on a real UDP socket.

    python benchmarks/realtime.py [--seconds 60] [--json]

* clock: simulated time (time_boot_ms of the heartbeats) against the wall clock over
  the run; the target is within 0.5%.
* streams: each stream's measured rate against its configured rate; target within 5%.
* setpoint latency: from the moment a SET_POSITION_TARGET_LOCAL_NED leaves the ground
  station to the first control tick that flies it (measured inside the server process,
  which runs in a thread here so that both ends read the same clock); target: 99th
  percentile below 2 ms.
"""

from __future__ import annotations

import argparse
import json
import socket
import threading
import time
from collections import defaultdict

import numpy as np
from pymavlink.dialects.v20 import common as M

from fcu.mavlink.links import UdpOutLink
from fcu.mavlink.server import MavlinkServer
from fcu.mavlink.telemetry import RATES_NORMAL
from fcu.vehicle.simvehicle import SimVehicle


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sock.settimeout(0.01)
    port = sock.getsockname()[1]
    vehicle = SimVehicle()
    server = MavlinkServer(vehicle, [(UdpOutLink("127.0.0.1", port, 1, 1), RATES_NORMAL)])

    sent_at: dict[float, float] = {}
    arrived: list[float] = []
    used: dict[float, float] = {}
    cmd = vehicle.commander
    original_setpoint = cmd.offboard_setpoint

    def offboard_setpoint(sp):  # the x coordinate carries the setpoint's serial number
        arrived.append(sp.position_m[0])
        original_setpoint(sp)

    cmd.offboard_setpoint = offboard_setpoint  # type: ignore[method-assign]
    original_advance = vehicle.advance

    def advance(seconds):
        now = time.perf_counter()
        while arrived:
            used.setdefault(arrived.pop(0), now)
        original_advance(seconds)

    vehicle.advance = advance  # type: ignore[method-assign]
    thread = threading.Thread(target=server.run, kwargs={"speed": 1.0}, daemon=True)
    thread.start()

    codec = M.MAVLink(None, srcSystem=255, srcComponent=190)
    peer = None
    counts: dict[str, int] = defaultdict(int)
    first_hb = last_hb = None
    t_start = time.perf_counter()
    next_sp = t_start + 1.0
    serial = 0.0
    while time.perf_counter() - t_start < args.seconds + 1.0:
        try:
            data, peer = sock.recvfrom(65535)
        except TimeoutError:
            data = b""
        now = time.perf_counter()
        for msg in codec.parse_buffer(data) or []:
            kind = msg.get_type()
            if now - t_start >= 1.0:
                counts[kind] += 1
            if kind == "HEARTBEAT" and msg.get_srcSystem() == 1:
                stamp = (now, vehicle.t_s)
                first_hb = first_hb or stamp
                last_hb = stamp
        if peer is not None and now >= next_sp:
            serial += 1.0
            mask = 0b1000_1111_1000
            msg = codec.set_position_target_local_ned_encode(0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, serial, 0, 0,
                                                             0, 0, 0, 0, 0, 0, 0, 0)
            buf = msg.pack(codec)
            sent_at[serial] = time.perf_counter()
            sock.sendto(buf, peer)
            next_sp += 0.02  # 50 Hz
    server.stop()
    thread.join(timeout=5)
    wall = last_hb[0] - first_hb[0]
    sim = last_hb[1] - first_hb[1]
    drift = (sim - wall) / wall
    measured = args.seconds
    rates = {name: (counts.get(name, 0) / measured, hz) for name, hz in RATES_NORMAL.items()}
    latencies = np.array([used[k] - sent_at[k] for k in sent_at if k in used]) * 1000.0
    print(f"clock: simulated {sim:.3f} s in {wall:.3f} s of wall time: {drift * 100:+.3f}%")
    for name, (got, want) in sorted(rates.items()):
        print(f"  {name:28s} {got:7.2f} Hz (configured {want:g} Hz, {100 * (got - want) / want:+.1f}%)")
    print(f"setpoint latency over {len(latencies)} setpoints: median {np.median(latencies):.3f} ms, "
          f"p99 {np.percentile(latencies, 99):.3f} ms, max {latencies.max():.3f} ms")
    if args.json:
        print(json.dumps({
            "clock_drift_fraction": drift,
            "stream_rate_error_fraction": {k: (g - w) / w for k, (g, w) in rates.items()},
            "setpoint_latency_ms": {"median": float(np.median(latencies)), "p99": float(np.percentile(latencies, 99)),
                                    "max": float(latencies.max())},
        }))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
