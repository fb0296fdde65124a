"""``quadfcu serve``: a simulated quadrotor whose flight controller speaks MAVLink as
PX4 SITL does (defaults: telemetry to 127.0.0.1:14550 for QGroundControl/MAVProxy and
to 127.0.0.1:14540 for MAVSDK)."""

from __future__ import annotations

import argparse
import math
import signal
import sys

from sim import scenarios
from sim.errors import ConfigError

from .control.controller import CONTROLLER_NAMES, CONTROLLERS
from .control.params import DEFAULTS, SPEC_BY_NAME, ParamSet
from .mavlink import flightlog, signing
from .mavlink.links import Link, UdpOutLink, parse_link
from .mavlink.server import MavlinkServer
from .mavlink.telemetry import RATES_NORMAL, RATES_ONBOARD, flavor_rates
from .paramfile import read_params_file
from .presets import PRESETS, preset_values
from .vehicle.modes import Flavor
from .vehicle.simvehicle import SimVehicle, warm_up

GCS_PORT = 14550
API_PORT = 14540


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--link", action="append", default=[], metavar="SPEC",
                   help="add a link: udpout:HOST:PORT, udpin:ADDR:PORT or serial:DEVICE:BAUD (repeatable); "
                   "a udpout to a default port replaces that default")
    p.add_argument("--no-default-links", action="store_true",
                   help=f"do not open the default links to 127.0.0.1:{GCS_PORT} and 127.0.0.1:{API_PORT}+N")
    p.add_argument("--instance", type=int, default=0, metavar="N",
                   help="instance N: system id 1+N and API port 14540+N, as PX4 SITL does (default 0)")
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


def build(args: argparse.Namespace) -> MavlinkServer:
    if not 0 <= args.instance <= 200:
        raise ConfigError(f"--instance {args.instance}: must be within 0-200")
    if not (math.isfinite(args.speed) and args.speed > 0):
        raise ConfigError(f"--speed {args.speed}: must be a number > 0")
    system_id = 1 + args.instance
    flavor = Flavor(args.flavor)
    home = _home(args.home)
    scenario = scenarios.get(args.scenario) if args.scenario else None
    # the paper's scenarios fly unshaped: SHP_ENABLE 0 with --scenario, unless --params sets it
    base = DEFAULTS.replace(SHP_ENABLE=0) if scenario else DEFAULTS
    if args.controller is not None:
        base = base.replace(CTL_TYPE=CONTROLLERS[args.controller])
    base = base.replace(**preset_values(args.gains, CONTROLLER_NAMES[int(base["CTL_TYPE"])]))
    params = load_params_file(args.params, base) if args.params else base
    if args.controller is not None:  # the option names the controller, whatever the file says
        params = params.replace(CTL_TYPE=CONTROLLERS[args.controller])
    warm_up(params)  # the kernels compiled or loaded before any link is open
    vehicle = SimVehicle(scenario, params=params) if scenario else SimVehicle(params=params)
    links: list[tuple[Link, dict[str, float]]] = []
    extra = [parse_link(spec, system_id, 1) for spec in args.link]
    taken = {lk.remote for lk in extra if isinstance(lk, UdpOutLink) and lk.remote is not None}
    if not args.no_default_links:
        for port, rates in ((GCS_PORT, flavor_rates(RATES_NORMAL, flavor)),
                            (API_PORT + args.instance, flavor_rates(RATES_ONBOARD, flavor))):
            if ("127.0.0.1", port) not in taken:
                links.append((UdpOutLink("127.0.0.1", port, system_id, 1), rates))
    links += [(lk, flavor_rates(RATES_NORMAL, flavor)) for lk in extra]
    if not links:
        raise ConfigError("no links: give --link or drop --no-default-links")
    if args.signing_key:
        key = signing.load_key(args.signing_key)
        for link_id, (link, _) in enumerate(links):
            signing.enable(link, key, link_id)
    server = MavlinkServer(vehicle, links, flavor, system_id=system_id, component_id=1, home_lla=home)
    if args.log:
        server.log = flightlog.FlightLog(args.log)
        for link, _ in links:
            flightlog.attach(link, server.log)
    return server


def run(args: argparse.Namespace) -> int:
    server = build(args)
    signal.signal(signal.SIGTERM, lambda *_: server.stop())
    names = ", ".join(link.name for link in server.links)
    print(f"quadfcu serve: system {server.system_id}, flavor {server.flavor.value}, speed {args.speed:g}x, "
          f"links {names}", flush=True)
    try:
        server.run(speed=args.speed, duration_s=args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        server.close()
        if server.log is not None:
            server.log.close()
    return 0


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="quadfcu serve")
    add_arguments(parser)
    sys.exit(run(parser.parse_args()))
