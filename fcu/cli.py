"""``quadfcu``: the vehicle side.

    quadfcu fly SCENARIO [options]   fly a scenario headless, lock-step; print ISE tables,
                                     write CSV logs, PNG plots and (optionally) JSON
    quadfcu scenarios                list the scenarios
    quadfcu params                   list the declared controller parameters
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from sim import scenarios as scenario_mod
from sim.disturbance import KINDS, Disturbance
from sim.errors import ConfigError

from .control.closed_loop import LOG_UNITS, L
from .control.controller import CONTROLLER_NAMES, CONTROLLERS, Status
from .control.params import DEFAULTS, SPEC_BY_NAME, SPECS, ParamSet
from .presets import PRESETS, preset_values

EXAMPLES = """\
examples:
  quadfcu fly paper-test2 --uncertainty=-0.3,0,0.3
  quadfcu fly paper-test2 --rotor-limit 1.8 --out results/limited --json results/limited.json
  quadfcu fly paper-test1 --param POS_RATE_HZ=250
  quadfcu fly yaw --disturbance gusts --seed 3
  quadfcu compare paper-test2 --rotor-limit 1.8 --json results/compare.json
  quadfcu fly paper-test2 --rotor-limit 1.8 --gains tuned
  quadfcu tune anftsmc paper-test2 --budget 600 --seed 0 --out tuned/

--uncertainty takes a comma-separated list of fractions (or percentages) by which the
plant's m, J_x, J_y, J_z are scaled; write it with '=' so that a leading minus is not
read as an option: --uncertainty=-0.3,0,0.3 or --uncertainty=-30%,0%,30%.
"""


def _fraction(text: str) -> float:
    t = text.strip()
    try:
        value = float(t[:-1]) / 100.0 if t.endswith("%") else float(t)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a fraction or percentage: {text!r}") from None
    return value


def _uncertainties(text: str) -> list[float]:
    parts = [p for p in text.split(",") if p.strip()]
    if not parts:
        raise argparse.ArgumentTypeError("give at least one uncertainty, e.g. --uncertainty=-0.3,0,0.3")
    values = [_fraction(p) for p in parts]
    for v in values:
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"uncertainty must be finite, got {v!r}")
        if v <= -1.0:
            raise argparse.ArgumentTypeError(
                f"uncertainty {v:+.0%} is at or below -100%: mass and inertia would vanish or turn negative"
            )
    return values


def _number(text: str, strictly_positive: bool) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    ok = math.isfinite(v) and (v > 0.0 if strictly_positive else v >= 0.0)
    if not ok:
        bound = ">" if strictly_positive else ">="
        raise argparse.ArgumentTypeError(f"must be a finite number {bound} 0, got {text!r}")
    return v


def _positive(text: str) -> float:
    return _number(text, True)


def _non_negative(text: str) -> float:
    return _number(text, False)


def _requirement(text: str) -> tuple[tuple[str, float], ...]:
    """``--require``: 'paper' (Table 3's column for the proposed controller, psi 0.070) or
    AXIS=ISE pairs, comma-separated, e.g. z=0.0272,psi=0.07."""
    from sim.report import AXES

    from .lab.tune import PAPER_REQUIREMENT

    if text.strip() == "paper":
        return PAPER_REQUIREMENT
    out: dict[str, float] = {}
    for part in text.split(","):
        axis, sep, value = part.strip().partition("=")
        if not sep or axis not in AXES:
            raise argparse.ArgumentTypeError(
                f"a requirement is AXIS=ISE with AXIS one of {', '.join(AXES)} (or the word 'paper'), got {part!r}")
        out[axis] = _number(value, True)
    return tuple(out.items())


def _range(text: str) -> dict[str, object]:
    low, sep, high = text.partition(":")
    try:
        lo, hi = float(low), float(high if sep else low)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LOW:HIGH (or one number), got {text!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
        raise argparse.ArgumentTypeError(f"expected finite LOW <= HIGH, got {text!r}")
    return {"dist": "uniform", "low": lo, "high": hi}


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number of at least 1, got {value}")
    return value


def _param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    name = name.strip().upper()
    if name not in SPEC_BY_NAME:
        raise argparse.ArgumentTypeError(f"unknown parameter {name!r} (see 'quadfcu params')")
    try:
        return name, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"parameter {name}: not a number: {value!r}") from None


def _vector3(text: str) -> tuple[float, float, float]:
    try:
        parts = tuple(float(p) for p in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected three numbers X,Y,Z, got {text!r}") from None
    if len(parts) != 3 or not all(math.isfinite(p) for p in parts):
        raise argparse.ArgumentTypeError(f"expected three finite numbers X,Y,Z, got {text!r}")
    return parts  # type: ignore[return-value]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="quadfcu",
        description="quadfcu: a quadrotor flight-controller emulator (BSMC position + ANFTSMC attitude).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    fly = sub.add_parser(
        "fly",
        help="fly a scenario headless and lock-step; print ISE tables, write CSV, PNG plots and JSON",
        description="Fly a scenario headless in lock-step (1 kHz control, RK4 plant), once per "
        "uncertainty case. Prints the ISE per axis beside the paper's Table 3 where the paper has "
        "figures, and writes a CSV log per case and PNG plots of all cases into --out.",
        epilog=EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_flight_options(fly)
    fly.add_argument("--controller", choices=sorted(CONTROLLERS), default="anftsmc",
                     help="the control laws (CTL_TYPE): anftsmc, the paper's BSMC-ANFTSMC (default); px4, the "
                     "PX4-style cascade; bs, ismc, 2smc, gftsmc, the laws the paper compares with")
    fly.add_argument("--no-csv", action="store_true", help="skip the CSV logs")

    comp = sub.add_parser(
        "compare",
        help="fly every controller on the same scenario and cases; print them side by side with Table 3",
        description="Fly each controller of the table (CTL_TYPE) on the same scenario, uncertainty cases and "
        "disturbance, as 'fly' does; print ISE per axis, the chattering (the commanded wrench's total variation "
        "per second), the largest tilt and the failsafe per controller and case, beside the paper's Table 3 "
        "(proposed, 2-SMC, GFTSMC) for paper-test2; write overlaid plots of the controllers' first case and, with "
        "--json, the figures with a 'controller' field per case.",
    )
    _add_flight_options(comp)
    comp.add_argument("--controllers", type=_controllers, default=sorted(CONTROLLERS, key=CONTROLLERS.get),
                      metavar="LIST", help=f"comma-separated controllers (default: all: "
                      f"{','.join(sorted(CONTROLLERS, key=CONTROLLERS.get))})")
    tune = sub.add_parser(
        "tune",
        help="tune a controller's gains on a scenario the paper's way (ACO_R, or differential evolution)",
        description="Search a controller's gains (fcu.lab.tune.SPACES) on a scenario's uncertainty cases with its "
        "disturbance, minimising the paper's cost (ISE plus the maximum overshoot: per axis its worst case, weighted "
        "by Table 3's figures, summed over x, y, z, psi) under constraints (rotor limit, tilt at most 50 deg, no "
        "failsafe, no divergence), which every case must also keep when flown again with sensor noise "
        "(--robust-noise); --seed seeds the optimiser and the gusts (the sensor noise of case j has seed j for "
        "every candidate). Prints "
        "the cost and the ISE before and after; writes the tuned gains as a QGroundControl .params file (for "
        "--params, serve --params and quadgcs params load), a convergence plot and, with --json, the figures.",
    )
    tune.add_argument("controller", choices=sorted(CONTROLLERS), help="the controller whose gains are searched")
    _add_flight_options(tune)
    tune.set_defaults(rotor_limit=1.8)
    tune.add_argument("--method", choices=["aco-r", "de"], default="aco-r",
                      help="aco-r: ant colony optimisation for continuous domains, the paper's (default); de: "
                      "differential evolution")
    tune.add_argument("--budget", type=_positive_int, default=3000, metavar="N",
                      help="candidate gain sets to fly, each on every case (default 3000)")
    tune.add_argument("--robust-noise", type=_non_negative, default=1.0, metavar="K",
                      help="fly every case a second time with sensor noise K (the scale of --noise); those flights "
                      "must keep the constraints, their ISE does not count (default 1; 0: no such flights)")
    tune.add_argument("--require", type=_requirement, default=(), metavar="SPEC",
                      help="hard requirements the search meets before it minimises the cost: the most ISE any "
                      "case may have per axis, as AXIS=ISE pairs (z=0.0272,psi=0.07) or 'paper' (Table 3's "
                      "column for the proposed controller, psi 0.070), as the shipped presets are tuned "
                      "(default: none)")
    tune.add_argument("--workers", type=_positive_int, default=None, metavar="N",
                      help="fly each generation on a local Dask cluster of N worker processes (the campaign "
                      "engine; default: the batch kernel in this process, on every core)")
    tune.add_argument("--scheduler", default=None, metavar="ADDRESS",
                      help="fly each generation on the Dask cluster whose scheduler is at ADDRESS")
    camp = sub.add_parser(
        "campaign",
        help="a Monte Carlo campaign on Dask: thousands of flights drawn over controllers, uncertainty, "
        "disturbances, initial states, rotor limits and motor lag; one Parquet row per flight",
        description="Fly a Monte Carlo campaign (fcu.lab.campaign): flights drawn as the TOML spec says (or the "
        "options, which take precedence), in chunks through the batch kernel on Dask workers (a local cluster of "
        "--workers processes, or --scheduler ADDRESS). Writes DIR/flights.parquet (one row per flight: its inputs "
        "and every metric), DIR/summary.json and summary plots. Chunks are written as they finish: a second run "
        "with the same spec and --out flies only what is missing.",
    )
    camp.add_argument("spec", nargs="?", type=Path, default=None, help="the campaign spec (TOML); optional")
    camp.add_argument("--out", type=Path, default=None, metavar="DIR", help="output folder (default: quadfcu-out/"
                      "campaign-SEED)")
    camp.add_argument("--scheduler", default=None, metavar="ADDRESS",
                      help="a running Dask scheduler, e.g. tcp://10.0.0.5:8786 (default: a local cluster)")
    camp.add_argument("--workers", type=_positive_int, default=2, metavar="N",
                      help="worker processes of the local cluster (default 2, one numba thread each)")
    camp.add_argument("--flights", type=_positive_int, default=None, metavar="N", help="how many flights")
    camp.add_argument("--seed", type=int, default=None, help="the campaign's seed")
    camp.add_argument("--chunk", type=_positive_int, default=None, metavar="N", help="flights per Dask task")
    camp.add_argument("--duration", type=_positive, default=None, metavar="S", help="fly the first S seconds")
    camp.add_argument("--gains", choices=PRESETS, default=None, help="gain preset (paper or tuned)")
    camp.add_argument("--controllers", type=_controllers, default=None, metavar="LIST",
                      help="controllers drawn from, e.g. anftsmc,px4")
    camp.add_argument("--scenario", default=None, help="the scenario flown")
    camp.add_argument("--mass", type=_range, default=None, metavar="LOW:HIGH",
                      help="mass uncertainty drawn uniformly, fractions, e.g. --mass=-0.3:0.3")
    camp.add_argument("--inertia", type=_range, default=None, metavar="LOW:HIGH",
                      help="inertia uncertainty drawn uniformly, fractions")
    camp.add_argument("--disturbance", type=lambda t: [k.strip() for k in t.split(",") if k.strip()], default=None,
                      metavar="LIST", help=f"disturbance kinds drawn from ({', '.join(KINDS)})")
    camp.add_argument("--rotor-limit", type=_non_negative, default=None, metavar="K",
                      help="rotor limit, x hover (0: unlimited; the spec's default 1.8)")
    camp.add_argument("--motor-tau", type=_range, default=None, metavar="LOW:HIGH", help="motor lag drawn, s")
    camp.add_argument("--no-plots", action="store_true", help="skip the summary plots")
    serve = sub.add_parser(
        "serve",
        help="run a simulated vehicle whose flight controller speaks MAVLink like PX4 SITL",
        description="Serve a simulated quadrotor over MAVLink (UDP and serial), as PX4 SITL does.",
    )
    from .serve import add_arguments

    add_arguments(serve)
    sub.add_parser("scenarios", help="list the scenarios")
    params = sub.add_parser("params", help="list the parameters with default, unit, range and meaning")
    params.add_argument("--markdown", action="store_true", help="as a Markdown table (as in docs/mavlink.md)")
    return parser


def _add_flight_options(p: argparse.ArgumentParser) -> None:
    """The options of a headless flight, shared by ``fly``, ``compare`` and ``tune``."""
    p.add_argument("scenario", help=f"one of: {', '.join(scenario_mod.SCENARIOS)}")
    p.add_argument(
        "--uncertainty", type=_uncertainties, default=None, metavar="LIST",
        help="comma-separated fractions scaling the plant's m and J, e.g. --uncertainty=-0.3,0,0.3 "
        "(default: -0.3,0,0.3 for paper-test2, 0 otherwise)",
    )
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="output folder for CSV logs and PNG plots (default: quadfcu-out/SCENARIO)")
    p.add_argument("--json", type=Path, default=None, metavar="PATH",
                   help="also write the figures as JSON: {'cases': [{'uncertainty', 'ise': {x,y,z,psi}, ...}]}")
    p.add_argument("--setpoint-rate", type=_positive, default=None, metavar="HZ",
                   help="sample the reference at HZ as a ground station streaming setpoints would, held to "
                   "first order with its velocity and acceleration feed-forward (default: every tick)")
    p.add_argument("--rotor-limit", type=_non_negative, default=0.0, metavar="K",
                   help="rotor speed limit as a multiple of the nominal hover speed (about 648 rad/s); the "
                   "minimum becomes 0.15x hover. 0 (default): the paper's unlimited rotors")
    p.add_argument("--motor-tau", type=_non_negative, default=0.0, metavar="S",
                   help="first-order motor time constant in s (default 0: rotors follow at once)")
    p.add_argument("--disturbance", choices=KINDS, default=None,
                   help="replace the scenario's disturbance (paper: eqs 77-78)")
    p.add_argument("--wind", type=_vector3, default=(0.0, 0.0, 0.0), metavar="X,Y,Z",
                   help="wind velocity m/s (world north-west-up) for --disturbance wind or gusts")
    p.add_argument("--seed", type=int, default=0, help="seed of the random gusts and sensor noise")
    p.add_argument("--noise", type=_non_negative, default=0.0, metavar="K",
                   help="sensor noise scale: K x (1 cm, 2 cm/s, 0.2 deg, 1 deg/s) standard deviations")
    p.add_argument("--literal-x4", action="store_true",
                   help="paper-test2: keep the fourth x piece as printed (-2.5 - 0.1 t, jumps at 35 s)")
    p.add_argument("--paper-literal", action="store_true",
                   help="the paper's controller literally: large-error safety off, unbounded adaptation")
    p.add_argument("--gains", choices=PRESETS, default="paper",
                   help="gain preset: paper (Table 2's, and the declared gains of the other controllers; default) or "
                   "tuned (what 'quadfcu tune CONTROLLER paper-test2' found, rotor limit 1.8)")
    p.add_argument("--params", type=Path, default=None, metavar="FILE",
                   help="parameters from a QGroundControl .params file (as 'quadfcu tune' writes), over --gains")
    p.add_argument("--param", type=_param, action="append", default=[], metavar="NAME=VALUE",
                   help="set a controller parameter (repeatable, over --params; see 'quadfcu params')")
    p.add_argument("--duration", type=_positive, default=None, metavar="S", help="fly only the first S seconds")
    p.add_argument("--log-rate", type=_positive, default=100.0, metavar="HZ",
                   help="rows per second in the CSV logs and plots (default 100; 1000 logs every tick)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")


def _scenario_from(args: argparse.Namespace):
    if args.scenario == "paper-test2":
        scenario = scenario_mod.paper_test2(literal=args.literal_x4)
    else:
        if args.literal_x4:
            raise ConfigError("--literal-x4 applies to paper-test2 only")
        scenario = scenario_mod.get(args.scenario)
    if args.disturbance is not None:
        scenario = scenario.replace(disturbance=Disturbance(kind=args.disturbance, wind_m_s=args.wind, seed=args.seed))
    vehicle = scenario.vehicle
    if args.rotor_limit:
        if args.rotor_limit <= 1.0:
            raise ConfigError(f"--rotor-limit {args.rotor_limit:g}: the limit must exceed the hover speed (K > 1)")
        vehicle = vehicle.with_rotor_limits(args.rotor_limit)
    if args.motor_tau or args.noise:
        import dataclasses

        vehicle = dataclasses.replace(vehicle.with_sensor_noise(args.noise), motor_tau_s=args.motor_tau)
    return scenario.replace(vehicle=vehicle)


def _controllers(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in CONTROLLERS]
    if not names or unknown:
        raise argparse.ArgumentTypeError(f"unknown controller {unknown[0]!r} (one of: {', '.join(CONTROLLERS)})"
                                         if unknown else "no controller named")
    return names


def _params_from(args: argparse.Namespace, scenario, controller: str | None = None) -> ParamSet:
    params = DEFAULTS.matching(scenario.vehicle)
    if args.paper_literal:
        params = params.replace(SAF_ENABLE=0, ATT_BOUNDED=0)
    name = controller or args.controller
    params = params.replace(CTL_TYPE=CONTROLLERS[name], **preset_values(args.gains, name))
    if args.params is not None:
        from .paramfile import read_params_file

        values = {line.name: line.value for line in read_params_file(args.params)}
        if controller is not None:  # one controller of several (compare): the file does not choose it
            values.pop("CTL_TYPE", None)
        params = params.replace(**values)
    if args.param:
        params = params.replace(**dict(args.param))
    return params


def _write_json(path: Path, data: dict) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2) + "\n")
    return path


def _columns(log: np.ndarray) -> dict[str, np.ndarray]:
    return {m.name: log[:, int(m)] for m in L}


def _write_csv(path: Path, log: np.ndarray) -> None:
    header = ",".join(f"{m.name.lower()}_{LOG_UNITS[m.name].replace(' ', '').replace('/', '_per_')}" for m in L)
    with path.open("w", buffering=1 << 20) as fh:
        fh.write(header + "\n")
        np.savetxt(fh, log, delimiter=",", fmt="%.9g")


def _status_names(status) -> list[str]:
    return [flag.name for flag in type(status) if flag in status and flag.name]


def _print_tables(scenario, results, console) -> None:
    from sim.report import case_label, tables

    title = f"ISE (eq 79) - {scenario.name}, 0-{results[0].log[-1, L.T]:.0f} s"
    for table in tables(title, [(case_label(r.uncertainty), r.metrics) for r in results], scenario.paper_ise):
        console.print(table)


def _default_cases(args: argparse.Namespace, scenario) -> list[float]:
    if args.uncertainty is not None:
        return args.uncertainty
    return [-0.3, 0.0, 0.3] if scenario.name == "paper-test2" else [0.0]


def cmd_compare(args: argparse.Namespace) -> int:
    from rich.console import Console

    from sim.report import case_label
    from sim.scenarios import PAPER_TABLE3_ALL

    from .lab.compare import compare, tables
    from .lab.flight import DT_S, fly_scenario

    console = Console(highlight=False)
    scenario = _scenario_from(args)
    cases = _default_cases(args, scenario)
    out_dir = args.out if args.out is not None else Path("quadfcu-out") / f"{scenario.name}-compare"
    out_dir.mkdir(parents=True, exist_ok=True)
    fly_scenario(scenario, _params_from(args, scenario, args.controllers[0]), duration_s=0.01)  # kernels ready
    t0 = time.perf_counter()
    flown = compare(scenario, args.controllers, cases, lambda name: _params_from(args, scenario, name),
                    log_every=max(1, int(round(1.0 / (args.log_rate * DT_S)))), setpoint_rate_hz=args.setpoint_rate,
                    duration_s=args.duration, noise_seed=args.seed)
    elapsed = time.perf_counter() - t0
    paper = PAPER_TABLE3_ALL if scenario.paper_ise is not None and scenario.name == "paper-test2" else None
    console.print(f"[bold]{scenario.name}[/]: {scenario.description}")
    for t in tables(f"ISE (eq 79) by controller - {scenario.name}", flown, paper):
        console.print(t)
    files: list[Path] = []
    if not args.no_plots:
        from sim.plots import plot_all

        shown = 0.0 if 0.0 in cases else cases[0]  # the nominal case, where flown
        first = [f for f in flown if f.result.uncertainty == shown]
        files += plot_all([_columns(f.result.log) for f in first], [f.controller for f in first], out_dir,
                          f"{scenario.name}_{case_label(shown).replace('%', 'pct')}")
    summary = {
        "scenario": scenario.name,
        "description": scenario.description,
        "controllers": list(args.controllers),
        "paper_table3": paper,
        "cases": [{"controller": f.controller, "uncertainty": f.result.uncertainty, **f.result.metrics,
                   "status_seen": _status_names(f.result.status_seen)} for f in flown],
        "timing_s": {"simulation": elapsed},
    }
    if args.json is not None:
        files.append(_write_json(args.json, summary))
    console.print(f"{len(flown)} flights in {elapsed:.2f} s; wrote {len(files)} files to {out_dir}")
    return 0


def cmd_fly(args: argparse.Namespace) -> int:
    from rich.console import Console

    from sim.report import case_label

    from .lab.flight import DT_S, fly_scenario

    console = Console(highlight=False)
    scenario = _scenario_from(args)
    params = _params_from(args, scenario)
    cases = _default_cases(args, scenario)
    out_dir = args.out if args.out is not None else Path("quadfcu-out") / scenario.name
    out_dir.mkdir(parents=True, exist_ok=True)
    log_every = max(1, int(round(1.0 / (args.log_rate * DT_S))))
    t_start = time.perf_counter()
    fly_scenario(scenario, params, duration_s=0.01, setpoint_rate_hz=args.setpoint_rate)  # compile/load kernels
    t_ready = time.perf_counter()
    results = []
    sim_time = 0.0
    for u in cases:
        t0 = time.perf_counter()
        r = fly_scenario(scenario.replace(uncertainty=u), params, setpoint_rate_hz=args.setpoint_rate,
                         log_every=log_every, duration_s=args.duration, noise_seed=args.seed)
        sim_time += time.perf_counter() - t0
        results.append(r)
    console.print(f"[bold]{scenario.name}[/]: {scenario.description}")
    _print_tables(scenario, results, console)
    files = []
    for r in results if not args.no_csv else []:
        path = out_dir / f"{scenario.name}_{case_label(r.uncertainty).replace('%', 'pct')}.csv"
        _write_csv(path, r.log)
        files.append(path)
    if not args.no_plots:
        from sim.plots import plot_all

        files += plot_all([_columns(r.log) for r in results], [case_label(r.uncertainty) for r in results],
                          out_dir, scenario.name)
    for r in results:
        if not r.metrics["state_finite"]:
            console.print(f"[red]warning[/]: case {case_label(r.uncertainty)}: the state stopped being finite")
        if Status.SAMPLE_INVALID in r.status_seen:
            console.print(f"[red]warning[/]: case {case_label(r.uncertainty)}: invalid sensor samples were received"
                          + (", the failsafe engaged" if Status.FAILSAFE in r.status_seen else ""))
    controller = CONTROLLER_NAMES[int(params["CTL_TYPE"])]
    summary = {
        "scenario": scenario.name,
        "description": scenario.description,
        "duration_s": float(results[0].log[-1, L.T] + DT_S * log_every) if len(results[0].log) else 0.0,
        "setpoint_rate_hz": args.setpoint_rate,
        "rotor_limit_over_hover": args.rotor_limit or None,
        "paper_table3": scenario.paper_ise,
        "cases": [
            {"uncertainty": r.uncertainty, "controller": controller, **r.metrics,
             "status_seen": _status_names(r.status_seen)}
            for r in results
        ],
        "timing_s": {"load_or_compile": t_ready - t_start, "simulation": sim_time},
        "params_changed": {k: v for k, v in params.items() if v != DEFAULTS[k]},
    }
    if args.json is not None:
        files.append(_write_json(args.json, summary))
    console.print(
        f"simulation {sim_time * 1000:.0f} ms for {len(results)} case(s); kernels ready in "
        f"{t_ready - t_start:.2f} s; wrote {len(files)} files to {out_dir}"
        + (f" and {args.json}" if args.json else "")
    )
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
    from rich.table import Table

    from sim.report import AXES, case_label

    from .lab.flight import fly_scenario
    from .lab.tune import FEASIBLE, INFEASIBLE, MISSES, Cost, params_text, plot_convergence, tune

    console = Console(highlight=False)
    scenario = _scenario_from(args)
    base = _params_from(args, scenario, args.controller)
    cases = [scenario.replace(uncertainty=u) for u in _default_cases(args, scenario)]
    out_dir = args.out if args.out is not None else Path("quadfcu-out") / f"tune-{args.controller}-{scenario.name}"
    out_dir.mkdir(parents=True, exist_ok=True)
    fly_scenario(scenario, base, duration_s=0.01)  # kernels ready
    t0 = time.perf_counter()
    with Progress(TextColumn("tuning {task.fields[name]}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("best {task.fields[best]}"), TimeElapsedColumn(), console=console,
                  transient=True) as bar:
        task = bar.add_task("tune", total=args.budget, name=args.controller, best="-")
        best = [math.inf]

        def progress(spent: int, cost: float) -> None:
            best[0] = min(best[0], cost)
            bar.update(task, completed=min(spent, args.budget), best=f"{best[0]:.4g}")

        with contextlib.ExitStack() as stack:
            evaluate = None
            if args.workers is not None or args.scheduler is not None:
                from .lab.campaign import dask_client
                from .lab.tune import dask_evaluator

                client = stack.enter_context(dask_client(args.scheduler, args.workers or 2))
                evaluate = dask_evaluator(client, args.duration)
            try:
                result = tune(args.controller, cases, base, method=args.method, budget=args.budget, seed=args.seed,
                              cost=Cost(noise=args.robust_noise, require=args.require), duration_s=args.duration,
                              progress=progress, evaluate=evaluate)
            except ValueError as exc:  # the optimiser's refusal (a budget too small): a message, not a traceback
                raise ConfigError(f"tune: {exc}") from None
    elapsed = time.perf_counter() - t0
    console.print(f"[bold]{args.controller}[/] on {scenario.name} ({len(cases)} cases, rotor limit "
                  f"{args.rotor_limit:g}x hover): cost {result.start_cost:.4f} -> {result.best_cost:.4f} "
                  f"({result.improvement:.1%} lower), {result.evaluations} candidates by {args.method}, seed "
                  f"{args.seed}, in {elapsed:.0f} s")
    if args.require:
        spec = ", ".join(f"{a} {v:g}" for a, v in args.require)
        console.print(f"requirements (the most ISE per axis in every case: {spec}): "
                      + ("met" if result.best_standing == FEASIBLE else "[bold red]not met[/]"
                         + (" (no candidate that keeps the constraints was found)"
                            if result.best_standing == INFEASIBLE else "")))
    elif result.best_standing == INFEASIBLE:
        console.print("[bold red]no candidate that keeps the constraints was found[/]")
    table = Table(title="ISE (eq 79) before and after")
    table.add_column("gains")
    table.add_column("case")
    for a in AXES:
        table.add_column(a, justify="right")
    table.add_column("max tilt [deg]", justify="right")
    for label, flights in (("start", result.start_flights), ("tuned", result.best_flights)):
        for case, (metrics, _) in zip(cases, flights):
            table.add_row(label, case_label(case.uncertainty), *(f"{metrics['ise'][a]:.4f}" for a in AXES),
                          f"{math.degrees(metrics['max_tilt_rad']):.1f}")
    console.print(table)
    stem = f"{args.controller}-{scenario.name}"
    params_path = out_dir / f"{stem}.params"
    params_path.write_text(params_text(result, [
        f"quadfcu tune {args.controller} {scenario.name}: {args.method}, budget {args.budget}, seed {args.seed}, "
        f"rotor limit {args.rotor_limit:g}x hover, cases {', '.join(case_label(c.uncertainty) for c in cases)}",
        f"cost (per axis the worst case of ISE + overshoot, weighted) {result.start_cost:.6g} -> "
        f"{result.best_cost:.6g}"]))
    files = [params_path, plot_convergence([result], out_dir / f"{stem}-convergence.png")]
    if args.json is not None:
        summary = {
            "controller": args.controller, "scenario": scenario.name, "method": args.method, "seed": args.seed,
            "budget": args.budget, "evaluations": result.evaluations, "rotor_limit_over_hover": args.rotor_limit,
            "start_cost": result.start_cost, "best_cost": result.best_cost, "improvement": result.improvement,
            "history": result.history, "tuned": result.tuned_values(),
            "require": dict(args.require),
            "standing": {FEASIBLE: "feasible", MISSES: "misses a requirement",
                         INFEASIBLE: "breaks a constraint"}[result.best_standing],
            "cases": [{"uncertainty": c.uncertainty, "gains": label, **m, "status_seen": _status_names(st)}
                      for label, flights in (("start", result.start_flights), ("tuned", result.best_flights))
                      for c, (m, st) in zip(cases, flights)],
            "timing_s": {"tuning": elapsed},
        }
        files.append(_write_json(args.json, summary))
    console.print(f"wrote {', '.join(str(f) for f in files)}")
    return 0


def cmd_campaign(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
    from rich.table import Table

    from sim.report import AXES

    from .lab import campaign as camp

    console = Console(highlight=False)
    data = camp.read_spec_file(args.spec) if args.spec is not None else {}
    draw = dict(data.get("draw", {}))
    for key, value in (("flights", args.flights), ("seed", args.seed), ("chunk", args.chunk),
                       ("duration_s", args.duration), ("gains", args.gains)):
        if value is not None:
            data[key] = value
    for key, value in (("controller", args.controllers), ("scenario", args.scenario), ("mass", args.mass),
                       ("inertia", args.inertia), ("disturbance", args.disturbance),
                       ("rotor_limit", args.rotor_limit), ("motor_tau_s", args.motor_tau)):
        if value is not None:
            draw[key] = value
    data["draw"] = draw
    if "flights" not in data:
        raise ConfigError("campaign: how many flights? (--flights N, or flights = N in the spec)")
    spec = camp.spec_from(data)
    out = args.out if args.out is not None else Path("quadfcu-out") / f"campaign-{spec.seed}"
    with Progress(TextColumn("campaign"), BarColumn(), MofNCompleteColumn(), TextColumn("chunks"),
                  TimeElapsedColumn(), console=console, transient=True) as bar:
        task = bar.add_task("campaign", total=len(camp.chunks(spec)))
        result = camp.run_campaign(spec, out, scheduler=args.scheduler, workers=args.workers,
                                   progress=lambda done, total: bar.update(task, completed=done, total=total))
    rows = result.table.to_pylist()
    table = Table(title=f"{len(rows)} flights, seed {spec.seed}: median ISE (95th percentile)")
    for column in ("controller", "flights", "success", "x", "y", "z", "psi"):
        table.add_column(column, justify="left" if column == "controller" else "right")
    per: dict[str, dict] = {}
    for name in sorted({r["controller"] for r in rows}):
        mine = [r for r in rows if r["controller"] == name]
        stats = {a: (float(np.median([r[f"ise_{a}"] for r in mine])),
                     float(np.percentile([r[f"ise_{a}"] for r in mine], 95))) for a in AXES}
        rate = sum(r["success"] for r in mine) / len(mine)
        per[name] = {"flights": len(mine), "success_rate": rate,
                     "ise_median": {a: m for a, (m, _) in stats.items()},
                     "ise_p95": {a: p for a, (_, p) in stats.items()}}
        table.add_row(name, str(len(mine)), f"{rate:.1%}", *(f"{m:.4f} ({p:.4f})" for m, p in stats.values()))
    console.print(table)
    files = [result.path]
    if not args.no_plots:
        files += camp.summary_plots(result.table, out)
    rate = result.vehicle_steps / result.elapsed_s if result.flown_now and result.elapsed_s > 0 else None
    summary = {"spec": spec.to_dict(), "flights": len(rows), "controllers": per,
               "chunks_flown_now": result.flown_now, "elapsed_s": result.elapsed_s,
               "vehicle_steps_per_s": rate}
    files.append(_write_json(out / "summary.json", summary))
    speed = f", {rate / 1e6:.2f} M vehicle-steps/s" if rate else " (all chunks were on disk)"
    console.print(f"{result.flown_now} chunks flown in {result.elapsed_s:.1f} s{speed}; wrote "
                  f"{', '.join(str(f) for f in files)}")
    return 0


def cmd_serve(args: argparse.Namespace) -> int:
    from .serve import run

    return run(args)


def cmd_scenarios(_: argparse.Namespace) -> int:
    for name in scenario_mod.SCENARIOS:
        s = scenario_mod.get(name)
        print(f"{name:12s} {s.duration_s:5.0f} s  {s.description}")
    return 0


def cmd_params(args: argparse.Namespace) -> int:
    if getattr(args, "markdown", False):
        print("| id | type | default | unit | range | meaning |")
        print("|---|---|---|---|---|---|")
        for spec in SPECS:
            kind = "INT32" if spec.integer else "REAL32"
            eq = f" ({spec.eq})" if spec.eq else ""
            print(f"| `{spec.name}` | {kind} | {spec.default:.7g} | {spec.unit} | "
                  f"{spec.minimum:g} .. {spec.maximum:g} | {spec.meaning}{eq} |")
        return 0
    for spec in SPECS:
        rng = f"[{spec.minimum:g}, {spec.maximum:g}]"
        print(f"{spec.name:16s} {spec.default:<12.7g} {spec.unit:14s} {rng:18s} {spec.meaning}"
              + (f" ({spec.eq})" if spec.eq else ""))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    handler = {"fly": cmd_fly, "compare": cmd_compare, "tune": cmd_tune, "campaign": cmd_campaign, "serve": cmd_serve,
               "scenarios": cmd_scenarios, "params": cmd_params}[args.command]
    try:
        return handler(args)
    except ConfigError as exc:
        print(f"quadfcu: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
