"""Full MAVLink SITL speed: flight test 2 flown end to end over UDP in lock-step (or, with
``--case mission``, a waypoint mission flown in AUTO.MISSION).

The emulator (vehicle, flight controller, MAVLink server) and the ground-station client
run in this process and talk over real UDP sockets on loopback through pymavlink's codecs:
telemetry at the emulator's default rates for a ground-station link, setpoints streamed at
50 Hz (position, velocity and acceleration feed-forward, yaw) in offboard, shaping off.
Timed: from arming to the end of the 60 s stream (the emulator's start-up and the kernels'
first load are reported apart). Prints one line per run, then the figures with the
machine's reference loop before and after the runs (``python -m timeit "sum(range(10000))"``,
as ``ab.py`` reads it: on a shared machine a flight's time follows it); with --json the last
line is a JSON object with ``realtime_factor`` (the median over the runs) and ``reference_us``.

The mission case uploads a 9-item mission (takeoff to 10 m, a 40 m square at the 5 m/s
cruise speed with a 1 s hold at each corner, a land) over the mission protocol and flies
it until the landing disarms; its factor is the simulated time flown over the wall time,
from the start command to the disarm, with the same telemetry rates.

    python benchmarks/sitl.py [--runs 5] [--record] [--rates normal|onboard] [--case offboard|mission] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from groundstation.flying import setpoint_source
from groundstation.record import Recorder
from groundstation.sitl import Sitl
from groundstation.trajectory import from_scenario
from sim import scenarios


def one_run(record: bool, rates: str = "normal") -> dict[str, float]:
    scenario = scenarios.paper_test2()
    trajectory = from_scenario(scenario)
    t0 = time.perf_counter()
    with Sitl(scenario, rates=rates) as sitl, tempfile.TemporaryDirectory() as tmp:
        client = sitl.client
        client.set_param("SHP_ENABLE", 0)
        recorder = Recorder(tmp) if record else None
        if recorder is not None:
            client.attach(recorder)
        t_ready = time.perf_counter()
        client.arm()
        stream = client.start_offboard(setpoint_source(trajectory, 50.0), 50.0, duration_s=trajectory.duration_s)
        while not stream.done:
            client.advance(0.5)
        t_end = time.perf_counter()
        received = sum(client.counts.values())
        if recorder is not None:
            recorder.close()
        sent = stream.sent
    flight = t_end - t_ready
    return {"startup_s": t_ready - t0, "flight_s": flight, "realtime_factor": trajectory.duration_s / flight,
            "messages_received": received, "setpoints_sent": sent}


def one_mission_run(record: bool, rates: str = "normal") -> dict[str, float]:
    from pymavlink import mavutil

    from groundstation.missions import Missions
    from groundstation.plans import MissionItem, numbered

    nav = mavutil.mavlink
    t0 = time.perf_counter()
    with Sitl(rates=rates) as sitl, tempfile.TemporaryDirectory() as tmp:
        client = sitl.client
        recorder = Recorder(tmp) if record else None
        if recorder is not None:
            client.attach(recorder)
        client.wait_ready()
        home = client.telemetry.home
        metre_lat = 1.0 / 111_195.0
        metre_lon = metre_lat / math.cos(math.radians(home.latitude_deg))

        def at(north: float, east: float, command: int = nav.MAV_CMD_NAV_WAYPOINT, alt: float = 10.0,
               hold: float = 1.0) -> MissionItem:
            return MissionItem.from_deg(command, home.latitude_deg + north * metre_lat,
                                        home.longitude_deg + east * metre_lon, alt, params=(hold, 0.0, 0.0, 0.0))

        items = numbered([at(0, 0, nav.MAV_CMD_NAV_TAKEOFF, hold=0.0), at(40, 0), at(40, 40), at(0, 40), at(0, 0),
                          at(40, 0), at(40, 40), at(0, 40), at(0, 0, nav.MAV_CMD_NAV_LAND, 0.0, 0.0)])
        with Missions(client) as missions:
            missions.upload(items)
            t_ready = time.perf_counter()
            sim0 = client.vehicle_time_s
            missions.start()
            while client.telemetry.armed or client.vehicle_time_s - sim0 < 5.0:
                client.advance(0.5)
                if client.vehicle_time_s - sim0 > 600.0:
                    raise RuntimeError("the mission did not end within 600 s")
            flown = client.vehicle_time_s - sim0
        t_end = time.perf_counter()
        received = sum(client.counts.values())
        if recorder is not None:
            recorder.close()
    flight = t_end - t_ready
    return {"startup_s": t_ready - t0, "flight_s": flight, "realtime_factor": flown / flight,
            "messages_received": received, "setpoints_sent": 0, "flown_s": flown}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--record", action="store_true", help="also record a tlog and CSV, as quadgcs fly does")
    parser.add_argument("--rates", choices=["normal", "onboard"], default="normal",
                        help="telemetry rates: PX4's ground-station link (default) or its API link")
    parser.add_argument("--case", choices=["offboard", "mission"], default="offboard",
                        help="flight test 2 streamed in offboard (default) or a waypoint mission in AUTO.MISSION")
    parser.add_argument("--json", action="store_true", help="end with a JSON line of the figures")
    args = parser.parse_args()
    from ab import reference_us  # (the machine's state, read as ab.py reads it: the script's folder is on the path)

    run = one_run if args.case == "offboard" else one_mission_run
    run(False)  # warm-up: kernels loaded (or compiled) and cached
    before = reference_us()
    runs = []
    for i in range(args.runs):
        r = run(args.record, args.rates)
        runs.append(r)
        flown = r.get("flown_s", 60.0)
        print(f"run {i + 1}: {flown:.0f} s of flight in {r['flight_s']:.3f} s = {r['realtime_factor']:.1f}x real time "
              f"({r['messages_received']} messages received, {r['setpoints_sent']} setpoints sent; "
              f"start-up {r['startup_s'] * 1000:.0f} ms)")
    after = reference_us()
    factors = [r["realtime_factor"] for r in runs]
    summary = {
        "realtime_factor": statistics.median(factors),
        "realtime_factor_min": min(factors),
        "realtime_factor_max": max(factors),
        "startup_s_median": statistics.median(r["startup_s"] for r in runs),
        "messages_received": runs[-1]["messages_received"],
        "setpoints_sent": runs[-1]["setpoints_sent"],
        "recording": args.record,
        "rates": args.rates,
        "case": args.case,
        "runs": args.runs,
        "reference_us": [before, after],
    }
    print(f"median {summary['realtime_factor']:.1f}x real time (range {min(factors):.1f}-{max(factors):.1f}x); "
          f"reference loop {before:.0f} us before, {after:.0f} us after")
    if args.json:
        print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
