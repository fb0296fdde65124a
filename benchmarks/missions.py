"""Mission transfer speed: N waypoints uploaded to ``quadfcu serve`` (a subprocess, real time, on the
wall clock) over UDP on loopback by :class:`groundstation.missions.Missions`, then downloaded back.

The target is 1,000 waypoints uploaded in under 2 s of wall time. Each item is one round trip
(MISSION_REQUEST_INT from the vehicle, MISSION_ITEM_INT back), so the figure is the link's round-trip
time times N: it depends on the machine and on its load (both processes share the cores with whatever
else runs). Prints one line per run, then the median; with --json the last line is a JSON object.

``--client pymavlink`` uploads with a bare pymavlink connection instead (MISSION_COUNT, then each
MISSION_REQUEST_INT / MISSION_REQUEST answered with its MISSION_ITEM_INT, as a pymavlink script does it),
timed from MISSION_COUNT to MISSION_ACK.

    python benchmarks/missions.py [--items 1000] [--runs 3] [--flavor px4|ardupilot] [--client quadgcs|pymavlink]
                                  [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pymavlink.dialects.v20 import common as M

from groundstation.client import Client
from groundstation.missions import Missions
from groundstation.plans import MissionItem, numbered

HOME_LAT_DEG, HOME_LON_DEG = 47.397742, 8.545594  # quadfcu serve's default home
M_PER_DEG = 111_195.0


def lawnmower(count: int, spacing_m: float = 10.0, row: int = 25) -> tuple[MissionItem, ...]:
    """``count`` waypoints back and forth in rows of ``row`` around the default home, 20 m up."""
    items = []
    for i in range(count):
        north_m = (i // row) * spacing_m
        k = i % row
        east_m = (k if (i // row) % 2 == 0 else row - 1 - k) * spacing_m
        lat = HOME_LAT_DEG + north_m / M_PER_DEG
        lon = HOME_LON_DEG + east_m / (M_PER_DEG * math.cos(math.radians(HOME_LAT_DEG)))
        items.append(MissionItem.from_deg(M.MAV_CMD_NAV_WAYPOINT, lat, lon, 20.0, params=(0.0, 0.0, 0.0, math.nan)))
    return numbered(items)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def pymavlink_upload(port: int, items: tuple[MissionItem, ...], runs: int) -> list[float]:
    """Upload ``runs`` times with a bare pymavlink connection; the wall time of each."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    try:
        if conn.wait_heartbeat(timeout=30) is None:
            raise SystemExit("no heartbeat from quadfcu serve")
        out = []
        for _ in range(runs):
            t0 = time.perf_counter()
            conn.mav.mission_count_send(conn.target_system, conn.target_component, len(items), 0)
            while True:
                msg = conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], blocking=True,
                                      timeout=5)
                if msg is None:
                    raise SystemExit("the upload stalled (no request within 5 s)")
                if msg.get_type() == "MISSION_ACK":
                    if msg.type != M.MAV_MISSION_ACCEPTED:
                        raise SystemExit(f"upload refused: MISSION_ACK {msg.type}")
                    break
                it = items[msg.seq]
                conn.mav.mission_item_int_send(conn.target_system, conn.target_component, it.seq, it.frame,
                                               it.command, it.current, it.autocontinue, it.param1, it.param2,
                                               it.param3, it.param4, it.x, it.y, it.z, 0)
            out.append(time.perf_counter() - t0)
            print(f"pymavlink upload of {len(items)} items {out[-1]:.3f} s", flush=True)
        return out
    finally:
        conn.close()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--items", type=int, default=1000)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--flavor", choices=["px4", "ardupilot"], default="px4")
    parser.add_argument("--client", choices=["quadgcs", "pymavlink"], default="quadgcs")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    items = lawnmower(args.items)
    port = free_udp_port()
    vehicle = subprocess.Popen([sys.executable, "-m", "fcu.cli", "serve", "--no-default-links", "--link",
                                f"udpout:127.0.0.1:{port}", "--speed", "1", "--flavor", args.flavor],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    if args.client == "pymavlink":
        try:
            if args.flavor == "ardupilot":
                home = MissionItem.from_deg(M.MAV_CMD_NAV_WAYPOINT, HOME_LAT_DEG, HOME_LON_DEG, 488.0,
                                            frame=M.MAV_FRAME_GLOBAL)
                items = numbered([home, *items])
            times = pymavlink_upload(port, items, args.runs)
        finally:
            vehicle.terminate()
            vehicle.wait(timeout=10)
        median = statistics.median(times)
        print(f"median over {args.runs} runs: pymavlink upload {median:.3f} s ({1e3 * median / len(items):.2f} ms "
              "per item); target: 1000 waypoints uploaded in < 2 s")
        if args.json:
            print(json.dumps({"items": len(items), "upload_s": median, "runs": args.runs, "flavor": args.flavor,
                              "client": "pymavlink"}))
        return 0
    client = Client(f"udpin:127.0.0.1:{port}")
    uploads, downloads = [], []
    try:
        client.wait_heartbeat(30.0)
        missions = Missions(client)
        if missions.home_at_seq0:
            home = MissionItem.from_deg(M.MAV_CMD_NAV_WAYPOINT, HOME_LAT_DEG, HOME_LON_DEG, 488.0,
                                        frame=M.MAV_FRAME_GLOBAL)
            items = numbered([home, *items])
        for run in range(args.runs):
            t0 = time.perf_counter()
            missions.upload(items)
            t1 = time.perf_counter()
            back = missions.download()
            t2 = time.perf_counter()
            assert len(back) == len(items), (len(back), len(items))
            missions.clear()
            uploads.append(t1 - t0)
            downloads.append(t2 - t1)
            print(f"run {run + 1}: upload of {len(items)} items {t1 - t0:.3f} s, download {t2 - t1:.3f} s",
                  flush=True)
    finally:
        client.close()
        vehicle.terminate()
        vehicle.wait(timeout=10)
    upload_s, download_s = statistics.median(uploads), statistics.median(downloads)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else math.nan
    print(f"median over {args.runs} runs: upload {upload_s:.3f} s ({1e3 * upload_s / len(items):.2f} ms per item), "
          f"download {download_s:.3f} s; target: 1000 waypoints uploaded in < 2 s; load average {load:.2f} on "
          f"{os.cpu_count()} cores")
    if args.json:
        print(json.dumps({"items": len(items), "upload_s": upload_s, "download_s": download_s, "runs": args.runs,
                          "flavor": args.flavor, "load_average": load}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
