"""``quadgcs demo``: flight test 2 flown end to end over MAVLink, scored against the paper.

For each uncertainty case an emulator is spawned at flight test 2's initial state (its
disturbance, its mass and inertia error) and this ground station connects to it over UDP on
loopback, in lock-step. Through MAVLink alone, as it would with any autopilot, the ground
station turns reference shaping off (``SHP_ENABLE`` 0: the paper's scenarios fly the
reference as given), asks for LOCAL_POSITION_NED and ATTITUDE at 100 Hz, arms, starts the
50 Hz setpoint stream (position with velocity and acceleration feed-forward, yaw), switches
to offboard on the ground, streams the 60 s of the test, lands and waits for the disarm.
All of that before the first setpoint costs no simulated time, so the flight starts at the
vehicle's t = 0, as the headless ``quadfcu fly paper-test2 --setpoint-rate 50`` does; its
score, computed from the recorded tlog alone (:mod:`groundstation.analysis`), agrees with
that one to well within 0.1 %.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from sim import scenarios
from sim.report import case_label, tables

from .flying import fly_trajectory
from .sitl import Sitl
from .trajectory import from_scenario

SETPOINT_RATE_HZ = 50.0
SCENARIO = "paper-test2"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help=f"where the logs and plots go (default: quadgcs-out/{SCENARIO})")
    p.add_argument("--json", type=Path, default=None, metavar="PATH",
                   help="also write the figures as JSON, shaped as quadfcu fly's")
    p.add_argument("--uncertainty", type=_cases, default=[-0.3, 0.0, 0.3], metavar="LIST",
                   help="mass and inertia error of each case, comma-separated fractions (default -0.3,0,0.3)")
    p.add_argument("--flavor", choices=["px4", "ardupilot"], default="px4", help="the emulator's dialect")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")


def _cases(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected comma-separated fractions") from None
    if not values or any(not -0.9 <= v <= 0.9 for v in values):
        raise argparse.ArgumentTypeError(f"{text!r}: each fraction must lie within -0.9..0.9")
    return values


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    console = Console(highlight=False)
    scenario = scenarios.get(SCENARIO)
    cases: list[float] = args.uncertainty
    out_dir: Path = args.out if args.out is not None else Path("quadgcs-out") / SCENARIO
    trajectory = from_scenario(scenario)
    console.print(f"[bold]quadgcs demo[/]: {scenario.description}, over MAVLink (UDP loopback, lock-step, "
                  f"setpoints at {SETPOINT_RATE_HZ:g} Hz, {args.flavor} dialect)")
    results = []
    t_start = time.perf_counter()
    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.fields[sim]:5.1f} s"),
                  TextColumn("{task.fields[speed]}"), TimeRemainingColumn(), console=console,
                  transient=False) as progress:
        for u in cases:
            label = case_label(u)
            task = progress.add_task(f"{label:>8}", total=scenario.duration_s, sim=0.0, speed="")
            t_case = time.perf_counter()

            def show(elapsed: float, total: float, task=task, t_case=t_case) -> None:
                wall = time.perf_counter() - t_case
                progress.update(task, completed=elapsed, sim=elapsed,
                                speed=f"{elapsed / wall:4.0f}x real time" if wall > 0 else "")

            with Sitl(scenario.replace(uncertainty=u), flavor=args.flavor) as sitl:
                client = sitl.client
                client.set_param("SHP_ENABLE", 0)
                outcome = fly_trajectory(client, trajectory, out_dir, name=f"{SCENARIO}_{_file_label(label)}",
                                         rate_hz=SETPOINT_RATE_HZ, finish="land", on_progress=show,
                                         on_warning=lambda text: console.print(f"[yellow]warning[/]: {text}"))
            results.append((u, label, outcome, time.perf_counter() - t_case))
    wall = time.perf_counter() - t_start
    failed = [label for _, label, o, _ in results if not o.completed]
    if failed:
        console.print(f"[red]the flight did not complete[/] for {', '.join(failed)}")
        return 1
    scored = [(u, label, o.metrics, o.grid) for u, label, o, _ in results if o.metrics and o.grid]
    title = f"ISE (eq 79) - {SCENARIO} over MAVLink, 0-{scenario.duration_s:.0f} s"
    for table in tables(title, [(label, m) for _, label, m, _ in scored], scenario.paper_ise):
        console.print(table)
    files = [p for _, _, o, _ in results for p in (o.tlog, o.csv)]
    if not args.no_plots:
        from sim.plots import plot_all

        files += plot_all([g.columns for *_, g in scored], [label for _, label, _, _ in scored], out_dir, SCENARIO)
    summary = {
        "scenario": SCENARIO,
        "description": scenario.description + ", flown over MAVLink",
        "duration_s": scenario.duration_s,
        "setpoint_rate_hz": SETPOINT_RATE_HZ,
        "rotor_limit_over_hover": None,
        "paper_table3": scenario.paper_ise,
        "cases": [{"uncertainty": u, **m} for u, _, m, _ in scored],
        "timing_s": {"wall": wall, "per_case": [t for *_, t in results]},
        "params_changed": {"SHP_ENABLE": 0},
        "flavor": args.flavor,
    }
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(summary, indent=2) + "\n")
        files.append(args.json)
    flown = scenario.duration_s * len(results)
    console.print(f"flew {flown:.0f} s of flight in {wall:.1f} s ({flown / wall:.0f}x real time); wrote "
                  f"{len(files)} files to {out_dir}" + (f" and {args.json}" if args.json else ""))
    return 0


def _file_label(label: str) -> str:
    return label.replace("%", "pct")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="quadgcs demo", description=__doc__.split("\n\n")[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))
