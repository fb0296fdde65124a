"""``quadgcs fly``: a scenario, a waypoint file or a shape streamed in offboard in the
vehicle's own time (:class:`VehicleRateClock`), recorded and scored."""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from ..client import Client, GroundStationError
from .common import (
    EXIT_INTERRUPTED,
    EXIT_LINK,
    EXIT_OK,
    Shared,
    UsageError,
    _connected,
    _console,
    _err,
    _ned,
    _positive,
    _say,
    _warning,
    add_command,
)


@contextlib.contextmanager
def in_vehicle_time(args: argparse.Namespace) -> Iterator[tuple[Client, VehicleRateClock]]:
    """A client on ``--connect`` whose clock runs in the vehicle's time (:class:`VehicleRateClock`),
    once its rate is measured (at most 4 s)."""
    clock = VehicleRateClock()
    with _connected(args, lambda c: c.subscribe(None, clock.observe), clock=clock) as client:
        t_measure = time.monotonic() + 4.0
        while not clock.measured and time.monotonic() < t_measure:
            time.sleep(0.02)
        yield client, clock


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
    last few seconds, between the least-delayed messages. It is kept when nothing arrives,
    so a lost link is declared after LINK_TIMEOUT_S of the vehicle's time, and of the wall
    clock too (a vehicle run faster than real time that stalls a moment is not lost).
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

    from ..flying import fly_trajectory, setpoint_source
    from ..trajectory import SHAPES, TrajectoryError, resolve
    from .flyplan import fly_plan, is_plan_file

    if args.fleet is not None or args.formation is not None:  # a formation of several vehicles
        if args.trajectory is not None and is_plan_file(args.trajectory):
            raise UsageError(f"{args.trajectory}: a mission plan flies one vehicle; leave out --fleet and --formation")
        from .flyformation import cmd_fly_formation

        return cmd_fly_formation(args)
    if args.trajectory is None:
        raise UsageError("fly: give the trajectory: SCENARIO, FILE, SHAPE or PLAN")
    if args.offset_spacing is not None:
        raise UsageError("--offset-spacing places a formation's vehicles: give --fleet IDS too")
    if args.assign_slots != "order":
        raise UsageError("--assign-slots gives a formation's vehicles their slots: give --fleet IDS and "
                         "--offset-spacing M too")
    if is_plan_file(args.trajectory):  # a plan is flown as a mission, not in offboard
        return fly_plan(args)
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
    with in_vehicle_time(args) as (client, clock):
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


def add_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser], shared: Shared) -> None:
    p = add_command(sub, "fly", cmd_fly, "fly a scenario, a waypoint file or a shape in offboard; print the ISE; "
                    "or fly a .plan / .waypoints file as a mission and score its legs",
                    shared.link,
                    description="Fly a trajectory in the offboard mode: a scenario (quadgcs scenarios), a timed "
                                "waypoint file (.csv with columns t_s,north_m,east_m,down_m[,yaw_deg], or .json) or a "
                                "shape (square, circle, figure-eight, helix). Records a .tlog and a CSV, arms if "
                                "needed, streams position setpoints with velocity and acceleration feed-forward, then "
                                "holds (or lands), and prints the ISE table (beside the paper's for its scenarios). If "
                                "the link is lost it stops streaming and the vehicle's offboard-loss failsafe holds it "
                                "(exit 3); on Ctrl-C the vehicle is asked to hold and the log is complete (exit 130)."
                                "\n\nA QGroundControl .plan or a QGC WPL 110 .waypoints file is flown as a "
                                "mission instead (PX4 MISSION, ArduPilot AUTO): uploaded (with the .plan's "
                                "geofence and rally points unless --mission-only), armed and started, followed to its "
                                "end (a mission ending in LAND or RTL: to the disarm), recorded, and scored per leg "
                                "between its position items (time, max and RMS cross-track); the flown path over the "
                                "plan goes to a PNG. --rate, --interpolation, --finish, --relative, --plot and "
                                "--shaping do not apply to it.")
    p.add_argument("trajectory", metavar="SCENARIO|FILE|SHAPE|PLAN", nargs="?",
                   help="what to fly (with --formation FILE it may be left out where the file names each vehicle's)")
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
    fleet = p.add_argument_group(
        "a formation", "several vehicles on --connect (a fleet: quadfcu serve --count N, PX4 multi-vehicle SITL), "
        "each streamed its trajectory at once; a table of each one's ISE and the minimum separation between any two "
        "(from their telemetry, in the frame of the first vehicle's LOCAL_NED origin; every vehicle's origin from its "
        "HOME_POSITION)")
    fleet.add_argument("--fleet", default=None, metavar="IDS",
                       help="the system ids to fly, the first the leader: 1-4, 1,3,5 or 2-3,7; without offsets each "
                       "flies the trajectory from where it stands (relative) or in its own LOCAL_NED (absolute)")
    fleet.add_argument("--offset-spacing", type=_positive, default=None, metavar="M",
                       help="give the vehicles slots M apart about the leader's position (relative) or its LOCAL_NED "
                       "origin (absolute), laid out as --offset-layout says; they join their slots first")
    fleet.add_argument("--offset-layout", choices=["line", "column", "grid"], default="line",
                       help="the slots of --offset-spacing: line abreast to the east (default), column to the "
                       "south, or a square grid")
    fleet.add_argument("--assign-slots", choices=["order", "nearest"], default="order",
                       help="which vehicle takes which slot of --offset-spacing: in the order of --fleet (default), or "
                       "nearest: the least sum of squared distances to the slots, so that no vehicle's join crosses "
                       "another's (CAPT)")
    fleet.add_argument("--formation", type=Path, default=None, metavar="FILE",
                       help="a TOML or JSON file of [[vehicle]] tables: system, its slot north_m/east_m/down_m "
                       "(formation frame, m) and its trajectory (default: the one given here)")
    fleet.add_argument("--min-separation", type=_positive, default=1.0, metavar="M",
                       help="refuse a formation whose references come closer than M metres (default 1); warn "
                       "when the vehicles flew closer")
    p.add_argument("--mission-only", action="store_true",
                   help="a .plan: upload its mission alone, without its geofence and rally points")
    p.add_argument("--wait-timeout", type=_positive, default=600.0, metavar="S",
                   help="a plan: give up if the mission is not finished after S seconds (exit 1; default 600)")
