"""A lock-step fleet in one test: ``sitl_fleet(50)`` flying 50 vehicles for 60 s of
simulated time each, every message over real UDP sockets through pymavlink's codecs.

:class:`groundstation.sitl.SitlFleet` (the ``sitl_fleet`` fixture): one lock-step
``FleetServer`` flies every vehicle (one compiled call per step), each vehicle has its own
client on its own loopback port, telemetry at PX4's ground-station-link rates
(``--rates normal``, about 49 messages per second and vehicle), and every client reads
everything sent to it after every step of the shared clock.

The flight (``--case goto``, the default): every vehicle takes off to its own altitude
(3-5 m), flies 10 m north at 20 s (MAV_CMD_DO_REPOSITION) and back at 40 s, until 60 s.
``--case offboard``: each streams 50 Hz position setpoints of a 4 m circle in OFFBOARD
from the start (3,000 setpoints each). Timed: from the first command to the end of the
60 s (the fleet's start, with every client's wait for its vehicle, is reported apart).
Prints one line per run, then the figures; with --json the last line is a JSON object
(``wall_s``: the median over the runs).

    python benchmarks/sitl_fleet.py [--count 50] [--seconds 60] [--runs 1] [--case goto|offboard]
                                    [--commander-hz 100|50] [--profile FILE] [--json]
"""

from __future__ import annotations

import argparse
import cProfile
import json
import math
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from groundstation.client import Setpoint
from groundstation.sitl import SitlFleet

TARGET_WALL_S = 30.0  # 50 vehicles x 60 s, the acceptance figure


def _fly_goto(fleet: SitlFleet, seconds: float) -> None:
    clients = fleet.clients
    for i, uav in enumerate(clients):
        uav.takeoff(3.0 + (i % 5) * 0.5)
        uav.arm()
    for t_turn, north in ((20.0, 10.0), (40.0, 0.0)):
        if fleet.t_s < t_turn <= seconds:
            fleet.advance(t_turn - fleet.t_s)
            for i, uav in enumerate(clients):
                uav.goto(north, 0.0, -(3.0 + (i % 5) * 0.5))
    fleet.advance(max(0.0, seconds - fleet.t_s))


def _fly_offboard(fleet: SitlFleet, seconds: float) -> None:
    for i, uav in enumerate(fleet.clients):
        altitude = 3.0 + (i % 5) * 0.5
        phase = 2.0 * math.pi * i / len(fleet)

        def circle(t: float, altitude: float = altitude, phase: float = phase) -> Setpoint:
            return Setpoint(4.0 * math.cos(0.3 * t + phase) - 4.0 * math.cos(phase),
                            4.0 * math.sin(0.3 * t + phase) - 4.0 * math.sin(phase), -altitude)

        uav.arm()
        uav.start_offboard(circle, 50.0)
    fleet.advance(max(0.0, seconds - fleet.t_s))


CASES = {"goto": _fly_goto, "offboard": _fly_offboard}


def one_run(count: int, seconds: float, case: str, rates: str, commander_hz: int,
            profile: cProfile.Profile | None = None) -> dict[str, float]:
    t0 = time.perf_counter()
    with SitlFleet(count, rates=rates, commander_hz=commander_hz) as fleet:
        t_ready = time.perf_counter()
        sim0 = fleet.t_s
        if profile is not None:
            profile.enable()
        CASES[case](fleet, seconds)
        if profile is not None:
            profile.disable()
        t_end = time.perf_counter()
        flown = fleet.t_s - sim0
        received = sum(sum(c.counts.values()) for c in fleet.clients)
        airborne = sum(1 for c in fleet.clients if c.telemetry.armed and c.telemetry.position.altitude_m > 2.5)
    wall = t_end - t_ready
    return {"wall_s": wall, "startup_s": t_ready - t0, "vehicles": count, "simulated_s": flown,
            "vehicle_seconds_per_wall_s": count * flown / wall, "messages_received": received,
            "messages_per_vehicle_s": received / (count * flown), "airborne_at_end": airborne}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--count", type=int, default=50, help="vehicles (default 50)")
    parser.add_argument("--seconds", type=float, default=60.0, help="simulated seconds each (default 60)")
    parser.add_argument("--runs", type=int, default=1)
    parser.add_argument("--case", choices=sorted(CASES), default="goto",
                        help="take off and fly two gotos (default), or stream 50 Hz setpoints in OFFBOARD")
    parser.add_argument("--rates", choices=["normal", "onboard"], default="normal",
                        help="telemetry rates: PX4's ground-station link (default) or its API link")
    parser.add_argument("--commander-hz", type=int, choices=(100, 50), default=100,
                        help="the commanders' rate: 100 Hz, as one vehicle's (default), or 50 Hz")
    parser.add_argument("--profile", default=None, metavar="FILE",
                        help="cProfile the flights of the runs into FILE (pstats; start-up not included)")
    parser.add_argument("--json", action="store_true", help="end with a JSON line of the figures")
    args = parser.parse_args()
    if args.count < 1 or args.runs < 1 or not args.seconds > 0:
        parser.error("--count and --runs must be at least 1, --seconds above 0")
    from ab import reference_us  # (the machine's state, read as ab.py reads it: the script's folder is on the path)

    one_run(2, 1.0, args.case, args.rates, args.commander_hz)  # warm-up: kernels loaded (or compiled)
    before = reference_us()
    profile = cProfile.Profile() if args.profile else None
    runs = []
    for i in range(args.runs):
        r = one_run(args.count, args.seconds, args.case, args.rates, args.commander_hz, profile)
        runs.append(r)
        print(f"run {i + 1}: {r['vehicles']} vehicles x {r['simulated_s']:.0f} s in {r['wall_s']:.2f} s wall = "
              f"{r['vehicle_seconds_per_wall_s']:.0f} vehicle-seconds per wall second "
              f"({r['messages_received']} messages received, {r['messages_per_vehicle_s']:.1f} per vehicle-second; "
              f"{r['airborne_at_end']} airborne at the end; start-up {r['startup_s']:.2f} s)", flush=True)
    if profile is not None:
        profile.dump_stats(args.profile)
    after = reference_us()
    walls = [r["wall_s"] for r in runs]
    wall = statistics.median(walls)
    summary = {
        "wall_s": wall,
        "wall_s_min": min(walls),
        "wall_s_max": max(walls),
        "vehicles": args.count,
        "simulated_s": runs[-1]["simulated_s"],
        "vehicle_seconds_per_wall_s": args.count * runs[-1]["simulated_s"] / wall,
        "messages_received": runs[-1]["messages_received"],
        "startup_s_median": statistics.median(r["startup_s"] for r in runs),
        "case": args.case,
        "rates": args.rates,
        "commander_hz": args.commander_hz,
        "runs": args.runs,
        "reference_us": [before, after],
        "target_wall_s": TARGET_WALL_S,
        "profiled": args.profile is not None,
    }
    print(f"median {wall:.2f} s wall for {args.count} vehicles x {summary['simulated_s']:.0f} s simulated "
          f"({summary['vehicle_seconds_per_wall_s']:.0f} vehicle-seconds per wall second; "
          f"the 50 x 60 s target is {TARGET_WALL_S:.0f} s); reference loop {before:.0f} us before, "
          f"{after:.0f} us after")
    if args.json:
        print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
