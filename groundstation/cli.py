"""``quadgcs``: the ground side. This release lists the scenarios it shares with ``quadfcu``;
the MAVLink client commands come with the emulator."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from sim import scenarios


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="quadgcs", description="quadfcu ground side")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    sub.add_parser("scenarios", help="list the scenarios (the names quadfcu uses)")
    parser.parse_args(argv)
    for name in scenarios.SCENARIOS:
        print(f"{name:12s} {scenarios.get(name).description}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
