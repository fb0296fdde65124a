"""Fuzzing a flying vehicle: a million random and mutated MAVLink packets, then is it sane?

    python benchmarks/fuzz.py [--packets 1000000] [--seed 0] [--signing] [--json]

The vehicle (its MAVLink server and simulated plant) runs in lock-step in this process and
takes off first; the packets (:class:`tests.faults.Fuzzer`: valid MAVLink 2 framing with
random payloads and the right CRC for known ids, well-formed messages with hostile field
values, wrong CRCs, truncated packets, flipped bits, unknown ids, MAVLink 1, random bytes,
several in one datagram; with ``--signing`` the link signs and also gets packets signed with
another key or a corrupted signature, and hostile ones signed right) go over a real UDP socket
to its link, 16 a millisecond of flight. After every millisecond the plant's state and what goes
into and out of the mixer (the wrench U1, U_phi, U_theta, U_psi and the four rotor speeds) must
be finite. When the fuzz has landed or disarmed it, the ground station takes off again (best
effort), so most of the fuzz meets a flying vehicle.

Printed: packets/s, the packets of each kind, the link's counters (received, bad, unknown,
for another system), exceptions out of the vehicle (a crash of ``quadfcu serve``) with their
first traceback and the datagrams that caused them, steps with a non-finite value, the share
of fuzzed time flown, and whether the vehicle still answers afterwards (a COMMAND_LONG gets its
ACK, heartbeats come).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.faults import Fuzzer, FuzzRig
from tests.lockstep import M

CHUNK = 2_000  # packets between checks that it still flies


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--packets", type=int, default=1_000_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--signing", action="store_true", help="the link signs (a key shared with the ground station)")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = parser.parse_args()
    if args.packets <= 0:
        parser.error("--packets must be > 0")

    key = bytes(range(32)) if args.signing else None
    rig = FuzzRig(key=key)
    rig.take_off()
    fuzzer = Fuzzer(args.seed, key=key)
    takeoffs = 1
    t0 = time.perf_counter()
    done = 0
    while done < args.packets:
        n = min(CHUNK, args.packets - done)
        rig.feed(fuzzer.packet()[1] for _ in range(n))
        done += n
        if not (rig.vehicle.armed and not rig.vehicle.on_ground):
            try:
                rig.take_off()
                takeoffs += 1
            except Exception:  # refused in the state the fuzz left (a failure injected, a mode): go on
                pass
        if not args.json:
            print(f"\r{done:,} packets, {done / (time.perf_counter() - t0):,.0f}/s", end="", file=sys.stderr)
    elapsed = time.perf_counter() - t0
    if not args.json:
        print(file=sys.stderr)

    # does it still answer?
    rig.rig.gcs.take("HEARTBEAT")
    ack = rig.rig.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    rig.rig.step(2.0)
    heartbeats = len(rig.rig.gcs.take("HEARTBEAT"))
    stats = rig.rig.link.stats
    crashes = Counter(f"{c.error} at {c.where}" for c in rig.errors)
    figures = {
        "packets": done,
        "seconds": elapsed,
        "packets_per_s": done / elapsed,
        "signing": bool(key),
        "kinds": dict(sorted(fuzzer.counts.items())),
        "link": {"received": stats.received, "bad": stats.bad, "unknown": stats.unknown,
                 "for_another_system": stats.dropped_foreign, "overflow": stats.overflow},
        "crashes": dict(crashes),
        "nonfinite_steps": rig.nonfinite_steps,
        "stayed_finite": rig.nonfinite_steps == 0 and rig.finite(),
        "simulated_s": rig.ticks / 1000.0,
        "flown_share": rig.airborne_ticks / rig.ticks if rig.ticks else math.nan,
        "takeoffs": takeoffs,
        "answers_afterwards": ack is not None and ack.result == M.MAV_RESULT_ACCEPTED,
        "heartbeats_in_2_s_afterwards": heartbeats,
    }
    rig.close()
    if args.json:
        print(json.dumps(figures, indent=2))
    else:
        print(f"{done:,} packets in {elapsed:.1f} s: {figures['packets_per_s']:,.0f} packets/s "
              f"({figures['simulated_s']:.1f} s of flight, {figures['flown_share']:.0%} of it airborne, "
              f"{takeoffs} takeoffs){', signed link' if key else ''}")
        print("kinds: " + ", ".join(f"{k} {v:,}" for k, v in figures["kinds"].items()))
        print(f"link: {stats.received:,} received, {stats.bad:,} bad, {stats.unknown:,} unknown, "
              f"{stats.dropped_foreign:,} for another system, {stats.overflow:,} overflow")
        print(f"stayed finite (plant, wrench, rotor speeds): {figures['stayed_finite']} "
              f"({rig.nonfinite_steps} non-finite steps)")
        print(f"answers afterwards: COMMAND_ACK {'yes' if figures['answers_afterwards'] else 'NO'}, "
              f"{heartbeats} heartbeats in 2 s")
        if crashes:
            print(f"CRASHES ({sum(crashes.values())}):")
            for error, count in crashes.most_common():
                print(f"  {count} x {error}")
            shown = set()
            for crash in rig.errors:  # the first of each kind, with the datagrams of its step
                if crash.where in shown:
                    continue
                shown.add(crash.where)
                print(crash.traceback)
                print("datagrams of that step:")
                for d in crash.datagrams:
                    print("  " + d.hex())
        else:
            print("crashes: none")
    return 1 if crashes or not figures["stayed_finite"] or not figures["answers_afterwards"] else 0


if __name__ == "__main__":
    sys.exit(main())
