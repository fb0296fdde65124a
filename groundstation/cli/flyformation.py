"""``quadgcs fly ... --fleet IDS`` / ``--formation FILE``: a formation of a fleet's vehicles
flown in offboard together (:mod:`groundstation.formation`), each scored, the closest
approach between any two reported."""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from ..client import Client, GroundStationError
from ..fleet import SharedLink, parse_systems
from ..formation import (
    FormationError,
    FormationOutcome,
    Member,
    Plan,
    assign_slots,
    check_plan,
    check_slots,
    fly_formation,
    layout_offsets,
    origins_from_homes,
    plan,
    read_formation,
    triple_text,
)
from ..trajectory import SHAPES, TrajectoryError, resolve
from .common import EXIT_INTERRUPTED, EXIT_LINK, EXIT_OK, UsageError, _console, _err, _say, _warning
from .fly import VehicleRateClock, _shaping


def members_of(args: argparse.Namespace) -> list[Member]:
    """The formation the options describe (refused with a message before connecting)."""
    try:
        default = None if args.trajectory is None else resolve(args.trajectory, args.interpolation)
    except TrajectoryError as exc:
        raise UsageError(str(exc)) from None
    try:
        fleet = None if args.fleet is None else parse_systems(args.fleet)
    except GroundStationError as exc:
        raise UsageError(f"--fleet: {exc}") from None
    try:
        if args.formation is not None:
            if args.offset_spacing is not None:
                raise UsageError("--formation FILE gives the slots: leave out --offset-spacing")
            if args.assign_slots != "order":
                raise UsageError("--formation FILE gives each system its slot: --assign-slots is for --offset-spacing")
            members = read_formation(args.formation, default, args.interpolation)
            listed = [m.system_id for m in members]
            if fleet is not None and sorted(fleet) != sorted(listed):
                raise UsageError(f"--fleet {args.fleet} names systems {', '.join(map(str, fleet))}, the formation "
                                 f"file {args.formation} systems {', '.join(map(str, listed))}")
        else:
            if fleet is None:
                raise UsageError("--offset-spacing needs --fleet IDS (the vehicles to place)")
            if default is None:
                raise UsageError("fly --fleet: give the trajectory (SCENARIO, FILE or SHAPE) or --formation FILE")
            if args.offset_spacing is None and args.assign_slots != "order":
                raise UsageError("--assign-slots gives the slots of --offset-spacing: give --offset-spacing M too")
            offsets = (layout_offsets(len(fleet), args.offset_spacing, args.offset_layout)
                       if args.offset_spacing is not None else [None] * len(fleet))
            members = [Member(system, default, offset) for system, offset in zip(fleet, offsets)]
        check_slots(members, args.min_separation)
    except FormationError as exc:
        raise UsageError(str(exc)) from None
    return members


@contextlib.contextmanager
def fleet_clients(args: argparse.Namespace, systems: list[int]) -> Iterator[tuple[dict[int, Client], VehicleRateClock]]:
    """A client for each system on one connection, on one clock in the first vehicle's time."""
    clock = VehicleRateClock()
    with SharedLink(args.connect) as link:
        link.wait_systems(systems, args.timeout)
        clients: dict[int, Client] = {}
        try:
            for system in systems:
                clients[system] = link.client(system, clock=clock)
            clients[systems[0]].subscribe(None, clock.observe)
            t_measure = time.monotonic() + 4.0
            while not clock.measured and time.monotonic() < t_measure:
                time.sleep(0.02)
            yield clients, clock
        finally:
            for client in clients.values():
                client.close()


def cmd_fly_formation(args: argparse.Namespace) -> int:
    members = members_of(args)
    systems = [m.system_id for m in members]
    leader = systems[0]
    spec = args.trajectory
    relative = (spec in SHAPES if spec is not None else all(m.trajectory.name in SHAPES for m in members)) \
        if args.relative is None else args.relative
    # the plan (its join, its separation) holds for the references as sent: the vehicles' own
    # setpoint shaping (SHP_ENABLE) is off for a formation unless --shaping keeps it
    shaping_off = args.shaping is not True
    name = Path(args.formation).stem if args.formation is not None else f"{members[0].trajectory.name}-formation"
    out_dir: Path = args.out if args.out is not None else Path("quadgcs-out") / name
    out_dir.mkdir(parents=True, exist_ok=True)
    console = _console()

    def warn(text: str) -> None:
        console.print(_warning(text))

    with fleet_clients(args, systems) as (clients, clock):
        if clock.rate != 1.0:
            console.print(f"the vehicles' clock runs at {clock.rate:.2f}x real time (a simulator?): the "
                          "trajectories are streamed in its time")
        homes, present = {}, {}
        for system, client in clients.items():
            client.wait_ready(args.timeout)
            homes[system] = client.home()
            p = client.position()
            present[system] = (p.north_m, p.east_m, p.down_m)
        origins = origins_from_homes(homes, leader)
        if args.assign_slots == "nearest":
            given = assign_slots(members, present, origins, relative)
            moved = [(m.system_id, m.offset_ned_m) for m, before in zip(given, members)
                     if m.offset_ned_m is not None and m.offset_ned_m != before.offset_ned_m]
            if moved:
                console.print("slots given by distance (--assign-slots nearest): " + ", ".join(
                    f"system {system} to the slot at north/east/down {triple_text(offset)} m"
                    for system, offset in moved))
            members = given
        try:
            plans = plan(members, present, origins, relative)
            closest = check_plan(plans, args.min_separation)
        except FormationError as exc:
            raise UsageError(str(exc)) from None
        restore: dict[int, float] = {}
        for system, client in clients.items():
            old = _shaping(client, shaping_off, args.shaping is False, warn)
            if old is not None:
                restore[system] = old
        join = plans[0].join_s
        console.print(f"fly {name}: systems {', '.join(map(str, systems))}, "
                      f"{'relative to system ' + str(leader) if relative else 'absolute'}, "
                      + (f"a {join:.1f} s join to the slots, then " if join else "")
                      + f"{max(p.member.trajectory.duration_s for p in plans):.1f} s, setpoints at {args.rate:g} Hz, "
                      f"planned minimum separation {closest[0]:.2f} m; then {args.finish}")
        try:
            outcome = fly_formation(clients, plans, out_dir, name=name, rate_hz=args.rate, finish=args.finish,
                                    on_progress=_progress(clients), on_warning=warn)
        except KeyboardInterrupt:
            _err(f"interrupted: stopped streaming to every vehicle, each was asked to hold; the logs are complete "
                 f"in {out_dir}")
            return EXIT_INTERRUPTED
        finally:
            for system, value in restore.items():
                if clients[system].link_ok:
                    with contextlib.suppress(GroundStationError):
                        clients[system].set_param("SHP_ENABLE", value)
        if outcome.reason == "link lost":
            _err(f"link lost to system{'s' if len(outcome.lost) > 1 else ''} {', '.join(map(str, outcome.lost))} "
                 f"during the formation (at t = {outcome.elapsed_s:.1f} s): stopped streaming to every vehicle; the "
                 f"others were asked to hold, the lost one is left in its offboard-loss failsafe. logs: {out_dir}")
            return EXIT_LINK
        _report(console, name, plans, outcome, closest, args.min_separation)
        if args.json is not None:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(_summary(args, name, plans, outcome, closest, relative, clock.rate,
                                                     leader), indent=2) + "\n")
        console.print(f"logs: {len(plans)} tlogs and CSVs in {out_dir}"
                      + (f"; figures in {args.json}" if args.json is not None else ""))
    return EXIT_OK


def _progress(clients: dict[int, Client]) -> Any:
    last = [-1.0]

    def progress(t: float, total: float) -> None:
        if math.floor(t) > math.floor(last[0]) or t >= total:
            modes = ", ".join(f"{s} {c.telemetry.mode}" for s, c in clients.items())
            _say(f"formation t = {t:5.1f} / {total:.1f} s ({modes})")
        last[0] = t

    return progress


def _closest_text(closest: tuple[float, int, int, float], join_s: float) -> str:
    d, a, b, t = closest
    if not math.isfinite(d):
        return "-"
    when = f"in the join at {t:.1f} s" if t < join_s else f"at t = {t - join_s:.1f} s of the trajectory"
    return f"{d:.2f} m, systems {a} and {b}, {when}"


def _report(console: Any, name: str, plans: list[Plan], outcome: FormationOutcome,
            planned: tuple[float, int, int, float], min_separation_m: float) -> None:
    from rich.table import Table

    table = Table(title=f"formation {name}: ISE per vehicle (its trajectory, after the join)")
    for column in ("system", "slot N/E/D [m]", "ISE x", "ISE y", "ISE z", "ISE psi", "max error after settle [m]",
                   "nearest [m]"):
        table.add_column(column, justify="left" if column == "system" else "right")
    for p in plans:
        v = outcome.vehicles[p.system_id]
        m = v.metrics or {}
        ise: dict[str, float] = m.get("ise", {})  # type: ignore[assignment]
        offset = p.member.offset_ned_m
        table.add_row(str(p.system_id), "-" if offset is None else triple_text(offset),
                      *(f"{ise[a]:.4f}" for a in ("x", "y", "z", "psi")),
                      f"{m.get('max_position_error_after_settle_m', math.nan):.3f}",
                      f"{outcome.separation.nearest[p.system_id]:.2f}")
    console.print(table)
    join_s = plans[0].join_s
    flown = outcome.separation.closest
    console.print(f"minimum separation flown: {_closest_text(flown, join_s)} "
                  f"(planned: {_closest_text(planned, join_s)})")
    if flown[0] < min_separation_m:
        console.print(_warning(f"the vehicles came closer than the minimum separation {min_separation_m:g} m"))


def _summary(args: argparse.Namespace, name: str, plans: list[Plan], outcome: FormationOutcome,
             planned: tuple[float, int, int, float], relative: bool, clock_rate: float, leader: int) -> dict[str, Any]:
    def closest(c: tuple[float, int, int, float]) -> dict[str, Any]:
        d, a, b, t = c
        return {"distance_m": _finite_or_none(d), "systems": [a, b], "t_s": t}

    return {
        "formation": name,
        "frame": f"NED, origin at the LOCAL_NED origin of system {leader} (each vehicle's from its HOME_POSITION)",
        "relative": relative,
        "connect": args.connect,
        "setpoint_rate_hz": args.rate,
        "vehicle_clock_rate": clock_rate,
        "join_s": plans[0].join_s,
        "min_separation_m": {"flown": closest(outcome.separation.closest), "planned": closest(planned),
                             "required": args.min_separation},
        "vehicles": [{
            "system": p.system_id,
            "trajectory": p.member.trajectory.name,
            "duration_s": p.member.trajectory.duration_s,
            "slot_ned_m": None if p.member.offset_ned_m is None else list(p.member.offset_ned_m),
            "origin_ned_m": list(p.origin_ned_m),
            "shift_ned_m": list(p.shift_ned_m),
            "nearest_m": _finite_or_none(outcome.separation.nearest[p.system_id]),
            "metrics": outcome.vehicles[p.system_id].metrics,
            "tlog": str(outcome.vehicles[p.system_id].tlog),
            "csv": str(outcome.vehicles[p.system_id].csv),
        } for p in plans],
    }


def _finite_or_none(v: float) -> float | None:
    return v if math.isfinite(v) else None
