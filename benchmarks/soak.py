"""A soak: one vehicle flying for hours of simulated time under a client that streams
setpoints, watched from outside for growth of anything.

``quadfcu serve --speed K`` runs in its own process with one UDP link to this script. The
script, as a ground station would, arms the vehicle in OFFBOARD and streams position
setpoints (a 20 m circle at 10 m, one lap a minute of simulated time) at ``--setpoint-hz``
of simulated time, reading every message the vehicle sends. Every ``--sample-s`` of wall
time it records, into a JSON-lines file flushed at each line:

* the emulator's resident memory (``VmRSS`` of ``/proc/PID/status``) and its number of
  open file descriptors;
* the kernel's queues of the emulator's UDP sockets (``/proc/net/udp``: bytes waiting to
  be read and to be sent, datagrams dropped);
* the clock: the vehicle's time since boot (ATTITUDE's ``time_boot_ms``, taken when the
  message arrives) against ``K`` times the wall time since the first sample; drift is their
  difference, in seconds of simulated time and in per cent of the time flown;
* every stream's rate over the window (messages per simulated second) and the sequence
  numbers the vehicle skipped (messages lost on the way);
* the distance between the vehicle (LOCAL_POSITION_NED) and the setpoint it was sent;
* the vehicle's STATUSTEXTs, and whether it is in OFFBOARD: a failsafe that takes it out
  (setpoints late by more than COM_OF_LOSS_T, 1 s of simulated time: 0.1 s of wall time at
  ``--speed 10``) is counted, and the script asks for OFFBOARD again, as a ground station would.

At the end it prints a summary (``--json``: one JSON object as the last line) and, with
``--plot DIR``, writes the memory and drift curves as PNGs.

The battery would not last hours: the vehicle gets ``BAT1_CAPACITY`` 100 Ah (about 11 h of
hover at the default power figures).

    python benchmarks/soak.py --hours 10 --speed 10 --out soak.jsonl --plot docs/figures
"""

from __future__ import annotations

import argparse
import json
import math
import os
import socket
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

from pymavlink import mavutil

ROOT = Path(__file__).resolve().parents[1]
M = mavutil.mavlink
PX4_OFFBOARD = 6  # PX4's custom main mode
POSITION_ONLY = 0x0DF8  # SET_POSITION_TARGET_LOCAL_NED: position and yaw, the rest ignored
CIRCLE_RADIUS_M = 20.0
CIRCLE_PERIOD_S = 60.0
ALTITUDE_M = 10.0


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def target_ned(t_s: float) -> tuple[float, float, float]:
    """The setpoint at simulated time ``t_s`` (LOCAL_NED, m)."""
    a = 2.0 * math.pi * t_s / CIRCLE_PERIOD_S
    return CIRCLE_RADIUS_M * (math.cos(a) - 1.0), CIRCLE_RADIUS_M * math.sin(a), -ALTITUDE_M


def rss_kib(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise RuntimeError(f"no VmRSS for process {pid}")


def open_fds(pid: int) -> int:
    return len(os.listdir(f"/proc/{pid}/fd"))


def socket_queues(pid: int) -> dict[str, int]:
    """The kernel's queues of the UDP sockets process ``pid`` holds: bytes waiting to be read
    and sent, datagrams dropped (summed over its sockets)."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    out = {"rx_queue_b": 0, "tx_queue_b": 0, "drops": 0, "sockets": 0}
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            f = line.split()
            if len(f) > 12 and f[9] in inodes:
                tx, rx = (int(v, 16) for v in f[4].split(":"))
                out["tx_queue_b"] += tx
                out["rx_queue_b"] += rx
                out["drops"] += int(f[12])
                out["sockets"] += 1
    return out


class Soak:
    def __init__(self, args: argparse.Namespace, workdir: Path) -> None:
        self.args = args
        self.port = free_udp_port()
        params = workdir / "soak.params"
        params.write_text("BAT1_CAPACITY 100000\n")
        cmd = [sys.executable, "-m", "fcu.cli", "serve", "--no-default-links", "--link",
               f"udpout:127.0.0.1:{self.port}", "--speed", f"{args.speed:g}", "--params", str(params)]
        if args.log is not None:
            cmd += ["--log", str(args.log)]
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.port}", source_system=255,
                                               source_component=190)
        self.proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        self.counts: Counter[str] = Counter()
        self.lost = 0
        self._seq: int | None = None
        self.boot_s: float | None = None  # the vehicle's latest time since boot, and its wall time
        self.boot_wall: float = 0.0
        self.position: tuple[float, float, float] | None = None
        self.acks: dict[int, int] = {}
        self.reengaged = 0  # times the client found the vehicle out of OFFBOARD (a failsafe) and asked again
        self.texts: list[tuple[float, str]] = []  # STATUSTEXTs since the last sample: (time since boot s, text)
        self.mode: tuple[int, int] | None = None  # the latest HEARTBEAT's (base mode, custom mode)

    # -- the link ---------------------------------------------------------------------
    def drain(self) -> None:
        while (msg := self.conn.recv_match(blocking=False)) is not None:
            kind = msg.get_type()
            if kind == "BAD_DATA":
                continue
            self.counts[kind] += 1
            seq = msg.get_seq()
            if self._seq is not None:
                self.lost += (seq - self._seq - 1) % 256
            self._seq = seq
            if kind == "ATTITUDE":
                self.boot_s, self.boot_wall = msg.time_boot_ms / 1000.0, time.monotonic()
            elif kind == "LOCAL_POSITION_NED":
                self.position = (msg.x, msg.y, msg.z)
            elif kind == "COMMAND_ACK":
                self.acks[msg.command] = msg.result
            elif kind == "STATUSTEXT":
                self.texts.append((round(self.boot_s or 0.0, 2), msg.text))
            elif kind == "HEARTBEAT" and msg.get_srcSystem() == 1:
                self.mode = (msg.base_mode, msg.custom_mode)

    def sim_now(self) -> float:
        """The vehicle's time since boot now, from the latest ATTITUDE and the speed-up."""
        assert self.boot_s is not None
        return self.boot_s + self.args.speed * (time.monotonic() - self.boot_wall)

    def setpoint(self, t_s: float) -> None:
        n, e, d = target_ned(t_s)
        self.conn.mav.set_position_target_local_ned_send(int(t_s * 1000) & 0xFFFFFFFF, 1, 1,
                                                         M.MAV_FRAME_LOCAL_NED, POSITION_ONLY,
                                                         n, e, d, 0, 0, 0, 0, 0, 0, 0.0, 0)

    def command(self, command: int, *params: float, timeout_s: float = 10.0) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.acks.pop(command, None)
        self.conn.mav.command_long_send(1, 1, command, 0, *p)
        deadline = time.monotonic() + timeout_s
        while command not in self.acks:
            if time.monotonic() > deadline:
                raise SystemExit(f"soak: no COMMAND_ACK for command {command} within {timeout_s:g} s")
            self.setpoint(self.sim_now())
            time.sleep(0.02)
            self.drain()
        if self.acks[command] != M.MAV_RESULT_ACCEPTED:
            raise SystemExit(f"soak: command {command} refused (MAV_RESULT {self.acks[command]})")

    # -- the run ----------------------------------------------------------------------
    def start(self) -> None:
        deadline = time.monotonic() + 30.0
        while self.boot_s is None:
            if self.proc.poll() is not None:
                raise SystemExit(f"soak: quadfcu serve exited: {self.proc.stderr.read() if self.proc.stderr else ''}")
            if time.monotonic() > deadline:
                raise SystemExit("soak: no telemetry from quadfcu serve within 30 s")
            time.sleep(0.05)
            self.drain()
        for _ in range(20):  # PX4 takes OFFBOARD only while setpoints arrive
            self.setpoint(self.sim_now())
            time.sleep(0.01)
        self.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_OFFBOARD)
        self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    def flying_offboard(self) -> bool:
        return self.mode is not None and (self.mode[1] >> 16) & 0xFF == PX4_OFFBOARD and bool(
            self.mode[0] & M.MAV_MODE_FLAG_SAFETY_ARMED)

    def sample(self, wall0: float, sim0: float, window: Counter[str], window_sim_s: float,
               errors: list[float]) -> dict:
        now = time.monotonic()
        sim = self.sim_now()
        expected = sim0 + self.args.speed * (now - wall0)
        row = {
            "wall_s": round(now - wall0, 3),
            "sim_s": round(sim, 3),
            "drift_s": round(sim - expected, 4),
            "drift_pct": round(100.0 * (sim - expected) / max(sim - sim0, 1e-9), 5),
            "rss_kib": rss_kib(self.proc.pid),
            "fds": open_fds(self.proc.pid),
            **socket_queues(self.proc.pid),
            "lost": self.lost,
            "rates_hz": {k: round(v / window_sim_s, 3) for k, v in sorted(window.items())},
            "track_err_max_m": round(max(errors), 3) if errors else None,
            "track_err_mean_m": round(sum(errors) / len(errors), 3) if errors else None,
            "offboard": self.flying_offboard(),
            "reengaged": self.reengaged,
            "texts": self.texts,
        }
        self.texts = []
        return row

    def run(self, out) -> list[dict]:
        args = self.args
        self.start()
        period = 1.0 / (args.setpoint_hz * args.speed)  # wall seconds between setpoints
        wall0 = time.monotonic()
        sim0 = self.sim_now()
        end_sim = sim0 + args.hours * 3600.0
        rows: list[dict] = []
        next_sample = wall0 + args.sample_s
        base = Counter(self.counts)
        window_sim0 = sim0
        errors: list[float] = []
        next_send = wall0
        last_ask = wall0
        deadline = time.monotonic() + 10.0
        while not self.flying_offboard():  # the HEARTBEAT that shows it
            if time.monotonic() > deadline:
                raise SystemExit("soak: the vehicle did not show OFFBOARD and armed within 10 s")
            self.setpoint(self.sim_now())
            time.sleep(0.005)
            self.drain()
        self.reengaged = 0
        while True:
            now = time.monotonic()
            if self.proc.poll() is not None:
                raise SystemExit(f"soak: quadfcu serve exited with {self.proc.returncode}: "
                                 f"{self.proc.stderr.read() if self.proc.stderr else ''}")
            if now >= next_send:
                t = self.sim_now()
                self.setpoint(t)
                next_send += period
                if next_send < now:  # behind: send the next one a period from now
                    next_send = now + period
                if self.position is not None:
                    ref = target_ned(t)
                    errors.append(math.dist(ref, self.position))
            self.drain()
            if not self.flying_offboard() and now - last_ask > 1.0:
                # a failsafe took it out of OFFBOARD (setpoints late by COM_OF_LOSS_T: 0.1 s of
                # wall time at --speed 10): counted, and asked again as a ground station would
                last_ask = now
                self.reengaged += 1
                self.conn.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                                PX4_OFFBOARD, 0, 0, 0, 0, 0)
                self.conn.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            if now >= next_sample:
                sim = self.sim_now()
                window = self.counts - base
                row = self.sample(wall0, sim0, window, sim - window_sim0, errors)
                rows.append(row)
                out.write(json.dumps(row) + "\n")
                out.flush()
                if not args.json:
                    print(f"{row['sim_s'] / 3600:6.2f} h  rss {row['rss_kib'] / 1024:6.1f} MiB  drift "
                          f"{row['drift_s'] * 1000:+8.1f} ms  rx {row['rx_queue_b']:6d} B  lost {row['lost']}",
                          flush=True)
                base = Counter(self.counts)
                window_sim0 = sim
                errors = []
                next_sample += args.sample_s
                if sim >= end_sim:
                    break
            time.sleep(min(0.002, max(0.0, next_send - time.monotonic())))
        return rows

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.conn.close()


def summary(rows: list[dict], args: argparse.Namespace) -> dict:
    """What the run shows: memory and queues at the start and the end of the flight (after
    the first tenth, when the caches have filled), the drift's range, the streams' rates."""
    if len(rows) < 4:
        raise SystemExit("soak: too short for a summary (fewer than 4 samples)")
    settled = rows[max(1, len(rows) // 10):]
    rss = [r["rss_kib"] for r in settled]
    rates: dict[str, list[float]] = {}
    for r in rows[1:]:
        for k, v in r["rates_hz"].items():
            rates.setdefault(k, []).append(v)
    sim_h = (rows[-1]["sim_s"] - rows[0]["sim_s"]) / 3600.0
    return {
        "speed": args.speed,
        "hours_simulated": round(sim_h, 3),
        "wall_h": round(rows[-1]["wall_s"] / 3600.0, 3),
        "samples": len(rows),
        "rss_mib_first": round(rows[0]["rss_kib"] / 1024, 1),
        "rss_mib_settled_start": round(rss[0] / 1024, 1),
        "rss_mib_end": round(rss[-1] / 1024, 1),
        "rss_mib_max": round(max(rss) / 1024, 1),
        "rss_growth_mib_per_h": round((rss[-1] - rss[0]) / 1024 / max(sim_h * 0.9, 1e-9), 3),
        "drift_s_min": min(r["drift_s"] for r in rows),
        "drift_s_max": max(r["drift_s"] for r in rows),
        "drift_pct_end": rows[-1]["drift_pct"],
        "rx_queue_b_max": max(r["rx_queue_b"] for r in rows),
        "tx_queue_b_max": max(r["tx_queue_b"] for r in rows),
        "kernel_drops_end": rows[-1]["drops"],
        "fds_min_max": [min(r["fds"] for r in rows), max(r["fds"] for r in rows)],
        "messages_lost": rows[-1]["lost"],
        "offboard_reengaged": rows[-1]["reengaged"],
        "samples_out_of_offboard": sum(1 for r in rows if not r["offboard"]),
        "texts": [t for r in rows for t in r["texts"]][:50],
        "stream_rate_hz_min_max": {k: [min(v), max(v)] for k, v in sorted(rates.items())},
        "track_err_mean_m_max": max((r["track_err_mean_m"] for r in settled if r["track_err_mean_m"] is not None),
                                    default=None),
    }


def plot(rows: list[dict], folder: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    hours = [r["sim_s"] / 3600.0 for r in rows]
    made = []
    for name, key, scale, label in (("soak-memory.png", "rss_kib", 1 / 1024, "resident memory (MiB)"),
                                    ("soak-drift.png", "drift_s", 1000.0, "clock drift (ms of simulated time)")):
        fig, ax = plt.subplots(figsize=(7, 3.2), dpi=100)
        ax.plot(hours, [r[key] * scale for r in rows], lw=1.2)
        ax.set_xlabel("simulated time (h)")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        if key == "rss_kib":
            top = max(r[key] * scale for r in rows)
            ax.set_ylim(0, top * 1.2)
        ax.set_title(f"quadfcu serve --speed {rows and round(rows[-1]['sim_s'] / max(rows[-1]['wall_s'], 1e-9))}: "
                     + label.split(" (")[0])
        fig.tight_layout()
        path = folder / name
        fig.savefig(path)
        plt.close(fig)
        made.append(path)
    return made


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--hours", type=float, default=10.0, help="simulated hours to fly (default 10)")
    p.add_argument("--speed", type=float, default=10.0, help="quadfcu serve --speed (default 10)")
    p.add_argument("--setpoint-hz", type=float, default=20.0, help="setpoints per simulated second (default 20)")
    p.add_argument("--sample-s", type=float, default=10.0, help="wall seconds between samples (default 10)")
    p.add_argument("--out", type=Path, default=None, help="the samples as JSON lines (default: a temporary file)")
    p.add_argument("--plot", type=Path, default=None, metavar="DIR", help="write soak-memory.png and soak-drift.png")
    p.add_argument("--log", type=Path, default=None, metavar="DIR", help="quadfcu serve --log DIR")
    p.add_argument("--json", action="store_true", help="print only the summary, as one JSON object")
    args = p.parse_args(argv)
    for name in ("hours", "speed", "setpoint_hz", "sample_s"):
        value = getattr(args, name)
        if not (math.isfinite(value) and value > 0):
            p.error(f"--{name.replace('_', '-')} must be a number > 0, got {value!r}")
    with tempfile.TemporaryDirectory() as tmp:
        out_path = args.out or Path(tmp) / "soak.jsonl"
        soak = Soak(args, Path(tmp))
        try:
            with out_path.open("w") as out:
                rows = soak.run(out)
        finally:
            soak.close()
        result = summary(rows, args)
        if args.plot is not None:
            result["plots"] = [str(p) for p in plot(rows, args.plot)]
    print(json.dumps(result) if args.json else json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
