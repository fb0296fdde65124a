"""``quadgcs params list|get|set|save|load``: the vehicle's parameters, and QGroundControl's
.params files (read and written by :mod:`fcu.paramfile`, the one reader, which
``quadfcu serve --params`` uses too)."""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from fcu.paramfile import INTEGER_TYPES, REAL32, format_value, params_file_text, read_params_file

from ..client import GroundStationError
from .common import (
    EXIT_CODES,
    EXIT_OK,
    EXIT_REFUSED,
    FORMATTER,
    Shared,
    UsageError,
    _connected,
    _finite,
    _say,
    add_command,
)


def cmd_params_list(args: argparse.Namespace) -> int:
    with _connected(args) as client:
        values = client.params()
        needle = (args.filter or "").lower()
        for name, value in values.items():
            if needle in name.lower():
                _say(f"{name:16s} {format_value(value, client.param_type(name))}")
    return EXIT_OK


def cmd_params_get(args: argparse.Namespace) -> int:
    with _connected(args) as client:
        value = client.get_param(args.name)
        _say(format_value(value, client.param_type(args.name)))
    return EXIT_OK


def cmd_params_set(args: argparse.Namespace) -> int:
    with _connected(args) as client:
        old = client.get_param(args.name)
        ptype = client.param_type(args.name)
        if ptype in INTEGER_TYPES and args.value != round(args.value):
            raise UsageError(f"parameter {args.name} is an integer; got {args.value:g}")
        new = client.set_param(args.name, args.value)
        _say(f"{args.name}: {format_value(old, ptype)} -> {format_value(new, ptype)}")
    return EXIT_OK


def cmd_params_save(args: argparse.Namespace) -> int:
    with _connected(args) as client:
        values = client.params()
        stack = {"px4": "PX4 Pro", "ardupilot": "ArduPilot"}.get(client.flavor, "Generic")
        comments = (f"Onboard parameters for Vehicle {client.target_system}", "", f"Stack: {stack}",
                    "Vehicle: Multi-Rotor",
                    f"Saved by quadgcs from {client.url} at {time.strftime('%Y-%m-%d %H:%M:%S')}", "")
        rows = [(name, value, client.param_type(name) or REAL32) for name, value in values.items()]
        path: Path = args.file
        path.write_text(params_file_text(rows, client.target_system, client.target_component, comments),
                        encoding="utf-8")
        _say(f"saved {len(values)} parameters to {path}")
    return EXIT_OK


def cmd_params_load(args: argparse.Namespace) -> int:
    path: Path = args.file
    wanted = read_params_file(path)  # a bad file: exit 2 before connecting
    with _connected(args) as client:
        current = client.params()
        changed, unchanged, refused = 0, 0, []
        for entry in wanted:
            number, name, value = entry.line, entry.name, entry.value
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


def add_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser], shared: Shared) -> None:
    link = shared.link
    params = sub.add_parser("params", help="list, get, set, save or load parameters", epilog=EXIT_CODES,
                            formatter_class=FORMATTER, description="The vehicle's parameters.")
    psub = params.add_subparsers(dest="params_command", metavar="ACTION")
    psub.required = True
    p = add_command(psub, "list", cmd_params_list, "every parameter and its value", link)
    p.add_argument("--filter", default=None, metavar="SUBSTR", help="only names containing SUBSTR (any case)")
    p = add_command(psub, "get", cmd_params_get, "print one parameter's value", link)
    p.add_argument("name")
    p = add_command(psub, "set", cmd_params_set, "set a parameter (the vehicle's reason is printed if it refuses)",
                    link)
    p.add_argument("name")
    p.add_argument("value", type=_finite)
    p = add_command(psub, "save", cmd_params_save, "write every parameter to a QGroundControl .params file", link,
                    description="Write every parameter as QGroundControl does (tab-separated 'SYS COMP NAME VALUE "
                                "TYPE' lines under a header comment); quadfcu serve --params FILE and params load "
                                "read it.")
    p.add_argument("file", type=Path)
    p = add_command(psub, "load", cmd_params_load, "set the parameters of a .params file (exit 1 if any is refused)",
                    link, description="Set each parameter of a QGroundControl .params file (or 'NAME VALUE' lines) "
                                      "that differs from the vehicle's; lists those refused with the vehicle's "
                                      "reason.")
    p.add_argument("file", type=Path)
