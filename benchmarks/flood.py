"""A flying vehicle on the wall clock under a datagram flood from another process.

    python benchmarks/flood.py [--rate 10000] [--seconds 20] [--same-link] [--read-budget N] [--json]

``quadfcu serve --speed 1`` runs as a subprocess with two links: a ground station's
(``udpout``, PX4's ground-station stream rates), which this script plays, and a ``udpin``
link that another process floods (``python -m tests.faults flood``: ``--rate`` datagrams a
second, a third valid COMMAND_LONGs, a third valid SET_POSITION_TARGET_LOCAL_NED setpoints, a
third garbage); ``--same-link`` floods the ground station's link instead. The ground station
takes off to hold, then measures for ``--seconds`` without the flood and for ``--seconds`` with
it:

* the simulated clock (time_boot_ms) against the wall clock (target: keeps up, within 0.5 %);
* each stream's rate, from the arrival times of its messages (target: within 5 %; with
  ``--same-link`` but HOME_POSITION and ATTITUDE, which the flood's commands ask for);
* the vehicle's resident memory (VmRSS) over the flood (target: bounded: no growth with time);
* what the vehicle dropped and said so: its link's overflow count, from its STATUSTEXT warning
  to the flooder (or the ground station) and its stderr;
* that it still answers a command and flies (hold, armed) afterwards.

``--read-budget N`` starts the vehicle with ``Link.read_budget = N`` (datagrams a link reads a
poll; 100000 reads everything there is, as before the budget existed), to compare.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import socket
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pymavlink.dialects.v20 import common as M  # noqa: E402

from fcu.mavlink.telemetry import RATES_NORMAL  # noqa: E402
from tests.faults import flood_command  # noqa: E402


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def rss_kib(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


class Gcs:
    """A ground station on a raw UDP socket with a pymavlink codec, keeping arrival times."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.01)
        self.peer: tuple[str, int] | None = None
        self.mav = M.MAVLink(self, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        self.arrivals: dict[str, list[float]] = defaultdict(list)
        self.clock: list[tuple[float, float]] = []  # (wall, vehicle time since boot)
        self.texts: list[str] = []
        self.acks: list = []
        self.last_heartbeat = None
        self.recording = False

    def write(self, data: bytes) -> None:
        if self.peer is not None:
            self.sock.sendto(bytes(data), self.peer)

    def pump(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while True:
            try:
                data, peer = self.sock.recvfrom(65535)
            except TimeoutError:
                data = b""
            except OSError:
                data = b""
            now = time.monotonic()
            if data:
                self.peer = peer
                for msg in self.mav.parse_buffer(data) or []:
                    self._got(msg, now)
            if now >= end:
                return

    def _got(self, msg, now: float) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA" or msg.get_srcSystem() != 1:
            return
        if kind == "HEARTBEAT":
            self.last_heartbeat = msg
        elif kind == "STATUSTEXT":
            self.texts.append(msg.text)
        elif kind == "COMMAND_ACK":
            self.acks.append(msg)
        boot = getattr(msg, "time_boot_ms", None)
        if boot is not None:
            self.clock.append((now, boot / 1000.0))
        if self.recording:
            self.arrivals[kind].append(now)

    def command(self, command: int, *params: float, timeout: float = 5.0):
        p = list(params) + [0.0] * (7 - len(params))
        self.acks.clear()
        self.mav.command_long_send(1, 1, command, 0, *p)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.pump(0.05)
            for ack in self.acks:
                if ack.command == command:
                    return ack
        return None

    def window(self, seconds: float) -> dict:
        """Measure for ``seconds``: stream rates and the clock."""
        self.arrivals.clear()
        self.clock.clear()
        self.recording = True
        t0 = time.monotonic()
        self.pump(seconds)
        self.recording = False
        return window_from(dict(self.arrivals), list(self.clock), time.monotonic() - t0)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rate", type=float, default=10_000.0, help="datagrams a second (default 10000)")
    parser.add_argument("--seconds", type=float, default=20.0, help="each window, without and with the flood")
    parser.add_argument("--same-link", action="store_true", help="flood the ground station's link")
    parser.add_argument("--read-budget", type=int, default=None, metavar="N")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    gcs_port, flood_port = free_udp_port(), free_udp_port()
    serve = ["serve", "--no-default-links", "--link", f"udpout:127.0.0.1:{gcs_port}", "--link",
             f"udpin:127.0.0.1:{flood_port}", "--speed", "1"]
    if args.read_budget is None:
        cmd = [sys.executable, "-m", "fcu.cli", *serve]
    else:
        cmd = [sys.executable, "-c", f"import sys; import fcu.mavlink.links as l; l.Link.read_budget = "
               f"{int(args.read_budget)}; from fcu.cli import main; sys.argv[0] = 'quadfcu'; sys.exit(main())",
               *serve]
    stderr = tempfile.TemporaryFile(mode="w+")
    gcs = Gcs(gcs_port)
    vehicle = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=stderr, text=True)
    flooder = None
    try:
        end = time.monotonic() + 120
        while gcs.last_heartbeat is None and time.monotonic() < end:
            gcs.pump(0.2)
            if vehicle.poll() is not None:
                stderr.seek(0)
                raise SystemExit(f"quadfcu serve ended: {stderr.read()[-2000:]}")
        if gcs.last_heartbeat is None:
            raise SystemExit("no heartbeat from quadfcu serve")
        gcs.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
        ack = gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        if ack is None or ack.result != M.MAV_RESULT_ACCEPTED:
            raise SystemExit(f"arming refused: {ack}")
        gcs.pump(8.0)  # the climb, to hold
        quiet = gcs.window(args.seconds)

        target = gcs.peer if args.same_link else ("127.0.0.1", flood_port)
        flooder = subprocess.Popen(flood_command(target[0], target[1], args.rate, args.seconds + 1.0), cwd=ROOT,
                                   stdout=subprocess.PIPE, text=True)
        gcs.pump(0.5)
        rss = [rss_kib(vehicle.pid)]
        t_flood = time.monotonic()
        gcs.arrivals.clear()
        gcs.clock.clear()
        gcs.recording = True
        while time.monotonic() - t_flood < args.seconds:
            gcs.pump(0.5)
            rss.append(rss_kib(vehicle.pid))
        gcs.recording = False
        arrivals, clock = dict(gcs.arrivals), list(gcs.clock)
        if args.same_link:  # the flood asks this link for these (REQUEST_MESSAGE, SET_MESSAGE_INTERVAL)
            for kind in ("HOME_POSITION", "ATTITUDE"):
                arrivals.pop(kind, None)
        flooded = window_from(arrivals, clock, time.monotonic() - t_flood)
        flood_out, _ = flooder.communicate(timeout=60)
        flood = json.loads(flood_out.strip().splitlines()[-1])
        gcs.pump(1.0)
        ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        gcs.pump(1.5)
        hb = gcs.last_heartbeat
        mode = ((hb.custom_mode >> 16) & 0xFF, (hb.custom_mode >> 24) & 0xFF)
        armed = bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        alive = vehicle.poll() is None
    finally:
        if flooder is not None and flooder.poll() is None:
            flooder.kill()
        vehicle.terminate()
        try:
            vehicle.wait(timeout=10)
        except subprocess.TimeoutExpired:
            vehicle.kill()
            vehicle.wait()
    stderr.seek(0)
    err = stderr.read()
    counts = [int(n) for n in re.findall(r"(\d+) datagrams dropped unread", err)]
    texts = flood["overflow"] + [t for t in gcs.texts if "overflow" in t]
    told = [int(n) for t in texts for n in re.findall(r"overflow: (\d+)", t)]
    rss = [r for r in rss if r is not None]
    figures = {
        "rate_hz": args.rate, "sent_rate_hz": flood["rate_hz"], "sent": flood["sent"],
        "same_link": args.same_link, "read_budget": args.read_budget,
        "quiet": quiet, "flood": flooded,
        "rss_kib": {"start": rss[0], "end": rss[-1], "max": max(rss)},
        "overflow_reported": {"statustext": told, "stderr_last": counts[-1] if counts else 0},
        "replies_to_flooder": flood["replies"],
        "answers_afterwards": ack is not None and ack.result == M.MAV_RESULT_ACCEPTED,
        "mode_afterwards": mode, "armed_afterwards": armed, "alive": alive,
    }
    if args.json:
        print(json.dumps(figures, indent=2))
        return 0
    print(f"flood: {flood['sent']:,} datagrams at {flood['rate_hz']:,.0f}/s for {flood['seconds']:.1f} s "
          f"onto the {'ground station' if args.same_link else 'second'} link"
          + (f" (read budget {args.read_budget})" if args.read_budget is not None else ""))
    for name, w in (("without the flood", quiet), ("under the flood", flooded)):
        worst = max(w["errors"].items(), key=lambda kv: abs(kv[1]))
        print(f"{name}: clock {w['clock_drift']:+.3%} against the wall clock over {w['seconds']:.1f} s; "
              f"{len(w['rates_hz'])} streams, worst {worst[0]} {worst[1]:+.2%}")
        print("   " + ", ".join(f"{k} {v:.2f}/{RATES_NORMAL[k]:g} Hz" for k, v in sorted(w["rates_hz"].items())))
    r = figures["rss_kib"]
    print(f"vehicle memory (VmRSS): {r['start'] / 1024:.1f} MiB at the flood's start, {r['end'] / 1024:.1f} MiB at "
          f"its end, {r['max'] / 1024:.1f} MiB at most")
    last = figures["overflow_reported"]["stderr_last"]
    print(f"overflow reported: STATUSTEXT {told or 'none'}; stderr's last total {last:,}")
    print(f"replies to the flooder: {flood['replies']}; its most frequent STATUSTEXTs: {flood['texts']}")
    print(f"afterwards: COMMAND_ACK {'yes' if figures['answers_afterwards'] else 'NO'}, mode {mode}, "
          f"{'armed' if armed else 'DISARMED'}, process {'alive' if alive else 'DEAD'}")
    return 0


def window_from(arrivals: dict[str, list[float]], clock: list[tuple[float, float]], seconds: float) -> dict:
    rates = {}
    for kind, times in arrivals.items():
        if kind in RATES_NORMAL and RATES_NORMAL[kind] > 0 and len(times) >= 3:
            rates[kind] = (len(times) - 1) / (times[-1] - times[0])
    (w0, b0), (w1, b1) = clock[0], clock[-1]
    return {"seconds": seconds, "clock_drift": (b1 - b0) / (w1 - w0) - 1.0, "rates_hz": rates,
            "errors": {k: r / RATES_NORMAL[k] - 1.0 for k, r in rates.items()}}


if __name__ == "__main__":
    os.environ.setdefault("MAVLINK20", "1")
    sys.exit(main())
