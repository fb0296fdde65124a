"""``quadgcs mission|fence|rally``: the plans on the vehicle, from and to the files users have
(QGroundControl ``.plan``, QGC WPL 110 ``.waypoints``: :mod:`groundstation.plans`), and flying the
mission (:mod:`groundstation.missions`). A file is read, and refused with the line or item and field
that is wrong, before anything connects; its format is told by its extension."""

from __future__ import annotations

import argparse
import contextlib
import math
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from ..client import Client
from ..missions import ALL, FENCE, MISSION, RALLY, MissionProgress, Missions, type_name
from ..plans import HomePosition, Plan, read_plan, read_wpl, write_plan, write_wpl
from .common import (
    EXIT_CODES,
    EXIT_OK,
    FORMATTER,
    LinkLost,
    Shared,
    UsageError,
    WaitFailed,
    _connected,
    _console,
    _positive,
    _say,
    add_command,
)

_FORMATS = {".plan": "QGroundControl .plan", ".waypoints": "QGC WPL 110 .waypoints"}
_FIELDS = {MISSION: "mission", FENCE: "fence", RALLY: "rally"}  # the Plan field of each plan type


def _format(path: Path, mission_type: int = MISSION) -> str:
    suffix = path.suffix.lower()
    if suffix not in _FORMATS:
        raise UsageError(f"{path}: a plan file is a QGroundControl .plan or a QGC WPL 110 .waypoints file "
                         "(told by the extension)")
    if suffix == ".waypoints" and mission_type != MISSION:
        raise UsageError(f"{path}: a .waypoints file holds a mission only (use a .plan file for the "
                         f"{type_name(mission_type)})")
    return suffix


def _read(path: Path, mission_type: int = MISSION) -> Plan:
    return read_plan(path) if _format(path, mission_type) == ".plan" else read_wpl(path)


def _write(plan: Plan, path: Path) -> None:
    if _format(path) == ".plan":
        write_plan(plan, path)
    else:
        write_wpl(plan, path)


def _counted(plan: Plan, types: tuple[int, ...]) -> str:
    parts = []
    for kind in types:
        n = len(getattr(plan, _FIELDS[kind]))
        parts.append(f"{n} rally point{'s' * (n != 1)}" if kind == RALLY else f"{type_name(kind)} of {n} items")
    return ", ".join(parts)


@contextlib.contextmanager
def _missions(args: argparse.Namespace) -> Iterator[tuple[Client, Missions]]:
    with _connected(args) as client, Missions(client) as missions:
        yield client, missions


def _vehicle(client: Client) -> str:
    return f"system {client.target_system} ({client.flavor})"


# ------------------------------------------------------------------------------ transfers


def _types(args: argparse.Namespace, path: Path | None = None) -> tuple[int, ...]:
    """The plan types a command moves: its family's, or for ``mission`` with a .plan all three."""
    if args.plan_type != MISSION:
        return (args.plan_type,)
    if args.mission_only or (path is not None and path.suffix.lower() == ".waypoints"):
        return (MISSION,)
    return (MISSION, FENCE, RALLY)


def cmd_upload(args: argparse.Namespace) -> int:
    plan = _read(args.file, args.plan_type)  # a bad file: exit 2 before connecting
    types = _types(args, args.file)
    with _missions(args) as (client, missions):
        if MISSION in types:
            missions.upload_plan(plan, fence=FENCE in types, rally=RALLY in types)
        else:
            missions.upload(getattr(plan, _FIELDS[args.plan_type]), args.plan_type)
        _say(f"uploaded to {_vehicle(client)}: {_counted(plan, types)}")
    return EXIT_OK


def cmd_download(args: argparse.Namespace) -> int:
    _format(args.file, args.plan_type)
    types = _types(args, args.file)
    with _missions(args) as (client, missions):
        if MISSION in types:
            plan = missions.download_plan(fence=FENCE in types, rally=RALLY in types)
        else:
            home = client.home()  # a .plan holds the planned home
            plan = Plan(**{_FIELDS[args.plan_type]: missions.download(args.plan_type)},
                        home=HomePosition(home.latitude_deg, home.longitude_deg, home.altitude_amsl_m),
                        firmware_type=client.autopilot or 0, vehicle_type=client.vehicle_type)
        _write(plan, args.file)
        _say(f"downloaded from {_vehicle(client)}: {_counted(plan, types)} -> {args.file}")
    return EXIT_OK


def cmd_clear(args: argparse.Namespace) -> int:
    kind = ALL if getattr(args, "all", False) else args.plan_type
    with _missions(args) as (client, missions):
        missions.clear(kind)
        _say(f"cleared on {_vehicle(client)}: {'mission, fence and rally points' if kind == ALL else type_name(kind)}")
    return EXIT_OK


# ------------------------------------------------------------------------------ flying


def _fly_mode(client: Client) -> str:
    return "MISSION" if client.flavor == "px4" else "AUTO"


def cmd_start(args: argparse.Namespace) -> int:
    with _missions(args) as (client, missions):
        if args.arm and not client.telemetry.armed:
            client.arm()
        missions.start(args.first, by_mode=args.mode)
        how = f"mode {_fly_mode(client)}" if args.mode else "MISSION_START"
        where = "the current item" if args.first is None else f"item {args.first}"
        later = "" if client.telemetry.armed else "; the vehicle flies it when armed"
        _say(f"mission started ({how}, from {where}){later}")
        if args.follow:
            return _follow(client, missions, args)
    return EXIT_OK


def cmd_pause(args: argparse.Namespace) -> int:
    with _missions(args) as (_, missions):
        missions.pause(by_mode=args.mode)
        _say("mission paused: holding" + (" (mode)" if args.mode else ""))
    return EXIT_OK


def cmd_resume(args: argparse.Namespace) -> int:
    with _missions(args) as (_, missions):
        missions.resume(by_mode=args.mode)
        _say("mission resumed")
    return EXIT_OK


def cmd_current(args: argparse.Namespace) -> int:
    with _missions(args) as (_, missions):
        missions.set_current(args.seq, reset_jumps=args.reset_jumps, by_command=args.command)
        _say(f"current mission item: {args.seq}" + (" (jump counters reset)" if args.reset_jumps else ""))
    return EXIT_OK


def cmd_status(args: argparse.Namespace) -> int:
    with _missions(args) as (client, missions):
        missions.refresh(timeout_s=args.timeout)
        if args.follow:
            return _follow(client, missions, args)
        _say(_Snapshot(client, missions.progress).block())
    return EXIT_OK


class _Snapshot:
    """The mission's progress and the vehicle's state at one moment, formatted."""

    def __init__(self, client: Client, progress: MissionProgress) -> None:
        tel = client.telemetry
        self.progress = progress
        self.vehicle = _vehicle(client)
        self.mode = tel.mode
        self.armed = "yes" if tel.armed else "no"
        self.landed = tel.landed_state
        g, p = tel.global_position, tel.position
        self.altitude_m = g.relative_altitude_m if g is not None else (p.altitude_m if p is not None else math.nan)
        self.texts = [text for _, _, text in list(tel.status_texts)[-3:]]

    @property
    def reached(self) -> str:
        return ", ".join(map(str, self.progress.reached)) or "-"

    def key(self) -> tuple[Any, ...]:
        p = self.progress
        return p.seq, p.state, p.reached, self.mode, self.armed, self.landed

    def line(self) -> str:
        p = self.progress
        item = "-" if p.seq is None else f"{p.seq} ({p.number}/{p.total})"
        return (f"{time.strftime('%H:%M:%S')} item {item} {p.state} | reached {self.reached} | mode {self.mode} | "
                f"armed {self.armed} | landed {self.landed} | altitude {self.altitude_m:.1f} m")

    def block(self) -> str:
        p = self.progress
        mode = {True: "in mission mode", False: "not in mission mode", None: "mission mode: -"}[p.in_mission_mode]
        lines = [f"vehicle: {self.vehicle}, mode {self.mode}, armed {self.armed}, landed state {self.landed}",
                 f"mission: {p.summary()}, {mode}"]
        if p.mission_id or p.fence_id or p.rally_points_id:
            lines.append(f"plan ids: mission {p.mission_id:#010x}, fence {p.fence_id:#010x}, "
                         f"rally points {p.rally_points_id:#010x}")
        return "\n".join(lines)

    def renderable(self) -> Any:
        from rich.console import Group
        from rich.panel import Panel
        from rich.progress_bar import ProgressBar
        from rich.table import Table
        from rich.text import Text

        p = self.progress
        total = p.total or 0
        done = len(set(p.reached))
        grid = Table.grid(padding=(0, 3))
        for _ in range(4):
            grid.add_column()
        grid.add_row("item", Text(f"{p.seq} ({p.number}/{total})" if p.seq is not None else "-", style="bold"),
                     "state", Text(p.state, style="bold green" if p.finished else "bold"))
        armed = Text(self.armed, style="bold red" if self.armed == "yes" else "")
        grid.add_row("mode", Text(self.mode), "armed", armed)
        grid.add_row("landed state", Text(self.landed), "altitude", Text(f"{self.altitude_m:.1f} m"))
        log = Text()
        for text in self.texts:
            log.append(f"vehicle: {text}\n", style="dim")
        return Panel(Group(ProgressBar(total=max(total, 1), completed=min(done, total)),
                           Text(f"reached: {self.reached}"), grid, log),
                     title=Text(f"quadgcs mission: {self.vehicle}"), subtitle=Text("Ctrl-C to quit"))


def show_progress(client: Client, missions: Missions, check: Callable[[], MissionProgress]) -> None:
    """Show the mission's progress until ``check()`` (called every 0.1 s of the client's clock; it
    raises to stop) says it is finished: a live view on a terminal, a line per change otherwise."""
    console = _console()
    if console.is_terminal:
        from rich.live import Live

        with Live(get_renderable=lambda: _Snapshot(client, missions.progress).renderable(), console=console,
                  refresh_per_second=4, screen=False):
            while not check().finished:
                client.advance(0.1)
        return
    shown: tuple[Any, ...] | None = None
    while True:
        progress = check()
        snapshot = _Snapshot(client, progress)
        if snapshot.key() != shown:
            shown = snapshot.key()
            _say(snapshot.line())
        if progress.finished:
            return
        client.advance(0.1)


def _follow(client: Client, missions: Missions, args: argparse.Namespace) -> int:
    """Show the progress until the mission is finished (exit 0), the link goes (exit 3) or
    --wait-timeout passes (exit 1); Ctrl-C ends the view (exit 0), not the mission."""
    t_end = math.inf if args.wait_timeout is None else time.monotonic() + args.wait_timeout

    def check() -> MissionProgress:
        progress = missions.progress
        if not client.link_ok:
            raise LinkLost(f"{client.url}: link lost while following the mission ({progress.summary()})")
        if progress.state == "NO_MISSION":
            raise WaitFailed("no mission on the vehicle to follow")
        if time.monotonic() >= t_end:
            raise WaitFailed(f"the mission: not finished within {args.wait_timeout:g} s ({progress.summary()})")
        return progress

    try:
        show_progress(client, missions, check)
    except KeyboardInterrupt:
        return EXIT_OK
    p = missions.progress
    _say(f"mission finished: {p.state}, item {p.number}/{p.total}, reached items {_Snapshot(client, p).reached}")
    return EXIT_OK


# ------------------------------------------------------------------------------ the parser


def _seq(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an item number: {text!r}") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"an item number is 0-65535, got {text!r}")
    return value


def _family(sub: argparse._SubParsersAction[argparse.ArgumentParser], plan_type: int,
            description: str) -> argparse._SubParsersAction[argparse.ArgumentParser]:
    name = _FIELDS[plan_type]
    family = sub.add_parser(name, help=description, description=description, epilog=EXIT_CODES,
                            formatter_class=FORMATTER)
    family.set_defaults(plan_type=plan_type, mission_only=False)
    actions = family.add_subparsers(dest=f"{name}_command", metavar="ACTION")
    actions.required = True
    return actions


def _transfers(actions: argparse._SubParsersAction[argparse.ArgumentParser], plan_type: int,
               link: argparse.ArgumentParser, what: str) -> None:
    files = ".plan or .waypoints" if plan_type == MISSION else ".plan"
    p = add_command(actions, "upload", cmd_upload, f"upload the {what} of a {files} file", link,
                    description=f"Upload the {what} of FILE ({files}), replacing the vehicle's; the file is "
                                "checked before connecting (exit 2 naming the item and field).")
    p.add_argument("file", type=Path, metavar="FILE")
    p2 = add_command(actions, "download", cmd_download, f"write the vehicle's {what} to a {files} file", link,
                     description=f"Download the vehicle's {what} into FILE, in the format of its extension "
                                 f"({files}).")
    p2.add_argument("file", type=Path, metavar="FILE")
    if plan_type == MISSION:
        for parser in (p, p2):
            parser.add_argument("--mission-only", action="store_true",
                                help="the mission alone (a .plan: without its geofence and rally points)")
    p = add_command(actions, "clear", cmd_clear, f"clear the vehicle's {what}", link)
    if plan_type == MISSION:
        p.add_argument("--all", action="store_true", help="mission, geofence and rally points (MAV_MISSION_TYPE_ALL)")


def add_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser], shared: Shared) -> None:
    link = shared.link
    follow = argparse.ArgumentParser(add_help=False)
    follow.add_argument("--follow", action="store_true",
                        help="show the progress until the mission is finished (a live view on a terminal, a line "
                             "per change otherwise); Ctrl-C ends the view, not the mission")
    follow.add_argument("--wait-timeout", type=_positive, default=None, metavar="S",
                        help="with --follow: give up after S seconds (exit 1; default: no limit)")
    mission = _family(sub, MISSION, "upload, download, clear and fly the mission (with the plan's fence and rally "
                                    "points)")
    _transfers(mission, MISSION, link, "mission")
    p = add_command(mission, "start", cmd_start, "fly the mission", link, follow,
                    description="Fly the mission: MAV_CMD_MISSION_START, or with --mode the flavor's mission mode "
                                "(PX4 MISSION, ArduPilot AUTO). PX4 takes it disarmed and flies when armed.")
    p.add_argument("--first", type=_seq, default=None, metavar="SEQ",
                   help="from item SEQ (the vehicle's numbering; ArduPilot's home is 0; default: the current item)")
    p.add_argument("--mode", action="store_true", help="by the mission mode instead of MAV_CMD_MISSION_START")
    p.add_argument("--arm", action="store_true", help="arm first")
    p = add_command(mission, "pause", cmd_pause, "hold where the vehicle is (MAV_CMD_DO_PAUSE_CONTINUE)", link)
    p.add_argument("--mode", action="store_true", help="by the hold mode (LOITER) instead")
    p = add_command(mission, "resume", cmd_resume, "go on with a paused mission (MAV_CMD_DO_PAUSE_CONTINUE)", link)
    p.add_argument("--mode", action="store_true", help="by the mission mode instead")
    p = add_command(mission, "current", cmd_current, "fly item SEQ next (MISSION_SET_CURRENT)", link)
    p.add_argument("seq", type=_seq, metavar="SEQ", help="the vehicle's item number (ArduPilot's home is 0)")
    p.add_argument("--command", action="store_true", help="by MAV_CMD_DO_SET_MISSION_CURRENT instead")
    p.add_argument("--reset-jumps", action="store_true", help="also reset the DO_JUMP counters (the command)")
    add_command(mission, "status", cmd_status, "the mission's progress: item, total, state, reached items", link,
                follow, description="The mission's progress as MISSION_CURRENT and MISSION_ITEM_REACHED tell it, "
                                    "with the vehicle's mode; --follow until the mission is finished.")
    _transfers(_family(sub, FENCE, "upload, download or clear the geofence (.plan files)"), FENCE, link, "geofence")
    _transfers(_family(sub, RALLY, "upload, download or clear the rally points (.plan files)"), RALLY, link,
               "rally points")
