"""``quadgcs``: the ground side, on the command line.

Commands that talk to a vehicle (each takes ``--connect URL``, default
``udpin:0.0.0.0:14550``, the ground-station port a vehicle or ``quadfcu serve`` sends
to, and ``--timeout S`` for its first heartbeat)::

    quadgcs monitor [--once] [--duration S] [--refresh HZ] [--system ID]
                                                           live telemetry view (a fleet: a row per vehicle)
    quadgcs arm [--force] | disarm [--force]
    quadgcs takeoff [--altitude M] [--wait] | land [--wait] | rtl [--wait]
    quadgcs goto NORTH EAST DOWN [--yaw DEG] [--wait]        local NED frame, m
    quadgcs mode NAME                                        a mode by the flavor's name
    quadgcs fly SCENARIO|FILE|SHAPE [--rate HZ] [--out DIR] [--json PATH] [--finish hold|land|none]
                [--relative|--absolute] [--plot] [--no-shaping|--shaping]
                [--fleet IDS [--offset-spacing M] [--offset-layout line|column|grid] | --formation FILE]
                [--min-separation M]                       a formation: every vehicle's ISE, the closest approach
    quadgcs mission upload|download FILE [--mission-only]   FILE: a QGC .plan (with its fence and
                                                           rally points) or a .waypoints file
    quadgcs mission clear [--all] | start [--first SEQ] [--mode] [--arm] [--follow]
    quadgcs mission pause|resume [--mode] | current SEQ [--command] [--reset-jumps]
    quadgcs mission status [--follow] [--wait-timeout S]   item, total, state, reached items
    quadgcs fence upload|download FILE | clear             FILE: a .plan (its geofence)
    quadgcs rally upload|download FILE | clear             FILE: a .plan (its rally points)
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

Layout: this module is the entry point (:func:`main`, :func:`build_parser`); each command
family is a module of this package with ``add_commands(sub, shared)`` (:class:`.common.Shared`:
the shared parent parsers) that adds its subcommands, listed in :data:`FAMILIES`; what the
families share is in :mod:`.common`. A new family is a new module named there.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from sim.errors import ConfigError

from ..client import ConnectError, GroundStationError, LinkTimeout
from . import fly, logs, mission, monitor, params, scenarios, sticks, vehicle
from .common import (
    EXIT_CODES,
    EXIT_INTERRUPTED,
    EXIT_LINK,
    EXIT_OK,
    EXIT_REFUSED,
    EXIT_USAGE,
    FORMATTER,
    LinkLost,
    UsageError,
    WaitFailed,
    _err,
    _exit_code_of_timeout,
    shared_options,
)
from .fly import VehicleRateClock

__all__ = [
    "EXIT_CODES",
    "EXIT_INTERRUPTED",
    "EXIT_LINK",
    "EXIT_OK",
    "EXIT_REFUSED",
    "EXIT_USAGE",
    "FAMILIES",
    "LinkLost",
    "UsageError",
    "VehicleRateClock",
    "WaitFailed",
    "build_parser",
    "main",
]

#: The command families, in the order ``quadgcs --help`` lists their commands.
FAMILIES = (monitor, vehicle, sticks, fly, mission, params, logs, scenarios)


def build_parser(with_demo: bool = True) -> argparse.ArgumentParser:
    """The argument parser; ``with_demo=False`` leaves out the demo's own options (and
    the import of the emulator they need) when the command line cannot select it."""
    parser = argparse.ArgumentParser(
        prog="quadgcs", formatter_class=FORMATTER, epilog=EXIT_CODES,
        description="quadgcs: a MAVLink ground station (PX4 or ArduPilot dialect) for quadfcu's emulator or any "
                    "autopilot: monitor, command, fly trajectories and missions, parameters, record, score and plot "
                    "logs.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    shared = shared_options(with_demo)
    for family in FAMILIES:
        family.add_commands(sub, shared)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    arguments = list(sys.argv[1:] if argv is None else argv)
    args = build_parser(with_demo="demo" in arguments).parse_args(arguments)
    try:
        return args.handler(args)
    except KeyboardInterrupt:
        _err("interrupted")
        return EXIT_INTERRUPTED
    except (UsageError, ConfigError) as exc:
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

