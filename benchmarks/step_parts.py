"""The parts of a lock-step SITL step, each timed hot: alone, in a loop, best of three.

A vehicle and its client (``groundstation.sitl.Sitl``) fly flight test 2 in offboard for
5 s at the default telemetry rates; then each part of what a 20 ms step of
``benchmarks/sitl.py`` does is called on its own many times over, in that state: the
vehicle's 20 ms with a setpoint handled (a position, so that it keeps flying in offboard)
and its two slots, the pieces of a slot (the commander's state and update, the compiled ticks), a
slot's events and streams, the setpoint's decoding and handling on the vehicle, the
client's setpoint and its reading. In a flight each part costs more than here (the step's
Python runs with cold caches): these are the floor of each, to tell where a change can gain.

    python benchmarks/step_parts.py [--calls 20000] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import timeit
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fcu.control import closed_loop
from fcu.mavlink import wire
from fcu.vehicle.simvehicle import DT_S
from groundstation.flying import setpoint_source
from groundstation.sitl import Sitl
from groundstation.trajectory import from_scenario
from sim import scenarios


def parts() -> dict[str, Callable[[], object]]:
    """The parts, by name, on a vehicle in steady offboard flight (its Sitl left open)."""
    scenario = scenarios.paper_test2()
    trajectory = from_scenario(scenario)
    # (the largest pack: the timed loops fly the vehicle for 20 minutes and more, which would
    # empty the default one into a return, out of offboard)
    sitl = Sitl(scenario, param_values={"BAT1_CAPACITY": 100000.0})
    client = sitl.client
    client.set_param("SHP_ENABLE", 0)
    client.arm()
    stream = client.start_offboard(setpoint_source(trajectory, 50.0), 50.0, duration_s=trajectory.duration_s)
    client.advance(5.0)
    stream.stop()  # (the parts below are timed one by one, not as a stream)
    server, v = sitl.server, sitl.vehicle
    link = server.links[0]
    source = setpoint_source(trajectory, 50.0)
    sp = source(5.0)
    # a point to hold (no feed-forward: a velocity would carry the moving target on, into the
    # ground within the timed loops)
    msg = client.mav.set_position_target_local_ned_encode(0, 1, 1, 1, 0, 1.0, 2.0, -3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                                          0.5, 0.0)
    data = bytes(msg.pack(client.mav))
    decoded = wire.parse(link.codec, data)
    assert decoded is not None
    st = v.vehicle_state()

    setpoint = decoded[0]

    def step() -> None:  # what a 20 ms step asks of the vehicle: a setpoint, two slots
        server.handle(link, setpoint)
        v.poke()
        v.advance(0.01)
        v.advance(0.01)


    def ticks() -> None:
        closed_loop.fly_target(v.x, v.vp, v.dp, v.cp, v.cs, v.sh, v.target, v.lim, v.t_s, DT_S, 10, v.ref,
                               v.last_v, v.status, *([v.bat, -1.0] if hasattr(v, "bat") else []))  # (and trees before)

    return {
        "vehicle: 20 ms with a setpoint and its two slots": step,
        "vehicle: the commander's slot (_update_commander)": v._update_commander,
        "vehicle:   its state (vehicle_state)": v.vehicle_state,
        "vehicle:   its update (Commander.update)": lambda: v.commander.update(st),
        "vehicle: the compiled 10 ticks with the call": ticks,
        "vehicle: a slot's events and streams, none due (after_advance)": server.after_advance,
        "vehicle: a setpoint decoded (wire.parse)": lambda: wire.parse(link.codec, data),
        "vehicle: a setpoint handled (handle)": lambda: server.handle(link, decoded[0]),
        "client: the trajectory's sample": lambda: source(5.0),
        "client: a setpoint framed and sent (send_setpoint)": lambda: client.send_setpoint(sp),
        "client: an empty read (pump)": client.pump,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--calls", type=int, default=20000, help="calls per repeat (best of three repeats)")
    parser.add_argument("--json", action="store_true", help="end with a JSON line of the figures (us per call)")
    args = parser.parse_args()
    if args.calls < 1:
        parser.error(f"--calls must be at least 1, got {args.calls}")
    figures = {}
    for name, part in parts().items():
        us = min(timeit.repeat(part, number=args.calls, repeat=3)) / args.calls * 1e6
        figures[name] = us
        print(f"{name:66s} {us:7.2f} us")
    if args.json:
        print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
