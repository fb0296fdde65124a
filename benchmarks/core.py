"""Speed of the flight core: closed-loop steps per second (plant RK4 + full controller at 1 kHz).

    python benchmarks/core.py [--json] [--vehicles N] [--seconds S]

Prints the first-run compile time (when the on-disk cache is cold), the single-vehicle
figure on one core and the batch figure (N vehicles with different uncertainties and
disturbances, all cores). Both time the kernel call alone, the best of their repeats.
With --json the last line is a JSON object with ``single_steps_per_s`` and
``batch_vehicle_steps_per_s``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

import numpy as np


def _single_run(s, params, refs, closed_loop, controller, dynamics, metrics):
    from fcu.lab.flight import prepare
    from sim.state import N_S

    x, vp, dp, cp, cs = prepare(s, params)
    sample = np.empty(N_S)
    dynamics.sense(x, vp, sample)
    controller.arm(cp, cs, sample, 0.0, True)
    m = metrics.new_metrics()
    log = np.zeros((0, closed_loop.N_L))
    seen = np.zeros(1, dtype=np.int64)
    t0 = time.perf_counter()
    closed_loop.fly(x, vp, dp, cp, cs, refs, closed_loop.DT_S, m, log, 1, seen)
    return time.perf_counter() - t0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--json", action="store_true", help="end with a JSON line of the figures")
    parser.add_argument("--vehicles", type=int, default=1000, help="batch size (default 1000)")
    parser.add_argument("--seconds", type=float, default=60.0, help="simulated seconds per flight (default 60)")
    parser.add_argument("--repeats", type=int, default=5, help="single-vehicle repeats; the best counts")
    parser.add_argument("--batch-repeats", type=int, default=3, help="batch repeats; the best counts")
    args = parser.parse_args()

    t0 = time.perf_counter()
    from fcu.control import closed_loop, controller
    from fcu.control.params import DEFAULTS
    from fcu.lab.flight import fly_batch, fly_scenario, prepare_batch
    from sim import dynamics, metrics, scenarios
    from sim.disturbance import Disturbance
    from sim.reference import tick_table

    scenario = scenarios.get("paper-test2")
    fly_scenario(scenario, duration_s=0.01)  # compiles (cold cache) or loads (warm cache)
    t_ready = time.perf_counter() - t0
    fly_batch([scenario, scenario], duration_s=0.01)
    t_ready_batch = time.perf_counter() - t0

    refs = tick_table(scenario.reference, args.seconds, closed_loop.DT_S)
    n_steps = len(refs)
    best = min(
        _single_run(scenario, DEFAULTS, refs, closed_loop, controller, dynamics, metrics)
        for _ in range(args.repeats)
    )
    single = n_steps / best

    rng = np.random.default_rng(1)
    kinds = ("none", "paper", "wind", "gusts")
    fleet = [
        scenario.replace(
            uncertainty=float(rng.uniform(-0.3, 0.3)),
            disturbance=Disturbance(
                kind=kinds[i % 4], wind_m_s=tuple(rng.uniform(-3.0, 3.0, 3) * (0, 1, 1, 1)[i % 4]), seed=i
            ),
        )
        for i in range(args.vehicles)
    ]
    # as the single figure: the kernel call alone (the arrays made and the metrics read
    # outside it), the best of the repeats
    t_batch = math.inf
    for _ in range(args.batch_repeats):
        xs, vps, dps, cps, css, refs_b, ms, seen = prepare_batch(fleet, duration_s=args.seconds)
        t1 = time.perf_counter()
        closed_loop.fly_batch(xs, vps, dps, cps, css, refs_b, closed_loop.DT_S, ms, seen)
        t_batch = min(t_batch, time.perf_counter() - t1)
    batch_rate = args.vehicles * n_steps / t_batch
    summaries = [metrics.summary(m) for m in ms]
    stable = sum(1 for m in summaries if m["state_finite"] and m["max_position_error_after_settle_m"] < 0.5)

    cores = os.cpu_count()
    print(f"kernels ready (import + compile or cache load): single {t_ready:.2f} s, batch {t_ready_batch:.2f} s")
    print(f"single vehicle, one core: {single:,.0f} closed-loop steps/s "
          f"({args.seconds:.0f} s flight in {best * 1000:.1f} ms, {n_steps / args.seconds / 1000:.0f} kHz control)")
    print(f"batch of {args.vehicles} vehicles, {cores} cores: {batch_rate:,.0f} vehicle-steps/s "
          f"({batch_rate / single:.2f}x single; {t_batch:.2f} s wall, best of {args.batch_repeats}; "
          f"{stable}/{args.vehicles} within 0.5 m)")
    if args.json:
        print(json.dumps({
            "single_steps_per_s": single,
            "batch_vehicle_steps_per_s": batch_rate,
            "batch_over_single": batch_rate / single,
            "vehicles": args.vehicles,
            "cores": cores,
            "kernels_ready_s": t_ready,
        }))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
