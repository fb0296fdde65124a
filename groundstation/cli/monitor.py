"""``quadgcs monitor``: a live view of the vehicle's telemetry and the link (the link's
events are also what ``quadgcs record`` reports)."""

from __future__ import annotations

import argparse
import math
import time
from typing import Any

from ..client import Client
from .common import EXIT_OK, Shared, _connected, _console, _ned, _positive, _say, add_command


class _LinkEvents:
    """Link changes (from the client's thread) as (wall time, ok), and heartbeat times."""

    def __init__(self) -> None:
        self.events: list[tuple[float, bool]] = []
        self.last_heartbeat: float | None = None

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


def _event_text(t: float, ok: bool, seen_before: bool) -> str:
    stamp = time.strftime("%H:%M:%S", time.localtime(t))
    if ok:
        return f"{stamp} link {'BACK: heartbeats again' if seen_before else 'up: heartbeat received'}"
    return f"{stamp} LINK LOST: no heartbeat for 3 s"


class _Snapshot:
    """The telemetry of one moment, formatted."""

    def __init__(self, client: Client, links: _LinkEvents, rate_window_s: float) -> None:
        tel = client.telemetry
        self.url = client.url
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


def cmd_monitor(args: argparse.Namespace) -> int:
    links = _LinkEvents()
    try:
        with _connected(args, links.attach) as client:
            t_connect = time.monotonic()

            def window() -> float:
                return min(2.0, max(0.2, time.monotonic() - t_connect))

            if args.once:
                client.position(timeout_s=args.timeout)
                client.advance(max(0.0, t_connect + 1.0 - time.monotonic()))  # a second of messages: the rates
                _say(_Snapshot(client, links, window()).block())
                return EXIT_OK
            t_end = math.inf if args.duration is None else time.monotonic() + args.duration  # from the heartbeat on
            console = _console()
            if console.is_terminal:
                from rich.live import Live

                with Live(get_renderable=lambda: _Snapshot(client, links, window()).renderable(links.events),
                          console=console, refresh_per_second=args.refresh, screen=False):
                    while time.monotonic() < t_end:
                        time.sleep(0.05)
            else:
                shown, next_line = 0, 0.0
                while time.monotonic() < t_end:
                    while shown < len(links.events):
                        t, ok = links.events[shown]
                        _say(_event_text(t, ok, shown > 0))
                        shown += 1
                    if time.monotonic() >= next_line:
                        _say(_Snapshot(client, links, window()).line())
                        next_line = time.monotonic() + 1.0
                    time.sleep(0.05)
    except KeyboardInterrupt:
        pass
    return EXIT_OK


def add_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser], shared: Shared) -> None:
    p = add_command(sub, "monitor", cmd_monitor, "a live view of the vehicle's telemetry and the link",
                    shared.link,
                    description="A live terminal view: mode, armed, landed state, battery, position, velocity, "
                                "attitude, setpoint and the error to it, message rates and the link (it says when "
                                "the link is lost and when it comes back). Not on a terminal: one line per second. "
                                "Ctrl-C ends it (exit 0).")
    p.add_argument("--once", action="store_true",
                   help="print one snapshot (plain text) after the first heartbeat and position, and exit")
    p.add_argument("--duration", type=_positive, default=None, metavar="S",
                   help="stop after S seconds (default: until Ctrl-C)")
    p.add_argument("--refresh", type=_positive, default=4.0, metavar="HZ", help="redraws per second (default 4)")
