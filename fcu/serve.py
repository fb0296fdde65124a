"""``quadfcu serve``: a simulated quadrotor whose flight controller speaks MAVLink as
PX4 SITL does (defaults: telemetry to 127.0.0.1:14550 for QGroundControl/MAVProxy and
to 127.0.0.1:14540 for MAVSDK)."""

from __future__ import annotations

import argparse
import dataclasses
import math
import multiprocessing
import os
import signal
import sys
import threading
import time
from pathlib import Path

from sim import scenarios
from sim.errors import ConfigError

from .control.controller import CONTROLLER_NAMES, CONTROLLERS
from .control.params import DEFAULTS, SPEC_BY_NAME, ParamSet
from .frames import global_from_local_ned, yaw_flu_from_ned
from .mavlink import flightlog, signing
from .mavlink.fleet import FleetServer
from .mavlink.links import Link, LinkStats, UdpOutLink, parse_link
from .mavlink.server import MavlinkServer, warm_up
from .mavlink.telemetry import RATES_NORMAL, RATES_ONBOARD, flavor_rates
from .paramfile import read_params_file
from .presets import PRESETS, preset_values
from .vehicle.modes import Flavor
from .vehicle.simvehicle import SimVehicle
from .vehicle.spawn import DEFAULT_SPACING_M, Spawn, grid, read_spawn_file

GCS_PORT = 14550
API_PORT = 14540
GCS_LOCAL_PORT = 18570  # a fleet's vehicle N sends to the ground station from 18570+N (PX4's plan)
API_LOCAL_PORT = 14580  # and to the API port from 14580+N
MAX_COUNT = 200
VEHICLES_PER_WORKER = 40  # what one process serves in real time with room to spare (docs/performance.md)
WORKER_START_S = 120.0  # the longest a worker may take to open its vehicles


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--link", action="append", default=[], metavar="SPEC",
                   help="add a link: udpout:HOST:PORT, udpin:ADDR:PORT or serial:DEVICE:BAUD (repeatable); "
                   "a udpout to a default port replaces that default")
    p.add_argument("--no-default-links", action="store_true",
                   help=f"do not open the default links to 127.0.0.1:{GCS_PORT} and 127.0.0.1:{API_PORT}+N")
    p.add_argument("--instance", type=int, default=0, metavar="N",
                   help="instance N: system id 1+N and API port 14540+N (14549 from N = 9 on), as PX4 SITL does "
                   "(default 0)")
    p.add_argument("--flavor", choices=[f.value for f in Flavor], default="px4",
                   help="mode numbers and parameter encoding of PX4 (default) or ArduPilot")
    p.add_argument("--scenario", default=None,
                   help=f"spawn as in a scenario ({', '.join(scenarios.SCENARIOS)}); reference shaping off "
                   "(SHP_ENABLE 0) unless --params sets it")
    p.add_argument("--speed", type=float, default=1.0, metavar="K",
                   help="simulated seconds per wall-clock second (default 1: real time)")
    p.add_argument("--home", default="47.397742,8.545594,488.0", metavar="LAT,LON,ALT",
                   help="geodetic position of the spawn point (deg, deg, m AMSL)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S simulated seconds")
    p.add_argument("--signing-key", default=None, metavar="KEY",
                   help="MAVLink 2 signing: a passphrase (SHA-256, as MAVProxy's 'signing setup'), 64 hex digits "
                   "or a key file; unsigned, wrongly signed and replayed messages are then dropped")
    p.add_argument("--log", default=None, metavar="DIR",
                   help="write every MAVLink message in and out as a .tlog and the true state as CSV into DIR")
    p.add_argument("--params", default=None, metavar="FILE",
                   help="load parameters: 'NAME VALUE' lines or a QGroundControl .params file")
    p.add_argument("--controller", choices=sorted(CONTROLLERS), default=None,
                   help="the control laws (parameter CTL_TYPE, which a ground station may also set while "
                   "disarmed): anftsmc, the paper's BSMC-ANFTSMC (the default); px4, the PX4-style cascade; bs, "
                   "ismc, 2smc, gftsmc, the laws the paper compares with")
    p.add_argument("--count", type=int, default=None, metavar="N",
                   help=f"serve N vehicles (1-{MAX_COUNT}) from this process, systems 1+I..N+I for --instance I, on a "
                   "grid (--spacing) or as --spawn says; PX4 multi-vehicle SITL's ports: ground link to 14550 from "
                   "18570+I, API link to 14540+I (14549 from the tenth on) from 14580+I")
    p.add_argument("--spacing", type=float, default=DEFAULT_SPACING_M, metavar="M",
                   help=f"distance between neighbours of the spawn grid (default {DEFAULT_SPACING_M:g} m)")
    p.add_argument("--spawn", default=None, metavar="FILE",
                   help="spawn a fleet from a TOML file: a [[vehicle]] table each, with north_m, east_m, heading_deg, "
                   "flavor, scenario, params (all optional)")
    p.add_argument("--gcs-port", type=int, default=GCS_PORT, metavar="PORT",
                   help=f"the port the ground link sends to (default {GCS_PORT})")
    p.add_argument("--api-port", type=int, default=None, metavar="PORT",
                   help="send vehicle I's API link to PORT+I (a port for every vehicle) instead of PX4's plan")
    p.add_argument("--commander-rate", type=int, choices=(100, 50), default=None, metavar="HZ",
                   help="how often each vehicle's commander (modes, failsafes, the target) runs: 100 Hz for one "
                   "vehicle, 50 Hz (PX4's position-control rate) for a fleet by default; setpoints and commands reach "
                   "the controller at the next 1 ms tick either way")
    p.add_argument("--workers", default="auto", metavar="N|auto",
                   help=f"processes serving a fleet, each a share of the vehicles on its own core (default auto: one "
                   f"per {VEHICLES_PER_WORKER} vehicles, at most one per core; 1: all in this process)")
    p.add_argument("--api-mode", choices=("onboard", "normal"), default="onboard",
                   help="stream rates of the API link: PX4's onboard mode (the default, as PX4 SITL's MAVSDK link) or "
                   "its normal mode (a ground station's)")
    p.add_argument("--gains", choices=PRESETS, default="paper",
                   help="gain preset of the controller: paper (the declared gains; default) or tuned (quadfcu "
                   "tune's on paper-test2); --params goes over it")


def _home(text: str) -> tuple[float, float, float]:
    try:
        lat, lon, alt = (float(v) for v in text.split(","))
    except ValueError:
        raise ConfigError(f"--home {text!r}: expected LAT,LON,ALT") from None
    if not (-90.0 < lat < 90.0 and -180.0 <= lon <= 180.0 and math.isfinite(alt)):
        raise ConfigError(f"--home {text!r}: latitude or longitude out of range")
    return lat, lon, alt


def load_params_file(path: str, base: ParamSet = DEFAULTS) -> ParamSet:
    """``base`` with the parameters of a file (QGroundControl's .params format or ``NAME
    VALUE`` lines, read by :func:`fcu.paramfile.read_params_file`, as ``quadgcs params
    load`` reads it). A bad line, an unknown name or a value out of range is refused with
    the file, the line and the reason."""
    try:
        lines = read_params_file(path)
    except ConfigError as exc:
        raise ConfigError(f"--params {exc}") from None
    values: dict[str, float] = {}
    for entry in lines:
        if entry.name not in SPEC_BY_NAME:
            raise ConfigError(f"--params {path} line {entry.line}: unknown parameter {entry.name!r}")
        values[entry.name] = entry.value
    try:
        return ParamSet({**dict(base), **values})
    except ConfigError as exc:
        raise ConfigError(f"--params {path}: {exc}") from None


def api_port(instance: int) -> int:
    """The API (MAVSDK) port of PX4 SITL's instance ``instance``: 14540+N for the first
    nine, then the shared 14549 (PX4 keeps the ports above free for other uses)."""
    return API_PORT + min(instance, 9)


def _base_params(args: argparse.Namespace, scenario, params_file: str | None) -> ParamSet:
    """A vehicle's parameters: the defaults, unshaped with a scenario, the controller and
    its gain preset, then a parameter file, then ``--controller`` over it."""
    # the paper's scenarios fly unshaped: SHP_ENABLE 0 with --scenario, unless --params sets it
    base = DEFAULTS.replace(SHP_ENABLE=0) if scenario else DEFAULTS
    if args.controller is not None:
        base = base.replace(CTL_TYPE=CONTROLLERS[args.controller])
    base = base.replace(**preset_values(args.gains, CONTROLLER_NAMES[int(base["CTL_TYPE"])]))
    params = load_params_file(params_file, base) if params_file else base
    if args.controller is not None:  # the option names the controller, whatever the file says
        params = params.replace(CTL_TYPE=CONTROLLERS[args.controller])
    return params


def _check(args: argparse.Namespace) -> None:
    if not 0 <= args.instance <= 200:
        raise ConfigError(f"--instance {args.instance}: must be within 0-200")
    if not (math.isfinite(args.speed) and args.speed > 0):
        raise ConfigError(f"--speed {args.speed}: must be a number > 0")
    if args.count is not None and not 1 <= args.count <= MAX_COUNT:
        raise ConfigError(f"--count {args.count}: must be within 1-{MAX_COUNT}")
    if args.api_port is not None and not 0 < args.api_port < 65536:
        raise ConfigError(f"--api-port {args.api_port}: must be within 1-65535")
    if not 0 < args.gcs_port < 65536:
        raise ConfigError(f"--gcs-port {args.gcs_port}: must be within 1-65535")


def _spawns(args: argparse.Namespace) -> list[Spawn] | None:
    """The fleet's spawn points (None: one vehicle, served as before fleets existed)."""
    if args.spawn is not None:
        points = read_spawn_file(args.spawn)
        if args.count is not None and args.count != len(points):
            raise ConfigError(f"--count {args.count}: the spawn file {args.spawn} has {len(points)} vehicles")
        return points
    if args.count is None:
        return None
    return grid(args.count, args.spacing)


def _links(args: argparse.Namespace, index: int, flavor: Flavor, fleet: bool) -> list[tuple[Link, dict[str, float]]]:
    """The links of the fleet's vehicle ``index`` (instance ``--instance`` + index). A
    fleet follows PX4 multi-vehicle SITL's port plan: the ground link to 14550 from local
    port 18570+N, the API link to :func:`api_port` (or ``--api-port`` + index) from local
    port 14580+N; a ``--link udpin`` listens on its port + index."""
    instance = args.instance + index
    system_id = 1 + instance

    def link(spec: str) -> Link:
        if fleet and index:
            kind, _, rest = spec.partition(":")
            where, _, port = rest.rpartition(":")
            if kind == "udpin" and port.isdigit():
                spec = f"udpin:{where}:{int(port) + index}"
        return parse_link(spec, system_id, 1)

    if fleet and any(spec.startswith("serial:") for spec in args.link):
        raise ConfigError("--link serial: one device cannot serve a fleet; give udpout or udpin links")
    extra = [link(spec) for spec in args.link]
    taken = {lk.remote for lk in extra if isinstance(lk, UdpOutLink) and lk.remote is not None}
    api_rates = RATES_ONBOARD if args.api_mode == "onboard" else RATES_NORMAL
    remote_api = args.api_port + index if args.api_port is not None else api_port(instance)
    links: list[tuple[Link, dict[str, float]]] = []
    if not args.no_default_links:
        for port, local, rates in ((args.gcs_port, GCS_LOCAL_PORT + instance, flavor_rates(RATES_NORMAL, flavor)),
                                   (remote_api, API_LOCAL_PORT + instance, flavor_rates(api_rates, flavor))):
            if ("127.0.0.1", port) in taken:
                continue
            try:  # one vehicle sends from an ephemeral port; a fleet's from PX4's fixed ones
                links.append((UdpOutLink("127.0.0.1", port, system_id, 1, local if fleet else 0), rates))
            except OSError as exc:
                raise ConfigError(f"vehicle {system_id}: cannot bind local UDP port {local} ({exc.strerror or exc}): "
                                  "is another fleet or PX4 SITL using these instances? Give --instance") from None
    links += [(lk, flavor_rates(RATES_NORMAL, flavor)) for lk in extra]
    if not links:
        raise ConfigError("no links: give --link or drop --no-default-links")
    return links


def _server(args: argparse.Namespace, index: int, spawn: Spawn | None,
            home: tuple[float, float, float]) -> MavlinkServer:
    """Vehicle ``index``: its parameters, plant, links, signing and log."""
    system_id = 1 + args.instance + index
    flavor = spawn.flavor if spawn is not None and spawn.flavor is not None else Flavor(args.flavor)
    scenario_name = spawn.scenario if spawn is not None and spawn.scenario is not None else args.scenario
    scenario = scenarios.get(scenario_name) if scenario_name else None
    params_file = spawn.params if spawn is not None and spawn.params is not None else args.params
    params = _base_params(args, scenario, params_file)
    if index == 0:  # the kernels compiled or loaded before any link is open
        warm_up(params, fleet=spawn is not None)
    if scenario is not None:
        vehicle = SimVehicle(scenario, params=params)
    else:
        vehicle = SimVehicle(params=params, yaw_rad=yaw_flu_from_ned(math.radians(spawn.heading_deg)) if spawn else 0.0)
    if spawn is not None:  # the vehicle's home: its spawn point on the globe
        home = global_from_local_ned(spawn.north_m, spawn.east_m, 0.0, *home)
    links = _links(args, index, flavor, spawn is not None)
    if args.signing_key:
        key = signing.load_key(args.signing_key)
        for link_id, (link, _) in enumerate(links):
            signing.enable(link, key, link_id)
    server = MavlinkServer(vehicle, links, flavor, system_id=system_id, component_id=1, home_lla=home)
    if args.log:
        server.log = flightlog.FlightLog(Path(args.log) / f"vehicle-{system_id}" if spawn is not None else args.log)
        for link, _ in links:
            flightlog.attach(link, server.log)
    return server


def build(args: argparse.Namespace) -> MavlinkServer:
    """One vehicle (``--count`` and ``--spawn`` not given)."""
    _check(args)
    return _server(args, 0, None, _home(args.home))


def build_fleet(args: argparse.Namespace, share: range | None = None) -> FleetServer:
    """The vehicles of ``--count`` or ``--spawn`` (one with neither), served on one clock;
    ``share``: only the vehicles of these indices (a worker's, :func:`run_workers`)."""
    _check(args)
    home = _home(args.home)
    points = _spawns(args)
    if points is not None and args.instance + len(points) - 1 > 200:
        raise ConfigError(f"--instance {args.instance} with {len(points)} vehicles: the last instance would be "
                          f"{args.instance + len(points) - 1}, above 200")
    servers: list[MavlinkServer] = []
    try:
        if points is None:
            servers.append(_server(args, 0, None, home))
        else:
            for index in share if share is not None else range(len(points)):
                servers.append(_server(args, index, points[index], home))
    except BaseException:
        for server in servers:
            server.close()
        raise
    rate = args.commander_rate or (100 if points is None else 50)
    # served in real time (or scaled): the work spread over the ticks
    return FleetServer(servers, stagger=True, slot_ticks={100: 10, 50: 20}[rate])


def workers_for(args: argparse.Namespace, count: int) -> int:
    """How many processes serve ``count`` vehicles: ``--workers``, or with ``auto`` one per
    40 vehicles up to the machine's cores (one vehicle, or a fleet that fits one core: 1)."""
    forks = "fork" in multiprocessing.get_all_start_methods()  # (the workers are forked: not on Windows)
    if args.workers == "auto":
        cores = os.cpu_count() or 1
        return max(1, min(cores, math.ceil(count / VEHICLES_PER_WORKER))) if forks else 1
    try:
        workers = int(args.workers)
    except ValueError:
        raise ConfigError(f"--workers {args.workers!r}: expected a number or 'auto'") from None
    if not 1 <= workers <= 64:
        raise ConfigError(f"--workers {workers}: must be within 1-64")
    if workers > count:
        raise ConfigError(f"--workers {workers}: more processes than the {count} vehicles")
    if workers > 1 and not forks:
        raise ConfigError(f"--workers {workers}: worker processes need fork(), which this platform lacks; give 1")
    return workers


def worker_shares(count: int, workers: int) -> list[range]:
    """The vehicles (indices 0..count-1) each of ``workers`` processes serves: contiguous, as even
    as they divide."""
    return [range(k * count // workers, (k + 1) * count // workers) for k in range(workers)]


def run_workers(args: argparse.Namespace, count: int, workers: int) -> int:
    """Serve the fleet from ``workers`` processes, each flying a contiguous share of the
    vehicles with its own loop (its own core). The vehicles, their ports, spawn points and
    logs are what one process would give them; the workers' clocks start at the same
    wall-clock instant, so every vehicle keeps the fleet's simulated time. A worker that
    cannot start (a port taken, a bad file) stops them all."""
    warm_up(_base_params(args, None, args.params), fleet=True)  # loaded once, before the processes fork
    shares = worker_shares(count, workers)
    ctx = multiprocessing.get_context("fork")
    ready = ctx.Barrier(workers + 1)
    go = ctx.Event()
    start = ctx.Value("d", 0.0)
    procs = [ctx.Process(target=_worker, args=(args, share, k, count, workers, ready, go, start),
                         name=f"quadfcu serve worker {k}") for k, share in enumerate(shares)]
    for proc in procs:
        proc.start()

    def stop(*_: object) -> None:
        for proc in procs:
            if proc.is_alive():
                proc.terminate()  # SIGTERM: the worker stops its loop and closes its links and logs

    signal.signal(signal.SIGTERM, stop)
    started = False
    try:
        try:
            ready.wait(timeout=WORKER_START_S)
        except threading.BrokenBarrierError:  # a worker said why; the others see the broken barrier and end
            pass
        else:
            start.value = time.monotonic() + 0.05
            go.set()
            started = True
        for proc in procs:
            proc.join()
    except KeyboardInterrupt:  # (the workers had the same SIGINT: they close their logs)
        for proc in procs:
            proc.join(timeout=5.0)
    if not started:
        return 2
    return 0 if all(proc.exitcode == 0 for proc in procs) else 1


def _worker(args: argparse.Namespace, share: range, k: int, count: int, workers: int, ready, go, start) -> None:
    """One worker of :func:`run_workers`: build its share, wait for the others, serve."""
    try:
        fleet = build_fleet(args, share)
    except ConfigError as exc:
        print(f"quadfcu: error: {exc}", file=sys.stderr, flush=True)
        ready.abort()
        sys.exit(2)
    signal.signal(signal.SIGTERM, lambda *_: fleet.stop())
    try:
        try:
            ready.wait(timeout=WORKER_START_S)
        except threading.BrokenBarrierError:
            return
        if not go.wait(timeout=WORKER_START_S):
            return
        if k == 0:
            first = fleet.servers[0]
            names = ", ".join(link.name for link in first.links)
            print(f"quadfcu serve: {count} vehicles, systems {first.system_id}-{first.system_id + count - 1}, "
                  f"speed {args.speed:g}x, {workers} worker processes, links of the first {names}", flush=True)
        fleet.run(speed=args.speed, duration_s=args.duration, wall0=start.value)
    except KeyboardInterrupt:
        pass
    finally:
        _close(fleet)


def _close(target: MavlinkServer | FleetServer) -> None:
    """Close the links and logs; say on stderr what each link carried (a fleet: its totals)."""
    target.close()
    servers = target.servers if isinstance(target, FleetServer) else [target]
    for server in servers:
        if server.log is not None:
            server.log.close()
    try:
        if len(servers) == 1:
            for link in servers[0].links:
                print(f"quadfcu serve: {link.name}: {link.stats.summary()}", file=sys.stderr, flush=True)
        else:
            total = LinkStats()
            links = [link for server in servers for link in server.links]
            for link in links:
                for field in dataclasses.fields(LinkStats):
                    setattr(total, field.name, getattr(total, field.name) + getattr(link.stats, field.name))
            first, last = servers[0].system_id, servers[-1].system_id
            print(f"quadfcu serve: systems {first}-{last}, {len(links)} links: {total.summary()}", file=sys.stderr,
                  flush=True)
    except (OSError, ValueError):  # stderr gone: nothing to say it on
        pass


def run(args: argparse.Namespace) -> int:
    target: MavlinkServer | FleetServer
    if args.count is None and args.spawn is None and args.commander_rate in (None, 100):
        target = server = build(args)
        names = ", ".join(link.name for link in server.links)
        banner = f"system {server.system_id}, flavor {server.flavor.value}, speed {args.speed:g}x, links {names}"
    else:
        _check(args)
        points = _spawns(args)
        count = 1 if points is None else len(points)
        workers = workers_for(args, count)
        if workers > 1:
            return run_workers(args, count, workers)
        target = fleet = build_fleet(args)
        servers = fleet.servers
        names = ", ".join(link.name for link in servers[0].links)
        banner = (f"{len(fleet)} vehicles, systems {servers[0].system_id}-{servers[-1].system_id}, "
                  f"speed {args.speed:g}x, links of the first {names}")
    signal.signal(signal.SIGTERM, lambda *_: target.stop())
    print(f"quadfcu serve: {banner}", flush=True)
    try:
        target.run(speed=args.speed, duration_s=args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        _close(target)
    return 0


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="quadfcu serve")
    add_arguments(parser)
    sys.exit(run(parser.parse_args()))
