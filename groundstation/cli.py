"""``quadgcs``: the ground side, on the command line.

Commands that talk to a vehicle (each takes ``--connect URL``, default
``udpin:0.0.0.0:14550``, the ground-station port a vehicle or ``quadfcu serve`` sends
to, and ``--timeout S`` for its first heartbeat)::

    quadgcs monitor [--once] [--duration S] [--refresh HZ]   live telemetry view
    quadgcs arm [--force] | disarm [--force]
    quadgcs takeoff [--altitude M] [--wait] | land [--wait] | rtl [--wait]
    quadgcs goto NORTH EAST DOWN [--yaw DEG] [--wait]        local NED frame, m
    quadgcs mode NAME                                        a mode by the flavor's name
    quadgcs fly SCENARIO|FILE|SHAPE [--rate HZ] [--out DIR] [--json PATH] [--finish hold|land|none]
                [--relative|--absolute] [--plot] [--no-shaping|--shaping]
    quadgcs params list [--filter S] | get NAME | set NAME VALUE | save FILE | load FILE
    quadgcs record DIR [--duration S] [--name NAME]

Commands that work on files only::

    quadgcs plot LOG [--out DIR]        the flight core's PNG plots of a recorded .tlog
    quadgcs report LOG [--json PATH]    ISE and the other metrics of a recorded .tlog
    quadgcs demo [...]                  flight test 2 end to end against a spawned emulator
    quadgcs scenarios                   the scenario names (shared with quadfcu)

Exit codes (a script can rely on them; no traceback for any of these, the message goes to
stderr as ``quadgcs: error: ...``):

    0    success
    1    the vehicle refused or failed a command or a parameter (its reason is printed),
         or did not get there within --wait-timeout
    2    usage error, or a bad input file (a waypoint file names the line and the field)
    3    the link: no heartbeat within --timeout (the message names the URL), the port is
         taken, or the link was lost (during a flight: streaming stopped, the vehicle is
         left in its offboard-loss failsafe hold)
    130  interrupted by Ctrl-C (during ``fly`` the vehicle is asked to hold and the log is
         complete); ``monitor`` and ``record`` end on Ctrl-C with 0
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from .client import DEFAULT_URL, Client, ConnectError, GroundStationError, LinkTimeout

EXIT_OK, EXIT_REFUSED, EXIT_USAGE, EXIT_LINK, EXIT_INTERRUPTED = 0, 1, 2, 3, 130

EXIT_CODES = """\
exit codes:
  0    success
  1    the vehicle refused or failed a command or parameter (its reason is printed),
       or did not get there within --wait-timeout
  2    usage error, or a bad input file (a waypoint file: the line and the field)
  3    link: no heartbeat within --timeout (names the URL), port taken, link lost
       (during fly: streaming stopped, the vehicle holds in its failsafe)
  130  interrupted by Ctrl-C (fly: the vehicle is asked to hold, the log is complete);
       monitor and record end on Ctrl-C with 0
"""

#: MAV_PARAM_TYPE values of integer parameters (UINT8 .. INT64)
_INTEGER_TYPES = frozenset(range(1, 9))
_REAL32 = 9


class UsageError(Exception):
    """A bad argument or input file (exit 2)."""


class LinkLost(GroundStationError):
    """The link went down while the command was under way (exit 3)."""


class WaitFailed(GroundStationError):
    """The vehicle took the command but did not get there in time (exit 1)."""


# ------------------------------------------------------------------------------ helpers

#: The client of the running command, so that the error handler can tell a link problem
#: (no heartbeat, heartbeats stopped) from a vehicle that answers but does not comply.
_current: list[Client] = []


def _console() -> Any:
    from rich.console import Console

    console = Console(highlight=False, markup=False)  # "[m]" in a unit is text, not a style
    console.soft_wrap = not console.is_terminal  # long lines stay whole in a pipe or a file
    return console


def _warning(text: str) -> Any:
    from rich.text import Text

    return Text.assemble(("warning", "bold yellow"), f": {text}")


def _err(text: str) -> None:
    print(f"quadgcs: error: {text}", file=sys.stderr, flush=True)


def _say(text: str) -> None:
    print(text, flush=True)


@contextlib.contextmanager
def _connected(args: argparse.Namespace, setup: Callable[[Client], object] | None = None,
               clock: Any = None) -> Iterator[Client]:
    """A client on ``--connect`` that has heard the vehicle's heartbeat within ``--timeout``
    (``setup(client)`` runs before the first message is awaited)."""
    client = Client(args.connect, clock=clock)
    _current.append(client)
    try:
        if setup is not None:
            setup(client)
        client.wait_heartbeat(args.timeout)
        yield client
    finally:
        client.close()


def _finite(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return v


def _positive(text: str) -> float:
    v = _finite(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}")
    return v


def _format_value(value: float, ptype: int | None) -> str:
    """A parameter value as QGroundControl writes it: integers plainly, REAL32 with the
    fewest digits that give the same float32 back."""
    if ptype in _INTEGER_TYPES:
        return str(int(round(value)))
    import numpy as np

    return np.format_float_positional(np.float32(value), trim="-") if abs(value) >= 1e-4 or value == 0 \
        else np.format_float_scientific(np.float32(value), trim="-")


def _ned(n: float, e: float, d: float, digits: int = 2) -> str:
    return f"north {n:.{digits}f}  east {e:.{digits}f}  down {d:.{digits}f}"


def _wait(client: Client, done: Callable[[], bool], timeout_s: float, what: str, state: Callable[[], str]) -> None:
    """Until ``done()``; :class:`LinkLost` if the link goes, :class:`WaitFailed` after ``timeout_s``."""
    console = _console()
    t_end = time.monotonic() + timeout_s
    status = console.status(f"{what}: {state()}") if console.is_terminal else contextlib.nullcontext()
    with status as shown:
        while not done():
            if not client.link_ok:
                raise LinkLost(f"{client.url}: link lost while waiting for {what} ({state()})")
            if time.monotonic() >= t_end:
                raise WaitFailed(f"{what}: not done within {timeout_s:g} s ({state()})")
            client.advance(0.05)
            if shown is not None:
                shown.update(f"{what}: {state()}")


def _distance_to(client: Client, target: tuple[float, float, float]) -> float:
    p = client.telemetry.position
    return math.inf if p is None else math.dist((p.north_m, p.east_m, p.down_m), target)


def _altitude_above_home(client: Client) -> float:
    p, home = client.telemetry.position, client.telemetry.home
    if p is None:
        return math.nan
    return -(p.down_m - (home.down_m if home is not None else 0.0))


# ------------------------------------------------------------------------------ simple commands


def cmd_arm(args: argparse.Namespace) -> int:
    with _connected(args) as client:
        client.arm(force=args.force)
        _say("armed" + (" (forced)" if args.force else ""))
    return EXIT_OK


def cmd_disarm(args: argparse.Namespace) -> int:
    with _connected(args) as client:
        client.disarm(force=args.force)
        _say("disarmed" + (" (forced)" if args.force else ""))
    return EXIT_OK


def cmd_takeoff(args: argparse.Namespace) -> int:
    with _connected(args) as client:
        client.takeoff(args.altitude)
        target = args.altitude
        if target is None:
            target = 2.5
            if client.flavor == "px4":
                with contextlib.suppress(GroundStationError):
                    target = client.get_param("MIS_TAKEOFF_ALT")
        if not client.telemetry.armed:
            _say(f"takeoff to {target:.2f} m above home accepted: the vehicle climbs when it is armed"
                 + (" (not waiting for a climb that has not begun)" if args.wait else ""))
            return EXIT_OK
        _say(f"taking off to {target:.2f} m above home")
        if args.wait:
            client.home()
            _wait(client, lambda: abs(_altitude_above_home(client) - target) < 0.1, args.wait_timeout,
                  f"the climb to {target:.2f} m", lambda: f"at {_altitude_above_home(client):.2f} m above home")
            _say(f"at {_altitude_above_home(client):.2f} m above home")
    return EXIT_OK


def _wait_disarmed(client: Client, args: argparse.Namespace, what: str) -> None:
    _wait(client, lambda: not client.telemetry.armed, args.wait_timeout, what,
          lambda: f"{client.telemetry.landed_state.lower()}, {_altitude_above_home(client):.2f} m above home")


def cmd_land(args: argparse.Namespace) -> int:
    with _connected(args) as client:
        client.land()
        _say("landing")
        if args.wait:
            _wait_disarmed(client, args, "landing and disarm")
            _say("landed and disarmed")
    return EXIT_OK


def cmd_rtl(args: argparse.Namespace) -> int:
    with _connected(args) as client:
        client.return_to_launch()
        _say("returning to launch")
        if args.wait:
            _wait_disarmed(client, args, "return, landing and disarm")
            _say("landed at home and disarmed")
    return EXIT_OK


def cmd_goto(args: argparse.Namespace) -> int:
    target = (args.north, args.east, args.down)
    with _connected(args) as client:
        client.goto(*target, yaw_deg=args.yaw)
        _say(f"flying to {_ned(*target)} (m, local NED)" + (f", yaw {args.yaw:g} deg" if args.yaw is not None else ""))
        if args.wait:
            _wait(client, lambda: _distance_to(client, target) < 0.2, args.wait_timeout, "the arrival",
                  lambda: f"{_distance_to(client, target):.2f} m to go")
            p = client.telemetry.position
            assert p is not None
            _say(f"arrived: {_ned(p.north_m, p.east_m, p.down_m)} ({_distance_to(client, target):.2f} m off)")
    return EXIT_OK


def cmd_mode(args: argparse.Namespace) -> int:
    with _connected(args) as client:
        names = client.mode_names()
        if args.name.upper() not in names:
            raise UsageError(f"mode {args.name!r} is not a {client.flavor} mode; known: {', '.join(names)}")
        client.set_mode(args.name)
        _say(f"mode {client.telemetry.mode}")
    return EXIT_OK


# ------------------------------------------------------------------------------ monitor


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


# ------------------------------------------------------------------------------ fly


class VehicleRateClock:
    """A client clock that runs at the rate of the vehicle's own clock (``time_boot_ms``).

    A real vehicle's clock runs at real time, and so does this one (a measured rate within
    3 % of 1 is taken as exactly 1). A simulator run faster or slower than real time
    (``quadfcu serve --speed K``) flies in its own time: streaming a trajectory by the
    wall clock would stretch it in the vehicle's time while its velocity feed-forward stays
    that of the unstretched one. With this clock the stream, its time stamps, the flight's
    timeouts and the scoring window are all in the vehicle's seconds. The rate comes from
    SYSTEM_TIME where the vehicle sends it (its UNIX time against its boot time: exact);
    otherwise it is the slope of time_boot_ms over the wall clock of reception across the
    last few seconds, between the least-delayed messages. It is kept when nothing arrives
    (so a lost link is declared after LINK_TIMEOUT_S of the vehicle's time).
    """

    lockstep = False
    SNAP = 0.03  # a rate this close to 1 is real time
    BASELINE_S = 0.5  # wall seconds of stamps before the first estimate

    def __init__(self) -> None:
        import threading
        from collections import deque

        self._lock = threading.Lock()
        self._wall0 = time.monotonic()
        self._clock0 = 0.0
        self.rate = 1.0
        self.measured = False
        self._samples: deque[tuple[float, float]] = deque()
        self._updated = -math.inf
        self._first_system_time: tuple[float, float] | None = None  # (UNIX s, boot s)
        self._by_system_time = False

    def now(self) -> float:
        with self._lock:
            return self._clock0 + self.rate * (time.monotonic() - self._wall0)

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds / self.rate)

    def observe(self, msg: Any) -> None:
        """Take a message's ``time_boot_ms`` (a client subscription to every message)."""
        boot_ms = getattr(msg, "time_boot_ms", None)
        if boot_ms is None:
            return
        if msg.get_type() == "SYSTEM_TIME" and msg.time_unix_usec > 0:
            self._system_time(msg.time_unix_usec / 1e6, boot_ms / 1000.0)
            return
        if self._by_system_time:
            return
        wall, boot = time.monotonic(), boot_ms / 1000.0
        samples = self._samples
        if samples and boot < samples[-1][1] - 1.0:
            samples.clear()  # the vehicle restarted
        samples.append((wall, boot))
        while len(samples) > 2 and wall - samples[0][0] > 4.0:
            samples.popleft()
        span = wall - samples[0][0]
        if span >= self.BASELINE_S and wall - self._updated >= 0.25:
            rate = self._slope(list(samples))
            if rate > 0:
                rate = 1.0 if abs(rate - 1.0) < self.SNAP else rate
                # settled: two estimates in a row agree (a reader stalled at the start of the
                # window, by imports or a busy machine, reads a rate too high at first)
                self.measured = self.measured or abs(rate - self.rate) <= 0.02 * self.rate
                self._set_rate(rate)
                self._updated = wall

    def _system_time(self, unix: float, boot: float) -> None:
        """SYSTEM_TIME states both clocks at one instant, whenever it arrives: two of them a
        wall second or more apart give the rate exactly, with no reception delay in it."""
        first = self._first_system_time
        if first is None or boot < first[1] or unix < first[0]:
            self._first_system_time = (unix, boot)
            return
        if unix - first[0] < 0.9:
            return
        rate = (boot - first[1]) / (unix - first[0])
        if rate > 0:
            self._by_system_time = True
            self.measured = True
            self._set_rate(1.0 if abs(rate - 1.0) < self.SNAP else rate)

    @staticmethod
    def _slope(samples: list[tuple[float, float]]) -> float:
        """Vehicle seconds per wall second. A message is seen late, never early (the link,
        the reader thread), so the slope is taken between the least-delayed sample of the
        first quarter of the window and that of the last quarter, refined twice."""
        n = len(samples)
        head, tail = samples[: max(1, n // 4)], samples[-max(1, n // 4):]
        rate = (samples[-1][1] - samples[0][1]) / max(samples[-1][0] - samples[0][0], 1e-9)
        for _ in range(2):
            if rate <= 0:
                return rate
            a = min(head, key=lambda p: p[0] - p[1] / rate)
            b = min(tail, key=lambda p: p[0] - p[1] / rate)
            if b[0] - a[0] <= 1e-9:
                return rate
            rate = (b[1] - a[1]) / (b[0] - a[0])
        return rate

    def _set_rate(self, rate: float) -> None:
        with self._lock:
            wall = time.monotonic()
            self._clock0 += self.rate * (wall - self._wall0)
            self._wall0 = wall
            self.rate = rate


def _shaping(client: Client, off: bool, explicit: bool, warn: Callable[[str], None]) -> float | None:
    """Turn SHP_ENABLE off if asked (or by default for scenarios); returns the old value to
    restore, None if nothing was changed."""
    if not off:
        return None
    try:
        old = client.get_param("SHP_ENABLE", timeout_s=0.5, retries=1)
    except GroundStationError:
        warn("the vehicle has no SHP_ENABLE parameter: its own setpoint shaping (if any) stays on"
             + ("" if explicit else " (scenarios are meant to be flown as given)"))
        return None
    if old == 0:
        return None
    client.set_param("SHP_ENABLE", 0)
    return old


def cmd_fly(args: argparse.Namespace) -> int:
    from sim import scenarios
    from sim.report import tables

    from .flying import fly_trajectory, setpoint_source
    from .trajectory import SHAPES, TrajectoryError, resolve

    try:
        trajectory = resolve(args.trajectory, args.interpolation)  # a bad file: exit 2, before connecting
    except TrajectoryError as exc:
        raise UsageError(str(exc)) from None
    spec = args.trajectory
    scenario = scenarios.get(spec) if spec in scenarios.SCENARIOS else None
    is_shape = spec in SHAPES
    relative = is_shape if args.relative is None else args.relative
    shaping_off = args.shaping is False or (scenario is not None and args.shaping is None)
    name = trajectory.name
    out_dir: Path = args.out if args.out is not None else Path("quadgcs-out") / name
    out_dir.mkdir(parents=True, exist_ok=True)  # OSError (exit 2) before connecting
    tlog = out_dir / f"{name}.tlog"
    console = _console()

    def warn(text: str) -> None:
        console.print(_warning(text))

    kind = "scenario" if scenario is not None else "shape" if is_shape else "waypoint file"
    description = scenario.description if scenario is not None else f"{kind} {spec}"
    clock = VehicleRateClock()
    with _connected(args, lambda c: c.subscribe(None, clock.observe), clock=clock) as client:
        t_measure = time.monotonic() + 4.0
        while not clock.measured and time.monotonic() < t_measure:
            time.sleep(0.02)
        if clock.rate != 1.0:
            console.print(f"the vehicle's clock runs at {clock.rate:.2f}x real time (a simulator?): the "
                          "trajectory is streamed in its time")
        origin = (0.0, 0.0, 0.0)
        here = client.position()
        if relative:
            origin = (here.north_m, here.east_m, here.down_m)
        first = setpoint_source(trajectory, args.rate, origin)(0.0)
        gap = math.dist((first.north_m, first.east_m, first.down_m), (here.north_m, here.east_m, here.down_m))
        if gap > 1.0:
            warn(f"the trajectory starts {gap:.1f} m from the vehicle" + ("" if relative else " (--relative?)"))
        restore = _shaping(client, shaping_off, args.shaping is False, warn)
        if restore is not None:
            console.print(f"SHP_ENABLE 0 (was {restore:g}): the reference is flown as given")
        console.print(f"fly {name}: {description}, {trajectory.duration_s:.1f} s, setpoints at "
                      f"{args.rate:g} Hz, {'relative to the vehicle' if relative else 'absolute'} (local NED "
                      f"origin {_ned(*origin)}), then {args.finish}")
        elapsed = [0.0]
        outcome = None
        try:
            if console.is_terminal:
                from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

                with Progress(TextColumn("{task.description}"), BarColumn(),
                              TextColumn("{task.completed:5.1f} / {task.total:.1f} s"), TimeRemainingColumn(),
                              console=console) as bar:
                    task = bar.add_task(f"flying {name}", total=trajectory.duration_s)

                    def progress(t: float, total: float) -> None:
                        elapsed[0] = t
                        bar.update(task, completed=t)

                    outcome = fly_trajectory(client, trajectory, out_dir, name=name, rate_hz=args.rate,
                                             origin_ned_m=origin, finish=args.finish, on_progress=progress,
                                             on_warning=lambda text: bar.console.print(_warning(text)))
            else:
                def progress_lines(t: float, total: float) -> None:
                    if elapsed[0] == 0.0 or math.floor(t) > math.floor(elapsed[0]) or t >= total:
                        _say(f"streaming in {client.telemetry.mode}: t = {t:5.1f} / {total:.1f} s")
                    elapsed[0] = max(t, 1e-9)

                outcome = fly_trajectory(client, trajectory, out_dir, name=name, rate_hz=args.rate,
                                         origin_ned_m=origin, finish=args.finish, on_progress=progress_lines,
                                         on_warning=warn)
        except KeyboardInterrupt:
            _err(f"interrupted at t = {elapsed[0]:.1f} of {trajectory.duration_s:.1f} s: stopped streaming, the "
                 f"vehicle was asked to hold (mode {client.telemetry.mode}); the log is complete: {tlog}")
            return EXIT_INTERRUPTED
        finally:
            if restore is not None and client.link_ok:
                with contextlib.suppress(GroundStationError):
                    client.set_param("SHP_ENABLE", restore)
                    console.print(f"SHP_ENABLE restored to {restore:g}")
        if outcome.reason == "link lost":
            _err(f"link lost during the flight (at t = {elapsed[0]:.1f} of {trajectory.duration_s:.1f} s): "
                 f"stopped streaming setpoints; the vehicle is left in its offboard-loss failsafe hold. "
                 f"log: {outcome.tlog}")
            return EXIT_LINK
        assert outcome.completed and outcome.metrics is not None and outcome.grid is not None
        metrics = outcome.metrics
        title = f"ISE - {name}, 0-{trajectory.duration_s:.0f} s"
        for table in tables(title, [(name, metrics)], scenario.paper_ise if scenario is not None else None):
            console.print(table)
        if not metrics.get("state_finite", True):
            warn("the reported state stopped being finite")
        files = [outcome.tlog, outcome.csv]
        if args.plot:
            from sim.plots import plot_all

            files += plot_all([outcome.grid.columns], [name], out_dir, name)
        if args.json is not None:
            summary = {
                "scenario": name,
                "description": description + ", flown over MAVLink",
                "duration_s": trajectory.duration_s,
                "setpoint_rate_hz": args.rate,
                "rotor_limit_over_hover": None,
                "paper_table3": scenario.paper_ise if scenario is not None else None,
                "cases": [{"uncertainty": 0.0, **metrics}],
                "params_changed": {"SHP_ENABLE": 0} if restore is not None else {},
                "flavor": client.flavor,
                "connect": client.url,
                "vehicle_clock_rate": clock.rate,
                "relative": relative,
                "origin_ned_m": list(origin),
                "tlog": str(outcome.tlog),
                "csv": str(outcome.csv),
            }
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(summary, indent=2) + "\n")
            files.append(args.json)
        console.print(f"logs: {outcome.tlog} and {outcome.csv}; wrote {len(files)} files to {out_dir}"
                      + (f" and {args.json}" if args.json is not None else ""))
    return EXIT_OK


# ------------------------------------------------------------------------------ params


def cmd_params_list(args: argparse.Namespace) -> int:
    with _connected(args) as client:
        values = client.params()
        needle = (args.filter or "").lower()
        for name, value in values.items():
            if needle in name.lower():
                _say(f"{name:16s} {_format_value(value, client.param_type(name))}")
    return EXIT_OK


def cmd_params_get(args: argparse.Namespace) -> int:
    with _connected(args) as client:
        value = client.get_param(args.name)
        _say(_format_value(value, client.param_type(args.name)))
    return EXIT_OK


def cmd_params_set(args: argparse.Namespace) -> int:
    with _connected(args) as client:
        old = client.get_param(args.name)
        ptype = client.param_type(args.name)
        if ptype in _INTEGER_TYPES and args.value != round(args.value):
            raise UsageError(f"parameter {args.name} is an integer; got {args.value:g}")
        new = client.set_param(args.name, args.value)
        _say(f"{args.name}: {_format_value(old, ptype)} -> {_format_value(new, ptype)}")
    return EXIT_OK


def cmd_params_save(args: argparse.Namespace) -> int:
    with _connected(args) as client:
        values = client.params()
        stack = {"px4": "PX4 Pro", "ardupilot": "ArduPilot"}.get(client.flavor, "Generic")
        lines = [
            f"# Onboard parameters for Vehicle {client.target_system}",
            "#",
            f"# Stack: {stack}",
            "# Vehicle: Multi-Rotor",
            f"# Saved by quadgcs from {client.url} at {time.strftime('%Y-%m-%d %H:%M:%S')}",
            "#",
            "# Vehicle-Id Component-Id Name Value Type",
        ]
        for name, value in values.items():
            ptype = client.param_type(name) or _REAL32
            lines.append(f"{client.target_system}\t{client.target_component}\t{name}\t"
                         f"{_format_value(value, ptype)}\t{ptype}")
        path: Path = args.file
        path.write_text("\n".join(lines) + "\n", encoding="utf-8")
        _say(f"saved {len(values)} parameters to {path}")
    return EXIT_OK


def read_params_file(path: Path) -> list[tuple[int, str, float]]:
    """(line number, name, value) from a QGroundControl .params file (``SYS COMP NAME VALUE
    TYPE``, tab separated) or ``NAME VALUE`` lines; ``#`` starts a comment."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise UsageError(f"{path}: not a text file ({exc.reason})") from None
    out = []
    for number, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        fields = line.replace(",", " ").split()
        if len(fields) == 5:
            name, value = fields[2], fields[3]
        elif len(fields) == 2:
            name, value = fields
        else:
            raise UsageError(f"{path} line {number}: expected 'SYS COMP NAME VALUE TYPE' (QGroundControl) "
                             f"or 'NAME VALUE', found {len(fields)} fields")
        try:
            number_value = float(value)
        except ValueError:
            raise UsageError(f"{path} line {number}, field value of {name}: not a number: {value!r}") from None
        if not math.isfinite(number_value):
            raise UsageError(f"{path} line {number}, field value of {name}: must be finite, got {value!r}")
        out.append((number, name, number_value))
    if not out:
        raise UsageError(f"{path}: no parameters in the file")
    return out


def cmd_params_load(args: argparse.Namespace) -> int:
    path: Path = args.file
    wanted = read_params_file(path)  # a bad file: exit 2 before connecting
    with _connected(args) as client:
        current = client.params()
        changed, unchanged, refused = 0, 0, []
        for number, name, value in wanted:
            if name not in current:
                refused.append(f"line {number}: {name}: not a parameter of this vehicle")
                continue
            if math.isclose(current[name], value, rel_tol=1e-6, abs_tol=1e-6):
                unchanged += 1
                continue
            try:
                client.set_param(name, value)
                changed += 1
            except GroundStationError as exc:
                if not client.link_ok:
                    raise
                refused.append(f"line {number}: {exc}")
        for text in refused:
            print(f"refused: {text}", file=sys.stderr, flush=True)
        _say(f"{path}: {changed} set, {unchanged} already so, {len(refused)} refused")
    return EXIT_REFUSED if refused else EXIT_OK


# ------------------------------------------------------------------------------ record, plot, report


def cmd_record(args: argparse.Namespace) -> int:
    from .record import Recorder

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
    from . import analysis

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

    from . import analysis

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


def cmd_scenarios(_args: argparse.Namespace) -> int:
    from sim import scenarios

    for name in scenarios.SCENARIOS:
        print(f"{name:12s} {scenarios.get(name).description}")
    return EXIT_OK


# ------------------------------------------------------------------------------ the parser


def build_parser(with_demo: bool = True) -> argparse.ArgumentParser:
    """The argument parser; ``with_demo=False`` leaves out the demo's own options (and
    the import of the emulator they need) when the command line cannot select it."""
    formatter = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(
        prog="quadgcs", formatter_class=formatter, epilog=EXIT_CODES,
        description="quadgcs: a MAVLink ground station (PX4 or ArduPilot dialect) for quadfcu's emulator or any "
                    "autopilot: monitor, command, fly trajectories, parameters, record, score and plot logs.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    link = argparse.ArgumentParser(add_help=False)
    link.add_argument("--connect", default=DEFAULT_URL, metavar="URL",
                      help=f"the vehicle's link: udpin:HOST:PORT (listen; default {DEFAULT_URL}), "
                           "udpout:HOST:PORT, tcp:HOST:PORT or serial:DEVICE[:BAUD]")
    link.add_argument("--timeout", type=_positive, default=10.0, metavar="S",
                      help="seconds to wait for the vehicle's heartbeat (default 10)")
    waits = argparse.ArgumentParser(add_help=False)
    waits.add_argument("--wait-timeout", type=_positive, default=60.0, metavar="S",
                       help="with --wait: give up after S seconds (exit 1; default 60)")

    def add(name: str, handler: Callable[[argparse.Namespace], int], help_text: str, *parents: Any,
            into: Any = sub, description: str | None = None) -> argparse.ArgumentParser:
        p = into.add_parser(name, help=help_text, description=description or help_text, parents=list(parents),
                            epilog=EXIT_CODES, formatter_class=formatter)
        p.set_defaults(handler=handler)
        return p

    p = add("monitor", cmd_monitor, "a live view of the vehicle's telemetry and the link", link,
            description="A live terminal view: mode, armed, landed state, battery, position, velocity, attitude, "
                        "setpoint and the error to it, message rates and the link (it says when the link is lost "
                        "and when it comes back). Not on a terminal: one line per second. Ctrl-C ends it (exit 0).")
    p.add_argument("--once", action="store_true",
                   help="print one snapshot (plain text) after the first heartbeat and position, and exit")
    p.add_argument("--duration", type=_positive, default=None, metavar="S",
                   help="stop after S seconds (default: until Ctrl-C)")
    p.add_argument("--refresh", type=_positive, default=4.0, metavar="HZ", help="redraws per second (default 4)")

    p = add("arm", cmd_arm, "arm the motors", link)
    p.add_argument("--force", action="store_true", help="force it (skips the vehicle's pre-arm checks)")
    p = add("disarm", cmd_disarm, "disarm the motors", link)
    p.add_argument("--force", action="store_true", help="force it, even in the air (the vehicle falls)")
    p = add("takeoff", cmd_takeoff, "take off", link, waits,
            description="Take off to --altitude above home. PX4 takes the command before arming and climbs at "
                        "arming; ArduPilot is switched to GUIDED and must be armed.")
    p.add_argument("--altitude", type=_positive, default=None, metavar="M",
                   help="metres above home (default: the vehicle's, PX4's MIS_TAKEOFF_ALT)")
    p.add_argument("--wait", action="store_true", help="until within 0.1 m of the altitude")
    p = add("land", cmd_land, "land where the vehicle is", link, waits)
    p.add_argument("--wait", action="store_true", help="until landed and disarmed")
    p = add("rtl", cmd_rtl, "return to launch and land", link, waits)
    p.add_argument("--wait", action="store_true", help="until landed and disarmed")
    p = add("goto", cmd_goto, "fly to a point of the local NED frame and hold there", link, waits,
            description="Fly to NORTH EAST DOWN (m, the vehicle's LOCAL_NED frame: down is negative above the "
                        "origin) and hold there. Example: quadgcs goto 2 1 -2.5 --wait")
    p.add_argument("north", type=_finite, help="m")
    p.add_argument("east", type=_finite, help="m")
    p.add_argument("down", type=_finite, help="m (negative is up)")
    p.add_argument("--yaw", type=_finite, default=None, metavar="DEG",
                   help="heading, degrees clockwise from north (default: keep)")
    p.add_argument("--wait", action="store_true", help="until within 0.2 m of the point")
    p = add("mode", cmd_mode, "set a flight mode by the flavor's name (LOITER, OFFBOARD, GUIDED ...)", link)
    p.add_argument("name", help="PX4: LOITER, POSCTL, OFFBOARD, LAND, RTL ...; ArduPilot: GUIDED, LOITER, LAND ...")

    p = add("fly", cmd_fly, "fly a scenario, a waypoint file or a shape in offboard; print the ISE", link,
            description="Fly a trajectory in the offboard mode: a scenario (quadgcs scenarios), a timed waypoint "
                        "file (.csv with columns t_s,north_m,east_m,down_m[,yaw_deg], or .json) or a shape "
                        "(square, circle, figure-eight, helix). Records a .tlog and a CSV, arms if needed, streams "
                        "position setpoints with velocity and acceleration feed-forward, then holds (or lands), "
                        "and prints the ISE table (beside the paper's for its scenarios). If the link is lost it "
                        "stops streaming and the vehicle's offboard-loss failsafe holds it (exit 3); on Ctrl-C "
                        "the vehicle is asked to hold and the log is complete (exit 130).")
    p.add_argument("trajectory", metavar="SCENARIO|FILE|SHAPE")
    p.add_argument("--rate", type=_positive, default=50.0, metavar="HZ", help="setpoints per second (default 50)")
    p.add_argument("--interpolation", choices=["cubic", "quintic", "linear"], default="cubic",
                   help="between a file's waypoints: a clamped cubic spline (default), a quintic one (also at rest "
                   "in acceleration at both ends), or straight lines")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="where the logs (and plots) go (default quadgcs-out/NAME)")
    p.add_argument("--json", type=Path, default=None, metavar="PATH",
                   help="also write the figures as JSON, shaped as quadfcu fly --json's")
    p.add_argument("--finish", choices=["hold", "land", "none"], default="hold",
                   help="after the trajectory: hold (default), land and wait for the disarm, or nothing")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--relative", dest="relative", action="store_true", default=None,
                       help="offset the trajectory by the vehicle's present LOCAL_NED position (default for shapes)")
    where.add_argument("--absolute", dest="relative", action="store_false",
                       help="fly it in LOCAL_NED as given (default for scenarios and files)")
    p.add_argument("--plot", action="store_true", help="also write the PNG plots")
    shaping = p.add_mutually_exclusive_group()
    shaping.add_argument("--no-shaping", dest="shaping", action="store_false", default=None,
                         help="set SHP_ENABLE 0 for the flight if the vehicle has it (default for scenarios)")
    shaping.add_argument("--shaping", dest="shaping", action="store_true",
                         help="leave the vehicle's setpoint shaping as it is (default for files and shapes)")

    params = sub.add_parser("params", help="list, get, set, save or load parameters", epilog=EXIT_CODES,
                            formatter_class=formatter, description="The vehicle's parameters.")
    psub = params.add_subparsers(dest="params_command", metavar="ACTION")
    psub.required = True
    p = add("list", cmd_params_list, "every parameter and its value", link, into=psub)
    p.add_argument("--filter", default=None, metavar="SUBSTR", help="only names containing SUBSTR (any case)")
    p = add("get", cmd_params_get, "print one parameter's value", link, into=psub)
    p.add_argument("name")
    p = add("set", cmd_params_set, "set a parameter (the vehicle's reason is printed if it refuses)", link,
            into=psub)
    p.add_argument("name")
    p.add_argument("value", type=_finite)
    p = add("save", cmd_params_save, "write every parameter to a QGroundControl .params file", link, into=psub,
            description="Write every parameter as QGroundControl does (tab-separated 'SYS COMP NAME VALUE TYPE' "
                        "lines under a header comment); quadfcu serve --params FILE and params load read it.")
    p.add_argument("file", type=Path)
    p = add("load", cmd_params_load, "set the parameters of a .params file (exit 1 if any is refused)", link,
            into=psub, description="Set each parameter of a QGroundControl .params file (or 'NAME VALUE' lines) "
                                   "that differs from the vehicle's; lists those refused with the vehicle's reason.")
    p.add_argument("file", type=Path)

    p = add("record", cmd_record, "record every message (.tlog) and a setpoint/telemetry CSV", link)
    p.add_argument("dir", type=Path, metavar="DIR")
    p.add_argument("--duration", type=_positive, default=None, metavar="S",
                   help="stop after S seconds (default: until Ctrl-C, exit 0)")
    p.add_argument("--name", default=None, help="file name stem (default quadgcs-DATE-TIME)")

    p = add("plot", cmd_plot, "the PNG plots of a recorded .tlog")
    p.add_argument("log", type=Path, metavar="LOG")
    p.add_argument("--out", type=Path, default=None, metavar="DIR", help="default: the log's folder")
    p = add("report", cmd_report, "ISE and the other flight-core metrics of a recorded .tlog")
    p.add_argument("log", type=Path, metavar="LOG")
    p.add_argument("--json", type=Path, default=None, metavar="PATH", help="also write them as JSON")

    p = add("demo", _cmd_demo, "flight test 2 over MAVLink against a spawned emulator, beside the paper",
            description="Spawn an emulator at flight test 2's initial state, fly its 60 s over UDP in lock-step, "
                        "land, print the ISE beside the paper's Table 3, write the logs and plots.")
    if with_demo:
        from . import demo

        demo.add_arguments(p)
    add("scenarios", cmd_scenarios, "list the scenarios (the names quadfcu uses)")
    return parser


def _cmd_demo(args: argparse.Namespace) -> int:
    from . import demo

    return demo.run(args)


def _exit_code_of_timeout() -> int:
    """A timeout is the link's fault (3) when there is no link; a vehicle that keeps sending
    heartbeats but does not answer or comply failed the command (1)."""
    client = _current[-1] if _current else None
    if client is None or client.autopilot is None or not client.link_ok:
        return EXIT_LINK
    return EXIT_REFUSED


def main(argv: Sequence[str] | None = None) -> int:
    arguments = list(sys.argv[1:] if argv is None else argv)
    args = build_parser(with_demo="demo" in arguments).parse_args(arguments)
    try:
        return args.handler(args)
    except KeyboardInterrupt:
        _err("interrupted")
        return EXIT_INTERRUPTED
    except UsageError as exc:
        _err(str(exc))
        return EXIT_USAGE
    except (ConnectError, LinkLost) as exc:
        _err(str(exc))
        return EXIT_LINK
    except LinkTimeout as exc:
        _err(str(exc))
        return _exit_code_of_timeout()
    except GroundStationError as exc:
        _err(str(exc))
        return EXIT_REFUSED
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        _err(f"{where}{exc.strerror or exc}")
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
