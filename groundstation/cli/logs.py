"""``quadgcs record|plot|report``: record a session into a .tlog and a CSV; plot and score
a recorded .tlog."""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

from ..client import Client, GroundStationError
from .common import EXIT_OK, Shared, UsageError, _console, _current, _positive, _say, add_command
from .monitor import _event_text, _LinkEvents


def cmd_record(args: argparse.Namespace) -> int:
    from ..record import Recorder

    args.dir.mkdir(parents=True, exist_ok=True)
    name = args.name or time.strftime("quadgcs-%Y%m%d-%H%M%S")
    links = _LinkEvents()
    count = [0]
    t_start = time.monotonic()
    client = Client(args.connect)
    _current.append(client)
    recorder = Recorder(args.dir, name)
    try:
        client.attach(recorder)  # from the first message on, the heartbeat included
        links.attach(client)
        client.subscribe(None, lambda _msg: count.__setitem__(0, count[0] + 1))
        client.wait_heartbeat(args.timeout)
        _say(f"recording {client.url} (system {client.target_system}, {client.flavor}) into {recorder.tlog_path} "
             f"and {recorder.csv_path}" + (f" for {args.duration:g} s" if args.duration else "; Ctrl-C to stop"))
        t_end = math.inf if args.duration is None else time.monotonic() + args.duration  # from the heartbeat on
        shown = 0
        try:
            while time.monotonic() < t_end:
                while shown < len(links.events):
                    t, ok = links.events[shown]
                    _say(_event_text(t, ok, shown > 0))
                    shown += 1
                time.sleep(0.05)
        except KeyboardInterrupt:
            pass
    finally:
        client.detach(recorder)
        recorder.close()
        client.close()
    _say(f"recorded {count[0]} messages over {time.monotonic() - t_start:.1f} s: {recorder.tlog_path}, "
         f"{recorder.csv_path}")
    return EXIT_OK


def _load_grid(log: Path) -> tuple[Any, Any]:
    from .. import analysis

    try:
        rec = analysis.read_tlog(log)
        return rec, analysis.reconstruct(rec)
    except GroundStationError as exc:
        raise UsageError(str(exc)) from None


def cmd_plot(args: argparse.Namespace) -> int:
    from sim.plots import plot_all

    _, grid = _load_grid(args.log)
    out_dir: Path = args.out if args.out is not None else args.log.parent
    files = plot_all([grid.columns], [args.log.stem], out_dir, args.log.stem)
    for path in files:
        _say(str(path))
    _say(f"wrote {len(files)} plots to {out_dir}")
    return EXIT_OK


def cmd_report(args: argparse.Namespace) -> int:
    import numpy as np

    from sim import scenarios
    from sim.report import tables

    from .. import analysis

    rec, grid = _load_grid(args.log)
    metrics = analysis.score(grid)
    stem = args.log.stem
    scenario_name = next((s for s in scenarios.SCENARIOS if stem == s or stem.startswith(s + "_")), None)
    paper = scenarios.get(scenario_name).paper_ise if scenario_name is not None else None
    console = _console()
    title = f"ISE - {args.log.name}, 0-{metrics['duration_s']:.1f} s"
    for table in tables(title, [(stem, metrics)], paper):
        console.print(table)
    intervals = np.diff(rec.setpoints[:, 0])
    rate = float(1.0 / np.median(intervals)) if len(intervals) and np.median(intervals) > 0 else None
    console.print(f"{len(rec.setpoints)} setpoints" + (f" at {rate:.1f} Hz" if rate else "")
                  + f", {len(rec.position)} LOCAL_POSITION_NED, {len(rec.attitude)} ATTITUDE; "
                  f"settle time {metrics['settle_time_s']:g} s; state finite: {metrics['state_finite']}; "
                  f"modes: {' -> '.join(name for _, name in rec.modes) or '-'}")
    if args.json is not None:
        summary = {
            "scenario": scenario_name or stem,
            "description": f"from the log {args.log}",
            "duration_s": metrics["duration_s"],
            "setpoint_rate_hz": rate,
            "rotor_limit_over_hover": None,
            "paper_table3": paper,
            "cases": [{"uncertainty": 0.0, **metrics}],
            "tlog": str(args.log),
        }
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(summary, indent=2) + "\n")
        console.print(f"wrote {args.json}")
    return EXIT_OK


def add_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser], shared: Shared) -> None:
    p = add_command(sub, "record", cmd_record, "record every message (.tlog) and a setpoint/telemetry CSV",
                    shared.link)
    p.add_argument("dir", type=Path, metavar="DIR")
    p.add_argument("--duration", type=_positive, default=None, metavar="S",
                   help="stop after S seconds (default: until Ctrl-C, exit 0)")
    p.add_argument("--name", default=None, help="file name stem (default quadgcs-DATE-TIME)")

    p = add_command(sub, "plot", cmd_plot, "the PNG plots of a recorded .tlog")
    p.add_argument("log", type=Path, metavar="LOG")
    p.add_argument("--out", type=Path, default=None, metavar="DIR", help="default: the log's folder")
    p = add_command(sub, "report", cmd_report, "ISE and the other flight-core metrics of a recorded .tlog")
    p.add_argument("log", type=Path, metavar="LOG")
    p.add_argument("--json", type=Path, default=None, metavar="PATH", help="also write them as JSON")
