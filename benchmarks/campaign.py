"""Campaign speed: the batch kernel's own vehicle-steps per second against the same flights
through Dask (a local cluster of worker processes, one numba thread each), and the wall
time of a whole campaign of flight test 2 (60 s at 1 kHz per flight).

    python benchmarks/campaign.py                  # 2000 flights each way, then 10,000
    python benchmarks/campaign.py --flights 2000 --campaign 0

Prints the figures; nothing is asserted.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

DRAW = {"controller": ["anftsmc", "px4"], "scenario": "paper-test2",
        "mass": {"dist": "uniform", "low": -0.3, "high": 0.3}, "inertia": {"dist": "uniform", "low": -0.3, "high": 0.3},
        "disturbance": "paper", "rotor_limit": 1.8}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--flights", type=int, default=2000,
                        help="flights of the kernel-against-Dask comparison (a whole number of chunks per worker)")
    parser.add_argument("--campaign", type=int, default=10000, help="flights of the whole campaign (0: skip)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--chunk", type=int, default=250)
    args = parser.parse_args()

    from fcu.lab import campaign as camp
    from fcu.lab.flight import DT_S

    spec = camp.spec_from({"flights": args.flights, "seed": 1, "chunk": args.chunk, "draw": DRAW})
    steps = int(round(60.0 / DT_S)) * args.flights
    camp.fly_chunk(spec.to_dict(), [0])  # kernels ready
    t0 = time.perf_counter()
    camp.fly_chunk(spec.to_dict(), list(range(args.flights)))  # one process, numba's threads on every core
    kernel = steps / (time.perf_counter() - t0)
    print(f"batch kernel alone, {args.flights} flights of paper-test2: {kernel / 1e6:.2f} M vehicle-steps/s",
          flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        result = camp.run_campaign(spec, Path(tmp) / "a", workers=args.workers)
        wall = time.perf_counter() - t0
    dask = steps / result.elapsed_s
    print(f"through Dask, {args.workers} workers x 1 thread, the same flights: {dask / 1e6:.2f} M vehicle-steps/s "
          f"({dask / kernel:.0%} of the kernel's; {wall:.1f} s with the cluster's start and stop)", flush=True)
    if args.campaign:
        big = camp.spec_from({"flights": args.campaign, "seed": 2, "chunk": args.chunk, "draw": DRAW})
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            result = camp.run_campaign(big, Path(tmp) / "b", workers=args.workers)
            wall = time.perf_counter() - t0
            rows = result.table.num_rows
        print(f"campaign of {rows} flights of paper-test2 (60 s at 1 kHz): {wall:.0f} s wall "
              f"({wall / 60:.1f} min; {int(round(60.0 / DT_S)) * rows / result.elapsed_s / 1e6:.2f} M vehicle-steps/s)",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
