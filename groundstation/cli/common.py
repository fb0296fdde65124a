"""What the command families of ``quadgcs`` share: exit codes and the errors that map to
them, the console and message helpers, the connection to the vehicle, argument types,
formatting, waiting for the vehicle, and the options and parser plumbing every family's
``add_commands`` builds on."""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from ..client import DEFAULT_URL, Client, GroundStationError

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


def _exit_code_of_timeout() -> int:
    """A timeout is the link's fault (3) when there is no link; a vehicle that keeps sending
    heartbeats but does not answer or comply failed the command (1)."""
    client = _current[-1] if _current else None
    if client is None or client.autopilot is None or not client.link_ok:
        return EXIT_LINK
    return EXIT_REFUSED


# ------------------------------------------------------------------------------ the parser

FORMATTER = argparse.RawDescriptionHelpFormatter

#: A command's handler: the parsed arguments in, the exit code out.
Handler = Callable[[argparse.Namespace], int]


@dataclass(frozen=True)
class Shared:
    """What every family's ``add_commands(sub, shared)`` gets besides the subparsers."""

    link: argparse.ArgumentParser  #: parent of the commands that talk to a vehicle: --connect, --timeout
    waits: argparse.ArgumentParser  #: parent of the commands with --wait: --wait-timeout
    with_demo: bool  #: whether to add the demo's own options (they import the emulator)


def shared_options(with_demo: bool) -> Shared:
    """The shared parent parsers, built once per parser."""
    link = argparse.ArgumentParser(add_help=False)
    link.add_argument("--connect", default=DEFAULT_URL, metavar="URL",
                      help=f"the vehicle's link: udpin:HOST:PORT (listen; default {DEFAULT_URL}), "
                           "udpout:HOST:PORT, tcp:HOST:PORT or serial:DEVICE[:BAUD]")
    link.add_argument("--timeout", type=_positive, default=10.0, metavar="S",
                      help="seconds to wait for the vehicle's heartbeat (default 10)")
    waits = argparse.ArgumentParser(add_help=False)
    waits.add_argument("--wait-timeout", type=_positive, default=60.0, metavar="S",
                       help="with --wait: give up after S seconds (exit 1; default 60)")
    return Shared(link, waits, with_demo)


def add_command(into: argparse._SubParsersAction[argparse.ArgumentParser], name: str, handler: Handler,
                help_text: str, *parents: argparse.ArgumentParser,
                description: str | None = None) -> argparse.ArgumentParser:
    """A subcommand ``name`` of ``into`` that runs ``handler``, with the shared epilog and layout."""
    p = into.add_parser(name, help=help_text, description=description or help_text, parents=list(parents),
                        epilog=EXIT_CODES, formatter_class=FORMATTER)
    p.set_defaults(handler=handler)
    return p
