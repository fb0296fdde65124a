"""``quadgcs monitor``: a live view of the vehicle's telemetry and the link (the link's
events are also what ``quadgcs record`` reports); when several vehicles send on the
connection (a fleet), a row for each (:class:`_FleetView`)."""

from __future__ import annotations

import argparse
import math
import time
from typing import Any

from ..client import Client, GroundStationError
from ..fleet import SharedLink, parse_systems
from .common import EXIT_OK, Shared, UsageError, _console, _ned, _positive, _say, add_command


class _LinkEvents:
    """Link changes (from the client's thread) as (wall time, ok), and heartbeat times."""

    def __init__(self, last_heartbeat: float | None = None) -> None:
        self.events: list[tuple[float, bool]] = []
        self.last_heartbeat = last_heartbeat  # time.monotonic()

    def attach(self, client: Client) -> None:
        client.on_link_change(self.on_link)
        client.subscribe("HEARTBEAT", self.on_heartbeat)
        if client.link_ok and not self.events:  # the first heartbeat came before we listened
            self.on_link(True)

    def on_link(self, ok: bool) -> None:
        self.events.append((time.time(), ok))

    def on_heartbeat(self, _msg: Any) -> None:
        self.last_heartbeat = time.monotonic()

    def heartbeat_age(self) -> float:
        return math.inf if self.last_heartbeat is None else time.monotonic() - self.last_heartbeat


def _event_text(t: float, ok: bool, seen_before: bool, system: int | None = None) -> str:
    stamp = time.strftime("%H:%M:%S", time.localtime(t))
    who = "" if system is None else f" system {system}"
    if ok:
        return f"{stamp}{who} link {'BACK: heartbeats again' if seen_before else 'up: heartbeat received'}"
    return f"{stamp}{who} LINK LOST: no heartbeat for 3 s"


class _Snapshot:
    """The telemetry of one moment, formatted."""

    def __init__(self, client: Client, links: _LinkEvents, rate_window_s: float, url: str | None = None) -> None:
        tel = client.telemetry
        self.url = url or client.url
        self.vehicle = f"system {client.target_system}, {client.flavor}"
        self.link_ok = client.link_ok
        self.heartbeat_age = age = links.heartbeat_age()
        self.link = ("OK" if self.link_ok else "LOST") + (f" (last heartbeat {age:.1f} s ago)" if math.isfinite(age)
                                                          else "")
        self.mode = tel.mode
        self.armed = "yes" if tel.armed else "no"
        self.landed = tel.landed_state
        b = tel.battery
        self.battery = "-" if b is None else f"{b.voltage_v:.2f} V" + (
            f", {b.remaining:.0%}" if b.remaining is not None else "")
        p, a, sp = tel.position, tel.attitude, tel.target
        self.position = None if p is None else (p.north_m, p.east_m, p.down_m)
        self.velocity = None if p is None else (p.north_m_s, p.east_m_s, p.down_m_s)
        self.attitude = None if a is None else tuple(math.degrees(v) for v in (a.roll_rad, a.pitch_rad, a.yaw_rad))
        self.rates = None if a is None else tuple(math.degrees(v) for v in (a.roll_rate_rad_s, a.pitch_rate_rad_s,
                                                                            a.yaw_rate_rad_s))
        self.setpoint = None if sp is None else (sp.north_m, sp.east_m, sp.down_m)
        self.error = None if sp is None or p is None else (sp.north_m - p.north_m, sp.east_m - p.east_m,
                                                           sp.down_m - p.down_m)
        self.message_rates = sorted(client.rates_hz(rate_window_s).items())
        self.texts = [text for _, _, text in list(tel.status_texts)[-3:]]

    @staticmethod
    def triple(v: tuple[float, ...] | None, fmt: str = ".2f") -> str:
        return "-" if v is None else " ".join(f"{x:{fmt}}" for x in v)

    def line(self) -> str:
        """One line (the stream written when stdout is not a terminal)."""
        stamp = time.strftime("%H:%M:%S")
        age = f" {self.heartbeat_age:.1f} s" if math.isfinite(self.heartbeat_age) else ""
        return (f"{stamp} link {'OK' if self.link_ok else 'LOST'}{age} | mode {self.mode} | armed {self.armed} | "
                f"landed {self.landed} | battery {self.battery} | position NED [m] {self.triple(self.position)} | "
                f"attitude [deg] {self.triple(self.attitude, '.1f')} | setpoint NED [m] {self.triple(self.setpoint)}"
                f" | error [m] {self.triple(self.error)}")

    def block(self) -> str:
        """Several lines (``monitor --once``)."""
        def ned(v: tuple[float, ...] | None, digits: int = 2) -> str:
            return "-" if v is None else _ned(v[0], v[1], v[2], digits)

        att = "-" if self.attitude is None else "roll {:.1f}  pitch {:.1f}  yaw {:.1f}".format(*self.attitude)
        rates = ", ".join(f"{name} {hz:.1f}" for name, hz in self.message_rates) or "-"
        return "\n".join([
            f"vehicle: {self.vehicle} via {self.url}",
            f"link: {self.link}",
            f"mode: {self.mode}",
            f"armed: {self.armed}",
            f"landed state: {self.landed}",
            f"battery: {self.battery}",
            f"position NED [m]: {ned(self.position)}",
            f"velocity NED [m/s]: {ned(self.velocity)}",
            f"attitude [deg]: {att}",
            f"setpoint NED [m]: {ned(self.setpoint)}",
            f"error to setpoint [m]: {ned(self.error)}",
            f"message rates [Hz]: {rates}",
        ])

    def renderable(self, events: list[tuple[float, bool]]) -> Any:
        from rich.console import Group
        from rich.panel import Panel
        from rich.table import Table
        from rich.text import Text

        link = Text(f"link {self.link}", style="bold green" if self.link_ok else "bold white on red")
        state = Table.grid(padding=(0, 3))
        for _ in range(4):
            state.add_column()
        state.add_row("mode", Text(self.mode, style="bold"), "armed",
                      Text(self.armed, style="bold red" if self.armed == "yes" else "bold"))
        state.add_row("landed state", Text(self.landed), "battery", Text(self.battery))
        nav = Table(show_edge=False, pad_edge=False)
        nav.add_column("", no_wrap=True)
        for name in ("north | roll", "east | pitch", "down | yaw"):
            nav.add_column(name, justify="right")

        def row(label: str, v: tuple[float, ...] | None, fmt: str = ".2f") -> None:
            nav.add_row(Text(label), *(["-"] * 3 if v is None else [f"{x:{fmt}}" for x in v]))

        row("position [m]", self.position)
        row("velocity [m/s]", self.velocity)
        row("setpoint [m]", self.setpoint)
        row("error [m]", self.error)
        row("attitude [deg]", self.attitude, ".1f")
        row("body rates [deg/s]", self.rates, ".1f")
        rates = Text(" · ".join(f"{name} {hz:.1f}" for name, hz in self.message_rates) or "-")
        log = Text()
        seen = False
        for t, ok in events[-6:]:
            log.append(_event_text(t, ok, seen) + "\n", style="bold green" if ok else "bold red")
            seen = True
        for text in self.texts:
            log.append(f"vehicle: {text}\n", style="dim")
        return Panel(Group(link, state, Text(""), nav,
                           Panel(rates, title=Text("message rates [Hz]"), title_align="left"), log),
                     title=Text(f"quadgcs monitor: {self.vehicle} via {self.url}"), subtitle=Text("Ctrl-C to quit"))


class _FleetView:
    """Every vehicle heard on the connection, a client each (or only ``--system``'s)."""

    def __init__(self, link: SharedLink, only: int | None) -> None:
        self.link = link
        self.only = only
        self.clients: dict[int, Client] = {}
        self.links: dict[int, _LinkEvents] = {}
        self.created: dict[int, float] = {}  # time.monotonic() of each client's start

    def refresh(self) -> None:
        """A client for each vehicle heard since the last call."""
        for system, seen in self.link.systems().items():
            if system in self.clients or (self.only is not None and system != self.only):
                continue
            events = _LinkEvents(seen.last_heartbeat_s)
            client = self.link.client(system)
            events.attach(client)
            self.clients[system], self.links[system] = client, events
            self.created[system] = time.monotonic()

    @property
    def is_fleet(self) -> bool:
        return len(self.clients) > 1

    @property
    def first_system(self) -> int:
        return min(self.clients, key=lambda s: self.created[s])

    def window(self, system: int) -> float:
        """The rates' window: the last 2 s, or the client's life if shorter."""
        return min(2.0, max(0.2, time.monotonic() - self.created[system]))

    def snapshot(self, system: int) -> _Snapshot:
        return _Snapshot(self.clients[system], self.links[system], self.window(system), self.link.url)

    def snapshots(self) -> list[tuple[int, _Snapshot]]:
        self.refresh()
        return [(system, self.snapshot(system)) for system in sorted(self.clients)]

    def close(self) -> None:
        for client in self.clients.values():
            client.close()


#: the columns of the fleet's table (``--once`` and not on a terminal: the same as text)
_FLEET_COLUMNS = ("system", "link", "mode", "armed", "north [m]", "east [m]", "down [m]", "battery", "msgs [Hz]")


def _fleet_cells(system: int, snap: _Snapshot) -> list[str]:
    age = f" {snap.heartbeat_age:.1f} s" if math.isfinite(snap.heartbeat_age) else ""
    pos = ["-"] * 3 if snap.position is None else [f"{v:.2f}" for v in snap.position]
    rate = sum(hz for _, hz in snap.message_rates)
    return [str(system), ("OK" if snap.link_ok else "LOST") + age, snap.mode, snap.armed, *pos, snap.battery,
            f"{rate:.0f}"]


def _fleet_text(rows: list[tuple[int, _Snapshot]]) -> str:
    """The fleet as a plain table (``--once``)."""
    cells = [list(_FLEET_COLUMNS)] + [_fleet_cells(system, snap) for system, snap in rows]
    widths = [max(len(row[i]) for row in cells) for i in range(len(_FLEET_COLUMNS))]
    return "\n".join("  ".join(c.rjust(w) if i >= 4 else c.ljust(w) for i, (c, w) in enumerate(zip(row, widths)))
                     .rstrip() for row in cells)


def _fleet_renderable(view: _FleetView, url: str) -> Any:
    from rich.console import Group
    from rich.panel import Panel
    from rich.table import Table
    from rich.text import Text

    rows = view.snapshots()
    table = Table(show_edge=False, pad_edge=False)
    for i, name in enumerate(_FLEET_COLUMNS):
        table.add_column(name, justify="right" if i >= 4 else "left", no_wrap=True)
    for system, snap in rows:
        cells = _fleet_cells(system, snap)
        table.add_row(*cells[:1], Text(cells[1], style="bold green" if snap.link_ok else "bold white on red"),
                      Text(cells[2], style="bold"), Text(cells[3], style="bold red" if snap.armed == "yes" else ""),
                      *cells[4:])
    log = Text()
    events = sorted((t, ok, i > 0, system) for system, links in view.links.items()
                    for i, (t, ok) in enumerate(links.events))
    for t, ok, seen, system in events[-6:]:
        log.append(_event_text(t, ok, seen, system) + "\n", style="bold green" if ok else "bold red")
    lost = sum(1 for _, snap in rows if not snap.link_ok)
    title = f"quadgcs monitor: {len(rows)} vehicles via {url}" + (f", {lost} LOST" if lost else "")
    return Panel(Group(table, Text(""), log), title=Text(title), subtitle=Text("Ctrl-C to quit"))


def cmd_monitor(args: argparse.Namespace) -> int:
    try:
        only = None if args.system is None else parse_systems(args.system)
    except GroundStationError as exc:
        raise UsageError(f"--system: {exc}") from None
    if only is not None and len(only) != 1:
        raise UsageError(f"--system {args.system}: give one system id (every vehicle is shown without it)")
    try:
        with SharedLink(args.connect) as link:
            link.wait_systems(only, args.timeout)
            view = _FleetView(link, None if only is None else only[0])
            try:
                view.refresh()
                _watch(args, view)
            finally:
                view.close()
    except KeyboardInterrupt:
        pass
    return EXIT_OK


def _watch(args: argparse.Namespace, view: _FleetView) -> None:
    """The view: one vehicle's as it always was; a table of rows when several send."""
    if args.once:
        first = view.first_system
        view.clients[first].position(timeout_s=args.timeout)
        # a second of messages (the rates) and of heartbeats (every vehicle there is, at 1 Hz)
        while time.monotonic() < view.created[first] + 1.1:
            view.refresh()
            time.sleep(0.05)
        _say(_fleet_text(view.snapshots()) if view.is_fleet else view.snapshot(first).block())
        return
    t_end = math.inf if args.duration is None else time.monotonic() + args.duration  # from the heartbeat on
    console = _console()
    if console.is_terminal:
        from rich.live import Live

        def renderable() -> Any:
            view.refresh()
            if view.is_fleet:
                return _fleet_renderable(view, args.connect)
            first = view.first_system
            return view.snapshot(first).renderable(view.links[first].events)

        with Live(get_renderable=renderable, console=console, refresh_per_second=args.refresh, screen=False):
            while time.monotonic() < t_end:
                time.sleep(0.05)
        return
    shown: dict[int, int] = {}
    next_line = 0.0
    while time.monotonic() < t_end:
        view.refresh()
        fleet = view.is_fleet
        for system, links in sorted(view.links.items()):
            done = shown.get(system, 0)
            for t, ok in links.events[done:]:
                _say(_event_text(t, ok, done > 0, system if fleet else None))
                done += 1
            shown[system] = done
        if time.monotonic() >= next_line:
            if fleet:
                for system, snap in view.snapshots():
                    _say(f"{time.strftime('%H:%M:%S')} system {system} " + snap.line().split(" ", 1)[1])
            else:
                _say(view.snapshot(view.first_system).line())
            next_line = time.monotonic() + 1.0
        time.sleep(0.05)


def add_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser], shared: Shared) -> None:
    p = add_command(sub, "monitor", cmd_monitor, "a live view of the vehicle's telemetry and the link",
                    shared.link,
                    description="A live terminal view: mode, armed, landed state, battery, position, velocity, "
                                "attitude, setpoint and the error to it, message rates and the link (it says when "
                                "the link is lost and when it comes back). Not on a terminal: one line per second. "
                                "Ctrl-C ends it (exit 0).\n\nWhen several vehicles send on the connection (a fleet: "
                                "quadfcu serve --count N, PX4 multi-vehicle SITL), a row for each: system id, link "
                                "(OK or LOST, heartbeat age), mode, armed, LOCAL_NED position (each vehicle's own "
                                "frame), battery, messages per second; --system ID watches one of them alone.")
    p.add_argument("--system", default=None, metavar="ID",
                   help="watch this system id alone (default: every vehicle heard; one vehicle: its full view, "
                   "several: a row each)")
    p.add_argument("--once", action="store_true",
                   help="print one snapshot (plain text) after the first heartbeat and position, and exit")
    p.add_argument("--duration", type=_positive, default=None, metavar="S",
                   help="stop after S seconds (default: until Ctrl-C)")
    p.add_argument("--refresh", type=_positive, default=4.0, metavar="HZ", help="redraws per second (default 4)")
