"""``quadgcs fly PLAN.plan`` (or ``.waypoints``): a plan flown as a mission (PX4 MISSION, ArduPilot
AUTO), not in offboard: uploaded, armed and started, followed to its end, recorded and scored leg by
leg (:mod:`groundstation.missionscore`). ``quadgcs fly`` hands a file with one of those extensions here."""

from __future__ import annotations

import argparse
import contextlib
import json
import time
from pathlib import Path
from typing import Any

from ..client import Client, GroundStationError, M
from ..missions import MissionProgress, Missions
from ..missionscore import MissionScore, plot_mission, score_tlog
from ..record import Recorder
from .common import (
    EXIT_INTERRUPTED,
    EXIT_OK,
    LinkLost,
    WaitFailed,
    _connected,
    _console,
    _err,
    _say,
    _wait,
    _warning,
)
from .mission import _fly_mode, _read, show_progress

PLAN_SUFFIXES = (".plan", ".waypoints")
#: a mission that ends with one of these comes down: it is over when the vehicle disarms
_COMES_DOWN = (M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
DISARM_TIMEOUT_S = 120.0  # a return from afar and a landing
POSITION_RATE_HZ = 10.0  # LOCAL_POSITION_NED during the flight: a sample every 0.5 m at 5 m/s


def _ask_position_rate(client: Client) -> bool:
    """LOCAL_POSITION_NED at POSITION_RATE_HZ for the flight (a ground link streams it at 1 Hz: too few
    samples for a cross-track); False where the vehicle refuses."""
    try:
        client.set_message_rate("LOCAL_POSITION_NED", POSITION_RATE_HZ)
    except GroundStationError:
        return False
    return True


def is_plan_file(spec: str) -> bool:
    return Path(spec).suffix.lower() in PLAN_SUFFIXES


def _m(value: float | None, digits: int = 2) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def score_tables(score: MissionScore, title: str) -> tuple[Any, Any]:
    """The legs table and the overall one (rich)."""
    from rich.table import Table
    from rich.text import Text

    legs = Table(title=title)
    for name in ("leg", "items", "length [m]", "time [s]", "max cross-track [m]", "RMS cross-track [m]"):
        legs.add_column(Text(name), justify="left" if name in ("leg", "items") else "right")
    for leg in score.legs:
        legs.add_row(str(leg.number), f"{leg.from_item} -> {leg.to_item}", _m(leg.length_m, 1), _m(leg.time_s),
                     _m(leg.max_cross_track_m), _m(leg.rms_cross_track_m))
    overall = Table(title="mission")
    overall.add_column("metric")
    overall.add_column("value", justify="right")
    reached = ", ".join(map(str, score.items_reached)) or "-"
    for name, value in (("items reached", reached),
                        ("position items reached", f"{score.position_items_reached} of {score.position_items}"),
                        ("total time [s]", _m(score.total_time_s)),
                        ("max cross-track [m]", _m(score.max_cross_track_m))):
        overall.add_row(Text(name), value)
    return legs, overall


def fly_plan(args: argparse.Namespace) -> int:
    path = Path(args.trajectory)
    plan = _read(path)  # a bad file: exit 2, before connecting
    if not plan.mission:
        raise GroundStationError(f"{path}: the plan has no mission to fly")
    name = path.stem
    out_dir: Path = args.out if args.out is not None else Path("quadgcs-out") / name
    out_dir.mkdir(parents=True, exist_ok=True)  # OSError (exit 2) before connecting
    with_extras = path.suffix.lower() == ".plan" and not args.mission_only
    console = _console()
    with _connected(args) as client, Missions(client) as missions:
        recorder = Recorder(out_dir, name)
        client.attach(recorder)
        position_rate = False
        try:
            seen = client.counts.get("HOME_POSITION", 0)
            client.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)  # the home, in the log
            client.advance_until(lambda: client.counts.get("HOME_POSITION", 0) > seen, 3.0, "HOME_POSITION")
            position_rate = _ask_position_rate(client)
            if not position_rate:
                console.print(_warning(f"the vehicle refused LOCAL_POSITION_NED at {POSITION_RATE_HZ:g} Hz: the "
                                       "cross-track is scored from its own rate"))
            missions.upload_plan(plan, fence=with_extras, rally=with_extras)
            extras = f", geofence of {len(plan.fence)} and {len(plan.rally)} rally points" if with_extras else ""
            console.print(f"uploaded {path}: mission of {len(plan.mission)} items{extras}")
            missions.start()
            if not client.telemetry.armed:
                client.arm()
            console.print(f"flying the mission (mode {_fly_mode(client)}), then scoring it")
            t_end = time.monotonic() + args.wait_timeout

            def check() -> MissionProgress:
                progress = missions.progress
                if not client.link_ok:
                    raise LinkLost(f"{client.url}: link lost during the mission ({progress.summary()}); log: "
                                   f"{recorder.tlog_path}")
                if time.monotonic() >= t_end:
                    raise WaitFailed(f"the mission: not finished within {args.wait_timeout:g} s "
                                     f"({progress.summary()})")
                return progress

            show_progress(client, missions, check)
            if plan.mission[-1].command in _COMES_DOWN:
                _wait(client, lambda: not client.telemetry.armed, DISARM_TIMEOUT_S, "the landing and disarm",
                      lambda: f"landed state {client.telemetry.landed_state}")
        except KeyboardInterrupt:
            if client.link_ok:
                try:
                    missions.pause()
                except GroundStationError:
                    pass
            _err(f"interrupted: the vehicle was asked to hold (mode {client.telemetry.mode}); the log is complete: "
                 f"{recorder.tlog_path}")
            return EXIT_INTERRUPTED
        finally:
            client.detach(recorder)
            recorder.close()
            if position_rate and client.link_ok:
                with contextlib.suppress(GroundStationError):  # back to the vehicle's default rate
                    client.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 0)
        p = missions.progress
        console.print(f"mission finished: {p.state}, item {p.number}/{p.total}")
        flavor, url = client.flavor, client.url
    score, log = score_tlog(recorder.tlog_path, plan)
    for table in score_tables(score, f"mission {name}: legs"):
        console.print(table)
    if not score.all_reached:
        console.print(_warning(f"{score.position_items - score.position_items_reached} of the plan's "
                               f"{score.position_items} position items were not reached"))
    png = plot_mission(score, log, out_dir / f"{name}-path.png", name)
    files = [recorder.tlog_path, recorder.csv_path, png]
    if args.json is not None:
        summary = {"plan": str(path), "flavor": flavor, "connect": url, **score.to_dict(),
                   "tlog": str(recorder.tlog_path), "csv": str(recorder.csv_path), "plot": str(png)}
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(summary, indent=2) + "\n")
        files.append(args.json)
    _say(f"wrote {', '.join(map(str, files))}")
    return EXIT_OK

