"""Parameter download speed: the whole table of ``quadfcu serve --flavor ardupilot`` (a subprocess, real
time, on the wall clock) fetched over UDP on loopback two ways, with pymavlink alone:

* ``param_request_list``: PARAM_REQUEST_LIST, then every PARAM_VALUE until param_count have come;
* ``ftp``: MAVLink FTP (pymavlink's own ``mavftp`` client) reading ``@PARAM/param.pck``, the packed table
  (open, burst read, terminate), decoded with MAVProxy's decoder when MAVProxy is installed.

On loopback nothing is lost, and PARAM_REQUEST_LIST's one request answered by a stream of PARAM_VALUE is
the quicker; FTP's gain is on a lossy or slow link, where it moves less than half the bytes (a 2.7 kB
table against 208 PARAM_VALUE of 37 bytes) and a lost packet costs one re-read rather than a
parameter's own retry.

Both are timed from the request to the last value in hand. The figures depend on the machine and its load
(both processes share the cores). Prints one line per run, then the medians; with --json the last line is
a JSON object.

    python benchmarks/params.py [--runs 5] [--json]
"""

from __future__ import annotations

import argparse
import json
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pymavlink import mavftp, mavutil


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def by_param_request_list(conn) -> tuple[float, int]:
    conn.mav.param_request_list_send(1, 1)
    start = time.perf_counter()
    seen: set[int] = set()
    count = None
    while count is None or len(seen) < count:
        msg = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=5.0)
        if msg is None:
            raise SystemExit(f"PARAM_VALUE stopped after {len(seen)} of {count}")
        count = msg.param_count
        seen.add(msg.param_index)
    return time.perf_counter() - start, len(seen)


def by_ftp(conn) -> tuple[float, int]:
    session = mavftp.MAVFTP(conn, 1, 1)
    listing = session.cmd_list(["@PARAM"]).directory_listing  # the file's size (not timed)
    size = next(entry.size_b for entry in listing if entry.name == "param.pck")
    start = time.perf_counter()
    data = session.read("@PARAM/param.pck", size)
    elapsed = time.perf_counter() - start
    if data is None:
        raise SystemExit("the FTP read failed")
    try:
        from MAVProxy.modules.lib.param_ftp import ftp_param_decode
    except ImportError:
        return elapsed, int.from_bytes(data[2:4], "little")
    return elapsed, len(ftp_param_decode(data).params)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    port = free_udp_port()
    serve = subprocess.Popen([sys.executable, "-m", "fcu.cli", "serve", "--flavor", "ardupilot", "--speed", "1",
                              "--no-default-links", "--link", f"udpout:127.0.0.1:{port}"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    results: dict[str, list[float]] = {"param_request_list": [], "ftp": []}
    try:
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
        if conn.wait_heartbeat(timeout=30) is None:
            raise SystemExit("no heartbeat from quadfcu serve")
        for run in range(args.runs):
            for name, fetch in (("param_request_list", by_param_request_list), ("ftp", by_ftp)):
                elapsed, n = fetch(conn)
                results[name].append(elapsed)
                print(f"run {run + 1}: {name:18s} {n} parameters in {elapsed * 1000:7.1f} ms")
    finally:
        serve.terminate()
        serve.wait(timeout=10)
    medians = {name: statistics.median(times) for name, times in results.items()}
    for name, median in medians.items():
        print(f"median {name:18s} {median * 1000:7.1f} ms")
    if args.json:
        print(json.dumps({f"{name}_median_s": round(median, 4) for name, median in medians.items()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
